"""Procedural street scenarios for the LiDAR simulator: the ego's plan and route, and the scene.

A scenario is a Manhattan street grid on an inclined plane (``streets``) with terrain relief,
filled with scenery in one of four styles (``scenery``: urban, suburban, open, highway) and
road users of every kind (``traffic``, ``things``). The ego drives in a lane of the main street
(+x), may turn at an intersection and may stop at its stop line (right-hand traffic); its body
pitches and rolls on its suspension. Scenario families (``SCENARIOS``) fix the ego's
behaviour. Lengths in metres, times in seconds, angles in radians.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from motionbev_core.errors import ConfigError
from motionbev_core.sim.builder import Builder, Track, WorldOptions
from motionbev_core.sim.kinematics import Motion, Path, SpeedProfile, steady, stop_go
from motionbev_core.sim.raycast import Shapes
from motionbev_core.sim.scenery import STYLES, Style, scenery
from motionbev_core.sim.streets import Relief, Road, StreetGrid
from motionbev_core.sim.things import Agent
from motionbev_core.sim.traffic import (
    cross_traffic,
    crossers,
    ego_followers,
    passers,
    pedestrians,
    queue_beside,
    road_users,
)

SCENARIOS = ("cruise", "stop_and_go", "turn", "standstill", "highway")
_SCENARIO_P = (0.3, 0.3, 0.15, 0.1, 0.15)
_STREET_STYLES = (("urban", 0.4), ("suburban", 0.35), ("open", 0.25))

EGO_HALF = (2.3, 1.0)         # ego footprint half extents (sensor above its centre)
PITCH_PER_ACCEL = 0.004       # rad of nose-down pitch per m/s^2 of braking
ROLL_PER_LATERAL = 0.006      # rad of roll (outwards) per m/s^2 of lateral acceleration
_REGION_MARGIN = 100.0        # scenery is built this far around the ego's route
_DECOR_MARGIN = 80.0          # street furniture and parked cars this far


@dataclass(frozen=True)
class Suspension:
    """Body motion on the suspension: pitch / roll / heave oscillations (rows: amplitude,
    Hz, phase) that grow with speed up to ``full_speed`` and vanish at standstill."""

    pitch: tuple[tuple[float, float, float], ...] = ()
    roll: tuple[tuple[float, float, float], ...] = ()
    heave: tuple[tuple[float, float, float], ...] = ()
    full_speed: float = 8.0

    def offsets(self, t: np.ndarray, speed: np.ndarray) -> tuple[np.ndarray, ...]:
        scale = np.clip(speed / self.full_speed, 0.0, 1.0)

        def wave(rows) -> np.ndarray:
            out = np.zeros_like(t)
            for amp, hz, phase in rows:
                out += amp * np.sin(2 * np.pi * hz * t + phase)
            return out * scale

        return wave(self.pitch), wave(self.roll), wave(self.heave)


@dataclass
class Scenario:
    """A generated street scene: ground, static shapes, agents, ego motion, owner tables.

    Owner tables (``semantic``, ``instance``, ``reflectivity``, ``agent``) are indexed by
    the ids in the hit buffer: the ground's four ids first, then every primitive. ``sway``
    [P] is each static shape's sway amplitude (m); ``grass`` the height of the grass on
    terrain (m), which makes terrain returns scatter from scan to scan.
    """

    name: str
    duration_s: float
    grid: StreetGrid
    ego: Motion
    static: Shapes
    agents: list[Agent]
    semantic: np.ndarray
    instance: np.ndarray
    reflectivity: np.ndarray
    agent: np.ndarray
    style: str = "urban"
    sway: np.ndarray | None = None
    grass: float = 0.0
    suspension: Suspension = Suspension()

    def ego_pose(self, t: np.ndarray, mount_height: float) -> np.ndarray:
        """T_world_sensor [n, 4, 4] at times ``t`` [n]: on the road, tilted with the grade,
        pitched when braking, rolled in turns and rocking on the suspension, sensor
        ``mount_height`` above the ground."""
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        xy, yaw, speed, accel = self.ego.state(t)
        dt = 0.05
        yaw_rate = (self.ego.state(t + dt)[1] - self.ego.state(t - dt)[1]) / (2 * dt)
        d_pitch, d_roll, heave = self.suspension.offsets(t, speed)
        ga, gb = self.grid.grade
        up = self.grid.normal
        fwd = np.stack([np.cos(yaw), np.sin(yaw), ga * np.cos(yaw) + gb * np.sin(yaw)], axis=1)
        fwd /= np.linalg.norm(fwd, axis=1, keepdims=True)
        left = np.cross(up, fwd)
        pitch = (-PITCH_PER_ACCEL * accel + d_pitch)[:, None]
        roll = (ROLL_PER_LATERAL * speed * yaw_rate + d_roll)[:, None]
        x_axis = np.cos(pitch) * fwd - np.sin(pitch) * up
        z_axis = np.sin(pitch) * fwd + np.cos(pitch) * up
        y_axis = np.cos(roll) * left + np.sin(roll) * z_axis
        z_axis = np.cos(roll) * z_axis - np.sin(roll) * left
        pose = np.tile(np.eye(4), (len(yaw), 1, 1))
        pose[:, :3, 0], pose[:, :3, 1], pose[:, :3, 2] = x_axis, y_axis, z_axis
        ground = np.concatenate([xy, self.grid.height(xy)[:, None]], axis=1)
        pose[:, :3, 3] = ground + (mount_height + heave)[:, None] * up
        return pose

    def agent_speeds(self, agents: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Speed [len(agents), n] of the given agents at times ``t`` [n]."""
        out = np.empty((len(agents), len(t)))
        for row, i in enumerate(agents):
            out[row] = self.agents[i].motion.profile.speed(t)
        return out

    def static_at(self, t: float) -> Shapes:
        """The static shapes at time ``t``: swaying ones displaced by the wind."""
        if self.sway is None or not self.sway.any():
            return self.static
        k = np.arange(len(self.sway))
        phase = k * 2.399963
        hz = 0.3 + 0.5 * ((k * 0.618034) % 1.0)
        shift = self.sway * np.sin(2 * np.pi * hz * t + phase)
        center = self.static.center.copy()
        center[:, 0] += shift * np.cos(phase)
        center[:, 1] += shift * np.sin(phase)
        s = self.static
        return Shapes(s.kind, s.size, center, s.yaw, s.owner, porosity=s.porosity)

    def agent_shapes(self, stamp: float, half_sweep: float, origin: np.ndarray,
                     reach: float) -> Shapes:
        """Parts of the agents within ``reach`` of ``origin`` at ``stamp``, in the caster
        frame (world minus ``origin``), moving as fitted over stamp +- ``half_sweep``."""
        times = stamp + np.array([-half_sweep, 0.0, half_sweep])
        kind, size, owner, porosity, poses = [], [], [], [], []
        for agent in self.agents:
            xy, heading = agent.motion.state(times)[:2]
            if np.hypot(*(xy[1] - origin[:2])) > reach:
                continue
            z0 = self.grid.height(xy[1:2])[0] - origin[2]
            c, s = np.cos(heading), np.sin(heading)
            for part, own in zip(agent.parts, agent.owners, strict=True):
                dx, dy, dz = part.offset
                poses.append(np.stack([xy[:, 0] - origin[0] + c * dx - s * dy,
                                       xy[:, 1] - origin[1] + s * dx + c * dy,
                                       np.full(3, z0 + dz), heading], axis=1))
                kind.append(part.kind)
                size.append(part.size)
                owner.append(own)
                porosity.append(part.porosity)
        pose = np.array(poses).reshape(-1, 3, 4)   # [P, (before, at, after), (x, y, z, yaw)]
        vel = (pose[:, 2] - pose[:, 0]) / (2.0 * half_sweep)
        acc = (pose[:, 2] - 2.0 * pose[:, 1] + pose[:, 0]) / half_sweep ** 2
        return Shapes(np.array(kind, np.int8), np.array(size).reshape(-1, 3), pose[:, 1, :3],
                      pose[:, 1, 3], np.array(owner, np.int32), vel, acc,
                      np.array(porosity, np.float64))


