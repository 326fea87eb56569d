"""Simulated training / validation / test data from a plan (YAML), with a manifest.

Each split draws ``sequences`` sequences; sequence i uses seed ``sequence_seed(seed, i)``, from
which its scenario family and sensor are drawn with the split's weights. Sequences are written
into ``<out>/<split>/sequences/NN`` via a temporary folder, so an interrupted run leaves no
half-written sequence and a rerun skips finished ones. ``<out>/<split>/manifest.json`` lists
every sequence's family, sensor, seed and style.

Run: ``python -m motionbev_core.training.simdata PLAN.yaml OUT [--shard K/N] [--only SPLIT]``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from motionbev_core.config import read_yaml_mapping
from motionbev_core.errors import ConfigError
from motionbev_core.sim.scene import SCENARIOS, build_scenario
from motionbev_core.sim.sensors import SENSORS, SWEEP_PERIOD_S
from motionbev_core.sim.sequence import POSE_SOURCES, sequence_seed, write_simulated_sequence


def _pick(weights: dict[str, float], rng: np.random.Generator) -> str:
    names = list(weights)
    p = np.array([weights[n] for n in names], dtype=np.float64)
    return str(rng.choice(names, p=p / p.sum()))


def plan_split(spec: dict[str, Any]) -> list[dict[str, Any]]:
    """The sequences of one split: name, seed, family, sensor, frames."""
    for key, known in (("families", SCENARIOS), ("sensors", tuple(SENSORS))):
        bad = sorted(set(spec[key]) - set(known))
        if bad:
            raise ConfigError(f"unknown {key} {bad}; known: {', '.join(known)}")
    out = []
    for i in range(int(spec["sequences"])):
        seed = sequence_seed(int(spec["seed"]), i)
        rng = np.random.default_rng([seed, 7])
        out.append({"name": f"{i:02d}", "seed": seed, "family": _pick(spec["families"], rng),
                    "sensor": _pick(spec["sensors"], rng), "frames": int(spec["frames"])})
    return out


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
                                 pose_source=pose_source)
        (tmp / "seq").rename(final)
        shutil.rmtree(tmp, ignore_errors=True)
        print(f"{split}/{e['name']}: {e['family']} {e['sensor']} {e['frames']} frames "
              f"{time.perf_counter() - t0:.0f} s", flush=True)
    for e in entries:
        e["style"] = build_scenario(e["frames"] * SWEEP_PERIOD_S, e["seed"], e["family"]).style
    (out / split / "manifest.json").write_text(json.dumps(entries, indent=1))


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
    sys.exit(main())
