"""Shared fixtures: the real data beside the checkout (../shared/data) and temp datasets."""
from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
SHARED_DATA = REPO.parent / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.fail(f"{SHARED_DATA} is missing: ../shared must sit beside the checkout (CI has it)")
    return SHARED_DATA
