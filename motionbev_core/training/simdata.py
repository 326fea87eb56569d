"""Simulated training / validation / test data from a plan (YAML), with a manifest.

Each split has ``sequences`` sequences; sequence i uses seed ``sequence_seed(seed, i)``; scenario
families and sensors are allotted in proportion to the split's weights over all of them, and the
first ``made`` (default: all) are written; ``glazed: false`` makes vehicle windows solid and
``thickets: false`` leaves out the shrub thickets, as the simulator made scenes before it had
them (``sim.builder.WorldOptions``; both default true). Sequences are written
into ``<out>/<split>/sequences/NN`` via a temporary folder, so an interrupted run leaves no
half-written sequence and a rerun skips finished ones. ``<out>/<split>/manifest.json`` lists
every sequence's family, sensor, seed and style.

Run: ``python -m motionbev_core.training.simdata PLAN.yaml OUT [--shard K/N] [--only SPLIT]``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np

from motionbev_core.config import read_yaml_mapping
from motionbev_core.errors import ConfigError
from motionbev_core.sim.builder import WorldOptions
from motionbev_core.sim.scene import SCENARIOS, build_scenario
from motionbev_core.sim.sensors import SENSORS, SWEEP_PERIOD_S
from motionbev_core.sim.sequence import POSE_SOURCES, sequence_seed, write_simulated_sequence

MANIFEST = "manifest.json"  # per split: each sequence's family, sensor, seed and frames
WORLD_SWITCHES = tuple(f.name for f in fields(WorldOptions))  # a split's keys, default true


def _allot(weights: dict[str, float], n: int, rng: np.random.Generator) -> list[str]:
    """``n`` names in proportion to ``weights`` (largest remainders), in a shuffled order."""
    names = list(weights)
    share = np.array([weights[k] for k in names], dtype=np.float64)
    share = n * share / share.sum()
    count = np.floor(share).astype(int)
    count[np.argsort(count - share)[: n - count.sum()]] += 1
    out = [name for name, c in zip(names, count, strict=True) for _ in range(c)]
    return [out[i] for i in rng.permutation(n)]


def plan_split(spec: dict[str, Any]) -> list[dict[str, Any]]:
    """The sequences of one split: name, seed, family, sensor, frames, glazed. Families and
    sensors are allotted in proportion to the split's weights, independently of each other."""
    for key, known in (("families", SCENARIOS), ("sensors", tuple(SENSORS))):
        bad = sorted(set(spec[key]) - set(known))
        if bad:
            raise ConfigError(f"unknown {key} {bad}; known: {', '.join(known)}")
    n, seed = int(spec["sequences"]), int(spec["seed"])
    families = _allot(spec["families"], n, np.random.default_rng([seed, 7]))
    sensors = _allot(spec["sensors"], n, np.random.default_rng([seed, 8]))
    made = int(spec.get("made", n))   # only the first ``made`` of them are written
    switches = {key: spec.get(key, True) for key in WORLD_SWITCHES}
    for key, value in switches.items():
        if not isinstance(value, bool):
            raise ConfigError(f"{key} must be true or false, got {value!r}")
    return [{"name": f"{i:02d}", "seed": sequence_seed(seed, i), "family": families[i],
             "sensor": sensors[i], "frames": int(spec["frames"]), **switches}
            for i in range(min(n, made))]


def write_split(out: Path, split: str, spec: dict[str, Any], pose_source: str,
                shard: tuple[int, int] = (0, 1)) -> None:
    """Write this shard's sequences of ``split`` (skipping finished ones) and the manifest."""
    root = out / split / "sequences"
    root.mkdir(parents=True, exist_ok=True)
    entries = plan_split(spec)
    for i, e in enumerate(entries):
        final = root / e["name"]
        if i % shard[1] != shard[0] or final.is_dir():
            continue
        tmp = root / f".{e['name']}.tmp"
        shutil.rmtree(tmp, ignore_errors=True)
        t0 = time.perf_counter()
        write_simulated_sequence(tmp, "seq", e["frames"], e["sensor"], e["seed"], e["family"],
                                 pose_source=pose_source,
                                 world=WorldOptions(**{k: e[k] for k in WORLD_SWITCHES}))
        (tmp / "seq").rename(final)
        shutil.rmtree(tmp, ignore_errors=True)
        print(f"{split}/{e['name']}: {e['family']} {e['sensor']} {e['frames']} frames "
              f"{time.perf_counter() - t0:.0f} s", flush=True)
    for e in entries:
        e["style"] = build_scenario(e["frames"] * SWEEP_PERIOD_S, e["seed"], e["family"]).style
    (out / split / MANIFEST).write_text(json.dumps(entries, indent=1))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("plan", type=Path)
    parser.add_argument("out", type=Path)
    parser.add_argument("--shard", default="0/1", help="K/N: write every N-th sequence from K")
    parser.add_argument("--only", action="append", help="split(s) to write (default: all)")
    args = parser.parse_args(argv)
    plan = read_yaml_mapping(args.plan, "simulation plan")
    pose_source = str(plan.get("pose_source", "gt"))
    if pose_source not in POSE_SOURCES:
        raise ConfigError(f"pose_source must be one of {POSE_SOURCES}")
    k, n = (int(v) for v in args.shard.split("/"))
    for split, spec in plan["splits"].items():
        if args.only and split not in args.only:
            continue
        write_split(args.out, split, spec, pose_source, (k, n))


if __name__ == "__main__":
    main()
