"""The one-way dependencies of the package (docs/internals.md).

The import graph of ``solver/`` and ``service/`` is built from the source with ``ast``:
every import — at the top, inside functions, under ``if TYPE_CHECKING:`` — at module
granularity, with relative imports resolved, ``from solver.x import y`` counted as an
import of ``solver.x.y`` when ``y`` is a module, and an import of ``a.b.c`` counted as one
of the packages ``a.b`` (whose ``__init__`` it runs) too. On it, per row of the table of
docs/internals.md (parsed from the document itself, so that the table is the one
statement of the layering):

- no module imports in a circle (a strongly connected component of more than one module,
  or a module importing itself);
- no module imports one of another row that its row's "may import" cell does not name.

The checker is itself checked on planted packages with a circle and a forbidden import.

The physics packages (``solver.dem``, ``solver.grid``, ``solver.fluid``, and the coupling of
two of them, ``solver.coupling``, its concurrent layout included) never import the
validation cases (``solver.validation``, ``solver.studies``), the case layer, the CLI or
mpi4py: MPI lives in ``solver.parallel`` and
the entry points, and a physics module must be importable (and testable) without either.
The segregation diagnostics (``solver.diagnostics``) follow the same rule, and import
neither matplotlib nor ``solver.plot``.
"""

from __future__ import annotations

import ast
import functools
import re
import subprocess
import sys
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "solver"
BASE = ROOT.parent
DOC = BASE / "docs" / "internals.md"
TOP = ("solver", "service")            # the top-level packages whose imports are checked
PHYSICS = ("dem", "grid", "fluid", "coupling", "diagnostics")
FORBIDDEN = ("mpi4py", "solver.validation", "solver.studies", "solver.cases", "solver.cli",
             "solver.sweep", "service", "matplotlib", "solver.plot")


@functools.cache
def _source(path: Path) -> tuple[str, ast.Module]:
    """The text of ``path`` and its syntax tree (parsed once for every test here)."""
    text = path.read_text()
    return text, ast.parse(text, filename=str(path))


def _statements(node: ast.AST):
    """Every statement below ``node``, at any depth (an import is a statement, so the
    expressions, most of the tree, need no visit)."""
    for child in ast.iter_child_nodes(node):
        if isinstance(child, ast.stmt | ast.excepthandler | ast.match_case):
            yield child
            yield from _statements(child)


def _imports(path: Path) -> list[str]:
    names = []
    for node in _statements(_source(path)[1]):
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


# ------------------------------------------------------------- the import graph
def find_modules(base: Path, top: tuple[str, ...]) -> dict[str, tuple[Path, bool]]:
    """Dotted module name -> (its file, whether it is a package's ``__init__``) for every
    ``.py`` file under ``base/<top>``."""
    found = {}
    for package in top:
        for path in sorted((base / package).rglob("*.py")):
            parts = list(path.relative_to(base).with_suffix("").parts)
            is_package = parts[-1] == "__init__"
            found[".".join(parts[:-1] if is_package else parts)] = (path, is_package)
    return found


def ancestors(module: str) -> list[str]:
    """The packages above ``module``: ``a.b.c`` -> ``a``, ``a.b``."""
    parts = module.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts))]


def _imported(path: Path, name: str, is_package: bool):
    """(dotted name, is a ``from`` import, imported names, line) of every import in the
    module ``name`` at ``path``, relative ones made absolute;
    ``importlib.import_module("...")`` with a literal name counts as an ``import``."""
    package = name if is_package else name.rpartition(".")[0]
    text, tree = _source(path)
    nodes = ast.walk(tree) if "import_module(" in text else _statements(tree)
    for node in nodes:
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, False, (), node.lineno
        elif isinstance(node, ast.ImportFrom):
            module = node.module or ""
            if node.level:
                parts = package.split(".")
                parts = parts[:len(parts) - node.level + 1]
                module = ".".join([*parts, module] if module else parts)
            yield module, True, tuple(a.name for a in node.names), node.lineno
        elif (isinstance(node, ast.Call) and node.args
              and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)
              and getattr(node.func, "attr", getattr(node.func, "id", None)) == "import_module"):
            yield node.args[0].value, False, (), node.lineno


@dataclass(frozen=True)
class Site:
    """Where an import is: its file and line; ``via`` the module whose import runs this
    package's ``__init__`` (None for the module imported by name)."""

    path: str
    line: int
    via: str | None = None

    def __str__(self) -> str:
        where = f"{self.path}:{self.line}"
        return where if self.via is None else f"{where}, via {self.via}"


