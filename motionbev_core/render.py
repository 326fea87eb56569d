"""Bird's-eye-view pictures: labels (static grey, moving red), ground-truth agreement, motion."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from motionbev_core.scan import LABEL_MOVING, LABEL_STATIC, finite_rows

COLOURS = {
    "static": (0.62, 0.62, 0.62),
    "moving": (0.86, 0.08, 0.08),
    "unknown": (0.85, 0.85, 0.95),
    "tp": (0.86, 0.08, 0.08),
    "fp": (1.0, 0.6, 0.0),
    "fn": (0.1, 0.35, 1.0),
}


def _figure(extent: float, title: str) -> tuple[plt.Figure, plt.Axes]:
    fig, ax = plt.subplots(figsize=(8, 8), dpi=110)
    ax.set_facecolor("white")
    ax.set_xlim(-extent, extent)
    ax.set_ylim(-extent, extent)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title)
    return fig, ax


def _save(fig: plt.Figure, ax: plt.Axes, out: str | Path) -> Path:
    ax.legend(loc="upper right", markerscale=8, fontsize=8)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, bbox_inches="tight")
    plt.close(fig)
    return out


def render_labels(xyz: np.ndarray, label: np.ndarray, out: str | Path,
                  gt_moving: np.ndarray | None = None, extent: float = 50.0,
                  title: str = "") -> Path:
    """Points coloured by label; with ``gt_moving`` (bool), TP red / FP orange / FN blue."""
    finite = finite_rows(xyz)
    pred = label == LABEL_MOVING
    fig, ax = _figure(extent, title)
    if gt_moving is None:
        groups = {"static": finite & (label == LABEL_STATIC), "unknown":
                  finite & (label != LABEL_STATIC) & ~pred, "moving": finite & pred}
    else:
        gt = gt_moving.astype(bool)
        groups = {"static": finite & ~pred & ~gt, "fn": finite & ~pred & gt,
                  "fp": finite & pred & ~gt, "tp": finite & pred & gt}
    for name, mask in groups.items():
        size = 0.3 if name in ("static", "unknown") else 1.5
        ax.scatter(xyz[mask, 0], xyz[mask, 1], s=size, c=[COLOURS[name]], linewidths=0,
                   label=f"{name} ({int(mask.sum())})")
    return _save(fig, ax, out)


def render_values(xyz: np.ndarray, values: np.ndarray, out: str | Path, extent: float = 50.0,
                  title: str = "", label: str = "motion [m]") -> Path:
    """Points coloured by a per-point value (e.g. the max motion channel); zeros drawn grey."""
    finite = finite_rows(xyz)
    hot = finite & (values > 0)
    fig, ax = _figure(extent, title)
    ax.scatter(xyz[finite & ~hot, 0], xyz[finite & ~hot, 1], s=0.3, c=[COLOURS["static"]],
               linewidths=0, label=f"zero ({int((finite & ~hot).sum())})")
    sc = ax.scatter(xyz[hot, 0], xyz[hot, 1], s=2.0, c=values[hot], cmap="inferno_r",
                    linewidths=0, label=f"non-zero ({int(hot.sum())})")
    fig.colorbar(sc, ax=ax, shrink=0.7, label=label)
    return _save(fig, ax, out)


def render_trajectories(paths: dict[str, np.ndarray], out: str | Path, title: str) -> Path:
    """Top view (x, y) of trajectories [K, 3]; the first is drawn as the reference (black)."""
    fig, ax = plt.subplots(figsize=(8, 6), dpi=110)
    for k, (name, xyz) in enumerate(paths.items()):
        style = {"color": "black", "lw": 2.5} if k == 0 else {"lw": 1.3}
        ax.plot(xyz[:, 0], xyz[:, 1], label=name, **style)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    return _save(fig, ax, out)
