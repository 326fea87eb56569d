"""Moving road users: traffic in every lane, vehicles passing close alongside the ego, cars
that lead or follow it at its own speed, cross traffic, cyclists and pedestrians."""

from __future__ import annotations

import numpy as np

from motionbev_core.sim.builder import Builder
from motionbev_core.sim.kinematics import Motion, Path, SpeedProfile, steady, stop_go
from motionbev_core.sim.streets import Road
from motionbev_core.sim.things import vehicle_kind


def along_motion(road: Road, direction: int, lateral: float, profile: SpeedProfile,
                 t_anchor: float, a_anchor: float) -> Motion:
    """Travel along ``road`` at ``lateral``, at along-coordinate ``a_anchor`` at ``t_anchor``."""
    path = Path.build(road.point(0.0, lateral), road.heading(direction))
    return Motion(path, profile.anchored(t_anchor, direction * a_anchor))


def _ego_along(b: Builder, road: Road, t: float) -> float:
    i = int(np.clip(np.searchsorted(b.times, t), 0, len(b.times) - 1))
    return float(road.along(b.ego_track.xy[i]))


def _maybe_stop(rng: np.random.Generator, v: float, duration: float, p: float,
                wait: tuple[float, float], decel: float) -> SpeedProfile:
    if rng.random() >= p:
        return steady(v)
    return stop_go(v, rng.uniform(0.0, duration), rng.uniform(*wait), decel, decel, v)


def road_users(b: Builder, road: Road, duration: float, speed: tuple[float, float]) -> None:
    """Vehicles of every kind in every lane, cyclists at the lane edge; some stop and go."""
    rng = b.rng
    for direction in (1, -1):
        for lane in range(road.lanes):
            for _ in range(int(rng.integers(1, 4))):
                t = rng.uniform(-2.0, duration + 2.0)
                profile = _maybe_stop(rng, rng.uniform(*speed), duration, 0.3, (1.5, 6.0), 2.5)
                b.agent(vehicle_kind(rng), along_motion(
                    road, direction, road.lane(direction, lane), profile, t,
                    _ego_along(b, road, t) + rng.uniform(-70, 70)))
    for _ in range(int(rng.integers(0, 3))):
        direction = int(rng.choice([1, -1]))
        t = rng.uniform(0.0, duration)
        lateral = road.right(direction) * (road.lanes * road.lane_width - 0.7)
        profile = _maybe_stop(rng, rng.uniform(3.0, 7.0), duration, 0.15, (1.0, 4.0), 1.5)
        b.agent("bicycle", along_motion(road, direction, lateral, profile, t,
                                        _ego_along(b, road, t) + rng.uniform(-50, 50)))


def passers(b: Builder, road: Road, ego_lateral: float, ego_speed: np.ndarray,
            duration: float, n: int) -> None:
    """Vehicles, mostly long ones, that pass the ego 1-10 m to its side during the sequence:
    overtaking or being overtaken in a neighbouring lane, or oncoming."""
    rng = b.rng
    lanes = [(d, k) for d in (1, -1) for k in range(road.lanes)
             if abs(road.lane(d, k) - ego_lateral) > 1.0]
    for _ in range(n):
        direction, lane = lanes[int(rng.integers(len(lanes)))]
        t_pass = rng.uniform(0.15, 0.85) * duration
        i = int(np.clip(np.searchsorted(b.times, t_pass), 0, len(b.times) - 1))
        if direction > 0:
            v = max(0.0, float(ego_speed[i]) + rng.choice([-1, 1]) * rng.uniform(1.5, 8.0))
        else:
            v = rng.uniform(4.0, max(6.0, float(ego_speed[i]) + 2.0))
        kind = vehicle_kind(rng, large=0.6)
        b.agent(kind, along_motion(road, direction, road.lane(direction, lane), steady(v), t_pass,
                                   _ego_along(b, road, t_pass) + rng.uniform(-3.0, 3.0)))


def queue_beside(b: Builder, road: Road, ego_lateral: float, stop: tuple[float, float]) -> None:
    """While the ego waits at the stop line (``stop``: from, until): vehicles, many of them
    long, stop in the other lanes of its direction 1-4 m from its side (a queue at the lights)
    and pull away around when it does; where the road has parking, a truck or bus may stand
    at the kerb beside it. Large shapes close by that do not move by themselves."""
    rng = b.rng
    t0, t1 = stop
    along = _ego_along(b, road, t0)
    for lane in range(road.lanes):
        lateral = road.lane(1, lane)
        if abs(lateral - ego_lateral) <= 1.0 or rng.random() < 0.2:
            continue
        t_stop = t0 + rng.uniform(-1.5, 0.5)
        wait = max(0.5, t1 - t_stop + rng.uniform(-1.0, 1.5))
        profile = stop_go(rng.uniform(3.0, 10.0), t_stop, wait, rng.uniform(1.5, 3.5),
                          rng.uniform(1.0, 2.5), rng.uniform(4.0, 10.0))
        b.agent(vehicle_kind(rng, large=0.6),
                along_motion(road, 1, lateral, profile, t_stop, along + rng.uniform(-6.0, 4.0)))
    if road.parking and rng.random() < 0.6:
        lateral = road.parking_lateral(road.right(1), rng.uniform(-0.12, 0.12))
        b.thing(str(rng.choice(["truck", "bus"])),
                *road.point(along + rng.uniform(-6.0, 6.0), lateral), road.heading(1))


