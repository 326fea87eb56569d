"""Vectorised ray casting against analytic primitives with a depth buffer.

Rays are a [rows, columns] fan (see ``sensors.RayFan``) expressed in the *caster
frame*: world axes, origin at the sensor position at the scan stamp. Every column fires
from its own origin with its own directions, so a moving sensor skews the scan.

Each primitive (oriented box, vertical capped cylinder, ellipsoid) is only tested against
the rays that can see it: its azimuth interval as seen from the sensor selects a slice of
columns and its elevation interval a slice of rows, widened by the sensor's motion,
turn and tilt during the sweep and by the primitive's own motion. Primitives are cast
near to far, and one that lies behind every ray's current hit is skipped.

Porous primitives (foliage, hedges, mesh fences) stop a ray at a random depth inside them,
exponential with their mean free path, or let it through when that depth lies beyond their far
side. The draw is a hash of (seed, owner, ray), so it does not depend on the culling.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

BOX, CYLINDER, ELLIPSOID = 0, 1, 2


@dataclass
class Shapes:
    """Primitives in the caster frame.

    ``size``: box half extents | cylinder (radius, radius, height) | ellipsoid radii.
    ``center`` [P, 3]: box / ellipsoid centre, cylinder base centre; ``yaw`` [P]; both at
    the scan stamp. Moving shapes follow ``center + vel * tau + acc * tau^2 / 2`` (and the
    same for yaw, the 4th component of ``vel`` / ``acc`` [P, 4]) at tau s from the stamp.
    ``owner``: the id written into the hit buffer. ``porosity`` [P]: mean free path (m) of a
    ray inside the shape, 0 for solid ones (boxes and ellipsoids only).
    """

    kind: np.ndarray
    size: np.ndarray
    center: np.ndarray
    yaw: np.ndarray
    owner: np.ndarray
    vel: np.ndarray | None = None
    acc: np.ndarray | None = None
    porosity: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.kind)


@dataclass
class Rays:
    """A sweep's rays in the caster frame and the bounds of the sensor's motion in it."""

    origin: np.ndarray            # float32 [C, 3]
    dirs: np.ndarray              # float32 [R, C, 3]
    time: np.ndarray              # float64 [C] firing time, s from the stamp
    azimuth: np.ndarray           # float64 [C] sensor-frame azimuth, strictly decreasing
    elevation: np.ndarray | None  # float64 [R] sensor-frame elevation, decreasing
    yaw_ref: float                # world yaw of the sensor's x axis at the stamp
    yaw_span: float               # max |yaw(t_c) - yaw_ref| over the sweep
    tilt: float                   # max angle between the sensor's z axis and world z
    shift: float                  # max |origin[c]|


@dataclass
class Hits:
    """Depth buffer: nearest hit per ray; owner -1 where nothing was hit."""

    depth: np.ndarray  # float32 [R, C], inf where no hit
    owner: np.ndarray  # int32 [R, C]
    cos: np.ndarray    # float32 [R, C], |cos| of the incidence angle

    @classmethod
    def empty(cls, shape: tuple[int, int]) -> Hits:
        return cls(np.full(shape, np.inf, np.float32), np.full(shape, -1, np.int32),
                   np.zeros(shape, np.float32))

    def update(self, rows: slice, cols: slice, t: np.ndarray, owner: np.ndarray | int,
               cos: np.ndarray | None = None) -> np.ndarray:
        """Keep ``t`` where it is nearer; return the improved mask of the sub-block."""
        depth = self.depth[rows, cols]
        better = t < depth
        depth[better] = t[better]
        self.owner[rows, cols][better] = owner[better] if isinstance(owner, np.ndarray) else owner
        if cos is not None:
            self.cos[rows, cols][better] = cos[better]
        return better


# ---------------------------------------------------------------- ray / primitive tests
# o: local ray origins (ox, oy, oz), each [nc]; d: local directions, each [nr, nc].


def _hit_box(o, d, h):
    t_near = np.full(d[0].shape, -np.inf, np.float32)
    t_far = np.full(d[0].shape, np.inf, np.float32)
    for k in range(3):
        inv = 1.0 / d[k]
        t1 = (-h[k] - o[k]) * inv
        t2 = (h[k] - o[k]) * inv
        t_near = np.maximum(t_near, np.minimum(t1, t2))
        t_far = np.minimum(t_far, np.maximum(t1, t2))
    return np.where((t_near <= t_far) & (t_near > 0), t_near, np.float32(np.inf)), t_far


def _hit_cylinder(o, d, size):
    r, height = size[0], size[2]
    a = d[0] * d[0] + d[1] * d[1]
    b = o[0] * d[0] + o[1] * d[1]
    c = o[0] * o[0] + o[1] * o[1] - r * r
    disc = b * b - a * c
    t_side = (-b - np.sqrt(np.maximum(disc, 0.0))) / a
    z_side = o[2] + t_side * d[2]
    side = (disc >= 0) & (t_side > 0) & (z_side >= 0) & (z_side <= height)
    t_top = (height - o[2]) / d[2]
    xt, yt = o[0] + t_top * d[0], o[1] + t_top * d[1]
    top = (t_top > 0) & (xt * xt + yt * yt <= r * r)
    inf = np.float32(np.inf)
    t = np.minimum(np.where(side, t_side, inf), np.where(top, t_top, inf))
    return t, t


def _hit_ellipsoid(o, d, radii):
    o = [o[k] / radii[k] for k in range(3)]
    d = [d[k] / radii[k] for k in range(3)]
    a = d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
    b = o[0] * d[0] + o[1] * d[1] + o[2] * d[2]
    c = o[0] * o[0] + o[1] * o[1] + o[2] * o[2] - 1.0
    disc = b * b - a * c
    root = np.sqrt(np.maximum(disc, 0.0))
    t = (-b - root) / a
    return np.where((disc >= 0) & (t > 0), t, np.float32(np.inf)), (-b + root) / a


_HIT = {BOX: _hit_box, CYLINDER: _hit_cylinder, ELLIPSOID: _hit_ellipsoid}


def _normal(kind: int, p: np.ndarray, size: np.ndarray) -> np.ndarray:
    """Unit outward normals [k, 3] at local hit points ``p`` [k, 3]."""
    if kind == BOX:
        axis = np.argmax(np.abs(p) / size, axis=1)
        n = np.zeros_like(p)
        n[np.arange(len(p)), axis] = np.sign(p[np.arange(len(p)), axis])
        return n
    if kind == CYLINDER:
        radial = np.hypot(p[:, 0], p[:, 1])
        on_top = np.abs(p[:, 2] - size[2]) < np.abs(radial - size[0])
        n = np.stack([p[:, 0], p[:, 1], np.zeros(len(p), p.dtype)], axis=1)
        n[on_top] = (0.0, 0.0, 1.0)
    else:
        n = p / (size * size)
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-9)


# ---------------------------------------------------------------- culling


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles wrapped into [-pi, pi)."""
    return (a + np.pi) % (2.0 * np.pi) - np.pi


