"""``motionbev demo``: the README's command (with fewer frames) run from the repo, end to end
through real ROS 2 on loopback DDS.

Without the bundled model the demo runs an untrained one (the plumbing is the same), and the
check that the picture shows moving points is skipped: an untrained network need not find them.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy", reason="needs ROS 2: the ros extra or a sourced Jazzy")

from helpers.ros import REPO
from matplotlib.image import imread

from motionbev_core.errors import ModelConfigError
from motionbev_core.io.bag_messages import POINTCLOUD2
from motionbev_core.io.bag_reader import BagReader
from motionbev_core.io.pointcloud2 import decode
from motionbev_core.io.semantickitti import KittiSequence
from motionbev_core.render import COLOURS
from motionbev_core.segmenter import bundled_model_path
from motionbev_core.stamps import stamp_to_ns

pytestmark = [pytest.mark.ros, pytest.mark.slow]

FRAMES = 12
EXPECTED = FRAMES  # delayed mode: the last 7 from the node's flush after the stream
OUTPUTS = ("/motionbev/labeled", "/motionbev/moving", "/motionbev/static")


def _demo(*args: object, timeout: float = 300) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        p for p in (str(REPO), os.environ.get("PYTHONPATH")) if p)}
    return subprocess.run([sys.executable, "-m", "motionbev_core.cli", "demo",
                           *(str(a) for a in args)], cwd=REPO, env=env, capture_output=True,
                          text=True, timeout=timeout)


@pytest.fixture(scope="module")
def untrained(tiny_model) -> tuple[Path | None, str]:
    """(None, "") with the bundled model; else (an untrained model file, why)."""
    try:
        bundled_model_path("delayed")
    except ModelConfigError as exc:
        return tiny_model("delayed"), str(exc)
    return None, ""


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory, untrained):
    out = tmp_path_factory.mktemp("demo") / "out"
    model, _ = untrained
    proc = _demo("--out", out, "--frames", FRAMES, *(["--model", model] if model else []))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return out, proc


def _labeled(out: Path) -> list:
    with BagReader(out / "output_bag") as reader:
        return [reader.deserialize(m.data, POINTCLOUD2)
                for m in reader.messages([OUTPUTS[0]])]


def test_demo_writes_output_bag_picture_and_summary(demo_run):
    out, proc = demo_run
    with BagReader(out / "output_bag") as reader:
        assert {t.topic for t in reader.topics} == set(OUTPUTS)
        assert [reader.message_count(t) for t in OUTPUTS] == [EXPECTED] * 3
    seq = KittiSequence(out / "sequence")
    assert len(seq) == FRAMES and seq.has_labels
    labeled = _labeled(out)
    stamps = [stamp_to_ns(m.header.stamp) for m in labeled]
    assert stamps == sorted(stamps) and len(set(stamps)) == EXPECTED
    for msg in labeled:  # every simulated point comes back, labelled
        k = stamps.index(stamp_to_ns(msg.header.stamp))
        label = np.asarray(decode(msg).records["label"])
        assert len(label) == len(seq.frame(k).points)
        assert set(np.unique(label)) <= {0, 1, 255}
    image = imread(out / "bev.png")
    assert image.ndim == 3 and min(image.shape[:2]) > 200
    for text in ("frames out (labelled)", f"{EXPECTED} of {EXPECTED} expected",
                 "moving IoU vs simulator", "latency", "bev.png"):
        assert text in proc.stdout, proc.stdout
    assert (out / "node.log").read_text().count("[motionbev]") >= 1


def test_demo_picture_shows_moving_points(demo_run, untrained):
    model, reason = untrained
    if model is not None:
        pytest.skip(f"ran an untrained model ({reason}), which need not find moving points")
    out, _ = demo_run
    moving = sum(int((np.asarray(decode(m).records["label"]) == 1).sum())
                 for m in _labeled(out))
    assert moving > 0
    rgb = imread(out / "bev.png")[..., :3]
    h, w = rgb.shape[:2]
    rgb[: h // 4, w // 2:] = 1.0  # blank the legend (upper right), whose markers are red too
    red = (np.abs(rgb - np.array(COLOURS["tp"])).max(axis=-1) < 0.04).sum()
    assert red > 20, "the picture shows no correctly found moving point"


def test_demo_without_a_model_fails_with_one_line(tmp_path):
    proc = _demo("--out", tmp_path / "out", "--model", tmp_path / "missing.pt", timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "missing.pt does not exist" in lines[0], proc.stderr
    assert not (tmp_path / "out").exists()
