"""The LiDAR simulator: determinism, sensor plausibility, geometry, labels, motion, output."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

import motionbev_core.sim.raycast as sim_raycast
from motionbev_core.errors import ConfigError
from motionbev_core.io.semantickitti import KittiSequence, lidar_poses, read_poses_file
from motionbev_core.sim.builder import WorldOptions
from motionbev_core.sim.classes import (
    BUILDING,
    BUS,
    CAR,
    LARGE_VEHICLES,
    MOVING_CLASS,
    MOVING_SPEED,
    POLE,
    ROAD,
    TRUNK,
    VEGETATION,
)
from motionbev_core.sim.raycast import BOX, CYLINDER, ELLIPSOID
from motionbev_core.sim.scene import Scenario, build_scenario
from motionbev_core.sim.sensors import SENSORS, SWEEP_PERIOD_S, get_sensor, perturbed
from motionbev_core.sim.sequence import (
    KITTI_TR,
    SimFrame,
    frame_rng,
    render_sweep,
    simulate,
    simulate_sequence,
    write_simulated_sequence,
)
from motionbev_core.sim.things import Agent, Thing, make_thing

MOVING_IDS = set(MOVING_CLASS.values())


@cache
def _scenario(frames: int, seed: int, name: str) -> Scenario:
    return build_scenario(frames * SWEEP_PERIOD_S, seed, name)


@cache
def _sequence(frames: int, sensor: str, seed: int, name: str) -> tuple[SimFrame, ...]:
    return tuple(simulate_sequence(frames, sensor, seed, name, perturb=False))


def _semantic(frame: SimFrame) -> np.ndarray:
    return frame.labels & 0xFFFF


def _world(frame: SimFrame, pose: np.ndarray) -> np.ndarray:
    return frame.points[:, :3].astype(np.float64) @ pose[:3, :3].T + pose[:3, 3]


def _deskewed(scn: Scenario, frame: SimFrame, index: int, sensor: str) -> np.ndarray:
    """World (scenario frame) points, each moved with the ego pose at its firing time."""
    t = index * SWEEP_PERIOD_S + frame.time.astype(np.float64)
    poses = scn.ego_pose(t, get_sensor(sensor).mount_height)
    pts = frame.points[:, :3].astype(np.float64)
    return np.einsum("nij,nj->ni", poses[:, :3, :3], pts) + poses[:, :3, 3]


def _box_distance(points: np.ndarray, center, half, yaw) -> np.ndarray:
    """|signed distance| of points [n, 3] to oriented boxes [m]: [n, m]."""
    rel = points[:, None, :] - center[None]
    c, s = np.cos(yaw)[None], np.sin(yaw)[None]
    local = np.stack([c * rel[..., 0] + s * rel[..., 1], -s * rel[..., 0] + c * rel[..., 1],
                      rel[..., 2]], axis=-1)
    q = np.abs(local) - half[None]
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=-1)
    return np.abs(outside + np.minimum(q.max(axis=-1), 0.0))


def _part_distance(agent: Agent, local: np.ndarray) -> np.ndarray:
    """Distance of points in an agent's frame to the surface of its nearest part (to the
    volume of a porous part, which rays enter)."""
    best = np.full(len(local), np.inf)
    for part in agent.parts:
        q = local - np.array(part.offset)
        size = np.array(part.size)
        if part.kind == BOX:
            e = np.abs(q) - size
        elif part.kind == CYLINDER:
            e = np.stack([np.hypot(q[:, 0], q[:, 1]) - size[0],
                          np.maximum(-q[:, 2], q[:, 2] - size[2])], axis=1)
        else:
            best = np.minimum(best, np.abs(np.linalg.norm(q / size, axis=1) - 1.0) * size.min())
            continue
        sd = np.linalg.norm(np.maximum(e, 0.0), axis=1) + np.minimum(e.max(axis=1), 0.0)
        best = np.minimum(best, np.maximum(sd, 0.0) if part.porosity > 0 else np.abs(sd))
    return best


def _to_agent_frame(scn: Scenario, agent: Agent, world: np.ndarray, t: np.ndarray,
                    stamp: float) -> np.ndarray:
    xy, yaw = agent.motion.state(t)[:2]
    z0 = scn.grid.height(agent.motion.state(np.array([stamp]))[0])[0]
    rel = world - np.column_stack([xy, np.full(len(xy), z0)])
    c, s = np.cos(yaw), np.sin(yaw)
    return np.column_stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1],
                            rel[:, 2]])


def _has_neighbour(ref: np.ndarray, query: np.ndarray, cell: float) -> np.ndarray:
    """Bool [len(query)]: a ref point lies in the query's voxel or one of its 26 neighbours."""
    def code(k: np.ndarray) -> np.ndarray:
        return (k[:, 0] * 1_000_003 + k[:, 1]) * 1_000_033 + k[:, 2]

    table = np.unique(code(np.floor(ref / cell).astype(np.int64)))
    q = np.floor(query / cell).astype(np.int64)
    found = np.zeros(len(query), bool)
    for offset in np.stack(np.meshgrid(*[[-1, 0, 1]] * 3, indexing="ij"), -1).reshape(-1, 3):
        c = code(q + offset)
        i = np.clip(np.searchsorted(table, c), 0, len(table) - 1)
        found |= table[i] == c
    return found


