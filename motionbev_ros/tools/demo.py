"""``motionbev demo``: the live pipeline end to end through real ROS 2, on loopback DDS only.

1. simulate a short labelled drive with moving cars and people (the project's simulator);
2. convert it to a rosbag2 with ``/points`` and ``/odom`` (``kitti_to_bag``);
3. start ``motionbev_node`` as a subprocess (reliable input, a queue deep enough that no scan
   is dropped) — it loads its model while steps 1-2 run;
4. record the node's ``/motionbev/labeled|moving|static`` with :class:`BagRecorder`;
5. play the bag with :class:`BagPlayer` once the node subscribes;
6. wait for every scan's outputs (delayed mode: the node's flush labels the last 7, which no
   later scan completes, ``flush_after_s`` after the last cloud), then stop the node (SIGINT)
   and close the recording;
7. score the returned frames against the simulator's labels and draw one of them.

Every ROS participant (this process and the node) uses :func:`ros_env.loopback_env`. Latency is
measured from publishing the scan that completes a frame (in delayed mode the scan 7 frames
later; the flushed ones are left out) to receiving its labeled cloud; it includes moving ~3 MB
clouds through DDS both ways.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import numpy as np

from motionbev_core.config import load_preset
from motionbev_core.errors import ModelConfigError, MotionBEVError
from motionbev_core.evaluate import MosConfusion
from motionbev_core.io.bag_messages import POINTCLOUD2
from motionbev_core.io.bag_reader import BagReader
from motionbev_core.io.semantickitti import MOS_MOVING, KittiSequence, mos_classes
from motionbev_core.scan import LABEL_MOVING
from motionbev_core.sim.sequence import write_simulated_sequence
from motionbev_core.tools.convert import (
    KITTI_CLOUD_TOPIC,
    KITTI_EPOCH_NS,
    KITTI_ODOM_TOPIC,
    kitti_to_bag,
)
from motionbev_core.tools.render import LabeledFrame, gt_frame_index, labeled_frames, render_frame
from motionbev_ros.ros_env import loopback_env

NODE_NAME = "motionbev"
OUTPUTS = {name: f"/{NODE_NAME}/{name}" for name in ("labeled", "moving", "static")}
DEMO_SEED = 1           # a "cruise" street with cars and pedestrians moving throughout
DEMO_SCENARIO = "cruise"
QUEUE_DEPTH = 100       # the node's queue: deeper than any backlog of the demo
STOP_TIMEOUT_S = 20.0
_POLL_S = 0.1

Say = Callable[[str], None]


class DemoError(MotionBEVError):
    """The demo could not complete; the message says which step failed and why."""


@dataclass(frozen=True)
class DemoOptions:
    out: Path = Path("out/demo")
    frames: int = 30
    sensor: str = "hdl64"
    model: Path | None = None        # None: the bundled model of ``mode``
    mode: str = "delayed"
    rate: float = 0.5
    seed: int = DEMO_SEED
    scenario: str = DEMO_SCENARIO
    startup_timeout_s: float = 180.0  # for the node to load its model and subscribe
    quiet_timeout_s: float = 60.0     # give up when no output arrives for this long


@dataclass
class DemoSummary:
    """What the demo did and measured."""

    out: Path
    sequence: Path
    input_bag: Path
    output_bag: Path
    picture: Path
    node_log: Path
    model: str
    domain_id: int
    frames_in: int = 0
    frames_expected: int = 0
    delay_frames: int = 0
    frames_out: int = 0
    output_messages: dict[str, int] = field(default_factory=dict)
    points: int = 0
    moving: int = 0
    gt_moving: int = 0
    iou_moving: float = float("nan")
    tp: int = 0
    fp: int = 0
    fn: int = 0
    picture_frame: int = -1
    latency_ms: list[float] = field(default_factory=list)
    step_s: dict[str, float] = field(default_factory=dict)
    wall_s: float = 0.0

    @property
    def moving_pct(self) -> float:
        return 100.0 * self.moving / self.points if self.points else 0.0


def resolve_model(model: Path | None, mode: str) -> Path:
    """The model file to run; DemoError with what to do when there is none."""
    if model is not None:
        if not Path(model).is_file():
            raise DemoError(f"model file {model} does not exist")
        return Path(model)
    from motionbev_core.segmenter import bundled_model_path

    try:
        return bundled_model_path(mode)
    except ModelConfigError as exc:
        raise DemoError(f"{exc} (for an untrained one: motionbev export /tmp/m.pt --arch "
                        "motionbev-lite; then motionbev demo --model /tmp/m.pt)") from exc


class _NodeProcess:
    """motionbev_node as a subprocess, its output in a log file."""

    def __init__(self, log_path: Path, params: dict[str, object]) -> None:
        self.log_path = log_path
        args = ["--ros-args"]
        for key, value in params.items():
            args += ["-p", f"{key}:={json.dumps(value)}"]  # JSON is YAML: strings stay strings
        env = dict(os.environ)
        root = str(Path(__file__).resolve().parents[1])
        env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
        env["PYTHONUNBUFFERED"] = "1"
        self._log: IO[str] = log_path.open("w")
        self.proc = subprocess.Popen([sys.executable, "-m", "motionbev_ros.node", *args],
                                     env=env, stdout=self._log, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, start_new_session=True)

    def failure(self) -> str | None:
        """Why the node is gone (None while it runs)."""
        rc = self.proc.poll()
        if rc is None:
            return None
        return f"motionbev_node exited with {rc}: {self.last_line()} (log: {self.log_path})"

    def last_line(self) -> str:
        self._log.flush()
        lines = [ln.strip() for ln in self.log_path.read_text().splitlines() if ln.strip()]
        return lines[-1] if lines else "no output"

    def stop(self) -> int:
        """SIGINT, then SIGKILL after STOP_TIMEOUT_S; the exit code."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            self.proc.wait(STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self._log.close()
        return self.proc.returncode


