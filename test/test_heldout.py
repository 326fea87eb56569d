"""Held-out scoring: the tallies by range band and road-user group, and gate overrides."""

from __future__ import annotations

import numpy as np
import pytest

from motionbev_core.errors import ConfigError
from motionbev_core.scan import LABEL_MOVING, LABEL_UNKNOWN
from motionbev_core.sim.classes import BUILDING, BUS, CAR, MOVING_CLASS, TERRAIN, TRUNK, VEGETATION
from motionbev_core.training.heldout import Tally, main, runtime_for


def test_tally_splits_counts_by_band_and_group():
    # a moving bus at 5 m (found), a moving car at 25 m (missed), static wall at 5 m and 40 m
    raw = np.array([MOVING_CLASS[BUS], MOVING_CLASS[BUS], MOVING_CLASS[CAR], BUILDING, BUILDING],
                   dtype=np.uint32)
    pred = np.array([LABEL_MOVING, LABEL_UNKNOWN, 0, LABEL_MOVING, LABEL_MOVING], dtype=np.uint8)
    xyz = np.array([[5, 0, 0], [5, 0.5, 0], [25, 0, 0], [0, 5, 0], [40, 0, 0]], dtype=np.float32)
    t = Tally()
    t.add(raw, pred, xyz, ["all"])
    s = t.summary()
    assert (s["all"]["tp"], s["all"]["fp"], s["all"]["fn"]) == (1, 2, 2)   # unknown = missed
    assert (s["all|0-10 m"]["tp"], s["all|0-10 m"]["fp"], s["all|0-10 m"]["fn"]) == (1, 1, 1)
    assert s["all|large"]["recall"] == 0.5 and s["all|large"]["fp"] == 0
    assert s["all|large < 10 m"]["iou"] == pytest.approx(1 / 3)  # the wall at 5 m counts
    assert s["all|car"]["recall"] == 0.0
    assert t.frames == 1


def test_tally_counts_false_moving_points_by_static_surface():
    raw = np.array([VEGETATION, TRUNK, TERRAIN, TERRAIN, BUILDING, MOVING_CLASS[CAR], CAR],
                   dtype=np.uint32)
    pred = np.array([LABEL_MOVING, LABEL_MOVING, LABEL_MOVING, 0, 0, LABEL_MOVING, LABEL_MOVING],
                    dtype=np.uint8)
    t = Tally()
    for _ in range(2):
        t.add(raw, pred, np.full((len(raw), 3), 5.0, np.float32), ["all"])
    s = t.summary()
    assert s["all"]["fp"] == 8
    assert [s[f"all|false on {n}"]["fp"] for n in ("vegetation", "terrain", "ground",
                                                    "structure", "road users")] == [4, 2, 0, 0, 2]
    assert t.false_line() == ("false moving a frame: 4.0, on vegetation 2.0, on terrain 1.0, "
                              "on ground 0.0, on structure 0.0, on road users 1.0")


def test_gate_fields_can_be_overridden_and_unknown_ones_are_refused():
    assert runtime_for("delayed", {"dilate": 0, "min_share": 0.5}).gate.dilate == 0
    assert runtime_for("no_delay").gate == runtime_for("delayed").gate
    with pytest.raises(ConfigError, match="gate.dilat"):
        runtime_for("delayed", {"dilat": 0})


def test_arguments_without_a_value_are_a_usage_error(capsys, tmp_path):
    with pytest.raises(SystemExit) as exit_:
        main([str(tmp_path), "--model", "delayed=m.pt", "--gate", "dilate"])
    assert exit_.value.code == 2
    assert "expected NAME=VALUE, got 'dilate'" in capsys.readouterr().err
