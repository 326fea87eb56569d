"""The network: parity with the authors' fixture, and behaviour of small random models."""

from __future__ import annotations

import json

import pytest
import torch
import torch.nn.functional as F
from helpers.models import FIXTURE_LOGIT_ATOL, TINY, random_inputs, random_net

from motionbev_core.config import GridConfig
from motionbev_core.errors import ConfigError
from motionbev_core.grid import PolarGrid
from motionbev_core.model.arch import ARCH_PRESETS, ArchConfig, get_preset
from motionbev_core.model.blocks import DropBlock2D, RingConv2d
from motionbev_core.model.checkpoint import DEAD_KEYS
from motionbev_core.model.network import MotionBEVNet, column_max, occupied_columns


@pytest.fixture(scope="module")
def fixture(shared_dir):
    return torch.load(shared_dir / "reference" / "network_fixture.pt", weights_only=True)


@pytest.fixture(scope="module")
def reference_net(fixture):
    net = MotionBEVNet(ARCH_PRESETS["motionbev"])
    state = {k: v for k, v in fixture["state_dict"].items() if k not in DEAD_KEYS}
    net.load_state_dict(state, strict=True)
    return net.eval()


def fixture_inputs(fixture):
    points = fixture["points"].numpy()
    proj = PolarGrid(GridConfig()).project(points[:, :3], points[:, 3])
    n = len(points)
    return (torch.from_numpy(proj.features), fixture["motion"], torch.from_numpy(proj.index),
            torch.zeros(n, dtype=torch.int64), 1)


def test_state_dict_keys_are_the_authors_minus_the_dead_ones(shared_dir):
    manifest = json.loads((shared_dir / "reference" / "state_dict_manifest.json").read_text())
    live = [e for e in manifest["entries"] if not e.get("unused_in_forward")]
    dead = {e["key"] for e in manifest["entries"] if e.get("unused_in_forward")}
    assert dead == DEAD_KEYS
    ours = MotionBEVNet(ARCH_PRESETS["motionbev"]).state_dict()
    assert list(ours) == [e["key"] for e in live]
    assert [list(v.shape) for v in ours.values()] == [e["shape"] for e in live]
    params = sum(p.numel() for p in MotionBEVNet(ARCH_PRESETS["motionbev"]).parameters())
    assert params == manifest["totals"]["parameters"] - manifest["totals"]["unused_parameters"]


@pytest.mark.parametrize("scripted", [False, True], ids=["eager", "torchscript"])
def test_fixture_parity(fixture, reference_net, scripted):
    inputs = fixture_inputs(fixture)
    assert torch.equal(inputs[2], fixture["voxel_index"])
    net = torch.jit.script(reference_net) if scripted else reference_net
    with torch.inference_mode():
        logits = net(*inputs)
    assert logits.shape == fixture["point_logits"].shape and logits.dtype == torch.float32
    assert (logits - fixture["point_logits"]).abs().max().item() < FIXTURE_LOGIT_ATOL
    assert torch.equal(logits.argmax(dim=1), fixture["point_labels"])
    assert torch.equal(logits.argmax(dim=1), fixture["point_labels"])


def test_output_shape_and_voxels_share_logits():
    net = random_net()
    feat, motion, index, batch, b = random_inputs(TINY, 600)
    index[1] = index[0]                      # two points in one voxel, different features
    with torch.no_grad():
        out = net(feat, motion, index, batch, b)
    assert out.shape == (600, 2) and out.dtype == torch.float32 and torch.isfinite(out).all()
    assert torch.equal(out[0], out[1])
    assert out[:, 0].std() > 0 and out[:, 1].std() > 0


def test_head_matches_dense_authors_layout():
    """The gathered head equals the dense [B, 2, H, W, Z] output read at each voxel,
    with channel c = 2 z + class."""
    net = random_net()
    inputs = random_inputs(TINY, 500, batch_size=2)
    feat, motion, index, batch, b = inputs
    decoder = {}
    hook = net.BEV_model.network.up0.register_forward_hook(
        lambda _m, _i, out: decoder.setdefault("x", out))
    with torch.no_grad():
        out = net(*inputs)
        hook.remove()
        outc = net.BEV_model.network.outc.conv
        dense = outc(decoder["x"])                                  # [B, 2Z, H, W]
        h, w, z = TINY.grid_size
        dense = dense.permute(0, 2, 3, 1).reshape(b, h, w, z, 2).permute(0, 4, 1, 2, 3)
        ref = dense[batch, :, index[:, 0], index[:, 1], index[:, 2]]
    assert torch.allclose(out, ref, atol=1e-5)


