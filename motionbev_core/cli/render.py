"""``motionbev render``: one labelled frame of a bag or a SemanticKITTI sequence, from above."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from motionbev_core.cli.common import console, one_line_errors


def register(app: typer.Typer) -> None:
    """Add ``render`` to ``app``."""
    app.command("render")(render)


def render(
    source: Annotated[Path, typer.Argument(metavar="BAG_OR_SEQ", help="a bag with a labeled "
                                           "cloud topic, or a SemanticKITTI sequence folder")],
    out: Annotated[Path, typer.Option(help="PNG to write")] = Path("bev.png"),
    frame: Annotated[int, typer.Option(help="frame index (bag: message on the topic; "
                                       "negative: from the end)")] = 0,
    topic: Annotated[str | None, typer.Option(help="labeled cloud topic (default: the only "
                                              "'.../labeled')")] = None,
    pred: Annotated[Path | None, typer.Option(help="predictions root (sequence input)")]
    = None,
    gt: Annotated[Path | None, typer.Option(help="bag input: the SemanticKITTI sequence it "
                                            "was converted from, for TP/FP/FN colours")]
    = None,
    extent: Annotated[float, typer.Option(help="half width of the view (m)")] = 50.0,
) -> None:
    """Draw one labelled frame from above: static grey / moving red, or TP/FP/FN with GT."""
    with one_line_errors():
        from motionbev_core.errors import ConfigError
        from motionbev_core.io.paths import check_writable
        from motionbev_core.tools.render import bag_frame, is_sequence, render_frame, sequence_frame

        check_writable(out.parent)
        if is_sequence(source):
            if pred is None:
                raise ConfigError(f"{source} is a sequence: pass --pred PRED_ROOT")
            picked = sequence_frame(source, pred, frame)
        else:
            picked = bag_frame(source, frame, topic, gt)
        gt_text = "" if picked.gt_moving is None else (
            f", {int(picked.gt_moving.sum())} moving in ground truth")
        path = render_frame(picked, out, f"{source.name} frame {picked.index}: {picked.moving} "
                                         f"moving{gt_text}", extent)
    console.print(f"wrote {path}: frame {picked.index}, {len(picked.label)} points, "
                  f"{picked.moving} moving{gt_text}", soft_wrap=True, highlight=False)
