"""Model files: export / load round trip, torch-only loading, config checks, clear errors."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
import torch
from helpers.models import FIXTURE_LOGIT_ATOL, TINY, random_inputs, random_net

from motionbev_core.config import MotionBEVConfig
from motionbev_core.errors import ConfigError, ModelConfigError
from motionbev_core.grid import PolarGrid
from motionbev_core.model.fold import fold_batchnorm
from motionbev_core.model.modelfile import (
    check_compatible,
    config_for_arch,
    export_model,
    geometry_changes,
    import_checkpoint_to_model,
    load_model,
    rescript_model,
    set_threshold,
    sha256_of,
    with_model_geometry,
)
from motionbev_core.segmenter import NetworkPredictor

DELAYED = MotionBEVConfig().with_overrides(motion={"n_last": 2, "n_prev": 1})   # 3 channels
PROVENANCE = {"training": "unit test", "seed": 0, "command": ["pytest"]}


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    net = random_net()
    path = tmp_path_factory.mktemp("model") / "tiny.pt"
    export_model(net, TINY, config_for_arch(TINY, DELAYED), path, PROVENANCE)
    return net, path


def test_round_trip_outputs_and_embedded_config(exported):
    net, path = exported
    loaded = load_model(path, runtime=DELAYED)
    assert isinstance(loaded.module, torch.jit.ScriptModule)
    assert loaded.arch == TINY and loaded.provenance == PROVENANCE and loaded.device == "cpu"
    assert loaded.cfg == config_for_arch(TINY, DELAYED) and loaded.cfg.grid.size == (20, 32, 4)
    inputs = random_inputs(TINY, 700, batch_size=2)
    with torch.no_grad():
        ref = net(*inputs)
        folded = fold_batchnorm(net)(*inputs)
        out = loaded.module(*inputs)
    assert torch.equal(out, folded)
    assert torch.allclose(out, ref, atol=1e-5)


def test_export_leaves_the_given_network_alone(exported):
    net, _ = exported
    assert not net.training and any(isinstance(m, torch.nn.BatchNorm2d) for m in net.modules())


def test_model_file_runs_with_only_torch(exported, tmp_path):
    net, path = exported
    inputs = random_inputs(TINY, 500, seed=9)
    torch.save(list(inputs[:4]), tmp_path / "inputs.pt")
    code = (
        "import sys, torch\n"
        f"m = torch.jit.load({str(path)!r})\n"
        f"feat, motion, index, batch = torch.load({str(tmp_path / 'inputs.pt')!r})\n"
        "with torch.no_grad():\n"
        "    out = m(feat, motion, index, batch, 1)\n"
        f"torch.save(out, {str(tmp_path / 'out.pt')!r})\n"
        "assert not [n for n in sys.modules if n.startswith('motionbev')]\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env,
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    with torch.no_grad():
        ref = fold_batchnorm(net)(*inputs)
    assert torch.allclose(torch.load(tmp_path / "out.pt"), ref, atol=1e-6)


def test_mismatching_runtime_config_names_each_field(exported):
    _, path = exported
    runtime = DELAYED.with_overrides(motion={"mode": "no_delay", "ratio": 0.3},
                                     grid={"rho_max": 60.0})
    with pytest.raises(ModelConfigError) as err:
        load_model(path, runtime=runtime)
    msg = str(err.value)
    assert msg.startswith("model file tiny.pt was trained for ")
    assert "motion.mode='delayed' but the runtime config has 'no_delay'" in msg
    assert "motion.ratio=0.2 but the runtime config has 0.3" in msg
    assert "grid.rho_max" not in msg, "the grid follows the model"
    assert "motion channels=3 but the runtime config has 1" in msg


def test_grid_sizes_follow_the_model(exported):
    _, path = exported
    runtime = DELAYED.with_overrides(grid={"rho_bins": 480, "phi_bins": 360, "z_bins": 32,
                                           "mask_out_of_grid": True,
                                           "rho_max": 50.15 + 1e-8})
    assert load_model(path, runtime=runtime).cfg.grid.size == TINY.grid_size


def test_grid_and_motion_image_follow_the_model():
    """The grid belongs to the model: other bounds in the runtime config are replaced, not
    refused, and each replaced field is named."""
    model_cfg = config_for_arch(TINY, DELAYED)
    runtime = DELAYED.with_overrides(grid={"circular": False, "rho_min": 1.0},
                                     motion={"image": {"range_max": 80.0}})
    check_compatible(model_cfg, TINY, runtime)
    assert geometry_changes(runtime, model_cfg) == [
        "grid.rho_min=1.0 -> 1.85", "grid.circular=False -> True",
        "motion.image.range_max=80.0 -> 60.0"]
    adopted = with_model_geometry(runtime, model_cfg)
    assert adopted.grid == model_cfg.grid and adopted.motion.image == model_cfg.motion.image
    assert geometry_changes(adopted, model_cfg) == []
    with pytest.raises(ModelConfigError, match=r"motion.min_height=0.4 .* has 0.5"):
        check_compatible(model_cfg, TINY, runtime.with_overrides(motion={"min_height": 0.5}))


def test_export_rejects_inconsistent_config(tmp_path):
    with pytest.raises(ModelConfigError, match="grid size"):
        export_model(random_net(), TINY, DELAYED, tmp_path / "x.pt", {})
    with pytest.raises(ModelConfigError, match="takes 3 motion channel"):
        config_for_arch(TINY, MotionBEVConfig())
    with pytest.raises(ModelConfigError, match="JSON"):
        export_model(random_net(), TINY, config_for_arch(TINY, DELAYED), tmp_path / "x.pt",
                     {"seed": object()})


def test_unreadable_files_give_one_clear_line(exported, tmp_path):
    _, path = exported
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"\x00\x01 definitely not a model")
    state_dict = tmp_path / "state_dict.pt"
    torch.save(random_net().state_dict(), state_dict)
    bare = tmp_path / "bare_script.pt"
    torch.jit.script(random_net()).save(str(bare))
    cases = [(tmp_path / "absent.pt", "not found"), (truncated, "not a readable TorchScript"),
             (garbage, "not a readable TorchScript"), (state_dict, "not a readable TorchScript"),
             (bare, "no embedded motionbev.json")]
    for file, what in cases:
        with pytest.raises(ModelConfigError, match=what) as err:
            load_model(file)
        assert "\n" not in str(err.value)


def test_devices(exported):
    _, path = exported
    assert load_model(path, device="auto").device == ("cuda" if torch.cuda.is_available()
                                                       else "cpu")
    with pytest.raises(ModelConfigError, match="model.device"):
        load_model(path, device="tpu")
    if not torch.cuda.is_available():
        with pytest.raises(ModelConfigError, match="CUDA is not available"):
            load_model(path, device="cuda")


def test_imported_authors_weights_reproduce_the_fixture(tmp_path, shared_dir):
    from motionbev_core.config import GridConfig
    from motionbev_core.grid import PolarGrid

    fixture = torch.load(shared_dir / "reference" / "network_fixture.pt", weights_only=True)
    ckpt = tmp_path / "MotionBEV-kitti-val.pt"
    torch.save(fixture["state_dict"], ckpt)
    path = import_checkpoint_to_model(ckpt, tmp_path / "motionbev.pt", MotionBEVConfig())
    loaded = load_model(path, runtime=MotionBEVConfig())
    assert loaded.arch.name == "motionbev"
    assert loaded.provenance["checkpoint"] == ckpt.name
    assert loaded.provenance["checkpoint_sha256"] == sha256_of(ckpt)
    points = fixture["points"].numpy()
    proj = PolarGrid(GridConfig()).project(points[:, :3], points[:, 3])
    with torch.inference_mode():
        logits = loaded.module(torch.from_numpy(proj.features), fixture["motion"],
                               torch.from_numpy(proj.index),
                               torch.zeros(len(points), dtype=torch.int64), 1)
    assert (logits - fixture["point_logits"]).abs().max().item() < FIXTURE_LOGIT_ATOL
    assert torch.equal(logits.argmax(dim=1), fixture["point_labels"])


def test_a_model_trained_without_intensity_runs_without_it():
    """intensity_feature is part of the model's grid, so the runtime follows the model file."""
    model_cfg = config_for_arch(TINY, DELAYED).with_overrides(grid={"intensity_feature": False})
    adopted = with_model_geometry(DELAYED, model_cfg)
    assert DELAYED.grid.intensity_feature and not adopted.grid.intensity_feature


