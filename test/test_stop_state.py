"""The exit code after a stop signal is ours (128 + signal) even when the KeyboardInterrupt passed
through exec'd source text, as rosbags' lazily compiled (de)serialisers are."""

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


def test_ctrl_c_inside_exec_source_still_exits_130(tmp_path):
    (tmp_path / "stop_probe.py").write_text(PROBE)
    path = os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])
    env = dict(os.environ, PYTHONPATH=path)
    # run as `python -m`, like the tests run the CLI: CPython's flag acts on that path
    proc = subprocess.run([sys.executable, "-m", "stop_probe"], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 130, (proc.returncode, proc.stderr)  # was -2: killed by SIGINT
    assert proc.stderr == ""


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
