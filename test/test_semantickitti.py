"""SemanticKITTI-layout reading, label mapping and writing."""

from pathlib import Path

import numpy as np
import pytest

from motionbev_core.errors import DatasetError
from motionbev_core.io.semantickitti import (
    MOVING_RAW_IDS,
    STATIC_RAW_IDS,
    KittiSequence,
    camera_poses,
    lidar_poses,
    mos_classes,
    mos_to_label,
    prediction_folder,
    predictions_dir,
    read_labels,
    read_points,
    read_predictions,
    write_predictions,
    write_sequence,
)
from motionbev_core.scan import Scan

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
SEQ00 = SHARED / "data" / "semantickitti-seq00-frames000-009" / "sequences" / "00"
SPVNAS = SHARED / "data" / "semantickitti-single-frame-spvnas"


def _rigid(rng: np.random.Generator) -> np.ndarray:
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    pose = np.eye(4)
    pose[:3, :3] = q
    pose[:3, 3] = rng.normal(scale=5.0, size=3)
    return pose


def _frames(rng: np.random.Generator, n: int, labelled: bool = True):
    frames = []
    for i in range(n):
        pts = rng.normal(scale=10.0, size=(50 + 7 * i, 4)).astype(np.float32)
        labels = None
        if labelled:
            sem = rng.choice([0, 1, 40, 252], size=len(pts)).astype(np.uint32)
            labels = sem | (rng.integers(0, 5, size=len(pts)).astype(np.uint32) << 16)
        frames.append((pts, labels, _rigid(rng)))
    return frames


@pytest.fixture
def seq_dir(tmp_path: Path) -> Path:
    rng = np.random.default_rng(0)
    return write_sequence(tmp_path / "sequences" / "04", _frames(rng, 3), [0.0, 0.1, 0.2],
                          tr=_rigid(rng))


# ---------------------------------------------------------------- label mapping


def test_mos_classes_follow_the_mos_learning_map():
    raw = np.array([0, 1, *STATIC_RAW_IDS, *MOVING_RAW_IDS], dtype=np.uint32)
    mos = mos_classes(raw)
    assert mos.dtype == np.uint8
    assert mos[:2].tolist() == [0, 0]
    assert (mos[2:2 + len(STATIC_RAW_IDS)] == 1).all()
    assert (mos[2 + len(STATIC_RAW_IDS):] == 2).all()
    assert MOVING_RAW_IDS == tuple(range(251, 260))


def test_mos_classes_drop_the_instance_bits():
    raw = np.array([252 | (7 << 16), 40 | (3 << 16), 1 | (9 << 16)], dtype=np.uint32)
    assert mos_classes(raw).tolist() == [2, 1, 0]


def test_mos_classes_reject_ids_outside_semantickitti():
    with pytest.raises(DatasetError, match=r"x\.label.*\[5, 260\]"):
        mos_classes(np.array([40, 5, 260, 5], dtype=np.uint32), where="x.label")


def test_mos_to_label():
    assert mos_to_label(np.array([0, 1, 2])).tolist() == [255, 0, 1]


# ---------------------------------------------------------------- round trips


def test_write_sequence_round_trip(tmp_path: Path):
    rng = np.random.default_rng(1)
    frames = _frames(rng, 4)
    tr = _rigid(rng)
    times = [10.0, 10.1, 10.2000001, 10.3]
    out = write_sequence(tmp_path / "07", frames, times, tr=tr)
    seq = KittiSequence(out)
    assert len(seq) == 4 and seq.has_labels and seq.name == "07"
    assert seq.frame_ids() == ["000000", "000001", "000002", "000003"]
    np.testing.assert_allclose(seq.tr, tr, atol=1e-12)
    assert seq.stamps_from_file
    assert seq.stamps_ns.tolist() == [10_000_000_000, 10_100_000_000, 10_200_000_100,
                                      10_300_000_000]
    first_inv = np.linalg.inv(frames[0][2])
    for frame, (pts, labels, pose) in zip(seq, frames, strict=True):
        np.testing.assert_array_equal(frame.points, pts)
        np.testing.assert_array_equal(frame.labels, labels)
        assert frame.pose.dtype == np.float64
        np.testing.assert_allclose(frame.pose, first_inv @ pose, atol=1e-9)
    np.testing.assert_allclose(seq.poses[0], np.eye(4), atol=1e-12)


