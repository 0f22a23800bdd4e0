"""The one-way dependencies of the package (docs/internals.md).

The physics packages (``solver.dem``, ``solver.grid``, ``solver.fluid``, and the coupling of
two of them, ``solver.coupling``, its concurrent layout included) never import the
validation cases, the case layer, the CLI or mpi4py: MPI lives in ``solver.parallel`` and
the entry points, and a physics module must be importable (and testable) without either.
The segregation diagnostics (``solver.diagnostics``) follow the same rule, and import
neither matplotlib nor ``solver.plot``.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "solver"
PHYSICS = ("dem", "grid", "fluid", "coupling", "diagnostics")
FORBIDDEN = ("mpi4py", "solver.validation", "solver.cases", "solver.cli", "solver.sweep",
             "service", "matplotlib", "solver.plot")


def _imports(path: Path) -> list[str]:
    names = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.append(node.module)
    return names


@pytest.mark.parametrize("package", PHYSICS)
def test_physics_modules_import_nothing_above_them(package):
    bad = [f"{p.relative_to(ROOT.parent)}: {name}"
           for p in sorted((ROOT / package).rglob("*.py"))
           for name in _imports(p) if name.startswith(FORBIDDEN)]
    assert not bad, bad


def test_importing_the_physics_loads_no_mpi_and_no_validation():
    code = ("import sys, solver.dem, solver.grid, solver.fluid, solver.coupling.coupled\n"
            "import solver.coupling.concurrent\n"
            "import solver.diagnostics.segregation\n"
            "print('\\n'.join(sorted(sys.modules)))")
    loaded = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            check=True).stdout.split()
    assert "solver.fluid.solver" in loaded          # the import did load the physics
    assert "solver.diagnostics.segregation" in loaded
    bad = [m for m in loaded if m.startswith(FORBIDDEN)]
    assert not bad, bad


def test_the_solver_never_imports_the_service():
    """``segsim serve`` is plugged in by the ``segsim.commands`` entry point instead."""
    bad = [f"{p.relative_to(ROOT.parent)}: {name}" for p in sorted(ROOT.rglob("*.py"))
           for name in _imports(p) if name == "service" or name.startswith("service.")]
    assert not bad, bad


def test_the_service_goes_through_the_public_layers():
    """The service uses the case schema, the sweep layer and the stores, never the
    physics packages."""
    service = ROOT.parent / "service"
    physics = tuple(f"solver.{p}" for p in PHYSICS)
    bad = [f"{p.relative_to(ROOT.parent)}: {name}" for p in sorted(service.rglob("*.py"))
           for name in _imports(p) if name.startswith(physics)]
    assert not bad, bad