@dataclass
class _Bounds:
    az_lo: np.ndarray    # world azimuth interval of each primitive, [P]
    az_hi: np.ndarray
    el_lo: np.ndarray    # world elevation interval
    el_hi: np.ndarray
    near: np.ndarray     # lower bound of the distance from any ray origin
    full: np.ndarray     # bool: may surround the sensor; test every column


def _bounds(shapes: Shapes, rays: Rays) -> _Bounds:
    """Conservative world azimuth / elevation intervals of the shapes seen by any ray."""
    size, center = shapes.size, shapes.center
    slack = rays.shift + _drift(shapes, rays)
    is_box = shapes.kind == BOX
    radius = np.where(is_box, np.hypot(size[:, 0], size[:, 1]), size[:, :2].max(axis=1))
    dist = np.hypot(center[:, 0], center[:, 1])
    az_c = np.arctan2(center[:, 1], center[:, 0])
    c, s = np.cos(shapes.yaw), np.sin(shapes.yaw)

    # Nearest footprint point: exact for boxes (in the box frame), else the bounding circle.
    qx = np.abs(c * center[:, 0] + s * center[:, 1]) - size[:, 0]
    qy = np.abs(-s * center[:, 0] + c * center[:, 1]) - size[:, 1]
    box_near = np.hypot(np.maximum(qx, 0.0), np.maximum(qy, 0.0))
    near = np.where(is_box, box_near, np.maximum(dist - radius, 0.0)) - slack
    far = dist + radius + slack
    safe_near = np.maximum(near, 0.1)

    # Azimuth half-width: box corners or circle, widened for the motion during the sweep.
    sx, sy = np.array([1.0, 1.0, -1.0, -1.0]), np.array([1.0, -1.0, 1.0, -1.0])
    cx = center[:, :1] + c[:, None] * size[:, :1] * sx - s[:, None] * size[:, 1:2] * sy
    cy = center[:, 1:2] + s[:, None] * size[:, :1] * sx + c[:, None] * size[:, 1:2] * sy
    corner_half = np.abs(wrap_angle(np.arctan2(cy, cx) - az_c[:, None])).max(axis=1)
    circle_half = np.arcsin(np.clip(radius / np.maximum(dist, 1e-6), 0.0, 1.0))
    shifted = slack / safe_near
    half = (np.where(is_box, corner_half, circle_half) + np.arcsin(np.minimum(shifted, 1.0))
            + rays.yaw_span + 1.5 * rays.tilt + 4.0 * np.pi / len(rays.azimuth))
    full = (near <= 0.5) | (shifted >= 1.0) | (half >= np.pi)

    z_lo = np.where(shapes.kind == CYLINDER, center[:, 2], center[:, 2] - size[:, 2])
    z_lo = z_lo - rays.shift
    z_hi = center[:, 2] + size[:, 2] + rays.shift
    pad = rays.tilt + 0.01
    el_hi = np.arctan2(z_hi, np.where(z_hi > 0, safe_near, far)) + pad
    el_lo = np.arctan2(z_lo, np.where(z_lo < 0, safe_near, far)) - pad
    return _Bounds(az_c - half, az_c + half, el_lo, el_hi, near, full)


