"""Checks every writer of output files shares, made before any work starts."""

from __future__ import annotations

import secrets
import tempfile
from pathlib import Path

from motionbev_core.errors import OutputError


def check_writable(folder: Path | str) -> Path:
    """``folder`` if a file can be created in it, else OutputError naming it.

    Tried, not judged from permission bits, so that root, read-only file systems and pseudo
    file systems such as /proc are told apart correctly.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise OutputError(f"output folder {folder} does not exist")
    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        raise OutputError(f"cannot write to {folder}: {exc.strerror or exc}") from None
    return folder


def hidden_temp_path(folder: Path, name: str) -> Path:
    """A fresh hidden name ``folder/.NAME.tmp-XXXXXXXXXXXX``, not yet created: a writer names
    its temporary folder before creating it, so that clean-up after a Ctrl-C arriving at any
    moment (even inside the mkdir call) knows what to remove."""
    return folder / f".{name}.tmp-{secrets.token_hex(6)}"
