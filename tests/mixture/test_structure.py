"""The layout of flowahead.mixture, read from its source (AST): what may import what.

The estimator (igmm.py) holds the state and calls helpers that take a ComponentStore and
plain values; so no helper imports igmm, none reaches the estimator's private attributes,
the modules import each other without a circle, and the package needs nothing of flowahead
beyond flowahead.errors and flowahead.files.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import flowahead.mixture

PACKAGE = "flowahead.mixture"
ROOT = Path(flowahead.mixture.__file__).parent
ESTIMATOR = f"{PACKAGE}.igmm"
ALLOWED_OUTSIDE = {"flowahead.errors", "flowahead.files"}
MODULES = {
    (PACKAGE if path.stem == "__init__" else f"{PACKAGE}.{path.stem}"): path
    for path in sorted(ROOT.glob("*.py"))
}


def _tree(module: str) -> ast.Module:
    return ast.parse(MODULES[module].read_text(), filename=str(MODULES[module]))


def _imports(module: str) -> set[str]:
    """Every module ``module`` imports, anywhere in its source (TYPE_CHECKING blocks and
    function bodies included); ``from P import name`` counts as P.name when that is a
    module of the package, else as P."""
    package = PACKAGE if module == PACKAGE else module.rsplit(".", 1)[0]
    found: set[str] = set()
    for node in ast.walk(_tree(module)):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: from . import x, from .x import y
                parent = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                base = f"{parent}.{base}" if base else parent
            for alias in node.names:
                found.add(f"{base}.{alias.name}" if f"{base}.{alias.name}" in MODULES else base)
    return found


def _estimator_private_attributes() -> set[str]:
    """Names ``self._x`` that IncrementalGMM assigns."""
    (cls,) = (
        n
        for n in _tree(ESTIMATOR).body
        if isinstance(n, ast.ClassDef) and n.name == "IncrementalGMM"
    )
    return {
        target.attr
        for node in ast.walk(cls)
        if isinstance(node, ast.Assign | ast.AnnAssign)
        for target in (node.targets if isinstance(node, ast.Assign) else [node.target])
        if isinstance(target, ast.Attribute)
        and isinstance(target.value, ast.Name)
        and target.value.id == "self"
        and target.attr.startswith("_")
    }


HELPERS = sorted(set(MODULES) - {PACKAGE, ESTIMATOR})


def test_the_package_has_the_expected_modules():
    assert {ESTIMATOR, f"{PACKAGE}.store", f"{PACKAGE}.persistence"} <= set(MODULES)
    assert len(HELPERS) >= 7


@pytest.mark.parametrize("module", HELPERS)
def test_helpers_do_not_import_the_estimator(module):
    imported = _imports(module)
    assert ESTIMATOR not in imported
    assert PACKAGE not in imported  # the package's __init__ imports the estimator


@pytest.mark.parametrize("module", sorted(MODULES))
def test_mixture_imports_nothing_of_flowahead_but_itself_errors_and_files(module):
    outside = {
        name
        for name in _imports(module)
        if name.split(".")[0] == "flowahead"
        and name != PACKAGE
        and not name.startswith(f"{PACKAGE}.")
        and name not in ALLOWED_OUTSIDE
    }
    assert outside == set()


@pytest.mark.parametrize("module", HELPERS)
def test_helpers_do_not_reach_the_estimators_private_state(module):
    private = _estimator_private_attributes()
    assert {"_store", "_tick", "_next_id"} <= private
    used = {n.attr for n in ast.walk(_tree(module)) if isinstance(n, ast.Attribute)}
    assert used & private == set()


def test_the_modules_import_each_other_without_a_circle():
    graph = {m: {i for i in _imports(m) if i in MODULES and i != m} for m in MODULES}
    done: set[str] = set()

    def visit(module: str, path: tuple[str, ...]) -> None:
        assert module not in path, f"import circle: {' -> '.join((*path, module))}"
        if module in done:
            return
        for other in graph[module]:
            visit(other, (*path, module))
        done.add(module)

    for module in graph:
        visit(module, ())
