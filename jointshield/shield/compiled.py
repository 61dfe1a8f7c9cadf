r"""The compiled shield step: whether it is built here, and the model it rebuilds.

``pip install .`` compiles the extension ``jointshield.shield.native`` (C++, the sources in
``jointshield/shield/cpp``) where a C++ compiler is found; without one the install still
succeeds and every shield runs the Python step (``jointshield info`` says which one runs). The
extension rebuilds the shield's own copy of the Pinocchio model from its joints and inertias and
runs Pinocchio's algorithms from Pinocchio's headers (no link to the ``pin`` wheel's libraries,
so it does not depend on the installed ``pin``'s binary), for models whose joints are all 1-DoF
revolute or prismatic ones.

It implements :meth:`Shield.torque <jointshield.Shield.torque>` for a
:class:`~jointshield.Banded` barrier on every path: the transparent path, the complete system's
one armature-raised ABA inside a band, the rate box, the interface's filter, gravity from the
robot, the envelope's rows and the filter with its recovery caps and lookahead. The filter's
quadratic programs, which the Python step solves with DAQP, it solves with eiquadprog (the
``eiquadprog`` wheel, loaded here before the extension); both are active-set methods that solve
the same strictly convex problem exactly, and agree to about 1e-12. Where an input is not a
finite float vector, or ``outside="raise"`` finds a joint past its limit, or eiquadprog stops
short, it hands the call to the Python step, which is the reference, having changed nothing.
Where DAQP stops short (then the Python step solves without the lookahead, or by bounded least
squares) and eiquadprog does not, the two steps differ; :attr:`Shield.step_counts
<jointshield.Shield.step_counts>` counts those calls of the Python step.

The extension also runs the plant's semi-implicit Euler period in one call
(:class:`~jointshield.simulation.Integrator`), :func:`~jointshield.simulate`'s loop over the
control periods (``loop="auto"``: the measured state and its noise, the delay, the torque
interface, the clip and the plant, the controller and the external torque called back), and
:meth:`Shield.predict <jointshield.Shield.predict>`. ``JOINTSHIELD_STEP=python`` in the
environment switches all of them off: ``step="auto"`` (the default) then takes the Python step.
"""

from __future__ import annotations

import ctypes
import importlib.util
import os
import sys
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

__all__ = [
    "JOINT_KINDS",
    "available",
    "joint_specs",
    "make_loop",
    "make_step",
    "pinocchio_headers",
    "rebuild",
    "status",
    "unavailable_reason",
]


def _load_eiquadprog() -> str | None:
    """Load the ``eiquadprog`` wheel's library, which the extension links, so that the loader
    finds it by name; returns its version, or ``None`` where it is not installed.
    """
    try:
        version = metadata.version("eiquadprog")
    except metadata.PackageNotFoundError:
        return None
    for entry in sys.path:
        lib = Path(entry) / "cmeel.prefix" / "lib" / "libeiquadprog.so"
        if lib.is_file():
            ctypes.CDLL(str(lib), mode=ctypes.RTLD_GLOBAL)
            return version
    return None


def _import() -> tuple[Any, str | None]:
    """The extension and ``None``, or ``None`` and why it cannot be used here."""
    if importlib.util.find_spec(f"{__package__}.native") is None:
        return None, "the extension jointshield.shield.native was not built (no C++ compiler at install?)"
    eiquadprog = _load_eiquadprog()
    try:
        from . import native as module  # type: ignore[attr-defined]
    except ImportError as exc:  # built, but not loadable here
        return None, f"the extension jointshield.shield.native does not load ({exc})"
    built = str(module.EIQUADPROG_VERSION)
    if eiquadprog is None or eiquadprog.split(".")[:2] != built.split(".")[:2]:
        return None, f"the extension was built against eiquadprog {built}; installed: {eiquadprog}"
    return module, None


native, _IMPORT_ERROR = _import()

