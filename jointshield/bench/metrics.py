r"""Metrics of a rollout and of a cell (robot × scenario × method), and the viability grid.

All metrics read a :class:`~jointshield.Trajectory`, the robot and the band mask; none of them
knows how the torque was produced. Besides the crossings, effort and chatter of
:class:`RolloutMetrics`:

Transparency (:func:`mid_range`)
    How far the command strays from the nominal torque where a safety layer has no business
    acting: over the *mid-range* samples, those at which every limited joint is outside its band
    and slower than :data:`MID_RANGE_SPEED` of its velocity limit, ``transparency_nm`` is the largest
    :math:`|\mathrm{clip}(\tau_{k,i}) - \mathrm{clip}(\tau^{nom}_{k,i})|` [N·m] over every joint
    (both clipped to the effort limits, as the plant clips them: a command past them that the
    plant would clip to the same torque is no intervention) and ``transparency`` the largest such
    difference over the joint's effort limit. Behind a torque-rate limit a sample is mid-range
    only where the nominal is also within :math:`R\,\Delta t` of the command before it: a
    nominal the interface could not follow is no question of the layer's staying out of the way.
    Both are 0 when no sample is mid-range.

Torque rate (:func:`torque_steps`)
    ``max_torque_step``: the largest change :math:`|\tau_{k,i} - \tau_{k-1,i}|` [N·m] of the
    command between consecutive control periods, over every joint (the first period against the
    torque the actuator starts from, where there is one). ``torque_step_ratio``: the largest
    :math:`|\Delta\tau_{k,i}| / (R_i\,\Delta t)` where a torque-rate limit :math:`R` applies
    (above 1: faster than the interface allows). ``rate_excess_steps``: the periods whose command
    changed faster than :math:`R` against the last command that went through the actuator
    (``Trajectory.meta["rate_excess_steps"]``, counted by :class:`~jointshield.ActuatorState`; a
    Franka aborts at the first).

Wrong-way motion, the minimal-intervention metric (:func:`wrong_way`, :func:`wrong_band`)
    ``wrong_way``: the control periods, with every limited joint outside its band, in which a
    joint's velocity reverses from the direction its nominal torque pushes it to the other
    while that torque keeps its sign. A reversal is a change of sign between consecutive samples
    with :math:`|v| >` :data:`REVERSAL_SPEED` (samples slower than that are passed over, so a
    velocity that crosses zero slowly counts once), and the nominal torque must keep its sign,
    and every joint stay outside its band, at every sample from the one before the reversal to
    the one after; a reversal toward the nominal torque is that torque's own work and is not
    counted. ``wrong_band``: the joints whose nominal torque has pushed toward one limit
    (kept one sign) from the start and that enter the band of the other limit (being outside it
    at an earlier sample). A transparent shield scores what the unshielded arm scores.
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
    "mid_range",
    "rollout_metrics",
    "torque_steps",
    "viability_grid",
    "viable_by_braking",
    "wrong_band",
    "wrong_way",
]

#: Speed [rad/s] below which a sample's velocity has no sign for :func:`wrong_way`.
REVERSAL_SPEED = 1e-3
#: Share of a joint's velocity limit below which a sample can be mid-range (transparency): a
#: layer that holds the velocity limits acts before them (the next period's speed, and behind a
#: torque-rate limit the acceleration's ramp-down), so a nominal near them is no question of
#: staying out of the way.
MID_RANGE_SPEED = 0.5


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
        Largest ``|clip(tau_i) - clip(tau_nom,i)| / effort_i`` over the mid-range steps, every limited
        joint outside its band and slower than half its velocity limit, and behind a torque-rate limit the
        nominal within ``R·dt`` of the command before (0 when there are none).
    max_torque_step:
        Largest per-period change of the command [N·m] (see the module docstring).
    torque_step_ratio:
        Largest per-period change over ``R·dt`` (``nan`` without a torque-rate limit).
    rate_excess_steps:
        Periods whose command changed faster than the actuator's rate limit (``-1``: no actuator).
    wrong_way:
        Periods of wrong-way motion outside every band (see the module docstring).
    wrong_band:
        Joints pushed toward one limit that entered the band of the other.
    transparency_nm:
        Largest ``|clip(tau_i) - clip(tau_nom,i)|`` [N·m] over the mid-range steps (0 when there are none).
    """

    violated: bool
    depth: float
    min_norm_margin: float
    peak_effort: float
    chatter: float
    transparency: float
    max_torque_step: float = 0.0
    torque_step_ratio: float = math.nan
    rate_excess_steps: int = -1
    wrong_way: int = 0
    wrong_band: int = 0
    transparency_nm: float = 0.0


