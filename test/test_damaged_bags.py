"""Damaged input bags give one error line and leave nothing behind."""

from __future__ import annotations

import pytest
from helpers.bags import make_bag
from helpers.scenes import street
from typer.testing import CliRunner

from motionbev_core.cli.main import app

ZSTD_MAGIC = b"\x28\xb5\x2f\xfd"


def _corrupt_first_zstd_frame(path) -> None:
    data = bytearray(path.read_bytes())
    start = data.find(ZSTD_MAGIC)
    assert start > 0, "the test bag has no zstd chunk"
    for i in range(start + 4, start + 20):  # the frame header: its size cannot be read
        data[i] ^= 0x5A
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("command", ["bag", "convert"])
def test_corrupt_zstd_chunk_in_ros1_mcap_is_one_line(tmp_path, command):
    src = make_bag(tmp_path, "mcap-ros1", street(frames=2))
    _corrupt_first_zstd_frame(src)
    out = tmp_path / "out"
    args = ["bag", str(src), str(out)] if command == "bag" else ["convert", "bag", str(src),
                                                                   str(out)]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {src}"), result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.mcap"]
