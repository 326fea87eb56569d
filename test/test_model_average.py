"""Weight averages of model files (``motionbev_core.model.average``, ``average-models``)."""

from __future__ import annotations

import pytest
import torch
from helpers.models import TINY, random_inputs, random_net

from motionbev_core.config import MotionBEVConfig
from motionbev_core.errors import ModelConfigError
from motionbev_core.model.arch import ArchConfig
from motionbev_core.model.average import average_models
from motionbev_core.model.modelfile import (
    config_for_arch,
    export_model,
    load_model,
    set_threshold,
    sha256_of,
)

DELAYED = MotionBEVConfig().with_overrides(motion={"n_last": 2, "n_prev": 1})   # 3 channels
CFG = config_for_arch(TINY, DELAYED)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    root = tmp_path_factory.mktemp("soup")
    return [export_model(random_net(seed=s), TINY, CFG, root / f"net{s}.pt", {"seed": s})
            for s in (0, 1, 2)]


def _state(path):
    return load_model(path).module.state_dict()


def test_the_mean_of_each_weight_with_the_inputs_on_record(files, tmp_path):
    a, b, _ = files
    out = average_models([a, b], tmp_path / "mean.pt", weights=[3, 1])
    mean, sa, sb = _state(out), _state(a), _state(b)
    assert mean.keys() == sa.keys()
    for key, value in mean.items():
        if value.is_floating_point():
            torch.testing.assert_close(value, 0.75 * sa[key] + 0.25 * sb[key], rtol=0, atol=1e-6)
        else:   # integer buffers (BatchNorm batch counters) come from the first file
            assert torch.equal(value, sa[key])
    assert any(not torch.equal(sa[k], sb[k]) for k in sa), "the two test networks are equal"
    loaded = load_model(out)
    assert (loaded.arch, loaded.cfg, loaded.threshold) == (TINY, CFG, 0.5)
    assert [(r["file"], r["sha256"], r["weight"], r["provenance"])
            for r in loaded.provenance["averaged"]] == [
        (a.name, sha256_of(a), 0.75, {"seed": 0}), (b.name, sha256_of(b), 0.25, {"seed": 1})]


def test_a_file_averaged_with_itself_gives_its_own_outputs(files, tmp_path):
    a = files[0]
    out = average_models([a, a, a], tmp_path / "same.pt")
    inputs = random_inputs(TINY, 600)
    with torch.no_grad():
        torch.testing.assert_close(load_model(out).module(*inputs), load_model(a).module(*inputs),
                                   rtol=0, atol=1e-5)


def test_the_default_weights_are_equal(files, tmp_path):
    out = average_models(files, tmp_path / "plain.pt")
    states = [_state(f) for f in files]
    for key, value in _state(out).items():
        if value.is_floating_point():
            torch.testing.assert_close(value, sum(s[key] for s in states) / 3, rtol=0, atol=1e-6)


def test_files_that_differ_in_what_they_were_trained_for_are_refused(files, tmp_path):
    a = files[0]
    wide = ArchConfig("tiny-wide", motion_channels=3, grid_size=(20, 32, 4), width=6,
                      pointnet_dims=(8, 16), compression=6)
    other_motion = CFG.with_overrides(motion={"ratio": CFG.motion.ratio + 0.1})
    cases = {
        "architectures": export_model(random_net(wide), wide, CFG, tmp_path / "w.pt", {}),
        "motion": export_model(random_net(), TINY, other_motion, tmp_path / "m.pt", {}),
        "thresholds": set_threshold(a, tmp_path / "t.pt", 0.4, note="test"),
    }
    for why, other in cases.items():
        with pytest.raises(ModelConfigError, match=why):
            average_models([a, other], tmp_path / "bad.pt")
    with pytest.raises(ModelConfigError, match="at least two"):
        average_models([a], tmp_path / "bad.pt")
    for bad in ([1.0], [1.0, -1.0], [0.0, 0.0]):
        with pytest.raises(ModelConfigError, match="weights"):
            average_models([a, files[1]], tmp_path / "bad.pt", weights=bad)
    assert not (tmp_path / "bad.pt").exists()
