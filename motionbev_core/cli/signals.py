"""SIGTERM stops a command exactly as Ctrl-C does, and no second signal interrupts the clean-up.

``timeout``, systemd and ``docker stop`` send SIGTERM, whose default action kills Python without
running ``finally`` blocks, so a bag writer could not delete its hidden temporary folder. With
:func:`install`, the first SIGINT or SIGTERM raises KeyboardInterrupt in the main thread (every
context manager cleans up); later ones are only reported, so a second Ctrl-C can no longer break
into the clean-up or into an exit handler (torch's among them) with a traceback.
"""

from __future__ import annotations

import signal
import sys
from dataclasses import dataclass
from types import FrameType

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


@dataclass
class StopState:
    """Which signal stopped the process (None while none has)."""

    signum: int | None = None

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
        if self.signum is None:
            self.signum = signum
            raise KeyboardInterrupt
        print(f"{signal.Signals(signum).name} again: still cleaning up, please wait",
              file=sys.stderr)

    def exit(self) -> None:
        """Exit with :attr:`exit_code`, ignoring further stop signals: interpreter shutdown puts
        Python's handlers back to the default action, so a late second Ctrl-C would otherwise
        kill the process on its way out.

        A KeyboardInterrupt that left an ``exec`` of source text (rosbags compiles its message
        (de)serialisers that way, on first use) makes CPython remember an "unhandled" Ctrl-C,
        even when it was caught afterwards: ``python -m`` then ends by killing itself with
        SIGINT, with nothing printed, instead of exiting with our code. CPython clears that
        flag at the start of every such ``exec``, which is what the empty one below is for.
        """
        for sig in STOP_SIGNALS:
            signal.signal(sig, signal.SIG_IGN)
        exec("")  # noqa: S102 - clears CPython's unhandled-KeyboardInterrupt flag (see above)
        sys.exit(self.exit_code)


def install() -> StopState:
    """Route SIGINT and SIGTERM through one :class:`StopState` (call from the main thread)."""
    state = StopState()
    for sig in STOP_SIGNALS:
        signal.signal(sig, state._handle)
    return state