def test_write_sequence_without_labels_and_xyz_only(tmp_path: Path):
    rng = np.random.default_rng(2)
    frames = [(p[:, :3], None, pose) for p, _, pose in _frames(rng, 2, labelled=False)]
    seq = KittiSequence(write_sequence(tmp_path / "00", frames, [0.0, 0.1]))
    assert not seq.has_labels and not (tmp_path / "00" / "labels").exists()
    frame = seq.frame(1)
    assert frame.labels is None
    np.testing.assert_array_equal(frame.points[:, :3], frames[1][0].astype(np.float32))
    assert (frame.points[:, 3] == 0).all()
    np.testing.assert_allclose(seq.tr, np.eye(4))


def test_calib_and_poses_text_layout(seq_dir: Path):
    calib = (seq_dir / "calib.txt").read_text().splitlines()
    assert [line.split(":")[0] for line in calib] == ["P0", "P1", "P2", "P3", "Tr"]
    assert all(len(line.split(":")[1].split()) == 12 for line in calib)
    poses = (seq_dir / "poses.txt").read_text().splitlines()
    assert len(poses) == 3 and all(len(line.split()) == 12 for line in poses)


def test_lidar_and_camera_poses_are_inverse():
    rng = np.random.default_rng(3)
    tr = _rigid(rng)
    poses = np.array([np.eye(4), _rigid(rng), _rigid(rng)])
    np.testing.assert_allclose(lidar_poses(camera_poses(poses, tr), tr), poses, atol=1e-9)
    cam = np.array([_rigid(rng) for _ in range(3)])
    expected = np.linalg.inv(tr) @ np.linalg.inv(cam[0]) @ cam[2] @ tr
    np.testing.assert_allclose(lidar_poses(cam, tr)[2], expected, atol=1e-12)


def test_frame_to_scan(seq_dir: Path):
    frame = KittiSequence(seq_dir).frame(2)
    scan = frame.to_scan()
    assert isinstance(scan, Scan)
    assert scan.frame_id == "velodyne" and scan.stamp_ns == 200_000_000
    np.testing.assert_array_equal(scan.xyz, frame.points[:, :3])
    np.testing.assert_array_equal(scan.intensity, frame.points[:, 3])
    np.testing.assert_array_equal(scan.pose, frame.pose)


def test_frame_index_out_of_range(seq_dir: Path):
    with pytest.raises(IndexError):
        KittiSequence(seq_dir).frame(3)


def test_missing_times_warns_and_uses_10_hz(seq_dir: Path):
    (seq_dir / "times.txt").unlink()
    with pytest.warns(UserWarning, match="no times.txt"):
        seq = KittiSequence(seq_dir)
    assert not seq.stamps_from_file
    assert seq.stamps_ns.tolist() == [0, 100_000_000, 200_000_000]


def test_predictions_round_trip(tmp_path: Path):
    label = np.array([0, 1, 255, 1, 0], dtype=np.uint8)
    path = write_predictions(tmp_path, "08", 12, label)
    assert path == predictions_dir(tmp_path, "08") / "000012.label"
    assert path == tmp_path / "sequences" / "08" / "predictions" / "000012.label"
    assert np.fromfile(path, dtype=np.uint32).tolist() == [9, 251, 0, 251, 9]
    back = read_predictions(tmp_path, "08", "000012")
    assert back.dtype == np.uint8 and back.tolist() == label.tolist()


def test_predictions_reject_bad_labels(tmp_path: Path):
    with pytest.raises(DatasetError, match="0 / 1 / 255"):
        write_predictions(tmp_path, "08", 0, np.array([0, 2], dtype=np.uint8))
    with pytest.raises(DatasetError, match="missing prediction file"):
        read_predictions(tmp_path, "08", 3)


# ---------------------------------------------------------------- DatasetError cases


def _replace_line(path: Path, index: int, text: str) -> None:
    lines = path.read_text().splitlines()
    lines[index] = text
    path.write_text("\n".join(lines) + "\n")


