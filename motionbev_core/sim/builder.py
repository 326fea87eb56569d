"""Accumulates a scenario's primitives, owner tables and agents, keeping things apart."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from motionbev_core.sim.kinematics import Motion
from motionbev_core.sim.raycast import Shapes
from motionbev_core.sim.streets import GROUND_MATERIALS, StreetGrid
from motionbev_core.sim.things import Agent, make_thing


def overlaps(c1, y1, h1, c2, y2, h2) -> np.ndarray:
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
class Track:
    xy: np.ndarray    # [T, 2]
    yaw: np.ndarray   # [T]
    half: np.ndarray  # [2], with margin


@dataclass(frozen=True)
class WorldOptions:
    """Generator features that came after scenes were first made, each with a switch so that a
    seed made without it gives the same scene again. ``glazed``: vehicle windows let rays
    through (session 14). ``thickets``: vehicle-sized masses of shrubs from the ground up
    (session 24), drawn from their own random stream (``Builder.thicket_rng``)."""

    glazed: bool = True
    thickets: bool = True


@dataclass
class Builder:
    """Accumulates shapes, owner tables and agents; rejects things that would collide.

    Each static shape has a porosity (mean free path of a ray inside it, m; 0 = solid) and a
    sway amplitude (m, vegetation in the wind). ``thicket_rng``: the random stream of the
    thickets, None without them (``WorldOptions``).
    """

    rng: np.random.Generator
    grid: StreetGrid
    times: np.ndarray
    ego_track: Track
    shapes: list[tuple] = field(default_factory=list)
    materials: list[tuple[int, int, float, int]] = field(
        default_factory=lambda: [(sem, 0, refl, -1) for sem, refl in GROUND_MATERIALS])
    agents: list[Agent] = field(default_factory=list)
    tracks: list[Track] = field(default_factory=list)
    next_instance: int = 1
    glazed: bool = True
    thicket_rng: np.random.Generator | None = None

    def owner(self, semantic: int, reflectivity: float, instance: int = 0, agent: int = -1) -> int:
        self.materials.append((semantic, instance, reflectivity, agent))
        return len(self.materials) - 1

    def add(self, kind: int, size, center, yaw: float, semantic: int, reflectivity: float,
            instance: int = 0, porosity: float = 0.0, sway: float = 0.0) -> None:
        self.shapes.append((kind, tuple(size), tuple(center), yaw,
                            self.owner(semantic, reflectivity, instance), porosity, sway))

    def ground_z(self, x: float, y: float) -> float:
        return float(self.grid.height(np.array([[x, y]]))[0])

    def _instance(self) -> int:
        self.next_instance += 1
        return self.next_instance - 1

    def free(self, track: Track) -> bool:
        others = [self.ego_track, *self.tracks]
        xy = np.stack([o.xy for o in others])
        yaw = np.stack([o.yaw for o in others])
        half = np.stack([o.half for o in others])[:, None, :]
        return not overlaps(xy, yaw, half, track.xy[None], track.yaw[None],
                            track.half[None, None]).any()

    def thing(self, kind: str, x: float, y: float, yaw: float) -> bool:
        """A parked vehicle or standing person (static shapes with an instance id)."""
        thing = make_thing(kind, self.rng, self.glazed)
        n = len(self.times)
        track = Track(np.tile([x, y], (n, 1)), np.full(n, yaw), np.array(thing.half) + 0.2)
        if not self.free(track):
            return False
        self.tracks.append(track)
        instance, z, c, s = self._instance(), self.ground_z(x, y), np.cos(yaw), np.sin(yaw)
        for p in thing.parts:
            dx, dy, dz = p.offset
            self.add(p.kind, p.size, (x + c * dx - s * dy, y + s * dx + c * dy, z + dz), yaw,
                     thing.semantic, p.reflectivity, instance, p.porosity)
        return True

    def agent(self, kind: str, motion: Motion, reach: float = 110.0) -> Agent | None:
        """Add a moving ``kind`` if it ever comes within ``reach`` of the ego and collides with
        nothing; return it (None when dropped)."""
        xy, yaw = motion.state(self.times)[:2]
        if np.hypot(*(xy - self.ego_track.xy).T).min() > reach:
            return None
        thing = make_thing(kind, self.rng, self.glazed)
        track = Track(xy, yaw, np.array(thing.half) + 0.25)
        if not self.free(track):
            return None
        self.tracks.append(track)
        instance, index = self._instance(), len(self.agents)
        owners = tuple(self.owner(thing.semantic, p.reflectivity, instance, index)
                       for p in thing.parts)
        self.agents.append(Agent(thing.semantic, instance, motion, thing.parts, owners))
        return self.agents[-1]

    def static_shapes(self) -> tuple[Shapes, np.ndarray]:
        """The static primitives and their sway amplitudes [P]."""
        kind, size, center, yaw, owner, porosity, sway = zip(*self.shapes, strict=True)
        return (Shapes(np.array(kind, np.int8), np.array(size, np.float64),
                       np.array(center, np.float64), np.array(yaw, np.float64),
                       np.array(owner, np.int32), porosity=np.array(porosity, np.float64)),
                np.array(sway, np.float64))
