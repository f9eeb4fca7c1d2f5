"""Shared fixtures. Real scans live in ../shared/scans beside the checkout (never in this repo)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_SCANS = REPO.parent / "shared" / "scans"


@pytest.fixture(scope="session")
def shared_scans() -> Path:
    """Folder of real scans. Missing: a failure under CI, else a skip that says why."""
    if not SHARED_SCANS.is_dir():
        msg = f"real scans not found at {SHARED_SCANS} (expected ../shared/scans beside the repo)"
        if os.environ.get("CI") or os.environ.get("FLEXDRAKE_REQUIRE_SHARED"):
            pytest.fail(msg)
        print(f"SKIP: {msg}")
        pytest.skip(msg)
    return SHARED_SCANS
