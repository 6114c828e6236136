"""The package's own imports (issue 13, STYLE.md): no module imports another module's
private name, and nothing imports in a circle, not even through a lazy import inside a
function. Imports under ``TYPE_CHECKING`` never run and are left out of the graph."""

from __future__ import annotations

import ast
import importlib.machinery
import importlib.util
from pathlib import Path

import pytest

import jbr

ROOT = Path(jbr.__file__).resolve().parent.parent  # the folder holding jbr/


def _modules() -> dict[str, tuple[Path, bool]]:
    out = {}
    for p in (ROOT / "jbr").rglob("*.py"):
        parts = list(p.relative_to(ROOT).with_suffix("").parts)
        is_pkg = parts[-1] == "__init__"
        out[".".join(parts[:-1] if is_pkg else parts)] = (p, is_pkg)
    return out


def _compiled(name: str) -> bool:
    """Whether ``name`` is an extension module. Asked of the import system, not of the
    folder: an editable install keeps ``_core`` in site-packages, not beside the
    sources."""
    try:
        spec = importlib.util.find_spec(name)
    except ModuleNotFoundError:
        return False
    origin = spec.origin if spec else None
    return bool(origin) and origin.endswith(tuple(importlib.machinery.EXTENSION_SUFFIXES))


def _type_checking_only(node: ast.AST, parents: dict[ast.AST, ast.AST]) -> bool:
    while node in parents:
        node = parents[node]
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            return True
    return False


def _imports() -> tuple[dict[str, set[str]], list[str]]:
    """(module -> jbr modules it imports, private names imported across modules)."""
    mods = _modules()
    graph: dict[str, set[str]] = {m: set() for m in mods}
    private = []
    for mod, (path, is_pkg) in mods.items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        parents = {c: n for n in ast.walk(tree) for c in ast.iter_child_nodes(n)}
        for node in ast.walk(tree):
            if not isinstance(node, ast.ImportFrom) or _type_checking_only(node, parents):
                continue
            if node.level:
                base = mod.split(".") if is_pkg else mod.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            elif (node.module or "").split(".")[0] == "jbr":
                target = node.module
            else:
                continue
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                if sub in mods:  # from . import module
                    graph[mod].add(sub)
                elif _compiled(sub):  # a leaf (_core): imports nothing of jbr
                    continue
                elif target in mods:
                    graph[mod].add(target)
                    name = alias.name
                    if name.startswith("_") and not name.startswith("__") and target != mod:
                        private.append(f"{mod}:{node.lineno} imports {target}.{name}")
        for node in ast.walk(tree):
            if isinstance(node, ast.Import) and not _type_checking_only(node, parents):
                graph[mod].update(a.name for a in node.names if a.name in mods)
    return graph, private


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v] - {v}:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return out


@pytest.fixture(scope="module")
def imports() -> tuple[dict[str, set[str]], list[str]]:
    return _imports()


def test_no_private_names_across_modules(imports):
    assert imports[1] == []


def test_no_import_cycles(imports):
    graph = imports[0]
    assert len(graph) > 40 and "jbr._video" in graph["jbr.measure.video"]  # it sees imports
    assert _cycles(graph) == []


def test_the_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_importing_jbr_leaves_the_heavy_libraries_for_when_they_are_used():
    """``import jbr`` does not load scipy.signal, scipy.stats, scipy.optimize, matplotlib,
    pandas, xarray, dask or OpenCV (scipy.signal alone was 2.4 s of its 3.1 s): each is
    imported by the function that needs it. Checked in a fresh interpreter, whose
    modules this test session's imports cannot have loaded already."""
    import subprocess
    import sys

    heavy = ("scipy.signal", "scipy.stats", "scipy.optimize", "matplotlib", "pandas",
             "xarray", "dask", "cv2")
    code = f"import sys, jbr; print(' '.join(m for m in {heavy!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True).stdout.split()
    assert out == [], f"import jbr loads {out}"