def test_missing_velodyne(tmp_path: Path):
    with pytest.raises(DatasetError, match="no velodyne/ folder"):
        KittiSequence(tmp_path)


def test_empty_velodyne(tmp_path: Path):
    (tmp_path / "velodyne").mkdir()
    with pytest.raises(DatasetError, match="no .bin scans"):
        KittiSequence(tmp_path)


def test_scan_names_must_be_numbers(seq_dir: Path):
    (seq_dir / "velodyne" / "000002.bin").rename(seq_dir / "velodyne" / "scan.bin")
    with pytest.raises(DatasetError, match="scan.bin"):
        KittiSequence(seq_dir)


def test_truncated_scan(seq_dir: Path):
    path = seq_dir / "velodyne" / "000001.bin"
    path.write_bytes(path.read_bytes()[:-4])
    with pytest.raises(DatasetError, match="000001.bin.*multiple of 16"):
        KittiSequence(seq_dir)
    with pytest.raises(DatasetError, match="multiple of 16"):
        read_points(path)


@pytest.mark.parametrize("name", ["poses.txt", "calib.txt"])
def test_missing_text_file(seq_dir: Path, name: str):
    (seq_dir / name).unlink()
    with pytest.raises(DatasetError, match=f"missing {name}"):
        KittiSequence(seq_dir)


def test_pose_count_mismatch(seq_dir: Path):
    lines = (seq_dir / "poses.txt").read_text().splitlines()
    (seq_dir / "poses.txt").write_text("\n".join(lines[:2]) + "\n")
    with pytest.raises(DatasetError, match="poses.txt: 2 poses for 3 scans"):
        KittiSequence(seq_dir)


@pytest.mark.parametrize(
    ("text", "message"),
    [("1 2 3", "poses.txt:2: expected 12 numbers, got 3"),
     ("1 0 0 0 0 1 0 0 0 0 1 x", "poses.txt:2: not a list of numbers"),
     ("2 0 0 0 0 1 0 0 0 0 1 0", "poses.txt:2: .*non-rigid"),
     ("", "poses.txt:2: expected 12 numbers, got 0")],
)
def test_malformed_pose_line(seq_dir: Path, text: str, message: str):
    _replace_line(seq_dir / "poses.txt", 1, text)
    with pytest.raises(DatasetError, match=message):
        KittiSequence(seq_dir)


def test_missing_tr(seq_dir: Path):
    lines = (seq_dir / "calib.txt").read_text().splitlines()
    (seq_dir / "calib.txt").write_text("\n".join(lines[:4]) + "\n")
    with pytest.raises(DatasetError, match="calib.txt: no 'Tr:' line"):
        KittiSequence(seq_dir)


@pytest.mark.parametrize(
    ("text", "message"),
    [("no colon here", "calib.txt:5: expected 'KEY: numbers'"),
     ("Tr: 1 0 0 0 0 1 0 0 0 0 1", "calib.txt:5: expected 12 numbers, got 11")],
)
def test_malformed_calib_line(seq_dir: Path, text: str, message: str):
    _replace_line(seq_dir / "calib.txt", 4, text)
    with pytest.raises(DatasetError, match=message):
        KittiSequence(seq_dir)


def test_times_count_mismatch_and_malformed(seq_dir: Path):
    (seq_dir / "times.txt").write_text("0.0\n0.1\n")
    with pytest.raises(DatasetError, match="times.txt: 2 stamps for 3 scans"):
        KittiSequence(seq_dir)
    (seq_dir / "times.txt").write_text("0.0\nabc\n0.2\n")
    with pytest.raises(DatasetError, match="times.txt:2: not a list of numbers"):
        KittiSequence(seq_dir)


def test_label_length_mismatch(seq_dir: Path):
    path = seq_dir / "labels" / "000001.label"
    path.write_bytes(path.read_bytes()[:-8])
    with pytest.raises(DatasetError, match="000001.label: .* labels for .* points"):
        KittiSequence(seq_dir)
    n_points = len(read_points(seq_dir / "velodyne" / "000001.bin"))
    with pytest.raises(DatasetError, match=f"{n_points - 2} labels for {n_points} points"):
        read_labels(path, n_points)


