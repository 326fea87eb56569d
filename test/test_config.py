"""Config schema: defaults, presets, YAML round trip, errors that name the field."""

import math

import pytest

from motionbev_core.config import (
    MotionBEVConfig,
    dump_yaml,
    from_dict,
    load_preset,
    load_yaml,
    preset_names,
)
from motionbev_core.errors import ConfigError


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


def test_livox_preset_is_narrow_without_ring_padding():
    cfg = load_preset("livox-avia")
    assert not cfg.grid.circular
    assert cfg.grid.phi_bins == 64 and cfg.grid.phi_max < 1.0
    assert cfg.motion.image.yaw_limit == pytest.approx(cfg.grid.phi_max)


def test_hdl64_preset_equals_defaults_except_description():
    assert load_preset("hdl64").grid == MotionBEVConfig().grid
    assert "hdl64" in preset_names()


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
