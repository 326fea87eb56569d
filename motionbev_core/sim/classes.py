"""Raw SemanticKITTI class ids the simulator labels with, and which of them move."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Literal

import numpy as np

# Static scenery.
ROAD, PARKING, SIDEWALK, BUILDING, FENCE, OTHER_STRUCTURE = 40, 44, 48, 50, 51, 52
VEGETATION, TRUNK, TERRAIN, POLE, TRAFFIC_SIGN = 70, 71, 72, 80, 81
# Road users (static ids; the moving ids follow from MOVING_CLASS).
CAR, BUS, MOTORCYCLIST, TRUCK = 10, 13, 32, 18
PERSON, BICYCLIST = 30, 31
MOVING_CLASS = {CAR: 252, BICYCLIST: 253, PERSON: 254, MOTORCYCLIST: 255, BUS: 257, TRUCK: 258}
LARGE_VEHICLES = (BUS, TRUCK)
MOVING_SPEED = 0.2  # m/s; slower agents are labelled static, as SemanticKITTI does

# Road-user groups that scores are split by and training can weight: cars and vans, large
# vehicles, two-wheelers, people (static and moving ids alike).
RoadUserGroup = Literal["car", "large", "two-wheeler", "person"]
ROAD_USER_GROUPS: dict[RoadUserGroup, tuple[int, ...]] = {
    "car": (CAR,), "large": LARGE_VEHICLES, "two-wheeler": (BICYCLIST, MOTORCYCLIST),
    "person": (PERSON,)}
# Static surfaces that false moving points are counted on and training can weight.
StaticSurface = Literal["vegetation", "terrain", "ground", "structure"]
STATIC_SURFACES: dict[StaticSurface, tuple[int, ...]] = {
    "vegetation": (VEGETATION, TRUNK), "terrain": (TERRAIN,), "ground": (ROAD, PARKING, SIDEWALK),
    "structure": (BUILDING, FENCE, OTHER_STRUCTURE, POLE, TRAFFIC_SIGN)}


def _table(groups: Iterable[tuple[int, ...]], moving_too: bool) -> np.ndarray:
    """int8 [2^16]: each raw id's group index (-1: none); ``moving_too``: the moving ids too."""
    table = np.full(1 << 16, -1, np.int8)
    for k, ids in enumerate(groups):
        for i in ids:
            table[[i, MOVING_CLASS[i]] if moving_too else i] = k
    return table


_GROUP_OF = _table(ROAD_USER_GROUPS.values(), moving_too=True)
_SURFACE_OF = _table(STATIC_SURFACES.values(), moving_too=False)


def road_user_group(raw: np.ndarray) -> np.ndarray:
    """int8 [M]: each raw label's index in ROAD_USER_GROUPS, -1 for none."""
    return _GROUP_OF[np.asarray(raw).astype(np.uint32) & 0xFFFF]


def static_surface(raw: np.ndarray) -> np.ndarray:
    """int8 [M]: each raw label's index in STATIC_SURFACES, -1 for none."""
    return _SURFACE_OF[np.asarray(raw).astype(np.uint32) & 0xFFFF]
