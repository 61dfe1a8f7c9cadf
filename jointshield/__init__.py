"""jointshield: joint limits that hold under torque control, by metric completion."""

from .actuator import FRANKA_TORQUE_RATE, Actuator
from .barriers import Arcsin, Atanh, Banded, Barrier, Log, band_envelope, band_profile, band_slopes
from .controllers import BangBang, ComputedTorque, Controller, GravityCompensation, JointPD, ZeroTorque
from .errors import (
    ActuationError,
    ConfigurationError,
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
from .simulation import ContinuousResult, simulate, simulate_continuous
from .trajectory import Trajectory
from .viz import ExportResult, export_html, plot

__version__ = "0.1.0"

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
