"""Realism: real recordings against simulated scans of the same sensor, statistic by statistic.

    python bench/realism.py                          # the calibration recordings (not KITTI)
    python bench/realism.py --recordings ouster-os1-128 --sim-sequences 3 --out out/realism

For each recording: the simulator (motionbev_core.sim) renders ``--sim-sequences`` sequences of
the recording's length with the closest sensor model; both get KISS-ICP poses and the same
motion window (n_last = n_prev = min(4, scans // 2), the recording's preset geometry). Prints a
table per recording, writes ``<out>/<recording>.png`` (overlaid real/sim histograms) and
``<out>/summary.json``. KITTI 00 is the final check of issue 13: it is left out unless named.
Statistics are defined in motionbev_core/tools/realism.py.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from motionbev_core.config import load_preset  # noqa: E402
from motionbev_core.io.recordings import RECORDINGS, load_recording  # noqa: E402
from motionbev_core.sim.sensors import SENSORS  # noqa: E402
from motionbev_core.tools.realism import (  # noqa: E402
    Stats,
    kiss_icp_poses,
    measure,
    recording_frames,
    simulated_frames,
)

CALIBRATION = ["ouster-os1-128", "velodyne-vlp16", "velodyne-vls128", "ouster-os1-64-mcap"]
# the simulator's closest sensor model for each recording (first one the simulator has)
SIM_SENSOR = {"kitti-00": ["hdl64"], "kitti-single": ["hdl64"], "ouster-os1-128": ["os1-128"],
              "velodyne-vlp16": ["vlp16"], "velodyne-vls128": ["vls128", "hdl64"],
              "ouster-os1-64-mcap": ["os1-64", "os1-128"]}


def sim_sensor(recording: str, override: str | None) -> str:
    if override:
        return override
    return next(s for s in SIM_SENSOR[recording] + ["hdl64"] if s in SENSORS)


def compare(name: str, args: argparse.Namespace) -> tuple[Stats, Stats, str]:
    rec = load_recording(name, args.data)
    real = recording_frames(rec)
    window = max(1, min(4, len(real) // 2))
    cfg = load_preset(rec.sensor).with_overrides(motion={"n_last": window, "n_prev": window})
    sensor = sim_sensor(name, args.sim_sensor)
    sims = [simulated_frames(sensor, len(real), args.seed + i) for i in range(args.sim_sequences)]
    for frames in [real, *sims]:
        if args.poses == "kiss-icp" or frames[0].pose is None:
            kiss_icp_poses(frames)
    return measure(f"{name} (real)", [real], cfg), measure(f"sim {sensor}", sims, cfg), sensor


def print_table(name: str, sensor: str, real: Stats, sim: Stats) -> None:
    a, b = real.summary(), sim.summary()
    print(f"\n{name}  vs  simulated {sensor}")
    print(f"{'statistic':28s} {'real':>12s} {'sim':>12s}")
    for key in a:
        print(f"{key:28s} {a[key]:12.3f} {b[key]:12.3f}")


def _hist(ax, values: list[np.ndarray], bins, labels: list[str], log: bool = False) -> None:
    for v, label in zip(values, labels, strict=True):
        if len(v):
            ax.hist(v, bins=bins, density=True, histtype="step", linewidth=1.4, label=label)
    if log:
        ax.set_yscale("log")
    ax.legend(fontsize=7)


def plot(name: str, sensor: str, real: Stats, sim: Stats, out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = ["real", f"sim {sensor}"]
    both = (real, sim)
    fig, axes = plt.subplots(2, 3, figsize=(15, 8), dpi=100)
    rmax = max(float(np.percentile(s.cat("range"), 99.5)) for s in both)
    _hist(axes[0, 0], [s.cat("range") for s in both], np.linspace(0, rmax, 80), labels, log=True)
    axes[0, 0].set_title("range [m]")
    _hist(axes[0, 1], [np.clip(s.cat("intensity"), 0, 1.5) for s in both],
          np.linspace(0, 1.5, 76), labels)
    axes[0, 1].set_title("intensity / full scale")
    _hist(axes[0, 2], [s.cat("cell_points") for s in both], np.logspace(0, 3, 40), labels,
          log=True)
    axes[0, 2].set_xscale("log")
    axes[0, 2].set_title("points per occupied BEV cell")
    ax = axes[1, 0]
    for s, label in zip(both, labels, strict=True):
        elev, pts = s.cat("ring_elevation"), s.cat("ring_points")
        order = np.argsort(elev)
        ax.plot(elev[order], pts[order], ".", markersize=3, label=label)
    ax.set_title("returns per ring and scan vs ring elevation [deg]")
    ax.legend(fontsize=7)
    _hist(axes[1, 1], [np.clip(s.cat("roughness") * 100, 0, 30) for s in both],
          np.linspace(0, 30, 61), labels)
    axes[1, 1].set_title("ground height spread per 1 m cell [cm]")
    hot = [s.cat("motion_static") for s in both]
    _hist(axes[1, 2], [h[h > 0] for h in hot], np.linspace(0, 4, 81),
          [f"{lab}: {100 * (h > 0).mean():.2f} % of static pts, "
           f"{np.mean(s.residual_cell_share) * 100:.2f} % of cells"
           for lab, h, s in zip(labels, hot, both, strict=True)])
    axes[1, 2].set_title("non-zero motion channel on static points [m]")
    fig.suptitle(f"{name} vs simulated {sensor} (density; KISS-ICP poses)")
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{name}.png"
    fig.savefig(path)
    plt.close(fig)
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--recordings", nargs="+", default=CALIBRATION, choices=list(RECORDINGS))
    parser.add_argument("--data", type=Path, default=None, help="shared/data folder")
    parser.add_argument("--sim-sensor", default=None, help="simulator sensor for every recording")
    parser.add_argument("--sim-sequences", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--poses", choices=["kiss-icp", "given"], default="kiss-icp",
                        help="given: the recording's / simulator's own poses where they exist")
    parser.add_argument("--out", type=Path, default=Path("out/realism"))
    args = parser.parse_args()
    summary = {}
    for name in args.recordings:
        real, sim, sensor = compare(name, args)
        print_table(name, sensor, real, sim)
        png = plot(name, sensor, real, sim, args.out)
        print(f"wrote {png}")
        summary[name] = {"sim_sensor": sensor, "real": real.summary(), "sim": sim.summary()}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "summary.json").write_text(json.dumps(summary, indent=1))
    print(f"wrote {args.out / 'summary.json'}")


if __name__ == "__main__":
    main()