# ---------------------------------------------------------------- determinism, inputs


def test_same_seed_gives_identical_frames_and_other_seeds_differ():
    a = list(simulate_sequence(3, "vlp16", seed=7))
    b = list(simulate_sequence(3, "vlp16", seed=7))
    c = list(simulate_sequence(3, "vlp16", seed=8))
    for fa, fb in zip(a, b, strict=True):
        assert fa.points.tobytes() == fb.points.tobytes()
        assert fa.labels.tobytes() == fb.labels.tobytes()
        assert fa.pose.tobytes() == fb.pose.tobytes()
        assert fa.stamp_ns == fb.stamp_ns
        assert np.array_equal(fa.ring, fb.ring) and np.array_equal(fa.time, fb.time)
    assert a[2].points.shape != c[2].points.shape or not np.array_equal(a[2].points, c[2].points)


@pytest.mark.parametrize("call", [
    lambda: next(simulate_sequence(1, "hdl65")),
    lambda: next(simulate_sequence(1, "vlp16", scenario="parking")),
    lambda: next(simulate_sequence(0, "vlp16")),
])
def test_bad_arguments_raise_config_error(call):
    with pytest.raises(ConfigError):
        call()


# ---------------------------------------------------------------- sensors


@pytest.mark.parametrize("name", list(SENSORS))
def test_each_sensor_gives_a_plausible_sweep(name):
    sensor = get_sensor(name)
    frame = render_sweep(_scenario(30, 3, "cruise"), sensor, 20, frame_rng(3, 20))
    n = len(frame.points)
    assert 0.5 * sensor.rays_per_sweep < n < 0.97 * sensor.rays_per_sweep
    if name == "hdl64":
        assert 100_000 < n < 130_000   # KITTI scans hold about 120k points
    r = np.linalg.norm(frame.points[:, :3], axis=1)
    assert r.min() >= sensor.min_range - 0.1 and r.max() <= sensor.max_range + 0.1
    assert frame.points.dtype == np.float32 and frame.labels.dtype == np.uint32
    assert 0.0 <= frame.points[:, 3].min() and frame.points[:, 3].max() <= 1.0
    assert np.abs(frame.time).max() <= SWEEP_PERIOD_S / 2
    assert len(frame.ring) == n and len(frame.labels) == n
    azimuth = np.degrees(np.arctan2(frame.points[:, 1], frame.points[:, 0]))
    elevation = np.degrees(np.arcsin(frame.points[:, 2] / r))
    if sensor.spinning:
        assert frame.ring.max() == len(sensor.elevations_deg) - 1
        assert elevation.min() > min(sensor.elevations_deg) - 0.2
        assert elevation.max() < max(sensor.elevations_deg) + 0.2
        assert azimuth.min() < -170 and azimuth.max() > 170
    else:
        assert np.abs(azimuth).max() <= sensor.fov_deg[0] / 2 + 0.1
        assert np.abs(elevation).max() <= sensor.fov_deg[1] / 2 + 0.1
        assert np.all(np.diff(frame.time) >= 0)   # rosette points come in firing order