@functools.cache
def import_graph(base: Path, top: tuple[str, ...] = TOP
                 ) -> tuple[dict[str, dict[str, list[Site]]], list[str]]:
    """The module import graph of ``base/<top>``: module -> {imported module: where it is
    imported}, and the imports of a ``top`` package that name no module found there.

    ``from p import m`` of a module ``m`` imports ``p.m`` (and ``p`` only for a name of
    ``p``'s own); importing ``a.b.c`` also runs the packages ``a`` and ``a.b``, but those
    above the importer itself have run already and are left out.
    """
    modules = find_modules(base, top)
    graph: dict[str, dict[str, list[Site]]] = {}
    unresolved = []
    for name, (path, is_package) in modules.items():
        edges = graph[name] = {}
        for module, is_from, names, line in _imported(path, name, is_package):
            if module.split(".")[0] not in top:
                continue                # the standard library and third-party packages
            where = str(path.relative_to(base))
            if module not in modules:
                unresolved.append(f"{where}:{line}: {module}")
                continue
            subs = [f"{module}.{n}" for n in names if f"{module}.{n}" in modules]
            targets = subs if is_from and len(subs) == len(names) else [module, *subs]
            for target in targets:
                edges.setdefault(target, []).append(Site(where, line))
                for package in ancestors(target):
                    if package != name and package not in ancestors(name):
                        edges.setdefault(package, []).append(Site(where, line, target))
    return graph, unresolved


def import_cycles(graph: dict[str, dict[str, list[Site]]]) -> list[list[str]]:
    """One closed path ``[a, b, ..., a]`` through each circle of ``graph``: each strongly
    connected component of more than one module, and each module importing itself."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    components = []

    def connect(v: str) -> None:           # Tarjan's algorithm
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                connect(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while not component or component[-1] != v:
                component.append(stack.pop())
            components.append(set(component))

    for v in sorted(graph):
        if v not in index:
            connect(v)
    cycles = []
    for component in components:
        start = min(component)
        if len(component) == 1 and start not in graph[start]:
            continue
        came = {}                            # the shortest way from start back to start
        queue = deque([start])
        while start not in came:
            v = queue.popleft()
            for w in sorted(graph[v]):
                if w in component and w not in came:
                    came[w] = v
                    queue.append(w)
        path = [start]
        while len(path) == 1 or path[-1] != start:
            path.append(came[path[-1]])
        cycles.append(path[::-1])
    return sorted(cycles)


def describe_cycle(path: list[str], graph: dict[str, dict[str, list[Site]]]) -> str:
    """``a → b (where a first imports b) → a (where b first imports a)``."""
    return path[0] + "".join(f" → {b} ({graph[a][b][0]})"
                             for a, b in zip(path, path[1:], strict=False))


# ------------------------------------------------------------- the table
@dataclass(frozen=True)
class Row:
    """One row of the layering table: its cell, the module it names (a package also owns
    everything below it) and the modules of the rows it may import."""

    key: str
    module: str
    package: bool
    may: frozenset[str]

    def owns(self, module: str) -> bool:
        return module == self.module or (self.package and module.startswith(self.module + "."))


NOTHING = "nothing of segsim"


def _table(text: str) -> list[list[str]]:
    """The cells of the rows of the table whose header has "package / module" and "may
    import": [(package / module, may import), ...]."""
    lines = text.splitlines()
    for i, line in enumerate(lines):
        header = [c.strip() for c in line.strip().strip("|").split("|")]
        if line.startswith("|") and "package / module" in header and "may import" in header:
            key, may = header.index("package / module"), header.index("may import")
            rows = []
            for row in lines[i + 2:]:
                if not row.startswith("|"):
                    break
                cells = [c.strip() for c in row.strip().strip("|").split("|")]
                rows.append([cells[key], cells[may]])
            return rows
    raise ValueError("no table with the columns 'package / module' and 'may import'")


def table_keys(text: str) -> list[str]:
    """The "package / module" cells of the table, unparsed."""
    return [key for key, _ in _table(text)]


