"""jointshield: joint limits that hold under torque control, by metric completion.

The public names are imported when first used (``import jointshield`` loads neither Pinocchio
nor SciPy): ``jointshield.Shield`` imports :mod:`jointshield.shield` on first access.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pragma: no cover
    from .actuator import FRANKA_TORQUE_RATE, Actuator
    from .barriers import Arcsin, Atanh, Banded, Barrier, Log, band_envelope, band_profile, band_slopes
    from .controllers import BangBang, ComputedTorque, Controller, GravityCompensation, JointPD, ZeroTorque
    from .errors import (
        ActuationError,
        ConfigurationError,
        InterfaceError,
        InvalidInputError,
        JointShieldError,
        LimitsError,
        OutsideLimitsError,
        RobotLoadError,
        UnknownJointError,
        UnknownRobotError,
    )
    from .general import GeneralShield, PinocchioPlant, Plant, PointMassPlant, ShieldState
    from .maps import BoxBarrier, LogHalfPlane, LogOutsideDisk, MapSet, MovingHalfPlane, ProperMap, StripBarrier, ZMap
    from .robot import EXAMPLE_ROBOTS, Robot, example_robot_data_dir
    from .shield import Shield, ShieldedController, ShieldParameters
    from .simulation import ContinuousResult, PhysicsEngine, simulate, simulate_continuous
    from .trajectory import Trajectory
    from .viz.html import ExportResult, export_html
    from .viz.plot import plot

__version__ = "0.1.0"

#: Where each public name is defined: ``name -> module`` (relative to the package).
_EXPORTS = {
    "FRANKA_TORQUE_RATE": "actuator",
    "Actuator": "actuator",
    "ActuationError": "errors",
    "Arcsin": "barriers",
    "Atanh": "barriers",
    "Banded": "barriers",
    "BangBang": "controllers",
    "Barrier": "barriers",
    "BoxBarrier": "maps",
    "ComputedTorque": "controllers",
    "ConfigurationError": "errors",
    "ContinuousResult": "simulation",
    "Controller": "controllers",
    "EXAMPLE_ROBOTS": "robot",
    "ExportResult": "viz",
    "GeneralShield": "general",
    "GravityCompensation": "controllers",
    "InterfaceError": "errors",
    "InvalidInputError": "errors",
    "JointPD": "controllers",
    "JointShieldError": "errors",
    "LimitsError": "errors",
    "Log": "barriers",
    "LogHalfPlane": "maps",
    "LogOutsideDisk": "maps",
    "MapSet": "maps",
    "MovingHalfPlane": "maps",
    "OutsideLimitsError": "errors",
    "PhysicsEngine": "simulation",
    "PinocchioPlant": "general",
    "Plant": "general",
    "PointMassPlant": "general",
    "ProperMap": "maps",
    "Robot": "robot",
    "RobotLoadError": "errors",
    "Shield": "shield",
    "ShieldParameters": "shield",
    "ShieldState": "general",
    "ShieldedController": "shield",
    "StripBarrier": "maps",
    "Trajectory": "trajectory",
    "UnknownJointError": "errors",
    "UnknownRobotError": "errors",
    "ZMap": "maps",
    "ZeroTorque": "controllers",
    "band_envelope": "barriers",
    "band_profile": "barriers",
    "band_slopes": "barriers",
    "example_robot_data_dir": "robot",
    "export_html": "viz",
    "plot": "viz",
    "simulate": "simulation",
    "simulate_continuous": "simulation",
}

__all__ = [
    "ActuationError",
    "Actuator",
    "Arcsin",
    "Atanh",
    "Banded",
    "BangBang",
    "Barrier",
    "BoxBarrier",
    "ComputedTorque",
    "ConfigurationError",
    "ContinuousResult",
    "Controller",
    "EXAMPLE_ROBOTS",
    "ExportResult",
    "FRANKA_TORQUE_RATE",
    "GeneralShield",
    "GravityCompensation",
    "InterfaceError",
    "InvalidInputError",
    "JointPD",
    "JointShieldError",
    "LimitsError",
    "Log",
    "LogHalfPlane",
    "LogOutsideDisk",
    "MapSet",
    "MovingHalfPlane",
    "OutsideLimitsError",
    "PhysicsEngine",
    "PinocchioPlant",
    "Plant",
    "PointMassPlant",
    "ProperMap",
    "Robot",
    "RobotLoadError",
    "Shield",
    "ShieldParameters",
    "ShieldState",
    "ShieldedController",
    "StripBarrier",
    "Trajectory",
    "UnknownJointError",
    "UnknownRobotError",
    "ZMap",
    "ZeroTorque",
    "band_envelope",
    "band_profile",
    "band_slopes",
    "example_robot_data_dir",
    "export_html",
    "plot",
    "simulate",
    "simulate_continuous",
]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'jointshield' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
