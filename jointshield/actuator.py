r"""The robot's torque interface: what happens to a commanded torque before the joints get it.

Real torque interfaces do not pass a command straight to the joints. libfranka, for example,
runs each command through a first-order low-pass filter (on by default, 100 Hz) and, when
asked (``limit_rate=true``, off by default), clamps each joint's change against the last
command at 1000 N·m/s; a command whose rate is above that aborts the motion
(``controller_torque_discontinuity``). Franka's and UR's direct-torque interfaces also take
torques *without* gravity and add :math:`g(q)` themselves. :class:`Actuator` models these
steps, in libfranka's order, per control period :math:`\Delta t`:

.. math::

    y_k = y_{k-1} + \gamma\,(u_k - y_{k-1}),\quad \gamma = \frac{\Delta t}{\Delta t + 1/(2\pi f_c)}
    \qquad\text{(low-pass, when ``cutoff`` is set)},

    y_k \leftarrow y_{k-1} + \operatorname{clip}(y_k - y_{k-1}, \pm R\,\Delta t)
    \qquad\text{(rate limiter, when ``torque_rate`` is set)},

and the joints get :math:`y_k` (plus :math:`g(q)` when ``adds_gravity``), clipped to the effort
limits by the plant.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from .errors import ConfigurationError
from .robot import Robot
from .validation import flag, real_array, real_number, torque_rates

Array = NDArray[np.float64]

__all__ = ["Actuator", "ActuatorState", "FRANKA_TORQUE_RATE", "gravity", "low_pass_gain"]

#: libfranka's torque-rate limit ``kMaxTorqueRate`` [N·m/s] (1 N·m per 1 ms period).
FRANKA_TORQUE_RATE = 1000.0


@dataclass(frozen=True)
class Actuator:
    """A torque interface between the controller and the joints.

    Attributes
    ----------
    torque_rate:
        The interface's torque-rate limit [N·m/s], a scalar or ``(nv,)``; ``None``: none. A
        command that changes faster than this against the last command that went through is
        counted (:attr:`ActuatorState.excess_steps`; a Franka aborts on it) and, with
        ``limit_rate``, clamped.
    limit_rate:
        Clamp each joint's change to ``torque_rate`` (libfranka's ``limitRate``; default on).
    cutoff:
        Cut-off frequency [Hz] of a first-order low-pass filter on the command (libfranka's
        ``lowpassFilter``, applied before the clamp); ``None``: no filter.
    adds_gravity:
        The interface adds :math:`g(q)` to the command, so commands exclude gravity (Franka's
        and UR's direct torque).
    """

    torque_rate: ArrayLike | None = None
    limit_rate: bool = True
    cutoff: float | None = None
    adds_gravity: bool = False

    @classmethod
    def franka(cls, limit_rate: bool = False, cutoff: float | None = 100.0) -> Actuator:
        """The torque interface of libfranka: gravity added by the robot, 1000 N·m/s, the 100 Hz
        filter on and the rate limiter off by default, as ``franka::Robot::control`` has them.
        """
        return cls(torque_rate=FRANKA_TORQUE_RATE, limit_rate=limit_rate, cutoff=cutoff, adds_gravity=True)

    def rate(self, nv: int) -> Array:
        """The rate limit per DoF ``(nv,)`` [N·m/s], ``inf`` where there is none."""
        return np.full(nv, np.inf) if self.torque_rate is None else torque_rates(self.torque_rate, nv)

    def gain(self, control_dt: float) -> float:
        """The low-pass filter's gain :math:`\\gamma` per period (1 without a filter)."""
        return low_pass_gain(self.cutoff, control_dt)

    def lag(self, control_dt: float) -> int:
        r"""The whole control periods by which the low-pass filter delays the command: its mean
        delay :math:`(1 - \gamma)/\gamma = 1/(2\pi f_c \Delta t)` periods, rounded up (0 without
        a filter; 2 for libfranka's 100 Hz at 1 kHz): the delay a controller that is not told
        of the filter sees. A :class:`~jointshield.Shield` told the filter
        (``filter_cutoff=cutoff``) sees none: it decides the filter's output itself.
        """
        g = self.gain(control_dt)
        return 0 if g == 1.0 else math.ceil((1.0 - g) / g - 1e-9)

    def start(self, robot: Robot, q0: Array, control_dt: float, initial: ArrayLike | None = None) -> ActuatorState:
        """The interface's state at the start of a run. ``initial`` is the command it holds
        [N·m], ``(nv,)``; default the arm held against gravity: :math:`g(q_0)`, or zero when the
        interface adds gravity itself.
        """
        flag(self.adds_gravity, "adds_gravity")
        flag(self.limit_rate, "limit_rate")
        if initial is None:
            held = np.zeros(robot.nv) if self.adds_gravity else gravity(robot, q0)
        else:
            held = real_array(initial, "initial actuator torque", ConfigurationError)
            if held.shape != (robot.nv,) or not np.all(np.isfinite(held)):
                raise ConfigurationError(f"initial actuator torque must be finite with shape ({robot.nv},)")
        return ActuatorState(self, robot, held, self.rate(robot.nv) * control_dt, self.gain(control_dt))


def low_pass_gain(cutoff: float | None, control_dt: float) -> float:
    """The gain :math:`\\gamma = \\Delta t / (\\Delta t + 1/(2\\pi f_c))` of libfranka's first-order
    low-pass filter per period of ``control_dt`` [s] at ``cutoff`` [Hz]; 1 without a filter.
    """
    if cutoff is None:
        return 1.0
    fc = real_number(cutoff, "cutoff")
    if not (math.isfinite(fc) and fc > 0.0):
        raise ConfigurationError(f"cutoff must be a positive frequency [Hz] or None; got {cutoff!r}")
    return control_dt / (control_dt + 1.0 / (2.0 * math.pi * fc))


def gravity(robot: Robot, q: Array) -> Array:
    """:math:`g(q)` [N·m], ``(nv,)``."""
    return np.array(pin.computeGeneralizedGravity(robot.model, robot.model.createData(), q))


class ActuatorState:
    """One run of an :class:`Actuator`: the last command that went through, ``last`` [N·m]."""

    def __init__(self, actuator: Actuator, robot: Robot, last: Array, step: Array, gain: float) -> None:
        self.actuator = actuator
        self.last = np.array(last, dtype=float)
        self.step_limit = step
        self.gain = gain
        self._model = robot.model
        self._data = robot.model.createData()
        #: Largest excess of a command's change over the rate limit seen so far [N·m per period].
        self.worst_excess = 0.0
        #: Number of periods whose command changed faster than the rate limit.
        self.excess_steps = 0

    def __call__(self, command: Array, q: Array) -> Array:
        """The torque the joints get for ``command`` at configuration ``q`` [N·m], ``(nv,)``."""
        y = self.last + self.gain * (command - self.last) if self.gain != 1.0 else np.array(command, dtype=float)
        change = y - self.last
        excess = float(np.max(np.abs(change) - self.step_limit))
        if excess > 1e-9 * max(1.0, float(np.max(np.abs(y)))):
            self.excess_steps += 1
            self.worst_excess = max(self.worst_excess, excess)
        if self.actuator.limit_rate and np.isfinite(self.step_limit).any():
            y = self.last + np.clip(change, -self.step_limit, self.step_limit)
        self.last = y
        if self.actuator.adds_gravity:
            return y + np.array(pin.computeGeneralizedGravity(self._model, self._data, q))
        return y
