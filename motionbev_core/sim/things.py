"""Road users and parked vehicles as a few primitives each: cars, vans, trucks, buses,
motorcycles, bicycles and people, with their SemanticKITTI class and footprint.

Car and bus windows are porous (``Part.porosity``): a ray passes the glass and stops on the
seats, the far side or beyond it at a random depth, drawn anew in every scan, as rays do on
real glazing. ``glazed=False`` gives the solid windows of the simulator before glazing: the same
random draws, and a car's cabin one solid box again."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from motionbev_core.sim.classes import BICYCLIST, BUS, CAR, MOTORCYCLIST, PERSON, TRUCK
from motionbev_core.sim.kinematics import Motion
from motionbev_core.sim.raycast import BOX, CYLINDER, ELLIPSOID

KINDS = ("car", "van", "truck", "bus", "motorcycle", "bicycle", "person")
_ROOF_M = 0.06   # solid roof panel above a car's windows
VEHICLE_MIX = {"car": 0.62, "van": 0.12, "truck": 0.1, "bus": 0.08, "motorcycle": 0.08}


@dataclass(frozen=True)
class Part:
    """One primitive of a thing, in its frame (x forward, z up from the ground below it)."""

    kind: int
    size: tuple[float, float, float]
    offset: tuple[float, float, float]
    reflectivity: float
    porosity: float = 0.0   # mean free path (m) of a ray inside the part; 0 = solid


@dataclass(frozen=True)
class Agent:
    """A road user that follows a Motion; ``owners[i]`` labels part i."""

    semantic: int
    instance: int
    motion: Motion
    parts: tuple[Part, ...]
    owners: tuple[int, ...]


@dataclass(frozen=True)
class Thing:
    """What a generator makes: class, parts and half extents of the footprint (x, y)."""

    semantic: int
    parts: tuple[Part, ...]
    half: tuple[float, float]


def _glazing(rng: np.random.Generator, lo: float, hi: float) -> float:
    """A window's mean free path (m), drawn from a child of ``rng`` so that ``rng``'s own
    stream, and with it every scene made before windows were glazed, stays as it was."""
    return float(rng.spawn(1)[0].uniform(lo, hi))


def _block(length: float, width: float, z0: float, z1: float, x: float, refl: float,
           porosity: float = 0.0) -> Part:
    return Part(BOX, (length / 2, width / 2, (z1 - z0) / 2), (x, 0.0, (z0 + z1) / 2), refl,
                porosity)


def _wheels(length: float, width: float, axles: int, radius: float, refl: float) -> list[Part]:
    """Pairs of wheel boxes at ``axles`` stations along the vehicle, so rays under the body
    meet them."""
    xs = np.linspace(-0.38 * length, 0.36 * length, axles)
    return [Part(BOX, (radius, 0.14, radius), (float(x), s * (width / 2 - 0.16), radius), refl)
            for x in xs for s in (-1, 1)]


def _car(rng: np.random.Generator, van: bool, glazed: bool) -> Thing:
    length = rng.uniform(4.8, 6.2) if van else rng.uniform(3.7, 5.0)
    width = rng.uniform(1.9, 2.1) if van else rng.uniform(1.65, 1.95)
    height = rng.uniform(1.9, 2.6) if van else rng.uniform(1.4, 1.8)
    paint = rng.uniform(0.08, 0.65)
    waist = (0.75 if van else 0.58) * height
    cabin = 0.42 if van else rng.uniform(0.22, 0.32)
    x, cabin_l, cabin_w = (-0.03 if van else -0.06) * length, 2 * cabin * length, 0.9 * width
    top = height - _ROOF_M
    cabin_parts = [_block(cabin_l, cabin_w, waist, top, x, 0.5 * paint,
                          _glazing(rng, 0.4, 2.0)),   # from tinted / cluttered to clear, empty
                   _block(cabin_l, cabin_w, top, height, x, paint)] if glazed else \
        [_block(cabin_l, cabin_w, waist, height, x, 0.5 * paint)]
    parts = [
        _block(length, width, 0.18, waist, 0.0, paint),
        *cabin_parts,
        *_wheels(length, width, 2, 0.31, 0.1),
    ]
    return Thing(CAR, tuple(parts), (length / 2, width / 2))


def _truck(rng: np.random.Generator) -> Thing:
    cargo = rng.uniform(4.5, 10.5)
    width, height = rng.uniform(2.3, 2.55), rng.uniform(2.9, 4.0)
    cab = rng.uniform(1.9, 2.4)
    length = cargo + cab + 0.3
    front = length / 2
    paint = rng.uniform(0.2, 0.7)
    parts = [
        _block(cab, width - 0.05, 0.45, rng.uniform(2.5, 3.1), front - cab / 2, paint),
        _block(cargo, width, rng.uniform(0.9, 1.3), height, front - cab - 0.3 - cargo / 2,
               rng.uniform(0.25, 0.75)),
        *_wheels(length, width, 3 if cargo > 7.5 else 2, 0.5, 0.1),
    ]
    return Thing(TRUCK, tuple(parts), (length / 2, width / 2))


def _bus(rng: np.random.Generator, glazed: bool) -> Thing:
    articulated = rng.random() < 0.25
    length = rng.uniform(16.5, 18.5) if articulated else rng.uniform(10.5, 13.5)
    width, height = rng.uniform(2.45, 2.55), rng.uniform(2.9, 3.4)
    paint, glass = rng.uniform(0.3, 0.7), rng.uniform(0.05, 0.15)
    parts = [
        _block(length, width, 0.3, 1.15, 0.0, paint),
        _block(length - 0.2, width - 0.04, 1.15, height - 0.35, 0.0, glass,
               _glazing(rng, 0.8, 2.5) if glazed else 0.0),
        _block(length, width, height - 0.35, height, 0.0, paint),
        *_wheels(length, width, 3 if articulated else 2, 0.5, 0.1),
    ]
    return Thing(BUS, tuple(parts), (length / 2, width / 2))


def _motorcycle(rng: np.random.Generator) -> Thing:
    parts = (
        Part(BOX, (1.05, 0.2, 0.45), (0.0, 0.0, 0.5), rng.uniform(0.2, 0.6)),
        Part(BOX, (0.3, 0.27, 0.42), (-0.15, 0.0, 1.3), rng.uniform(0.1, 0.4)),
        Part(ELLIPSOID, (0.15, 0.14, 0.15), (-0.05, 0.0, 1.85), rng.uniform(0.2, 0.7)),
    )
    return Thing(MOTORCYCLIST, parts, (1.1, 0.4))


def _bicycle(rng: np.random.Generator) -> Thing:
    parts = (
        Part(BOX, (0.88, 0.08, 0.5), (0.0, 0.0, 0.5), rng.uniform(0.25, 0.45)),
        Part(BOX, (0.28, 0.25, 0.38), (-0.12, 0.0, 1.32), rng.uniform(0.2, 0.4)),
    )
    return Thing(BICYCLIST, parts, (0.9, 0.3))


def _person(rng: np.random.Generator) -> Thing:
    k = rng.uniform(0.9, 1.08) if rng.random() < 0.9 else rng.uniform(0.6, 0.85)
    cloth = rng.uniform(0.15, 0.5)
    parts = (
        Part(CYLINDER, (0.21 * k, 0.21 * k, 1.5 * k), (0.0, 0.0, 0.0), cloth),
        Part(ELLIPSOID, (0.11 * k, 0.11 * k, 0.13 * k), (0.0, 0.0, 1.62 * k), 0.3),
    )
    return Thing(PERSON, parts, (0.25, 0.25))


def make_thing(kind: str, rng: np.random.Generator, glazed: bool = True) -> Thing:
    """A random instance of ``kind`` (one of KINDS); windows solid unless ``glazed``."""
    if kind in ("car", "van"):
        return _car(rng, kind == "van", glazed)
    if kind == "bus":
        return _bus(rng, glazed)
    return {"truck": _truck, "motorcycle": _motorcycle, "bicycle": _bicycle,
            "person": _person}[kind](rng)


def vehicle_kind(rng: np.random.Generator, large: float | None = None) -> str:
    """A vehicle kind drawn from VEHICLE_MIX, or with probability ``large`` a truck / bus."""
    if large is not None:
        if rng.random() < large:
            return str(rng.choice(["truck", "bus"]))
        return str(rng.choice(["car", "van"], p=[0.8, 0.2]))
    kinds = list(VEHICLE_MIX)
    return str(rng.choice(kinds, p=list(VEHICLE_MIX.values())))
