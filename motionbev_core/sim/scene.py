"""Procedural street scenarios for the LiDAR simulator: layout, motion, agents, ego vehicle.

A scenario is a Manhattan street grid on an inclined plane (grade up to 2 % per axis).
Roads have a parabolic crown, lane markings and often a parking strip; raised sidewalks
sit behind curbs; terrain fills the blocks. Buildings (with annexes) line the blocks, with
gaps that hold fences, hedges or trees; street lights, street trees, traffic lights and
parked cars line the streets near the ego's route. Cars, cyclists and pedestrians follow
lanes, sidewalks and crosswalks in both directions with stop-and-go speed profiles; any
proposal that would overlap the ego or another agent is dropped. The ego drives in the
right lane of the main street (+x), may turn at an intersection and may stop at its stop
line (right-hand traffic). Lengths in metres, times in seconds, angles in radians.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from motionbev_core.errors import ConfigError
from motionbev_core.sim.raycast import BOX, CYLINDER, ELLIPSOID, Hits, Rays, Shapes

# Raw SemanticKITTI ids.
ROAD, SIDEWALK, BUILDING, FENCE, VEGETATION, TRUNK, TERRAIN, POLE = 40, 48, 50, 51, 70, 71, 72, 80
CAR, PERSON, BICYCLIST = 10, 30, 31
MOVING_CLASS = {CAR: 252, BICYCLIST: 253, PERSON: 254}
MOVING_SPEED = 0.2  # m/s; slower agents are labelled static, as SemanticKITTI does

SCENARIOS = ("cruise", "stop_and_go", "turn", "standstill")
_SCENARIO_P = (0.3, 0.35, 0.2, 0.15)

# Hit-buffer owner ids of the ground; primitives follow.
GROUND_ROAD, GROUND_MARKING, GROUND_SIDEWALK, GROUND_TERRAIN = range(4)
_GROUND_MATERIALS = ((ROAD, 0.33), (ROAD, 0.8), (SIDEWALK, 0.4), (TERRAIN, 0.45))

EGO_HALF = (2.3, 1.0)         # ego footprint half extents (sensor above its centre)
PITCH_PER_ACCEL = 0.004       # rad of nose-down pitch per m/s^2 of braking
_FAR = 3000.0                 # paths extend this far beyond their defined pieces
_REGION_MARGIN = 100.0        # scenery is built this far around the ego's route
_DECOR_MARGIN = 80.0          # street furniture and parked cars this far


# ---------------------------------------------------------------- motion


@dataclass(frozen=True)
class SpeedProfile:
    """Speed piecewise linear between knots (constant outside); distance is its integral."""

    t: np.ndarray
    v: np.ndarray
    s0: float = 0.0  # distance at t[0]

    @classmethod
    def knots(cls, *pairs: tuple[float, float]) -> SpeedProfile:
        t, v = np.array(pairs, dtype=np.float64).T
        return cls(t, v)

    def anchored(self, t: float, s: float) -> SpeedProfile:
        """The same profile shifted so that ``distance(t) == s``."""
        return SpeedProfile(self.t, self.v, self.s0 + s - float(self.distance(np.array(t))))

    def speed(self, t: np.ndarray) -> np.ndarray:
        return np.interp(t, self.t, self.v)

    def _segment(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        k = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, len(self.t) - 2)
        dt = np.diff(self.t)
        accel = np.diff(self.v) / dt
        inside = (t >= self.t[0]) & (t < self.t[-1])
        return k, np.where(inside, accel[k], 0.0), dt

    def accel(self, t: np.ndarray) -> np.ndarray:
        return self._segment(t)[1]

    def distance(self, t: np.ndarray) -> np.ndarray:
        k, accel, dt = self._segment(t)
        steps = 0.5 * (self.v[1:] + self.v[:-1]) * dt
        s_knots = self.s0 + np.concatenate([[0.0], np.cumsum(steps)])
        tau = t - self.t[k]
        inside = s_knots[k] + self.v[k] * tau + 0.5 * accel * tau * tau
        before = self.s0 + self.v[0] * (t - self.t[0])
        after = s_knots[-1] + self.v[-1] * (t - self.t[-1])
        return np.where(t < self.t[0], before, np.where(t >= self.t[-1], after, inside))


@dataclass(frozen=True)
class Path:
    """A planar curve by arc length: vertices, and the heading along it (unwrapped)."""

    s: np.ndarray
    xy: np.ndarray
    heading: np.ndarray

    @classmethod
    def build(cls, start: tuple[float, float], heading: float,
              pieces: list[tuple[float, float]] = ()) -> Path:
        """From ``start``: pieces of (length, turn), straight when turn is 0, else an arc.

        The path continues straight for ``_FAR`` before the start and after the last piece.
        """
        xy = [np.array(start, dtype=np.float64) - _FAR * np.array([np.cos(heading),
                                                                   np.sin(heading)])]
        s, h = [-_FAR], [heading]
        xy.append(np.array(start, dtype=np.float64))
        s.append(0.0)
        h.append(heading)
        for length, turn in [*pieces, (_FAR, 0.0)]:
            steps = 1 if turn == 0 else max(2, int(np.ceil(length / 0.25)))
            for _ in range(steps):
                step, h0 = length / steps, h[-1]
                h1 = h0 + turn / steps
                if turn == 0:
                    delta = step * np.array([np.cos(h0), np.sin(h0)])
                else:
                    r = step / (h1 - h0)
                    delta = r * np.array([np.sin(h1) - np.sin(h0), np.cos(h0) - np.cos(h1)])
                xy.append(xy[-1] + delta)
                s.append(s[-1] + step)
                h.append(h1)
        return cls(np.array(s), np.array(xy), np.array(h))

    def at(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        xy = np.stack([np.interp(s, self.s, self.xy[:, 0]), np.interp(s, self.s, self.xy[:, 1])],
                      axis=-1)
        return xy, np.interp(s, self.s, self.heading)


@dataclass(frozen=True)
class Motion:
    """Where a vehicle or person is: a path travelled with a speed profile."""

    path: Path
    profile: SpeedProfile

    def state(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """xy [n, 2], yaw [n], speed [n], acceleration [n] at times ``t`` [n]."""
        t = np.asarray(t, dtype=np.float64)
        xy, yaw = self.path.at(self.profile.distance(t))
        return xy, yaw, self.profile.speed(t), self.profile.accel(t)


# ---------------------------------------------------------------- streets


@dataclass(frozen=True)
class Road:
    """A straight two-way road; ``axis`` 0 runs along x (centre y = offset), 1 along y."""

    axis: int
    offset: float
    lanes: int          # per direction
    lane_width: float
    parking: bool       # a 2.3 m parking strip on each side, else a 0.4 m gutter

    @property
    def half_width(self) -> float:
        return self.lanes * self.lane_width + (2.3 if self.parking else 0.4)

    def heading(self, direction: int) -> float:
        """World heading of travel along the road; ``direction`` +1 or -1."""
        base = 0.0 if self.axis == 0 else np.pi / 2
        return base if direction > 0 else base + np.pi

    def right(self, direction: int) -> int:
        """Sign of the lateral coordinate on the right of travel (right-hand traffic)."""
        return -direction if self.axis == 0 else direction

    def lane(self, direction: int, index: int) -> float:
        """Lateral offset of a lane centre (index 0 next to the centre line)."""
        return self.right(direction) * (index + 0.5) * self.lane_width

    def point(self, along: float, lateral: float) -> tuple[float, float]:
        if self.axis == 0:
            return along, self.offset + lateral
        return self.offset + lateral, along

    def along(self, xy: np.ndarray) -> np.ndarray:
        return xy[..., 0] if self.axis == 0 else xy[..., 1]

    def lateral_heading(self, sign: int) -> float:
        """Heading of travel towards lateral sign ``sign`` (across the road)."""
        if self.axis == 0:
            return np.pi / 2 * sign
        return 0.0 if sign > 0 else np.pi


@dataclass
class _Where:
    """Where ground points lie in the street grid."""

    on_x: np.ndarray    # on a road running along x
    on_y: np.ndarray    # on a road running along y
    ix: np.ndarray      # index of that x-road (valid where on_x)
    iy: np.ndarray
    bx0: np.ndarray     # bounds of the block the point is next to / in
    bx1: np.ndarray
    by0: np.ndarray
    by1: np.ndarray

    @property
    def road(self) -> np.ndarray:
        return self.on_x | self.on_y

    def take(self, idx: np.ndarray) -> _Where:
        return _Where(*(getattr(self, f)[idx] for f in self.__dataclass_fields__))


def _axis_blocks(centres: np.ndarray, halves: np.ndarray, v: np.ndarray):
    n = len(centres)
    i = np.searchsorted(centres, v)
    lo_i, hi_i = np.clip(i - 1, 0, n - 1), np.clip(i, 0, n - 1)
    lo = np.where(i > 0, centres[lo_i] + halves[lo_i], -np.inf)
    hi = np.where(i < n, centres[hi_i] - halves[hi_i], np.inf)
    on_lo = v < lo
    return lo, hi, on_lo | (v > hi), np.where(on_lo, lo_i, hi_i)


@dataclass(frozen=True)
class StreetGrid:
    """Ground of the scene: z = grade . (x, y), roads crowned, blocks raised by ``curb``."""

    x_roads: tuple[Road, ...]   # sorted by offset
    y_roads: tuple[Road, ...]
    sidewalk: float
    curb: float
    grade: tuple[float, float]
    cross_slope: float          # slope of the crown at the road edge

    def _arrays(self, roads: tuple[Road, ...]) -> tuple[np.ndarray, ...]:
        return (np.array([r.offset for r in roads]), np.array([r.half_width for r in roads]),
                np.array([r.lanes for r in roads]), np.array([r.lane_width for r in roads]))

    def where(self, x: np.ndarray, y: np.ndarray) -> _Where:
        xc, xh = self._arrays(self.y_roads)[:2]
        yc, yh = self._arrays(self.x_roads)[:2]
        bx0, bx1, on_y, iy = _axis_blocks(xc, xh, x)
        by0, by1, on_x, ix = _axis_blocks(yc, yh, y)
        return _Where(on_x, on_y, ix, iy, bx0, bx1, by0, by1)

    def _crown(self, w: _Where) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Crown of the road under each point: depth = k * (u - centre)^2 below the plane,
        u = y on a road along x, else x; k = 0 off roads and in intersections."""
        yc, yh = self._arrays(self.x_roads)[:2]
        xc, xh = self._arrays(self.y_roads)[:2]
        only_x, only_y = w.on_x & ~w.on_y, w.on_y & ~w.on_x
        k = np.where(only_x, self.cross_slope / (2.0 * yh[w.ix]),
                     np.where(only_y, self.cross_slope / (2.0 * xh[w.iy]), 0.0))
        return k, np.where(only_x, yc[w.ix], xc[w.iy]), only_x

    def height(self, xy: np.ndarray) -> np.ndarray:
        """Ground height [n] at world points ``xy`` [n, 2]."""
        x, y = xy[..., 0], xy[..., 1]
        w = self.where(x, y)
        base = self.grade[0] * x + self.grade[1] * y
        k, centre, along_x = self._crown(w)
        crown = k * (np.where(along_x, y, x) - centre) ** 2
        return base + np.where(w.road, -crown, self.curb)

    @property
    def normal(self) -> np.ndarray:
        n = np.array([-self.grade[0], -self.grade[1], 1.0])
        return n / np.linalg.norm(n)

    def _raised_class(self, w: _Where, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        edge = np.minimum(np.minimum(x - w.bx0, w.bx1 - x), np.minimum(y - w.by0, w.by1 - y))
        return np.where(edge < self.sidewalk, GROUND_SIDEWALK, GROUND_TERRAIN)

    def _markings(self, w: _Where, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Bool: road points painted white (centre, lane and edge lines, zebra crossings)."""
        yc, yh, ylanes, ywidth = self._arrays(self.x_roads)
        xc, xh, xlanes, xwidth = self._arrays(self.y_roads)
        along_x = w.on_x & ~w.on_y
        lat = np.where(along_x, y - yc[w.ix], x - xc[w.iy])
        along = np.where(along_x, x, y)
        to_junction = np.where(along_x, np.minimum(x - w.bx0, w.bx1 - x),
                               np.minimum(y - w.by0, w.by1 - y))
        lanes = np.where(along_x, ylanes[w.ix], xlanes[w.iy])
        width = np.where(along_x, ywidth[w.ix], xwidth[w.iy])
        half = np.where(along_x, yh[w.ix], xh[w.iy])
        a = np.abs(lat)
        dashed = (np.mod(along, 9.0) < 3.0) & (to_junction > 5.0)
        lines = ((a < 0.08) & dashed) | ((lanes == 2) & (np.abs(a - width) < 0.06) & dashed)
        lines |= (np.abs(a - lanes * width) < 0.07) & (to_junction > 5.0)
        zebra = (to_junction > 1.0) & (to_junction < 4.0) & (np.mod(lat, 1.0) < 0.5)
        return (w.on_x ^ w.on_y) & (lines | (zebra & (a < half - 0.3)))

    def cast(self, rays: Rays, origin_world: np.ndarray, hits: Hits) -> None:
        """Intersect every ray with the ground (road, curbs, sidewalks, terrain) into ``hits``.

        ``origin_world`` is the caster frame's origin in the world.
        """
        ga, gb = self.grade
        d = rays.dirs
        den = d[..., 2] - ga * d[..., 0] - gb * d[..., 1]   # descent rate below the plane
        r_idx, c_idx = np.nonzero(den < -1e-6)
        o = (rays.origin.astype(np.float64) + origin_world)[c_idx]
        t, owner, cos = self._hits(o, d[r_idx, c_idx].astype(np.float64),
                                   den[r_idx, c_idx].astype(np.float64),
                                   ga * o[:, 0] + gb * o[:, 1] - o[:, 2])
        shape = d.shape[:2]
        full_t = np.full(shape, np.inf, np.float32)
        full_t[r_idx, c_idx] = t
        full_owner = np.full(shape, -1, np.int32)
        full_owner[r_idx, c_idx] = owner
        full_cos = np.zeros(shape, np.float32)
        full_cos[r_idx, c_idx] = cos
        hits.update(slice(0, shape[0]), slice(0, shape[1]), full_t, full_owner, full_cos)

    def _hits(self, o, d, den, num) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Ray parameter, owner id and |cos| of incidence of descending rays [n].

        ``num`` is the plane's height minus the ray origin's. A ray meets the raised level
        at t1 and the road level at t0 > t1: it hits a block at t1, else the crowned road
        after t0, else the face of the kerb where it enters the block it lands in.
        """
        t = (num + self.curb) / den
        w = self.where(o[:, 0] + t * d[:, 0], o[:, 1] + t * d[:, 1])
        owner = np.where(w.road, GROUND_ROAD,
                         self._raised_class(w, o[:, 0] + t * d[:, 0], o[:, 1] + t * d[:, 1]))
        cos = np.abs(d @ self.normal)

        low = np.nonzero(w.road)[0]
        lo, lo_d = o[low], d[low]
        t0 = num[low] / den[low]
        w0 = self.where(lo[:, 0] + t0 * lo_d[:, 0], lo[:, 1] + t0 * lo_d[:, 1])
        road = np.nonzero(w0.road)[0]
        t_road = self._road_hit(lo[road], lo_d[road], den[low][road], num[low][road], t0[road],
                                w0.take(road))
        p = lo[road] + t_road[:, None] * lo_d[road]
        w_end = self.where(p[:, 0], p[:, 1])
        stays = w_end.road   # else it sinks below the crown only past the road's edge
        t[low[road[stays]]] = t_road[stays]
        marked = self._markings(w_end.take(stays), p[stays, 0], p[stays, 1])
        owner[low[road[stays][marked]]] = GROUND_MARKING

        kerb = np.concatenate([np.nonzero(~w0.road)[0], road[~stays]])
        block = w0.take(~w0.road), w_end.take(~stays)
        bounds = [np.concatenate([getattr(b, f) for b in block]) for f in ("bx0", "bx1",
                                                                             "by0", "by1")]
        tx = _slab_entry(lo[kerb, 0], lo_d[kerb, 0], bounds[0], bounds[1])
        ty = _slab_entry(lo[kerb, 1], lo_d[kerb, 1], bounds[2], bounds[3])
        t_end = np.concatenate([t0[~w0.road], t_road[~stays]])
        t[low[kerb]] = np.clip(np.maximum(tx, ty), t[low[kerb]], t_end)
        owner[low[kerb]] = GROUND_SIDEWALK
        cos[low[kerb]] = np.where(tx > ty, np.abs(lo_d[kerb, 0]), np.abs(lo_d[kerb, 1]))
        return t, owner, cos

    def _road_hit(self, o, d, den, num, t0, w0: _Where) -> np.ndarray:
        """Ray parameter where rays hit the crowned road they are over at the plane hit
        ``t0``: Newton steps, kept between t0 and the hit of the plane lowered by the
        deepest crown."""
        k, centre, along_x = self._crown(w0)
        u0 = np.where(along_x, o[:, 1], o[:, 0]) - centre
        du = np.where(along_x, d[:, 1], d[:, 0])
        widest = max(r.half_width for r in (*self.x_roads, *self.y_roads))
        t_deep = (num - self.cross_slope * widest / 2.0) / den
        t = t0
        for _ in range(3):
            u = u0 + t * du
            f = num - t * den - k * u * u       # plane - crown - ray height, negated
            t = np.clip(t + f / (den + 2.0 * k * u * du), t0, t_deep)
        return t


def _slab_entry(o: np.ndarray, d: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        t_lo, t_hi = (lo - o) / d, (hi - o) / d
    entry = np.minimum(t_lo, t_hi)
    return np.where(np.isnan(entry), -np.inf, entry)


# ---------------------------------------------------------------- things and scenarios


@dataclass(frozen=True)
class Part:
    """One primitive of a thing, in its frame (x forward, z up from the ground below it)."""

    kind: int
    size: tuple[float, float, float]
    offset: tuple[float, float, float]
    reflectivity: float


@dataclass(frozen=True)
class Agent:
    """A car, cyclist or pedestrian that follows a Motion; ``owners[i]`` labels part i."""

    semantic: int
    instance: int
    motion: Motion
    parts: tuple[Part, ...]
    owners: tuple[int, ...]


def _car_parts(rng: np.random.Generator) -> tuple[tuple[Part, ...], tuple[float, float]]:
    van = rng.random() < 0.12
    length = rng.uniform(4.8, 5.6) if van else rng.uniform(3.9, 4.9)
    width = rng.uniform(1.9, 2.05) if van else rng.uniform(1.7, 1.9)
    height = rng.uniform(1.9, 2.3) if van else rng.uniform(1.4, 1.65)
    paint = rng.uniform(0.1, 0.6)
    waist = 0.58 * height
    parts = (
        Part(BOX, (length / 2, width / 2, (waist - 0.15) / 2), (0.0, 0.0, (waist + 0.15) / 2),
             paint),
        Part(BOX, (0.27 * length, 0.44 * width, (height - waist) / 2),
             (-0.06 * length, 0.0, (height + waist) / 2), 0.5 * paint),
    )
    return parts, (length / 2, width / 2)


def _cyclist_parts(rng: np.random.Generator) -> tuple[tuple[Part, ...], tuple[float, float]]:
    parts = (
        Part(BOX, (0.88, 0.08, 0.5), (0.0, 0.0, 0.5), rng.uniform(0.25, 0.45)),
        Part(BOX, (0.28, 0.25, 0.38), (-0.12, 0.0, 1.32), rng.uniform(0.2, 0.4)),
    )
    return parts, (0.9, 0.3)


def _person_parts(rng: np.random.Generator) -> tuple[tuple[Part, ...], tuple[float, float]]:
    k = rng.uniform(0.9, 1.08)
    cloth = rng.uniform(0.2, 0.45)
    parts = (
        Part(CYLINDER, (0.21 * k, 0.21 * k, 1.5 * k), (0.0, 0.0, 0.0), cloth),
        Part(ELLIPSOID, (0.11 * k, 0.11 * k, 0.13 * k), (0.0, 0.0, 1.62 * k), 0.3),
    )
    return parts, (0.25, 0.25)


_PARTS = {CAR: _car_parts, BICYCLIST: _cyclist_parts, PERSON: _person_parts}


def _stop_go(v: float, t_stop: float, wait: float, decel: float, accel: float,
             v_after: float) -> SpeedProfile:
    """Cruise at v, brake to stand still at ``t_stop``, wait, then accelerate to v_after."""
    t_go = t_stop + wait
    return SpeedProfile.knots((t_stop - v / decel - 1e3, v), (t_stop - v / decel, v),
                              (t_stop, 0.0), (t_go, 0.0), (t_go + v_after / accel, v_after),
                              (t_go + v_after / accel + 1e3, v_after))


def _steady(v: float) -> SpeedProfile:
    return SpeedProfile.knots((-1e3, v), (1e3, v))


@dataclass
class Scenario:
    """A generated street scene: ground, static shapes, agents, ego motion, owner tables.

    Owner tables (``semantic``, ``instance``, ``reflectivity``, ``agent``) are indexed by
    the ids in the hit buffer: the ground's four ids first, then every primitive.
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

    def ego_pose(self, t: np.ndarray, mount_height: float) -> np.ndarray:
        """T_world_sensor [n, 4, 4] at times ``t`` [n]: on the road, tilted with the grade,
        pitched nose-down when braking, sensor ``mount_height`` above the ground."""
        xy, yaw, _, accel = self.ego.state(np.atleast_1d(t))
        ga, gb = self.grid.grade
        up = self.grid.normal
        fwd = np.stack([np.cos(yaw), np.sin(yaw), ga * np.cos(yaw) + gb * np.sin(yaw)], axis=1)
        fwd /= np.linalg.norm(fwd, axis=1, keepdims=True)
        left = np.cross(up, fwd)
        pitch = (-PITCH_PER_ACCEL * accel)[:, None]
        x_axis = np.cos(pitch) * fwd - np.sin(pitch) * up
        z_axis = np.sin(pitch) * fwd + np.cos(pitch) * up
        pose = np.tile(np.eye(4), (len(yaw), 1, 1))
        pose[:, :3, 0], pose[:, :3, 1], pose[:, :3, 2] = x_axis, left, z_axis
        ground = np.concatenate([xy, self.grid.height(xy)[:, None]], axis=1)
        pose[:, :3, 3] = ground + mount_height * up
        return pose

    def agent_speeds(self, agents: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Speed [len(agents), n] of the given agents at times ``t`` [n]."""
        out = np.empty((len(agents), len(t)))
        for row, i in enumerate(agents):
            out[row] = self.agents[i].motion.profile.speed(t)
        return out

    def agent_shapes(self, stamp: float, half_sweep: float, origin: np.ndarray,
                     reach: float) -> Shapes:
        """Parts of the agents within ``reach`` of ``origin`` at ``stamp``, in the caster
        frame (world minus ``origin``), moving as fitted over stamp +- ``half_sweep``."""
        times = stamp + np.array([-half_sweep, 0.0, half_sweep])
        kind, size, owner, poses = [], [], [], []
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
        pose = np.array(poses).reshape(-1, 3, 4)   # [P, (before, at, after), (x, y, z, yaw)]
        vel = (pose[:, 2] - pose[:, 0]) / (2.0 * half_sweep)
        acc = (pose[:, 2] - 2.0 * pose[:, 1] + pose[:, 0]) / half_sweep ** 2
        return Shapes(np.array(kind, np.int8), np.array(size).reshape(-1, 3), pose[:, 1, :3],
                      pose[:, 1, 3], np.array(owner, np.int32), vel, acc)


def _overlaps(c1, y1, h1, c2, y2, h2) -> np.ndarray:
    """Separating-axis test of oriented rectangles (centre, yaw, half extents), broadcast
    over leading axes: True where they overlap."""
    def axes(yaw):
        u = np.stack([np.cos(yaw), np.sin(yaw)], -1)
        return u, np.stack([-u[..., 1], u[..., 0]], -1)

    u1, v1 = axes(y1)
    u2, v2 = axes(y2)
    d = c2 - c1
    separated = np.zeros(d.shape[:-1], bool)
    for axis in (u1, v1, u2, v2):
        reach = sum(h[..., k] * np.abs((e * axis).sum(-1))
                    for h, edges in ((h1, (u1, v1)), (h2, (u2, v2)))
                    for k, e in enumerate(edges))
        separated |= np.abs((d * axis).sum(-1)) > reach
    return ~separated


@dataclass
class _Track:
    xy: np.ndarray    # [T, 2]
    yaw: np.ndarray   # [T]
    half: np.ndarray  # [2], with margin


@dataclass
class _Builder:
    """Accumulates shapes, owner tables and agents; rejects agents that would collide."""

    rng: np.random.Generator
    grid: StreetGrid
    times: np.ndarray
    ego_track: _Track
    shapes: list[tuple] = field(default_factory=list)
    materials: list[tuple[int, int, float, int]] = field(
        default_factory=lambda: [(sem, 0, refl, -1) for sem, refl in _GROUND_MATERIALS])
    agents: list[Agent] = field(default_factory=list)
    tracks: list[_Track] = field(default_factory=list)
    next_instance: int = 1

    def owner(self, semantic: int, reflectivity: float, instance: int = 0, agent: int = -1) -> int:
        self.materials.append((semantic, instance, reflectivity, agent))
        return len(self.materials) - 1

    def add(self, kind: int, size, center, yaw: float, semantic: int, reflectivity: float,
            instance: int = 0) -> None:
        self.shapes.append((kind, tuple(size), tuple(center), yaw,
                            self.owner(semantic, reflectivity, instance)))

    def ground_z(self, x: float, y: float) -> float:
        return float(self.grid.height(np.array([[x, y]]))[0])

    def _instance(self) -> int:
        self.next_instance += 1
        return self.next_instance - 1

    def _free(self, track: _Track) -> bool:
        others = [self.ego_track, *self.tracks]
        xy = np.stack([o.xy for o in others])
        yaw = np.stack([o.yaw for o in others])
        half = np.stack([o.half for o in others])[:, None, :]
        return not _overlaps(xy, yaw, half, track.xy[None], track.yaw[None],
                             track.half[None, None]).any()

    def thing(self, semantic: int, x: float, y: float, yaw: float) -> bool:
        """A parked car or standing person (static shapes with an instance id)."""
        parts, half = _PARTS[semantic](self.rng)
        n = len(self.times)
        track = _Track(np.tile([x, y], (n, 1)), np.full(n, yaw), np.array(half) + 0.2)
        if not self._free(track):
            return False
        self.tracks.append(track)
        instance, z, c, s = self._instance(), self.ground_z(x, y), np.cos(yaw), np.sin(yaw)
        for p in parts:
            dx, dy, dz = p.offset
            self.add(p.kind, p.size, (x + c * dx - s * dy, y + s * dx + c * dy, z + dz), yaw,
                     semantic, p.reflectivity, instance)
        return True

    def agent(self, semantic: int, motion: Motion, reach: float = 110.0) -> bool:
        """Add a moving thing if it ever comes within ``reach`` of the ego and collides with
        nothing; return whether it was added."""
        xy, yaw = motion.state(self.times)[:2]
        if np.hypot(*(xy - self.ego_track.xy).T).min() > reach:
            return False
        parts, half = _PARTS[semantic](self.rng)
        track = _Track(xy, yaw, np.array(half) + 0.25)
        if not self._free(track):
            return False
        self.tracks.append(track)
        instance, index = self._instance(), len(self.agents)
        owners = tuple(self.owner(semantic, p.reflectivity, instance, index) for p in parts)
        self.agents.append(Agent(semantic, instance, motion, parts, owners))
        return True

    def static_shapes(self) -> Shapes:
        kind, size, center, yaw, owner = zip(*self.shapes, strict=True)
        return Shapes(np.array(kind, np.int8), np.array(size, np.float64),
                      np.array(center, np.float64), np.array(yaw, np.float64),
                      np.array(owner, np.int32))


# ---------------------------------------------------------------- the ego's plan and route


@dataclass(frozen=True)
class _EgoPlan:
    profile: SpeedProfile
    stop: tuple[float, float] | None   # (t_stop, t_go) when the ego waits at the stop line
    turn: int                           # 0 straight, +1 left, -1 right at the intersection
    lead_gap: float | None              # a car ahead in the ego's lane, mirroring its speed
    follow_gap: float | None            # a car behind


def _ego_plan(name: str, duration: float, rng: np.random.Generator) -> _EgoPlan:
    stop, turn = None, 0
    if name == "standstill":
        profile, stop = _steady(0.0), (-1e3, 1e3)
    elif name == "stop_and_go":
        decel = rng.uniform(1.5, 3.0)
        v = min(rng.uniform(4.0, 11.0), decel * 0.25 * duration)
        t_stop = rng.uniform(0.05, 0.2) * duration + v / decel
        wait = max(2.0, rng.uniform(0.25, 0.4) * duration)
        turn = int(rng.choice([0, 1, -1], p=[0.6, 0.2, 0.2]))
        # Turning after the stop: pull away gently so the turn stays below ~5 m/s^2.
        accel = rng.uniform(0.8, 1.5) if turn else rng.uniform(1.0, 2.5)
        profile = _stop_go(v, t_stop, wait, decel, accel, rng.uniform(4.0, 11.0))
        stop = (t_stop, t_stop + wait)
    elif name == "turn":
        profile, turn = _steady(rng.uniform(3.0, 5.5)), int(rng.choice([1, -1]))
    else:
        v0, v1 = rng.uniform(3.0, 12.0, 2)
        t_change = rng.uniform(0.0, 0.6) * duration
        ramp = abs(v1 - v0) / rng.uniform(0.8, 2.0) + 1e-3
        profile = SpeedProfile.knots((t_change - 1e3, v0), (t_change, v0),
                                     (t_change + ramp, v1), (t_change + ramp + 1e3, v1))
    lead = rng.uniform(10.0, 25.0) if rng.random() < 0.4 else None
    follow = rng.uniform(9.0, 20.0) if rng.random() < 0.25 else None
    return _EgoPlan(profile.anchored(0.0, 0.0), stop, turn, lead, follow)


def _random_road(axis: int, offset: float, rng: np.random.Generator) -> Road:
    return Road(axis, offset, lanes=1 if rng.random() < 0.65 else 2,
                lane_width=float(rng.uniform(3.0, 3.5)), parking=bool(rng.random() < 0.65))


def _turn_radius(main: Road, cross: Road, lateral_in: float, lateral_out: float, turn: int,
                 rng: np.random.Generator) -> float:
    if turn > 0:
        return abs(lateral_in) + abs(lateral_out) + rng.uniform(2.0, 4.0)
    # Right turn: keep the inner kerb corner at least 1.5 m from the path.
    room = min(main.half_width - abs(lateral_in), cross.half_width - abs(lateral_out))
    return float(np.clip((np.sqrt(2.0) * room - 1.5) / (np.sqrt(2.0) - 1.0), 4.0, 9.0))


def _ego_route(plan: _EgoPlan, main: Road, cross: Road, duration: float,
               rng: np.random.Generator) -> tuple[Road, Path]:
    """Place the cross road (intersection) and build the ego's path; return both."""
    lane = main.lanes - 1 if rng.random() < 0.7 else 0
    lateral_in = main.lane(+1, lane)
    lateral_out = cross.lane(plan.turn, cross.lanes - 1) if plan.turn else 0.0
    radius = _turn_radius(main, cross, lateral_in, lateral_out, plan.turn, rng) if plan.turn else 0
    front = (plan.lead_gap or 0.0) + EGO_HALF[0]
    if plan.stop is not None:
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


# ---------------------------------------------------------------- static scenery


def _tree(b: _Builder, x: float, y: float) -> None:
    rng = b.rng
    z = b.ground_z(x, y)
    rh, rv = rng.uniform(1.3, 3.0), rng.uniform(1.2, 2.5)
    crown = max(rng.uniform(2.2, 3.5) + 0.5 * rv, 2.9 + rv)
    b.add(CYLINDER, (rng.uniform(0.12, 0.25),) * 2 + (crown + 0.2,), (x, y, z - 0.2), 0.0,
          TRUNK, rng.uniform(0.25, 0.35))
    refl = rng.uniform(0.35, 0.55)
    b.add(ELLIPSOID, (rh, rh, rv), (x, y, z + crown), 0.0, VEGETATION, refl)
    for _ in range(2):
        k = rng.uniform(0.55, 0.8)
        off = rng.uniform(-0.5, 0.5, 2) * rh
        b.add(ELLIPSOID, (k * rh, k * rh, k * rv),
              (x + off[0], y + off[1], z + crown + rng.uniform(-0.2, 0.4) * rv), 0.0,
              VEGETATION, refl)


def _road_box(b: _Builder, road: Road, along: float, lateral: float, length: float, depth: float,
              bottom: float, height: float, semantic: int, reflectivity: float) -> None:
    """A box aligned with ``road``: ``length`` along it, ``depth`` across, from ``bottom``."""
    x, y = road.point(along, lateral)
    z = b.ground_z(x, y) + bottom
    b.add(BOX, (length / 2, depth / 2, height / 2), (x, y, z + height / 2),
          road.heading(+1), semantic, reflectivity)


def _buildings(b: _Builder, road: Road, side: int, a0: float, a1: float, depth_max: float) -> None:
    """Buildings along one side of ``road`` from a0 to a1, gaps with fences, hedges, trees."""
    rng = b.rng
    line = road.half_width + b.grid.sidewalk
    storey = rng.uniform(5.0, 16.0)
    a = a0 + rng.uniform(0.0, 3.0)
    while a1 - a > 4.0:
        width = min(rng.uniform(8.0, 28.0), a1 - a)
        setback = rng.uniform(0.0, 3.0)
        depth = min(rng.uniform(8.0, 16.0), max(depth_max - setback, 4.0))
        height = float(np.clip(storey * rng.uniform(0.6, 1.5), 3.5, 30.0))
        refl = rng.uniform(0.2, 0.55)
        front = line + setback
        _road_box(b, road, a + width / 2, side * (front + depth / 2), width, depth, -1.0,
                  height + 1.0, BUILDING, refl)
        annex = min(rng.uniform(4.0, 8.0), depth_max - setback - depth)
        if rng.random() < 0.3 and annex > 2.0:
            _road_box(b, road, a + width * rng.uniform(0.3, 0.7),
                      side * (front + depth + annex / 2), width * rng.uniform(0.4, 0.8),
                      annex + 0.5, -1.0,
                      height * rng.uniform(0.4, 1.3) + 1.0, BUILDING, refl)
        a += width
        if rng.random() < 0.45:
            gap = min(rng.uniform(2.0, 10.0), a1 - a)
            _gap_filler(b, road, side, a, gap, line)
            a += gap


def _gap_filler(b: _Builder, road: Road, side: int, a: float, gap: float, line: float) -> None:
    rng = b.rng
    pick = rng.random()
    if pick < 0.4:
        thick = rng.uniform(0.05, 0.2)
        _road_box(b, road, a + gap / 2, side * (line + 0.2 + thick / 2), gap, thick, -0.2,
                  rng.uniform(1.1, 2.2), FENCE, rng.uniform(0.2, 0.5))
    elif pick < 0.65:
        depth = rng.uniform(0.6, 1.2)
        _road_box(b, road, a + gap / 2, side * (line + 0.3 + depth / 2), gap, depth, -0.2,
                  rng.uniform(1.0, 1.8), VEGETATION, rng.uniform(0.35, 0.55))
    elif rng.random() < 0.5:
        _tree(b, *road.point(a + gap / 2, side * (line + rng.uniform(2.0, 5.0))))


def _street_furniture(b: _Builder, road: Road, side: int, a0: float, a1: float) -> None:
    """Street lights, street trees and parked cars along one side of ``road``."""
    rng, hw = b.rng, road.half_width
    poles = np.arange(a0 + rng.uniform(2.0, 10.0), a1, rng.uniform(20.0, 35.0))
    for a in poles:
        x, y = road.point(a, side * (hw + 0.45))
        b.add(CYLINDER, (rng.uniform(0.08, 0.15),) * 2 + (rng.uniform(5.0, 9.0),),
              (x, y, b.ground_z(x, y) - 0.1), 0.0, POLE, rng.uniform(0.3, 0.6))
    if rng.random() < 0.6:
        for a in np.arange(a0 + rng.uniform(3.0, 8.0), a1, rng.uniform(8.0, 14.0)):
            if len(poles) == 0 or np.abs(poles - a).min() > 2.5:
                _tree(b, *road.point(a, side * (hw + rng.uniform(0.65, 0.8))))
    if road.parking:
        occupancy = rng.uniform(0.3, 0.8)
        a = a0 + rng.uniform(1.0, 4.0)
        while a1 - a > 5.5:
            slot = rng.uniform(5.3, 7.0)
            if rng.random() < occupancy:
                lateral = side * (hw - 1.25 + rng.uniform(-0.12, 0.12))
                yaw = road.heading(int(rng.choice([1, -1]))) + rng.normal(0.0, 0.02)
                b.thing(CAR, *road.point(a + slot / 2, lateral), yaw)
            a += slot


def _traffic_lights(b: _Builder, xr: Road, yr: Road) -> None:
    for sx in (-1, 1):
        for sy in (-1, 1):
            x = yr.offset + sx * (yr.half_width + 0.5)
            y = xr.offset + sy * (xr.half_width + 0.5)
            z, height = b.ground_z(x, y), b.rng.uniform(4.0, 5.0)
            b.add(CYLINDER, (0.12, 0.12, height), (x, y, z - 0.1), 0.0, POLE, 0.45)
            b.add(BOX, (0.15, 0.15, 0.45), (x, y, z + height + 0.35), 0.0, POLE, 0.3)


def _scenery(b: _Builder, region: tuple[float, float, float, float],
             decor: tuple[float, float, float, float]) -> None:
    """Buildings within ``region`` (x0, x1, y0, y1); furniture and parked cars within ``decor``."""
    grid, sw = b.grid, b.grid.sidewalk
    for roads, crossing in ((grid.x_roads, grid.y_roads), (grid.y_roads, grid.x_roads)):
        axis = roads[0].axis
        lo, hi = region[2 * axis], region[2 * axis + 1]
        d_lo, d_hi = decor[2 * axis], decor[2 * axis + 1]
        across_lo, across_hi = region[2 - 2 * axis], region[3 - 2 * axis]
        # Corner buildings belong to the x-roads, so y-road frontages keep clear of corners.
        margin = sw + 0.5 if axis == 0 else sw + 24.0
        edges = [-np.inf] + [e for c in crossing
                             for e in (c.offset - c.half_width, c.offset + c.half_width)] + [np.inf]
        spans = list(zip(edges[::2], edges[1::2], strict=True))
        for i, road in enumerate(roads):
            if not across_lo <= road.offset <= across_hi:
                continue
            near = decor[2 - 2 * axis] <= road.offset <= decor[3 - 2 * axis]
            for side in (-1, 1):
                j = i + side
                depth_max = 16.0
                if 0 <= j < len(roads):
                    block = abs(roads[j].offset - road.offset) - road.half_width
                    block -= roads[j].half_width + 2 * sw
                    depth_max = min(16.0, block / 2 - 1.0)
                for e0, e1 in spans:
                    a0, a1 = max(e0 + margin, lo), min(e1 - margin, hi)
                    if a1 > a0:
                        _buildings(b, road, side, a0, a1, depth_max)
                    f0, f1 = max(e0 + sw + 1.0, d_lo), min(e1 - sw - 1.0, d_hi)
                    if near and f1 > f0:
                        _street_furniture(b, road, side, f0, f1)
    for xr in grid.x_roads:
        for yr in grid.y_roads:
            if decor[0] <= yr.offset <= decor[1] and decor[2] <= xr.offset <= decor[3]:
                _traffic_lights(b, xr, yr)


# ---------------------------------------------------------------- agents


def _along_motion(road: Road, direction: int, lateral: float, profile: SpeedProfile,
                  t_anchor: float, a_anchor: float) -> Motion:
    """Travel along ``road`` at ``lateral``, at along-coordinate ``a_anchor`` at ``t_anchor``."""
    path = Path.build(road.point(0.0, lateral), road.heading(direction))
    return Motion(path, profile.anchored(t_anchor, direction * a_anchor))


def _ego_along(b: _Builder, road: Road, t: float) -> float:
    i = int(np.clip(np.searchsorted(b.times, t), 0, len(b.times) - 1))
    return float(road.along(b.ego_track.xy[i]))


def _maybe_stop(rng: np.random.Generator, v: float, duration: float, p: float,
                wait: tuple[float, float], decel: float) -> SpeedProfile:
    if rng.random() >= p:
        return _steady(v)
    return _stop_go(v, rng.uniform(0.0, duration), rng.uniform(*wait), decel, decel, v)


def _road_users(b: _Builder, road: Road, duration: float) -> None:
    """Cars in every lane, cyclists at the lane edge; some stop for a while and go on."""
    rng = b.rng
    for direction in (1, -1):
        for lane in range(road.lanes):
            for _ in range(int(rng.integers(1, 4))):
                t = rng.uniform(-2.0, duration + 2.0)
                profile = _maybe_stop(rng, rng.uniform(5.0, 14.0), duration, 0.3, (1.5, 6.0), 2.5)
                b.agent(CAR, _along_motion(road, direction, road.lane(direction, lane), profile,
                                           t, _ego_along(b, road, t) + rng.uniform(-70, 70)))
    for _ in range(int(rng.integers(0, 3))):
        direction = int(rng.choice([1, -1]))
        t = rng.uniform(0.0, duration)
        lateral = road.right(direction) * (road.lanes * road.lane_width - 0.7)
        profile = _maybe_stop(rng, rng.uniform(3.0, 7.0), duration, 0.15, (1.0, 4.0), 1.5)
        b.agent(BICYCLIST, _along_motion(road, direction, lateral, profile, t,
                                         _ego_along(b, road, t) + rng.uniform(-50, 50)))


def _sidewalk_lateral(b: _Builder, road: Road, side: int) -> float:
    return side * (road.half_width + b.rng.uniform(1.15, b.grid.sidewalk - 0.35))


def _pedestrians(b: _Builder, road: Road, duration: float) -> None:
    """Walkers on both sidewalks in both directions (some pause), and people standing."""
    rng = b.rng
    for side in (-1, 1):
        for _ in range(int(rng.integers(2, 7))):
            direction = int(rng.choice([1, -1]))
            t = rng.uniform(0.0, duration)
            profile = _maybe_stop(rng, rng.uniform(0.8, 1.8), duration, 0.2, (2.0, 8.0), 1.0)
            along = _ego_along(b, road, t) + rng.uniform(-50, 50)
            b.agent(PERSON, _along_motion(road, direction, _sidewalk_lateral(b, road, side),
                                          profile, t, along))
        for _ in range(int(rng.integers(0, 3))):
            t = rng.uniform(0.0, duration)
            x, y = road.point(_ego_along(b, road, t) + rng.uniform(-30, 30),
                              _sidewalk_lateral(b, road, side))
            b.thing(PERSON, x, y, rng.uniform(-np.pi, np.pi))


def _crossers(b: _Builder, main: Road, cross: Road, window: tuple[float, float], n: int) -> None:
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
        profile = _stop_go(v, t_cross - wait, wait, 1.0, 1.5, v).anchored(t_cross - wait, s_kerb)
        b.agent(PERSON, Motion(path, profile))


def _cross_traffic(b: _Builder, main: Road, cross: Road, window: tuple[float, float],
                   stopped_ego: bool) -> None:
    """Cars on the cross road. While the ego waits (``window`` = its stop) they drive
    through the intersection; otherwise they wait, queueing at their stop line, from
    before until after the ego passes (``window`` = its passing time twice), then go."""
    rng = b.rng
    for direction in (1, -1):
        for k in range(int(rng.integers(1, 4))):
            v = rng.uniform(5.0, 12.0)
            lateral = cross.lane(direction, int(rng.integers(cross.lanes)))
            if stopped_ego:
                t = rng.uniform(*window)
                motion = _along_motion(cross, direction, lateral, _steady(v), t,
                                       main.offset + rng.uniform(-15, 15))
            else:
                t_stop = window[0] - rng.uniform(2.0, 6.0)
                line = main.offset - direction * (main.half_width + 5.5 + EGO_HALF[0] + 7.0 * k)
                wait = window[1] - t_stop + rng.uniform(2.0, 5.0)
                profile = _stop_go(v, t_stop, wait, 2.5, 2.0, v)
                motion = _along_motion(cross, direction, lateral, profile, t_stop, line)
            b.agent(CAR, motion)


def _ego_followers(b: _Builder, plan: _EgoPlan, path: Path) -> None:
    """Cars in the ego's lane ahead / behind that mirror its speed (static relative to it)."""
    for gap in (plan.lead_gap, -(plan.follow_gap or 0.0)):
        if gap:
            b.agent(CAR, Motion(path, SpeedProfile(plan.profile.t, plan.profile.v,
                                                   plan.profile.s0 + gap)))


# ---------------------------------------------------------------- the scenario


def build_scenario(duration_s: float, seed: int, scenario: str | None = None) -> Scenario:
    """Generate a scenario lasting ``duration_s`` from ``seed``.

    ``scenario`` forces the ego's behaviour: ``cruise`` (steady or changing speed),
    ``stop_and_go`` (brakes to a stop at the stop line for >= 2 s, then goes; may turn),
    ``turn`` (turns left or right at the intersection), ``standstill`` (waits at the stop
    line throughout); None draws one from the seed.
    """
    if scenario is not None and scenario not in SCENARIOS:
        raise ConfigError(f"unknown scenario {scenario!r}; known: {', '.join(SCENARIOS)}")
    rng = np.random.default_rng(seed)
    name = scenario or str(rng.choice(SCENARIOS, p=_SCENARIO_P))
    plan = _ego_plan(name, duration_s, rng)
    main = _random_road(0, 0.0, rng)
    cross, path = _ego_route(plan, main, _random_road(1, 0.0, rng), duration_s, rng)
    ego = Motion(path, plan.profile)

    times = np.arange(-0.1, duration_s + 0.1 + 1e-9, 0.1)
    xy, yaw = ego.state(times)[:2]
    reach = np.concatenate([xy, path.at(plan.profile.distance(times) + (plan.lead_gap or 0))[0]])
    x0, y0 = reach.min(axis=0)
    x1, y1 = reach.max(axis=0)
    m = _REGION_MARGIN
    region = (x0 - m, x1 + m, y0 - m, y1 + m)
    d = _DECOR_MARGIN
    decor = (x0 - d, x1 + d, y0 - d, y1 + d)
    grid = StreetGrid(
        x_roads=_parallel_roads(main, region[2] - 50, region[3] + 50, (55.0, 110.0), rng),
        y_roads=_parallel_roads(cross, region[0] - 50, region[1] + 50, (60.0, 130.0), rng),
        sidewalk=float(rng.uniform(2.5, 4.0)),
        curb=float(rng.uniform(0.12, 0.18)),
        grade=(float(rng.uniform(-0.02, 0.02)), float(rng.uniform(-0.015, 0.015))),
        cross_slope=float(rng.uniform(0.01, 0.025)),
    )
    b = _Builder(rng, grid, times, _Track(xy, yaw, np.array(EGO_HALF) + 0.25))
    _ego_followers(b, plan, path)
    if plan.stop is not None:
        t_stop, t_go = max(plan.stop[0], -1.0), min(plan.stop[1], duration_s + 1.0)
        _crossers(b, main, cross, (t_stop - 1.0, max(t_stop, t_go - 3.0)), int(rng.integers(2, 7)))
        _cross_traffic(b, main, cross, (t_stop, t_go), stopped_ego=True)
    else:
        t_pass = float(times[np.argmin(np.abs(xy[:, 0] - cross.offset))])
        _crossers(b, main, cross, (-3.0, duration_s), int(rng.integers(1, 5)))
        _cross_traffic(b, main, cross, (t_pass, t_pass), stopped_ego=False)
    for road in (main, cross):
        _road_users(b, road, duration_s)
        _pedestrians(b, road, duration_s)
    _scenery(b, region, decor)

    semantic, instance, refl, agent = zip(*b.materials, strict=True)
    return Scenario(name, duration_s, grid, ego, b.static_shapes(), b.agents,
                    np.array(semantic, np.uint32), np.array(instance, np.uint32),
                    np.array(refl, np.float32), np.array(agent, np.int32))
