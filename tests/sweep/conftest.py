"""Fixtures of the sweep tests: the reduced base case and sweep files built on it."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

HERE = Path(__file__).parent
BASE = HERE / "tiny_base.toml"


def write_sweep(directory: Path, body: str, name: str = "sweep.toml") -> Path:
    """``body`` (the [sweep] table's fields after name/base, then axes) as a sweep file
    next to a copy of the reduced base case."""
    directory.mkdir(parents=True, exist_ok=True)
    shutil.copy(BASE, directory / "base.toml")
    path = directory / name
    path.write_text(body, encoding="utf-8")
    return path


@pytest.fixture
def sweep_dir(tmp_path: Path) -> Path:
    return tmp_path
