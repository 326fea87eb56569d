"""Output paths: what --force may replace, and unwritable output folders."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from helpers.bags import make_bag
from helpers.scenes import street
from typer.testing import CliRunner

from motionbev_core.cli.main import app
from motionbev_core.errors import BagError
from motionbev_core.io.bag_reader import BagReader
from motionbev_core.io.bag_writer import BagWriter, check_output_path, looks_like_rosbag2
from motionbev_core.io.semantickitti import prediction_folder


def _earlier_bag(path, files=("metadata.yaml", "bag_0.mcap")):
    path.mkdir()
    for name in files:
        (path / name).write_text("old")
    return path


@pytest.mark.parametrize("files", [("metadata.yaml", "b_0.mcap"),
                                   ("metadata.yaml", "b.db3", "b.db3-wal", "b.db3-shm")])
def test_force_replaces_an_earlier_bag(tmp_path, files):
    out = _earlier_bag(tmp_path / "out", files)
    assert looks_like_rosbag2(out)
    with BagWriter(out, "mcap", overwrite=True):
        pass
    assert (out / "metadata.yaml").read_text() != "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


@pytest.mark.parametrize("case", ["other-file", "no-metadata", "subfolder", "plain-file",
                                  "symlink"])
def test_force_refuses_what_is_not_our_bag(tmp_path, case):
    """A typo such as ~/data for ~/data/out once deleted the whole folder."""
    out = tmp_path / "out"
    if case == "other-file":
        _earlier_bag(out, ("metadata.yaml", "bag_0.mcap", "notes.txt"))
    elif case == "no-metadata":
        _earlier_bag(out, ("bag_0.mcap",))
    elif case == "subfolder":
        _earlier_bag(out)
        (out / "sub").mkdir()
    elif case == "plain-file":
        out.write_text("precious")
    else:
        _earlier_bag(tmp_path / "real")
        out.symlink_to(tmp_path / "real")
    before = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*"))
    with pytest.raises(BagError, match="is not a rosbag2 folder"):
        check_output_path(out, overwrite=True)
    with pytest.raises(BagError, match="is not a rosbag2 folder"), \
            BagWriter(out, "mcap", overwrite=True):
        pass
    assert sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*")) == before


UNWRITABLE = Path("/proc")  # no one, root included, can create a file there


@pytest.mark.skipif(not UNWRITABLE.is_dir(), reason="needs Linux /proc")
@pytest.mark.parametrize("command", ["bag", "convert", "export", "render"])
def test_unwritable_output_folder_is_one_line(tmp_path, command):
    src = make_bag(tmp_path, "mcap", street(frames=2))
    out = UNWRITABLE / "motionbev-out"
    args = {"bag": ["bag", src, out], "convert": ["convert", "bag", src, out],
            "export": ["export", out], "render": ["render", src, "--out", out]}[command]
    result = CliRunner().invoke(app, [str(a) for a in args])
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: cannot write to {UNWRITABLE}: "), lines


KILLED_WRITER = """
import sys
from pathlib import Path
from motionbev_core.io.bag_messages import TopicSpec, jazzy_typestore
from motionbev_core.io.bag_writer import BagWriter
store = jazzy_typestore()
spec = TopicSpec.from_typestore("/chatter", "std_msgs/msg/String", store)
data = store.serialize_cdr(store.types["std_msgs/msg/String"](data="x" * 100_000),
                           "std_msgs/msg/String")
with BagWriter(Path(sys.argv[1]), "mcap") as writer:
    conn = writer.connection(spec)
    for i in range(10**6):
        writer.write(conn, 1000 + i, data)
        if i == 40:  # a few 1 MiB chunks are on disk
            print("written", flush=True)
            sys.stdin.readline()  # wait to be killed
"""


def test_sigkilled_recording_is_recoverable(tmp_path):
    """A SIGKILL leaves only the hidden partial MCAP; `convert recover` saves its messages."""
    out = tmp_path / "rec"
    proc = subprocess.Popen([sys.executable, "-c", KILLED_WRITER, str(out)],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "written"
    proc.kill()
    proc.wait(timeout=30)
    (partial,) = tmp_path.glob(".rec.tmp-*/rec/*.mcap")
    assert not out.exists()
    saved = tmp_path / "saved"
    result = CliRunner().invoke(app, ["convert", "recover", str(partial), str(saved)])
    assert result.exit_code == 0, result.output
    with BagReader(saved) as reader:
        stamps = [m.timestamp for m in reader.messages()]
    assert len(stamps) >= 20 and stamps == list(range(1000, 1000 + len(stamps)))


@pytest.mark.parametrize("writer", ["bag", "predictions"])
def test_ctrl_c_inside_the_temporary_folders_mkdir_leaves_nothing(tmp_path, monkeypatch, writer):
    """A Ctrl-C landing just after the hidden folder was created (still inside mkdir) must not
    leave it behind: the writer knows its name before it exists."""
    real_mkdir = os.mkdir

    def mkdir_then_interrupt(path, *args, **kwargs):
        real_mkdir(path, *args, **kwargs)
        if ".tmp-" in os.fspath(path):
            raise KeyboardInterrupt

    monkeypatch.setattr(os, "mkdir", mkdir_then_interrupt)
    with pytest.raises(KeyboardInterrupt):
        if writer == "bag":
            with BagWriter(tmp_path / "out"):
                pass
        else:
            with prediction_folder(tmp_path / "pred", "00"):
                pass
    assert [p for p in tmp_path.rglob("*") if ".tmp-" in p.name] == []
