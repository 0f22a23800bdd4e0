"""Fixtures of the sweep tests: sweep files built on the tiny case (tests/cases/tiny_case.py)
as their base."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.cases.tiny_case import TINY_FLOW


def write_sweep(directory: Path, body: str, name: str = "sweep.toml") -> Path:
    """``body`` (the [sweep] table's fields after name/base, then axes) as a sweep file
    next to the tiny case as base.toml."""
    directory.mkdir(parents=True, exist_ok=True)
    (directory / "base.toml").write_text(TINY_FLOW, encoding="utf-8")
    path = directory / name
    path.write_text(body, encoding="utf-8")
    return path


@pytest.fixture
def sweep_dir(tmp_path: Path) -> Path:
    return tmp_path