# ---------------------------------------------------------------- the ego's plan and route


@dataclass(frozen=True)
class _EgoPlan:
    profile: SpeedProfile
    stop: tuple[float, float] | None   # (t_stop, t_go) when the ego waits at the stop line
    turn: int                           # 0 straight, +1 left, -1 right at the intersection
    lead_gap: float | None              # a car ahead in the ego's lane, mirroring its speed
    follow_gap: float | None            # a car behind


def _speed_changes(v0: float, vmax: float, duration: float, rng: np.random.Generator,
                   accel: tuple[float, float]) -> SpeedProfile:
    """Speed v0, changing 0-2 times within the sequence to new speeds up to vmax."""
    knots, t, v = [(-1e3, v0)], 0.0, v0
    for _ in range(int(rng.integers(0, 3))):
        t = t + rng.uniform(0.1, 0.5) * duration
        v1 = rng.uniform(0.3 * vmax, vmax)
        ramp = abs(v1 - v) / rng.uniform(*accel) + 1e-3
        knots += [(t, v), (t + ramp, v1)]
        t, v = t + ramp, v1
    knots.append((t + 1e3, v))
    return SpeedProfile.knots(*knots)


def _ego_plan(name: str, duration: float, rng: np.random.Generator) -> _EgoPlan:
    stop, turn = None, 0
    if name == "standstill":
        profile, stop = steady(0.0), (-1e3, 1e3)
    elif name == "stop_and_go":
        decel = rng.uniform(1.5, 3.5)
        v = min(rng.uniform(4.0, 14.0), decel * 0.25 * duration)
        t_stop = rng.uniform(0.05, 0.2) * duration + v / decel
        wait = max(2.0, rng.uniform(0.25, 0.4) * duration)
        turn = int(rng.choice([0, 1, -1], p=[0.6, 0.2, 0.2]))
        # Turning after the stop: pull away gently so the turn stays below ~5 m/s^2.
        accel = rng.uniform(0.8, 1.5) if turn else rng.uniform(1.0, 3.0)
        profile = stop_go(v, t_stop, wait, decel, accel, rng.uniform(4.0, 12.0))
        stop = (t_stop, t_stop + wait)
    elif name == "turn":
        profile, turn = steady(rng.uniform(3.0, 5.5)), int(rng.choice([1, -1]))
    elif name == "highway":
        profile = _speed_changes(rng.uniform(18.0, 30.0), 30.0, duration, rng, (0.5, 2.0))
    else:
        profile = _speed_changes(rng.uniform(1.0, 16.0), 17.0, duration, rng, (0.8, 2.5))
    lead = rng.uniform(8.0, 25.0) if rng.random() < 0.5 else None
    follow = rng.uniform(8.0, 20.0) if rng.random() < 0.35 else None
    if name == "highway" and lead is not None:
        lead += rng.uniform(0.0, 20.0)
    return _EgoPlan(profile.anchored(0.0, 0.0), stop, turn, lead, follow)


