"""Fuzz the stream runner and the Segmenter (a tiny model, every mode, several presets) with odd
scans, stamps, frames and poses: every scan is labelled in full or skipped with a counted
reason, and numpy never overflows on the way."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from motionbev_core.config import load_preset
from motionbev_core.errors import PoseUnavailable
from motionbev_core.scan import Scan
from motionbev_core.segmenter import Segmenter
from motionbev_core.stream import EVENTS, RESTART, StreamRunner

VARIANTS = [(m, p) for m in ("delayed", "no_delay", "causal") for p in ("hdl64", "vlp16")]
VALUES = (0.0, -0.0, 1e-45, 3.0, -3.0, 50.0, 50.15, 80.0, 1e6, 1e30, 3e38, np.inf, -np.inf,
          np.nan)
STEPS_NS = (100_000_000,) * 6 + (0, 1, -1, -50_000_000, 5 * 10**9, 10**10, -10**18)
POSES = ("rigid",) * 6 + ("nan", "scaled", "far", "none")


@st.composite
def scans(draw: st.DrawFn) -> dict:
    """One scan's recipe: points (random, one repeated point, special values, or random with
    special values mixed in), its dtype and intensity, the step to its stamp, its frame and
    what its pose will be."""
    n = draw(st.sampled_from((0, 1, 3, 50, 400)))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    kind = draw(st.sampled_from(("random", "random", "same", "special", "mixed")))
    if kind == "same":
        xyz = np.tile(rng.normal(0, 5, 3), (n, 1))
    elif kind == "special":
        xyz = np.array([draw(st.sampled_from(VALUES)) for _ in range(3 * min(n, 4))])
        xyz = xyz.reshape(-1, 3)
    else:
        xyz = rng.normal(0, 15, (n, 3))
        if kind == "mixed" and n:
            hit = rng.integers(0, n, draw(st.integers(1, n)))
            xyz[hit, rng.integers(0, 3, len(hit))] = draw(st.sampled_from(VALUES))
    intensity = draw(st.sampled_from((None, "random", "nan", "huge")))
    values = {None: None, "random": rng.uniform(0, 255, len(xyz)),
              "nan": np.full(len(xyz), np.nan), "huge": np.full(len(xyz), 1e300)}[intensity]
    return {"xyz": xyz.astype(draw(st.sampled_from((np.float32, np.float64)))),
            "intensity": values, "step_ns": draw(st.sampled_from(STEPS_NS)),
            "frame": draw(st.sampled_from(("lidar",) * 5 + ("other", ""))),
            "pose": draw(st.sampled_from(POSES))}


class RecipePoses:
    """The pose each scan's recipe asks for (carried in its header): a drive along x, or a
    NaN, scaled, far (1e300 m) or missing one."""

    name = "recipe"

    def pose(self, scan: Scan) -> np.ndarray:
        pose = np.eye(4)
        pose[0, 3] = scan.stamp_ns * 1e-9
        if scan.header == "none":
            raise PoseUnavailable("the recipe has none")
        if scan.header == "nan":
            pose[1, 3] = np.nan
        elif scan.header == "scaled":
            pose[:3, :3] *= 2.0
        elif scan.header == "far":
            pose[:3, 3] = 1e300
        return pose

    def reset(self) -> None:
        """Nothing kept."""


@pytest.fixture(scope="module")
def model_files(tiny_model: Callable[..., Path]) -> dict[tuple[str, str], Path]:
    return {(mode, preset): tiny_model(mode, preset) for mode, preset in VARIANTS}


@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                 HealthCheck.function_scoped_fixture])
@given(variant=st.sampled_from(VARIANTS), recipes=st.lists(scans(), min_size=1, max_size=12),
       pipelined=st.booleans())
def test_every_scan_is_labelled_in_full_or_skipped_with_a_reason(model_files, variant, recipes,
                                                                  pipelined):
    mode, preset = variant
    seg = Segmenter(load_preset(preset).with_overrides(motion={"mode": mode},
                                                       model={"num_threads": 1}),
                    model_files[variant])
    stamp = 10**18

    def decode(recipe: dict) -> Scan:
        nonlocal stamp
        stamp = max(0, stamp + recipe["step_ns"])
        return Scan(xyz=recipe["xyz"], stamp_ns=stamp, frame_id=recipe["frame"],
                    intensity=recipe["intensity"], header=recipe["pose"])

    runner = StreamRunner(seg, RecipePoses(), decode, lambda event: None)
    results = []
    with np.errstate(over="raise", invalid="raise", divide="raise"):
        for recipe in recipes:
            step = runner.finish(runner.prepare(recipe)) if pipelined else runner.push(recipe)
            results += step.results
        results += runner.flush()
    for result in results:
        n = len(result.scan.xyz)
        assert result.label.shape == result.moving_prob.shape == (n,)
        assert set(np.unique(result.label).tolist()) <= {0, 1, 255}
        invalid = ~np.isfinite(result.scan.xyz).all(axis=1)
        assert (result.label[invalid] == 255).all()
        assert np.isfinite(result.moving_prob[result.label != 255]).all()
    counts = runner.counts
    skipped = sum(counts[kind] for kind in EVENTS if kind != RESTART)
    assert counts["frames_in"] == len(recipes) == counts["frames_out"] + skipped
    assert counts["frames_out"] == len(results)
