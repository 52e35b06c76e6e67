"""The package layout: imports point down (robots -> kinematics -> casnet_warp -> analysis ->
experiments), with no import cycle among modules.

Imports are read from the source (``ast``), at any depth: an import inside a function is still
a dependency, so hiding a cycle in a function does not make it go away.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("robots", "kinematics", "casnet_warp", "analysis", "experiments")
#: Modules of casnet_warp that may reach the layers above it: the command line owns the
#: studies and the report.
CLI = ("casnet_warp.cli", "casnet_warp.commands")
#: Cycles known and not yet broken (none): any cycle not listed fails the test.
PENDING_CYCLES: list[list[str]] = []


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


def _imports(path: Path, name: str, modules: dict[str, Path]) -> set[str]:
    """Project modules that ``name`` (at ``path``) imports, anywhere in its source."""
    tree = ast.parse(path.read_text(), filename=str(path))
    is_pkg = path.name == "__init__.py"
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = name.split(".") if is_pkg else name.split(".")[:-1]
                anchor = anchor[: len(anchor) - (node.level - 1)]
                base = ".".join(anchor + ([base] if base else []))
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base
                       for a in node.names]
        else:
            continue
        for t in targets:
            while t and t not in modules:  # `import a.b.c` of a name inside a module
                t = t.rpartition(".")[0]
            if t and t != name:
                found.add(t)
    return found


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    modules = _modules()
    return {m: _imports(p, m, modules) for m, p in modules.items()}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def _is_package_of(a: str, b: str) -> bool:
    return b.startswith(a + ".")


def test_no_import_cycles(graph):
    # A package's __init__ that re-exports its submodules is imported with them; an edge from
    # a package to its own submodule is not a cycle by itself, so it is left out.
    g = {m: {t for t in ts if not _is_package_of(m, t)} for m, ts in graph.items()}
    assert [c for c in _cycles(g) if c not in PENDING_CYCLES] == []


def _layer(module: str) -> int:
    return PACKAGES.index(module.split(".")[0])


def test_imports_point_down(graph):
    up = []
    for m, targets in graph.items():
        for t in targets:
            if _layer(t) <= _layer(m):
                continue
            if any(m == c or m.startswith(c + ".") for c in CLI):
                continue  # the command line may run studies and write reports
            up.append(f"{m} -> {t}")
    assert up == []


def _map_rows() -> list[str]:
    """The rows of the "Where things live" table in docs/CONTRIBUTING.md."""
    text = (ROOT / "docs" / "CONTRIBUTING.md").read_text()
    table = text[text.index("## Where things live"):]
    table = table[: table.index("\n\n", table.index("| concept |"))]
    return [ln for ln in table.splitlines() if ln.startswith("|")]


def _named_paths(row: str, files: set[str]) -> tuple[set[str], list[str]]:
    """The files and folders a map row names, and the names that match nothing.

    A name with a folder in it (``sim/warp_batch.py``) is the one file whose path ends with it;
    a bare file name (``sac.py``) is read in the folder the row named last
    (``casnet_warp/algos/ppo.py``, ``sac.py``), as a reader reads the row."""
    import re

    found, missing = set(), []
    folder = ""
    for t in re.findall(r"`([^`\s]+)`", row):
        if not t.endswith((".py", "/")):
            continue
        name = t.rstrip("/")
        if "/" not in name and folder and f"{folder}/{name}" in files:
            hits = {f"{folder}/{name}"}
        else:
            hits = {f for f in files if f == name or f.endswith("/" + name)}
        if not hits:
            missing.append(t)
            continue
        found |= hits
        if len(hits) == 1:
            (hit,) = hits
            folder = hit if t.endswith("/") else hit.rpartition("/")[0]
    return found, missing


def _tree_files() -> set[str]:
    return {p.relative_to(ROOT).as_posix() for p in ROOT.rglob("*")
            if ".git" not in p.parts and "__pycache__" not in p.parts}


def test_where_things_live_names_files_that_exist():
    """Every file or folder the map in docs/CONTRIBUTING.md names exists in the tree."""
    files = _tree_files()
    rows = _map_rows()
    missing = [t for row in rows for t in _named_paths(row, files)[1]]
    assert sum(len(_named_paths(row, files)[0]) for row in rows) > 30
    assert missing == []


def test_where_things_live_names_every_module():
    """Every module of the packages has its row in the map (package ``__init__`` files only
    where they hold code a row is about), so a new module cannot go unmapped."""
    files = _tree_files()
    named: set[str] = set()
    for row in _map_rows():
        named |= _named_paths(row, files)[0]
    modules = sorted(p.relative_to(ROOT).as_posix() for pkg in PACKAGES
                     for p in (ROOT / pkg).rglob("*.py") if p.name != "__init__.py")
    assert [m for m in modules if m not in named] == []
