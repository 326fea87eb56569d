"""LiDAR scene simulator: labelled SemanticKITTI-style sequences of procedural streets.

``simulate_sequence`` ray-casts a sensor model (``sensors``) on a generated street
scenario (``scene``) with the depth-buffer caster (``raycast``), sweep by sweep.

Frames and time:
- Sweep k is stamped ``k * 0.1 s``; its rays fire from 0.05 s before to 0.05 s after the
  stamp. A spinning head faces +x at the stamp, as KITTI's HDL-64E does when its cameras
  are triggered; the seam is behind the vehicle.
- Each column of rays is cast with the sensor pose and the agents evaluated at its own
  firing time. Points are written in the sensor frame *at their firing time*, not
  deskewed (as KITTI scans), so a scan taken while moving is skewed: a static point
  fired dt after the stamp is off by the sensor's motion over dt.
- ``pose`` is T_world_sensor at the stamp, with world = the sensor frame of the first
  frame (so the first pose is the identity, as in KITTI).

Labels are raw SemanticKITTI ids, ``instance << 16 | semantic``; instance ids (from 1)
mark road users. An agent slower than 0.2 m/s at a ray's firing time is labelled static
(car 10, bus 13, truck 18, person 30, bicyclist 31, motorcyclist 32), else moving
(252, 257, 258, 254, 253, 255).

Measurement effects on top of the geometry: grass on terrain (returns scatter up to the grass
height, differently every scan), porous swaying foliage (``raycast``, ``scene``), and with a
``perturbed`` sensor its calibration errors, range bias and mixed pixels at depth edges.

``pose_source="kiss-icp"`` writes the poses that KISS-ICP estimates from the simulated scans
themselves (with the error real odometry has) as ``poses.txt``, and the true ones as
``poses_gt.txt``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from motionbev_core.errors import ConfigError
from motionbev_core.io.semantickitti import camera_poses, write_sequence
from motionbev_core.sim.builder import WorldOptions
from motionbev_core.sim.classes import MOVING_CLASS, MOVING_SPEED, TERRAIN
from motionbev_core.sim.raycast import Hits, Rays, Shapes, cast, wrap_angle
from motionbev_core.sim.scene import Scenario, build_scenario
from motionbev_core.sim.sensors import (
    SWEEP_PERIOD_S,
    RayFan,
    SensorModel,
    angle_error,
    get_sensor,
    intensity,
    mount_matrix,
    perturbed,
    returns,
    sweep_rays,
)

POSE_SOURCES = ("gt", "kiss-icp")
_MIXED_EDGE_M = 0.3   # depth step between neighbouring returns that makes an edge
_CAST_REACH_M = 75.0  # shapes beyond this (plus their size) are not cast: the grid ends at 50 m

# KITTI odometry seq 00 calibration, T_cam0_velo (public constant).
KITTI_TR = np.array([
    [4.276802385584e-04, -9.999672484946e-01, -8.084491683471e-03, -1.198459927713e-02],
    [-7.210626507497e-03, 8.081198471645e-03, -9.999413164504e-01, -5.403984729748e-02],
    [9.999738645903e-01, 4.859485810390e-04, -7.206933692422e-03, -2.921968648686e-01],
    [0.0, 0.0, 0.0, 1.0],
])

_MOVING_LUT = np.arange(1 << 16, dtype=np.uint32)
for _static, _moving in MOVING_CLASS.items():
    _MOVING_LUT[_static] = _moving


@dataclass
class SimFrame:
    """One simulated sweep.

    ``ring``: beam index (0 = lowest) or rosette laser; ``time``: firing time of each
    point in seconds relative to ``stamp_ns`` (-0.05 to 0.05).
    """

    points: np.ndarray   # float32 [N, 4]: x, y, z, intensity in the sensor frame
    labels: np.ndarray   # uint32 [N]: instance << 16 | raw SemanticKITTI semantic
    pose: np.ndarray     # float64 [4, 4] T_world_sensor at the stamp
    stamp_ns: int
    ring: np.ndarray     # uint16 [N]
    time: np.ndarray     # float32 [N]


def frame_rng(seed: int, index: int) -> np.random.Generator:
    """The generator of sweep ``index``'s noise (independent of the scene's)."""
    return np.random.default_rng([seed, 1, index])


def sequence_seed(seed: int, index: int) -> int:
    """Seed of sequence ``index`` in a ``simulate`` run: SeedSequence([seed, index])."""
    return int(np.random.SeedSequence([seed, index]).generate_state(1)[0])


def stamp_ns(index: int) -> int:
    """Stamp of sweep ``index``: index * 0.1 s."""
    return int(round(index * SWEEP_PERIOD_S * 1e9))


def render_sweep(scn: Scenario, sensor: SensorModel, index: int, rng: np.random.Generator,
                 stats: dict[str, int] | None = None) -> SimFrame:
    """Simulate sweep ``index`` of ``scn``; the pose is in the scenario's world frame.

    ``stats``, if given, receives the number of ray-primitive tests.
    """
    stamp = index * SWEEP_PERIOD_S
    fan = sweep_rays(sensor, stamp, rng)
    ref = sensor_pose(scn, sensor, np.array([stamp]))[0]
    rays = _world_rays(scn, sensor, fan, stamp, ref)
    hits = Hits.empty(fan.dirs.shape[:2])
    scn.grid.cast(rays, ref[:3, 3], hits)
    reach = min(sensor.max_range, _CAST_REACH_M) + 10.0
    static = _nearby(scn.static_at(stamp), ref[:3, 3], reach)
    moving = scn.agent_shapes(stamp, SWEEP_PERIOD_S / 2, ref[:3, 3], reach)
    seed = int(rng.integers(1 << 31))
    tests = cast(rays, static, hits, seed) + cast(rays, moving, hits, seed)
    if stats is not None:
        stats["tests"] = tests
    return _measure(scn, sensor, fan, hits, index, ref, rng)


def sensor_pose(scn: Scenario, sensor: SensorModel, t: np.ndarray) -> np.ndarray:
    """T_world_sensor [n, 4, 4] at times ``t``: the body pose times the sensor's mounting."""
    return scn.ego_pose(t, sensor.mount_height) @ mount_matrix(sensor)


