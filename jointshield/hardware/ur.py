r"""A Universal Robots e-series arm in direct torque control through ur_rtde.

Written against ur_rtde 1.6 (``pip install 'jointshield[hardware]'``):
``RTDEControlInterface(ip, frequency)`` and ``RTDEReceiveInterface(ip, frequency)``; each
period ``initPeriod()``, ``getActualQ()`` [rad], ``getActualQd()`` [rad/s],
``directTorque(torque)`` and ``waitPeriod(t0)``; ``stopScript()`` and ``disconnect()`` at the
end. ``directTorque`` calls the URScript function ``direct_torque``, which needs controller
software with direct torque control (PolyScope 5.23 / 10.10 or later; the script ur_rtde 1.6.5
uploads tags the call for 5.26), must be called every robot step (500 Hz), and compensates
gravity itself: the torque sent excludes gravity, so the shield runs with
``gravity="robot"``.

The RTDE receive interface reports no direct-torque command, so :meth:`URInterface.read`
reports the last torque this adapter sent, zero before the first (the controller then applying
gravity compensation alone). UR's manual page for ``direct_torque`` names no torque-rate limit; a shield
told one (``torque_rate=``) keeps the commands that smooth. In the simulator that interface is
``Actuator(adds_gravity=True)``.

ur_rtde is imported when the interface starts, not when this module is imported.
"""

from __future__ import annotations

import math
from types import ModuleType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import ConfigurationError, InterfaceError
from ..validation import real_number, vector
from .interface import Reading, TorqueInterface

Array = NDArray[np.float64]

__all__ = ["URInterface"]


class URInterface(TorqueInterface):
    """A UR e-series arm in ur_rtde's direct torque control; connects in :meth:`start`, not before.

    Parameters
    ----------
    ip:
        The robot's address.
    frequency:
        The RTDE and control frequency [Hz] (default 500, the e-series' robot step).
    viscous_scale, coulomb_scale:
        ``(6,)`` friction compensation scales in [0, 1] passed to ``directTorque``; ``None``
        keeps ur_rtde's defaults.
    """

    def __init__(
        self,
        ip: str,
        *,
        frequency: float = 500.0,
        viscous_scale: ArrayLike | None = None,
        coulomb_scale: ArrayLike | None = None,
    ) -> None:
        if not isinstance(ip, str) or not ip:
            raise ConfigurationError(f"ip must be the robot's address as a non-empty string; got {ip!r}")
        f = real_number(frequency, "frequency")
        if not (math.isfinite(f) and f > 0.0):
            raise ConfigurationError(f"frequency must be a positive number of Hz; got {frequency!r}")
        self.ip = ip
        self.frequency = f
        self.friction: dict[str, list[float]] = {}
        for name, scale in (("viscous_scale", viscous_scale), ("coulomb_scale", coulomb_scale)):
            if scale is not None:
                s = vector(scale, 6, name, ConfigurationError)
                if np.any((s < 0.0) | (s > 1.0)):
                    raise ConfigurationError(f"{name} must be in [0, 1]; got {s.tolist()}")
                self.friction[name] = s.tolist()
        self._control: Any = None
        self._receive: Any = None
        self._t0: Any = None
        self._last = np.zeros(6)

    @property
    def period(self) -> float:
        """``1 / frequency`` [s]."""
        return 1.0 / self.frequency

    @staticmethod
    def library() -> tuple[ModuleType, ModuleType]:
        """ur_rtde's ``(rtde_control, rtde_receive)`` modules, or a
        :class:`~jointshield.ConfigurationError` saying how to install them.
        """
        try:
            import rtde_control
            import rtde_receive
        except ImportError as exc:
            raise ConfigurationError(
                "URInterface needs ur_rtde: pip install 'jointshield[hardware]' (or pip install ur-rtde)"
            ) from exc
        return rtde_control, rtde_receive

    def command(self, tau: ArrayLike) -> list[float]:
        """The torque list ``directTorque`` takes for ``tau`` ``(6,)`` [N·m, without gravity],
        checked finite; does not connect.
        """
        return vector(tau, 6, "UR torque command").tolist()

    def start(self) -> None:
        """Connect both RTDE interfaces (uploading ur_rtde's control script)."""
        control, receive = self.library()
        self._control = control.RTDEControlInterface(self.ip, self.frequency)
        self._receive = receive.RTDEReceiveInterface(self.ip, self.frequency)
        self._last = np.zeros(6)

    def _active(self) -> tuple[Any, Any]:
        if self._control is None or self._receive is None:
            raise InterfaceError("URInterface is not connected: call start() first (run_loop does)")
        return self._control, self._receive

    def read(self) -> Reading:
        """Start the period (``initPeriod``) and read ``q``, ``qd`` and the last torque sent."""
        control, receive = self._active()
        self._t0 = control.initPeriod()
        q = np.array(receive.getActualQ(), dtype=float)
        v = np.array(receive.getActualQd(), dtype=float)
        return Reading(q, v, self._last.copy())

    def write(self, tau: ArrayLike) -> None:
        """Send ``tau`` ``(6,)`` [N·m, without gravity] and wait for the end of the period.

        Raises :class:`~jointshield.InterfaceError` when ``directTorque`` returns ``False``.
        """
        command = self.command(tau)
        control, _ = self._active()
        if not control.directTorque(command, **self.friction):
            raise InterfaceError(f"the UR at {self.ip} refused directTorque({command})")
        self._last = np.array(command)
        if self._t0 is not None:
            control.waitPeriod(self._t0)

    def stop(self) -> None:
        """Stop ur_rtde's control script and disconnect (the robot leaves direct torque
        control when the calls stop). Never raises.
        """
        control, receive, self._control, self._receive = self._control, self._receive, None, None
        for step in (
            getattr(control, "stopScript", None),
            getattr(control, "disconnect", None),
            getattr(receive, "disconnect", None),
        ):
            if step is None:
                continue
            try:
                step()
            except Exception:  # noqa: BLE001, S110 - stopping must not hide the error that ended the loop
                pass
