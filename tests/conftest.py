"""Fixtures shared by the core tests, built from the public API only (no ``jointshield.bench``)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest

import jointshield as js
from jointshield.inertia import scale_inertias


def _scaled_plant(robot: js.Robot, scale: float) -> js.Robot:
    """A copy of ``robot`` whose link masses and inertias are multiplied by ``scale``."""
    return js.Robot(scale_inertias(robot.model, scale), name=f"{robot.name}×{scale:g}")


@pytest.fixture
def scaled_plant() -> Callable[[js.Robot, float], js.Robot]:
    """``scaled_plant(robot, scale)``: a plant whose masses and inertias are ``scale`` times the robot's."""
    return _scaled_plant


@dataclass(frozen=True)
class PushRun:
    """The smallest margin [rad] (negative: crossed) of a run and the joint where it was."""

    min_margin: float
    worst_joint: str


def _push_past_limits(
    robot: js.Robot,
    *,
    duration: float,
    control_dt: float = 1e-3,
    plant: js.Robot | None = None,
    q_noise: float = 0.0,
    v_noise: float = 0.0,
    delay: int = 0,
    seed: int = 0,
    **shield_options: object,
) -> PushRun:
    """A shielded joint PD (``kp`` 200, ``kd`` 20) from the neutral configuration to 0.3 rad past
    every upper limit, with the loop's faults as keywords and ``shield_options`` for the shield."""
    shield = js.Shield(robot, control_dt=control_dt, **shield_options)  # type: ignore[arg-type]
    lim = robot.limited
    nominal = js.JointPD(robot, robot.past_limit_target(0.3), kp=200.0, kd=20.0)
    traj = js.simulate(
        robot,
        shield.wrap(nominal),
        robot.neutral(),
        duration=duration,
        control_dt=control_dt,
        plant=plant,
        q_noise=q_noise,
        v_noise=v_noise,
        delay=delay,
        seed=seed,
    )
    m = traj.min_margin
    worst = int(np.flatnonzero(lim)[np.argmin(m[lim])])
    return PushRun(float(m[worst]), robot.dof_names[worst])


@pytest.fixture
def push_past_limits() -> Callable[..., PushRun]:
    """``push_past_limits(robot, duration=…, delay=…, q_noise=…, latency=…)``: see :func:`_push_past_limits`."""
    return _push_past_limits