def _world_rays(scn: Scenario, sensor: SensorModel, fan: RayFan, stamp: float,
                ref: np.ndarray) -> Rays:
    """The fan in the caster frame: each column from the sensor pose at its firing time."""
    poses = sensor_pose(scn, sensor, stamp + fan.time)
    rot = poses[:, :3, :3].astype(np.float32)
    dirs = np.asarray(sum(fan.dirs[..., j:j + 1] * rot[:, :, j] for j in range(3)))
    origin = (poses[:, :3, 3] - ref[:3, 3]).astype(np.float32)
    yaw = np.arctan2(poses[:, 1, 0], poses[:, 0, 0])
    yaw_ref = float(np.arctan2(ref[1, 0], ref[0, 0]))
    return Rays(origin, dirs, fan.time, fan.azimuth, fan.elevation, yaw_ref,
                yaw_span=float(np.abs(wrap_angle(yaw - yaw_ref)).max()),
                tilt=float(np.arccos(np.clip(poses[:, 2, 2], -1.0, 1.0)).max())
                + angle_error(sensor),
                shift=float(np.linalg.norm(origin, axis=1).max()))


def _nearby(shapes: Shapes, origin: np.ndarray, reach: float) -> Shapes:
    """Static shapes whose centre lies within ``reach`` (horizontally), in the caster frame."""
    center = shapes.center - origin
    size = np.hypot(shapes.size[:, 0], shapes.size[:, 1])
    keep = np.hypot(center[:, 0], center[:, 1]) - size < reach
    porosity = None if shapes.porosity is None else shapes.porosity[keep]
    return Shapes(shapes.kind[keep], shapes.size[keep], center[keep], shapes.yaw[keep],
                  shapes.owner[keep], porosity=porosity)


