"""The ``motionbev`` command line (typer + rich). Heavy imports happen inside commands."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Literal

import typer

from motionbev_core import allocator
from motionbev_core.cli import bags as cli_bags
from motionbev_core.cli import realcheck as cli_realcheck
from motionbev_core.cli import render as cli_render
from motionbev_core.cli import signals
from motionbev_core.cli.common import (
    ArchName,
    ConfigOpt,
    Mode,
    ModelOpt,
    Preset,
    SensorName,
    console,
    one_line_errors,
    progress,
    rows_table,
    runtime_config,
    shown_warnings,
    stage_table,
    warn,
)
from motionbev_core.cli.plugins import register_plugins
from motionbev_core.config import FeatureGrid

if TYPE_CHECKING:
    from motionbev_core.segmenter import Segmenter

PredForce = Annotated[bool, typer.Option("--force", help="replace the sequence's existing "
                                         "predictions in OUT")]

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  help="Online LiDAR moving-object segmentation (MotionBEV).")
cli_bags.register(app)
cli_render.register(app)
cli_realcheck.register(app)


@app.command()
def features(seq_dir: Path, preset: Preset = None, mode: Mode = None,
             grid: Annotated[FeatureGrid | None, typer.Option(
                 help="height images of the motion features (default: the config's, else "
                      "reference)")] = None,
             frame: Annotated[int, typer.Option(help="frame to draw (default: the middle)")] = -1,
             png: Annotated[Path, typer.Option(help="where to write the picture")] =
             Path("motion_bev.png"),
             config: ConfigOpt = None) -> None:
    """Compute motion features of a SemanticKITTI sequence; time them and draw one frame."""
    with one_line_errors():
        from motionbev_core.io.semantickitti import KittiSequence
        from motionbev_core.motion import MotionWindow
        from motionbev_core.render import render_values

        cfg = runtime_config(preset, mode, config, feature_grid=grid)
        seq = KittiSequence(seq_dir)
        target = frame if frame >= 0 else len(seq) // 2
        window = MotionWindow(cfg.motion, cfg.grid)
        push_ms: list[float] = []
        stats = {"frames": 0, "points": 0, "nonzero": 0}
        picture: Path | None = None

        def consume(outputs: list) -> None:
            nonlocal picture
            for out in outputs:
                index, xyz = out.token
                stats["frames"] += 1
                stats["points"] += len(out.channels)
                stats["nonzero"] += int((out.channels != 0).any(axis=1).sum())
                if index == target:
                    picture = render_values(xyz, out.channels.max(axis=1), png,
                                            title=f"{seq.name} frame {index}: max motion")

        with progress("features") as on_progress:
            for fr in seq:
                scan = fr.to_scan()
                xyz = scan.xyz[scan.finite]
                t0 = time.perf_counter()
                outputs = window.push(xyz, fr.pose, token=(fr.index, xyz))
                push_ms.append((time.perf_counter() - t0) * 1e3)
                consume(outputs)
                on_progress(fr.index + 1, len(seq))
            consume(window.flush())
    console.print(stage_table(f"motion features ({cfg.motion.mode}, {cfg.motion.feature_grid} "
                              "grid)", {"push": push_ms}))
    share = stats["nonzero"] / max(stats["points"], 1)
    console.print(f"{stats['frames']} frames, {stats['points']} points, "
                  f"{100 * share:.2f}% with non-zero motion; picture: {picture}")


@app.command("eval")
def evaluate(gt: Annotated[list[Path], typer.Option(help="sequence folder with labels/ "
                                                     "(repeat for several)")],
             pred: Annotated[Path, typer.Option(help="predictions folder (or its root)")]) -> None:
    """Moving IoU of predictions against SemanticKITTI labels, by range band."""
    with one_line_errors():
        from motionbev_core.evaluate import evaluate_dirs

        report = evaluate_dirs(gt, pred)
    names = ", ".join(str(g) for g in gt)
    console.print(rows_table(f"{names} vs {pred}: {report.n_frames} frames", report.to_rows()))


Poses = Annotated[Literal["gt", "kiss-icp"], typer.Option(
    help="gt: the sequence's poses.txt; kiss-icp: KISS-ICP on the scans (the pose source of the "
         "node's pose_source kiss_icp and of motionbev bag --kiss-icp)")]


def _segment_kitti(seq_dir: Path, out: Path, build: Callable[[], Segmenter], title: str,
                   force: bool, poses: str = "gt") -> None:
    """Shared body of ``kitti`` and ``baseline``: segment, write predictions, print IoU."""
    from motionbev_core.evaluate import MosConfusion
    from motionbev_core.io.semantickitti import KittiSequence, prediction_folder
    from motionbev_core.tools.run import kitti_pose_source, segment_sequence

    with one_line_errors(), shown_warnings():
        seq = KittiSequence(seq_dir)
        with prediction_folder(out, seq.name, overwrite=force) as pred_root:
            seg = build()
            source = kitti_pose_source(poses, seg.cfg.model.num_threads)
            confusion = MosConfusion() if seq.has_labels else None
            with progress(f"segmenting {seq.name}") as on_progress:
                stage_ms = segment_sequence(seq, seg, pred_root, confusion, on_progress, source)
    console.print(stage_table(f"{seg.model_name} ({seg.cfg.motion.mode}, poses {source.name}) "
                              f"ms per frame{title}", stage_ms))
    console.print(f"predictions: {out}/sequences/{seq.name}/predictions")
    if seg.bad_intensity:
        warn(f"{seg.bad_intensity} points had a NaN or Inf intensity (fed to the network as 0)")
    if seg.gate_rejected:
        console.print(f"motion-evidence gate: {seg.gate_rejected} points predicted moving "
                      "without motion evidence were labelled static")
    if seg.resets:
        warn(f"the motion window restarted {seg.resets} times (a stamp went back or jumped by "
             f"more than {seg.cfg.motion.max_gap_s} s)")
    if confusion is not None:
        console.print(rows_table(f"{seq.name}: moving IoU", confusion.result().to_rows()))


@app.command()
def kitti(seq_dir: Path,
          out: Annotated[Path, typer.Option(help="predictions root (benchmark layout)")],
          model: ModelOpt = None, mode: Mode = None, preset: Preset = None,
          config: ConfigOpt = None, force: PredForce = False, poses: Poses = "gt") -> None:
    """Segment a SemanticKITTI sequence; write .label predictions; print IoU if labels exist."""
    from motionbev_core.segmenter import Segmenter

    _segment_kitti(seq_dir, out, lambda: Segmenter(runtime_config(preset, mode, config, model)),
                   "", force, poses)


@app.command()
def baseline(seq_dir: Path,
             out: Annotated[Path, typer.Option(help="predictions root (benchmark layout)")],
             mode: Mode = None, preset: Preset = None, config: ConfigOpt = None,
             force: PredForce = False, poses: Poses = "gt") -> None:
    """The geometric baseline (motion thresholds + connected components, no network)."""
    from motionbev_core.baseline import baseline_segmenter

    _segment_kitti(seq_dir, out, lambda: baseline_segmenter(runtime_config(
        preset, mode, config).with_overrides(grid={"mask_out_of_grid": True})), " (no network)",
        force, poses)


@app.command()
def train(config: Annotated[Path, typer.Argument(help="training config YAML")],
          resume: Annotated[bool, typer.Option(help="continue from the last checkpoint")] =
          False,
          show_progress: Annotated[bool, typer.Option("--progress/--no-progress")] = True
          ) -> None:
    """Train a model (CPU, or GPUs with torchrun --nproc_per_node K); exports the best one.
    Ctrl-C or SIGTERM stops it after the current step, with validation, checkpoint and export
    (--resume goes on from there); a second one stops at once."""
    with one_line_errors():
        from motionbev_core.training import train as run_train

        summary = run_train(config, resume=resume, progress=show_progress, stop=signals.StopRequest(
            "this training step (validation, checkpoint and export follow)"))
    console.print(f"best val moving IoU {summary.best_val_iou} at epoch {summary.best_epoch}; "
                  f"model: {summary.model_path}")


@app.command()
def export(out_model: Path,
           arch: Annotated[ArchName, typer.Option(help="network architecture (the bundled "
                                                  "models' by default)")] = "motionbev-rt",
           weights: Annotated[Path | None, typer.Option(
               help="training checkpoint (best.pt / last.pt); omitted: untrained weights")] =
           None,
           mode: Mode = None, preset: Preset = None, config: ConfigOpt = None) -> None:
    """Write a TorchScript model file with its config embedded."""
    with one_line_errors():
        from motionbev_core.io.paths import check_writable
        from motionbev_core.model.arch import get_preset
        from motionbev_core.model.modelfile import config_for_arch, export_model, load_model
        from motionbev_core.model.network import MotionBEVNet
        from motionbev_core.training.checkpoint import read_weights

        check_writable(out_model.parent)
        arch_cfg = get_preset(arch)
        cfg = config_for_arch(arch_cfg, runtime_config(preset, mode, config))
        net = MotionBEVNet(arch_cfg)
        provenance = {"source": "untrained (random initialisation)"}
        if weights is not None:
            net.load_state_dict(read_weights(weights))
            provenance = {"source": f"training checkpoint {weights.name}"}
        path = export_model(net.eval(), arch_cfg, cfg, out_model, provenance)
        loaded = load_model(path, runtime=cfg)
    console.print(f"wrote {path}: {loaded.arch.name} ({cfg.motion.mode}), grid "
                  f"{loaded.arch.grid_size}")


@app.command("upgrade-model")
def upgrade_model(model: Path, out_model: Path) -> None:
    """Re-script a model file with this version's network code (same weights, config and
    provenance), so that the node can run its PointNet while the motion window fills."""
    with one_line_errors():
        from motionbev_core.io.paths import check_writable
        from motionbev_core.model.modelfile import load_model, rescript_model

        check_writable(out_model.parent)
        path = rescript_model(model, out_model)
        loaded = load_model(path)
    console.print(f"wrote {path}: {loaded.arch.name} ({loaded.cfg.motion.mode}), same weights "
                  f"as {model}")


@app.command("set-threshold")
def set_threshold(model: Path, threshold: float, out_model: Path,
                  note: Annotated[str, typer.Option(help="how the value was chosen (kept in "
                                                         "the provenance)")] = "") -> None:
    """Write a model file with its moving-probability threshold set (the default of
    model.threshold; 0.5 = argmax); the network and config stay as they are."""
    with one_line_errors():
        from motionbev_core.io.paths import check_writable
        from motionbev_core.model.modelfile import load_model
        from motionbev_core.model.modelfile import set_threshold as write_threshold

        check_writable(out_model.parent)
        path = write_threshold(model, out_model, threshold, note)
        loaded = load_model(path)
    console.print(f"wrote {path}: {loaded.arch.name} ({loaded.cfg.motion.mode}), threshold "
                  f"{loaded.threshold}")


@app.command("average-models")
def average_models(models: list[Path],
                   out: Annotated[Path, typer.Option(help="the averaged model file")],
                   weight: Annotated[list[float] | None, typer.Option(
                       help="one per model, in order (normalised to sum 1; default: equal)")
                   ] = None) -> None:
    """Write the weighted mean of the parameters of two or more model files of one
    architecture and configuration (a "model soup", e.g. a file and its fine-tune)."""
    with one_line_errors():
        from motionbev_core.io.paths import check_writable
        from motionbev_core.model.average import average_models as write_average
        from motionbev_core.model.modelfile import load_model

        check_writable(out.parent)
        path = write_average(models, out, weight)
        loaded = load_model(path)
    shares = ", ".join(f"{a['file']} x{a['weight']:.3g}" for a in loaded.provenance["averaged"])
    console.print(f"wrote {path}: {loaded.arch.name} ({loaded.cfg.motion.mode}), {shares}")


@app.command("import-checkpoint")
def import_checkpoint(authors_pt: Path, out_model: Path, preset: Preset = None,
                      config: ConfigOpt = None) -> None:
    """Import the authors' published state_dict (e.g. MotionBEV-kitti-val-76.54.pt)."""
    with one_line_errors():
        from motionbev_core.model.modelfile import import_checkpoint_to_model, load_model

        cfg = runtime_config(preset, "delayed", config)
        path = import_checkpoint_to_model(authors_pt, out_model, cfg)
        loaded = load_model(path)
    console.print(f"wrote {path}: {loaded.arch.name}, {loaded.arch.motion_channels} motion "
                  f"channels, grid {loaded.arch.grid_size}")


