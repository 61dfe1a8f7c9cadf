r"""A Franka arm (Panda, FR3) in torque control through pylibfranka.

Written against pylibfranka 0.21 (``pip install 'jointshield[hardware]'``): ``Robot(ip,
realtime_config)``, ``Robot.start_torque_control()``, whose ``readOnce()`` returns
``(RobotState, Duration)`` and blocks until the robot's next state (1 kHz), and
``writeOnce(Torques(tau))``; the state's ``q`` [rad], ``dq`` [rad/s] and ``tau_J_d`` [N·m], the
last torque command the robot received, *without gravity*. The robot adds gravity itself, so
the shield runs with ``gravity="robot"``.

pylibfranka's active torque control sends each command as it is: libfranka's low-pass filter
and its rate limiter (``limitRate``) belong to the callback loop ``franka::Robot::control``,
which pylibfranka does not expose. The robot still checks the torque rate, 1000 N·m/s against
``tau_J_d``, and aborts the motion on a faster command (``controller_torque_discontinuity``);
the shield, told ``torque_rate=1000`` and ``tau_J_d`` every period, never sends one. In the
simulator that interface is ``Actuator(torque_rate=1000, limit_rate=False, cutoff=None,
adds_gravity=True)``.

pylibfranka is imported when the interface starts, not when this module is imported.
"""

from __future__ import annotations

from types import ModuleType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import ConfigurationError, InterfaceError
from ..validation import flag, vector
from .interface import Reading, TorqueInterface

Array = NDArray[np.float64]

__all__ = ["FRANKA_PERIOD", "FrankaInterface"]

#: The control period of Franka's FCI [s] (1 kHz).
FRANKA_PERIOD = 1e-3


class FrankaInterface(TorqueInterface):
    """A Franka arm in pylibfranka's torque control; connects in :meth:`start`, not before.

    Parameters
    ----------
    ip:
        The robot's address (FCI).
    realtime:
        Require a real-time kernel (``RealtimeConfig.kEnforce``, the default);
        ``False``: ``kIgnore``.
    collision_thresholds:
        ``(lower_torque (7,), upper_torque (7,), lower_force (6,), upper_force (6,))`` [N·m,
        N] for ``Robot.set_collision_behavior`` before torque control starts; ``None`` keeps
        the robot's.
    """

    def __init__(
        self,
        ip: str,
        *,
        realtime: bool = True,
        collision_thresholds: tuple[ArrayLike, ArrayLike, ArrayLike, ArrayLike] | None = None,
    ) -> None:
        if not isinstance(ip, str) or not ip:
            raise ConfigurationError(f"ip must be the robot's address as a non-empty string; got {ip!r}")
        self.ip = ip
        self.realtime = flag(realtime, "realtime")
        self.collision_thresholds = None
        if collision_thresholds is not None:
            sizes = (7, 7, 6, 6)
            if len(collision_thresholds) != 4:
                raise ConfigurationError("collision_thresholds must be 4 arrays of sizes (7, 7, 6, 6)")
            self.collision_thresholds = tuple(
                vector(x, n, "collision threshold", ConfigurationError).tolist()
                for x, n in zip(collision_thresholds, sizes, strict=True)
            )
        self._robot: Any = None
        self._control: Any = None
        self._last: Array | None = None

    @property
    def period(self) -> float:
        """Franka's control period, :data:`FRANKA_PERIOD` [s]."""
        return FRANKA_PERIOD

    @staticmethod
    def library() -> ModuleType:
        """The pylibfranka module, or a :class:`~jointshield.ConfigurationError` saying how
        to install it.
        """
        try:
            import pylibfranka
        except ImportError as exc:
            raise ConfigurationError(
                "FrankaInterface needs pylibfranka: pip install 'jointshield[hardware]' (or pip install pylibfranka)"
            ) from exc
        return pylibfranka

    def command(self, tau: ArrayLike) -> Any:
        """The ``pylibfranka.Torques`` for ``tau`` ``(7,)`` [N·m, without gravity], checked
        finite (pylibfranka's constructor accepts NaN); does not connect.
        """
        cmd = vector(tau, 7, "Franka torque command")
        return self.library().Torques(cmd.tolist())

    def start(self) -> None:
        """Connect, set the collision thresholds if given, and start torque control."""
        lib = self.library()
        config = lib.RealtimeConfig.kEnforce if self.realtime else lib.RealtimeConfig.kIgnore
        self._robot = lib.Robot(self.ip, config)
        if self.collision_thresholds is not None:
            self._robot.set_collision_behavior(*self.collision_thresholds)
        self._control = self._robot.start_torque_control()
        self._last = None

    def _active(self) -> Any:
        if self._control is None:
            raise InterfaceError("FrankaInterface is not in torque control: call start() first (run_loop does)")
        return self._control

    def read(self) -> Reading:
        """``q``, ``dq`` and ``tau_J_d`` of the robot's next state (blocks until it arrives)."""
        state, _ = self._active().readOnce()
        return Reading(np.array(state.q, dtype=float), np.array(state.dq, dtype=float), np.array(state.tau_J_d))

    def write(self, tau: ArrayLike) -> None:
        """Send ``tau`` ``(7,)`` [N·m, without gravity] for this period."""
        command = self.command(tau)
        self._active().writeOnce(command)
        self._last = np.array(command.tau_J, dtype=float)

    def stop(self) -> None:
        """Finish the motion with the last torque sent (``motion_finished``); if none was sent or
        that fails (the motion already aborted), ``Robot.stop()``. Never raises.
        """
        control, robot, self._control = self._control, self._robot, None
        if control is None:
            return
        try:
            if self._last is None:
                raise InterfaceError("no torque was sent")
            finish = self.command(self._last)
            finish.motion_finished = True
            control.writeOnce(finish)
        except Exception:  # noqa: BLE001 - stopping must not hide the error that ended the loop
            try:
                robot.stop()
            except Exception:  # noqa: BLE001, S110 - nothing more can be done from here
                pass