def test_culling_changes_nothing(monkeypatch):
    scn = _scenario(30, 3, "turn")
    sensor = get_sensor("vlp32")
    culled = render_sweep(scn, sensor, 12, frame_rng(3, 12))
    n_tests: dict[str, int] = {}
    culled_stats: dict[str, int] = {}
    render_sweep(scn, sensor, 12, frame_rng(3, 12), culled_stats)

    def everything(shapes, rays):
        n = len(shapes)
        return sim_raycast._Bounds(np.full(n, -4.0), np.full(n, 4.0), np.full(n, -2.0),
                                   np.full(n, 2.0), np.full(n, -1.0), np.ones(n, bool))

    monkeypatch.setattr(sim_raycast, "_bounds", everything)
    brute = render_sweep(scn, sensor, 12, frame_rng(3, 12), n_tests)
    assert np.array_equal(culled.points, brute.points)
    assert np.array_equal(culled.labels, brute.labels)
    assert n_tests["tests"] > 3 * culled_stats["tests"]


# ---------------------------------------------------------------- geometry


def test_road_under_the_car_is_mount_height_below_the_sensor():
    frame = _sequence(3, "hdl64", 5, "cruise")[2]
    near = (_semantic(frame) == ROAD) & (np.hypot(frame.points[:, 0], frame.points[:, 1]) < 8)
    z = frame.points[near, 2]
    assert near.sum() > 2000
    assert abs(np.median(z) + 1.73) < 0.03
    assert np.percentile(np.abs(z + 1.73), 95) < 0.1


def _cylinder_distance(points: np.ndarray, base: np.ndarray, size: np.ndarray) -> np.ndarray:
    """|signed distance| of points [n, 3] to capped vertical cylinders [m]: [n, m]."""
    rel = points[:, None, :] - base[None]
    e = np.stack([np.hypot(rel[..., 0], rel[..., 1]) - size[None, :, 0],
                  np.maximum(-rel[..., 2], rel[..., 2] - size[None, :, 2])], axis=-1)
    return np.abs(np.linalg.norm(np.maximum(e, 0.0), axis=-1) + np.minimum(e.max(-1), 0.0))


def test_static_points_lie_on_their_shapes_once_deskewed_and_are_skewed_before():
    frames = _sequence(3, "hdl64", 1, "cruise")
    scn = _scenario(3, 1, "cruise")
    frame, k = frames[2], 2
    speed = float(scn.ego.profile.speed(np.array([k * SWEEP_PERIOD_S]))[0])
    assert speed > 3.0
    semantic, shapes = _semantic(frame), scn.static
    deskewed = _deskewed(scn, frame, k, "hdl64")
    first = scn.ego_pose(np.array([0.0]), get_sensor("hdl64").mount_height)[0]
    at_stamp = _world(frame, first @ frame.pose)

    walls = semantic == BUILDING
    boxes = (shapes.kind == BOX) & (scn.semantic[shapes.owner] == BUILDING)
    box_args = shapes.center[boxes], shapes.size[boxes], shapes.yaw[boxes]
    assert walls.sum() > 3000
    assert np.percentile(_box_distance(deskewed[walls], *box_args).min(axis=1), 99) < 0.08

    poles = np.isin(semantic, [POLE, TRUNK])
    cylinders = shapes.kind == CYLINDER
    cyl_args = shapes.center[cylinders], shapes.size[cylinders]
    fixed = _cylinder_distance(deskewed[poles], *cyl_args).min(axis=1)
    skewed = _cylinder_distance(at_stamp[poles], *cyl_args).min(axis=1)
    late = np.abs(frame.time[poles]) > 0.03   # fired >= 0.03 s from the stamp
    assert late.sum() > 200
    assert np.percentile(fixed, 99) < 0.08
    assert np.median(skewed[late]) > max(0.05, 4 * np.median(fixed[late]))