def _sidewalk_lateral(b: Builder, road: Road, side: int) -> float:
    return side * (road.half_width + b.rng.uniform(1.15, b.grid.sidewalk - 0.35))


def pedestrians(b: Builder, road: Road, duration: float, crowd: float) -> None:
    """Walkers on both sidewalks in both directions (some pause), and people standing."""
    rng = b.rng
    for side in (-1, 1):
        for _ in range(int(rng.poisson(4.0 * crowd))):
            direction = int(rng.choice([1, -1]))
            t = rng.uniform(0.0, duration)
            profile = _maybe_stop(rng, rng.uniform(0.6, 1.9), duration, 0.2, (2.0, 8.0), 1.0)
            along = _ego_along(b, road, t) + rng.uniform(-50, 50)
            b.agent("person", along_motion(road, direction, _sidewalk_lateral(b, road, side),
                                           profile, t, along))
        for _ in range(int(rng.poisson(1.0 * crowd))):
            t = rng.uniform(0.0, duration)
            x, y = road.point(_ego_along(b, road, t) + rng.uniform(-30, 30),
                              _sidewalk_lateral(b, road, side))
            b.thing("person", x, y, rng.uniform(-np.pi, np.pi))


def crossers(b: Builder, main: Road, cross: Road, window: tuple[float, float], n: int) -> None:
    """Pedestrians who walk to a crosswalk next to the intersection, wait, and cross."""
    rng, sw = b.rng, b.grid.sidewalk
    for _ in range(n):
        road, other = (main, cross) if rng.random() < 0.5 else (cross, main)
        a_cw = other.offset + rng.choice([1, -1]) * (other.half_width + 2.5)
        side, heading_sign = int(rng.choice([1, -1])), int(rng.choice([1, -1]))
        start = road.half_width + rng.uniform(1.15, sw - 0.35)
        approach = road.heading(heading_sign)
        turn1 = float((road.lateral_heading(-side) - approach + np.pi) % (2 * np.pi) - np.pi)
        turn2 = float(rng.choice([1, -1])) * np.pi / 2
        # The first turn (radius 0.5 m) ends on the crosswalk's centre line, heading across.
        x0, y0 = road.point(a_cw - 0.5 * heading_sign, side * (start + 0.5))
        pieces = [(0.5 * abs(turn1), turn1), (2 * start, 0.0), (0.5 * abs(turn2), turn2)]
        path = Path.build((x0, y0), approach, pieces)
        v = rng.uniform(1.0, 1.6)
        t_cross = rng.uniform(*window)
        wait = rng.uniform(0.5, 4.0)
        s_kerb = 0.5 * abs(turn1) + start - road.half_width - 0.3
        profile = stop_go(v, t_cross - wait, wait, 1.0, 1.5, v).anchored(t_cross - wait, s_kerb)
        b.agent("person", Motion(path, profile))


def cross_traffic(b: Builder, main: Road, cross: Road, window: tuple[float, float],
                  stopped_ego: bool) -> None:
    """Vehicles on the cross road. While the ego waits (``window`` = its stop) they drive
    through the intersection, some turning into the main road; otherwise they wait, queueing
    at their stop line, from before until after the ego passes (``window`` = its passing time
    twice), then go."""
    rng = b.rng
    for direction in (1, -1):
        for k in range(int(rng.integers(1, 4))):
            v = rng.uniform(5.0, 12.0)
            lane = int(rng.integers(cross.lanes))
            lateral = cross.lane(direction, lane)
            if stopped_ego:
                t = rng.uniform(*window)
                motion = along_motion(cross, direction, lateral, steady(v), t,
                                      main.offset + rng.uniform(-15, 15))
                if rng.random() < 0.3:
                    motion = _turning(main, cross, direction, lateral, v, t, rng)
            else:
                t_stop = window[0] - rng.uniform(2.0, 6.0)
                line = main.offset - direction * (main.half_width + 5.5 + 2.5 + 7.0 * k)
                wait = window[1] - t_stop + rng.uniform(2.0, 5.0)
                profile = stop_go(v, t_stop, wait, 2.5, 2.0, v)
                motion = along_motion(cross, direction, lateral, profile, t_stop, line)
            b.agent(vehicle_kind(rng), motion)


def _turning(main: Road, cross: Road, direction: int, lateral: float, v: float, t: float,
             rng: np.random.Generator) -> Motion:
    """A vehicle on the cross road that turns right into the main road's far lane."""
    heading = cross.heading(direction)
    out_dir = int(np.sign(np.cos(heading - np.pi / 2))) or 1
    lat_out = main.lane(-out_dir if direction > 0 else out_dir, main.lanes - 1)
    start_along = main.offset + lat_out - direction * 8.0
    radius = abs(lat_out - 0.0) + 3.0
    x0, y0 = cross.point(start_along - direction * radius, lateral)
    path = Path.build((x0, y0), heading, [(radius * np.pi / 2, -np.pi / 2)])
    v = min(v, 6.0)
    return Motion(path, steady(v).anchored(t, radius))


def ego_followers(b: Builder, path: Path, profile: SpeedProfile, gaps: list[float]) -> None:
    """Vehicles in the ego's lane ahead (gap > 0) / behind that mirror its speed (static
    relative to it); the first ahead is a car, the rest of any kind."""
    for k, gap in enumerate(gaps):
        kind = "car" if k == 0 else vehicle_kind(b.rng, large=0.4)
        b.agent(kind, Motion(path, SpeedProfile(profile.t, profile.v, profile.s0 + gap)))