def mid_range(robot: Robot, q: Array, v: Array, band: Array) -> NDArray[np.bool_]:
    """The mid-range samples ``(N,)`` of configurations ``q`` ``(N, nq)`` [rad] and velocities
    ``v`` ``(N, nv)`` [rad/s]: every limited joint more than its ``band`` ``(nv,)`` [rad] from
    both limits and slower than :data:`MID_RANGE_SPEED` of its velocity limit (no limit where the
    robot has none).
    """
    lim = robot.limited
    x = q[:, robot.q_index[lim]]
    outside = (x - robot.lower[lim] >= band[lim]) & (robot.upper[lim] - x >= band[lim])
    slow = np.abs(v[:, lim]) < MID_RANGE_SPEED * robot.speed_limit()[lim]
    return np.asarray((outside & slow).all(axis=1), dtype=bool)


def torque_steps(
    tau: Array, control_dt: float, torque_rate: Array | None = None, initial: Array | None = None
) -> tuple[float, float]:
    """``(max |Δτ| [N·m], max |Δτ_i| / (R_i dt))`` of the commands ``tau`` ``(N, nv)`` [N·m],
    one per control period of ``control_dt`` [s]; the first against ``initial`` ``(nv,)`` when
    given. The ratio is ``nan`` without ``torque_rate`` ``(nv,)`` [N·m/s]; rows with a NaN are
    left out (a trajectory stopped at a crossing).
    """
    rows = tau[np.all(np.isfinite(tau), axis=1)]
    if initial is not None:
        rows = np.vstack([np.asarray(initial, dtype=float)[None, :], rows])
    if rows.shape[0] < 2:
        return 0.0, (math.nan if torque_rate is None else 0.0)
    step = np.abs(np.diff(rows, axis=0))
    ratio = math.nan if torque_rate is None else float((step / (np.asarray(torque_rate) * control_dt)).max())
    return float(step.max()), ratio


def wrong_way(v: Array, nominal: Array, free: NDArray[np.bool_], speed: float = REVERSAL_SPEED) -> int:
    """The periods of wrong-way motion (module docstring) in velocities ``v`` ``(N, nv)``
    [rad/s] and nominal torques ``(N, nv)`` [N·m] sampled together, ``free`` ``(N,)`` the
    samples with every limited joint outside its band; a reversal is counted at the period that
    ends at its first sample past ``speed`` [rad/s] the other way.
    """
    periods: set[int] = set()
    sign_nom = np.sign(nominal)
    for i in range(v.shape[1]):
        moving = np.flatnonzero(np.abs(v[:, i]) > speed)
        if moving.size < 2:
            continue
        s = np.sign(v[moving, i])
        for f in np.flatnonzero(s[1:] != s[:-1]):
            a, b = moving[f], moving[f + 1]
            push = sign_nom[a : b + 1, i]
            if push[0] == s[f] and np.all(push == push[0]) and free[a : b + 1].all():
                periods.add(int(b) - 1)
    return len(periods)


def wrong_band(nominal: Array, in_lower: NDArray[np.bool_], in_upper: NDArray[np.bool_]) -> int:
    """The joints (module docstring) pushed toward one limit that enter the other's band, from
    the nominal torques ``(N, n)`` [N·m] and the masks ``(N, n)`` of the samples in the lower and
    the upper band, over the same ``n`` joints.
    """
    count = 0
    for i in range(nominal.shape[1]):
        s = np.sign(nominal[:, i])
        if s.size == 0 or s[0] == 0.0:
            continue
        pushed = np.cumprod(s == s[0]).astype(bool)
        other = in_lower[:, i] if s[0] > 0 else in_upper[:, i]
        was_out = np.concatenate([[False], np.maximum.accumulate(~other)[:-1]])
        count += bool((other & pushed & was_out).any())
    return count


