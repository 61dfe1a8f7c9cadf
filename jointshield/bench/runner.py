"""Run the benchmark: robots × scenarios × control rates, every method on the same rollouts,
in parallel processes, with resumable results in one CSV file.

``python -m jointshield.bench [--quick] [--robots …] [--scenarios …] [--out DIR] [--jobs N]``
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import sys
import time
from collections.abc import Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from time import perf_counter
from typing import Any

import numpy as np
import pinocchio as pin

from ..controllers import GravityCompensation
from ..errors import ConfigurationError, InvalidInputError, JointShieldError
from ..robot import EXAMPLE_ROBOTS, Robot
from ..shield import Shield
from ..simulation import simulate
from .baselines import METHODS, TimedController, available_methods
from .metrics import (
    RolloutMetrics,
    aggregate,
    rollout_metrics,
    viability_duration,
    viability_grid,
    viable_by_braking,
)
from .scenarios import SCENARIOS, Rollout, get_scenario

__all__ = [
    "COLUMNS",
    "DEFAULT_RATES",
    "QUICK_ROBOTS",
    "Suite",
    "Task",
    "default_robots",
    "load_results",
    "main",
    "run_suite",
    "run_task",
]

#: The columns of ``results.csv``, in order.
COLUMNS = (
    "robot",
    "scenario",
    "method",
    "rate_hz",
    "status",
    "rollouts",
    "violations",
    "depth_rad",
    "min_norm_margin",
    "peak_effort",
    "chatter",
    "transparency",
    "step_us",
    "aba_us",
    "step_ratio",
    "viable_states",
    "held_states",
    "coverage",
    "note",
)
VIABILITY = "viability"
DEFAULT_RATES = (1000.0, 250.0)
QUICK_ROBOTS = ("planar3", "panda", "ur5")
#: Viability grid: distances as shares of the range, speeds as shares of the velocity limit.
GRID = {"full": ((0.02, 0.05, 0.1), (0.33, 0.67, 1.0)), "quick": ((0.05,), (1.0,))}


def default_robots() -> list[str]:
    """The shipped ``planar3`` profile and every example robot jointshield knows."""
    return ["planar3", *EXAMPLE_ROBOTS]


@dataclass(frozen=True)
class Task:
    """One unit of work: every method on every rollout of one scenario, for one robot and rate."""

    robot: str
    spec: str
    scenario: str
    rate_hz: float
    quick: bool
    methods: tuple[str, ...]

    def keys(self) -> list[tuple[str, str, str, str]]:
        return [(self.robot, self.scenario, m, _rate(self.rate_hz)) for m in self.methods]


def _rate(rate_hz: float) -> str:
    return f"{rate_hz:g}"


@cache
def _robot(spec: str) -> Robot:
    return Robot.load(spec)


def _label(spec: str) -> str:
    p = Path(spec)
    return p.stem if p.suffix in (".urdf", ".toml") else spec


def _row(task: Task, method: str, **values: Any) -> dict[str, str]:
    row: dict[str, Any] = {c: "" for c in COLUMNS}
    row.update(robot=task.robot, scenario=task.scenario, method=method, rate_hz=_rate(task.rate_hz), status="ok")
    row.update(values)
    return {k: _fmt(v) for k, v in row.items()}


def _fmt(v: Any) -> str:
    if isinstance(v, bool):
        return str(int(v))
    if isinstance(v, float):
        return "" if math.isnan(v) else f"{v:.6g}"
    return str(v)


def _aba_us(robot: Robot, states: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray]]) -> float:
    model, data = robot.model, robot.model.createData()
    t0 = perf_counter()
    for q, v, tau in states:
        pin.aba(model, data, q, v, tau)
    return (perf_counter() - t0) / max(1, len(states)) * 1e6


def _run(robot: Robot, method: str, rollout: Rollout, control_dt: float) -> tuple[Any, TimedController]:
    ctrl = TimedController(rollout.nominal, METHODS[method].make_filter(robot, control_dt))
    kwargs = dict(
        plant=rollout.plant,
        q_noise=rollout.q_noise,
        v_noise=rollout.v_noise,
        delay=rollout.delay,
        seed=rollout.seed,
        label=f"{method}/{rollout.label}",
    )
    try:
        traj = simulate(robot, ctrl, rollout.q0, rollout.v0, rollout.duration, control_dt, **kwargs)  # type: ignore[arg-type]
    except InvalidInputError:  # the plant diverged (unfiltered runs far past a limit): stop at the crossing
        ctrl = TimedController(rollout.nominal, METHODS[method].make_filter(robot, control_dt))
        traj = simulate(
            robot,
            ctrl,
            rollout.q0,
            rollout.v0,
            rollout.duration,
            control_dt,
            stop_on_violation=True,
            **kwargs,  # type: ignore[arg-type]
        )
    return traj, ctrl


def run_task(task: Task) -> list[dict[str, str]]:
    """Run one task; returns one row per method (see :data:`COLUMNS`)."""
    robot = _robot(task.spec)
    dt = 1.0 / task.rate_hz
    band = Shield(robot, control_dt=dt).parameters.band
    if task.scenario == VIABILITY:
        return _run_viability(task, robot, dt, band)
    rollouts = get_scenario(task.scenario).rollouts(robot, quick=task.quick)
    rows = []
    for method in task.methods:
        results: list[RolloutMetrics] = []
        seconds, calls, aba, last = 0.0, 0, 0.0, None
        for r in rollouts:
            traj, ctrl = _run(robot, method, r, dt)
            results.append(rollout_metrics(traj, robot, band))
            seconds += ctrl.seconds
            calls += ctrl.calls
            last = traj
        if last is not None:
            idx = np.linspace(0, len(last) - 2, min(200, len(last) - 1)).astype(int)
            states = [(last.q[k], last.v[k], np.nan_to_num(last.tau_applied[k])) for k in idx]
            aba = _aba_us(robot, states)
        step = seconds / max(1, calls) * 1e6
        rows.append(
            _row(
                task, method, **aggregate(results), step_us=step, aba_us=aba, step_ratio=step / aba if aba else math.nan
            )
        )
    return rows


def _run_viability(task: Task, robot: Robot, dt: float, band: np.ndarray) -> list[dict[str, str]]:
    dists, speeds = GRID["quick" if task.quick else "full"]
    a_brake = Shield(robot, control_dt=dt).parameters.brake_acceleration
    grid = viability_grid(robot, dists, speeds)
    viable = []
    for s in grid:
        dur = viability_duration(robot, s, float(a_brake[s.joint]))
        if viable_by_braking(robot, s, dur, dt):
            viable.append((s, dur))
    rows = []
    for method in task.methods:
        results = []
        for s, dur in viable:
            q0, v0 = s.initial_state(robot)
            r = Rollout(f"j{s.joint}{s.side:+d}", GravityCompensation(robot), q0, v0, dur, 0)
            traj, _ = _run(robot, method, r, dt)
            results.append(rollout_metrics(traj, robot, band))
        held = sum(not m.violated for m in results)
        agg = aggregate(results)
        cov = held / len(viable) if viable else math.nan
        note = f"{len(grid)} grid states, nominal: gravity compensation"
        rows.append(_row(task, method, **agg, viable_states=len(viable), held_states=held, coverage=cov, note=note))
    return rows


def load_results(path: Path) -> list[dict[str, str]]:
    """Rows of a results CSV (empty when the file does not exist)."""
    if not path.is_file():
        return []
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def _key(row: dict[str, str]) -> tuple[str, str, str, str]:
    return (row["robot"], row["scenario"], row["method"], row["rate_hz"])


class _Writer:
    def __init__(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        new = not path.is_file() or path.stat().st_size == 0
        if not new:
            with path.open(newline="") as fh:
                header = next(csv.reader(fh), [])
            if tuple(header) != COLUMNS:
                raise ConfigurationError(f"{path} has other columns than this benchmark writes; use another --out")
        self._fh = path.open("a", newline="")
        self._w = csv.DictWriter(self._fh, fieldnames=COLUMNS)
        if new:
            self._w.writeheader()
            self._fh.flush()

    def write(self, rows: Iterable[dict[str, str]]) -> None:
        for r in rows:
            self._w.writerow(r)
        self._fh.flush()

    def close(self) -> None:
        self._fh.close()


@dataclass
class Suite:
    """What to run.

    Attributes
    ----------
    robots:
        Robot specs (example names, profile names or paths, URDF paths).
    scenarios:
        Scenario names, plus ``"viability"`` for the coverage grid.
    rates:
        Control rates [Hz].
    quick:
        Fewer, shorter rollouts and a one-point viability grid.
    """

    robots: list[str]
    scenarios: list[str]
    rates: list[float]
    quick: bool = False

    @classmethod
    def default(cls, quick: bool = False) -> Suite:
        """The quick suite (three robots, 1 kHz) or the default one (every robot, 1 kHz and 250 Hz)."""
        scen = [*SCENARIOS, VIABILITY]
        if quick:
            return cls(list(QUICK_ROBOTS), scen, [1000.0], quick=True)
        return cls(default_robots(), scen, list(DEFAULT_RATES))


def _check_robot(spec: str) -> str | None:
    """Why a robot cannot be benchmarked, or ``None``."""
    try:
        robot = _robot(spec)
    except Exception as exc:  # noqa: BLE001 - any loader failure is reported, not fatal
        return f"load_error: {type(exc).__name__}: {exc}".replace("\n", " ")
    if not robot.limited.any():
        return "skipped: no limited joint"
    try:
        Shield(robot)
    except JointShieldError as exc:
        return f"skipped: {type(exc).__name__}: {exc}".replace("\n", " ")
    return None


def run_suite(
    suite: Suite, out: Path, jobs: int | None = None, progress: bool = True
) -> tuple[list[dict[str, str]], dict[str, Any]]:
    """Run the suite into ``out/results.csv`` (rows already there are skipped); returns every
    row of the file and the run's metadata (also written to ``out/run.json``).
    """
    for s in suite.scenarios:
        if s != VIABILITY:
            get_scenario(s)
    methods, notes = available_methods()
    path = out / "results.csv"
    done = {_key(r) for r in load_results(path)}
    writer = _Writer(path)
    t0 = time.perf_counter()
    tasks: list[Task] = []
    try:
        for spec in suite.robots:
            label = _label(spec)
            problem = _check_robot(spec)
            if problem is not None:
                row = {c: "" for c in COLUMNS}
                row.update(
                    robot=label, scenario="-", method="-", rate_hz="-", status=problem.split(":")[0], note=problem
                )
                if _key(row) not in done:
                    writer.write([row])
                continue
            for scenario in suite.scenarios:
                for rate in suite.rates:
                    task = Task(label, spec, scenario, float(rate), suite.quick, tuple(methods))
                    skipped = [
                        _row(task, m, status="skipped", note=notes[m])
                        for m in notes
                        if (label, scenario, m, _rate(rate)) not in done
                    ]
                    writer.write(skipped)
                    if not all(k in done for k in task.keys()):
                        tasks.append(task)
        n = len(tasks)
        workers = jobs or os.cpu_count() or 1
        if progress:
            print(f"{n} tasks ({len(done)} rows already in {path}), {workers} processes", file=sys.stderr)
        with ProcessPoolExecutor(max_workers=workers) as pool:
            futures = {pool.submit(run_task, t): t for t in tasks}
            for i, fut in enumerate(as_completed(futures), 1):
                t = futures[fut]
                try:
                    rows = fut.result()
                except Exception as exc:  # noqa: BLE001 - one failed task must not lose the others
                    rows = [
                        _row(t, m, status="error", note=f"{type(exc).__name__}: {exc}".replace("\n", " "))
                        for m in t.methods
                    ]
                writer.write(r for r in rows if _key(r) not in done)
                if progress:
                    _progress(i, n, t, time.perf_counter() - t0)
    finally:
        writer.close()
    elapsed = time.perf_counter() - t0
    meta: dict[str, Any] = {
        "elapsed_s": elapsed,
        "jobs": jobs or os.cpu_count() or 1,
        "quick": suite.quick,
        "tasks_run": len(tasks),
        "method_notes": notes,
    }
    (out / "run.json").write_text(json.dumps(meta, indent=2))
    return load_results(path), meta


def _progress(i: int, n: int, task: Task, elapsed: float) -> None:
    width = 30
    filled = int(width * i / max(1, n))
    bar = "#" * filled + "-" * (width - filled)
    eta = elapsed / i * (n - i)
    msg = f"\r[{bar}] {i}/{n} {elapsed:6.1f}s eta {eta:5.0f}s  {task.robot}/{task.scenario}@{_rate(task.rate_hz)}Hz"
    print(f"{msg:<110}", end="\n" if i == n else "", file=sys.stderr, flush=True)


def main(argv: Sequence[str] | None = None) -> int:
    """Command line of the benchmark; returns the exit status."""
    parser = argparse.ArgumentParser(
        prog="python -m jointshield.bench", description="Joint-limit benchmark of jointshield against baselines."
    )
    parser.add_argument("--quick", action="store_true", help="three robots, 1 kHz, short rollouts (under a minute)")
    parser.add_argument("--robots", nargs="+", help="example names, profiles or URDF paths (default: all)")
    parser.add_argument("--scenarios", nargs="+", help=f"scenarios (default all): {', '.join([*SCENARIOS, VIABILITY])}")
    parser.add_argument("--rates", nargs="+", type=float, help="control rates [Hz] (default 1000 250; quick 1000)")
    parser.add_argument("--out", type=Path, default=Path("bench-results"), help="output directory")
    parser.add_argument("--jobs", type=int, default=None, help="worker processes (default: all cores)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(None if argv is None else list(argv))
    suite = Suite.default(quick=args.quick)
    if args.robots:
        suite.robots = list(args.robots)
    if args.scenarios:
        suite.scenarios = list(args.scenarios)
    if args.rates:
        suite.rates = list(args.rates)
    if args.jobs is not None and args.jobs < 1:
        raise ConfigurationError(f"--jobs must be >= 1; got {args.jobs}")
    from .report import write_report

    rows, meta = run_suite(suite, args.out, jobs=args.jobs, progress=not args.no_progress)
    report = write_report(rows, meta, args.out / "report.md", suite)
    print(f"results: {args.out / 'results.csv'}\nreport:  {report}")
    return 0
