"""Static scenery along the streets: buildings with irregular façades, fences, hedges, trees,
bushes, poles, signs, traffic lights, guard rails and parked vehicles of every size.

How much of each a scene gets is its ``Style``. Foliage is porous (rays stop at a random depth
inside a crown or pass through it) and sways in the wind. Thickets (``WorldOptions.thickets``)
are shrub masses of a vehicle's size from the ground up, as real roadsides have.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from motionbev_core.sim.builder import Builder
from motionbev_core.sim.classes import (
    BUILDING,
    FENCE,
    OTHER_STRUCTURE,
    POLE,
    TRAFFIC_SIGN,
    TRUNK,
    VEGETATION,
)
from motionbev_core.sim.raycast import BOX, CYLINDER, ELLIPSOID
from motionbev_core.sim.streets import Road
from motionbev_core.sim.things import vehicle_kind


@dataclass(frozen=True)
class Style:
    """How a scene's frontages are filled (probabilities per building slot / metre)."""

    name: str
    building: float        # a building in a frontage slot (else open ground)
    storey: tuple[float, float]
    setback: tuple[float, float]
    greenery: float        # trees / bushes per 10 m of open frontage and block interior
    fence: float           # a fence or hedge in a gap
    parked_large: float    # share of trucks / buses among parked vehicles
    wind: float            # sway amplitude scale, m
    guard_rail: bool = False


STYLES = {
    "urban": Style("urban", 0.9, (6.0, 18.0), (0.0, 2.0), 0.6, 0.4, 0.08, 0.05),
    "suburban": Style("suburban", 0.55, (3.5, 8.0), (2.0, 8.0), 1.6, 0.7, 0.06, 0.08),
    "open": Style("open", 0.12, (3.5, 7.0), (3.0, 10.0), 2.5, 0.5, 0.1, 0.12),
    "highway": Style("highway", 0.0, (4.0, 8.0), (5.0, 10.0), 2.0, 0.3, 0.3, 0.12, True),
}


def _tree(b: Builder, style: Style, x: float, y: float) -> None:
    rng = b.rng
    z = b.ground_z(x, y)
    rh, rv = rng.uniform(1.3, 3.5), rng.uniform(1.2, 3.0)
    crown = max(rng.uniform(2.2, 3.8) + 0.5 * rv, 2.9 + rv)
    b.add(CYLINDER, (rng.uniform(0.1, 0.3),) * 2 + (crown + 0.2,), (x, y, z - 0.2), 0.0,
          TRUNK, rng.uniform(0.25, 0.35))
    refl, porosity = rng.uniform(0.3, 0.55), rng.uniform(0.25, 1.2)
    sway = style.wind * rng.uniform(0.3, 1.5)
    b.add(ELLIPSOID, (rh, rh, rv), (x, y, z + crown), 0.0, VEGETATION, refl, porosity=porosity,
          sway=sway)
    for _ in range(int(rng.integers(0, 2))):
        k = rng.uniform(0.45, 0.8)
        off = rng.uniform(-0.6, 0.6, 2) * rh
        b.add(ELLIPSOID, (k * rh, k * rh, k * rv),
              (x + off[0], y + off[1], z + crown + rng.uniform(-0.3, 0.5) * rv), 0.0,
              VEGETATION, refl, porosity=porosity, sway=sway)


def _bush(b: Builder, style: Style, x: float, y: float) -> None:
    rng = b.rng
    r = rng.uniform(0.4, 1.6)
    h = rng.uniform(0.35, 1.2)
    b.add(ELLIPSOID, (r * rng.uniform(0.7, 1.3), r, h), (x, y, b.ground_z(x, y) + 0.3 * h),
          rng.uniform(-np.pi, np.pi), VEGETATION, rng.uniform(0.3, 0.55),
          porosity=rng.uniform(0.15, 0.6), sway=0.3 * style.wind * rng.random())


