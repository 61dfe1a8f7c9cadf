"""jointshield: joint limits that hold under torque control, by metric completion."""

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
from .robot import EXAMPLE_ROBOTS, Robot, example_robot_data_dir
from .shield import Shield, ShieldedController, ShieldParameters
from .simulation import ContinuousResult, simulate, simulate_continuous
from .trajectory import Trajectory
from .viz import ExportResult, export_html, plot

__version__ = "0.1.0"

__all__ = [
    "ActuationError",
    "Arcsin",
    "Atanh",
    "Banded",
    "BangBang",
    "Barrier",
    "ComputedTorque",
    "ConfigurationError",
    "ContinuousResult",
    "Controller",
    "EXAMPLE_ROBOTS",
    "ExportResult",
    "GravityCompensation",
    "InvalidInputError",
    "JointPD",
    "JointShieldError",
    "LimitsError",
    "Log",
    "OutsideLimitsError",
    "Robot",
    "RobotLoadError",
    "Shield",
    "ShieldParameters",
    "ShieldedController",
    "Trajectory",
    "UnknownJointError",
    "UnknownRobotError",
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