def _drift(shapes: Shapes, rays: Rays) -> np.ndarray:
    """How far any point of each moving shape travels from its stamp pose during the sweep."""
    if shapes.vel is None or shapes.acc is None:
        return np.zeros(len(shapes))
    tau = float(np.abs(rays.time).max())
    reach = np.abs(shapes.vel) * tau + 0.5 * np.abs(shapes.acc) * tau * tau
    return np.linalg.norm(reach[:, :3], axis=1) + reach[:, 3] * np.hypot(shapes.size[:, 0],
                                                                         shapes.size[:, 1])


def _column_slices(rays: Rays, az_lo: float, az_hi: float, full: bool) -> list[slice]:
    """Column ranges whose sensor azimuth lies in the world interval [az_lo, az_hi]."""
    cols = len(rays.azimuth)
    if full:
        return [slice(0, cols)]
    neg = -rays.azimuth
    lo, hi = az_lo - rays.yaw_ref, az_hi - rays.yaw_ref
    out = []
    for k in (-1, 0, 1):
        i0 = int(np.searchsorted(neg, -(hi + 2.0 * np.pi * k), "left"))
        i1 = int(np.searchsorted(neg, -(lo + 2.0 * np.pi * k), "right"))
        if i1 > i0:
            out.append(slice(i0, i1))
    return out


def _row_slice(rays: Rays, el_lo: float, el_hi: float) -> slice:
    if rays.elevation is None:
        return slice(0, rays.dirs.shape[0])
    neg = -rays.elevation
    return slice(int(np.searchsorted(neg, -el_hi, "left")),
                 int(np.searchsorted(neg, -el_lo, "right")))


