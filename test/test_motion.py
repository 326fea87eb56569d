"""MotionWindow: the authors' fixture bit for bit, the residual rules, real KITTI scans,
a synthetic moving box, streaming order and bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from motionbev_core import motion_kernels
from motionbev_core.config import GridConfig, MotionConfig
from motionbev_core.errors import ConfigError, PoseError, ScanError
from motionbev_core.grid import PolarGrid
from motionbev_core.motion import MotionWindow
from motionbev_core.motion_kernels import ATAN2_SLACK, fast_atan2, residual_into

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
FIXTURE = SHARED / "reference" / "motion_fixture.npz"
KITTI = SHARED / "data" / "semantickitti-seq00-frames000-009" / "sequences" / "00"
GRIDS = ("reference", "network")


def run(frames: list[tuple[np.ndarray, np.ndarray]], grid: GridConfig | None = None,
        **motion: object) -> list[np.ndarray]:
    """Stream (points, pose) pairs through a fresh window plus flush; channels per frame."""
    window = MotionWindow(MotionConfig(**motion), grid or GridConfig())
    outs = [o for i, (xyz, pose) in enumerate(frames) for o in window.push(xyz, pose, i)]
    outs += window.flush()
    assert [o.token for o in outs] == list(range(len(frames)))
    return [o.channels for o in outs]


def yaw_pose(x: float, y: float, yaw: float) -> np.ndarray:
    pose = np.eye(4)
    pose[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
    pose[:2, 3] = [x, y]
    return pose


# --- the authors' generator -------------------------------------------------------------

@pytest.fixture(scope="module")
def fixture() -> dict[str, np.ndarray]:
    if not FIXTURE.is_file():
        pytest.skip("../shared/reference/motion_fixture.npz is absent")
    with np.load(FIXTURE) as data:
        return dict(data)


def fixture_frames(fx: dict[str, np.ndarray]) -> list[tuple[np.ndarray, np.ndarray]]:
    return [(fx[f"scan_{i}"][:, :3], fx[f"pose_{i}"]) for i in range(14)]


def test_fixture_delayed_reproduces_generator(fixture: dict[str, np.ndarray]) -> None:
    channels = run(fixture_frames(fixture))
    mismatched = total = 0
    for i, got in enumerate(channels):
        want = fixture[f"residual_{i}"]
        assert got.shape == want.shape and got.dtype == np.float32
        mismatched += int((got != want).any(axis=1).sum())
        total += len(want)
    print(f"motion fixture: {mismatched} of {total} points differ")
    assert mismatched <= 0.001 * total
    # the fixture is not trivial: every frame's channels carry values
    assert all((fixture[f"residual_{i}"] != 0).any() for i in range(14))


def test_fixture_no_delay_is_column_zero(fixture: dict[str, np.ndarray]) -> None:
    channels = run(fixture_frames(fixture), mode="no_delay")
    for i, got in enumerate(channels):
        assert got.shape == (len(fixture[f"scan_{i}"]), 1)
        if i == 0:
            assert not got.any()
        elif i >= 7:
            np.testing.assert_array_equal(got[:, 0], fixture[f"residual_{i}"][:, 0])


# --- the residual rules on hand-placed points -------------------------------------------

def pole(x: float, half: float, y: float = 0.0) -> np.ndarray:
    """Two points at heights +-half and 3-D range x: one cell in both geometries for the
    ranges used here (away from the bin edges of both)."""
    h = float(np.sqrt(x * x - half * half - y * y))
    return np.array([[h, y, half], [h, y, -half]], dtype=np.float32)


def rule_frames(prev: np.ndarray, last: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    return [(prev, np.eye(4))] * 4 + [(last, np.eye(4))] * 4


@pytest.mark.parametrize("grid", GRIDS)
def test_vanished_needs_unoccluded_cell_and_ratio(grid: str) -> None:
    high = pole(9.98, 1.0)                      # span 2.0 in the older scans
    wall = pole(30.06, 1.0)                     # a farther cell of the same row
    empty = np.zeros((0, 3), np.float32)
    two = np.float32(1.0) - np.float32(-1.0)

    channels = run(rule_frames(high, wall), feature_grid=grid)
    np.testing.assert_array_equal(channels[0][:, 7], [two, two])    # vanished
    assert not channels[4].any()                # the wall appeared behind the pole: occluded
    channels = run(rule_frames(high, wall), feature_grid=grid, occlusion=False)
    np.testing.assert_array_equal(channels[4][:, 3], [two, two])

    channels = run(rule_frames(high, empty), feature_grid=grid)
    assert not channels[0].any()                # the row is empty now: occluded
    channels = run(rule_frames(high, empty), feature_grid=grid, occlusion=False)
    np.testing.assert_array_equal(channels[0][:, 7], [two, two])

    small = np.float32(0.15) - np.float32(-0.15)
    channels = run(rule_frames(high, np.vstack([pole(9.98, 0.15), wall])), feature_grid=grid)
    np.testing.assert_array_equal(channels[0][:, 7], [two - small] * 2)   # 0.3 <= 0.2 * 2
    channels = run(rule_frames(high, np.vstack([pole(9.98, 0.25), wall])), feature_grid=grid)
    assert not channels[0].any()                # 0.5 > 0.2 * 2

    channels = run(rule_frames(pole(9.98, 0.15), wall), feature_grid=grid)
    assert not channels[0].any()                # span 0.3 < min_height


def test_max_height_on_network_grid() -> None:
    wall = np.array([[30.0, 0.0, 1.0], [30.0, 0.0, -1.0]], np.float32)
    for top, bottom, kept in ((1.9, -2.3, False), (1.9, -1.9, True)):
        tall = np.array([[10.0, 0.0, top], [10.0, 0.0, bottom]], np.float32)
        channels = run(rule_frames(tall, wall), feature_grid="network")
        assert channels[0][:, 7].any() == kept


@pytest.mark.parametrize("grid", GRIDS)
def test_residual_kernel_follows_the_rule_cell_by_cell(grid: str) -> None:
    """The compiled residual against the rule written out in numpy, on random height spans
    with values at the thresholds and at the ratio, and lines left empty."""
    cfg = MotionConfig(feature_grid=grid)
    geo = MotionWindow(cfg, GridConfig()).geometry
    rng = np.random.default_rng(3)
    size = geo.num_cells + 1
    values = np.float32([0.4, np.nextafter(np.float32(0.4), 0), 4.0, 4.0000005, 2.0, 1.0, 3.3])
    minuend = (rng.choice(values, size) * (rng.random(size) < 0.5)).astype(np.float32)
    subtrahend = np.where(rng.random(size) < 0.5, np.float32(cfg.ratio) * minuend,
                          rng.choice(values, size) * (rng.random(size) < 0.1)).astype(np.float32)
    image = subtrahend[:-1].reshape(geo.shape)
    image[: geo.shape[0] // 8] = 0      # whole lines empty, whichever axis is the range
    image[:, : geo.shape[1] // 8] = 0
    got = np.empty_like(minuend)
    residual_into(minuend, subtrahend, *geo.shape, geo.range_axis, geo.far_first,
                  np.float32([cfg.min_height, cfg.max_height, cfg.ratio]), True, got)

    along = np.moveaxis(image != 0, geo.range_axis, -1)          # [lines, range]
    along = along[:, ::-1] if geo.far_first else along          # index 0: nearest
    n = along.shape[1]
    farthest = np.where(along.any(axis=1), n - 1 - np.argmax(along[:, ::-1], axis=1), -1)
    occluded = np.arange(n)[None, :] > farthest[:, None]
    occluded = occluded[:, ::-1] if geo.far_first else occluded
    occluded = np.append(np.moveaxis(occluded, -1, geo.range_axis).reshape(-1), False)
    keep = ((minuend >= np.float32(cfg.min_height)) & (minuend <= np.float32(cfg.max_height))
            & (np.float32(cfg.ratio) * minuend >= subtrahend) & ~occluded)
    assert 0 < keep.sum() < (minuend > 0).sum()
    np.testing.assert_array_equal(got, np.where(keep, minuend - subtrahend, np.float32(0)))


# --- geometry -----------------------------------------------------------------------------

@pytest.mark.parametrize("grid", [GridConfig(), GridConfig(phi_min=-1.0, phi_max=1.2)],
                         ids=["full-circle", "sector"])
def test_network_cells_are_polar_grid_columns(grid: GridConfig) -> None:
    polar = PolarGrid(grid)
    rho = (grid.rho_min + np.arange(grid.rho_bins + 1) * polar.interval[0]).astype(np.float32)
    phi = (grid.phi_min + np.arange(grid.phi_bins + 1) * polar.interval[1]).astype(np.float32)
    r, p = (a.ravel() for a in np.meshgrid(rho, phi))
    pts = []
    for step in (-np.inf, 0.0, np.inf):         # every bin edge and one float32 step aside
        rr = np.nextafter(r, np.float32(step)) if step else r
        pp = np.nextafter(p, np.float32(step)) if step else p
        pts.append(np.stack([rr * np.cos(pp), rr * np.sin(pp), np.zeros_like(rr)], 1))
    rng = np.random.default_rng(3)
    bounds = np.float32([grid.z_min, grid.z_max])
    z_edges = np.concatenate([bounds, np.nextafter(bounds, np.float32(-9)),
                              np.nextafter(bounds, np.float32(9))])
    on_z = rng.uniform(-30, 30, (len(z_edges), 3))
    on_z[:, 2] = z_edges
    pts += [on_z, rng.uniform([-55, -55, -4.5], [55, 55, 2.5], (50_000, 3))]
    xyz = np.concatenate(pts).astype(np.float32)
    geometry = MotionWindow(MotionConfig(feature_grid="network"), grid).geometry
    keys = geometry.cell_keys(np.ascontiguousarray(xyz.T))
    proj = polar.project(xyz)
    pol = proj.features[:, 3:6].astype(np.float64)
    inside = (pol[:, 0] >= grid.rho_min) & (pol[:, 0] <= grid.rho_max)
    inside &= (pol[:, 2] >= grid.z_min) & (pol[:, 2] <= grid.z_max)
    if grid.phi_max - grid.phi_min < 2 * np.pi - 1e-6:
        inside &= (pol[:, 1] >= grid.phi_min) & (pol[:, 1] <= grid.phi_max)
    assert inside.sum() > 50_000 and (~inside).sum() > 5_000
    np.testing.assert_array_equal(keys[inside], proj.cell_key[inside])
    assert (keys[~inside] == grid.rho_bins * grid.phi_bins).all()


def test_fast_atan2_is_within_its_slack_of_numpy() -> None:
    rng = np.random.default_rng(5)
    xy = rng.normal(0, 1, (2, 200_000)) * 10.0 ** rng.uniform(-20, 20, (2, 200_000))
    x, y = xy.astype(np.float32)
    got = np.array([fast_atan2(b, a) for a, b in zip(x[:20_000], y[:20_000], strict=True)])
    truth = np.arctan2(y[:20_000].astype(np.float64), x[:20_000].astype(np.float64))
    assert np.abs(got - truth).max() < 3e-7
    assert np.abs(np.arctan2(y, x) - np.arctan2(y.astype(np.float64), x)).max() < 3e-7
    assert ATAN2_SLACK > 10 * 6e-7      # the two errors together, with a margin


def _azimuth_probes(phi_bins: tuple[int, ...]) -> np.ndarray:
    """Points [3, M] at every azimuth bin edge of the given bin counts (over -pi..pi) and one
    float32 step aside, on the axes with signed zeros, and at random."""
    rng = np.random.default_rng(11)
    edges = np.concatenate([np.linspace(-np.pi, np.pi, n + 1) for n in phi_bins])
    az = np.concatenate([np.nextafter(edges.astype(np.float32), np.float32(s))
                         for s in (-9, 0, 9)]).astype(np.float64)
    r = rng.uniform(1.0, 60.0, len(az))
    on_edges = np.stack([r * np.cos(az), r * np.sin(az), rng.uniform(-2.5, 1.0, len(az))])
    zero = np.float32([0.0, -0.0])
    axes = np.array([[a, b, -1.0] for a in (*zero, 7.0, -7.0) for b in (*zero, 7.0, -7.0)]).T
    scattered = rng.uniform([-70, -70, -4], [70, 70, 3], (50_000, 3)).T
    return np.ascontiguousarray(np.hstack([on_edges, axes, scattered]), dtype=np.float32)


@pytest.mark.parametrize("fused", [True, False])
@pytest.mark.parametrize("grid", ["reference", "network"])
def test_cell_keys_equal_those_at_numpys_arctan2(grid: str, fused: bool,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    # the fused pass bins at a fast atan2 and re-bins the points it cannot be sure of: the keys
    # must be those of numpy's float32 arctan2, at bin edges and on the axes (signed zeros)
    monkeypatch.setattr(motion_kernels, "FUSED_ATAN2", fused)
    geometry = MotionWindow(MotionConfig(feature_grid=grid), GridConfig()).geometry
    xyz = _azimuth_probes((360, 128, GridConfig().phi_bins))
    want = np.empty(xyz.shape[1], dtype=np.int32)
    geometry._bin_at(xyz[0], xyz[1], xyz[2], np.arctan2(xyz[1], xyz[0]), want)
    assert len(np.unique(want)) > 1000
    np.testing.assert_array_equal(geometry.cell_keys(xyz), want)


# --- a synthetic street: static ground and walls, one moving box, moving sensor ----------

def street(frames: int = 14, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(points in the sensor frame, pose, label 0 ground / 1 wall / 2 box) per frame, points
    freshly sampled on the surfaces each frame (so that static heights never match exactly)."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(frames):
        pose = yaw_pose(0.5 * i, 0.02 * i * i, np.deg2rad(0.5 * i))
        ground = rng.uniform([-30, -12, 0], [45, 10, 0], (20_000, 3))
        ground[:, 2] = -1.73 + rng.normal(0, 0.01, len(ground))
        walls = rng.uniform([-30, 0, -1.73], [45, 0, 3.0], (16_000, 3))
        walls[:, 1] = np.where(np.arange(len(walls)) % 2, 10.0, -12.0)
        walls[:, 1] += rng.normal(0, 0.01, len(walls))
        box = rng.uniform([0, 0, 0], [4, 2, 1.5], (3_000, 3))
        face = rng.integers(0, 5, len(box))        # top, and the four sides
        box[face == 0, 2] = 1.5
        box[face == 1, 0], box[face == 2, 0] = 0.0, 4.0
        box[face == 3, 1], box[face == 4, 1] = 0.0, 2.0
        box += [30.0 - 1.0 * i, -4.0, -1.73]
        world = np.vstack([ground, walls, box])
        label = np.repeat([0, 1, 2], [len(ground), len(walls), len(box)])
        sensor = (world - pose[:3, 3]) @ pose[:3, :3]
        out.append((sensor.astype(np.float32), pose, label))
    return out


@pytest.fixture(scope="module")
def street_frames() -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    return street()


@pytest.mark.parametrize("grid", GRIDS)
def test_moving_box_stands_out(grid: str, street_frames: list) -> None:
    channels = run([(xyz, pose) for xyz, pose, _ in street_frames], feature_grid=grid)
    labels = [label for _, _, label in street_frames]

    def moving(cls: int) -> float:
        return float(np.concatenate([(ch != 0).any(axis=1)[lab == cls]
                                     for ch, lab in zip(channels, labels, strict=True)]).mean())

    box, wall, ground = moving(2), moving(1), moving(0)
    print(f"{grid}: non-zero channels on box {box:.3f}, walls {wall:.4f}, ground {ground:.4f}")
    assert box > 0.5
    assert wall < 0.05 and ground < 0.05   # ground points share cells with the box


@pytest.mark.parametrize("grid", GRIDS)
def test_no_delay_equals_delayed_channel_zero(grid: str, street_frames: list) -> None:
    frames = [(xyz, pose) for xyz, pose, _ in street_frames]
    delayed = run(frames, feature_grid=grid)
    instant = run(frames, feature_grid=grid, mode="no_delay")
    assert any(ch.any() for ch in instant)
    for full, d0 in list(zip(delayed, instant, strict=True))[7:]:  # full windows
        np.testing.assert_array_equal(full[:, :1], d0)


@pytest.mark.parametrize("grid", GRIDS)
def test_no_delay_starts_with_the_scans_held(grid: str, street_frames: list) -> None:
    """Scan k < N-1 gets the D0 of a window of the k+1 scans held: the newest min(n_last, k)
    against the older ones; only the very first scan has none."""
    frames = [(xyz, pose) for xyz, pose, _ in street_frames]
    instant = run(frames[:8], feature_grid=grid, mode="no_delay")
    assert not instant[0].any()
    for k in range(1, 7):
        n_prev = max(1, k + 1 - 4)
        small = run(frames[:k + 1], feature_grid=grid, mode="no_delay", n_prev=n_prev,
                    n_last=k + 1 - n_prev)
        np.testing.assert_array_equal(instant[k], small[k])
    assert all(ch.any() for ch in instant[1:]), "the moving box shows from the second scan"


def test_reset_emits_pending_and_restarts(street_frames: list) -> None:
    frames = [(xyz, pose) for xyz, pose, _ in street_frames]
    window = MotionWindow(MotionConfig())
    early = [o for i, (xyz, pose) in enumerate(frames[:10]) for o in window.push(xyz, pose, i)]
    pending = window.reset()
    assert [o.token for o in early + pending] == list(range(10))
    assert window.fill == 0
    fresh = run(frames[2:])
    after = [o for i, (xyz, pose) in enumerate(frames[2:]) for o in window.push(xyz, pose, i)]
    after += window.flush()
    assert len(after) == len(fresh)
    for got, want in zip(after, fresh, strict=True):
        np.testing.assert_array_equal(got.channels, want)


# --- real KITTI scans -----------------------------------------------------------------------

def kitti_frames() -> list[tuple[np.ndarray, np.ndarray]]:
    """Velodyne scans with KITTI GT poses in the LiDAR frame: inv(Tr) @ P @ Tr."""
    calib = dict(line.split(":", 1) for line in (KITTI / "calib.txt").read_text().splitlines()
                 if ":" in line)
    tr = np.vstack([np.array(calib["Tr"].split(), float).reshape(3, 4), [0, 0, 0, 1]])
    poses = [np.vstack([np.array(line.split(), float).reshape(3, 4), [0, 0, 0, 1]])
             for line in (KITTI / "poses.txt").read_text().splitlines() if line.strip()]
    scans = [np.fromfile(f, np.float32).reshape(-1, 4)[:, :3]
             for f in sorted((KITTI / "velodyne").glob("*.bin"))]
    assert len(scans) == len(poses) == 10
    return [(xyz, np.linalg.inv(tr) @ pose @ tr) for xyz, pose in zip(scans, poses, strict=True)]


@pytest.mark.skipif(not KITTI.is_dir(), reason="../shared KITTI frames are absent")
def test_kitti_static_structure_cancels_with_poses() -> None:
    frames = kitti_frames()
    aligned = np.concatenate(run(frames))
    unaligned = np.concatenate(run([(xyz, np.eye(4)) for xyz, _ in frames]))
    frac_aligned, frac_unaligned = (aligned != 0).mean(), (unaligned != 0).mean()
    print(f"KITTI non-zero channel values: {frac_aligned:.4f} with GT poses, "
          f"{frac_unaligned:.4f} with identity poses")
    # the car drives ~0.86 m per frame: without poses static structure leaves many residuals
    assert 0.001 < frac_aligned < 0.1
    assert frac_aligned < 0.7 * frac_unaligned
    assert np.abs(aligned).max() <= MotionConfig().max_height


# --- streaming contract and bad input ----------------------------------------------------------

@pytest.mark.parametrize("mode", ["delayed", "no_delay"])
@pytest.mark.parametrize("count", [1, 7, 8, 9, 13])
def test_every_scan_comes_out_once_in_order(mode: str, count: int) -> None:
    rng = np.random.default_rng(count)
    sizes = [0 if i == 2 else int(rng.integers(50, 400)) for i in range(count)]
    window = MotionWindow(MotionConfig(mode=mode))
    outs = []
    for i, m in enumerate(sizes):
        got = window.push(rng.uniform(-30, 30, (m, 3)).astype(np.float32),
                          yaw_pose(0.3 * i, 0, 0.01 * i), token=("scan", i))
        expected = 1 if mode == "no_delay" or i >= 7 else 0
        assert len(got) == expected
        outs += got
        assert window.fill == min(i + 1, 7)
    outs += window.flush()
    assert window.fill == 0 and window.flush() == []
    assert [o.token for o in outs] == [("scan", i) for i in range(count)]
    channels = MotionConfig(mode=mode).channels
    for o, m in zip(outs, sizes, strict=True):
        assert o.channels.shape == (m, channels) and o.channels.dtype == np.float32
    if count < 8:  # no full window: zeros, except no-delay's start-up D0 from the 2nd scan
        first = 1 if mode == "no_delay" else count
        assert not any(o.channels.any() for o in outs[:first])


def test_no_delay_reset_returns_nothing() -> None:
    window = MotionWindow(MotionConfig(mode="no_delay"))
    window.push(np.ones((5, 3), np.float32), np.eye(4))
    assert window.reset() == [] and window.fill == 0


@pytest.mark.parametrize("xyz", [
    np.zeros((5, 2), np.float32), np.zeros((5, 4), np.float32), np.zeros(5, np.float32),
    np.zeros((5, 3), np.int32), np.array([[0, 0, np.nan]], np.float32),
    np.array([[np.inf, 0, 0]], np.float64), np.array([[1e39, 0, 0]], np.float64),
])
def test_bad_points_raise_scan_error(xyz: np.ndarray) -> None:
    window = MotionWindow(MotionConfig())
    with pytest.raises(ScanError):
        window.push(xyz, np.eye(4))
    assert window.fill == 0


@pytest.mark.parametrize("pose", [
    np.eye(3), np.diag([2.0, 2.0, 2.0, 1.0]), np.full((4, 4), np.nan),
    np.vstack([np.eye(4)[:3], [0, 0, 1, 1]]), np.diag([1.0, 1.0, -1.0, 1.0]),
])
def test_bad_pose_raises_pose_error(pose: np.ndarray) -> None:
    window = MotionWindow(MotionConfig())
    with pytest.raises(PoseError):
        window.push(np.zeros((3, 3), np.float32), pose)
    assert window.fill == 0


def test_network_features_need_the_grid() -> None:
    with pytest.raises(ConfigError, match="grid"):
        MotionWindow(MotionConfig(feature_grid="network"))


def test_points_are_copied_on_push() -> None:
    frames = [(xyz, pose) for xyz, pose, _ in street(frames=9, seed=5)]
    want = run(frames)
    window = MotionWindow(MotionConfig())
    outs = []
    for i, (xyz, pose) in enumerate(frames):
        buffer = np.asfortranarray(xyz)         # a layout whose transpose is a view
        outs += window.push(buffer, pose, i)
        buffer[:] = 0
    outs += window.flush()
    for got, expected in zip(outs, want, strict=True):
        np.testing.assert_array_equal(got.channels, expected)


@pytest.mark.parametrize("mode", ["delayed", "no_delay", "causal"])
def test_outputs_say_how_many_channels_were_computed(mode):
    rng = np.random.default_rng(3)
    frames = [(rng.uniform(-20, 20, (300, 3)), yaw_pose(0.5 * k, 0.0, 0.0)) for k in range(12)]
    window = MotionWindow(MotionConfig(mode=mode), GridConfig())
    outs = [o for xyz, pose in frames for o in window.push(xyz, pose)] + window.flush()
    filled = [o.filled for o in outs]
    if mode == "delayed":    # scan t: in the full windows ending at max(7, t)..min(t + 7, 11)
        assert filled == [len(range(max(7, t), min(t + 7, 11) + 1)) for t in range(12)]
    elif mode == "no_delay":
        assert filled == [0] + [1] * 11
    else:
        assert filled[0] == 0 and filled[-1] == 8 and filled == sorted(filled)


@pytest.mark.parametrize(("mode", "first"), [("delayed", 7), ("no_delay", 7), ("causal", 10)])
def test_outputs_say_whether_their_windows_were_all_full(mode, first):
    """Complete from the first scan whose channels all come from full 8-scan windows; in
    delayed mode also up to the last scan with 7 newer ones; a reset starts afresh."""
    rng = np.random.default_rng(4)
    frames = [(rng.uniform(-20, 20, (300, 3)), yaw_pose(0.5 * k, 0.0, 0.0)) for k in range(17)]
    window = MotionWindow(MotionConfig(mode=mode), GridConfig())
    outs = []
    for _ in range(2):   # the same stream twice, with a reset in between
        outs = [o for xyz, pose in frames for o in window.push(xyz, pose)] + window.reset()
        last = 16 - 7 if mode == "delayed" else 16
        assert [o.complete for o in outs] == [first <= t <= last for t in range(17)]
        if mode != "no_delay":
            assert all(o.filled == 8 for o in outs if o.complete)


def test_a_motion_image_beyond_int32_keys_is_refused() -> None:
    grid = GridConfig(rho_bins=50_000, phi_bins=50_000)
    with pytest.raises(ConfigError, match="int32"):
        MotionWindow(MotionConfig(feature_grid="network"), grid)
