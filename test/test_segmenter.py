"""Segmenter on a synthetic street: ordering, stamps, lengths, unknowns, resets, errors."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from helpers.scenes import street

from motionbev_core.config import MotionBEVConfig
from motionbev_core.errors import ModelConfigError, PoseError
from motionbev_core.outputs import output_masks
from motionbev_core.scan import LABEL_UNKNOWN, Scan
from motionbev_core.segmenter import Segmenter


@pytest.fixture(scope="module")
def frames():
    return street(frames=11)


@pytest.fixture(scope="module", params=["delayed", "no_delay"])
def segmenter(request, tiny_model):
    path = tiny_model(request.param, mask_out_of_grid=True)
    return Segmenter(MotionBEVConfig().with_overrides(motion={"mode": request.param}), path)


def _run(seg: Segmenter, frames) -> tuple[list, list[int]]:
    results, returned_at = [], []
    for k, f in enumerate(frames):
        out = seg.push(f.scan)
        results += out
        returned_at += [k] * len(out)
    results += seg.flush()
    return results, returned_at


def test_one_result_per_frame_in_order(segmenter, frames):
    results, returned_at = _run(segmenter, frames)
    assert [r.scan.stamp_ns for r in results] == [f.scan.stamp_ns for f in frames]
    assert all(r.scan is f.scan for r, f in zip(results, frames, strict=True))
    if segmenter.cfg.motion.mode == "delayed":
        # frame t comes back when frame t+7 arrives; the last 7 at flush
        assert returned_at == list(range(7, len(frames)))
    else:
        assert returned_at == list(range(len(frames)))
    for r in results:
        assert r.label.shape == (len(r.scan),) and r.label.dtype == np.uint8
        assert r.moving_prob.shape == (len(r.scan),) and r.moving_prob.dtype == np.float32
        seen = segmenter.grid.project(r.scan.xyz).in_grid   # the street reaches 70 m
        assert not seen.all()
        assert set(np.unique(r.label[seen])) <= {0, 1}
        assert (r.label[~seen] == LABEL_UNKNOWN).all() and np.isnan(r.moving_prob[~seen]).all()
        assert np.all((r.moving_prob[seen] >= 0) & (r.moving_prob[seen] <= 1))
        assert (r.moving_prob > 0.5).sum() == (r.label == 1).sum()
        assert {"features", "preprocess", "network", "total"} <= set(r.timings_ms)


def test_unknown_points_are_255(segmenter, frames):
    segmenter.reset()
    scan = frames[0].scan
    xyz = scan.xyz.copy()
    xyz[:5] = np.nan
    xyz[5] = [np.inf, 0, 0]
    xyz[6] = [80.0, 0.0, 0.0]  # finite but outside the grid (rho_max 50.15)
    bad = Scan(xyz=xyz, stamp_ns=scan.stamp_ns + 10**9 * 3600, pose=scan.pose)
    results = segmenter.push(bad) + segmenter.flush()
    (res,) = [r for r in results if r.scan is bad]
    assert (res.label[:7] == LABEL_UNKNOWN).all() and np.isnan(res.moving_prob[:7]).all()
    seen = segmenter.grid.project(xyz[7:]).in_grid
    assert ((res.label[7:] != LABEL_UNKNOWN) == seen).all()
    moving, static = output_masks(res.label, res.scan.finite, True)
    assert static[6] and not static[:6].any()
    assert not output_masks(res.label, res.scan.finite, False)[1][6]
    assert not (static & moving).any()


def test_time_jump_and_backwards_stamp_reset_the_window(segmenter, frames):
    segmenter.flush()
    before = segmenter.resets
    for f in frames[:3]:
        segmenter.push(f.scan)
    late = Scan(xyz=frames[3].scan.xyz, stamp_ns=frames[2].scan.stamp_ns - 1,
                pose=frames[3].scan.pose)
    out = segmenter.push(late)
    assert segmenter.resets == before + 1
    if segmenter.cfg.motion.mode == "delayed":
        assert [r.scan for r in out] == [f.scan for f in frames[:3]]
    assert segmenter.window_fill == 1
    segmenter.flush()


def test_values_beyond_float32_become_inf_without_a_warning():
    xyz = np.array([[1.0, 2.0, 3.0], [1e300, 0.0, 0.0], [0.0, -1e39, 0.0]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        scan = Scan(xyz=xyz, stamp_ns=0, intensity=np.array([0.5, 1.0, 1e300]))
    assert scan.finite.tolist() == [True, False, False]
    assert scan.xyz[0].tolist() == [1.0, 2.0, 3.0]
    assert scan.intensity.tolist() == [0.5, 1.0, np.inf]


def test_scan_without_pose_is_rejected(segmenter, frames):
    with pytest.raises(PoseError):
        segmenter.push(Scan(xyz=frames[0].scan.xyz, stamp_ns=1))


def test_a_bad_pose_at_a_time_jump_loses_no_pending_scan(segmenter, frames):
    segmenter.flush()
    for f in frames[:4]:
        segmenter.push(f.scan)
    pending, fill = (4 if segmenter.cfg.motion.mode == "delayed" else 0), segmenter.window_fill
    bad = Scan(xyz=frames[4].scan.xyz, stamp_ns=frames[0].scan.stamp_ns)  # went back
    bad.pose = np.full((4, 4), np.nan)          # set after the Scan's own check
    with pytest.raises(PoseError, match="NaN"):
        segmenter.push(bad)
    assert segmenter.window_fill == fill        # the window as it was: nothing flushed
    results = segmenter.flush()
    assert [r.scan for r in results] == [f.scan for f in frames[:4]][:pending]


def test_empty_and_all_nan_scans_are_labelled(segmenter, frames):
    segmenter.flush()
    pose = frames[0].scan.pose
    empty = Scan(xyz=np.zeros((0, 3), np.float32), stamp_ns=10, pose=pose)
    nan = Scan(xyz=np.full((4, 3), np.nan, np.float32), stamp_ns=20, pose=pose)
    results = segmenter.push(empty) + segmenter.push(nan) + segmenter.flush()
    assert [len(r.label) for r in results] == [0, 4]
    assert (results[1].label == LABEL_UNKNOWN).all()


def test_model_for_other_mode_is_refused(tiny_model):
    path = tiny_model("delayed")
    with pytest.raises(ModelConfigError, match="mode"):
        Segmenter(MotionBEVConfig().with_overrides(motion={"mode": "no_delay"}), path)


def test_grid_resolution_follows_the_model(segmenter):
    arch = segmenter.predictor.model.arch
    assert segmenter.cfg.grid.size == tuple(arch.grid_size)
    assert segmenter.cfg.grid.mask_out_of_grid



def test_one_bad_intensity_changes_no_other_point(tiny_model, frames):
    """A NaN / Inf / huge intensity once turned every in-grid point static with NaN prob."""
    path = tiny_model("no_delay", arch="motionbev-lite", mask_out_of_grid=True)
    # float32: in bfloat16 the changed column's tiny effect on its neighbours can flip a rounding
    seg = Segmenter(MotionBEVConfig().with_overrides(motion={"mode": "no_delay"},
                                                     model={"precision": "float32"}), path)
    scan = frames[0].scan

    def label(bad: float | None):
        intensity = np.full(len(scan), 0.3, dtype=np.float32)
        if bad is not None:
            intensity[10] = bad
        seg.reset()
        (result,) = seg.push(Scan(xyz=scan.xyz, stamp_ns=scan.stamp_ns, intensity=intensity,
                                  pose=scan.pose))
        return result

    clean = label(None)
    others = np.arange(len(scan)) != 10
    for bad in (np.nan, np.inf, -np.inf, 1e30):
        dirty = label(bad)
        np.testing.assert_array_equal(dirty.label[others], clean.label[others])
        np.testing.assert_allclose(dirty.moving_prob[others], clean.moving_prob[others],
                                   rtol=1e-5)
        scored = dirty.label != LABEL_UNKNOWN
        assert scored.sum() > 1000 and np.isfinite(dirty.moving_prob[scored]).all()
    assert seg.bad_intensity == 3


def test_stale_results_are_dropped_before_the_network(segmenter, frames):
    segmenter.reset()
    before, results = segmenter.dropped_stale, []
    for f in frames:
        results += segmenter.push(f.scan, stale_before_ns=f.scan.stamp_ns - 300_000_000)
    if segmenter.cfg.motion.mode == "delayed":  # every label is 0.7 s old: all stale
        assert results == [] and segmenter.dropped_stale == before + len(frames) - 7
    else:
        assert len(results) == len(frames) and segmenter.dropped_stale == before
    assert segmenter.window_spacing_s == pytest.approx(0.1)
    segmenter.flush()
    assert segmenter.window_spacing_s is None


def test_a_full_circle_grid_masks_no_azimuth():
    """float32 atan2 of a point straight behind gives -3.1415927 < -pi: still in the grid."""
    from motionbev_core.grid import PolarGrid

    behind = np.array([[-20.0, -1e-15, -1.7], [70.0, 0.0, 0.0]], dtype=np.float32)
    full = MotionBEVConfig().grid.model_copy(update={"mask_out_of_grid": True})
    assert PolarGrid(full).project(behind).in_grid.tolist() == [True, False]
    narrow = full.model_copy(update={"phi_min": -1.0, "phi_max": 1.0, "circular": False})
    assert PolarGrid(narrow).project(behind).in_grid.tolist() == [False, False]


@pytest.mark.parametrize("mode", ["delayed", "causal"])
def test_warmup_leaves_no_trace_in_the_labels_or_the_counters(tiny_model, frames, mode):
    """The warm-up stream (a whole window of synthetic scans) is dropped: a warmed-up
    Segmenter labels a stream as a fresh one does and counts nothing of its own."""
    cfg = MotionBEVConfig().with_overrides(motion={"mode": mode})
    path = tiny_model(mode, mask_out_of_grid=True)
    fresh, warm = Segmenter(cfg, path), Segmenter(cfg, path)
    warm.warmup()
    assert warm.window_fill == 0 and warm.unlabelled == 0 and warm.window_spacing_s is None
    assert (warm.resets, warm.gate_rejected, warm.dropped_stale) == (0, 0, 0)
    expected, _ = _run(fresh, frames)
    got, _ = _run(warm, frames)
    assert len(got) == len(expected) == len(frames)
    for a, b in zip(got, expected, strict=True):
        np.testing.assert_array_equal(a.label, b.label)
        np.testing.assert_allclose(a.moving_prob, b.moving_prob, rtol=0, atol=1e-6)
    assert (warm.resets, warm.gate_rejected) == (fresh.resets, fresh.gate_rejected)
