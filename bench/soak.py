"""Soak and overload: many frames through the live node over loopback DDS, faster than it can go.

    PYTHONPATH=. python bench/soak.py [--frames 10000] [--rate 20] [--mode delayed] \
        [--sweeps 40] [--rss-every 10] [-p max_label_age_s=1.0 ...] [--json out.json]

``--sweeps`` simulated HDL-64 sweeps (~120k points) are played forwards and backwards (poses stay
continuous) as ``--frames`` clouds at ``--rate`` Hz, each stamped with the wall clock when it is
published and followed by its odometry, into a fresh node started as the tests start it
(:mod:`node_throughput` supplies the stream, the node and this process's participant). Pick a
rate above what the node can label, so the node runs overloaded for the whole soak. Reported:

- the node's RSS (VmRSS) every ``--rss-every`` s and its peak (VmHWM): flat means no leak;
- scans published, labelled (received on ``~/labeled``), not labelled, and the node's own
  counters from ``/diagnostics`` (frames_in, dropped_queue, dropped_stale, errors, ...);
- label age (receipt - stamp of the labelled scan: how old a label is when it arrives) and the
  node's own latency (input receipt -> publish, from ``/diagnostics``), p50 / p90 / p99 / max.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from node_throughput import (  # noqa: E402  (the bench folder is not a package)
    Bench,
    free_domain_id,
    header,
    paced,
    parse_params,
    ping_pong,
    proc_rss_peak_mb,
    simulated_frames,
    start_node,
)

from motionbev_core.io.pointcloud2 import encode  # noqa: E402
from motionbev_ros.cloud_factory import rclpy_cloud  # noqa: E402


class SoakBench(Bench):
    """Also keeps the node's latest counters and every latency it reports."""

    def __init__(self, domain_id: int) -> None:
        self.counters: dict[str, str] = {}
        self.node_latency_ms: list[float] = []
        super().__init__(domain_id)

    def _on_diag(self, msg) -> None:
        for status in msg.status:
            if "motionbev" in status.name:
                values = {kv.key: kv.value for kv in status.values}
                with self._lock:
                    self.counters = values
                    if "latency_ms" in values:
                        self.node_latency_ms.append(float(values["latency_ms"]))


def proc_rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def percentiles(values: list[float]) -> str:
    if not values:
        return "n/a"
    p50, p90, p99 = np.percentile(values, [50, 90, 99])
    return f"{p50:.0f} / {p90:.0f} / {p99:.0f} / {max(values):.0f}"


def soak(args: argparse.Namespace, params: dict[str, object]) -> dict[str, object]:
    frames = simulated_frames(args.sweeps, args.seed)
    msgs = [encode(f.records, {}, header(0, "lidar"), rclpy_cloud) for f in frames]
    points = int(np.median([len(f.records) for f in frames]))
    domain = free_domain_id()
    bench = SoakBench(domain)
    node = start_node(domain, {"mode": args.mode, **params})
    rss: list[tuple[float, float]] = []
    published: dict[int, int] = {}
    stop = threading.Event()
    try:
        bench.wait_connected(node, timeout=300.0)
        time.sleep(args.settle)
        t0 = time.monotonic()

        def sample_rss() -> None:
            while not stop.wait(args.rss_every):
                rss.append((time.monotonic() - t0, proc_rss_mb(node.pid)))

        rss.append((0.0, proc_rss_mb(node.pid)))
        sampler = threading.Thread(target=sample_rss, daemon=True)
        sampler.start()
        order = ping_pong(len(frames), args.frames)
        for k, idx in paced(order, args.rate, time.monotonic_ns()):
            if node.poll() is not None:
                raise SystemExit(f"the node exited with {node.returncode} after {k} frames")
            stamp = bench.publish_frame(msgs[idx], frames[idx])
            published[stamp] = k
            if args.progress and (k + 1) % args.progress == 0:
                print(f"  {k + 1} frames published, {len(bench.received)} labelled, RSS "
                      f"{rss[-1][1]:.0f} MB", flush=True)
        stream_s = time.monotonic() - t0
        time.sleep(args.drain)
        stop.set()
        rss.append((time.monotonic() - t0, proc_rss_mb(node.pid)))
        peak = proc_rss_peak_mb(node.pid)
    finally:
        stop.set()
        if node.poll() is None:
            node.send_signal(2)
        try:
            node.wait(30)
        except Exception:  # noqa: BLE001 - a bench: make sure the node goes
            node.kill()
            node.wait()
        bench.close()
    with bench._lock:
        received = [(s, r) for s, r in bench.received if s in published]
        counters, node_latency = dict(bench.counters), list(bench.node_latency_ms)
    ages = [(r - s) / 1e6 for s, r in received]
    return {"frames": args.frames, "rate_hz": args.rate, "mode": args.mode, "points": points,
            "params": params, "stream_s": stream_s, "labelled": len(received),
            "rss_mb": rss, "rss_peak_mb": peak, "label_age_ms": ages,
            "node_latency_ms": node_latency, "node_counters": counters,
            "exit_code": node.returncode}


