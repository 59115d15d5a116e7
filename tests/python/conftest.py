"""Shared fixtures for the Python-side tests: paths into the repository."""

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def root() -> Path:
    return ROOT


@pytest.fixture(scope="session")
def dvo360_bin(root: Path) -> Path:
    path = root / "target" / "release" / "dvo360"
    if not path.is_file():
        pytest.fail(f"{path} is missing: build it with `make build`")
    return path
