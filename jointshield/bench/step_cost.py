"""Cost of one shield step against one bare :func:`pinocchio.aba` on the same robot and state.

Run ``python -m jointshield.bench.step_cost [--robots panda ur5 talos_reduced] [--repeat N]
[--step both|compiled|python]``. Both are timed in this process with :mod:`timeit` (best of
``repeat`` rounds), for a state away from the limits (the shield's transparent path) and a state
with every limited joint inside its band (the barrier's one-ABA fast path), for the compiled step
and the Python step (:mod:`jointshield.shield.compiled`; ``both``, the default, times each one
that is there).
"""

from __future__ import annotations

import timeit
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Literal

import numpy as np
import pinocchio as pin

from ..errors import ConfigurationError
from ..robot import EXAMPLE_ROBOTS, Robot, example_robot_data_dir
from ..shield import Shield, compiled

__all__ = ["StepCost", "load_bench_robot", "main", "measure"]

#: Extra robots for the benchmark: a 32-DoF fixed-base humanoid with every joint limited.
EXTRA_ROBOTS = {
    "talos_reduced": "talos_data/robots/talos_reduced.urdf",
    "talos_full": "talos_data/robots/talos_full_v2.urdf",
}
DEFAULT_ROBOTS = ("panda", "ur5", "talos_reduced")


@dataclass(frozen=True)
class StepCost:
    """Timing of one robot at one state.

    Attributes
    ----------
    robot:
        Robot name.
    nv:
        Velocity size.
    state:
        ``"free"`` (every joint outside its band) or ``"band"`` (every limited joint in its band).
    step:
        The shield's step: ``"compiled"`` or ``"python"``.
    aba_us:
        Best time of one :func:`pinocchio.aba` [µs].
    shield_us:
        Best time of one :meth:`Shield.torque` [µs].
    """

    robot: str
    nv: int
    state: str
    step: str
    aba_us: float
    shield_us: float

    @property
    def ratio(self) -> float:
        """``shield_us / aba_us``."""
        return self.shield_us / self.aba_us


def load_bench_robot(name: str) -> Robot:
    """Load an example robot by name, or one of :data:`EXTRA_ROBOTS` as a fixed-base model."""
    if name in EXTRA_ROBOTS:
        return Robot.from_urdf(example_robot_data_dir() / EXTRA_ROBOTS[name], name=name)
    if name not in EXAMPLE_ROBOTS:
        from ..errors import UnknownRobotError

        raise UnknownRobotError(name, [*EXAMPLE_ROBOTS, *EXTRA_ROBOTS])
    return Robot.from_example(name)


def _states(
    robot: Robot, shield: Shield, rng: np.random.Generator
) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    lim = np.flatnonzero(robot.limited)
    band = shield.parameters.band
    free = robot.neutral()
    inside = robot.neutral()
    for i in lim:
        # The middle of the range is outside both bands (a band is at most 45 % of the range).
        room = 0.5 * (0.5 * (robot.upper[i] - robot.lower[i]) - band[i])
        free[robot.q_index[i]] += rng.uniform(-room, room)
        inside[robot.q_index[i]] = robot.upper[i] - 0.5 * band[i]
    vmax = robot.speed_limit(1.0)
    v = 0.01 * vmax * rng.uniform(-1.0, 1.0, robot.nv)
    data = robot.model.createData()
    tau = 0.1 * np.array(pin.computeGeneralizedGravity(robot.model, data, free))
    return {"free": (free, v, tau), "band": (inside, v, tau)}


def measure(
    robot: Robot,
    repeat: int = 7,
    number: int | None = None,
    seed: int = 0,
    step: Literal["compiled", "python"] = "python",
) -> list[StepCost]:
    """Time :meth:`Shield.torque` and a bare :func:`pinocchio.aba` at a free and an in-band state.

    Parameters
    ----------
    robot:
        The robot (needs at least one limited joint).
    repeat:
        Rounds of :mod:`timeit`; the best round is kept.
    number:
        Calls per round (default: chosen so that a round lasts about 0.05 s).
    seed:
        Seed of the free state.
    step:
        The shield's step, ``"compiled"`` or ``"python"`` (:class:`~jointshield.Shield`'s
        ``step``).
    """
    if repeat < 1:
        raise ConfigurationError(f"repeat must be >= 1; got {repeat!r}")
    shield = Shield(robot, step=step)
    model = robot.model
    data = model.createData()
    out = []
    for state, (q, v, tau) in _states(robot, shield, np.random.default_rng(seed)).items():
        if state == "band" and not shield.in_band(q).any():
            raise ConfigurationError(f"the in-band state of {robot.name} is not in a band")

        def aba(q: np.ndarray = q, v: np.ndarray = v, tau: np.ndarray = tau) -> None:
            pin.aba(model, data, q, v, tau)

        def shielded(q: np.ndarray = q, v: np.ndarray = v, tau: np.ndarray = tau) -> None:
            shield.torque(q, v, tau)

        times = []
        for fn in (aba, shielded):
            timer = timeit.Timer(fn)
            n = number if number is not None else max(1, timer.autorange()[0] // 4)
            times.append(min(timer.repeat(repeat=repeat, number=n)) / n * 1e6)
        out.append(StepCost(robot.name, robot.nv, state, shield.step, times[0], times[1]))
    return out


def format_table(results: Sequence[StepCost]) -> str:
    """Format the results as a Markdown table."""
    lines = [
        "| robot | nv | state | step | aba [µs] | shield.torque [µs] | ratio |",
        "|---|---:|---|---|---:|---:|---:|",
    ]
    for r in results:
        lines.append(
            f"| {r.robot} | {r.nv} | {r.state} | {r.step} | {r.aba_us:.2f} | {r.shield_us:.2f} | {r.ratio:.1f} |"
        )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark and print the table; returns the exit status."""
    from ..cli import step_cost_parser

    args = step_cost_parser().parse_args(None if argv is None else list(argv))
    steps: list[Literal["compiled", "python"]] = ["compiled", "python"] if args.step == "both" else [args.step]
    if args.step == "both" and not compiled.available():
        steps = ["python"]
    results: list[StepCost] = []
    for name in args.robots:
        robot = load_bench_robot(name)
        for step in steps:
            results += measure(robot, repeat=args.repeat, number=args.number, step=step)
    if args.json:
        import json

        print(json.dumps([{**asdict(r), "ratio": r.ratio} for r in results], indent=2))
    else:
        print(format_table(results))
    return 0


if __name__ == "__main__":
    from ..cli import run_tool

    raise SystemExit(run_tool(main, "python -m jointshield.bench.step_cost"))