def _measure(scn: Scenario, sensor: SensorModel, fan: RayFan, hits: Hits, index: int,
             ref: np.ndarray, rng: np.random.Generator) -> SimFrame:
    """Turn the depth buffer into points: labels, intensity, noise, dropouts."""
    if sensor.mixed_pixel > 0:
        _mix_edges(hits, sensor.mixed_pixel, rng)
    hit = hits.owner >= 0
    rows, cols = np.nonzero(hit)
    owner = hits.owner[rows, cols]
    rng_m = hits.depth[rows, cols].astype(np.float64)
    semantic = scn.semantic[owner]
    cos = hits.cos[rows, cols]
    rng_m += rng.normal(0.0, sensor.range_sigma, len(rng_m))
    if sensor.range_bias:
        rng_m += np.asarray(sensor.range_bias)[fan.ring[rows, cols]]
    if scn.grass > 0:
        # Grass blades stop a ray up to the grass height above the soil: far along a grazing ray.
        terrain = semantic == TERRAIN
        lift = rng.random(int(terrain.sum())) * scn.grass
        rng_m[terrain] -= np.minimum(lift / np.maximum(cos[terrain], 0.05), 0.3 * rng_m[terrain])
    value = intensity(scn.reflectivity[owner], cos, rng, sensor.intensity_gain)
    keep = returns(sensor, rng_m, value, rng)
    rows, cols, owner, rng_m, value = rows[keep], cols[keep], owner[keep], rng_m[keep], value[keep]
    semantic = semantic[keep]

    agent = scn.agent[owner]
    is_agent = agent >= 0
    if is_agent.any():
        seen, row = np.unique(agent[is_agent], return_inverse=True)
        speeds = scn.agent_speeds(seen, index * SWEEP_PERIOD_S + fan.time)
        moving = np.zeros(len(owner), bool)
        moving[is_agent] = speeds[row, cols[is_agent]] > MOVING_SPEED
        semantic = np.where(moving, _MOVING_LUT[semantic], semantic)
    labels = (scn.instance[owner] << 16) | semantic

    xyz = fan.reported[rows, cols] * rng_m[:, None].astype(np.float32)
    points = np.concatenate([xyz, value[:, None]], axis=1).astype(np.float32)
    order = np.argsort(fan.time[cols], kind="stable") if fan.elevation is None else slice(None)
    return SimFrame(points[order], labels.astype(np.uint32)[order], ref,
                    stamp_ns(index), fan.ring[rows, cols][order],
                    fan.time[cols].astype(np.float32)[order])


def _mix_edges(hits: Hits, p: float, rng: np.random.Generator) -> None:
    """Mixed pixels: a return next to a depth edge in its row (the beam spot straddles both
    surfaces) is, with probability ``p``, moved to a range between the two; it keeps the owner
    of the surface it ends up nearer to."""
    depth = hits.depth
    for shift in (1, -1):
        nb = np.roll(depth, shift, axis=1)
        nb_owner = np.roll(hits.owner, shift, axis=1)
        with np.errstate(invalid="ignore"):
            edge = np.isfinite(depth) & np.isfinite(nb) & (np.abs(nb - depth) > _MIXED_EDGE_M)
        r, c = np.nonzero(edge & (rng.random(depth.shape) < p / 2))
        u = rng.random(len(r)).astype(np.float32)
        own, other = depth[r, c], nb[r, c]
        hits.owner[r, c] = np.where(u > 0.5, nb_owner[r, c], hits.owner[r, c])
        depth[r, c] = own + u * (other - own)


