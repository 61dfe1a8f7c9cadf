"""The package's structure: public names, no reads of another module's private names, short
functions in the core.
"""

from __future__ import annotations

import ast
import importlib
import pkgutil
from pathlib import Path

import pytest

import jointshield

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "jointshield"
SOURCES = sorted([*PACKAGE.rglob("*.py"), *(ROOT / "tests").glob("*.py"), *(ROOT / "examples").rglob("*.py")])
#: The core: every module of the package but the benchmark.
CORE = [p for p in sorted(PACKAGE.rglob("*.py")) if "bench" not in p.relative_to(PACKAGE).parts]
#: Packages that only group modules and export nothing of their own.
NO_NAMES = {"jointshield.bench", "jointshield.robots"}
#: Longest function body allowed in the core [lines of code, the docstring not counted].
MAX_FUNCTION_LINES = 80


def _modules() -> list[str]:
    names = ["jointshield"]
    for info in pkgutil.walk_packages(jointshield.__path__, "jointshield."):
        if info.name.endswith("__main__") or info.name in NO_NAMES:
            continue
        names.append(info.name)
    return names


def _private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def private_reads(source: str) -> list[str]:
    """The places in ``source`` that read a private name another module defines: an import of a
    ``_name``, or an attribute ``x._name`` (``x`` not ``self``/``cls``) that this source does
    not itself define.
    """
    tree = ast.parse(source)
    defined: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            defined.add(node.name)
        elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store):
            defined.add(node.attr)
        elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            defined.add(node.id)
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            found += [f"line {node.lineno}: from {node.module} import {a.name}" for a in node.names if _private(a.name)]
        elif isinstance(node, ast.Attribute) and _private(node.attr) and node.attr not in defined:
            if not (isinstance(node.value, ast.Name) and node.value.id in ("self", "cls")):
                found.append(f"line {node.lineno}: {ast.unparse(node)}")
    return found


def long_functions(source: str, limit: int) -> list[str]:
    """Functions of ``source`` whose body, without its docstring, is longer than ``limit`` lines."""
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            first = node.body[0]
            docstring = isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant)
            start = first.end_lineno + 1 if docstring and len(node.body) > 1 and first.end_lineno else first.lineno
            length = (node.end_lineno or node.lineno) - start + 1
            if length > limit:
                out.append(f"{node.name} ({length} lines)")
    return out


@pytest.mark.parametrize("module", _modules())
def test_every_module_lists_its_public_names_sorted(module: str) -> None:
    mod = importlib.import_module(module)
    names = getattr(mod, "__all__", None)
    assert names is not None, f"{module} has no __all__"
    assert list(names) == sorted(names), f"{module}.__all__ is not sorted"
    missing = [n for n in names if not hasattr(mod, n)]
    assert not missing, f"{module}.__all__ lists names it does not define: {missing}"


def test_the_private_read_check_finds_what_it_looks_for() -> None:
    source = "from m import _hidden\nimport m\nx = m._helper\nclass A:\n    def f(self):\n        return self._mine\n"
    assert private_reads(source) == ["line 1: from m import _hidden", "line 3: m._helper"]
    assert private_reads("def _helper(): ...\nimport m\nx = m._helper\n") == []


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_module_reads_another_modules_private_names(path: Path) -> None:
    assert private_reads(path.read_text()) == [], f"{path.relative_to(ROOT)} reads private names"


def test_the_length_check_skips_docstrings() -> None:
    body = "\n".join(f"    x{i} = {i}" for i in range(5))
    assert long_functions(f'def f():\n    """Doc.\n\n    More.\n    """\n{body}\n', 5) == []
    assert long_functions(f"def f():\n    y = 0\n{body}\n", 5) == ["f (6 lines)"]


@pytest.mark.parametrize("path", CORE, ids=lambda p: str(p.relative_to(ROOT)))
def test_core_functions_are_short(path: Path) -> None:
    assert long_functions(path.read_text(), MAX_FUNCTION_LINES) == []
