"""Shared test fixtures: where ../shared lives, skipping cleanly when it is absent."""

from pathlib import Path

import pytest
from helpers.shared_data import SHARED


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    if not SHARED.is_dir():
        pytest.skip("../shared is absent")
    return SHARED
