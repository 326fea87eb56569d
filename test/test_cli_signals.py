"""SIGTERM and a double SIGINT stop a long command cleanly: no partial output, no traceback."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest
from helpers.bags import make_bag
from helpers.scenes import street

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def long_bag(tmp_path_factory):
    """Enough clouds that segmenting them takes several seconds."""
    return make_bag(tmp_path_factory.mktemp("signals"), "mcap", street(frames=30))


def _start_bag(long_bag, out):
    cmd = [sys.executable, "-m", "motionbev_core.cli", "bag", str(long_bag), str(out)]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, COLUMNS="200"))


def _wait_for_tmp(proc, folder, timeout_s=120.0):
    """Wait until the bag writer's hidden temporary folder exists (the job is under way)."""
    deadline = time.monotonic() + timeout_s
    while not any(p.name.startswith(".out.tmp-") for p in folder.iterdir()):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "the bag job never started writing"
        time.sleep(0.05)


# The double SIGINT had two failures, both fixed: a Ctrl-C landing inside tempfile.mkdtemp left
# the hidden folder behind (test_bag_writer.py::test_ctrl_c_inside_the_temporary_folders_mkdir_
# leaves_nothing), and one landing while rosbags compiled its deserialisers (exec of source text)
# made `python -m` kill itself with SIGINT on exit: -2 and nothing printed (test_stop_state.py).


@pytest.mark.parametrize("signals", [(signal.SIGTERM,), (signal.SIGINT, signal.SIGINT)],
                         ids=["sigterm", "double-sigint"])
def test_signal_leaves_nothing_and_no_traceback(long_bag, tmp_path, signals):
    out = tmp_path / "out"
    proc = _start_bag(long_bag, out)
    _wait_for_tmp(proc, tmp_path)
    for sig in signals:
        proc.send_signal(sig)
        time.sleep(0.05)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 128 + signals[0], stderr
    assert "Traceback" not in stderr, stderr
    assert list(tmp_path.iterdir()) == []
