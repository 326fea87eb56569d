"""``motionbev realcheck``: the real recordings through the models and the baseline."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Literal

import typer

from motionbev_core.cli.common import console, one_line_errors, progress, rows_table


def register(app: typer.Typer) -> None:
    """Add ``realcheck`` to ``app``."""
    app.command("realcheck")(realcheck)


def realcheck(
    out: Annotated[Path, typer.Option(help="folder for table.md, table.json and the PNGs")] =
    Path("out/realcheck"),
    data: Annotated[Path | None, typer.Option(help="shared/data folder (default: "
                                              "$MOTIONBEV_DATA or ../shared/data)")] = None,
    recording: Annotated[list[str] | None, typer.Option(help="recording name (repeat; "
                                                        "default: all)")] = None,
    model: Annotated[list[Path] | None, typer.Option(help="model file (repeat; default: the "
                                                     "bundled models)")] = None,
    baseline: Annotated[bool, typer.Option(help="also the geometric baseline, under each "
                                           "model's config")] = True,
    kitti_labels: Annotated[Path | None, typer.Option(help="folder of NNNNNN.label files for "
                                                      "kitti-00 scans (where they exist)")]
    = None,
    poses: Annotated[Literal["kiss-icp", "given"], typer.Option(
        help="kiss-icp (the node's pose source), or the recording's own poses where it has "
             "them (KISS-ICP for the others)")] = "kiss-icp",
) -> None:
    """Run every real recording (KISS-ICP poses) through the models; table + bird's-eye PNGs.

    The recordings are the reality check of issue 13: never train or select models on them.
    """
    with one_line_errors():
        from motionbev_core.io.recordings import RECORDINGS, load_recording
        from motionbev_core.tools import realcheck as rc

        names = recording or list(RECORDINGS)
        if model:
            models = [rc.model_candidate(p) for p in model]
            candidates = models + ([rc.baseline_candidate(m.cfg, f"baseline ({m.cfg.motion.mode})")
                                    for m in models] if baseline else [])
        else:
            candidates = [c for c in rc.default_candidates()
                          if baseline or not c.name.startswith("baseline")]
        rows = []
        with progress("realcheck") as on_progress:
            for i, name in enumerate(names):
                rec = load_recording(name, data)
                given = poses == "given" and rec.has_poses
                trajectory = rc.recording_poses(rec) if given else rc.kiss_icp_poses(rec)
                source = "recording's" if given else "KISS-ICP"
                labels = rc.labels_from_folder(rec, kitti_labels if name == "kitti-00" else None)
                for cand in candidates:
                    row = rc.check(rec, trajectory, cand, labels, out, pose_source=source).row()
                    rows.append({"recording": row.pop("recording"), "poses": source, **row})
                on_progress(i + 1, len(names))
        out.mkdir(parents=True, exist_ok=True)
        (out / "table.json").write_text(json.dumps(rows, indent=1))
        header = [k for k in rows[0] if k != "picture"]
        lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        lines += ["| " + " | ".join(str(r[k]) for k in header) + " |" for r in rows]
        (out / "table.md").write_text("\n".join(lines) + "\n")
    console.print(rows_table(f"reality check ({poses} poses): predicted moving points per frame",
                             [header] + [[r[k] for k in header] for r in rows]))
    console.print(f"wrote {out / 'table.md'}, {out / 'table.json'} and the PNGs in {out}")
