"""Streets of the simulated world: roads, curbs, sidewalks and terrain relief, and ray hits on them.

The ground is an inclined plane (``grade``) cut by a Manhattan grid of straight roads. Roads
have a parabolic crown and lane markings; the blocks between them sit ``curb`` higher, with a
sidewalk along their edge and terrain inside. Terrain carries relief: a few gentle waves plus
an embankment that rises from the sidewalk towards the block's centre (``Relief``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from motionbev_core.sim.classes import ROAD, SIDEWALK, TERRAIN
from motionbev_core.sim.raycast import Hits, Rays

# Hit-buffer owner ids of the ground; primitives follow.
GROUND_ROAD, GROUND_MARKING, GROUND_SIDEWALK, GROUND_TERRAIN = range(4)
GROUND_MATERIALS = ((ROAD, 0.33), (ROAD, 0.8), (SIDEWALK, 0.4), (TERRAIN, 0.45))
_RELIEF_MARCH, _RELIEF_BISECT = 6, 4   # samples along a ray, then bisection steps
_RELIEF_REACH_M = 60.0   # rays whose flat hit is farther skip the relief (beyond the grid)


@dataclass(frozen=True)
class Relief:
    """Height of terrain above the block level: waves (rows kx, ky, phase, amplitude), each
    lifted to be >= 0, faded in over ``ramp`` m from the sidewalk, plus an embankment of
    ``slope`` up to ``height`` m."""

    waves: tuple[tuple[float, float, float, float], ...] = ()
    slope: float = 0.0
    height: float = 0.0
    ramp: float = 2.0

    @property
    def max(self) -> float:
        return 2.0 * sum(abs(w[3]) for w in self.waves) + self.height

    def at(self, x: np.ndarray, y: np.ndarray, inland: np.ndarray) -> np.ndarray:
        """Relief at points ``inland`` m beyond the sidewalk (<= 0: none)."""
        h = np.zeros(np.shape(x))
        for kx, ky, phase, amp in self.waves:
            h += amp * (1.0 + np.sin(kx * x + ky * y + phase))
        h *= np.clip(inland / self.ramp, 0.0, 1.0)
        return h + np.clip(self.slope * (inland - 1.0), 0.0, self.height)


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

    def parking_lateral(self, side: int, jitter: float = 0.0) -> float:
        """Lateral offset of a parked vehicle's centre on ``side`` (+1 / -1): the parking strip's
        centre line, ``jitter`` m further out."""
        return side * (self.half_width - 1.25 + jitter)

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
    relief: Relief = Relief()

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
        return base + np.where(w.road, -crown, self.curb + self._relief(w, x, y))

    def _edge(self, w: _Where, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Distance from the block's edge (meaningful off roads)."""
        return np.minimum(np.minimum(x - w.bx0, w.bx1 - x), np.minimum(y - w.by0, w.by1 - y))

    def _relief(self, w: _Where, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        if self.relief.max <= 0:
            return np.zeros(np.shape(x))
        return np.where(w.road, 0.0, self.relief.at(x, y, self._edge(w, x, y) - self.sidewalk))

    @property
    def normal(self) -> np.ndarray:
        n = np.array([-self.grade[0], -self.grade[1], 1.0])
        return n / np.linalg.norm(n)

    def _raised_class(self, w: _Where, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return np.where(self._edge(w, x, y) < self.sidewalk, GROUND_SIDEWALK, GROUND_TERRAIN)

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
        dd = d[r_idx, c_idx].astype(np.float64)
        num = ga * o[:, 0] + gb * o[:, 1] - o[:, 2]
        t, owner, cos = self._hits(o, dd, den[r_idx, c_idx].astype(np.float64), num)
        if self.relief.max > 0:
            self._relief_hits(o, dd, den[r_idx, c_idx].astype(np.float64), num, t, owner)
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

    def _relief_hits(self, o, d, den, num, t, owner) -> None:
        """Move hits (in place) to where a ray first meets raised terrain before its flat hit:
        sampled along the ray from the height of the highest relief, then bisected."""
        t_lo = np.maximum((num + self.curb + self.relief.max) / den, 0.0)
        t_hi = np.minimum(t, (num + self.curb) / den)
        # Rays over a road at both ends of that stretch cannot meet raised terrain on it.
        p_lo, p_hi = o + t_lo[:, None] * d, o + t_hi[:, None] * d
        off_road = ~self.where(p_lo[:, 0], p_lo[:, 1]).road | ~self.where(p_hi[:, 0],
                                                                           p_hi[:, 1]).road
        near = np.hypot(p_hi[:, 0] - o[:, 0], p_hi[:, 1] - o[:, 1]) < _RELIEF_REACH_M
        idx = np.flatnonzero((t_hi > t_lo) & off_road & near)
        lo, hi, o, d = t_lo[idx], t_hi[idx], o[idx], d[idx]

        def above(tt: np.ndarray, sel: np.ndarray) -> np.ndarray:
            p = o[sel] + tt[:, None] * d[sel]
            return self.height(p[:, :2]) >= p[:, 2]

        found = np.zeros(len(idx), bool)
        a, b = lo.copy(), hi.copy()
        step = (hi - lo) / _RELIEF_MARCH
        for k in range(1, _RELIEF_MARCH + 1):
            todo = np.flatnonzero(~found)
            tk = lo[todo] + k * step[todo]
            hit = above(tk, todo)
            found[todo[hit]] = True
            a[todo[hit]], b[todo[hit]] = tk[hit] - step[todo[hit]], tk[hit]
        sel = np.flatnonzero(found)
        a, b = a[sel], b[sel]
        for _ in range(_RELIEF_BISECT):
            mid = 0.5 * (a + b)
            hit = above(mid, sel)
            b, a = np.where(hit, mid, b), np.where(hit, a, mid)
        p = o[sel] + b[:, None] * d[sel]
        w = self.where(p[:, 0], p[:, 1])
        terrain = ~w.road & (self._raised_class(w, p[:, 0], p[:, 1]) == GROUND_TERRAIN)
        moved = terrain & (b < hi[sel] - 1e-3)
        t[idx[sel[moved]]] = b[moved]
        owner[idx[sel[moved]]] = GROUND_TERRAIN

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