def _random_road(axis: int, offset: float, rng: np.random.Generator,
                 highway: bool = False) -> Road:
    if highway:
        return Road(axis, offset, lanes=int(rng.integers(2, 5)),
                    lane_width=float(rng.uniform(3.5, 3.8)), parking=False)
    return Road(axis, offset, lanes=1 if rng.random() < 0.55 else 2,
                lane_width=float(rng.uniform(3.0, 3.5)), parking=bool(rng.random() < 0.65))


def _turn_radius(main: Road, cross: Road, lateral_in: float, lateral_out: float, turn: int,
                 rng: np.random.Generator) -> float:
    if turn > 0:
        return abs(lateral_in) + abs(lateral_out) + rng.uniform(2.0, 4.0)
    # Right turn: keep the inner kerb corner at least 1.5 m from the path.
    room = min(main.half_width - abs(lateral_in), cross.half_width - abs(lateral_out))
    return float(np.clip((np.sqrt(2.0) * room - 1.5) / (np.sqrt(2.0) - 1.0), 4.0, 9.0))


def _ego_route(plan: _EgoPlan, main: Road, cross: Road, duration: float, highway: bool,
               rng: np.random.Generator) -> tuple[Road, Path]:
    """Place the cross road (intersection) and build the ego's path; return both."""
    lane = int(rng.integers(main.lanes)) if highway else (
        main.lanes - 1 if rng.random() < 0.7 else 0)
    lateral_in = main.lane(+1, lane)
    lateral_out = cross.lane(plan.turn, cross.lanes - 1) if plan.turn else 0.0
    radius = _turn_radius(main, cross, lateral_in, lateral_out, plan.turn, rng) if plan.turn else 0
    front = (plan.lead_gap or 0.0) + EGO_HALF[0]
    if highway:   # no intersection within sight
        x_int = float(plan.profile.distance(np.array(duration))) + 400.0 + cross.half_width
    elif plan.stop is not None:
        s_stop = float(plan.profile.distance(np.array(max(plan.stop[0], 0.0))))
        x_int = s_stop + front + rng.uniform(4.6, 6.0) + cross.half_width
    elif plan.turn:
        s_turn = float(plan.profile.distance(np.array(0.3 * duration)))
        x_int = max(s_turn + radius - lateral_out, 10.0 + cross.half_width)
    else:
        s_pass = float(plan.profile.distance(np.array(rng.uniform(0.2, 0.8) * duration)))
        x_int = max(s_pass + rng.uniform(-10.0, 10.0), 10.0) + cross.half_width
    cross = Road(1, x_int, cross.lanes, cross.lane_width, cross.parking)
    pieces = []
    if plan.turn:
        straight = x_int + lateral_out - radius
        pieces = [(max(straight, 0.5), 0.0), (radius * np.pi / 2, plan.turn * np.pi / 2)]
    return cross, Path.build((0.0, lateral_in), 0.0, pieces)


