"""Import of the authors' state_dicts: strict key/shape checks and clear errors."""

from __future__ import annotations

import json

import pytest
import torch

from motionbev_core.errors import CheckpointError
from motionbev_core.model.arch import ARCH_PRESETS
from motionbev_core.model.checkpoint import (
    DEAD_KEYS,
    load_authors_state_dict,
    network_from_checkpoint,
)
from motionbev_core.model.network import MotionBEVNet


def dead_tensors() -> dict[str, torch.Tensor]:
    """The 12 unused AMCM tensors with the authors' shapes (C_m = 16, 32, 64, 128)."""
    out = {}
    for k, cm in enumerate((16, 32, 64, 128)):
        p = f"BEV_model.network.CGM{k}."
        out[p + "motion_channel_attention.fc1.weight"] = torch.randn(cm // 8, cm, 1, 1)
        out[p + "motion_channel_attention.fc2.weight"] = torch.randn(cm, cm // 8, 1, 1)
        out[p + "motion_spatial_attention.conv1.weight"] = torch.randn(1, 2, 3, 3)
    return out


def authors_like(preset: str = "motionbev") -> dict[str, torch.Tensor]:
    state = dict(MotionBEVNet(ARCH_PRESETS[preset]).state_dict())
    state.update(dead_tensors())
    return state


@pytest.fixture(scope="module")
def manifest_state(shared_dir) -> dict[str, torch.Tensor]:
    """A state_dict with exactly the manifest's keys, order, shapes and dtypes."""
    manifest = json.loads((shared_dir / "reference" / "state_dict_manifest.json").read_text())
    gen = torch.Generator().manual_seed(0)
    state = {}
    for e in manifest["entries"]:
        if e["dtype"] == "int64":
            state[e["key"]] = torch.randint(0, 100, e["shape"], generator=gen)
        else:
            state[e["key"]] = torch.randn(e["shape"], generator=gen)
    return state


def test_manifest_shaped_checkpoint_imports_strictly(tmp_path, manifest_state):
    path = tmp_path / "MotionBEV-kitti.pt"
    torch.save(manifest_state, path)
    state = load_authors_state_dict(path)
    assert set(state) == set(manifest_state) - DEAD_KEYS
    assert len(state) == len(manifest_state) - 12
    net, arch = network_from_checkpoint(path)
    assert arch == ARCH_PRESETS["motionbev"] and not net.training
    key = "BEV_model.network.up0.conv.conv2.0.weight"
    assert torch.equal(net.state_dict()[key], manifest_state[key])


@pytest.mark.parametrize("wrap", ["module_prefix", "state_dict_wrapper"])
def test_prefix_and_wrapper_are_tolerated(tmp_path, wrap):
    state = authors_like()
    if wrap == "module_prefix":
        obj = {f"module.{k}": v for k, v in state.items()}
    else:
        obj = {"state_dict": state, "epoch": 3}
    torch.save(obj, tmp_path / "ckpt.pt")
    assert set(load_authors_state_dict(tmp_path / "ckpt.pt")) == set(state) - DEAD_KEYS


def test_one_channel_checkpoint_is_the_no_delay_model(tmp_path):
    torch.save(authors_like("motionbev-d0"), tmp_path / "d0.pt")
    net, arch = network_from_checkpoint(tmp_path / "d0.pt")
    assert arch == ARCH_PRESETS["motionbev-d0"] and net.motion_channels == 1


def test_missing_unexpected_and_misshaped_keys_are_named(tmp_path):
    state = authors_like()
    del state["BEV_model.network.up2.up.bias"]
    state["BEV_model.network.extra_head.weight"] = torch.zeros(3)
    state["fea_compression.0.weight"] = torch.zeros(16, 256)
    torch.save(state, tmp_path / "bad.pt")
    with pytest.raises(CheckpointError) as err:
        load_authors_state_dict(tmp_path / "bad.pt")
    msg = str(err.value)
    assert "1 missing (BEV_model.network.up2.up.bias)" in msg
    assert "1 unexpected (BEV_model.network.extra_head.weight)" in msg
    assert "1 mis-shaped (fea_compression.0.weight: [16, 256] expected [32, 256])" in msg


def test_many_missing_keys_are_counted_and_abbreviated(tmp_path):
    state = {k: v for k, v in authors_like().items() if not k.startswith("pt_model_in.")}
    torch.save(state, tmp_path / "no_pointnet.pt")
    with pytest.raises(CheckpointError, match=r"28 missing \(pt_model_in\.bn1\.weight, .*"
                                              r"\.\.\. \(23 more\)\)"):
        load_authors_state_dict(tmp_path / "no_pointnet.pt")


def test_dead_keys_only_are_dropped(tmp_path):
    state = authors_like()
    state["BEV_model.network.CGM0.motion_channel_attention.fc3.weight"] = torch.zeros(1)
    torch.save(state, tmp_path / "ckpt.pt")
    with pytest.raises(CheckpointError, match="1 unexpected .*fc3.weight"):
        load_authors_state_dict(tmp_path / "ckpt.pt")


@pytest.mark.parametrize("content", [b"not a checkpoint at all\n", b"PK\x03\x04garbage"])
def test_garbage_file_is_one_clear_line(tmp_path, content):
    path = tmp_path / "garbage.pt"
    path.write_bytes(content)
    with pytest.raises(CheckpointError, match="cannot read checkpoint") as err:
        load_authors_state_dict(path)
    assert "\n" not in str(err.value)


def test_non_state_dict_and_missing_file(tmp_path):
    torch.save([torch.zeros(3)], tmp_path / "list.pt")
    with pytest.raises(CheckpointError, match="is not a state_dict"):
        load_authors_state_dict(tmp_path / "list.pt")
    with pytest.raises(CheckpointError, match="not found"):
        load_authors_state_dict(tmp_path / "absent.pt")


def test_fixture_weights_import(tmp_path, shared_dir):
    fixture = torch.load(shared_dir / "reference" / "network_fixture.pt", weights_only=True)
    torch.save(fixture["state_dict"], tmp_path / "fixture_weights.pt")
    net, _ = network_from_checkpoint(tmp_path / "fixture_weights.pt")
    for key, value in net.state_dict().items():
        assert torch.equal(value, fixture["state_dict"][key])