class _ForwardOnly(torch.nn.Module):
    """A model file as versions before the encode / decode split wrote them: forward only."""

    def __init__(self, net: torch.nn.Module) -> None:
        super().__init__()
        self.net = net

    def forward(self, feat: torch.Tensor, motion: torch.Tensor, index: torch.Tensor,
                batch: torch.Tensor, batch_size: int) -> torch.Tensor:
        return self.net(feat, motion, index, batch, batch_size)


def test_rescript_keeps_weights_config_and_provenance(exported, tmp_path):
    _, path = exported
    out = rescript_model(path, tmp_path / "again.pt")
    old, new = load_model(path), load_model(out)
    assert (new.arch, new.cfg) == (old.arch, old.cfg)
    assert new.provenance == {**PROVENANCE, "rescripted_by": new.provenance["rescripted_by"]}
    old_state, new_state = old.module.state_dict(), new.module.state_dict()
    assert old_state.keys() == new_state.keys()
    assert all(torch.equal(old_state[k], new_state[k]) for k in old_state)
    inputs = random_inputs(TINY, 600)
    with torch.no_grad():
        assert torch.equal(new.module(*inputs), old.module(*inputs))


def test_a_file_without_the_split_runs_its_whole_forward(exported, tmp_path):
    """The predictor stages the PointNet when the file has encode_points, else it runs the
    forward at the end; the labels are the same."""
    net, path = exported
    cfg = config_for_arch(TINY, DELAYED).with_overrides(model={"precision": "float32"})
    old_path = export_model(_ForwardOnly(fold_batchnorm(net)), TINY, cfg, tmp_path / "old.pt",
                            PROVENANCE, fold_bn=False)
    rng = np.random.default_rng(1)
    xyz = np.column_stack([rng.uniform(-30, 30, (2000, 2)), rng.uniform(-3, 1, 2000)])
    _, proj = PolarGrid(cfg.grid).project_in_grid(xyz.astype(np.float32))
    channels = (rng.random((len(proj.index), 3)) > 0.7).astype(np.float32)
    staged, whole = NetworkPredictor(cfg, path), NetworkPredictor(cfg, old_path)
    assert staged.encode(proj) is not None and whole.encode(proj) is None
    for a, b in zip(staged.predict(proj, channels), whole.predict(proj, channels), strict=True):
        np.testing.assert_array_equal(a, b)


