"""Checks every writer of output files shares, made before any work starts."""

from __future__ import annotations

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
