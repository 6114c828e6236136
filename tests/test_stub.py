"""The _core.pyi stub names exactly what the compiled module exports."""

import ast
from pathlib import Path

import jbr
from jbr import _core


def stub_names() -> set[str]:
    tree = ast.parse((Path(jbr.__file__).parent / "_core.pyi").read_text())
    names = set()
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            names.add(node.target.id)
    return names


def test_stub_matches_module():
    public = {n for n in dir(_core) if not n.startswith("_")} | {"__version__"}
    assert stub_names() == public


def test_package_exports():
    for name in jbr.__all__:
        assert hasattr(jbr, name), name
    assert jbr.__version__ == _core.__version__
