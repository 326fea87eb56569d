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
mark cars, cyclists and people. An agent slower than 0.2 m/s at a ray's firing time is
labelled static (car 10, bicyclist 31, person 30), else moving (252, 253, 254).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from motionbev_core.errors import ConfigError
from motionbev_core.io.semantickitti import write_sequence
from motionbev_core.sim.raycast import Hits, Rays, Shapes, cast, wrap_angle
from motionbev_core.sim.scene import (
    MOVING_CLASS,
    MOVING_SPEED,
    VEGETATION,
    Scenario,
    build_scenario,
)
from motionbev_core.sim.sensors import (
    SWEEP_PERIOD_S,
    RayFan,
    SensorModel,
    get_sensor,
    intensity,
    returns,
    sweep_rays,
)

SIMULATOR_VERSION = "1"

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
    ref = scn.ego_pose(np.array([stamp]), sensor.mount_height)[0]
    rays = _world_rays(scn, sensor, fan, stamp, ref)
    hits = Hits.empty(fan.dirs.shape[:2])
    scn.grid.cast(rays, ref[:3, 3], hits)
    reach = sensor.max_range + 30.0
    static = _nearby(scn.static, ref[:3, 3], reach)
    moving = scn.agent_shapes(stamp, SWEEP_PERIOD_S / 2, ref[:3, 3], reach)
    tests = cast(rays, static, hits) + cast(rays, moving, hits)
    if stats is not None:
        stats["tests"] = tests
    return _measure(scn, sensor, fan, hits, index, ref, rng)


def _world_rays(scn: Scenario, sensor: SensorModel, fan: RayFan, stamp: float,
                ref: np.ndarray) -> Rays:
    """The fan in the caster frame: each column from the ego pose at its firing time."""
    poses = scn.ego_pose(stamp + fan.time, sensor.mount_height)
    rot = poses[:, :3, :3].astype(np.float32)
    dirs = sum(fan.dirs[..., j:j + 1] * rot[:, :, j] for j in range(3))
    origin = (poses[:, :3, 3] - ref[:3, 3]).astype(np.float32)
    yaw = np.arctan2(poses[:, 1, 0], poses[:, 0, 0])
    yaw_ref = float(np.arctan2(ref[1, 0], ref[0, 0]))
    return Rays(origin, dirs, fan.time, fan.azimuth, fan.elevation, yaw_ref,
                yaw_span=float(np.abs(wrap_angle(yaw - yaw_ref)).max()),
                tilt=float(np.arccos(np.clip(poses[:, 2, 2], -1.0, 1.0)).max()),
                shift=float(np.linalg.norm(origin, axis=1).max()))


def _nearby(shapes: Shapes, origin: np.ndarray, reach: float) -> Shapes:
    """Static shapes whose centre lies within ``reach`` (horizontally), in the caster frame."""
    center = shapes.center - origin
    size = np.hypot(shapes.size[:, 0], shapes.size[:, 1])
    keep = np.hypot(center[:, 0], center[:, 1]) - size < reach
    return Shapes(shapes.kind[keep], shapes.size[keep], center[keep], shapes.yaw[keep],
                  shapes.owner[keep])


def _measure(scn: Scenario, sensor: SensorModel, fan: RayFan, hits: Hits, index: int,
             ref: np.ndarray, rng: np.random.Generator) -> SimFrame:
    """Turn the depth buffer into points: labels, intensity, noise, dropouts."""
    hit = hits.owner >= 0
    rows, cols = np.nonzero(hit)
    owner = hits.owner[rows, cols]
    rng_m = hits.depth[rows, cols].astype(np.float64)
    semantic = scn.semantic[owner]
    rng_m += rng.normal(0.0, sensor.range_sigma, len(rng_m))
    rng_m += np.where(semantic == VEGETATION, rng.uniform(0.0, 0.3, len(rng_m)), 0.0)
    value = intensity(scn.reflectivity[owner], hits.cos[rows, cols], rng)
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

    xyz = fan.dirs[rows, cols] * rng_m[:, None].astype(np.float32)
    points = np.concatenate([xyz, value[:, None]], axis=1).astype(np.float32)
    order = np.argsort(fan.time[cols], kind="stable") if fan.elevation is None else slice(None)
    return SimFrame(points[order], labels.astype(np.uint32)[order], ref,
                    stamp_ns(index), fan.ring[rows, cols][order],
                    fan.time[cols].astype(np.float32)[order])


def simulate_sequence(frames: int, sensor: str = "hdl64", seed: int = 0,
                      scenario: str | None = None) -> Iterator[SimFrame]:
    """Yield ``frames`` simulated sweeps of one scenario (same seed -> identical output).

    The scene and agents depend on ``seed``, ``scenario`` and the duration
    (``frames`` * 0.1 s), not on the sensor, so every sensor sees the same world.
    """
    if frames < 1:
        raise ConfigError(f"frames must be >= 1, got {frames}")
    model = get_sensor(sensor)
    scn = build_scenario(frames * SWEEP_PERIOD_S, seed, scenario)
    world_from_first = None
    for k in range(frames):
        frame = render_sweep(scn, model, k, frame_rng(seed, k))
        if world_from_first is None:
            world_from_first = np.linalg.inv(frame.pose)
        frame.pose = world_from_first @ frame.pose
        yield frame


def write_simulated_sequence(out_dir: Path | str, seq_name: str, frames: int,
                             sensor: str = "hdl64", seed: int = 0, scenario: str | None = None,
                             progress: Callable[[int], None] | None = None) -> Path:
    """Write a simulated sequence to ``out_dir/seq_name`` in the SemanticKITTI layout
    (velodyne/, labels/, poses.txt in the camera frame, calib.txt with KITTI's seq-00
    ``Tr``, times.txt). ``progress`` is called with 1 after each frame written."""
    def rows() -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        for frame in simulate_sequence(frames, sensor, seed, scenario):
            yield frame.points, frame.labels, frame.pose
            if progress is not None:
                progress(1)

    times = [stamp_ns(k) * 1e-9 for k in range(frames)]
    return write_sequence(Path(out_dir) / seq_name, rows(), times, KITTI_TR)


def simulate(out: Path, sequences: int = 3, frames: int = 200, sensor: str = "hdl64",
             seed: int = 0, progress: Callable[[int], None] | None = None) -> list[Path]:
    """Write ``sequences`` simulated sequences to ``out/sequences/00``, ``01``, ...

    Sequence i uses seed ``sequence_seed(seed, i)`` and a scenario drawn from it.
    ``progress`` is called with 1 after each frame written. Returns the folders.
    """
    if sequences < 1:
        raise ConfigError(f"sequences must be >= 1, got {sequences}")
    get_sensor(sensor)
    return [write_simulated_sequence(Path(out) / "sequences", f"{i:02d}", frames, sensor,
                                     sequence_seed(seed, i), progress=progress)
            for i in range(sequences)]
