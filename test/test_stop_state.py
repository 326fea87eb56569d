"""After a stop signal the process ends with our exit code (128 + signal): also when the
KeyboardInterrupt passed through exec'd source text, as rosbags' lazily compiled (de)serialisers
are, when a thread would block interpreter shutdown, and when the clean-up itself never ends."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

PROBE = '''
from motionbev_core.cli import signals
stopped = signals.install()
try:
    exec("import os, signal, time\\nos.kill(os.getpid(), signal.SIGINT)\\ntime.sleep(30)")
except KeyboardInterrupt:
    pass
stopped.exit()
'''


# a non-daemon thread that never ends: interpreter shutdown would wait for it for ever
STUCK_THREAD_PROBE = '''
import os, signal, threading, time
from motionbev_core.cli import signals
stopped = signals.install()
threading.Thread(target=threading.Event().wait).start()
try:
    os.kill(os.getpid(), signal.SIGINT)
    time.sleep(30)
except KeyboardInterrupt:
    pass
stopped.exit()
'''

# a clean-up that never finishes: the watchdog ends the process after the grace period
STUCK_CLEANUP_PROBE = '''
import os, signal, threading, time
from motionbev_core.cli import signals
stopped = signals.install(grace_s=0.5)
try:
    os.kill(os.getpid(), signal.SIGINT)
    time.sleep(30)
finally:
    threading.Event().wait()
'''


def _run_probe(tmp_path: Path, source: str) -> subprocess.CompletedProcess[str]:
    (tmp_path / "stop_probe.py").write_text(source)
    path = os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])
    env = dict(os.environ, PYTHONPATH=path)
    # run as `python -m`, like the tests run the CLI: CPython's flag acts on that path
    return subprocess.run([sys.executable, "-m", "stop_probe"], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=60)


def test_ctrl_c_inside_exec_source_still_exits_130(tmp_path):
    proc = _run_probe(tmp_path, PROBE)
    assert proc.returncode == 130, (proc.returncode, proc.stderr)  # was -2: killed by SIGINT
    assert proc.stderr == ""


def test_a_thread_that_never_ends_does_not_keep_a_stopped_process_alive(tmp_path):
    proc = _run_probe(tmp_path, STUCK_THREAD_PROBE)   # with sys.exit: TimeoutExpired
    assert proc.returncode == 130, (proc.returncode, proc.stderr)
    assert proc.stderr == ""


def test_a_clean_up_that_never_ends_is_cut_off_after_the_grace_period(tmp_path):
    proc = _run_probe(tmp_path, STUCK_CLEANUP_PROBE)
    assert proc.returncode == 130, (proc.returncode, proc.stderr)
    assert proc.stderr.strip() == ("clean-up still running 0.5 s after the stop signal: "
                                   "exiting without it")


def test_an_error_caused_by_the_stop_counts_as_the_stop():
    """numba wraps a KeyboardInterrupt raised in its callbacks in a SystemError: after a stop
    signal that is the stop (exit 128 + signal), any other error stays an error."""
    from motionbev_core.cli.signals import StopState

    def wrapped() -> SystemError:
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as interrupt:
            error = SystemError("returned a result with an exception set")
            error.__cause__ = interrupt
            return error

    state = StopState()
    assert not state.explains(KeyboardInterrupt()) and not state.explains(wrapped())
    state.signum = 2
    assert state.explains(KeyboardInterrupt()) and state.explains(wrapped())
    assert not state.explains(ValueError("unrelated"))
