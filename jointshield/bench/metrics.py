"""Metrics of a rollout and of a cell (robot × scenario × method), and the viability grid.

All metrics read a :class:`~jointshield.Trajectory`, the robot and the band mask; none of them
knows how the torque was produced.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..controllers import GravityCompensation
from ..robot import Robot
from ..simulation import simulate
from ..trajectory import Trajectory

Array = NDArray[np.float64]

__all__ = [
    "RolloutMetrics",
    "ViabilityState",
    "aggregate",
    "brake_controller",
    "rollout_metrics",
    "viability_grid",
    "viable_by_braking",
]


@dataclass(frozen=True)
class RolloutMetrics:
    """Metrics of one rollout.

    Attributes
    ----------
    violated:
        Whether a limited joint crossed a limit.
    depth:
        Deepest crossing, ``max(0, -min margin)`` [rad].
    min_norm_margin:
        Smallest margin divided by the joint's range over the limited joints (negative when violated).
    peak_effort:
        Largest ``|tau| / effort_limit`` of the commanded torque.
    chatter:
        Largest per-step ``|Δtau_i| / effort_i`` over the steps at which joint ``i`` is in its band
        at both ends of the step (0 when never in a band).
    transparency:
        Largest ``|tau_i - clip(tau_nom,i)| / effort_i`` over the steps at which every joint is
        outside its band (0 when there are none).
    """

    violated: bool
    depth: float
    min_norm_margin: float
    peak_effort: float
    chatter: float
    transparency: float


def rollout_metrics(traj: Trajectory, robot: Robot, band: Array) -> RolloutMetrics:
    """Compute :class:`RolloutMetrics`.

    Parameters
    ----------
    traj:
        The rollout.
    robot:
        The robot (limits, effort limits).
    band:
        Band width per DoF ``(nv,)`` [rad] (the shield's, used for every method alike).
    """
    lim = robot.limited
    eff = np.asarray(robot.effort_limit, dtype=float)
    margin = traj.margin[:, lim]
    span = (robot.upper - robot.lower)[lim]
    mmin = margin.min(axis=0)
    depth = float(max(0.0, -mmin.min()))
    tau = traj.tau[:-1]
    nom = np.clip(traj.tau_nominal[:-1], -eff, eff)
    q = traj.q[:-1]
    qd = q[:, robot.q_index[lim]]
    dist = np.minimum(qd - robot.lower[lim], robot.upper[lim] - qd)
    inband = np.zeros((tau.shape[0], robot.nv), dtype=bool)
    inband[:, lim] = dist < band[lim]
    scaled = tau / eff
    chatter = 0.0
    if tau.shape[0] > 1:
        both = inband[1:] & inband[:-1]
        d = np.abs(np.diff(scaled, axis=0))
        if both.any():
            chatter = float(d[both].max())
    free = ~inband.any(axis=1)
    transparency = float((np.abs(tau - nom)[free] / eff).max()) if free.any() else 0.0
    return RolloutMetrics(
        violated=bool((margin < 0.0).any()),
        depth=depth,
        min_norm_margin=float((mmin / span).min()),
        peak_effort=float(np.nanmax(np.abs(scaled))) if tau.size else 0.0,
        chatter=chatter,
        transparency=transparency,
    )


def aggregate(metrics: Sequence[RolloutMetrics]) -> dict[str, float | int]:
    """Combine the rollouts of one cell: counts, worst depth and margin, largest ratios."""
    if not metrics:
        return {
            "rollouts": 0,
            "violations": 0,
            "depth_rad": 0.0,
            "min_norm_margin": math.nan,
            "peak_effort": math.nan,
            "chatter": math.nan,
            "transparency": math.nan,
        }
    return {
        "rollouts": len(metrics),
        "violations": sum(m.violated for m in metrics),
        "depth_rad": max(m.depth for m in metrics),
        "min_norm_margin": min(m.min_norm_margin for m in metrics),
        "peak_effort": max(m.peak_effort for m in metrics),
        "chatter": max(m.chatter for m in metrics),
        "transparency": max(m.transparency for m in metrics),
    }


@dataclass(frozen=True)
class ViabilityState:
    """One state of the viability grid: joint ``joint`` at ``distance`` [rad] from its
    ``side`` (+1 upper, −1 lower) limit, moving toward it at ``speed`` [rad/s]; the other
    joints in the middle of their limits and at rest.
    """

    joint: int
    side: int
    distance: float
    speed: float

    def initial_state(self, robot: Robot) -> tuple[Array, Array]:
        """``(q0, v0)`` of this state."""
        q0, v0 = robot.neutral(), np.zeros(robot.nv)
        j = self.joint
        q0[robot.q_index[j]] = robot.upper[j] - self.distance if self.side > 0 else robot.lower[j] + self.distance
        v0[j] = self.side * self.speed
        return q0, v0


def viability_grid(
    robot: Robot,
    distances: Sequence[float] = (0.02, 0.05, 0.1),
    speeds: Sequence[float] = (0.33, 0.67, 1.0),
    joints: Sequence[int] | None = None,
) -> list[ViabilityState]:
    """The grid of states: distances as shares of each joint's range, speeds as shares of its
    velocity limit, both sides of every limited joint (or of ``joints``).
    """
    vmax = robot.speed_limit(1.0)
    idx = np.flatnonzero(robot.limited) if joints is None else np.asarray(joints, dtype=int)
    out = []
    for j in idx:
        span = float(robot.upper[j] - robot.lower[j])
        for side in (1, -1):
            for d in distances:
                for s in speeds:
                    out.append(ViabilityState(int(j), side, d * span, s * float(vmax[j])))
    return out


def brake_controller(robot: Robot, state: ViabilityState) -> Callable[[float, Array, Array], Array]:
    """Full-effort braking on ``state.joint`` (against its initial motion), gravity compensation on the others."""
    grav = GravityCompensation(robot)
    j, effort = state.joint, float(robot.effort_limit[state.joint])

    def ctrl(t: float, q: Array, v: Array) -> Array:
        tau = grav(t, q, v)
        tau[j] = -state.side * effort
        return tau

    return ctrl


def viability_duration(robot: Robot, state: ViabilityState, brake_acceleration: float) -> float:
    """Length of a viability rollout [s]: three times the time full braking needs to stop,
    plus 50 ms, between 0.1 s and 1 s.
    """
    a = max(brake_acceleration, 1e-3)
    return float(min(1.0, max(0.1, 0.05 + 3.0 * state.speed / a)))


def viable_by_braking(robot: Robot, state: ViabilityState, duration: float, control_dt: float) -> bool:
    """Whether full-effort braking on the joint keeps it inside its limits (simulated)."""
    q0, v0 = state.initial_state(robot)
    traj = simulate(
        robot, brake_controller(robot, state), q0, v0, duration=duration, control_dt=control_dt, stop_on_violation=True
    )
    return not traj.violated