def rollout_metrics(
    traj: Trajectory, robot: Robot, band: Array, torque_rate: Array | None = None, initial: Array | None = None
) -> RolloutMetrics:
    """Compute :class:`RolloutMetrics`.

    Parameters
    ----------
    traj:
        The rollout.
    robot:
        The robot (limits, effort limits).
    band:
        Band width per DoF ``(nv,)`` [rad] (the shield's, used for every method alike).
    torque_rate:
        The torque-rate limit ``(nv,)`` [N·m/s] the rollout's actuator had, if any.
    initial:
        The torque ``(nv,)`` [N·m] the actuator held at the start, if any.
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
    free = np.asarray(~inband.any(axis=1), dtype=bool)
    mid = mid_range(robot, q, traj.v[:-1], band) & np.all(np.isfinite(tau - nom), axis=1)
    if torque_rate is not None and tau.shape[0]:
        dt = float(traj.meta.get("control_dt", 1e-3))
        before = np.vstack([tau[:1] if initial is None else np.asarray(initial, dtype=float)[None, :], tau[:-1]])
        mid &= np.all(np.abs(nom - before) <= np.asarray(torque_rate) * dt * (1.0 + 1e-9), axis=1)
    off = np.abs(np.clip(tau, -eff, eff) - nom)[mid]
    transparency = float((off / eff).max()) if off.size else 0.0
    step, ratio = torque_steps(tau, float(traj.meta.get("control_dt", 1e-3)), torque_rate, initial)
    valid = np.all(np.isfinite(traj.tau_nominal[:-1]), axis=1)
    nominal = traj.tau_nominal[:-1][valid]
    in_lo, in_up = (qd - robot.lower[lim] < band[lim])[valid], (robot.upper[lim] - qd < band[lim])[valid]
    excess = traj.meta.get("rate_excess_steps", 0) if traj.meta.get("actuator") is not None else -1
    return RolloutMetrics(
        violated=bool((margin < 0.0).any()),
        depth=depth,
        min_norm_margin=float((mmin / span).min()),
        peak_effort=float(np.nanmax(np.abs(scaled))) if tau.size else 0.0,
        chatter=chatter,
        transparency=transparency,
        max_torque_step=step,
        torque_step_ratio=ratio,
        rate_excess_steps=int(excess),
        wrong_way=wrong_way(traj.v[:-1][valid], nominal, free[valid]),
        wrong_band=wrong_band(nominal[:, lim], in_lo, in_up),
        transparency_nm=float(off.max()) if off.size else 0.0,
    )


def aggregate(metrics: Sequence[RolloutMetrics]) -> dict[str, float | int]:
    """Combine the rollouts of one cell: counts (summed: violations, rate-excess periods, wrong-way
    periods and joints), worst depth and margin, largest ratios and torque steps; ``nan`` where no
    rollout has a value (no actuator, no rate limit).
    """
    if not metrics:
        return {
            "rollouts": 0,
            "violations": 0,
            "depth_rad": 0.0,
            "min_norm_margin": math.nan,
            "peak_effort": math.nan,
            "chatter": math.nan,
            "transparency": math.nan,
            "transparency_nm": math.nan,
            "rate_excess_steps": math.nan,
            "max_torque_step": math.nan,
            "torque_step_ratio": math.nan,
            "wrong_way": 0,
            "wrong_band": 0,
        }
    excess = [m.rate_excess_steps for m in metrics if m.rate_excess_steps >= 0]
    ratios = [m.torque_step_ratio for m in metrics if not math.isnan(m.torque_step_ratio)]
    return {
        "rollouts": len(metrics),
        "violations": sum(m.violated for m in metrics),
        "depth_rad": max(m.depth for m in metrics),
        "min_norm_margin": min(m.min_norm_margin for m in metrics),
        "peak_effort": max(m.peak_effort for m in metrics),
        "chatter": max(m.chatter for m in metrics),
        "transparency": max(m.transparency for m in metrics),
        "transparency_nm": max(m.transparency_nm for m in metrics),
        "rate_excess_steps": sum(excess) if excess else math.nan,
        "max_torque_step": max(m.max_torque_step for m in metrics),
        "torque_step_ratio": max(ratios) if ratios else math.nan,
        "wrong_way": sum(m.wrong_way for m in metrics),
        "wrong_band": sum(m.wrong_band for m in metrics),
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
