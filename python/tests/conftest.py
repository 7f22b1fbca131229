"""Paths shared by the tests: the repository's reference data (``tests/data``, the Pinocchio /
Crocoddyl numbers the Rust tests use too) and the ``moirl`` binary of ``cargo build --release``."""

import json
import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
DATA = REPO / "tests" / "data"


def reference(name: str) -> dict:
    """A reference file of ``tests/data`` (JSON)."""
    with open(DATA / name) as f:
        return json.load(f)


@pytest.fixture(scope="session")
def moirl_binary() -> Path:
    """The ``moirl`` command built from the same sources (``MOIRL_BIN``, else
    ``target/release/moirl``, which ``cargo test --release`` builds)."""
    path = Path(os.environ.get("MOIRL_BIN", REPO / "target" / "release" / "moirl"))
    if not path.is_file():
        pytest.skip(f"{path} is not built (cargo build --release)")
    return path
