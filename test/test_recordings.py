"""Readers of the real recordings (motionbev_core.io.recordings)."""

from pathlib import Path

import numpy as np
import pytest

from motionbev_core.errors import DatasetError
from motionbev_core.io.recordings import (
    RECORDINGS,
    azimuth_rings,
    default_data_root,
    load_recording,
    read_kitti_sequence,
)
from motionbev_core.io.semantickitti import mos_classes


def _rings(n_rings: int, per_ring: int) -> np.ndarray:
    """Points of n_rings counter-clockwise rings, one after another, starting at -pi."""
    phi = np.tile(np.linspace(-np.pi + 1e-3, np.pi - 1e-3, per_ring), n_rings)
    return np.stack([np.cos(phi), np.sin(phi), np.zeros_like(phi)], axis=1).astype(np.float32)


def test_azimuth_rings_counts_wraps_and_ignores_seam_noise():
    xyz = _rings(5, 300)
    ring = azimuth_rings(xyz)
    assert ring.tolist() == np.repeat(np.arange(5), 300).tolist()
    # a few points jittering across the seam right after a wrap do not start a new ring
    xyz[301] = [np.cos(np.pi - 1e-4), np.sin(np.pi - 1e-4), 0]
    assert azimuth_rings(xyz).max() == 4


def test_single_frame_folder_reads_points_labels_and_no_pose(tmp_path: Path):
    (tmp_path / "velodyne").mkdir()
    (tmp_path / "labels").mkdir()
    points = np.concatenate([_rings(2, 200), np.full((400, 1), 0.5, np.float32)], axis=1)
    points.tofile(tmp_path / "velodyne" / "000000.bin")
    labels = np.where(np.arange(400) < 10, 252, 40).astype(np.uint32)
    labels.tofile(tmp_path / "labels" / "000000.label")
    rec = read_kitti_sequence(tmp_path, "one")
    assert len(rec.scans) == 1 and not rec.has_poses and rec.has_labels
    scan = rec.scans[0]
    assert scan.xyz.shape == (400, 3) and np.allclose(scan.intensity, 0.5)
    assert scan.fields["ring"].max() == 1 and scan.time is None
    assert (rec.labels[0] == labels).all()


def test_unknown_recording_and_missing_root_are_one_line_errors(tmp_path: Path):
    with pytest.raises(DatasetError, match="unknown recording"):
        load_recording("nope", tmp_path)
    with pytest.raises(DatasetError, match="no shared data folder"):
        load_recording("kitti-00", tmp_path / "absent")


# ---------------------------------------------------------------- the shared recordings

# name: (scans, min points of a full scan, rings, poses, labels)
EXPECTED = {
    "kitti-00": (10, 120_000, 65, True, False),
    "kitti-single": (1, 123_389, 65, False, True),
    "ouster-os1-128": (3, 107_000, 128, True, False),
    "velodyne-vlp16": (4, 14_800, 15, False, False),
    "velodyne-vls128": (4, 209_000, 127, False, False),
    "ouster-os1-64-mcap": (2, 45_700, 64, False, False),
}


@pytest.fixture(scope="module")
def data_root() -> Path:
    root = default_data_root()
    if not root.is_dir():
        pytest.skip("shared/data is absent")
    return root


def test_every_recording_is_listed():
    assert set(EXPECTED) == set(RECORDINGS)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_recording_loads_as_scans(data_root: Path, name: str):
    n_scans, min_points, n_rings, poses, labels = EXPECTED[name]
    rec = load_recording(name, data_root)
    assert len(rec.scans) == n_scans == len(rec.labels)
    assert rec.has_poses is poses and rec.has_labels is labels
    stamps = [s.stamp_ns for s in rec.scans]
    assert all(0.05e9 < b - a < 0.15e9 for a, b in zip(stamps, stamps[1:], strict=False))
    last = rec.scans[-1]
    assert last.finite.sum() >= min_points
    assert len(np.unique(last.fields["ring"][last.finite])) == n_rings
    assert last.intensity is not None and np.isfinite(last.intensity).all()
    if last.time is not None:
        assert 0.09 < np.nanmax(last.time) < 0.11
    if poses:
        assert np.allclose(rec.scans[0].pose, np.eye(4))
        step = np.linalg.norm(rec.scans[1].pose[:3, 3])
        assert 0.2 < step < 1.0     # the sensor moves (KITTI 0.86 m, Ouster 0.25 m a scan)


def test_single_frame_has_moving_car_and_person_labels(data_root: Path):
    rec = load_recording("kitti-single", data_root)
    raw = rec.labels[0] & 0xFFFF
    assert (raw == 252).sum() == 433 + 171 + 386 and (raw == 254).sum() == 70 + 13 + 55
    assert (mos_classes(rec.labels[0]) == 2).sum() == (raw >= 251).sum()
