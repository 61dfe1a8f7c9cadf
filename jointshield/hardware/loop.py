r"""The real control loop: read, nominal torque, shield, write, once per period.

Each period :func:`run_loop` reads ``(q, v, applied)`` from a
:class:`~jointshield.hardware.TorqueInterface`, asks the controller for its nominal torque at
the loop's time :math:`t = k\,\Delta t`, passes both to
:meth:`Shield.torque(q, v, tau_nominal, applied=applied) <jointshield.Shield.torque>` and writes
the result. Every value that crosses the loop is checked: a reading with the wrong shape or a
non-finite entry, a controller output or a shield output that is not a finite ``(nv,)`` vector
raises :class:`~jointshield.InvalidInputError` before anything is written that period, so the
robot is never sent NaN. The interface is stopped on the way out, after an error too.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import ConfigurationError, InvalidInputError
from ..robot import Robot
from ..shield import Shield
from ..validation import real_array, real_number, vector
from .interface import Reading, TorqueInterface

Array = NDArray[np.float64]

__all__ = ["LoopResult", "run_loop"]


@dataclass
class LoopResult:
    """What a :func:`run_loop` did.

    Attributes
    ----------
    periods:
        Torques written (control periods run).
    duration:
        ``periods · period`` [s].
    largest_change:
        Largest change of a written torque against the one before it, over the joints [N·m]
        (the first against the torque applied at the start, where known).
    shielded_periods:
        Periods in which the written torque differed from the nominal one.
    min_margin:
        Per DoF ``(nv,)``, the smallest distance to a limit over the readings [rad] (negative:
        a reading past a limit).
    """

    periods: int
    duration: float
    largest_change: float
    shielded_periods: int
    min_margin: Array


def run_loop(
    interface: TorqueInterface,
    shield: Shield | None,
    controller: Callable[[float, Array, Array], ArrayLike],
    duration: float,
    *,
    applied: ArrayLike | None = None,
) -> LoopResult:
    """Run ``controller`` through ``shield`` on ``interface`` for ``duration`` [s].

    Parameters
    ----------
    interface:
        The robot's torque interface; started here and stopped on the way out.
    shield:
        The shield, built for the interface's period (``control_dt``); tell it the robot's
        rate limit and whether the robot adds gravity (``torque_rate=``, ``gravity="robot"``).
        Each period it gets the applied torque the interface reports. ``None`` writes the
        nominal torque unchanged (a comparison run; never on a real arm).
    controller:
        ``(t, q, v) -> tau_nominal`` [N·m], ``(nv,)``; without gravity when the shield has
        ``gravity="robot"``.
    duration:
        Length of the run [s]; ``round(duration / period)`` periods.
    applied:
        The torque applied at the start ``(nv,)`` [N·m], for an interface that does not report
        it. A rate-limited shield needs it on the first period from here, from the interface,
        or from :meth:`Shield.reset <jointshield.Shield.reset>`.

    Raises
    ------
    InvalidInputError
        A reading, the controller's output or the shield's output is not a finite vector of
        the right shape, or a rate-limited shield is not told the torque applied at the start.
        Nothing is written in that period.
    ConfigurationError
        The shield's ``control_dt`` is not the interface's period, or it has a ``latency``.
    """
    robot, n = _check_setup(interface, shield, controller, duration)
    name = type(interface).__name__
    start = None if applied is None else vector(applied, robot.nv, "applied")
    last = start
    largest, shielded = 0.0, 0
    margin = np.full(robot.nv, np.inf)
    interface.start()
    try:
        for k in range(n):
            q, v, reported = _reading(interface.read(), robot, name, k)
            margin = np.minimum(margin, robot.limit_distance(q))
            now = reported if reported is not None else start if k == 0 else None
            if k == 0 and now is None and _needs_history(shield):
                raise InvalidInputError(
                    f"{name} reports no applied torque and the shield, which has a torque_rate, has no torque "
                    "history: pass applied= to run_loop (the torque the robot applies now) or call "
                    "shield.reset(applied) before the loop; nothing was written"
                )
            t = k * interface.period
            nominal = vector(controller(t, q.copy(), v.copy()), robot.nv, f"controller output at t={t:.6g} s")
            tau = nominal if shield is None else shield.torque(q, v, nominal, applied=now)
            tau = vector(tau, robot.nv, f"shield output at t={t:.6g} s")
            reference = now if now is not None else last
            if reference is not None:
                largest = max(largest, float(np.max(np.abs(tau - reference))))
            shielded += int(not np.array_equal(tau, nominal))
            interface.write(tau)
            last = tau
    finally:
        interface.stop()
    return LoopResult(n, n * interface.period, largest, shielded, margin)


def _check_setup(
    interface: TorqueInterface, shield: Shield | None, controller: object, duration: float
) -> tuple[Robot, int]:
    """The robot and the number of periods, or a :class:`ConfigurationError`."""
    if not isinstance(interface, TorqueInterface):
        raise ConfigurationError(
            f"interface must be a jointshield.hardware.TorqueInterface; got {type(interface).__name__}"
        )
    if shield is not None and not isinstance(shield, Shield):
        raise ConfigurationError(f"shield must be a jointshield.Shield or None; got {type(shield).__name__}")
    if not callable(controller):
        raise ConfigurationError(f"controller must be callable (t, q, v) -> tau; got {type(controller).__name__}")
    period = real_number(interface.period, f"{type(interface).__name__}.period")
    if not (math.isfinite(period) and period > 0.0):
        raise ConfigurationError(f"the interface's period must be a positive number of seconds; got {period!r}")
    dt = real_number(duration, "duration")
    if not (math.isfinite(dt) and dt >= period * (1.0 - 1e-9)):
        raise ConfigurationError(f"duration must be at least one period ({period!r} s); got {duration!r}")
    robot = getattr(interface, "robot", None)
    if shield is not None:
        if abs(shield.control_dt - period) > 1e-9 * period:
            raise ConfigurationError(
                f"the shield was built for control_dt={shield.control_dt!r} s but {type(interface).__name__} "
                f"runs at a period of {period!r} s; build it with control_dt={period!r}"
            )
        if shield.latency:
            raise ConfigurationError(
                "run_loop calls shield.torque with the applied torque the robot reports; a shield with "
                f"latency={shield.latency} predicts through shield.wrap(...), which run_loop does not use"
            )
        robot = shield.robot
    if not isinstance(robot, Robot):
        raise ConfigurationError(
            "without a shield the interface must have a robot attribute (a jointshield.Robot) to check readings"
        )
    return robot, max(1, int(round(dt / period)))


def _needs_history(shield: Shield | None) -> bool:
    return shield is not None and shield.torque_rate is not None and shield.last_torque is None


def _reading(reading: object, robot: Robot, name: str, k: int) -> tuple[Array, Array, Array | None]:
    """The checked ``(q, v, applied)`` of one reading, or an :class:`InvalidInputError`."""
    where = f"{name}.read() at period {k}"
    if isinstance(reading, Reading):
        parts = tuple(reading)
    elif isinstance(reading, tuple) and len(reading) == 3:
        parts = reading
    else:
        raise InvalidInputError(
            f"{where} must return (q, v, applied); got {type(reading).__name__}; nothing was written"
        )
    q, v, applied = parts
    return (
        _entry(q, robot.nq, "q", where),
        _entry(v, robot.nv, "v", where),
        None if applied is None else _entry(applied, robot.nv, "applied", where),
    )


def _entry(x: object, n: int, what: str, where: str) -> Array:
    arr = real_array(x, f"{where}: {what}", InvalidInputError)
    if arr.shape != (n,):
        raise InvalidInputError(f"{where}: {what} must have shape ({n},); got {arr.shape}; nothing was written")
    bad = np.flatnonzero(~np.isfinite(arr)).tolist()
    if bad:
        raise InvalidInputError(
            f"{where}: {what} has non-finite entries at indices {bad} ({arr.tolist()}); nothing was written"
        )
    return arr
