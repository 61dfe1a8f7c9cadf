"""Reference nominal controllers to wrap. Any callable ``(t, q, v) -> tau`` works as well."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from .errors import ConfigurationError
from .robot import Robot
from .validation import real_array

Array = NDArray[np.float64]

__all__ = ["BangBang", "ComputedTorque", "Controller", "GravityCompensation", "JointPD", "ZeroTorque"]


class Controller(ABC):
    """A nominal torque controller ``(t, q, v) -> tau`` of shape ``(nv,)`` [N·m]."""

    def __init__(self, robot: Robot) -> None:
        if not isinstance(robot, Robot):
            raise ConfigurationError(f"robot must be a jointshield.Robot; got {type(robot).__name__}")
        self.robot = robot
        self._data = robot.model.createData()

    @abstractmethod
    def __call__(self, t: float, q: Array, v: Array) -> Array:
        """Return the torque ``(nv,)`` at time ``t`` [s] and state ``(q, v)``."""

    def _gains(self, x: ArrayLike, what: str) -> Array:
        arr = real_array(x, what, ConfigurationError)
        arr = np.full(self.robot.nv, float(arr)) if arr.ndim == 0 else arr
        if arr.shape != (self.robot.nv,) or not np.all(np.isfinite(arr)) or np.any(arr < 0):
            raise ConfigurationError(f"{what} must be >= 0, a scalar or shape ({self.robot.nv},); got {x!r}")
        return arr


class ZeroTorque(Controller):
    """Zero torque: the arm falls under gravity."""

    def __call__(self, t: float, q: Array, v: Array) -> Array:
        return np.zeros(self.robot.nv)


class GravityCompensation(Controller):
    """:math:`\\tau = g(q)`."""

    def __call__(self, t: float, q: Array, v: Array) -> Array:
        return np.array(pin.computeGeneralizedGravity(self.robot.model, self._data, q))


class JointPD(Controller):
    r"""Joint PD with gravity compensation:
    :math:`\tau = K_p (q^* - q) - K_d \dot q + g(q)`.

    Parameters
    ----------
    q_target:
        Target configuration ``(nq,)`` (one-DoF joints; differences use
        :func:`pinocchio.difference`).
    kp, kd:
        Gains [N·m/rad], [N·m·s/rad]: scalars or ``(nv,)``.
    gravity:
        Add :math:`g(q)` (default on).
    """

    def __init__(
        self, robot: Robot, q_target: ArrayLike, kp: ArrayLike = 100.0, kd: ArrayLike = 20.0, gravity: bool = True
    ) -> None:
        super().__init__(robot)
        self.q_target = real_array(q_target, "q_target", ConfigurationError)
        if self.q_target.shape != (robot.nq,):
            raise ConfigurationError(f"q_target must have shape ({robot.nq},); got {self.q_target.shape}")
        if not np.all(np.isfinite(self.q_target)):
            raise ConfigurationError(f"q_target must be finite; got {self.q_target.tolist()}")
        self.kp = self._gains(kp, "kp")
        self.kd = self._gains(kd, "kd")
        self.gravity = gravity

    def __call__(self, t: float, q: Array, v: Array) -> Array:
        err = pin.difference(self.robot.model, q, self.q_target)
        tau = self.kp * err - self.kd * v
        if self.gravity:
            tau = tau + pin.computeGeneralizedGravity(self.robot.model, self._data, q)
        return tau


class ComputedTorque(Controller):
    r"""Computed-torque tracking of a joint trajectory
    :math:`\tau = M(q)(\ddot q^* + K_p e + K_d \dot e) + h(q, \dot q)`.

    ``reference(t)`` returns ``(q*, v*, a*)`` with shapes ``(nq,)``, ``(nv,)``, ``(nv,)``.
    """

    def __init__(
        self,
        robot: Robot,
        reference: Callable[[float], tuple[ArrayLike, ArrayLike, ArrayLike]],
        kp: ArrayLike = 400.0,
        kd: ArrayLike = 40.0,
    ) -> None:
        super().__init__(robot)
        if not callable(reference):
            raise ConfigurationError(f"reference must be callable t -> (q*, v*, a*); got {type(reference).__name__}")
        self.reference = reference
        self.kp = self._gains(kp, "kp")
        self.kd = self._gains(kd, "kd")

    def __call__(self, t: float, q: Array, v: Array) -> Array:
        qd, vd, ad = (np.asarray(x, dtype=float) for x in self.reference(t))
        e = pin.difference(self.robot.model, q, qd)
        a = ad + self.kp * e + self.kd * (vd - v)
        return np.array(pin.rnea(self.robot.model, self._data, q, v, a))


class BangBang(Controller):
    """Full effort toward one side: ``tau = sign * effort_limit`` per DoF (``sign`` of
    ``+1``/``-1``, a scalar or ``(nv,)``). An adversarial nominal controller.
    """

    def __init__(self, robot: Robot, sign: ArrayLike = 1.0) -> None:
        super().__init__(robot)
        raw = real_array(sign, "sign", ConfigurationError)
        if raw.ndim not in (0, 1) or (raw.ndim == 1 and raw.shape != (robot.nv,)):
            raise ConfigurationError(f"sign must be a scalar or shape ({robot.nv},); got shape {raw.shape}")
        if not np.all(np.isfinite(raw)) or np.any(raw == 0.0):
            raise ConfigurationError(f"sign must be +1 or -1 per DoF; got {raw.tolist()}")
        sg = np.sign(np.broadcast_to(raw, (robot.nv,)))
        self.tau = sg * np.asarray(robot.effort_limit, dtype=float)

    def __call__(self, t: float, q: Array, v: Array) -> Array:
        return self.tau.copy()
