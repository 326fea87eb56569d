"""``motionbev render``: one labelled frame from a bag (with GT from its sequence) or from a
sequence plus predictions, drawn with the colours of render.render_labels."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.image import imread
from typer.testing import CliRunner

from motionbev_core.cli.main import app
from motionbev_core.io.bag_messages import POINTCLOUD2, TopicSpec, header_msg, jazzy_typestore
from motionbev_core.io.bag_writer import BagWriter
from motionbev_core.io.pointcloud2 import encode, rosbags_factory
from motionbev_core.io.semantickitti import write_predictions, write_sequence
from motionbev_core.render import COLOURS
from motionbev_core.tools.convert import KITTI_EPOCH_NS, kitti_to_bag

N = 4000                     # points per group
GROUPS = ("tp", "fn", "fp", "static")
RAW_MOVING_CAR, RAW_ROAD = 252, 40
FRAMES = 2
KITTI_DTYPE = np.dtype({"names": ["x", "y", "z", "intensity"], "formats": ["<f4"] * 4})


def _frame(k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points in the lower-left quadrant (x, y in [-45, -5]), four groups: GT moving for tp
    and fn, predicted moving for tp and fp."""
    rng = np.random.default_rng(k)
    xy = rng.uniform(-45.0, -5.0, (len(GROUPS) * N, 2))
    points = np.hstack([xy, np.full((len(xy), 1), -1.0), np.full((len(xy), 1), 0.5)])
    gt = np.repeat(np.array([RAW_MOVING_CAR, RAW_MOVING_CAR, RAW_ROAD, RAW_ROAD],
                            dtype=np.uint32), N)
    pred = np.repeat(np.array([1, 0, 1, 0], dtype=np.uint8), N)
    return points.astype(np.float32), gt, pred


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    """A labelled sequence, its predictions root, its bag and a labeled-cloud bag."""
    tmp = tmp_path_factory.mktemp("render")
    frames = [_frame(k) for k in range(FRAMES)]
    seq = write_sequence(tmp / "sequences" / "00", ((p, g, np.eye(4)) for p, g, _ in frames),
                         [0.1 * k for k in range(FRAMES)])
    for k, (_, _, pred) in enumerate(frames):
        write_predictions(tmp / "pred", "00", k, pred)
    kitti_to_bag(seq, tmp / "points_bag")
    store = jazzy_typestore()
    with BagWriter(tmp / "labeled_bag") as writer:
        conn = writer.connection(TopicSpec.from_typestore("/mos/labeled", POINTCLOUD2, store))
        for k, (points, _, pred) in enumerate(frames):
            stamp = KITTI_EPOCH_NS + round(k * 0.1e9)
            cloud = encode(np.ascontiguousarray(points).view(KITTI_DTYPE)[:, 0],
                           {"label": pred, "moving_prob": pred.astype(np.float32)},
                           header_msg(store, stamp, "velodyne"), rosbags_factory(store))
            writer.write(conn, stamp, store.serialize_cdr(cloud, POINTCLOUD2))
    return {"seq": seq, "pred": tmp / "pred", "points_bag": tmp / "points_bag",
            "bag": tmp / "labeled_bag"}


def _render(*args) -> str:
    result = CliRunner().invoke(app, ["render", *(str(a) for a in args)])
    assert result.exit_code == 0, result.output
    return result.output


def _pixels(png) -> dict[str, int]:
    """Pixels of each colour in the lower-left quarter of the picture (away from the legend)."""
    rgb = imread(png)[..., :3]
    h, w = rgb.shape[:2]
    quarter = rgb[h // 2:, : w // 2]
    return {name: int((np.abs(quarter - np.array(colour)).max(axis=-1) < 0.04).sum())
            for name, colour in COLOURS.items() if name in ("static", "tp", "fp", "fn")}


def test_bag_with_ground_truth_shows_tp_fp_fn(data, tmp_path):
    out = tmp_path / "bev.png"
    text = _render(data["bag"], "--frame", "1", "--out", out, "--gt", data["seq"])
    assert f"frame 1, {4 * N} points, {2 * N} moving, {2 * N} moving in ground truth" in text
    pixels = _pixels(out)
    assert all(pixels[name] > 100 for name in ("static", "tp", "fp", "fn")), pixels


def test_bag_without_ground_truth_shows_static_and_moving(data, tmp_path):
    out = tmp_path / "bev.png"
    text = _render(data["bag"], "--frame", "-1", "--out", out)
    assert f"frame 1, {4 * N} points, {2 * N} moving" in text and "ground truth" not in text
    pixels = _pixels(out)
    assert pixels["static"] > 100 and pixels["tp"] > 100  # moving red is the TP red
    assert pixels["fp"] == pixels["fn"] == 0


def test_sequence_with_predictions(data, tmp_path):
    out = tmp_path / "bev.png"
    text = _render(data["seq"], "--pred", data["pred"], "--frame", "0", "--out", out)
    assert f"frame 0, {4 * N} points, {2 * N} moving, {2 * N} moving in ground truth" in text
    assert all(v > 100 for v in _pixels(out).values())


@pytest.mark.parametrize("case", ["no-pred", "no-label-field", "frame-range", "wrong-gt"])
def test_errors_are_one_line(data, tmp_path, case):
    args = {"no-pred": [data["seq"]],
            "no-label-field": [data["points_bag"], "--topic", "/points"],
            "frame-range": [data["bag"], "--frame", "5"],
            "wrong-gt": [data["bag"], "--gt", tmp_path / "other"]}[case]
    if case == "wrong-gt":  # a sequence recorded at other times than the bag's scans
        points, gt, _ = _frame(0)
        write_sequence(tmp_path / "other", [(points, gt, np.eye(4))], [5.0])
    result = CliRunner().invoke(app, ["render", *(str(a) for a in args), "--out",
                                      str(tmp_path / "x.png")])
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    assert {"no-pred": "pass --pred PRED_ROOT", "no-label-field": "has no 'label' field",
            "frame-range": "frame 5 out of range: /mos/labeled has 2 messages",
            "wrong-gt": "no frame at stamp"}[case] in lines[0]
    assert not (tmp_path / "x.png").exists()
