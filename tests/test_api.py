"""The public API: every exported name imports, and ``__all__`` is sorted."""

from __future__ import annotations

import importlib

import pytest

import jointshield as js


@pytest.mark.parametrize("name", js.__all__)
def test_every_public_name_imports(name: str) -> None:
    module = importlib.import_module("jointshield")
    assert getattr(module, name) is not None
    ns: dict[str, object] = {}
    exec(f"from jointshield import {name}", ns)  # noqa: S102 - the import statement is what is tested
    assert ns[name] is getattr(js, name)


def test_all_is_sorted_and_unique() -> None:
    assert list(js.__all__) == sorted(js.__all__)
    assert len(set(js.__all__)) == len(js.__all__)


def test_submodule_all_names_exist() -> None:
    for mod in ("barriers", "controllers", "errors", "robot", "shield", "simulation", "trajectory"):
        module = importlib.import_module(f"jointshield.{mod}")
        for name in getattr(module, "__all__", []):
            assert hasattr(module, name), f"jointshield.{mod}.__all__ lists missing {name!r}"


def test_version() -> None:
    assert isinstance(js.__version__, str) and js.__version__.count(".") == 2