def test_static_poles_coincide_in_consecutive_scans_only_with_the_poses():
    a, b = _sequence(3, "hdl64", 1, "cruise")[1:3]
    assert np.linalg.norm(b.pose[:3, 3] - a.pose[:3, 3]) > 0.3

    def vertical(f: SimFrame) -> np.ndarray:
        near = np.hypot(f.points[:, 0], f.points[:, 1]) < 25
        return np.isin(_semantic(f), [POLE, TRUNK]) & near

    assert vertical(b).sum() > 200
    with_poses = _has_neighbour(_world(a, a.pose)[vertical(a)], _world(b, b.pose)[vertical(b)],
                                0.15)
    without = _has_neighbour(a.points[vertical(a), :3], b.points[vertical(b), :3], 0.15)
    assert with_poses.mean() > 0.9
    assert without.mean() < 0.5


# ---------------------------------------------------------------- labels and motion


def test_moving_points_lie_on_fast_agents_at_their_firing_time_and_move_with_them():
    scn = _scenario(3, 0, "cruise")
    frame, k = _sequence(3, "hdl64", 0, "cruise")[2], 2
    stamp = k * SWEEP_PERIOD_S
    semantic, instance = _semantic(frame), frame.labels >> 16
    moving = np.isin(semantic, list(MOVING_IDS))
    assert moving.sum() > 500
    world = _deskewed(scn, frame, k, "hdl64")
    t = stamp + frame.time.astype(np.float64)
    agents = {a.instance: a for a in scn.agents}
    checked = 0
    for inst in np.unique(instance[moving]):
        agent = agents[int(inst)]   # every moving point belongs to an agent
        mask = moving & (instance == inst)
        assert (agent.motion.profile.speed(t[mask]) > MOVING_SPEED).all()
        on = _part_distance(agent, _to_agent_frame(scn, agent, world[mask], t[mask], stamp))
        assert np.percentile(on, 99) < 0.1
        speed = float(agent.motion.profile.speed(np.array([stamp]))[0])
        if speed > 3.0 and mask.sum() >= 20 and agent.semantic not in LARGE_VEHICLES:
            # Where the agent was 1 s earlier, its points do not fit it (a side seen alone
            # slides along itself, so the shift must exceed a compact agent's length).
            before = t[mask] - 1.0
            off = _part_distance(agent, _to_agent_frame(scn, agent, world[mask], before, stamp))
            assert off.max() > 0.3 * speed * 1.0
            checked += 1
    assert checked >= 2


def test_agents_are_labelled_moving_only_while_faster_than_the_threshold():
    frames = _sequence(40, "vlp16", 2, "stop_and_go")
    scn = _scenario(40, 2, "stop_and_go")
    agents = {a.instance: a for a in scn.agents}
    lead = next(a for a in scn.agents if a.motion.path is scn.ego.path)
    seen_lead = set()
    for k, frame in enumerate(frames):
        semantic, instance = _semantic(frame), frame.labels >> 16
        window = k * SWEEP_PERIOD_S + np.linspace(-0.05, 0.05, 11)
        assert not np.isin(semantic[instance == 0], list(MOVING_IDS)).any()
        for inst in np.unique(instance[instance > 0]):
            labels = set(semantic[instance == inst].tolist())
            agent = agents.get(int(inst))
            if agent is None:   # parked cars, standing people
                assert not labels & MOVING_IDS
                continue
            speed = agent.motion.profile.speed(window)
            if speed.min() > MOVING_SPEED:
                assert labels == {MOVING_CLASS[agent.semantic]}
            elif speed.max() < MOVING_SPEED:
                assert labels == {agent.semantic}
            if agent is lead:
                seen_lead |= labels
    assert seen_lead == {10, 252}   # the car ahead is seen moving and stopped