def _parallel_roads(first: Road, lo: float, hi: float, gap: tuple[float, float],
                    rng: np.random.Generator) -> tuple[Road, ...]:
    """``first`` plus roads parallel to it every ``gap`` metres, covering [lo, hi]."""
    offsets = [first.offset]
    while offsets[-1] < hi:
        offsets.append(offsets[-1] + rng.uniform(*gap))
    while offsets[0] > lo:
        offsets.insert(0, offsets[0] - rng.uniform(*gap))
    return tuple(first if o == first.offset else _random_road(first.axis, o, rng)
                 for o in offsets)


def _relief(style: Style, rng: np.random.Generator) -> Relief:
    rough = {"urban": 0.04, "suburban": 0.1, "open": 0.2, "highway": 0.2}[style.name]
    waves = []
    for _ in range(3):
        k = 2 * np.pi / rng.uniform(3.0, 40.0)
        a = rng.uniform(-np.pi, np.pi)
        waves.append((k * np.cos(a), k * np.sin(a), rng.uniform(-np.pi, np.pi),
                      rough * rng.uniform(0.2, 1.0)))
    hilly = style.name in ("open", "highway") or (style.name == "suburban" and rng.random() < 0.4)
    slope = rng.uniform(0.05, 0.35) if hilly else 0.0
    height = rng.uniform(0.5, 4.0) if hilly else 0.0
    return Relief(tuple(waves), slope, height, ramp=rng.uniform(1.0, 4.0))


def _suspension(rng: np.random.Generator) -> Suspension:
    def rows(amp: float) -> tuple[tuple[float, float, float], ...]:
        return tuple((amp * rng.uniform(0.3, 1.0), rng.uniform(0.8, 2.5), rng.uniform(0, 6.3))
                     for _ in range(2))

    stiff = rng.uniform(0.3, 1.0)
    return Suspension(rows(0.005 * stiff), rows(0.004 * stiff), rows(0.02 * stiff),
                      full_speed=rng.uniform(5.0, 12.0))


