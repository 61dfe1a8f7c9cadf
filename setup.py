"""Build of the compiled shield step (``jointshield.shield.native``); everything else about the
package is in ``pyproject.toml``.

The extension is optional: where no C++ compiler is found, or its build fails, the install goes
on without it and every shield runs the Python step (``jointshield info`` says which one runs).
``JOINTSHIELD_BUILD_NATIVE=0`` skips it. It compiles against the Pinocchio, Eigen and Boost
headers of the build requirements (the ``libpinocchio``, ``cmeel-eigen`` and ``cmeel-boost``
wheels, under ``cmeel.prefix``), links no Pinocchio library, and links eiquadprog's (the
``eiquadprog`` wheel, a dependency, which ``jointshield.shield.compiled`` loads first).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from setuptools import setup
from setuptools.command.build_ext import build_ext
from setuptools.errors import CompileError

try:
    from pybind11.setup_helpers import ParallelCompile, Pybind11Extension
except ImportError:  # a build without the build requirements (no isolation): no extension
    Pybind11Extension = None

SOURCES = [
    "jointshield/shield/cpp/dynamics.cpp",
    "jointshield/shield/cpp/filter.cpp",
    "jointshield/shield/cpp/loop.cpp",
    "jointshield/shield/cpp/module.cpp",
    "jointshield/shield/cpp/step.cpp",
]
# the definitions Pinocchio's CMake package gives its users (its joint variant has 25 types)
DEFINES = [
    # Pinocchio's debug assertions abort the process (a plant that diverges trips them)
    ("NDEBUG", None),
    ("BOOST_MPL_LIMIT_LIST_SIZE", "30"),
    ("BOOST_MPL_LIMIT_VECTOR_SIZE", "30"),
    ("BOOST_MPL_CFG_NO_PREPROCESSED_HEADERS", None),
    ("BOOST_FUSION_INVOKE_MAX_ARITY", "12"),
]


def cmeel_prefix() -> Path | None:
    """The ``cmeel.prefix`` folder that holds Pinocchio's, Eigen's and eiquadprog's headers."""
    for entry in sys.path:
        prefix = Path(entry) / "cmeel.prefix"
        inc = prefix / "include"
        if all((inc / h).exists() for h in ("pinocchio/config.hpp", "eigen3/Eigen", "eiquadprog/eiquadprog-fast.hpp")):
            if (prefix / "lib" / "libeiquadprog.so").is_file():
                return prefix
    return None


class OptionalBuildExt(build_ext):
    """Build the extension where the headers and a compiler are there; else warn and go on."""

    def run(self) -> None:
        try:
            super().run()
        except Exception as exc:  # noqa: BLE001 - no compiler at all: the Python step
            self.warn(f"jointshield: the compiled shield step was not built ({exc}); the Python step is used")

    def build_extension(self, ext) -> None:  # noqa: ANN001
        prefix = cmeel_prefix()
        if prefix is None:
            raise CompileError("the headers of libpinocchio, cmeel-eigen and eiquadprog were not found")
        ext.include_dirs += [str(prefix / "include"), str(prefix / "include" / "eigen3")]
        ext.library_dirs += [str(prefix / "lib")]
        ext.libraries += ["eiquadprog"]
        super().build_extension(ext)


def extensions() -> list:
    """The compiled step's extension, or none where it is switched off or cannot be built."""
    if Pybind11Extension is None or os.environ.get("JOINTSHIELD_BUILD_NATIVE", "1").strip() == "0":
        return []
    ParallelCompile("JOINTSHIELD_BUILD_JOBS", default=2).install()
    return [
        Pybind11Extension(
            "jointshield.shield.native",
            SOURCES,
            define_macros=DEFINES,
            cxx_std=17,
            extra_compile_args=["-O3"],
            optional=True,
        )
    ]


setup(ext_modules=extensions(), cmdclass={"build_ext": OptionalBuildExt})
