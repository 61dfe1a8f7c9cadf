r"""Whether a soak rollout's start can be held at all: a brake-and-return law in the shield's place.

Run ``python -m jointshield.bench.holdable --robot xarm7 --seed 104995`` (with the soak's
``--faults``, ``--shield`` and ``--rate-limited``; by default every rollout draws the
rate-limited actuator). The rollout is the soak's (:func:`~jointshield.bench.soak.run_rollout`):
its start, plant, actuator (the clamp, and the filter where drawn), noise, delay and disturbance,
judged as the soak judges the shield, and a start excursion (a joint that starts inside pushed
past its limit while another is brought back) counted against it too. In the shield's place
runs, for each gain of a grid, the law (:class:`BrakeAndReturn`)

.. math::

    \tau = \operatorname{clip}\big(g(q) + M(q)\,(k_p(\bar q - q) - k_d\,\dot q),\ \pm\tau_{max}\big),
    \qquad \bar q = \operatorname{clip}(q,\ q_{lo} + \delta,\ q_{hi} - \delta)

(:math:`\bar q` on the limited DoFs, :math:`\bar q = q` elsewhere): computed torque, so the
arm's own inertia undoes the coupling between the joints, damping every joint at :math:`k_d` and
pulling a joint further than :math:`\delta` toward a limit back at :math:`k_p`. It knows
nothing of the rate, the filter or the speed limits. A gain that holds shows that a torque within
the rate holds the start; where none holds nothing is shown (one family of laws, not an optimum).
The table prints each gain's deepest crossing (``inf``: never every joint inside), start
excursion and peak speed, after the shield's own.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from ..errors import ConfigurationError
from ..robot import Robot
from .soak import RolloutResult, run_rollout

Array = NDArray[np.float64]

__all__ = ["BrakeAndReturn", "GAINS", "Holding", "holdable", "main"]

#: The grid of ``(k_d [1/s], k_p [1/s²], δ [rad])`` :func:`holdable` tries.
GAINS = tuple(
    (kd, kp, inset) for kd in (5.0, 10.0, 20.0, 40.0) for kp in (0.0, 25.0, 100.0, 400.0) for inset in (0.05, 0.2)
)


class BrakeAndReturn:
    """The law of the module docstring on ``robot``'s model, ``(t, q, v) -> tau`` [N·m]; ``δ``
    (``inset``) is at most a quarter of each limited DoF's range.
    """

    def __init__(self, robot: Robot, kd: float, kp: float, inset: float) -> None:
        if not (kd >= 0.0 and kp >= 0.0 and inset >= 0.0) or not np.isfinite([kd, kp, inset]).all():
            raise ConfigurationError(f"kd, kp and inset must be finite and >= 0; got {kd!r}, {kp!r}, {inset!r}")
        self.model = robot.model
        self.data = robot.model.createData()
        lim = robot.limited
        self.kd, self.kp = float(kd), float(kp)
        self.dofs = np.flatnonzero(lim)
        self.q_index = robot.q_index[lim]
        room = np.minimum(float(inset), 0.25 * (robot.upper[lim] - robot.lower[lim]))
        self.lower, self.upper = robot.lower[lim] + room, robot.upper[lim] - room
        effort = np.asarray(robot.effort_limit, dtype=float)
        self.effort = np.where(effort > 0.0, effort, np.inf)

    def __call__(self, t: float, q: Array, v: Array) -> Array:
        acc = -self.kd * np.asarray(v, dtype=float)
        ql = q[self.q_index]
        acc[self.dofs] += self.kp * (np.clip(ql, self.lower, self.upper) - ql)
        mass = pin.crba(self.model, self.data, q)
        mass = np.triu(mass) + np.triu(mass, 1).T
        tau = pin.computeGeneralizedGravity(self.model, self.data, q) + mass @ acc
        return np.clip(tau, -self.effort, self.effort)


@dataclass(frozen=True)
class Holding:
    """One gain's run: ``(kd, kp, inset)`` and the rollout's result."""

    kd: float
    kp: float
    inset: float
    result: RolloutResult

    @property
    def holds(self) -> bool:
        """Finite torques, no joint that starts inside its limits pushed past them, and every
        limit held once every joint is inside.
        """
        r = self.result
        return r.finite and r.violation_depth == 0.0 and r.start_excursion == 0.0


def _run(task: tuple[str, int, str, str, float, float, float, float]) -> Holding:
    robot, seed, faults, shield_kind, rate_limited, kd, kp, inset = task

    def law(r: Robot) -> BrakeAndReturn:
        return BrakeAndReturn(r, kd, kp, inset)

    return Holding(kd, kp, inset, run_rollout(robot, seed, faults, shield_kind, rate_limited, in_place=law))


def holdable(
    robot: str,
    seed: int,
    faults: str = "envelope",
    shield_kind: str = "told",
    rate_limited: float = 1.0,
    gains: Sequence[tuple[float, float, float]] = GAINS,
    jobs: int = 1,
) -> list[Holding]:
    """The soak's rollout ``seed`` on ``robot`` run with :class:`BrakeAndReturn` at each of
    ``gains`` in the shield's place, in ``jobs`` processes; in the order of ``gains``.
    """
    if jobs < 1:
        raise ConfigurationError(f"jobs must be >= 1; got {jobs}")
    tasks = [(robot, seed, faults, shield_kind, rate_limited, kd, kp, inset) for kd, kp, inset in gains]
    if jobs == 1:
        return [_run(t) for t in tasks]
    with multiprocessing.get_context("fork").Pool(jobs) as pool:
        return pool.map(_run, tasks)


def main(argv: Sequence[str] | None = None) -> int:
    """Print the shield's result and each gain's; returns 0."""
    from ..cli import holdable_parser

    args = holdable_parser().parse_args(None if argv is None else list(argv))
    own = run_rollout(args.robot, args.seed, args.faults, args.shield, args.rate_limited)
    runs = holdable(args.robot, args.seed, args.faults, args.shield, args.rate_limited, jobs=args.jobs)
    print(f"{args.robot} seed {args.seed}: {own.rollout}")
    print("| law | k_d [1/s] | k_p [1/s²] | δ [rad] | deepest crossing [rad] | start excursion [rad] | peak v/v_max |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    rows = [("shield", "", "", "", own)]
    rows += [("brake and return", f"{h.kd:g}", f"{h.kp:g}", f"{h.inset:g}", h.result) for h in runs]
    for law, kd, kp, inset, r in rows:
        print(f"| {law} | {kd} | {kp} | {inset} | {r.violation_depth:.4g} | {r.start_excursion:.4g} | "
              f"{r.peak_speed_ratio:.3g} |")  # fmt: skip
    held = sum(h.holds for h in runs)
    shield = "holds" if own.violation_depth == 0.0 and own.start_excursion == 0.0 else "does not"
    print(f"\n{held} of {len(runs)} gains hold every limit without a start excursion; the shield {shield}")
    return 0


if __name__ == "__main__":
    from ..cli import run_tool

    raise SystemExit(run_tool(main, "python -m jointshield.bench.holdable"))
