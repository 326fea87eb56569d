"""Pose sources: rotation helpers, PoseInterpolator rules, KISS-ICP on synthetic and real scans."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from motionbev_core.errors import ConfigError, PoseError, PoseUnavailable, ScanError
from motionbev_core.poses.interpolate import PoseInterpolator, PoseNotYetAvailable, pose_from_msg
from motionbev_core.poses.kiss_icp import KissIcpOdometry
from motionbev_core.transforms import (
    matrix_from_quat,
    pose_from_odometry_fields,
    pose_from_xyzrpy,
    quat_from_matrix,
    slerp,
)

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
KITTI = SHARED / "data" / "semantickitti-seq00-frames000-009" / "sequences" / "00" / "velodyne"
S = 1_000_000_000


def yaw_of(pose: np.ndarray) -> float:
    return float(np.degrees(np.arctan2(pose[1, 0], pose[0, 0])))


def rotation_angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    cos = (np.trace(a[:3, :3].T @ b[:3, :3]) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


def random_rotations(n: int, seed: int = 0) -> list[np.ndarray]:
    q = np.random.default_rng(seed).normal(size=(n, 4))
    rots = [matrix_from_quat(v / np.linalg.norm(v)) for v in q]
    # rotations by ~180 degrees about each axis exercise every branch of the conversion
    return rots + [pose_from_xyzrpy(0, 0, 0, *a)[:3, :3] for a in
                   ((np.pi, 0, 0), (0, np.pi - 1e-3, 0), (0, 0, np.pi), (np.pi, 0.2, -0.1))]


# --- rotation helpers -------------------------------------------------------------------------

def test_quaternion_matrix_round_trip():
    for rot in random_rotations(50):
        q = quat_from_matrix(rot)
        assert q[3] >= 0 and np.isclose(np.linalg.norm(q), 1.0)
        np.testing.assert_allclose(matrix_from_quat(q), rot, atol=1e-9)


def test_pose_from_xyzrpy_is_rz_ry_rx():
    def elementary(axis: int, angle: float) -> np.ndarray:
        c, s = np.cos(angle), np.sin(angle)
        i, j = [k for k in range(3) if k != axis]
        r = np.eye(3)
        r[i, i], r[i, j], r[j, i], r[j, j] = c, -s, s, c
        return r if axis != 1 else r.T  # about y the sine signs are mirrored

    pose = pose_from_xyzrpy(1.0, 2.0, 3.0, 0.3, -0.2, 1.1)
    expected = elementary(2, 1.1) @ elementary(1, -0.2) @ elementary(0, 0.3)
    np.testing.assert_allclose(pose[:3, :3], expected, atol=1e-12)
    np.testing.assert_array_equal(pose[:3, 3], [1.0, 2.0, 3.0])
    np.testing.assert_allclose(pose_from_xyzrpy(0, 0, 0, 0, 0, np.pi / 2)[:2, 0], [0.0, 1.0],
                               atol=1e-12)


def test_pose_from_odometry_fields_and_messages():
    half = np.sqrt(0.5)
    pose = pose_from_odometry_fields((1, 2, 3), (0, 0, 2 * half, 2 * half))   # unnormalised
    np.testing.assert_allclose(pose, pose_from_xyzrpy(1, 2, 3, 0, 0, np.pi / 2), atol=1e-12)
    with pytest.raises(PoseError):
        pose_from_odometry_fields((0, 0, 0), (0, 0, 0, 0))
    with pytest.raises(PoseError):
        pose_from_odometry_fields((0, 0, 0), (0, 0, np.nan, 1))
    p = SimpleNamespace(position=SimpleNamespace(x=1, y=2, z=3),
                        orientation=SimpleNamespace(x=0, y=0, z=half, w=half))
    header = SimpleNamespace(stamp=SimpleNamespace(sec=4, nanosec=5))
    odometry = SimpleNamespace(header=header, pose=SimpleNamespace(pose=p))   # nav_msgs/Odometry
    pose_stamped = SimpleNamespace(header=header, pose=p)                      # PoseStamped
    for msg in (odometry, pose_stamped):
        stamp, pose = pose_from_msg(msg)
        assert stamp == 4 * S + 5
        np.testing.assert_allclose(pose, pose_from_xyzrpy(1, 2, 3, 0, 0, np.pi / 2), atol=1e-12)


def test_slerp_shorter_arc_and_extrapolation():
    q0 = quat_from_matrix(np.eye(3))
    q1 = quat_from_matrix(pose_from_xyzrpy(0, 0, 0, 0, 0, np.radians(60))[:3, :3])
    for u, deg in ((0.5, 30.0), (1.5, 90.0), (-0.5, -30.0)):
        assert np.isclose(yaw_of(matrix_from_quat(slerp(q0, q1, u))), deg)
        assert np.isclose(yaw_of(matrix_from_quat(slerp(q0, -q1, u))), deg)   # same rotation


# --- PoseInterpolator -------------------------------------------------------------------------

def test_interpolator_exact_at_samples_and_slerp_midpoint():
    interp = PoseInterpolator()
    a = pose_from_xyzrpy(0, 0, 0, 0, 0, 0)
    b = pose_from_xyzrpy(2, -4, 1, 0, 0, np.pi / 2)
    interp.add(10 * S, a)
    interp.add(10 * S + S // 10, b)
    np.testing.assert_array_equal(interp.at(10 * S)[:3, 3], a[:3, 3])
    np.testing.assert_allclose(interp.at(10 * S), a, atol=1e-12)
    np.testing.assert_allclose(interp.at(10 * S + S // 10), b, atol=1e-12)
    mid = interp.at(10 * S + S // 20)
    assert np.isclose(yaw_of(mid), 45.0)
    np.testing.assert_allclose(mid[:3, 3], [1.0, -2.0, 0.5])
    quarter = interp.at(10 * S + S // 40)
    assert np.isclose(yaw_of(quarter), 22.5)
    np.testing.assert_allclose(quarter[:3, 3], [0.5, -1.0, 0.25])


def test_interpolator_out_of_order_adds_and_replacement():
    interp = PoseInterpolator()
    for stamp, x in ((2, 2.0), (0, 0.0), (1, 1.0)):
        interp.add(stamp * S // 10, pose_from_xyzrpy(x, 0, 0, 0, 0, 0))
    assert interp.stamps_ns == [0, S // 10, 2 * S // 10]
    assert np.isclose(interp.at(S // 20)[0, 3], 0.5)
    assert np.isclose(interp.at(3 * S // 20)[0, 3], 1.5)
    interp.add(S // 10, pose_from_xyzrpy(5.0, 0, 0, 0, 0, 0))   # same stamp replaces
    assert len(interp) == 3 and np.isclose(interp.at(S // 10)[0, 3], 5.0)


def test_interpolator_unavailable_cases():
    interp = PoseInterpolator(max_gap_s=0.5, tolerance_s=0.02)
    with pytest.raises(PoseNotYetAvailable, match="no pose yet"):
        interp.at(0)
    interp.add(10 * S, np.eye(4))
    interp.add(10 * S + S // 10, pose_from_xyzrpy(1, 0, 0, 0, 0, 0))
    interp.add(11 * S + S // 10, pose_from_xyzrpy(2, 0, 0, 0, 0, 0))   # 1 s gap
    with pytest.raises(PoseUnavailable, match="older than the buffer") as older:
        interp.at(10 * S - S // 10)
    assert not isinstance(older.value, PoseNotYetAvailable)
    with pytest.raises(PoseNotYetAvailable, match="waiting for a newer pose"):
        interp.at(11 * S + S // 5)
    with pytest.raises(PoseUnavailable, match="gap of 1.000 s") as gap:
        interp.at(10 * S + S // 2)
    assert not isinstance(gap.value, PoseNotYetAvailable)


def test_interpolator_extrapolates_only_within_tolerance():
    interp = PoseInterpolator(tolerance_s=0.02)
    interp.add(0, np.eye(4))
    single = interp.at(S // 100)                                # one pose: held
    np.testing.assert_array_equal(single, np.eye(4))
    interp.add(S // 10, pose_from_xyzrpy(1, 0, 0, 0, 0, np.radians(10)))
    ahead = interp.at(S // 10 + S // 100)                       # constant velocity
    assert np.isclose(ahead[0, 3], 1.1) and np.isclose(yaw_of(ahead), 11.0)
    behind = interp.at(-S // 100)
    assert np.isclose(behind[0, 3], -0.1) and np.isclose(yaw_of(behind), -1.0)
    with pytest.raises(PoseNotYetAvailable):
        interp.at(S // 10 + S // 100, tolerance_ns=S // 200)
    with pytest.raises(PoseUnavailable):
        interp.at(-S // 20)


def test_interpolator_trims_old_poses_and_detects_restarts():
    interp = PoseInterpolator(max_age_s=2.0, max_backwards_s=1.0)
    for k in range(51):                                          # 5 s at 10 Hz
        assert interp.add(k * S // 10, pose_from_xyzrpy(k * 0.1, 0, 0, 0, 0, 0)) is False
    stamps = interp.stamps_ns
    assert stamps[-1] == 5 * S and stamps[0] == 3 * S and len(stamps) == 21
    assert np.isclose(interp.at(3 * S)[0, 3], 3.0)
    with pytest.raises(PoseUnavailable, match="older than the buffer"):
        interp.at(2 * S)
    assert interp.add(4 * S + S // 20, np.eye(4)) is False      # late but within 1 s: inserted
    assert len(interp) == 22
    assert interp.add(S, np.eye(4)) is True                     # 4 s back: restart
    assert interp.stamps_ns == [S]
    interp.clear()
    assert len(interp) == 0


def test_interpolator_applies_the_base_to_sensor_extrinsic():
    base_to_sensor = pose_from_xyzrpy(1.0, 0.0, 1.5, 0, 0, np.pi)
    interp = PoseInterpolator(base_to_sensor=base_to_sensor)
    world_base = pose_from_xyzrpy(3, 4, 0, 0, 0, np.pi / 2)
    interp.add(0, world_base)
    np.testing.assert_allclose(interp.at(0), world_base @ base_to_sensor, atol=1e-12)
    np.testing.assert_allclose(interp.at(0)[:3, 3], [3.0, 5.0, 1.5], atol=1e-12)


def test_interpolator_rejects_bad_input():
    with pytest.raises(PoseError):
        PoseInterpolator().add(0, np.diag([2.0, 1.0, 1.0, 1.0]))
    # broken odometry far beyond any map frame (interpolating it would overflow), and extrinsics
    with pytest.raises(PoseError, match=r"translation of 1.7e\+308 m is beyond 1e\+09 m"):
        PoseInterpolator().add(0, pose_from_xyzrpy(1.7e308, 0, 0, 0, 0, 0))
    with pytest.raises(PoseError, match="beyond"):
        PoseInterpolator(base_to_sensor=pose_from_xyzrpy(0, -2e9, 0, 0, 0, 0))
    interp = PoseInterpolator()   # an Earth-centred (ECEF) frame is a map frame
    interp.add(0, pose_from_xyzrpy(4.2e6, 0.17e6, 4.8e6, 0, 0, 0))
    np.testing.assert_allclose(interp.at(0)[:3, 3], [4.2e6, 0.17e6, 4.8e6])
    with pytest.raises(ConfigError):
        PoseInterpolator(max_gap_s=-1)


# --- KISS-ICP ---------------------------------------------------------------------------------

ROOM = np.array([[-30.0, 30.0], [-20.0, 20.0], [0.0, 6.0]])
PILLARS = [(-12.0, 6.0), (-4.0, -7.0), (5.0, 9.0), (14.0, -3.0), (0.0, 2.5)]


def sample_room(n: int, rng: np.random.Generator) -> np.ndarray:
    """Points on the floor, four walls and five 1x1x3 m pillars of a 60 x 40 x 6 m room."""
    (x0, x1), (y0, y1), (z0, z1) = ROOM
    u = rng.random((n, 3))
    weights = np.r_[0.4, 0.1, 0.1, 0.1, 0.1, np.full(4 * len(PILLARS), 0.2 / (4 * len(PILLARS)))]
    face = rng.choice(len(weights), n, p=weights)
    pts = np.column_stack([x0 + u[:, 0] * (x1 - x0), y0 + u[:, 1] * (y1 - y0),
                           z0 + u[:, 2] * (z1 - z0)])
    pts[face == 0, 2] = z0
    pts[face == 1, 0], pts[face == 2, 0] = x0, x1
    pts[face == 3, 1], pts[face == 4, 1] = y0, y1
    for k, (cx, cy) in enumerate(PILLARS):
        for side, (dx, dy) in enumerate(((0.0, -0.5), (0.5, 0.0), (0.0, 0.5), (-0.5, 0.0))):
            sel = face == 5 + 4 * k + side
            along = u[sel, 0] - 0.5
            pts[sel, 0] = cx + (dx if dx else along)
            pts[sel, 1] = cy + (dy if dy else along)
            pts[sel, 2] = u[sel, 2] * 3.0
    return pts


def true_poses(n: int) -> list[np.ndarray]:
    """Sensor at 1.8 m, moving 0.5 m per frame along its heading while turning 2 deg per frame."""
    poses, x, y = [], -8.0, -1.0
    for k in range(n):
        yaw = np.radians(2.0 * k)
        poses.append(pose_from_xyzrpy(x, y, 1.8, 0.0, 0.0, yaw))
        x, y = x + 0.5 * np.cos(yaw), y + 0.5 * np.sin(yaw)
    return poses


def to_sensor(world_pts: np.ndarray, pose: np.ndarray) -> np.ndarray:
    inv = np.linalg.inv(pose)
    return world_pts @ inv[:3, :3].T + inv[:3, 3]


def assert_trajectory(estimates, truth, tol_m=0.05, tol_deg=0.5):
    for est, gt in zip(estimates, truth, strict=True):
        rel = np.linalg.inv(truth[0]) @ gt
        assert np.linalg.norm(est[:3, 3] - rel[:3, 3]) < tol_m
        assert rotation_angle_deg(est, rel) < tol_deg


def test_kiss_icp_tracks_a_synthetic_room_sequence():
    rng = np.random.default_rng(0)
    odo = KissIcpOdometry(max_range=50.0, voxel_size=1.0, max_threads=1)
    truth = true_poses(11)
    estimates = []
    for pose in truth:
        pts = to_sensor(sample_room(40_000, rng), pose) + rng.normal(0, 0.01, (40_000, 3))
        pts[rng.random(len(pts)) < 0.05] = np.nan            # dropped returns
        estimates.append(odo.register(pts.astype(np.float32)))
    np.testing.assert_array_equal(estimates[0], np.eye(4))
    assert_trajectory(estimates, truth)
    assert np.linalg.norm(estimates[-1][:3, 3]) > 4.5        # it really moved ~5 m


def ramp_poses(n: int) -> list[np.ndarray]:
    """Starting from rest, accelerating to 0.6 m and 2 deg per frame (constant-velocity deskew
    is then nearly right from the first scans, which stay in kiss-icp's map)."""
    poses, x, y, yaw = [], -10.0, -1.0, 0.0
    for k in range(n):
        poses.append(pose_from_xyzrpy(x, y, 1.8, 0.0, 0.0, yaw))
        step, turn = min(0.6, 0.06 * k), np.radians(min(2.0, 0.2 * k))
        x, y, yaw = x + step * np.cos(yaw), y + step * np.sin(yaw), yaw + turn
    return poses


def spinning_scan(start: np.ndarray, end: np.ndarray, n: int, rng: np.random.Generator,
                  slices: int = 90) -> tuple[np.ndarray, np.ndarray]:
    """A spinning LiDAR's sweep from pose ``start`` to ``end``: the azimuth sector k is seen at
    time (k + 0.5) / slices from the pose at that time. Returns points and times in [0, 1]."""
    interp = PoseInterpolator(max_gap_s=10.0)
    interp.add(0, start)
    interp.add(S, end)
    world = sample_room(n, rng)
    pts, times = [], []
    for k in range(slices):
        tau = (k + 0.5) / slices
        local = to_sensor(world, interp.at(int(tau * S)))
        azimuth = np.arctan2(local[:, 1], local[:, 0]) + np.pi
        sel = np.floor(azimuth / (2 * np.pi) * slices) == k
        pts.append(local[sel])
        times.append(np.full(sel.sum(), tau))
    return np.concatenate(pts), np.concatenate(times)


def test_kiss_icp_deskews_with_per_point_times():
    rng = np.random.default_rng(1)
    truth = ramp_poses(13)
    scans = []
    for k in range(1, len(truth)):
        pts, tau = spinning_scan(truth[k - 1], truth[k], 30_000, rng)
        pts[rng.random(len(pts)) < 0.1] = np.nan               # NaN rows keep their times
        scans.append((pts, tau * 0.1 + 1234.5))                # seconds, arbitrary origin
    odo = KissIcpOdometry(max_range=50.0, voxel_size=1.0, max_threads=1)
    estimates = [odo.register(p, t) for p, t in scans]
    # Deskewed poses refer to the end of each sweep: scan k-1 ends at truth[k]. Measured: at
    # most 0.07 m / 0.24 deg with the times, 0.37 m / 1.2 deg without them.
    assert_trajectory(estimates, truth[1:], tol_m=0.15, tol_deg=0.5)
    final = np.linalg.inv(truth[1]) @ truth[-1]
    assert np.linalg.norm(estimates[-1][:3, 3] - final[:3, 3]) < 0.05


def test_kiss_icp_drops_invalid_points_together_with_their_times(monkeypatch):
    odo = KissIcpOdometry()
    rng = np.random.default_rng(3)
    pts = rng.uniform(-20, 20, (1000, 3))
    times = pts[:, 0] + 100.0                       # each time identifies its point
    pts[rng.random(1000) < 0.3] = np.nan
    pts[:50] = 0.0                                  # 'no return' rows, a sector of them
    times[-40:] = np.nan                            # points with no time are dropped too
    seen = {}

    def spy(frame, timestamps):
        seen.update(frame=frame, timestamps=timestamps)

    monkeypatch.setattr(odo._icp, "register_frame", spy)
    odo.register(pts.astype(np.float32), times)
    keep = np.isfinite(pts).all(axis=1) & np.isfinite(times)
    keep[:50] = False
    assert len(seen["frame"]) == keep.sum() == len(seen["timestamps"])
    np.testing.assert_allclose(seen["timestamps"], seen["frame"][:, 0] + 100.0, rtol=1e-6)


def test_kiss_icp_input_checks_and_degenerate_times():
    odo = KissIcpOdometry()
    pts = np.random.default_rng(2).uniform(-20, 20, (2000, 3))
    with pytest.raises(ScanError, match="timestamps for"):
        odo.register(pts, np.zeros(5))
    with pytest.raises(ScanError, match="shape"):
        odo.register(pts[:, :2])
    with pytest.raises(ScanError, match="valid point"):
        odo.register(np.full((10, 3), np.nan))
    with pytest.raises(ScanError, match="valid point"):
        odo.register(np.zeros((10, 3)))
    # a zero time span would abort the process inside kiss-icp; it must be a plain scan
    np.testing.assert_array_equal(odo.register(pts, np.zeros(len(pts))), np.eye(4))
    with pytest.raises(ScanError, match="valid point") as no_time:  # no point has a time
        odo.register(pts, np.full(len(pts), np.nan))
    assert "the scan's 2000 valid points all have a NaN or Inf time" in str(no_time.value)
    odo.reset()
    np.testing.assert_array_equal(odo.pose, np.eye(4))
    with pytest.raises(ConfigError):
        KissIcpOdometry(max_range=1.0, min_range=2.0)


@pytest.mark.skipif(not KITTI.exists(), reason="shared KITTI frames not present")
def test_kiss_icp_on_real_kitti_frames():
    scans = [np.fromfile(f, dtype=np.float32).reshape(-1, 4)[:, :3]
             for f in sorted(KITTI.glob("*.bin"))]
    assert len(scans) == 10
    odo = KissIcpOdometry(max_threads=1)
    poses = [odo.register(s) for s in scans]
    steps = np.array([np.linalg.inv(a) @ b for a, b in zip(poses, poses[1:], strict=False)])
    forward = steps[:, 0, 3]
    # README: apparent motion 0.67-0.87 m/frame (GT 0.86), driving straight ahead
    assert np.all((forward > 0.6) & (forward < 0.95))
    assert np.all(np.abs(steps[:, 1, 3]) < 0.1) and np.all(np.abs(steps[:, 2, 3]) < 0.1)
    assert abs(poses[-1][1, 3]) < 0.5 and abs(poses[-1][2, 3]) < 0.3
    assert abs(yaw_of(poses[-1])) < 5.0