def test_bev_images_are_column_max_and_zero_when_empty():
    net = random_net()
    feat, motion, index, batch, b = random_inputs(TINY, 300, batch_size=2)
    seen = {}
    hook = net.BEV_model.register_forward_pre_hook(
        lambda _m, args: seen.update(app=args[0], mot=args[1]))
    with torch.no_grad():
        net(feat, motion, index, batch, b)
        hook.remove()
        h, w, _ = TINY.grid_size
        key = (batch * h + index[:, 0]) * w + index[:, 1]
        cols, inv = torch.unique(key, return_inverse=True)
        d = TINY.pointnet_dims[-1]
        pooled = torch.zeros(len(cols), d).scatter_reduce(
            0, inv[:, None].expand(-1, d), net.pt_model_in(feat), "amax", include_self=False)
        comp = net.fea_compression(pooled)
    app = seen["app"].permute(0, 2, 3, 1).reshape(-1, TINY.compression)
    mot = seen["mot"].permute(0, 2, 3, 1).reshape(-1, TINY.motion_channels)
    empty = torch.ones(b * h * w, dtype=torch.bool)
    empty[cols] = False
    assert torch.equal(app[empty], torch.zeros_like(app[empty]))
    assert torch.equal(mot[empty], torch.zeros_like(mot[empty]))
    assert torch.allclose(app[cols], comp, atol=1e-6)
    one = (key == key[0])
    assert torch.equal(mot[key[0]], motion[one].max(dim=0).values)


def test_batch_samples_are_independent():
    """A batch of 2 gives each sample's batch-of-1 logits (per-sample columns and AMCM means);
    empty samples in a batch change nothing."""
    net = random_net()
    feat, motion, index, _, _ = random_inputs(TINY, 400, seed=3)
    alone = random_inputs(TINY, 250, seed=4)
    with torch.no_grad():
        single_a = net(feat, motion, index, torch.zeros(400, dtype=torch.int64), 1)
        single_b = net(*alone[:3], torch.zeros(250, dtype=torch.int64), 1)
        both = net(torch.cat([feat, alone[0]]), torch.cat([motion, alone[1]]),
                   torch.cat([index, alone[2]]),
                   torch.cat([torch.zeros(400, dtype=torch.int64),
                              torch.ones(250, dtype=torch.int64)]), 2)
        padded = net(feat, motion, index, torch.ones(400, dtype=torch.int64), 3)
    assert torch.allclose(both[:400], single_a, atol=1e-5)
    assert torch.allclose(both[400:], single_b, atol=1e-5)
    assert torch.allclose(padded, single_a, atol=1e-5)


@pytest.mark.parametrize("circular", [True, False])
def test_phi_shift_equivariance_needs_ring_padding(circular):
    arch = TINY.replace(circular=circular)
    net = random_net(arch)
    feat, motion, index, batch, b = random_inputs(arch, 700, seed=5)
    shifted = index.clone()
    shifted[:, 1] = (index[:, 1] + 16) % arch.grid_size[1]
    with torch.no_grad():
        out = net(feat, motion, index, batch, b)
        out_shifted = net(feat, motion, shifted, batch, b)
    same = torch.allclose(out, out_shifted, atol=1e-5)
    assert same == circular


@pytest.mark.parametrize("width,strip_min_width", [(1, 128), (7, 128), (2, 2), (3, 2), (9, 2)])
def test_ring_conv_equals_explicit_circular_pad(width, strip_min_width):
    torch.manual_seed(width)
    conv = RingConv2d(3, 5, circular=True)
    conv.strip_min_width = strip_min_width          # copied pad, or edge columns from a strip
    x = torch.randn(2, 3, 6, width)
    padded = x[..., torch.arange(-1, width + 1) % width]
    ref = F.conv2d(padded, conv.weight, conv.bias, padding=(1, 0))
    assert torch.allclose(conv(x), ref, atol=1e-6)
    x_cl = x.contiguous(memory_format=torch.channels_last)
    assert torch.allclose(torch.jit.script(conv)(x_cl), ref, atol=1e-6)
    flat = RingConv2d(3, 5, circular=False)
    assert torch.allclose(flat(x), F.conv2d(x, flat.weight, flat.bias, padding=1), atol=1e-6)


