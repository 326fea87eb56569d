"""The motion-evidence gate: moving clusters without motion residual are turned static."""

from __future__ import annotations

import numpy as np
import pytest

from motionbev_core.config import GateConfig, GridConfig, load_preset
from motionbev_core.evidence import EvidenceGate
from motionbev_core.scan import Scan
from motionbev_core.segmenter import Segmenter

GRID = GridConfig(rho_bins=20, phi_bins=30, z_bins=4)


def cells(rows: list[int], cols: list[int]) -> np.ndarray:
    """Cell keys of every (row, col) pair, one point each."""
    return np.array([r * GRID.phi_bins + c for r in rows for c in cols], dtype=np.int64)


def gate(keys: np.ndarray, evidence: np.ndarray, **cfg) -> tuple[np.ndarray, np.ndarray, int]:
    label = np.ones(len(keys), dtype=np.uint8)
    prob = np.full(len(keys), 0.9, dtype=np.float32)
    out = EvidenceGate(GateConfig(**cfg), GRID).apply(keys, label, prob,
                                                      evidence.astype(np.float32)[:, None])
    return out.label, out.prob, out.rejected


def test_a_moving_cluster_without_residual_becomes_static_with_prob_capped():
    keys = cells([5, 6, 7], [10, 11, 12])
    label, prob, rejected = gate(keys, np.zeros(len(keys), bool))
    assert not label.any() and (prob <= 0.5).all() and rejected == 1


def test_a_long_cluster_with_residual_at_its_ends_keeps_its_whole_body():
    keys = cells([5], list(range(2, 14)))           # 12 columns: a bus along the azimuth
    evidence = np.isin(np.arange(len(keys)), [0, 11])
    label, prob, rejected = gate(keys, evidence, min_share=0.3, dilate=1)
    assert label.all() and (prob == pytest.approx(0.9)) and rejected == 0   # 4 of 12 near
    label, _, rejected = gate(keys, evidence, min_share=0.4, dilate=1)
    assert not label.any() and rejected == 1


def test_clusters_are_judged_separately():
    keys = np.concatenate([cells([2], [3, 4]), cells([15], [20, 21])])
    evidence = np.array([True, False, False, False])
    label, _, rejected = gate(keys, evidence)
    np.testing.assert_array_equal(label, [1, 1, 0, 0])
    assert rejected == 1


def test_a_cluster_across_the_azimuth_seam_is_one_cluster():
    keys = cells([8], [0, 1, 28, 29])
    evidence = np.array([False, False, False, True])        # residual on one side of the seam
    label, _, _ = gate(keys, evidence, min_share=0.5)
    assert label.all()
    flat = GridConfig(rho_bins=20, phi_bins=30, z_bins=4, circular=False)
    out = EvidenceGate(GateConfig(min_share=0.5), flat).apply(
        keys, np.ones(4, np.uint8), np.full(4, 0.9, np.float32),
        evidence.astype(np.float32)[:, None])
    np.testing.assert_array_equal(out.label, [0, 0, 1, 1])  # no wrap: two clusters


def test_disabled_gate_and_unknown_points_are_left_alone():
    keys = cells([5], [5, 6, 7])
    label, _, rejected = gate(keys, np.zeros(3, bool), enabled=False)
    assert label.all() and rejected == 0
    out = EvidenceGate(GateConfig(), GRID).apply(
        keys, np.array([255, 0, 255], np.uint8), np.array([np.nan, 0.1, np.nan], np.float32),
        np.zeros((3, 1), np.float32))
    np.testing.assert_array_equal(out.label, [255, 0, 255])


class _AllMoving:
    """A predictor that labels every point moving (a shape-only guess)."""

    def __init__(self, cfg) -> None:
        self.cfg, self.name, self.device = cfg, "all-moving", "cpu"

    def predict(self, proj, channels):
        return np.ones(len(channels), np.uint8), np.full(len(channels), 0.8, np.float32)


def test_segmenter_gates_shape_only_guesses_and_counts_them():
    cfg = load_preset("hdl64").with_overrides(motion={"mode": "no_delay"},
                                              grid={"mask_out_of_grid": True})
    rng = np.random.default_rng(0)
    xyz = np.column_stack([rng.uniform(5, 20, 500), rng.uniform(-5, 5, 500),
                           rng.uniform(-1.5, 0.5, 500)]).astype(np.float32)
    pose = np.eye(4)
    seg = Segmenter(cfg, predictor=_AllMoving(cfg))
    results = [r for k in range(3)
               for r in seg.push(Scan(xyz=xyz, stamp_ns=k * 100_000_000, pose=pose))]
    assert results and all(not (r.label == 1).any() for r in results)  # a static world
    assert seg.gate_rejected == sum(len(xyz) for _ in results)
    off = cfg.with_overrides(gate={"enabled": False})
    ungated = Segmenter(off, predictor=_AllMoving(off))
    assert (ungated.push(Scan(xyz=xyz, stamp_ns=0, pose=pose))[0].label == 1).all()


def test_min_channels_asks_for_residual_in_several_channels():
    keys = cells([5], [5, 6])
    label = np.ones(2, np.uint8)
    prob = np.full(2, 0.9, np.float32)
    one = np.array([[1, 0, 0], [0, 0, 0]], np.float32)      # one point, one channel
    two = np.array([[1, 1, 0], [0, 0, 0]], np.float32)
    g = EvidenceGate(GateConfig(min_channels=2, dilate=0), GRID)
    assert not g.apply(keys, label, prob, one).label.any()
    assert g.apply(keys, label, prob, two).label.all()
    d0 = np.array([[1], [0]], np.float32)                   # no_delay: capped at 1 channel
    assert g.apply(keys, label, prob, d0).label.all()


def test_min_channels_is_capped_by_the_channels_computed_so_far():
    """The first delayed scans after a start get one or a few channels: one suffices there."""
    keys = cells([5], [5, 6])
    one = np.array([[0, 0, 1], [0, 0, 0]], np.float32)
    g = EvidenceGate(GateConfig(min_channels=2, dilate=0), GRID)
    label, prob = np.ones(2, np.uint8), np.full(2, 0.9, np.float32)
    assert not g.apply(keys, label, prob, one, filled=3).label.any()
    assert g.apply(keys, label, prob, one, filled=1).label.all()
