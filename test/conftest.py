"""Shared test fixtures: where ../shared lives (skipping cleanly when it is absent) and the
tiny model file."""

from collections.abc import Callable
from pathlib import Path

import pytest
from helpers.shared_data import SHARED


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    if not SHARED.is_dir():
        pytest.skip("../shared is absent")
    return SHARED


@pytest.fixture(scope="session")
def tiny_model(tmp_path_factory) -> Callable[..., Path]:
    """``tiny_model(mode="delayed", preset="hdl64", arch=None, **grid)``: an untrained model
    file (:func:`helpers.models.export_tiny_model`), built once per variant and session."""
    from helpers.models import export_tiny_model

    built: dict[tuple, Path] = {}

    def get(mode: str = "delayed", preset: str = "hdl64", arch: str | None = None,
            **grid: object) -> Path:
        key = (mode, preset, arch, tuple(sorted(grid.items())))
        if key not in built:
            path = tmp_path_factory.mktemp("tiny-model") / f"{mode}-{preset}.pt"
            built[key] = export_tiny_model(path, mode, preset, arch, **grid)
        return built[key]

    return get