def test_dropblock_drops_blocks_only_in_training():
    torch.manual_seed(0)
    block = DropBlock2D(drop_prob=0.3, block_size=7)
    x = torch.ones(2, 4, 64, 64)
    assert torch.equal(block.eval()(x), x)
    y = block.train()(x)
    dropped = y == 0
    assert dropped.any() and (~dropped).any()
    assert torch.equal(dropped[:, :1].expand_as(dropped), dropped)      # shared over channels
    kept = y[~dropped]
    assert torch.allclose(kept, kept[0].expand_as(kept)) and kept[0] > 1   # rescaled
    assert torch.equal(DropBlock2D(0.0, 7).train()(x), x)


def test_training_batch_backward_reaches_every_parameter():
    net = random_net().train()
    feat, motion, index, batch, b = random_inputs(TINY, 800, batch_size=2)
    logits = net(feat, motion, index, batch, b)
    loss = F.cross_entropy(logits, (motion[:, 0] > 0).long())
    loss.backward()
    missing = [n for n, p in net.named_parameters() if p.grad is None or not p.grad.abs().sum()]
    assert not missing


def test_chunked_eval_pooling_equals_whole_pooling():
    net = random_net()
    net.point_chunk = 37
    feat, _, index, _, _ = random_inputs(TINY, 500)
    key = index[:, 0] * TINY.grid_size[1] + index[:, 1]
    cols, inv = torch.unique(key, return_inverse=True)
    with torch.no_grad():
        chunked = net.pooled_point_features(feat, inv, len(cols))
        whole = column_max(net.point_features(feat), inv, len(cols))
    assert torch.allclose(chunked, whole, rtol=0, atol=1e-6)


def test_occupied_columns_equals_unique():
    key = torch.randint(0, 1000, (5000,))
    cols, inv = occupied_columns(key, 1000)
    ref_cols, ref_inv = torch.unique(key, sorted=True, return_inverse=True)
    assert torch.equal(cols, ref_cols) and torch.equal(inv, ref_inv)


def test_empty_scan_gives_empty_output():
    net = torch.jit.script(random_net())
    out = net(torch.zeros(0, 9), torch.zeros(0, 3), torch.zeros(0, 3, dtype=torch.int64),
              torch.zeros(0, dtype=torch.int64), 1)
    assert out.shape == (0, 2)


@pytest.mark.parametrize("name", ["motionbev-lite", "motionbev-lite-d0", "motionbev-rt",
                                  "motionbev-rt-d0", "motionbev-rt12"])
def test_preset_grid_shapes_work(name):
    """The lite grid (240 x 180: widths 180, 90, 45, 22, 11) and the rt grid (160 x 128)
    run end to end, scripted."""
    arch = get_preset(name)
    net = torch.jit.script(random_net(arch))
    inputs = random_inputs(arch, 2000)
    with torch.no_grad():
        out = net(*inputs)
    assert out.shape == (2000, 2) and torch.isfinite(out).all()


def test_wrong_input_width_is_rejected():
    net = random_net()
    feat, motion, index, batch, b = random_inputs(TINY, 10)
    with pytest.raises(ValueError, match="motion"):
        net(feat, motion[:, :2], index, batch, b)


def test_arch_config_validation_and_round_trip():
    lite = ARCH_PRESETS["motionbev-lite"]
    assert ArchConfig.from_dict(json.loads(json.dumps(lite.to_dict()))) == lite
    with pytest.raises(ConfigError, match="grid_size"):
        ArchConfig("x", 8, (480, 15, 32))
    with pytest.raises(ConfigError, match="width"):
        ArchConfig("x", 8, (480, 360, 32), width=7)
    with pytest.raises(ConfigError, match="unknown field"):
        ArchConfig.from_dict({**lite.to_dict(), "depth": 5})
    with pytest.raises(ConfigError, match="unknown architecture"):
        get_preset("motionbev-huge")