def _thicket(b: Builder, rng: np.random.Generator, style: Style, road: Road, side: int,
             along: float, lateral: float, length: float, depth: float) -> None:
    """Overlapping porous, swaying ellipsoids from the ground up, 1.2-3.5 m tall, ``length``
    along ``road`` and ``depth`` across it, centred ``along`` / ``lateral`` (unsigned); ``rng``:
    the thickets' own stream (``Builder.thicket_rng``)."""
    height, refl = rng.uniform(1.2, 3.5), rng.uniform(0.3, 0.55)
    porosity, sway = rng.uniform(0.2, 0.8), style.wind * rng.uniform(0.2, 1.0)
    n = int(np.clip(np.ceil(length / 1.5), 2, 7))
    for k in range(n):
        t = ((k + 0.5) / n - 0.5) * length + rng.uniform(-0.3, 0.3)
        x, y = road.point(along + t, side * (lateral + rng.uniform(-0.25, 0.25) * depth))
        h = height * rng.uniform(0.6, 1.0)
        b.add(ELLIPSOID, (length / n * rng.uniform(0.7, 1.1), depth / 2 * rng.uniform(0.7, 1.2),
                          h / 2), (x, y, b.ground_z(x, y) + h / 2 - 0.15),
              road.heading(+1) + rng.uniform(-0.3, 0.3), VEGETATION, refl, porosity=porosity,
              sway=sway)


def _thickets(b: Builder, style: Style, road: Road, side: int, a: float, width: float,
              near: float, far: float) -> None:
    """Thickets 2-10 m long over the open ground of a frontage slot, when the scene has them."""
    rng = b.thicket_rng
    if rng is None:
        return
    for _ in range(int(rng.poisson(0.8 * style.greenery * width / 10.0))):
        depth = min(rng.uniform(1.0, 4.0), far - near)
        _thicket(b, rng, style, road, side, a + rng.uniform(0, width),
                 rng.uniform(near + depth / 2, max(far - depth / 2, near + depth / 2)),
                 rng.uniform(2.0, 10.0), depth)


def road_box(b: Builder, road: Road, along: float, lateral: float, length: float, depth: float,
             bottom: float, height: float, semantic: int, reflectivity: float,
             porosity: float = 0.0) -> None:
    """A box aligned with ``road``: ``length`` along it, ``depth`` across, from ``bottom`` (m
    relative to the lowest ground under its front and back centre)."""
    x, y = road.point(along, lateral)
    xb, yb = road.point(along, lateral + np.sign(lateral) * depth / 2)
    xf, yf = road.point(along, lateral - np.sign(lateral) * depth / 2)
    z = min(b.ground_z(x, y), b.ground_z(xb, yb), b.ground_z(xf, yf)) + bottom
    b.add(BOX, (length / 2, depth / 2, height / 2), (x, y, z + height / 2),
          road.heading(+1), semantic, reflectivity, porosity=porosity)


def _facade(b: Builder, road: Road, side: int, a: float, width: float, front: float,
            height: float, refl: float) -> None:
    """Balconies, pillars, bay windows and recessed shop fronts on a building's street face."""
    rng = b.rng
    for _ in range(int(rng.poisson(width / 12.0))):
        along = a + rng.uniform(0.5, width - 0.5)
        kind = rng.random()
        if kind < 0.4 and height > 6:      # balcony slab with a parapet
            z = rng.uniform(3.0, height - 2.0)
            road_box(b, road, along, side * (front - 0.6), rng.uniform(1.5, 4.0), 1.2, z, 1.0,
                     BUILDING, refl * rng.uniform(0.7, 1.3))
        elif kind < 0.7:                   # pillar / downpipe / buttress
            road_box(b, road, along, side * (front - 0.15), rng.uniform(0.2, 0.6), 0.3, -0.5,
                     height, BUILDING, refl)
        else:                              # bay window or shop sign
            z = rng.uniform(0.5, max(height - 2.5, 0.6))
            road_box(b, road, along, side * (front - 0.35), rng.uniform(1.0, 3.0), 0.7, z,
                     rng.uniform(0.6, 2.0), BUILDING, rng.uniform(0.05, 0.8))