def test_ego_stops_in_stop_and_go_and_never_moves_in_standstill():
    poses = np.array([f.pose for f in _sequence(40, "vlp16", 2, "stop_and_go")])
    step = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1)
    still = step < 1e-9
    runs = np.diff(np.flatnonzero(np.diff(np.r_[0, still.astype(int), 0])))[::2]
    assert runs.max() >= 10
    assert step[0] > 0.05 and step[-1] > 0.01   # it drives, waits, drives on
    assert np.allclose(poses[0], np.eye(4))
    standstill = np.array([f.pose for f in simulate_sequence(4, "vlp16", 0, "standstill")])
    assert np.allclose(standstill, np.eye(4), atol=1e-12)


# ---------------------------------------------------------------- output


def test_written_sequence_reads_back(tmp_path):
    frames = _sequence(3, "vlp16", 4, "cruise")
    folder = write_simulated_sequence(tmp_path, "07", 3, "vlp16", seed=4, scenario="cruise",
                                      perturb=False)
    assert folder == tmp_path / "07"
    seq = KittiSequence(folder)
    assert len(seq) == 3 and seq.has_labels
    assert np.allclose(seq.tr, KITTI_TR)
    for frame, back in zip(frames, seq, strict=True):
        assert np.array_equal(back.points, frame.points)
        assert len(back.labels) == len(back.points)
        assert np.array_equal(back.labels, frame.labels)
        assert np.allclose(back.pose, frame.pose, atol=1e-9)
        assert back.stamp_ns == frame.stamp_ns


def test_simulate_writes_numbered_sequences_with_distinct_seeds(tmp_path):
    calls = []
    folders = simulate(tmp_path, sequences=2, frames=2, sensor="vlp16", seed=1,
                       progress=calls.append)
    assert folders == [tmp_path / "sequences" / "00", tmp_path / "sequences" / "01"]
    assert sum(calls) == 4
    first, second = (KittiSequence(f).frame(1).points for f in folders)
    assert first.shape != second.shape or not np.array_equal(first, second)


# ---------------------------------------------------------------- simulator v2 realism


def _parallel_rays(origin: np.ndarray, axis: int, sign: float = 1.0) -> sim_raycast.Rays:
    """One row of parallel rays from ``origin`` [n, 3] along world axis ``axis`` (``sign``)."""
    n = len(origin)
    dirs = np.zeros((1, n, 3), np.float32)
    dirs[0, :, axis] = sign
    origin = origin.astype(np.float32)
    return sim_raycast.Rays(origin, dirs, np.zeros(n), -np.linspace(0, 1e-3, n), None, 0.0,
                            0.0, 0.0, float(np.linalg.norm(origin, axis=1).max()))


def test_porous_shapes_stop_rays_inside_or_let_them_through():
    n = 4000
    origin = np.zeros((n, 3))
    origin[:, 1] = np.linspace(-0.2, 0.2, n)
    rays = _parallel_rays(origin, 0)
    shapes = sim_raycast.Shapes(np.array([sim_raycast.ELLIPSOID], np.int8),
                                np.array([[1.0, 1.0, 1.0]]), np.array([[10.0, 0.0, 0.0]]),
                                np.zeros(1), np.array([5], np.int32),
                                porosity=np.array([1.0]))
    hits = sim_raycast.Hits.empty((1, n))
    sim_raycast.cast(rays, shapes, hits, seed=1)
    hit = np.isfinite(hits.depth[0])
    # Chord ~2 m, mean free path 1 m: about exp(-2) of the rays pass through.
    assert 0.08 < 1 - hit.mean() < 0.2
    assert hits.depth[0, hit].min() >= 9.0 and np.median(hits.depth[0, hit]) > 9.5
    again = sim_raycast.Hits.empty((1, n))
    sim_raycast.cast(rays, shapes, again, seed=2)
    assert not np.array_equal(hits.depth, again.depth)   # other draws in another scan