#: The joint kinds the compiled step rebuilds, by Pinocchio's short name, and their codes.
JOINT_KINDS = {
    "JointModelRX": 0,
    "JointModelRY": 1,
    "JointModelRZ": 2,
    "JointModelRevoluteUnaligned": 3,
    "JointModelRUBX": 4,
    "JointModelRUBY": 5,
    "JointModelRUBZ": 6,
    "JointModelPX": 7,
    "JointModelPY": 8,
    "JointModelPZ": 9,
    "JointModelPrismaticUnaligned": 10,
}
_UNALIGNED = {"JointModelRevoluteUnaligned", "JointModelPrismaticUnaligned"}


def unavailable_reason() -> str | None:
    """Why no shield here can take the compiled step, or ``None`` where it is there."""
    if _IMPORT_ERROR is not None:
        return _IMPORT_ERROR
    if os.environ.get("JOINTSHIELD_STEP", "").strip().lower() == "python":
        return "JOINTSHIELD_STEP=python is set"
    return None


def available() -> bool:
    """Whether the compiled step is built, importable and not switched off here."""
    return unavailable_reason() is None


def pinocchio_headers() -> str | None:
    """The version of the Pinocchio headers the extension was built with, or ``None``."""
    return None if native is None else str(native.PINOCCHIO_VERSION)


def status() -> str:
    """One line: which step a default shield takes here, and why."""
    reason = unavailable_reason()
    if reason is None:
        return (
            f"compiled (jointshield.shield.native: Pinocchio {pinocchio_headers()} headers, "
            f"eiquadprog {native.EIQUADPROG_VERSION})"
        )
    return f"python ({reason})"


def joint_specs(model: pin.Model) -> list[tuple[Any, ...]] | str:
    """The model's joints as the extension takes them, or why it cannot rebuild the model."""
    out: list[tuple[Any, ...]] = []
    for i in range(1, model.njoints):
        joint = model.joints[i]
        name = joint.shortname()
        if name not in JOINT_KINDS:
            return (
                f"joint {model.names[i]!r} is a {name}; the compiled step rebuilds 1-DoF revolute and prismatic joints"
            )
        axis = np.array(joint.extract().axis, dtype=float) if name in _UNALIGNED else np.zeros(3)
        placement, inertia = model.jointPlacements[i], model.inertias[i]
        out.append(
            (
                JOINT_KINDS[name],
                int(model.parents[i]),
                np.array(placement.rotation, dtype=float),
                np.array(placement.translation, dtype=float),
                axis,
                float(inertia.mass),
                np.array(inertia.lever, dtype=float),
                np.array(inertia.inertia, dtype=float),
            )
        )
    return out


def rebuild(model: pin.Model) -> Any:
    """The extension's copy of ``model`` (``native.Model``: Pinocchio's ``aba``, ``minverse`` and
    ``gravity`` on it), or a string saying why it cannot rebuild it; checks that the copy indexes
    its DoFs as ``model`` does.
    """
    if native is None:
        return str(_IMPORT_ERROR)
    joints = joint_specs(model)
    if isinstance(joints, str):
        return joints
    out = native.Model(joints, np.array(model.armature, dtype=float), np.array(model.gravity.linear, dtype=float))
    if list(out.idx_q) != list(model.idx_qs[1:]) or list(out.idx_v) != list(model.idx_vs[1:]):
        return "the rebuilt model indexes its DoFs unlike the Python model"
    return out


def make_step(model: Any, config: dict[str, Any]) -> Any:
    """The extension's step on the rebuilt ``model`` (:func:`rebuild`) for a shield's ``config``."""
    if native is None:  # pragma: no cover - callers rebuild the model first
        raise RuntimeError(_IMPORT_ERROR)
    return native.Step(model, config)


def make_loop(model: Any, *args: Any) -> Any:
    """The extension's loop of :func:`~jointshield.simulate` (``native.Loop``) on the rebuilt plant
    ``model`` (:func:`rebuild`); ``args`` as ``native.Loop`` takes them.
    """
    if native is None:  # pragma: no cover - callers rebuild the model first
        raise RuntimeError(_IMPORT_ERROR)
    return native.Loop(model, *args)
