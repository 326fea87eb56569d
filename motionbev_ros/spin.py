"""An executor spun in a daemon thread until its context shuts down."""

from __future__ import annotations

import threading

from rclpy.context import Context
from rclpy.executors import Executor

POLL_S = 0.05


def spin_in_thread(executor: Executor, context: Context) -> threading.Thread:
    """Start a daemon thread spinning ``executor`` while ``context`` is ok; join it after
    ``rclpy.try_shutdown(context=context)``."""
    thread = threading.Thread(target=_spin, args=(executor, context), daemon=True)
    thread.start()
    return thread


def _spin(executor: Executor, context: Context) -> None:
    while context.ok():
        try:
            executor.spin_once(timeout_sec=POLL_S)
        except Exception:  # the context shut down between ok() and spin_once()
            if context.ok():
                raise