# ---------------------------------------------------------------- casting


def ray_uniform(seed: int, owner: int, rows: slice, cols: slice) -> np.ndarray:
    """Uniform (0, 1) draws [rows, cols], a hash of (seed, owner, row, column)."""
    r = np.arange(rows.start, rows.stop, dtype=np.uint64)[:, None]
    c = np.arange(cols.start, cols.stop, dtype=np.uint64)[None, :]
    x = (np.uint64(seed & 0xFFFFFFFF) * np.uint64(0x9E3779B97F4A7C15)
         ^ np.uint64(owner) * np.uint64(0xC2B2AE3D27D4EB4F))
    x = x ^ (r * np.uint64(0x165667B19E3779F9)) ^ (c * np.uint64(0x27D4EB2F165667C5))
    x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    x = x ^ (x >> np.uint64(31))
    return ((x >> np.uint64(11)).astype(np.float64) + 0.5) / float(1 << 53)


def cast(rays: Rays, shapes: Shapes, hits: Hits, seed: int = 0) -> int:
    """Cast ``rays`` against ``shapes`` into ``hits``; return how many ray tests ran.

    ``seed`` drives the porous shapes' stochastic returns."""
    if len(shapes) == 0:
        return 0
    bounds = _bounds(shapes, rays)
    tests = 0
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for p in np.argsort(bounds.near, kind="stable"):
            rows = _row_slice(rays, bounds.el_lo[p], bounds.el_hi[p])
            if rows.stop <= rows.start:
                continue
            for cols in _column_slices(rays, bounds.az_lo[p], bounds.az_hi[p], bounds.full[p]):
                if not (hits.depth[rows, cols] > bounds.near[p]).any():
                    continue
                tests += _cast_one(rays, shapes, int(p), rows, cols, hits, seed)
    return tests


def _cast_one(rays: Rays, shapes: Shapes, p: int, rows: slice, cols: slice, hits: Hits,
              seed: int) -> int:
    origin = rays.origin[cols]
    dirs = rays.dirs[rows, cols]
    center, yaw = shapes.center[p], shapes.yaw[p]
    if shapes.vel is not None and shapes.acc is not None:
        tau = rays.time[cols, None]
        pose = np.append(center, yaw) + shapes.vel[p] * tau + 0.5 * shapes.acc[p] * tau * tau
        center, yaw = pose[:, :3], pose[:, 3]
    ca, sa = np.cos(yaw).astype(np.float32), np.sin(yaw).astype(np.float32)
    rel = (origin - center).astype(np.float32)
    o = (ca * rel[:, 0] + sa * rel[:, 1], -sa * rel[:, 0] + ca * rel[:, 1], rel[:, 2])
    d = (ca * dirs[..., 0] + sa * dirs[..., 1], -sa * dirs[..., 0] + ca * dirs[..., 1],
         dirs[..., 2])
    kind = int(shapes.kind[p])
    size = shapes.size[p].astype(np.float32)
    t, t_far = _HIT[kind](o, d, size)
    porosity = 0.0 if shapes.porosity is None else float(shapes.porosity[p])
    if porosity > 0:
        depth = -porosity * np.log(ray_uniform(seed, int(shapes.owner[p]), rows, cols))
        inside = t + depth.astype(np.float32)
        t = np.where(inside < t_far, inside, np.float32(np.inf))
    better = hits.update(rows, cols, t, int(shapes.owner[p]))
    if better.any():
        r_idx, c_idx = np.nonzero(better)
        local_d = np.stack([d[k][r_idx, c_idx] for k in range(3)], axis=1)
        local_o = np.stack([np.broadcast_to(o[k], t.shape)[r_idx, c_idx] for k in range(3)],
                           axis=1)
        normal = _normal(kind, local_o + t[r_idx, c_idx, None] * local_d, size)
        hits.cos[rows, cols][better] = np.abs((normal * local_d).sum(axis=1))
    return t.size
