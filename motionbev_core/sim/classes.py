"""Raw SemanticKITTI class ids the simulator labels with, and which of them move."""

from __future__ import annotations

# Static scenery.
ROAD, PARKING, SIDEWALK, BUILDING, FENCE, OTHER_STRUCTURE = 40, 44, 48, 50, 51, 52
VEGETATION, TRUNK, TERRAIN, POLE, TRAFFIC_SIGN = 70, 71, 72, 80, 81
# Road users (static ids; the moving ids follow from MOVING_CLASS).
CAR, BUS, MOTORCYCLIST, TRUCK = 10, 13, 32, 18
PERSON, BICYCLIST = 30, 31
MOVING_CLASS = {CAR: 252, BICYCLIST: 253, PERSON: 254, MOTORCYCLIST: 255, BUS: 257, TRUCK: 258}
LARGE_VEHICLES = (BUS, TRUCK)
MOVING_SPEED = 0.2  # m/s; slower agents are labelled static, as SemanticKITTI does