def build_scenario(duration_s: float, seed: int, scenario: str | None = None,
                   world: WorldOptions = WorldOptions()) -> Scenario:
    """Generate a scenario lasting ``duration_s`` from ``seed``.

    ``scenario`` forces the ego's behaviour: ``cruise`` (0-17 m/s, changing speed),
    ``stop_and_go`` (brakes to a stop at the stop line for >= 2 s, then goes; may turn),
    ``turn`` (turns left or right at the intersection), ``standstill`` (waits at the stop
    line throughout), ``highway`` (18-30 m/s on a multi-lane road, no intersection); None
    draws one from the seed. ``world``: the generator's later features (``WorldOptions``);
    one switched off gives the scene the seed gave before it (the same scene otherwise).
    """
    if scenario is not None and scenario not in SCENARIOS:
        raise ConfigError(f"unknown scenario {scenario!r}; known: {', '.join(SCENARIOS)}")
    rng = np.random.default_rng(seed)
    name = scenario or str(rng.choice(SCENARIOS, p=_SCENARIO_P))
    highway = name == "highway"
    names, weights = [n for n, _ in _STREET_STYLES], [w for _, w in _STREET_STYLES]
    style = STYLES["highway" if highway else str(rng.choice(names, p=weights))]
    plan = _ego_plan(name, duration_s, rng)
    main = _random_road(0, 0.0, rng, highway)
    cross, path = _ego_route(plan, main, _random_road(1, 0.0, rng), duration_s, highway, rng)
    ego = Motion(path, plan.profile)

    times = np.arange(-0.1, duration_s + 0.1 + 1e-9, 0.1)
    xy, yaw, ego_speed = ego.state(times)[:3]
    reach = np.concatenate([xy, path.at(plan.profile.distance(times) + (plan.lead_gap or 0))[0]])
    x0, y0 = reach.min(axis=0)
    x1, y1 = reach.max(axis=0)
    m = _REGION_MARGIN
    region = (x0 - m, x1 + m, y0 - m, y1 + m)
    d = _DECOR_MARGIN
    decor = (x0 - d, x1 + d, y0 - d, y1 + d)
    grade = 0.04 if style.name in ("open", "highway") else 0.02
    grid = StreetGrid(
        x_roads=_parallel_roads(main, region[2] - 50, region[3] + 50,
                                (150.0, 300.0) if highway else (55.0, 110.0), rng),
        y_roads=_parallel_roads(cross, region[0] - 50, region[1] + 50,
                                (400.0, 600.0) if highway else (60.0, 130.0), rng),
        sidewalk=float(rng.uniform(2.5, 4.0)),
        curb=float(rng.uniform(0.0, 0.05) if highway else rng.uniform(0.1, 0.18)),
        grade=(float(rng.uniform(-grade, grade)), float(rng.uniform(-0.75, 0.75) * grade)),
        cross_slope=float(rng.uniform(0.01, 0.025)),
        relief=_relief(style, rng),
    )
    b = Builder(rng, grid, times, Track(xy, yaw, np.array(EGO_HALF) + 0.25), glazed=world.glazed,
                thicket_rng=np.random.default_rng([seed, 24]) if world.thickets else None)
    gaps = [g for g in (plan.lead_gap, -(plan.follow_gap or 0.0)) if g]
    if plan.lead_gap and rng.random() < 0.3:
        gaps.append(plan.lead_gap + rng.uniform(10.0, 25.0))
    ego_followers(b, path, plan.profile, gaps)
    passers(b, main, float(path.xy[1, 1]), ego_speed,
            duration_s, int(rng.integers(1, 4 if highway else 3)))
    if not highway:
        if plan.stop is not None:
            t_stop, t_go = max(plan.stop[0], -1.0), min(plan.stop[1], duration_s + 1.0)
            crossers(b, main, cross, (t_stop - 1.0, max(t_stop, t_go - 3.0)),
                     int(rng.integers(2, 7)))
            cross_traffic(b, main, cross, (t_stop, t_go), stopped_ego=True)
            queue_beside(b, main, float(path.xy[1, 1]), (t_stop, t_go))
        else:
            t_pass = float(times[np.argmin(np.abs(xy[:, 0] - cross.offset))])
            crossers(b, main, cross, (-3.0, duration_s), int(rng.integers(1, 5)))
            cross_traffic(b, main, cross, (t_pass, t_pass), stopped_ego=False)
    crowd = {"urban": 1.3, "suburban": 0.6, "open": 0.3, "highway": 0.0}[style.name]
    speed = (18.0, 32.0) if highway else (4.0, 15.0)
    for road in (main,) if highway else (main, cross):
        road_users(b, road, duration_s, speed)
        pedestrians(b, road, duration_s, crowd)
    scenery(b, style, region, decor)

    static, sway = b.static_shapes()
    semantic, instance, refl, agent = zip(*b.materials, strict=True)
    grass = {"urban": 0.03, "suburban": 0.08, "open": 0.15, "highway": 0.12}[style.name]
    return Scenario(name, duration_s, grid, ego, static, b.agents,
                    np.array(semantic, np.uint32), np.array(instance, np.uint32),
                    np.array(refl, np.float32), np.array(agent, np.int32), style.name, sway,
                    grass * float(rng.uniform(0.3, 1.5)), _suspension(rng))
