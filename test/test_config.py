"""Config schema: defaults, presets, YAML round trip, errors that name the field."""

import math
from pathlib import Path

import pytest

from motionbev_core.config import (
    MotionBEVConfig,
    dump_yaml,
    from_dict,
    grid_coverage,
    load_preset,
    load_yaml,
    preset_names,
)
from motionbev_core.errors import ConfigError

REPO = Path(__file__).resolve().parents[1]


def test_defaults_are_the_paper_grid():
    cfg = MotionBEVConfig()
    assert cfg.grid.size == (480, 360, 32)
    assert (cfg.grid.rho_min, cfg.grid.rho_max) == (1.85, 50.15)
    assert cfg.grid.phi_min == -math.pi and cfg.grid.circular
    assert cfg.motion.window == 8 and cfg.motion.channels == 8 and cfg.motion.delay_frames == 7
    nd = cfg.with_overrides(motion={"mode": "no_delay"})
    assert nd.motion.channels == 1 and nd.motion.delay_frames == 0


@pytest.mark.parametrize("name", ["hdl64", "vlp16", "vlp32", "os1-128", "livox-avia"])
def test_presets_load(name):
    cfg = load_preset(name)
    assert cfg.sensor.name == name
    assert cfg.grid.rho_max > cfg.grid.rho_min


def test_presets_hold_sensor_facts_only():
    for name in preset_names():
        cfg = load_preset(name)
        assert cfg.grid == MotionBEVConfig().grid and cfg.motion == MotionBEVConfig().motion
    os1 = load_preset("os1-128").sensor
    assert os1.beams == 128 and os1.vertical_fov_deg == (-22.5, 22.5)
    assert load_preset("livox-avia").sensor.horizontal_fov_deg == pytest.approx(70.4)


def test_livox_paper_grid_config_is_narrow_without_ring_padding():
    cfg = load_yaml(REPO / "config" / "livox-avia-grid.yaml")
    assert cfg.sensor.name == "livox-avia" and not cfg.grid.circular
    assert cfg.grid.phi_bins == 64 and cfg.grid.phi_max < 1.0
    assert cfg.motion.image.yaw_limit == pytest.approx(cfg.grid.phi_max)


def test_grid_coverage_names_what_lies_outside_the_grid():
    grid = MotionBEVConfig().grid
    notes = grid_coverage(load_preset("os1-128").sensor, grid)
    assert notes == ["returns beyond rho=50.15 m (sensor range 120 m)",
                     "returns nearer than rho=1.85 m (sensor from 0.5 m)"]
    high = load_preset("vlp16").sensor.model_copy(update={"mount_height_m": 4.5})
    assert any("the ground (z=-4.5 m" in n for n in grid_coverage(high, grid))
    narrow = load_yaml(REPO / "config" / "livox-avia-grid.yaml").grid
    assert any("70.4 deg sector" in n for n in grid_coverage(load_preset("vlp16").sensor, narrow))


def test_sensor_facts_are_validated():
    with pytest.raises(ConfigError, match=r"sensor\.range_m"):
        from_dict({"sensor": {"range_m": [5.0, 1.0]}})


def test_yaml_round_trip(tmp_path):
    cfg = load_preset("vlp16").with_overrides(motion={"mode": "no_delay", "min_height": 0.3})
    path = tmp_path / "c.yaml"
    dump_yaml(cfg, path)
    assert load_yaml(path) == cfg


def test_yaml_preset_key_with_overrides(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("preset: os1-128\nmotion: {ratio: 0.3}\n")
    cfg = load_yaml(path)
    assert cfg.sensor.name == "os1-128" and cfg.motion.ratio == 0.3


@pytest.mark.parametrize(
    ("data", "field"),
    [
        ({"grid": {"rho_max": 1.0}}, "grid.rho_max"),
        ({"grid": {"z_bins": 1}}, "grid.z_bins"),
        ({"motion": {"ratio": 2.0}}, "motion.ratio"),
        ({"motion": {"mode": "later"}}, "motion.mode"),
        ({"model": {"num_threads": 0}}, "model.num_threads"),
        ({"grid": {"unknown_key": 1}}, "grid.unknown_key"),
    ],
)
def test_invalid_values_name_the_field(data, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        from_dict(data)


def test_unknown_preset_lists_known():
    with pytest.raises(ConfigError, match="hdl64"):
        load_preset("nope")


def test_bad_yaml_file(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("grid: [1, 2\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_yaml(path)
    with pytest.raises(ConfigError, match="cannot read"):
        load_yaml(tmp_path / "missing.yaml")