def test_missing_label_file(seq_dir: Path):
    (seq_dir / "labels" / "000002.label").unlink()
    with pytest.raises(DatasetError, match="no label file for 1 scans.*000002.label"):
        KittiSequence(seq_dir)


def test_write_sequence_errors(tmp_path: Path):
    rng = np.random.default_rng(4)
    frames = _frames(rng, 2)
    with pytest.raises(DatasetError, match="2 times for 1 frames"):
        write_sequence(tmp_path / "a", frames[:1], [0.0, 0.1])
    with pytest.raises(DatasetError, match="already holds scans"):
        write_sequence(tmp_path / "a", frames, [0.0, 0.1])
    mixed = [frames[0], (frames[1][0], None, frames[1][2])]
    with pytest.raises(DatasetError, match="every frame or for none"):
        write_sequence(tmp_path / "b", mixed, [0.0, 0.1])
    with pytest.raises(DatasetError, match=r"frame 0: points must have shape"):
        write_sequence(tmp_path / "c", [(np.zeros((4, 5)), None, np.eye(4))], [0.0])
    with pytest.raises(DatasetError, match="frame 0: labels must be integers"):
        write_sequence(tmp_path / "d", [(np.zeros((4, 4)), np.zeros(3, np.uint32), np.eye(4))],
                       [0.0])
    with pytest.raises(DatasetError, match="frame 0: .*non-rigid"):
        write_sequence(tmp_path / "e", [(np.zeros((4, 4)), None, np.diag([2.0, 1, 1, 1]))], [0.0])


# ---------------------------------------------------------------- real data


@pytest.mark.skipif(not SEQ00.is_dir(), reason="shared KITTI seq 00 frames not present")
def test_real_kitti_seq00_poses_in_lidar_frame():
    seq = KittiSequence(SEQ00)
    assert len(seq) == 10 and not seq.has_labels and seq.stamps_from_file
    np.testing.assert_allclose(seq.poses[0], np.eye(4), atol=1e-9)
    steps = np.diff(seq.poses[:, :3, 3], axis=0)
    dist = np.linalg.norm(steps, axis=1)
    assert ((dist > 0.7) & (dist < 1.0)).all()
    assert (steps[:, 0] > 0.99 * dist).all()  # forward is LiDAR +x
    frame = seq.frame(9)
    assert frame.points.dtype == np.float32 and frame.points.shape[1] == 4
    assert frame.labels is None
    assert 0.9e9 < frame.stamp_ns < 1.0e9


@pytest.mark.skipif(not SPVNAS.is_dir(), reason="shared SemanticKITTI frame not present")
def test_real_frame_moving_labels():
    points = read_points(SPVNAS / "velodyne" / "000000.bin")
    raw = read_labels(SPVNAS / "labels" / "000000.label", len(points))
    mos = mos_classes(raw)
    moving = mos == 2
    # Independent count: one group per (semantic, instance) among raw ids 251..259.
    semantic, instance = raw & 0xFFFF, raw >> 16
    groups = np.unique(raw[(semantic >= 251) & (semantic <= 259)], return_counts=True)[1]
    assert moving.sum() == groups.sum() == 1128
    assert sorted(groups.tolist()) == sorted([433, 171, 386, 70, 13, 55])
    assert set(np.unique(semantic[moving]).tolist()) == {252, 254}
    assert set(np.unique(instance[moving]).tolist()) == {1, 2, 3}
    assert (mos == 0).sum() == ((semantic == 0) | (semantic == 1)).sum() > 0


def test_interrupted_predictions_leave_nothing(tmp_path):
    root = tmp_path / "pred"
    with pytest.raises(KeyboardInterrupt), prediction_folder(root, "00") as tmp_root:
        write_predictions(tmp_root, "00", 0, np.zeros(3, dtype=np.uint8))
        raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []
    with prediction_folder(root, "00") as tmp_root:
        write_predictions(tmp_root, "00", 0, np.zeros(3, dtype=np.uint8))
    assert [p.name for p in (root / "sequences" / "00").iterdir()] == ["predictions"]
    assert [p.name for p in (root / "sequences" / "00" / "predictions").iterdir()] == [
        "000000.label"]
