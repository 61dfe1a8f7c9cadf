"""The torque interface of a robot: read the state, write a torque, once per control period.

A :class:`TorqueInterface` is what :func:`~jointshield.hardware.run_loop` talks to. Each
period it reads a :class:`Reading` (blocking until the robot's next state on real hardware),
and writes one torque, which the robot holds until the next write.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from types import TracebackType
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

__all__ = ["Reading", "TorqueInterface"]


class Reading(NamedTuple):
    """One period's measurement; unpacks as ``q, v, applied = interface.read()``.

    Attributes
    ----------
    q:
        Joint positions ``(nq,)`` [rad].
    v:
        Joint velocities ``(nv,)`` [rad/s].
    applied:
        The torque the robot applies now as it reports it ``(nv,)`` [N·m]: the last command
        that went through, without gravity where the robot adds gravity itself (Franka's
        ``tau_J_d``). ``None`` where the robot does not report it.
    """

    q: Array
    v: Array
    applied: Array | None


class TorqueInterface(ABC):
    """A robot's torque interface, one read and one write per control period.

    Subclasses implement :attr:`period`, :meth:`read` and :meth:`write`, and, where the robot
    needs it, :meth:`start` (connect, enter torque control) and :meth:`stop` (leave it).
    :func:`~jointshield.hardware.run_loop` calls :meth:`start` once, then :meth:`read` and
    :meth:`write` alternately, and :meth:`stop` at the end, also after an error. The interface
    is also a context manager that starts and stops it.
    """

    @property
    @abstractmethod
    def period(self) -> float:
        """The control period [s]: the time between two reads."""

    @abstractmethod
    def read(self) -> Reading:
        """The state now (on a real robot: blocks until its next state arrives)."""

    @abstractmethod
    def write(self, tau: Array) -> None:
        """Send the torque ``(nv,)`` [N·m] the robot holds until the next write."""

    def start(self) -> None:  # noqa: B027 - a no-op by default, not abstract
        """Connect and enter torque control (default: nothing to do)."""

    def stop(self) -> None:  # noqa: B027 - a no-op by default, not abstract
        """Leave torque control and disconnect (default: nothing to do). Must not raise: it
        runs after errors too.
        """

    def __enter__(self) -> TorqueInterface:
        self.start()
        return self

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, traceback: TracebackType | None
    ) -> None:
        self.stop()