def _thing_shapes(kind: str, seed: int,
                  glazed: bool = True) -> tuple[sim_raycast.Shapes, Thing]:
    thing = make_thing(kind, np.random.default_rng(seed), glazed)
    parts = thing.parts
    return sim_raycast.Shapes(np.array([p.kind for p in parts], np.int8),
                              np.array([p.size for p in parts]),
                              np.array([p.offset for p in parts]) + [10.0, 0.0, 0.0],
                              np.zeros(len(parts)), np.arange(len(parts), dtype=np.int32),
                              porosity=np.array([p.porosity for p in parts])), thing


def _side_rays(z: float, n: int = 400) -> sim_raycast.Rays:
    """``n`` parallel rays along +y at height ``z``, x spread over 9.6-10.4 m."""
    origin = np.zeros((n, 3))
    origin[:, 0], origin[:, 1], origin[:, 2] = np.linspace(9.6, 10.4, n), -6.0, z
    return _parallel_rays(origin, 1)


@pytest.mark.parametrize("kind", ["car", "van", "bus"])
def test_vehicle_windows_let_rays_in_and_through_but_the_body_stops_them(kind):
    shapes, thing = _thing_shapes(kind, 3)
    glazed = [i for i, p in enumerate(thing.parts) if p.porosity > 0]
    assert len(glazed) == 1
    window = thing.parts[glazed[0]]
    near_side = 6.0 - thing.half[1]
    depths = []
    for seed in (1, 2):
        hits = sim_raycast.Hits.empty((1, 400))
        sim_raycast.cast(_side_rays(window.offset[2]), shapes, hits, seed)
        depths.append(hits.depth[0])
        inside = np.isfinite(hits.depth[0]) & (hits.depth[0] > near_side + 0.3)
        assert inside.mean() > 0.2                          # seats, far side
        assert (~np.isfinite(hits.depth[0])).mean() > 0.02  # straight through
    assert not np.array_equal(*depths)                      # drawn anew every scan
    body = sim_raycast.Hits.empty((1, 400))
    sim_raycast.cast(_side_rays(thing.parts[0].offset[2]), shapes, body, 1)
    assert np.isfinite(body.depth[0]).all()
    assert np.abs(body.depth[0] - near_side).max() < 0.05


@pytest.mark.parametrize("kind", ["car", "van", "bus"])
def test_solid_windows_stop_every_ray_and_keep_the_random_stream(kind):
    shapes, thing = _thing_shapes(kind, 3, glazed=False)
    _, glazed = _thing_shapes(kind, 3)
    assert all(p.porosity == 0 for p in thing.parts)
    assert thing.half == glazed.half
    window = next(p for p in glazed.parts if p.porosity > 0)
    hits = sim_raycast.Hits.empty((1, 400))
    sim_raycast.cast(_side_rays(window.offset[2]), shapes, hits, 1)
    assert np.abs(hits.depth[0] - (6.0 - window.size[1])).max() < 1e-3   # the glass's face
    def top(t: Thing) -> float:
        return max(p.offset[2] + p.size[2] for p in t.parts)
    assert top(thing) == pytest.approx(top(glazed), abs=1e-9)
    streams = []
    for solid in (False, True):
        rng = np.random.default_rng(5)
        make_thing(kind, rng, glazed=not solid)
        streams.append(rng.random(4))
    assert np.array_equal(*streams)   # what the scene draws next is the same


