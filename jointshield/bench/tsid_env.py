"""The separate Python environment in which the benchmark's TSID baseline runs.

``python -m jointshield.bench.tsid_env [PATH] [--force] [--jobs N]`` creates it (default
:func:`tsid_env_path`) and checks that TSID loads a model in it.

Why a separate environment: the ``tsid`` 1.10.0 wheels on PyPI need ``libtsid`` 1.10.0, whose
only Linux x86-64 wheel is tagged for CPython 3.14 (it holds no Python code, but pip will not
install it for another Python), so on CPython 3.11 pip builds ``libtsid`` from its source,
against the newest ``libpinocchio`` unless told otherwise. ``libtsid`` 1.10.0 and the ``tsid``
wheels were built on 2026-05-21 against ``libpinocchio``/``pin`` 4.0.0 (released that day; the
bundled CMake files ask only for pinocchio >= 2.3.1), and Pinocchio's C++ ABI changes between
releases: with ``pin`` 4.1 the ``tsid`` wheel fails as soon as TSID copies a model (a
``MemoryError``, or an abort in ``pinocchio::Model::operator=``); with ``pin`` 4.0.0 it works.
jointshield itself uses ``pin`` 4.1, so TSID gets an environment of its own with
:data:`REQUIREMENTS` (``pin`` 4.0.0 pinned), ``libtsid`` built from its source against it
(without build isolation, so the build sees the pinned Pinocchio; about 10 minutes on 2 cores),
then the ``tsid`` wheel. The benchmark talks to it through a worker process
(:mod:`jointshield.bench.tsid_worker`, :class:`~jointshield.bench.tsid_filter.TSIDFilter`).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

from ..errors import ConfigurationError

__all__ = [
    "ENV_VARIABLE",
    "LIBTSID",
    "REQUIREMENTS",
    "TSID",
    "create_tsid_env",
    "main",
    "tsid_env_path",
    "tsid_env_problem",
    "tsid_python",
]

#: Environment variable naming the TSID environment's directory.
ENV_VARIABLE = "JOINTSHIELD_TSID_ENV"
#: What the environment's libtsid is built against, installed first.
REQUIREMENTS = (
    "pin==4.0.0",
    "libpinocchio[build]==4.0.0",
    "eiquadprog[build]==1.3.2",
    "cmeel[build]",
    "cmeel-boost~=1.90.0",
)
#: The C++ library, built from its source distribution.
LIBTSID = "libtsid==1.10.0"
#: The Python bindings (a wheel), installed last without dependencies.
TSID = "tsid==1.10.0"
#: Run in the environment to check it: TSID wraps a fixed-base model.
CHECK = (
    "import pinocchio as pin, tsid; m = pin.buildSampleModelManipulator(); "
    "r = tsid.RobotWrapper(m, tsid.FIXED_BASE_SYSTEM, False); assert r.nv == m.nv; "
    "print('pinocchio', pin.__version__, 'tsid ok, nv =', r.nv)"
)


def tsid_env_path() -> Path:
    """The TSID environment's directory: ``$JOINTSHIELD_TSID_ENV``, else ``~/.cache/jointshield/tsid-env``."""
    value = os.environ.get(ENV_VARIABLE)
    if value:
        return Path(value).expanduser()
    return Path("~/.cache/jointshield/tsid-env").expanduser()


def tsid_python(path: Path | None = None) -> Path:
    """The Python interpreter of the TSID environment at ``path`` (default :func:`tsid_env_path`)."""
    root = tsid_env_path() if path is None else Path(path)
    return root / ("Scripts/python.exe" if os.name == "nt" else "bin/python")


def tsid_env_problem(path: Path | None = None) -> str | None:
    """Why the TSID baseline cannot run here (its environment is missing), or ``None``."""
    py = tsid_python(path)
    if not py.is_file():
        return (
            f"the TSID environment is missing (no {py.name} in {py.parent.parent.name}/bin; "
            f"create it with python -m jointshield.bench.tsid_env, or set {ENV_VARIABLE})"
        )
    return None


def _run(cmd: Sequence[str | os.PathLike[str]], env: dict[str, str] | None = None) -> None:
    print("+", " ".join(str(c) for c in cmd), file=sys.stderr, flush=True)
    done = subprocess.run([str(c) for c in cmd], env=env, check=False)
    if done.returncode != 0:
        raise ConfigurationError(f"creating the TSID environment failed at: {' '.join(str(c) for c in cmd)}")


def create_tsid_env(path: Path | None = None, force: bool = False, jobs: int | None = None) -> Path:
    """Create the TSID environment at ``path`` (default :func:`tsid_env_path`) and check it;
    returns its Python. An environment that passes the check is kept unless ``force``.

    ``jobs``: parallel compile jobs of the libtsid build (default: the CPUs).

    Raises
    ------
    ConfigurationError
        When a step fails (the message names it).
    """
    root = tsid_env_path() if path is None else Path(path)
    py = tsid_python(root)
    if py.is_file() and not force:
        if subprocess.run([str(py), "-c", CHECK], check=False).returncode == 0:
            return py
    if root.exists():
        shutil.rmtree(root)
    root.parent.mkdir(parents=True, exist_ok=True)
    _run([sys.executable, "-m", "venv", root])
    pip: list[str | os.PathLike[str]] = [py, "-m", "pip", "install", "--disable-pip-version-check"]
    _run([*pip, "--upgrade", "pip"])
    _run([*pip, *REQUIREMENTS])
    env = dict(os.environ, CMEEL_JOBS=str(jobs or os.cpu_count() or 1), CMEEL_RUN_TESTS="OFF")
    _run([*pip, "--no-build-isolation", "--no-deps", "--no-binary", "libtsid", LIBTSID], env=env)
    _run([*pip, "--no-deps", "--only-binary", "tsid", TSID])
    _run([py, "-c", CHECK])
    return py


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: create (or check) the TSID environment; returns the exit status."""
    from ..cli import tsid_env_parser

    args = tsid_env_parser().parse_args(None if argv is None else list(argv))
    if args.jobs is not None and args.jobs < 1:
        raise ConfigurationError(f"--jobs must be >= 1; got {args.jobs}")
    py = create_tsid_env(args.path, force=args.force, jobs=args.jobs)
    print(f"TSID environment ready: {py}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