def test_bfloat16_needs_the_staged_network(exported, tmp_path, monkeypatch):
    """A file's whole forward fails under autocast: auto runs it in float32, an explicit
    bfloat16 is refused with the way out; a staged file runs in bfloat16 under auto."""
    net, path = exported
    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: True)
    cfg = config_for_arch(TINY, DELAYED)
    old_path = export_model(_ForwardOnly(fold_batchnorm(net)), TINY, cfg, tmp_path / "old.pt",
                            PROVENANCE, fold_bn=False)
    assert NetworkPredictor(cfg, path).cfg.model.precision == "bfloat16"
    assert NetworkPredictor(cfg, old_path).cfg.model.precision == "float32"
    with pytest.raises(ModelConfigError, match="upgrade-model"):
        NetworkPredictor(cfg.with_overrides(model={"precision": "bfloat16"}), old_path)


def test_set_threshold_changes_only_the_cut_and_the_config_can_override_it(exported, tmp_path):
    """The file's threshold is the default cut on the moving probability; model.threshold
    overrides it; the network, config and probabilities stay the same."""
    _, path = exported
    assert load_model(path).threshold == 0.5
    out = set_threshold(path, tmp_path / "cut.pt", 0.3, note="unit test")
    old, new = load_model(path), load_model(out)
    assert new.threshold == 0.3 and (new.arch, new.cfg) == (old.arch, old.cfg)
    assert new.provenance == {**PROVENANCE, "threshold_note": "unit test"}
    assert load_model(rescript_model(out, tmp_path / "again.pt")).threshold == 0.3
    cfg = config_for_arch(TINY, DELAYED)
    rng = np.random.default_rng(2)
    xyz = np.column_stack([rng.uniform(-30, 30, (3000, 2)), rng.uniform(-3, 1, 3000)])
    _, proj = PolarGrid(cfg.grid).project_in_grid(xyz.astype(np.float32))
    channels = (rng.random((len(proj.index), 3)) > 0.7).astype(np.float32)
    label_05, prob = NetworkPredictor(cfg, path).predict(proj, channels)
    label_03, prob_03 = NetworkPredictor(cfg, out).predict(proj, channels)
    np.testing.assert_array_equal(prob_03, prob)
    np.testing.assert_array_equal(label_05, prob > 0.5)
    np.testing.assert_array_equal(label_03, prob > 0.3)
    assert (label_03 != label_05).any(), "the test scan has no probability in (0.3, 0.5]"
    override = cfg.with_overrides(model={"threshold": 0.5})
    np.testing.assert_array_equal(NetworkPredictor(override, out).predict(proj, channels)[0],
                                  label_05)


@pytest.mark.parametrize("bad", [0.0, 1.0, -0.2, 1.5])
def test_a_threshold_outside_0_1_is_refused(exported, tmp_path, bad):
    _, path = exported
    with pytest.raises(ModelConfigError, match="strictly between 0 and 1"):
        set_threshold(path, tmp_path / "bad.pt", bad, note="")
    with pytest.raises(ConfigError, match="model.threshold"):
        MotionBEVConfig().with_overrides(model={"threshold": bad})