def _prepare_out(opts: DemoOptions) -> DemoSummary:
    out = Path(opts.out)
    out.mkdir(parents=True, exist_ok=True)
    summary = DemoSummary(out=out, sequence=out / "sequence", input_bag=out / "input_bag",
                          output_bag=out / "output_bag", picture=out / "bev.png",
                          node_log=out / "node.log", model="", domain_id=-1)
    for path in (summary.sequence, summary.input_bag, summary.output_bag, summary.picture,
                 summary.node_log):  # only what an earlier demo run wrote here
        if path.is_dir():
            shutil.rmtree(path)
        elif path.exists():
            path.unlink()
    return summary


def run_demo(opts: DemoOptions = DemoOptions(), say: Say = print) -> DemoSummary:
    """Run every step (see the module doc); DemoError names the step that failed."""
    start = time.monotonic()
    cfg = load_preset(opts.sensor).with_overrides(motion={"mode": opts.mode})
    delay = cfg.motion.delay_frames
    if opts.frames <= delay:
        raise DemoError(f"--frames must exceed the {delay}-frame delay of {opts.mode} mode")
    model = resolve_model(opts.model, opts.mode)
    summary = _prepare_out(opts)
    summary.model = str(model)
    summary.frames_expected, summary.delay_frames = opts.frames, delay
    env = loopback_env(apply=True)  # before rclpy is imported in this process
    summary.domain_id = int(env["ROS_DOMAIN_ID"])
    from motionbev_ros.tools.player import stop_on_signals

    say(f"starting motionbev_node (model {model}, loopback DDS, domain {summary.domain_id})")
    node = _NodeProcess(summary.node_log, {
        "model_path": str(model), "sensor_preset": opts.sensor, "mode": opts.mode,
        "input_reliability": "reliable", "queue_depth": QUEUE_DEPTH,
        "output_depth": QUEUE_DEPTH, "pose_wait_s": 2.0})
    try:
        _make_input(opts, summary, say)  # Ctrl-C here: KeyboardInterrupt, the node is stopped
        with stop_on_signals() as stop:
            _live_run(opts, summary, node, stop, say)
    finally:
        rc = node.stop()
    if rc != 0:
        raise DemoError(f"motionbev_node exited with {rc} when stopped: {node.last_line()}")
    t0 = time.monotonic()
    _score_and_draw(summary)
    summary.step_s["score + picture"] = time.monotonic() - t0
    summary.wall_s = time.monotonic() - start
    return summary


def _make_input(opts: DemoOptions, summary: DemoSummary, say: Say) -> None:
    t0 = time.monotonic()
    say(f"simulating {opts.frames} {opts.sensor} frames ({opts.scenario}, seed {opts.seed})")
    write_simulated_sequence(summary.out, summary.sequence.name, opts.frames, opts.sensor,
                             opts.seed, opts.scenario)
    t1 = time.monotonic()
    say(f"converting to rosbag2: {summary.input_bag}")
    kitti_to_bag(summary.sequence, summary.input_bag)
    summary.step_s["simulate"] = t1 - t0
    summary.step_s["convert"] = time.monotonic() - t1