def _buildings(b: Builder, style: Style, road: Road, side: int, a0: float, a1: float,
               depth_max: float) -> None:
    """Buildings along one side of ``road`` from a0 to a1, gaps with fences, hedges, trees."""
    rng = b.rng
    line = road.half_width + b.grid.sidewalk
    storey = rng.uniform(*style.storey)
    a = a0 + rng.uniform(0.0, 3.0)
    while a1 - a > 4.0:
        width = min(rng.uniform(8.0, 28.0), a1 - a)
        if rng.random() < style.building:
            setback = rng.uniform(*style.setback)
            depth = min(rng.uniform(8.0, 16.0), max(depth_max - setback, 4.0))
            height = float(np.clip(storey * rng.uniform(0.6, 1.5), 3.0, 30.0))
            refl = rng.uniform(0.15, 0.6)
            front = line + setback
            road_box(b, road, a + width / 2, side * (front + depth / 2), width, depth, -1.0,
                     height + 1.0, BUILDING, refl)
            if rng.random() < 0.5:
                _facade(b, road, side, a, width, front, height, refl)
            annex = min(rng.uniform(4.0, 8.0), depth_max - setback - depth)
            if rng.random() < 0.3 and annex > 2.0:
                road_box(b, road, a + width * rng.uniform(0.3, 0.7),
                         side * (front + depth + annex / 2), width * rng.uniform(0.4, 0.8),
                         annex + 0.5, -1.0, height * rng.uniform(0.4, 1.3) + 1.0, BUILDING, refl)
            if setback > 3.0:
                _greenery(b, style, road, side, a, width, line + 0.5, front - 0.5)
        else:
            _greenery(b, style, road, side, a, width, line + 0.5, line + depth_max)
        a += width
        if rng.random() < 0.45:
            gap = min(rng.uniform(2.0, 10.0), a1 - a)
            _gap_filler(b, style, road, side, a, gap, line)
            a += gap


def _greenery(b: Builder, style: Style, road: Road, side: int, a: float, width: float,
              near: float, far: float) -> None:
    """Trees and bushes scattered over the open ground of a frontage slot."""
    rng = b.rng
    if far - near < 1.0:
        return
    count = rng.poisson(0.6 * style.greenery * width / 10.0 * min(far - near, 12.0) / 12.0)
    for _ in range(int(count)):
        x, y = road.point(a + rng.uniform(0, width), side * rng.uniform(near, far))
        (_tree if rng.random() < 0.4 else _bush)(b, style, x, y)
    _thickets(b, style, road, side, a, width, near, far)


def _gap_filler(b: Builder, style: Style, road: Road, side: int, a: float, gap: float,
                line: float) -> None:
    rng = b.rng
    pick = rng.random()
    if pick < 0.4 * style.fence / 0.5:
        thick = rng.uniform(0.05, 0.2)
        mesh = rng.random() < 0.4          # chain-link: most rays pass
        road_box(b, road, a + gap / 2, side * (line + 0.2 + thick / 2), gap, thick, -0.2,
                 rng.uniform(1.1, 2.2), FENCE, rng.uniform(0.2, 0.5),
                 porosity=rng.uniform(0.05, 0.2) if mesh else 0.0)
    elif pick < 0.7:
        depth = rng.uniform(0.6, 1.5)
        road_box(b, road, a + gap / 2, side * (line + 0.3 + depth / 2), gap, depth, -0.2,
                 rng.uniform(0.8, 2.2), VEGETATION, rng.uniform(0.35, 0.55),
                 porosity=rng.uniform(0.15, 0.5))
    elif rng.random() < 0.6:
        _tree(b, style, *road.point(a + gap / 2, side * (line + rng.uniform(2.0, 5.0))))
    extra = b.thicket_rng
    if extra is not None and extra.random() < 0.5:
        depth = extra.uniform(1.0, 3.0)
        _thicket(b, extra, style, road, side, a + gap / 2, line + 0.3 + depth / 2, gap, depth)


def _sign(b: Builder, x: float, y: float, yaw: float) -> None:
    """A pole with a sign board (retro-reflective) on top."""
    rng = b.rng
    z, h = b.ground_z(x, y), rng.uniform(2.0, 3.2)
    b.add(CYLINDER, (0.04, 0.04, h), (x, y, z - 0.1), 0.0, POLE, 0.4)
    w = rng.uniform(0.3, 0.6)
    b.add(BOX, (0.03, w, rng.uniform(0.3, 0.6)), (x, y, z + h + 0.2), yaw, TRAFFIC_SIGN,
          rng.uniform(0.7, 0.98))