@app.command()
def simulate(out: Path,
             sequences: Annotated[int, typer.Option(help="how many sequences")] = 3,
             frames: Annotated[int, typer.Option(help="frames per sequence")] = 200,
             sensor: Annotated[SensorName, typer.Option(help="simulated sensor")] = "hdl64",
             seed: Annotated[int, typer.Option(help="base seed (sequence i: SeedSequence([seed, "
                                                    "i]))")] = 0) -> None:
    """Write simulated SemanticKITTI-format sequences (labels include moving agents)."""
    with one_line_errors():
        from motionbev_core.sim.sequence import simulate as run_simulation

        done = 0
        with progress(f"simulating {sensor}") as on_progress:
            def tick(n: int) -> None:
                nonlocal done
                done += n
                on_progress(done, sequences * frames)

            paths = run_simulation(out, sequences, frames, sensor, seed, progress=tick)
    for path in paths:
        console.print(f"wrote {path}")


@app.command("slam-eval")
def slam_eval(seq_dir: Path, model: ModelOpt = None, mode: Mode = None,
              preset: Preset = None, config: ConfigOpt = None,
              seg_poses: Annotated[Literal["kiss-icp", "gt"], typer.Option(
                  help="poses the segmenter uses: kiss-icp (the raw run's, as the live node "
                       "with pose_source kiss_icp) or gt")] = "kiss-icp",
              plot: Annotated[Path | None, typer.Option(help="PNG of both trajectories and "
                                                         "the ground truth")] = None) -> None:
    """KISS-ICP on the raw scans and on our static clouds of a sequence with GT poses:
    ATE and RPE of both, ending with `ate_raw_m=<float> ate_static_m=<float>`."""
    with one_line_errors():
        from motionbev_core.io.semantickitti import KittiSequence
        from motionbev_core.segmenter import Segmenter
        from motionbev_core.tools.slam_eval import slam_eval as run_slam_eval

        seq = KittiSequence(seq_dir)
        seg = Segmenter(runtime_config(preset, mode, config, model))
        with progress(f"slam-eval {seq.name}") as on_progress:
            result = run_slam_eval(seq, seg, seg_poses, on_progress)
        errors = result.errors()
    rows: list[list[object]] = [["input", "frames", "ATE m", "RPE m/frame", "RPE deg/frame"]]
    for name, err in errors.items():
        rows.append([name, len(result.gt), f"{err.ate_m:.4f}", f"{err.rpe_m:.4f}",
                     f"{err.rpe_deg:.4f}"])
    console.print(rows_table(f"{seq.name}: KISS-ICP vs GT ({seg.model_name}, "
                             f"{seg.cfg.motion.mode}, segmenter poses {seg_poses}; static run "
                             f"keeps {100 * result.static_share:.1f}% of the points)", rows))
    if plot is not None:
        from motionbev_core.render import render_trajectories

        paths = {"ground truth": result.gt[:, :3, 3], "KISS-ICP raw": result.aligned("raw"),
                 "KISS-ICP static": result.aligned("static")}
        console.print(f"plot: {render_trajectories(paths, plot, f'{seq.name}: trajectories')}")
    print(f"ate_raw_m={errors['raw'].ate_m:.4f} ate_static_m={errors['static'].ate_m:.4f}")


register_plugins(app)


def main() -> None:
    """Entry point of the ``motionbev`` console script. SIGTERM stops a command as Ctrl-C does
    (clean-up runs, nothing partial is left); the exit code is then 128 + the signal."""
    stopped = signals.install()
    allocator.tune()
    try:
        app()
    except BaseException as exc:
        if not stopped.explains(exc):
            raise
        stopped.exit()