def _live_run(opts: DemoOptions, summary: DemoSummary, node: _NodeProcess,
              stop: threading.Event, say: Say) -> None:
    from motionbev_ros.tools.player import BagPlayer, PlayOptions, ros_node
    from motionbev_ros.tools.recorder import BagRecorder

    published: list[float] = []            # wall time of each cloud, in publish order
    received: dict[int, float] = {}        # labeled stamp -> wall time of receipt

    def on_publish(topic: str, bag_ns: int, wall: float) -> None:
        if topic == KITTI_CLOUD_TOPIC:
            published.append(wall)

    def on_message(topic: str, stamp_ns: int, data: bytes, wall: float) -> None:
        if topic == OUTPUTS["labeled"]:
            received[stamp_ns] = wall

    t0 = time.monotonic()
    play_opts = PlayOptions(rate=opts.rate, topics=(KITTI_CLOUD_TOPIC, KITTI_ODOM_TOPIC),
                            wait_for_subscribers=1, wait_timeout_s=opts.startup_timeout_s)
    with ros_node("motionbev_demo", spin=True) as ros, BagReader(summary.input_bag) as reader:
        recorder = BagRecorder(ros, summary.output_bag, dict.fromkeys(OUTPUTS.values(),
                                                                      POINTCLOUD2),
                               on_message=on_message)
        player = BagPlayer(reader, ros, play_opts, on_publish=on_publish)
        try:
            with recorder:
                say("waiting for motionbev_node to load its model and subscribe")
                if not player.wait_for_subscribers(stop, abort=node.failure):
                    raise DemoError("interrupted")
                _wait(lambda: all(n > 0 for n in recorder.publisher_counts().values()),
                      opts.startup_timeout_s, stop, node, "the recorder never matched the "
                      "node's outputs")
                summary.step_s["node startup"] = time.monotonic() - t0
                t1 = time.monotonic()
                say(f"playing {reader.message_count(KITTI_CLOUD_TOPIC)} scans at rate "
                    f"{opts.rate:g}; recording {', '.join(OUTPUTS.values())}")
                played = player.play(stop)
                if played.interrupted:
                    raise DemoError("interrupted")
                summary.frames_in = played.messages[KITTI_CLOUD_TOPIC]
                _wait_for_outputs(recorder.summary.messages, summary.frames_expected, opts,
                                  stop, node)
                summary.step_s["play + segment"] = time.monotonic() - t1
        finally:
            player.close()
    delay = summary.delay_frames
    stamps = sorted(received)
    summary.latency_ms = [(received[s] - published[i + delay]) * 1e3
                          for i, s in enumerate(stamps) if i + delay < len(published)]


def _wait(done: Callable[[], bool], timeout_s: float, stop: threading.Event,
          node: _NodeProcess, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not done():
        if reason := node.failure():
            raise DemoError(reason)
        if time.monotonic() > deadline:
            raise DemoError(f"{what} within {timeout_s:g} s")
        if stop.wait(_POLL_S):
            raise DemoError("interrupted")


def _wait_for_outputs(counts: Counter[str], expected: int, opts: DemoOptions,
                      stop: threading.Event, node: _NodeProcess) -> None:
    """Until every output topic has ``expected`` messages; DemoError when the node dies or
    nothing arrives for ``quiet_timeout_s``."""
    last, changed = -1, time.monotonic()
    while not all(counts[topic] >= expected for topic in OUTPUTS.values()):
        if reason := node.failure():
            raise DemoError(reason)
        total = sum(counts.values())
        if total != last:
            last, changed = total, time.monotonic()
        elif time.monotonic() - changed > opts.quiet_timeout_s:
            raise DemoError(f"the node returned {counts[OUTPUTS['labeled']]} of {expected} "
                            f"labelled scans and nothing more for {opts.quiet_timeout_s:g} s "
                            f"(log: {node.log_path})")
        if stop.wait(_POLL_S):
            raise DemoError("interrupted")


def _score_and_draw(summary: DemoSummary) -> None:
    """Counts, moving IoU against the simulator's labels, and the picture of the frame with
    the most moving ground truth."""
    seq = KittiSequence(summary.sequence)
    confusion = MosConfusion()
    best: LabeledFrame | None = None
    best_gt = 0
    with BagReader(summary.output_bag) as reader:
        summary.output_messages = {t: reader.message_count(t) for t in OUTPUTS.values()}
        for frame in labeled_frames(reader, OUTPUTS["labeled"]):
            index = gt_frame_index(seq, frame.stamp_ns, KITTI_EPOCH_NS)
            raw = seq.frame(index).labels
            if raw is None:
                raise DemoError(f"{summary.sequence}: frame {index} has no labels")
            confusion.add(raw, frame.label, frame.xyz, where=f"frame {index}")
            gt_moving = mos_classes(raw) == MOS_MOVING
            frame.index, frame.gt_moving = index, gt_moving
            summary.frames_out += 1
            summary.points += len(frame.label)
            summary.moving += frame.moving
            summary.gt_moving += int(gt_moving.sum())
            if best is None or gt_moving.sum() > best_gt:
                best, best_gt = frame, int(gt_moving.sum())
    if best is None:
        raise DemoError(f"{summary.output_bag}: no labelled scan came back")
    scores = confusion.result().scores["semantic-kitti-api"]
    summary.iou_moving = scores.iou_moving
    summary.tp, summary.fp, summary.fn = (int(scores.confusion[1, 1]),
                                          int(scores.confusion[0, 1]),
                                          int(scores.confusion[1, 0]))
    summary.picture_frame = best.index
    pred = int(np.count_nonzero(best.label == LABEL_MOVING))
    render_frame(best, summary.picture,
                 title=f"motionbev demo, frame {best.index}: {pred} moving predicted, "
                       f"{best_gt} moving in ground truth")
