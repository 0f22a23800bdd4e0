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


@pytest.fixture(scope="module", autouse=True)
def _own_bed_cache(tmp_path_factory):
    """Each module a bed cache of its own (``SEGSIM_CACHE``, which ``segsim run``, sweeps
    and the service share), so that the sweep tests neither touch ~/.cache nor find beds
    another module settled."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SEGSIM_CACHE", str(tmp_path_factory.mktemp("bed-cache")))
        yield