def simulate_sequence(frames: int, sensor: str = "hdl64", seed: int = 0,
                      scenario: str | None = None, perturb: bool = True,
                      world: WorldOptions = WorldOptions()) -> Iterator[SimFrame]:
    """Yield ``frames`` simulated sweeps of one scenario (same seed -> identical output).

    The scene and agents depend on ``seed``, ``scenario`` and the duration
    (``frames`` * 0.1 s), not on the sensor, so every sensor sees the same world.
    ``perturb`` draws the sensor unit (mounting, calibration errors) from ``seed``; without
    it the ideal preset is used. ``world``: the generator's switches (``build_scenario``).
    """
    if frames < 1:
        raise ConfigError(f"frames must be >= 1, got {frames}")
    model = get_sensor(sensor)
    if perturb:
        model = perturbed(model, np.random.default_rng([seed, 2]))
    scn = build_scenario(frames * SWEEP_PERIOD_S, seed, scenario, world)
    world_from_first = None
    for k in range(frames):
        frame = render_sweep(scn, model, k, frame_rng(seed, k))
        if world_from_first is None:
            world_from_first = np.linalg.inv(frame.pose)
        frame.pose = world_from_first @ frame.pose
        yield frame


def kiss_icp_poses(frames: list[SimFrame], deskew: bool = False) -> np.ndarray:
    """KISS-ICP (default settings, as the node runs it) poses [n, 4, 4] of the scans, world
    = the first scan's frame; with ``deskew`` it gets the per-point firing times."""
    from motionbev_core.poses.kiss_icp import KissIcpOdometry

    odom = KissIcpOdometry(deskew=deskew, max_threads=1)
    return np.array([odom.register(f.points[:, :3], f.time if deskew else None)
                     for f in frames])


def write_simulated_sequence(out_dir: Path | str, seq_name: str, frames: int,
                             sensor: str = "hdl64", seed: int = 0, scenario: str | None = None,
                             progress: Callable[[int], None] | None = None,
                             pose_source: str = "gt", perturb: bool = True,
                             world: WorldOptions = WorldOptions()) -> Path:
    """Write a simulated sequence to ``out_dir/seq_name`` in the SemanticKITTI layout
    (velodyne/, labels/, poses.txt in the camera frame, calib.txt with KITTI's seq-00
    ``Tr``, times.txt; with ``pose_source="kiss-icp"`` also poses_gt.txt). ``progress`` is
    called with 1 after each frame simulated; ``world``: see ``simulate_sequence``."""
    if pose_source not in POSE_SOURCES:
        raise ConfigError(f"unknown pose source {pose_source!r}; known: {', '.join(POSE_SOURCES)}")
    sim = []
    for frame in simulate_sequence(frames, sensor, seed, scenario, perturb, world):
        sim.append(frame)
        if progress is not None:
            progress(1)
    truth = np.array([f.pose for f in sim])
    poses = truth if pose_source == "gt" else kiss_icp_poses(sim)
    times = [stamp_ns(k) * 1e-9 for k in range(frames)]
    folder = write_sequence(Path(out_dir) / seq_name,
                            ((f.points, f.labels, p) for f, p in zip(sim, poses, strict=True)),
                            times, KITTI_TR)
    if pose_source != "gt":
        cam = camera_poses(truth, KITTI_TR)
        np.savetxt(folder / "poses_gt.txt", cam[:, :3, :].reshape(len(cam), 12), fmt="%.9e")
    return folder


def simulate(out: Path, sequences: int = 3, frames: int = 200, sensor: str = "hdl64",
             seed: int = 0, progress: Callable[[int], None] | None = None,
             pose_source: str = "gt") -> list[Path]:
    """Write ``sequences`` simulated sequences to ``out/sequences/00``, ``01``, ...

    Sequence i uses seed ``sequence_seed(seed, i)`` and a scenario drawn from it.
    ``progress`` is called with 1 after each frame written. Returns the folders.
    """
    if sequences < 1:
        raise ConfigError(f"sequences must be >= 1, got {sequences}")
    get_sensor(sensor)
    return [write_simulated_sequence(Path(out) / "sequences", f"{i:02d}", frames, sensor,
                                     sequence_seed(seed, i), progress=progress,
                                     pose_source=pose_source)
            for i in range(sequences)]
