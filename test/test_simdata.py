"""The bundled models' simulation plan: training never sees the held-out families, sensors or
scenes, and the glazed and thicket copies plan the scenes of the splits they copy."""

from __future__ import annotations

from pathlib import Path

import pytest

from motionbev_core.config import read_yaml_mapping
from motionbev_core.errors import ConfigError
from motionbev_core.training.simdata import plan_split

PLAN = Path(__file__).resolve().parents[1] / "config/train/sim-v2-data.yaml"


@pytest.fixture(scope="module")
def plans() -> dict[str, list[dict]]:
    splits = read_yaml_mapping(PLAN, "simulation plan")["splits"]
    return {name: plan_split(spec) for name, spec in splits.items()}


def test_training_splits_hold_no_held_out_family_sensor_or_seed(plans):
    train = [e for name, p in plans.items() if name.startswith("train") for e in p]
    held = [e for name, p in plans.items() if not name.startswith("train") for e in p]
    assert len(train) >= 185 and len(held) >= 30
    assert not {e["family"] for e in train} & {"turn", "standstill"}
    assert "os1-64" not in {e["sensor"] for e in train}
    assert not {e["seed"] for e in train} & {e["seed"] for e in held}


def test_glazed_copies_plan_the_scenes_they_copy(plans):
    for split in ("train", "train2", "train3", "train4", "val", "val2", "test"):
        solid, glazed = plans[split], plans[f"{split}-glass"]
        assert {e["glazed"] for e in solid} == {False} and {e["glazed"] for e in glazed} == {True}
        assert [{**e, "glazed": True} for e in solid] == glazed
    assert plans["train5"] != plans["train6"]
    assert {e["glazed"] for name in ("train5", "train6", "test2-glass") for e in plans[name]} \
        == {True}


def test_splits_made_before_thickets_plan_none(plans):
    made_with = {name for name, p in plans.items() if {e["thickets"] for e in p} == {True}}
    assert made_with == {"train7", "test-thicket"}
    assert [{**e, "glazed": True, "thickets": True} for e in plans["test"]] \
        == plans["test-thicket"]


@pytest.mark.parametrize("key", ["glazed", "thickets"])
def test_switches_must_be_booleans(key):
    spec = {"seed": 1, "sequences": 2, "frames": 3, "families": {"cruise": 1.0},
            "sensors": {"hdl64": 1.0}, key: "no"}
    with pytest.raises(ConfigError, match=f"{key} must be true or false"):
        plan_split(spec)


def test_unknown_sensor_is_refused():
    spec = {"seed": 1, "sequences": 2, "frames": 3, "families": {"cruise": 1.0},
            "sensors": {"hdl-65": 1.0}}
    with pytest.raises(ConfigError, match="unknown sensors"):
        plan_split(spec)