def parse_layering(text: str) -> list[Row]:
    """The rows of the layering table in ``text`` (docs/internals.md's format).

    A key is one path in backquotes: ``pkg/dir/`` (a package), ``pkg/mod.py`` or
    ``pkg/__init__.py`` (that module alone). A "may import" cell is "nothing of segsim" or a
    comma-separated list of rows in backquotes, each by its dotted module or that without
    its top-level package; remarks in parentheses and third-party names after a ``;`` are
    left out. Raises ValueError on a cell of any other form or naming no row.
    """
    cells = _table(text)
    keyed = []
    for key, may in cells:
        m = re.fullmatch(r"`((?:\w+/)*(?:\w+\.py|\w+/))`", key)
        if not m:
            raise ValueError(f"table key {key!r} is not one `path/` or `path.py`")
        path = m[1]
        package = path.endswith("/")
        parts = path.rstrip("/").removesuffix(".py").split("/")
        if parts[-1] == "__init__":
            parts = parts[:-1]
        keyed.append((key, ".".join(parts), package, may))
    names: dict[str, str] = {}
    for _, module, _, _ in keyed:
        short = module.partition(".")[2]
        for name in {module, short} - {""}:
            if names.setdefault(name, module) != module:
                raise ValueError(f"the table name {name!r} is ambiguous")
    rows = []
    for key, module, package, may in keyed:
        listed = re.sub(r"\([^()]*\)", "", may).partition(";")[0].strip()
        allowed = set()
        if listed != NOTHING:
            for item in listed.split(","):
                m = re.fullmatch(r"`([\w.]+)`", item.strip())
                if not m:
                    raise ValueError(f"{key}: the may-import cell {may!r} is neither "
                                     f"{NOTHING!r} nor a list of `rows` (at {item.strip()!r})")
                if m[1] not in names:
                    raise ValueError(f"{key}: {m[1]!r} in {may!r} is no row of the table")
                allowed.add(names[m[1]])
        rows.append(Row(key, module, package, frozenset(allowed)))
    return rows


def owner(module: str, rows: list[Row]) -> Row | None:
    """The row of ``module``: the one with the longest path that owns it."""
    owning = [r for r in rows if r.owns(module)]
    return max(owning, key=lambda r: len(r.module)) if owning else None


def layering_violations(graph: dict[str, dict[str, list[Site]]], rows: list[Row],
                        packages: set[str]) -> list[str]:
    """Every import in ``graph`` of a module of another row than its importer's that the
    importer's row may not import, with the lines that import it. ``packages``: the
    modules that are packages' ``__init__``; one may be imported where a module inside it
    may (it has run then), and one run by the import of a module inside it is that
    module's import."""
    found = []
    for src in sorted(graph):
        row = owner(src, rows)
        if row is None:
            continue                      # reported by test_every_module_has_a_row
        for dst, sites in sorted(graph[src].items()):
            target = owner(dst, rows)
            named = [s for s in sites if s.via is None]
            if (not named or target is None or target is row or target.module in row.may
                    or dst in packages and any(m.startswith(dst + ".") for m in row.may)):
                continue
            lines = ",".join(str(s.line) for s in named)
            found.append(f"{named[0].path}:{lines}: {src} imports {dst}, but {target.key} "
                         f"is not in the may-import cell of {row.key}")
    return found


def _findings_of(key: str) -> tuple[list[str], list[str]]:
    """The circles through a module of the row ``key`` and the row's forbidden imports."""
    rows = parse_layering(DOC.read_text())
    row = next(r for r in rows if r.key == key)
    graph, _ = import_graph(BASE)
    circles = [describe_cycle(c, graph) for c in import_cycles(graph)
               if any(owner(m, rows) is row for m in c)]
    packages = {m for m, (_, is_package) in find_modules(BASE, TOP).items() if is_package}
    own = {m: edges for m, edges in graph.items() if owner(m, rows) is row}
    return circles, layering_violations(own, rows, packages)


ROWS = table_keys(DOC.read_text())


def test_the_graph_sees_every_kind_of_import():
    """On the real source: a lazy import, a TYPE_CHECKING import, a package run by the
    import of its module, and ``from package import module``."""
    graph, _ = import_graph(BASE)
    assert "solver.plot" in graph["solver.cli"]                    # lazy, in cmd_plot
    assert "solver.dem.system" in graph["solver.coupling.sides"]     # under TYPE_CHECKING
    assert graph["service.jobs"]["solver.sweep"][0].via is None     # from solver.sweep import
    assert graph["service.models"]["solver.cases"][0].via == "solver.cases.schema"  # its __init__
    assert "solver.reference" in graph["solver.grid.pipe"]       # from solver import reference
    assert "solver" not in graph["solver.grid.pipe"]             # has run before grid.pipe
    assert "solver.sweep" not in graph["solver.sweep.runner"]    # from solver.sweep import store


