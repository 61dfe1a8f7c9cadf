"""The simulator behind a torque interface: the same loop code runs on it and on a real arm.

:class:`SimulatedInterface` advances jointshield's simulator one control period per
:meth:`~SimulatedInterface.write`: the command goes through an
:class:`~jointshield.Actuator` (low-pass filter, rate limiter, gravity added by the robot, in
libfranka's order), is clipped to the plant's effort limits and held over the period, and the
plant is integrated with :func:`pinocchio.aba` (:class:`~jointshield.simulation.Integrator`).
It also counts what a test wants to know about the commands it was sent.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..actuator import Actuator, ActuatorState
from ..errors import ConfigurationError, InvalidInputError
from ..robot import Robot
from ..simulation import Integrator
from ..validation import flag, real_number, vector, whole_number
from .interface import Reading, TorqueInterface

Array = NDArray[np.float64]

__all__ = ["SimulatedInterface"]


class SimulatedInterface(TorqueInterface):
    """A simulated robot with a torque interface, one period per write.

    Parameters
    ----------
    robot:
        The robot; also the plant unless ``plant`` is given.
    q0, v0:
        Initial configuration ``(nq,)`` [rad] and velocity ``(nv,)`` [rad/s] (default zero).
    actuator:
        The robot's torque interface (default: none, the command reaches the joints as it is).
        ``Actuator(torque_rate=1000, limit_rate=False, adds_gravity=True)`` is a Franka under
        pylibfranka's torque control; ``Actuator(adds_gravity=True)`` a UR in direct torque.
    actuator_initial:
        The command the interface holds at the start ``(nv,)`` [N·m]; default the arm held
        against gravity (see :meth:`Actuator.start <jointshield.Actuator.start>`).
    control_dt:
        The control period [s].
    substeps:
        Integration steps per period (default: steps of at most 0.1 ms).
    plant:
        A different model of the same robot to integrate (e.g. with perturbed inertias).
    clip:
        Clip the torque the joints get to the plant's effort limits (default on).
    report_applied:
        :meth:`read` reports the torque the interface applies (its last command, without
        gravity when it adds gravity), as a Franka does; ``False``: it reports ``None``.

    Attributes
    ----------
    writes:
        Torques written so far.
    largest_step:
        Largest change of a written torque against the command before it (the first against
        ``actuator_initial``), over the joints [N·m].
    min_margin:
        Per DoF ``(nv,)``, the smallest distance to a limit over every integration step [rad];
        negative where a limit was crossed.
    peak_speed:
        Per DoF ``(nv,)``, the largest ``|v|`` at the end of a period [rad/s].
    """

    def __init__(
        self,
        robot: Robot,
        q0: ArrayLike,
        v0: ArrayLike | None = None,
        *,
        actuator: Actuator | None = None,
        actuator_initial: ArrayLike | None = None,
        control_dt: float = 1e-3,
        substeps: int | None = None,
        plant: Robot | None = None,
        clip: bool = True,
        report_applied: bool = True,
    ) -> None:
        if not isinstance(robot, Robot):
            raise ConfigurationError(f"robot must be a jointshield.Robot; got {type(robot).__name__}")
        body = robot if plant is None else plant
        if not isinstance(body, Robot) or body.nq != robot.nq or body.nv != robot.nv:
            raise ConfigurationError("plant must be a jointshield.Robot with the robot's nq and nv")
        dt = real_number(control_dt, "control_dt")
        if not (math.isfinite(dt) and dt > 0.0):
            raise ConfigurationError(f"control_dt must be a positive number of seconds; got {control_dt!r}")
        nsub = max(1, math.ceil(dt / 1e-4 - 1e-9)) if substeps is None else whole_number(substeps, "substeps", 1)
        if actuator is not None and not isinstance(actuator, Actuator):
            raise ConfigurationError(f"actuator must be a jointshield.Actuator or None; got {type(actuator).__name__}")
        self.robot = robot
        self.clip = flag(clip, "clip")
        self.report_applied = flag(report_applied, "report_applied")
        self._dt = dt
        self._q = vector(q0, robot.nq, "q0")
        self._v = np.zeros(robot.nv) if v0 is None else vector(v0, robot.nv, "v0")
        self._integrator = Integrator(body, dt / nsub, nsub, "euler")
        self._effort = np.array(body.effort_limit, dtype=float)
        self._state: ActuatorState = (actuator or Actuator()).start(body, self._q, dt, actuator_initial)
        self._command = self._state.last.copy()
        self.writes = 0
        self.largest_step = 0.0
        self.min_margin = body.limit_distance(self._q)
        self.peak_speed = np.abs(self._v)
        #: Simulated time [s].
        self.time = 0.0

    @property
    def period(self) -> float:
        """The control period [s]."""
        return self._dt

    @property
    def excess_steps(self) -> int:
        """Commands that changed faster than the actuator's ``torque_rate`` (a Franka aborts on one)."""
        return self._state.excess_steps

    @property
    def violated(self) -> bool:
        """Whether a limited joint crossed a limit."""
        return bool((self.min_margin[self.robot.limited] < 0.0).any())

    def read(self) -> Reading:
        """The true state and, with ``report_applied``, the interface's last command."""
        applied = self._state.last.copy() if self.report_applied else None
        return Reading(self._q.copy(), self._v.copy(), applied)

    def write(self, tau: ArrayLike) -> None:
        """Apply ``tau`` ``(nv,)`` [N·m] through the actuator for one period and integrate.

        Raises :class:`~jointshield.InvalidInputError` for a torque that is not a finite
        ``(nv,)`` vector, before anything moves.
        """
        cmd = vector(tau, self.robot.nv, "torque written to SimulatedInterface")
        self.largest_step = max(self.largest_step, float(np.max(np.abs(cmd - self._command))))
        self._command = cmd
        joints = self._state(cmd, self._q)
        if self.clip:
            joints = np.clip(joints, -self._effort, self._effort)
        q, v, worst = self._integrator.period(self._q, self._v, joints)
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
            raise InvalidInputError(
                f"the simulated plant diverged at t={self.time + self._dt:.6g} s (non-finite state)"
            )
        self._q, self._v = q, v
        self.min_margin = np.minimum(self.min_margin, worst)
        self.peak_speed = np.maximum(self.peak_speed, np.abs(v))
        self.writes += 1
        self.time += self._dt