def report(r: dict[str, object]) -> None:
    rss = r["rss_mb"]
    c = r["node_counters"]
    print(f"{r['frames']} frames of ~{r['points']:,} points at {r['rate_hz']:g} Hz "
          f"({r['frames'] / r['stream_s']:.1f} Hz achieved over {r['stream_s']:.0f} s), mode "
          f"{r['mode']}, node params {r['params'] or 'defaults'}; node exit code "
          f"{r['exit_code']}\n")
    print("| t s | " + " | ".join(f"{t:.0f}" for t, _ in _spread(rss)) + " |")
    print("|---|" + "---|" * len(_spread(rss)))
    print("| RSS MB | " + " | ".join(f"{m:.0f}" for _, m in _spread(rss)) + " |")
    print(f"\nRSS first {rss[0][1]:.0f} MB, last {rss[-1][1]:.0f} MB, peak (VmHWM) "
          f"{r['rss_peak_mb']:.0f} MB; after the first 10 % of the soak: min "
          f"{min(m for t, m in rss if t >= 0.1 * rss[-1][0]):.0f}, max "
          f"{max(m for t, m in rss if t >= 0.1 * rss[-1][0]):.0f} MB")
    print(f"published {r['frames']}, labelled {r['labelled']}, not labelled "
          f"{r['frames'] - r['labelled']}")
    keys = ("frames_in", "frames_out", "dropped_queue", "dropped_stale", "window_resets",
            "errors", "bad_messages", "pose_failures")
    print("node counters: " + ", ".join(f"{k} {c[k]}" for k in keys if k in c))
    print(f"label age ms p50 / p90 / p99 / max: {percentiles(r['label_age_ms'])}")
    print(f"node latency ms (per-period means) p50 / p90 / p99 / max: "
          f"{percentiles(r['node_latency_ms'])}")


def _spread(samples: list[tuple[float, float]], n: int = 11) -> list[tuple[float, float]]:
    """About ``n`` samples evenly spread over the run (first and last included)."""
    idx = sorted({round(i * (len(samples) - 1) / (n - 1)) for i in range(n)})
    return [samples[i] for i in idx]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=10_000, help="clouds to publish")
    parser.add_argument("--rate", type=float, default=20.0, help="clouds per second")
    parser.add_argument("--mode", default="delayed")
    parser.add_argument("--sweeps", type=int, default=40, help="distinct simulated sweeps")
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--rss-every", type=float, default=10.0, help="s between RSS samples")
    parser.add_argument("--settle", type=float, default=3.0, help="s after DDS match")
    parser.add_argument("--drain", type=float, default=5.0, help="s after the last cloud")
    parser.add_argument("--progress", type=int, default=1000, help="print every N frames")
    parser.add_argument("--json", type=Path, help="also write the raw figures here")
    parser.add_argument("-p", dest="params", action="append", default=[],
                        help="node parameter key=value (repeatable)")
    args = parser.parse_args()
    result = soak(args, parse_params(args.params))
    report(result)
    if args.json is not None:
        args.json.write_text(json.dumps(result))


if __name__ == "__main__":
    main()
