"""SIGTERM stops a command exactly as Ctrl-C does, and nothing keeps a stopped command alive.

``timeout``, systemd and ``docker stop`` send SIGTERM, whose default action kills Python without
running ``finally`` blocks, so a bag writer could not delete its hidden temporary folder. With
:func:`install`, the first SIGINT or SIGTERM raises KeyboardInterrupt in the main thread (every
context manager cleans up); later ones are only reported, so a second Ctrl-C can no longer break
into the clean-up with a traceback. After the clean-up the process ends at once (``os._exit``):
interpreter shutdown would join every worker thread and run every library's exit handler, and
one stuck there (for example a thread waiting for a lock that the interrupted main thread never
released) would keep a stopped command running for ever. A watchdog ends the process
:data:`STOP_GRACE_S` after the signal if the clean-up itself does not finish.

While a :class:`StopRequest` is armed (training's epochs) the first signal only asks the work
to stop at its next step (it then validates, saves and exports); a second one stops at once.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from types import FrameType
from typing import NoReturn

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
STOP_GRACE_S = 60.0   # the longest a clean-up may take after a stop signal


@dataclass
class StopState:
    """Which signal stopped the process, or asked it to stop (None while none has)."""

    signum: int | None = None
    grace_s: float = STOP_GRACE_S
    when_done: str | None = None   # while set, the first signal only asks: what will finish
    _interrupted: bool = False     # a KeyboardInterrupt was raised

    @property
    def exit_code(self) -> int | None:
        """The shell's convention: 128 + the signal number (130 for SIGINT, 143 for SIGTERM)."""
        return None if self.signum is None else 128 + self.signum

    def explains(self, exc: BaseException) -> bool:
        """Whether ``exc`` is this stop or follows from it: after a stop signal, a
        KeyboardInterrupt or SystemExit, or an error caused by the KeyboardInterrupt (numba,
        for one, turns a KeyboardInterrupt raised inside its own Python callbacks, e.g. while it
        boxes an array, into a SystemError)."""
        if self.signum is None:
            return False
        seen: BaseException | None = exc
        while seen is not None:
            if isinstance(seen, (KeyboardInterrupt, SystemExit)):
                return True
            seen = seen.__cause__ or seen.__context__
        return False

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        name = signal.Signals(signum).name
        if self._interrupted:
            print(f"{name} again: still cleaning up, please wait", file=sys.stderr)
            return
        if self.signum is None:
            self.signum = signum
            if self.when_done is not None:
                print(f"{name}: stopping after {self.when_done}; {name} again stops at once",
                      file=sys.stderr)
                return
        self._interrupted = True
        threading.Thread(target=self._watchdog, name="motionbev-stop-watchdog",
                         daemon=True).start()
        raise KeyboardInterrupt

    def _watchdog(self) -> None:
        time.sleep(self.grace_s)
        print(f"clean-up still running {self.grace_s:g} s after the stop signal: exiting without "
              "it", file=sys.stderr)
        _exit_now(self.exit_code)

    def exit(self) -> NoReturn:
        """Exit with :attr:`exit_code` now: stdout and stderr flushed, further stop signals
        ignored, no interpreter shutdown (see the module docstring). Call it after the clean-up.
        (This also skips CPython's own exit path, which after a KeyboardInterrupt that left an
        ``exec`` of source text, as rosbags' lazily compiled (de)serialisers are, would kill the
        process with SIGINT instead of exiting with our code.)"""
        for sig in STOP_SIGNALS:
            signal.signal(sig, signal.SIG_IGN)
        _exit_now(self.exit_code)


def _exit_now(code: int | None) -> NoReturn:
    """Flush stdout and stderr, then end the process with ``code`` (no interpreter shutdown)."""
    assert code is not None, "exit before any stop signal"
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):   # a closed pipe or stream: nothing more to say
            pass
    os._exit(code)


_installed: list[StopState] = []   # the one install() made


def install(grace_s: float = STOP_GRACE_S) -> StopState:
    """Route SIGINT and SIGTERM through one :class:`StopState` (call from the main thread)."""
    state = StopState(grace_s=grace_s)
    for sig in STOP_SIGNALS:
        signal.signal(sig, state._handle)
    _installed[:] = [state]
    return state


@dataclass(frozen=True)
class StopRequest:
    """A stop signal as a request, for work that can end cleanly at its next step: true once a
    signal came; while :meth:`armed`, the first signal only asks (``what``, a phrase such as
    "this step", still runs) and a second one stops at once. Without :func:`install` (a
    library caller) it never turns true."""

    what: str

    def __call__(self) -> bool:
        return bool(_installed) and _installed[0].signum is not None

    @contextmanager
    def armed(self) -> Iterator[None]:
        if not _installed:
            yield
            return
        state = _installed[0]
        state.when_done = self.what
        try:
            yield
        finally:
            state.when_done = None
