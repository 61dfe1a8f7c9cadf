"""What ``pip install .`` ships: every package, and a dependency for every import of the core."""

from __future__ import annotations

import ast
import re
import sys
import tomllib
from importlib import metadata
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "jointshield"
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
#: Import names that ``importlib.metadata`` cannot map: the cmeel wheels install under ``cmeel.prefix``.
CMEEL = {"pinocchio": "pin"}
#: Import names that several distributions install into (mujoco 4 ships ``mujoco-core`` and
#: ``mujoco-studio`` inside ``mujoco/``), mapped to the one the requirements name.
SPLIT = {"mujoco": "mujoco"}
#: Import names of the hardware extra, mapped whether or not it is installed.
HARDWARE_IMPORTS = {"pylibfranka": "pylibfranka", "rtde_control": "ur-rtde", "rtde_receive": "ur-rtde"}
#: The modules that import the hardware extra's libraries (lazily, when an adapter starts).
ADAPTERS = {PACKAGE / "hardware" / "franka.py", PACKAGE / "hardware" / "ur.py"}
#: The TSID worker runs in the TSID environment (jointshield.bench.tsid_env), not in this one.
TSID_WORKER = PACKAGE / "bench" / "tsid_worker.py"


def _name(requirement: str) -> str:
    """The normalised distribution name of a requirement string (``"pin>=3.0"`` -> ``"pin"``)."""
    return re.sub(r"[-_.]+", "-", re.split(r"[<>=!~;\[ ]", requirement, maxsplit=1)[0]).lower()


def _imports(path: Path) -> set[str]:
    """Top-level names of the absolute imports in a source file, at any depth (lazy imports too)."""
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.add(node.module.split(".")[0])
    return out


def _third_party(paths: list[Path]) -> dict[str, set[str]]:
    """Distribution names -> the files that import them, for imports outside the standard library."""
    dists = metadata.packages_distributions()
    found: dict[str, set[str]] = {}
    for path in paths:
        for top in _imports(path) - set(sys.stdlib_module_names) - {"jointshield", "__future__"}:
            known = CMEEL.get(top) or HARDWARE_IMPORTS.get(top) or SPLIT.get(top)
            for dist in [known] if known else dists.get(top, [top]):
                found.setdefault(_name(dist), set()).add(str(path.relative_to(ROOT)))
    return found


def test_every_package_is_shipped() -> None:
    shipped = set(PYPROJECT["tool"]["setuptools"]["packages"])
    packages = {
        ".".join(init.parent.relative_to(ROOT).parts)
        for init in PACKAGE.rglob("__init__.py")
        if "robots" not in init.parts
    }
    assert packages - shipped == set(), "packages missing from [tool.setuptools] packages in pyproject.toml"


def test_every_import_of_the_core_is_a_dependency() -> None:
    deps = {_name(r) for r in PYPROJECT["project"]["dependencies"]}
    core = [p for p in PACKAGE.rglob("*.py") if "bench" not in p.relative_to(PACKAGE).parts and p not in ADAPTERS]
    # the runtime dependencies of a dependency count too (meshcat brings umsgpack)
    indirect = {_name(r) for d in deps for r in (metadata.requires(d) or []) if "extra ==" not in r}
    missing = {d: sorted(f) for d, f in _third_party(core).items() if d not in deps | indirect}
    assert missing == {}, "imported by the core but not in [project] dependencies"


def test_the_benchmark_needs_only_its_extra() -> None:
    allowed = {
        _name(r)
        for r in [*PYPROJECT["project"]["dependencies"], *PYPROJECT["project"]["optional-dependencies"]["bench"]]
    }
    bench = sorted(p for p in (PACKAGE / "bench").rglob("*.py") if p != TSID_WORKER)
    missing = {d: sorted(f) for d, f in _third_party(bench).items() if d not in allowed}
    assert missing == {}


def test_the_tsid_worker_needs_only_the_tsid_environment() -> None:
    from jointshield.bench.tsid_env import REQUIREMENTS, TSID

    imports = _imports(TSID_WORKER) - set(sys.stdlib_module_names) - {"__future__"}
    assert imports == {"numpy", "pinocchio", "tsid"}  # not jointshield: the environment does not have it
    installed = {_name(r) for r in [*REQUIREMENTS, TSID]}
    assert {"pin", "tsid"} <= installed  # numpy comes with pin


def test_the_hardware_adapters_need_only_their_extra() -> None:
    allowed = {
        _name(r)
        for r in [*PYPROJECT["project"]["dependencies"], *PYPROJECT["project"]["optional-dependencies"]["hardware"]]
    }
    found = _third_party(sorted(ADAPTERS))
    assert {"pylibfranka", "ur-rtde"} <= set(found), "the adapters no longer import their libraries"
    missing = {d: sorted(f) for d, f in found.items() if d not in allowed}
    assert missing == {}


@pytest.mark.parametrize("extra", ["test", "dev", "bench", "hardware"])
def test_extras_exist(extra: str) -> None:
    assert extra in PYPROJECT["project"]["optional-dependencies"]