def test_every_import_names_a_module():
    _, unresolved = import_graph(BASE)
    assert not unresolved, unresolved


def test_every_module_has_a_row_and_every_row_a_module():
    rows = parse_layering(DOC.read_text())
    modules = find_modules(BASE, TOP)
    homeless = [m for m in modules if owner(m, rows) is None]
    empty = [r.key for r in rows if not any(r.owns(m) for m in modules)]
    assert not homeless, f"modules without a row in docs/internals.md: {homeless}"
    assert not empty, f"rows of docs/internals.md without a module: {empty}"


@pytest.mark.parametrize("key", ROWS, ids=lambda key: key.strip("`"))
def test_no_import_circles(key):
    circles, _ = _findings_of(key)
    assert not circles, "import circles:\n" + "\n".join(circles)


@pytest.mark.parametrize("key", ROWS, ids=lambda key: key.strip("`"))
def test_imports_follow_the_table(key):
    _, bad = _findings_of(key)
    assert not bad, "imports against docs/internals.md:\n" + "\n".join(bad)


# ------------------------------------------------------------- the checker checked
PLANTED = {
    "plant/__init__.py": "",
    "plant/low/__init__.py": "",
    # a circle through a lazy, relative import
    "plant/low/a.py": "import plant.low.b\n",
    "plant/low/b.py": "def f():\n    from . import a\n",
    # a circle through a TYPE_CHECKING import
    "plant/low/c.py": ("from typing import TYPE_CHECKING\n\nif TYPE_CHECKING:\n"
                       "    from plant.low.d import D\n"),
    "plant/low/d.py": "from .c import C\nD = C\n",
    # a module importing itself
    "plant/low/e.py": "from plant.low import e\n",
    # a circle only through a package's __init__: other -> pkg (run by pkg.n) -> pkg.m
    "plant/low/other.py": "from plant.low.pkg.n import N\n",
    "plant/low/pkg/__init__.py": "from plant.low.pkg import m\n",
    "plant/low/pkg/m.py": "import importlib\nimportlib.import_module('plant.low.other')\n",
    "plant/low/pkg/n.py": "N = 1\n",
    # no circle: x imports a, which does not import x
    "plant/high/__init__.py": "",
    "plant/high/x.py": "import plant\nfrom plant.low.a import y\n",
    # the forbidden import, lazily
    "plant/low/f.py": "import os\n\n\ndef g():\n    import plant.high.x\n",
}
PLANTED_DOC = """
| package / module | owns | may import |
|---|---|---|
| `plant/__init__.py` | the root | nothing of segsim |
| `plant/low/` | the bottom | nothing of segsim |
| `plant/high/` | the top | `low` (a remark); numpy |
"""


@pytest.fixture
def planted(tmp_path):
    for name, text in PLANTED.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    return tmp_path


def test_the_checker_reports_a_planted_circle(planted):
    graph, unresolved = import_graph(planted, ("plant",))
    assert not unresolved
    cycles = import_cycles(graph)
    assert {frozenset(c) for c in cycles} == {
        frozenset({"plant.low.a", "plant.low.b"}),
        frozenset({"plant.low.c", "plant.low.d"}),
        frozenset({"plant.low.e"}),
        frozenset({"plant.low.other", "plant.low.pkg", "plant.low.pkg.m"})}
    assert ["plant.low.e", "plant.low.e"] in cycles
    lazy = next(c for c in cycles if "plant.low.b" in c)
    assert "plant/low/b.py:2" in describe_cycle(lazy, graph)


def test_the_checker_reports_a_planted_forbidden_import(planted):
    graph, _ = import_graph(planted, ("plant",))
    rows = parse_layering(PLANTED_DOC)
    assert [r.may for r in rows] == [frozenset(), frozenset(), frozenset({"plant.low"})]
    packages = {m for m, (_, p) in find_modules(planted, ("plant",)).items() if p}
    bad = layering_violations(graph, rows, packages)
    assert bad == ["plant/low/f.py:5: plant.low.f imports plant.high.x, but `plant/high/` "
                   "is not in the may-import cell of `plant/low/`"]


@pytest.mark.parametrize("cell", ["everything above", "the physics packages", "—",
                                  "`low` and `high`", "`nowhere`"])
def test_a_cell_that_is_no_list_of_rows_is_refused(cell):
    with pytest.raises(ValueError):
        parse_layering(PLANTED_DOC.replace("`low` (a remark); numpy", cell))
