"""The exception tree: every error jointshield raises derives from :class:`JointShieldError`."""

from __future__ import annotations

from collections.abc import Iterable


def _choices(values: Iterable[object], limit: int = 40) -> str:
    items = [str(v) for v in values]
    shown = ", ".join(items[:limit])
    if len(items) > limit:
        shown += f", … ({len(items) - limit} more)"
    return shown


__all__ = [
    "ActuationError",
    "ConfigurationError",
    "InterfaceError",
    "InvalidInputError",
    "JointShieldError",
    "LimitsError",
    "OutsideLimitsError",
    "RobotLoadError",
    "UnknownJointError",
    "UnknownRobotError",
]


class JointShieldError(Exception):
    """Base class of every error raised by jointshield."""


class RobotLoadError(JointShieldError):
    """A URDF, profile or example robot could not be loaded."""

    def __init__(self, message: str, path: str | None = None) -> None:
        super().__init__(message)
        self.path = path


class UnknownRobotError(RobotLoadError):
    """A robot name is not one of the known example robots."""

    def __init__(self, name: str, valid: Iterable[str]) -> None:
        self.name = name
        self.valid = sorted(valid)
        super().__init__(f"unknown robot {name!r}; known robots are: {_choices(self.valid)}")


class UnknownJointError(JointShieldError):
    """A joint name is not in the model."""

    def __init__(self, name: str, valid: Iterable[str]) -> None:
        self.name = name
        self.valid = list(valid)
        super().__init__(f"joint {name!r} not found; joints are: {_choices(self.valid)}")


class LimitsError(JointShieldError):
    """Joint limits are missing, empty or contradictory."""


class InvalidInputError(JointShieldError, ValueError):
    """An argument has the wrong shape, dtype or a non-finite value."""


class ConfigurationError(JointShieldError, ValueError):
    """Options that are out of range or contradict each other."""


class InterfaceError(JointShieldError):
    """A robot's torque interface is not running, or refused a command (see
    :mod:`jointshield.hardware`).
    """


class OutsideLimitsError(JointShieldError):
    """The state is outside the joint limits and the shield was told to raise there."""

    def __init__(self, joints: list[str], q: list[float], lower: list[float], upper: list[float]):
        self.joints = joints
        parts = [
            f"{j}: q={qi:.6g} not in ({lo:.6g}, {up:.6g})"
            for j, qi, lo, up in zip(joints, q, lower, upper, strict=True)
        ]
        super().__init__("state outside the joint limits: " + "; ".join(parts))


class ActuationError(JointShieldError):
    """A barrier pushes along a direction no actuator can produce (df ∉ F_c)."""
