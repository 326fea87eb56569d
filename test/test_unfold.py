"""init_from a model file: folded BatchNorms put back, motion channels widened (training.unfold)."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
import yaml
from helpers.scenes import street
from test_baseline import write_street_sequence
from test_train import TINY_ARCH, _read_metrics, tiny_config

from motionbev_core.errors import ConfigError
from motionbev_core.model.blocks import DropBlock2D
from motionbev_core.model.modelfile import load_model
from motionbev_core.model.network import MotionBEVNet
from motionbev_core.training import load_train_config, train
from motionbev_core.training.data import MosDataset, collate, compute_sequence
from motionbev_core.training.unfold import check_compatible, load_model_file_weights


@pytest.fixture(scope="module")
def street_seq(tmp_path_factory) -> Path:
    return write_street_sequence(tmp_path_factory.mktemp("kitti") / "00", street(frames=10))


def _run(tmp_path: Path, name: str, cfg: dict):
    path = tmp_path / f"{name}.yaml"
    cfg["output_dir"] = str(tmp_path / name)
    path.write_text(yaml.safe_dump(cfg))
    return train(path, progress=False)


@pytest.fixture(scope="module")
def no_delay_file(street_seq, tmp_path_factory):
    """A trained no-delay model file: its BatchNorms have non-trivial statistics, then folded."""
    tmp = tmp_path_factory.mktemp("nd")
    cfg = tiny_config([street_seq], [street_seq], epochs=2,
                      runtime={"preset": "hdl64", "motion": {"mode": "no_delay"}})
    return _run(tmp, "nd", cfg).model_path


def _batches(cfg, seq: Path, n: int = 3):
    frames = compute_sequence(seq, cfg.runtime_config(), None).frames
    data = MosDataset(frames, cfg.runtime_config())
    return [collate([data[i]]) for i in range(n)]


@pytest.mark.parametrize("mode", ["no_delay", "causal"])
def test_a_model_file_loads_into_a_training_network_with_the_same_function(
        street_seq, no_delay_file, tmp_path, mode):
    """Eval-mode logits of the unfolded network equal the file's (causal: the new channels'
    weights start at zero, so random values in them change nothing)."""
    cfg = load_train_config_for(tmp_path, street_seq, mode)
    loaded = load_model(no_delay_file)
    net = MotionBEVNet(cfg.arch_config())
    check_compatible(loaded, cfg.arch_config(), cfg.runtime_config())
    batches = _batches(cfg, street_seq)
    unfolded = load_model_file_weights(net, loaded, batches, torch.device("cpu"))
    assert unfolded > 0
    net.eval()
    for b in batches:
        motion = b.motion if mode == "no_delay" else torch.rand(len(b.motion), 8)
        ours = net(b.features, motion, b.index, b.batch_index, b.batch_size)
        theirs = loaded.module(b.features, motion[:, :1], b.index, b.batch_index, b.batch_size)
        torch.testing.assert_close(ours, theirs, rtol=1e-4, atol=1e-4)


def test_unfolded_batchnorms_keep_the_function_in_training_mode(street_seq, no_delay_file,
                                                                tmp_path):
    """Measured on one batch, training mode (which normalises with that batch's statistics)
    gives the file's logits on it: each unfolded BatchNorm rescales with what it measured (the
    input BatchNorms, which the file keeps, stay in eval mode here)."""
    cfg = load_train_config_for(tmp_path, street_seq, "no_delay")
    loaded = load_model(no_delay_file)
    net = MotionBEVNet(cfg.arch_config())
    (batch,) = _batches(cfg, street_seq, 1)
    load_model_file_weights(net, loaded, [batch], torch.device("cpu"))
    kept_norms = {k.rsplit(".", 1)[0] for k in loaded.module.state_dict()
                  if k.endswith("running_mean")}
    assert kept_norms
    net.train()
    for m in net.modules():
        if isinstance(m, (torch.nn.Dropout, DropBlock2D)):
            m.eval()
    for name in kept_norms:
        net.get_submodule(name).eval()
    args = (batch.features, batch.motion, batch.index, batch.batch_index, batch.batch_size)
    with torch.no_grad():
        torch.testing.assert_close(net(*args), loaded.module(*args), rtol=1e-3, atol=1e-3)


def load_train_config_for(tmp_path: Path, seq: Path, mode: str):
    path = tmp_path / f"{mode}.yaml"
    path.write_text(yaml.safe_dump(tiny_config(
        [seq], [], runtime={"preset": "hdl64", "motion": {"mode": mode}})))
    return load_train_config(path)


def test_a_model_file_of_another_architecture_is_refused(street_seq, no_delay_file, tmp_path):
    wide = tiny_config([street_seq], [], runtime={"preset": "hdl64", "motion": {"mode": "causal"}})
    wide["arch"] = {**TINY_ARCH, "overrides": {**TINY_ARCH["overrides"], "width": 6}}
    path = tmp_path / "wide.yaml"
    path.write_text(yaml.safe_dump(wide))
    cfg = load_train_config(path)
    with pytest.raises(ConfigError, match="does not fit"):
        check_compatible(load_model(no_delay_file), cfg.arch_config(), cfg.runtime_config())
    no_intensity = load_train_config_for(tmp_path, street_seq, "causal")
    runtime = no_intensity.runtime_config().with_overrides(grid={"intensity_feature": False})
    with pytest.raises(ConfigError, match="intensity_feature"):
        check_compatible(load_model(no_delay_file), no_intensity.arch_config(), runtime)


def test_training_from_a_model_file_starts_where_the_file_is(street_seq, no_delay_file,
                                                            tmp_path):
    """One step of a causal run from the no-delay file has a lower loss than one from scratch."""
    extra = {"runtime": {"preset": "hdl64", "motion": {"mode": "causal"}}, "stop_after_s": 1e-6}
    second = _run(tmp_path, "from-file",
                  tiny_config([street_seq], [street_seq], init_from=str(no_delay_file), **extra))
    fresh = _run(tmp_path, "fresh", tiny_config([street_seq], [street_seq], **extra))
    assert second.iterations == 1
    assert second.best_val_iou is not None and fresh.best_val_iou is not None

    def first_loss(summary) -> float:
        return next(float(r["loss"]) for r in _read_metrics(summary.metrics_csv)
                    if r["kind"] == "train")

    assert first_loss(second) < first_loss(fresh)