def test_solid_scene_differs_from_the_glazed_one_only_in_its_windows():
    solid, glazed = (build_scenario(2.0, 21, "stop_and_go", WorldOptions(glazed=g))
                     for g in (False, True))
    assert len(solid.agents) == len(glazed.agents) > 0
    for a, b in zip(solid.agents, glazed.agents, strict=True):
        assert a.semantic == b.semantic and a.motion.state(np.array([1.0]))[0].tolist() \
            == b.motion.state(np.array([1.0]))[0].tolist()
        assert all(p.porosity == 0 for p in a.parts)
    assert any(p.porosity > 0 for a in glazed.agents for p in a.parts)
    vehicle = np.isin(solid.semantic[solid.static.owner], [CAR, BUS])
    assert not solid.static.porosity[vehicle].any()


def test_car_roof_is_solid_above_its_windows():
    shapes, thing = _thing_shapes("car", 4)
    window = next(p for p in thing.parts if p.porosity > 0)
    n = 300
    origin = np.zeros((n, 3))
    origin[:, 0] = 10.0 + window.offset[0] + np.linspace(-0.5, 0.5, n) * window.size[0]
    origin[:, 2] = 5.0
    hits = sim_raycast.Hits.empty((1, n))
    sim_raycast.cast(_parallel_rays(origin, 2, -1.0), shapes, hits, 1)
    roof = max(p.offset[2] + p.size[2] for p in thing.parts)
    assert np.abs(hits.depth[0] - (5.0 - roof)).max() < 1e-3


def test_terrain_relief_is_hit_where_the_ground_is():
    scn = build_scenario(3.0, 11, "highway")
    assert scn.grid.relief.max > 0.5
    scn.grass = 0.0
    frame = render_sweep(scn, get_sensor("hdl64"), 10, frame_rng(11, 10))
    world = _deskewed(scn, frame, 10, "hdl64")
    terrain = (_semantic(frame) == 72) & (np.hypot(frame.points[:, 0], frame.points[:, 1]) < 40)
    assert terrain.sum() > 2000
    ground = scn.grid.height(world[terrain, :2])
    assert np.percentile(np.abs(world[terrain, 2] - ground), 90) < 0.15
    flat = scn.grid.grade[0] * world[terrain, 0] + scn.grid.grade[1] * world[terrain, 1]
    assert np.std(world[terrain, 2] - flat) > 0.1   # relief, not a plane


def test_every_road_user_kind_appears_and_moves_with_its_class():
    kinds, large_near = set(), 0
    for seed in range(6):
        scn = _scenario(60, seed, ("cruise", "stop_and_go", "highway")[seed % 3])
        kinds |= {a.semantic for a in scn.agents}
        times = np.arange(0.0, 6.0, 0.1)
        ego = scn.ego.state(times)[0]
        for a in scn.agents:
            if a.semantic in LARGE_VEHICLES:
                xy, _, v, _ = a.motion.state(times)
                close = (np.hypot(*(xy - ego).T) < 10.0) & (v > MOVING_SPEED)
                large_near += bool(close.any())
    assert kinds >= set(MOVING_CLASS)
    assert large_near >= 3   # long vehicles passing close alongside


def test_vehicles_queue_beside_the_waiting_ego_and_pull_away():
    """While the ego waits at the stop line, vehicles stand in the other lanes of its direction
    within a few metres of its side and then move off, or a truck / bus is parked beside it."""
    queued = moved_off = parked_large = 0
    for seed in range(8):
        scn = _scenario(60, seed, "stop_and_go")
        times = np.arange(0.0, 6.0, 0.1)
        ego, _, ego_v, _ = scn.ego.state(times)
        waiting = ego_v < 1e-6
        assert waiting.sum() >= 10
        for a in scn.agents:
            xy, _, v, _ = a.motion.state(times)
            beside = waiting & (np.hypot(*(xy - ego).T) < 7.0) & (v < MOVING_SPEED)
            if beside.sum() >= 5:
                queued += 1
                moved_off += bool((v[~waiting] > MOVING_SPEED).any())
        stop_xy = ego[waiting][0]
        large = np.isin(scn.semantic[scn.static.owner], LARGE_VEHICLES)
        near = np.hypot(*(scn.static.center[:, :2] - stop_xy).T) < 7.0
        parked_large += bool((large & near).any())
    assert queued >= 2 and moved_off >= 1
    assert parked_large >= 2