def _street_furniture(b: Builder, style: Style, road: Road, side: int, a0: float,
                      a1: float) -> None:
    """Street lights, signs, street trees and parked vehicles along one side of ``road``."""
    rng, hw = b.rng, road.half_width
    poles = np.arange(a0 + rng.uniform(2.0, 10.0), a1, rng.uniform(20.0, 40.0))
    for a in poles:
        x, y = road.point(a, side * (hw + 0.45))
        b.add(CYLINDER, (rng.uniform(0.08, 0.15),) * 2 + (rng.uniform(5.0, 10.0),),
              (x, y, b.ground_z(x, y) - 0.1), 0.0, POLE, rng.uniform(0.3, 0.6))
    for a in np.arange(a0 + rng.uniform(5.0, 30.0), a1, rng.uniform(25.0, 60.0)):
        _sign(b, *road.point(a, side * (hw + 0.35)), road.heading(+1))
    if rng.random() < 0.35 + 0.2 * style.greenery:
        for a in np.arange(a0 + rng.uniform(3.0, 8.0), a1, rng.uniform(7.0, 14.0)):
            if len(poles) == 0 or np.abs(poles - a).min() > 2.5:
                _tree(b, style, *road.point(a, side * (hw + rng.uniform(0.65, 0.8))))
    if style.guard_rail:
        road_box(b, road, 0.5 * (a0 + a1), side * (hw + 0.3), a1 - a0, 0.1, 0.35, 0.4,
                 FENCE, rng.uniform(0.4, 0.7))
    if road.parking:
        occupancy = rng.uniform(0.2, 0.85)
        a = a0 + rng.uniform(1.0, 4.0)
        while a1 - a > 5.5:
            kind = vehicle_kind(rng, large=style.parked_large)
            slot = 13.0 if kind == "bus" else 10.0 if kind == "truck" else rng.uniform(5.3, 7.0)
            if rng.random() < occupancy:
                lateral = road.parking_lateral(side, rng.uniform(-0.12, 0.12))
                yaw = road.heading(int(rng.choice([1, -1]))) + rng.normal(0.0, 0.02)
                b.thing(kind, *road.point(a + slot / 2, lateral), yaw)
            a += slot


def _traffic_lights(b: Builder, xr: Road, yr: Road) -> None:
    for sx in (-1, 1):
        for sy in (-1, 1):
            x = yr.offset + sx * (yr.half_width + 0.5)
            y = xr.offset + sy * (xr.half_width + 0.5)
            z, height = b.ground_z(x, y), b.rng.uniform(4.0, 5.0)
            b.add(CYLINDER, (0.12, 0.12, height), (x, y, z - 0.1), 0.0, POLE, 0.45)
            b.add(BOX, (0.15, 0.15, 0.45), (x, y, z + height + 0.35), 0.0, POLE, 0.3)


def _median(b: Builder, road: Road, a0: float, a1: float) -> None:
    """A highway's central barrier with lamp posts."""
    rng = b.rng
    road_box(b, road, 0.5 * (a0 + a1), 0.0, a1 - a0, 0.5, 0.0, rng.uniform(0.8, 1.1),
             OTHER_STRUCTURE, rng.uniform(0.3, 0.5))
    for a in np.arange(a0 + rng.uniform(0, 30), a1, rng.uniform(30.0, 50.0)):
        x, y = road.point(a, 0.0)
        b.add(CYLINDER, (0.12, 0.12, rng.uniform(8.0, 11.0)), (x, y, b.ground_z(x, y)), 0.0,
              POLE, 0.45)


def scenery(b: Builder, style: Style, region: tuple[float, float, float, float],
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
                        _buildings(b, style, road, side, a0, a1, depth_max)
                    f0, f1 = max(e0 + sw + 1.0, d_lo), min(e1 - sw - 1.0, d_hi)
                    if near and f1 > f0:
                        _street_furniture(b, style, road, side, f0, f1)
            if style.guard_rail and near and road.lanes >= 2:
                _median(b, road, max(lo, d_lo), min(hi, d_hi))
    for xr in grid.x_roads:
        for yr in grid.y_roads:
            if decor[0] <= yr.offset <= decor[1] and decor[2] <= xr.offset <= decor[3]:
                _traffic_lights(b, xr, yr)