def test_highway_is_fast_and_without_pedestrians():
    scn = _scenario(30, 4, "highway")
    v = scn.ego.profile.speed(np.arange(0.0, 3.0, 0.1))
    assert v.min() >= 9.0 and v.max() <= 30.0 + 1e-9
    assert scn.style == "highway"
    assert not any(a.semantic == 30 for a in scn.agents)


def test_body_rocks_on_the_suspension_while_driving():
    scn = _scenario(50, 1, "cruise")
    t = np.arange(0.0, 5.0, 0.1)
    z_axis = scn.ego_pose(t, 1.7)[:, :3, 2]
    tilt = np.degrees(np.arccos(np.clip(z_axis @ scn.grid.normal, -1, 1)))
    assert np.ptp(tilt) > 0.05


def test_perturbed_sensor_units_differ_and_report_tilted_ground():
    units = [perturbed(get_sensor("vlp32"), np.random.default_rng(s)) for s in range(3)]
    assert len({u.mount_height for u in units}) == 3
    frame = next(simulate_sequence(1, "vlp32", 9, "standstill"))
    unit = perturbed(get_sensor("vlp32"), np.random.default_rng([9, 2]))
    road = (_semantic(frame) == ROAD) & (np.hypot(frame.points[:, 0], frame.points[:, 1]) < 10)
    p = frame.points[road, :3].astype(np.float64)
    normal = np.linalg.svd(p - p.mean(axis=0))[2][2]
    tilt = np.degrees(np.arccos(abs(normal[2])))
    expected = np.hypot(*unit.tilt_deg)
    assert abs(tilt - expected) < 0.6 + 0.3 * expected


def test_kiss_icp_poses_are_written_with_the_true_ones_beside(tmp_path):
    folder = write_simulated_sequence(tmp_path, "00", 6, "vlp16", seed=3, scenario="cruise",
                                      pose_source="kiss-icp")
    seq = KittiSequence(folder)
    est = np.array([f.pose for f in seq])
    truth = lidar_poses(read_poses_file(folder / "poses_gt.txt"), KITTI_TR)
    assert np.linalg.norm(truth[-1, :3, 3]) > 1.0
    err = np.linalg.norm(est[:, :3, 3] - truth[:, :3, 3], axis=1)
    assert 0 < err.max() < 0.5


def test_thickets_add_only_vegetation_from_the_ground_up_to_the_scene_without_them():
    bare, full = (build_scenario(2.0, 31, "cruise", WorldOptions(thickets=t))
                  for t in (False, True))

    def shapes(scn: Scenario) -> list[tuple]:
        st = scn.static
        return [(int(k), tuple(sz), tuple(c), float(y), int(scn.semantic[o]), float(p), float(w))
                for k, sz, c, y, o, p, w in zip(st.kind, st.size, st.center, st.yaw, st.owner,
                                                st.porosity, scn.sway, strict=True)]

    extra, rest = [], iter(shapes(bare))
    want = next(rest, None)
    for shape in shapes(full):       # the bare scene's shapes, in order, within the full one's
        if shape == want:
            want = next(rest, None)
        else:
            extra.append(shape)
    assert want is None and len(extra) >= 20
    assert {(k, sem) for k, _, _, _, sem, _, _ in extra} == {(ELLIPSOID, VEGETATION)}
    assert min(p for *_, p, _ in extra) > 0 and min(w for *_, w in extra) > 0  # porous, swaying
    ground = full.grid.height(np.array([c[:2] for _, _, c, *_ in extra]))
    bottom = np.array([c[2] - sz[2] for _, sz, c, *_ in extra])
    assert np.abs(bottom - ground).max() < 0.2                 # from the ground up
    assert max(2 * sz[2] for _, sz, *_ in extra) > 1.5         # as tall as a vehicle
    assert [a.semantic for a in bare.agents] == [a.semantic for a in full.agents]
