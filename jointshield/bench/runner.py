"""Run the benchmark: robots × scenarios × control rates, every method on the same rollouts,
in parallel processes, with resumable results in one CSV file.

``python -m jointshield.bench [--quick] [--robots …] [--scenarios …] [--rates …] [--out DIR]
[--jobs N] [--task-timeout SECONDS] [--plant pinocchio|mujoco] [--scheduler ADDRESS]``

With ``--scheduler`` the tasks run on Dask distributed instead of this machine's process pool
(:mod:`jointshield.bench.cluster`); the rows go into the same ``results.csv`` either way.

A *task* is one robot × scenario × rate, run for every method on one plant (``--plant``, see
:mod:`jointshield.bench.plants`); it writes one row per method, the plant in its ``plant``
column.
The ``status`` of a row is ``ok``, ``timeout`` (the task ran out of its wall-clock budget, see
:func:`run_task` and :data:`TASK_TIMEOUT`), ``error`` (the method or the task raised; the note
says what), ``skipped`` (a method that cannot run here, or a robot without limited joints) or
``load_error`` (a robot that could not be loaded). Robots that are not benchmarked get one row
with scenario ``-``, so the report lists them instead of dropping them.

Rows already in ``results.csv`` are not run again, whatever their status; delete the
``timeout`` rows (or use another ``--out``) to retry them with a larger ``--task-timeout``.
"""

from __future__ import annotations

import copy
import csv
import json
import math
import multiprocessing
import os
import re
import signal
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from dataclasses import dataclass, field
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
from .baselines import METHODS, TaskTimeout, TimedController, available_methods
from .metrics import (
    RolloutMetrics,
    ViabilityState,
    aggregate,
    rollout_metrics,
    viability_duration,
    viability_grid,
    viable_by_braking,
)
from .plants import DEFAULT_PLANT, check_plant, plant_for, plant_problem
from .scenarios import SCENARIOS, Rollout, get_scenario

__all__ = [
    "COLUMNS",
    "DEFAULT_RATES",
    "KILL_GRACE",
    "QUICK_ROBOTS",
    "Suite",
    "TASK_TIMEOUT",
    "Task",
    "default_robots",
    "failed_rows",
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
    "plant",
    "status",
    "rollouts",
    "violations",
    "depth_rad",
    "min_norm_margin",
    "peak_effort",
    "chatter",
    "transparency",
    "transparency_nm",
    "rate_excess_steps",
    "max_torque_step",
    "torque_step_ratio",
    "wrong_way",
    "wrong_band",
    "step_us",
    "aba_us",
    "step_ratio",
    "viable_states",
    "held_states",
    "coverage",
    "seconds",
    "note",
)
VIABILITY = "viability"
DEFAULT_RATES = (1000.0, 250.0)
QUICK_ROBOTS = ("planar3", "panda", "ur5")
#: Viability grid: distances as shares of the range, speeds as shares of the velocity limit.
GRID = {"full": ((0.02, 0.05, 0.1), (0.33, 0.67, 1.0)), "quick": ((0.05,), (1.0,))}
#: Default wall-clock budget of one task [s] (``--task-timeout``). The slowest tasks of the
#: default suite take 10 to 14 s on one core of a 2-core Xeon (the ur5 viability grid at 1 kHz,
#: the tiago velocity-limit starts), so 120 s leaves room for a slower machine or shield while
#: a stalled task costs at most two minutes of one worker instead of the whole run.
TASK_TIMEOUT = 120.0
#: Time past its budget [s] after which the runner kills the worker process of a task that did
#: not stop by itself (a step stuck in compiled code never reaches the cooperative check).
KILL_GRACE = 30.0
#: How often the runner looks for finished and overdue tasks [s].
POLL = 0.5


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
    #: Wall-clock budget [s] of the whole task (``math.inf``: none).
    timeout: float = field(default=math.inf)
    #: The physics engine of the rollouts (:data:`~jointshield.bench.plants.PLANTS`).
    plant: str = DEFAULT_PLANT

    def keys(self) -> list[tuple[str, str, str, str, str]]:
        return [(self.robot, self.scenario, m, _rate(self.rate_hz), self.plant) for m in self.methods]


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
    row.update(
        robot=task.robot,
        scenario=task.scenario,
        method=method,
        rate_hz=_rate(task.rate_hz),
        plant=task.plant,
        status="ok",
    )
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


#: Filters as built, never called, by ``(id(robot), method, control_dt, torque_rate)``, with their robot (so
#: the id stays its own); see :func:`make_filter`.
_PROTOTYPES: dict[tuple[int, str, float, tuple[float, ...] | None], tuple[Robot, object]] = {}


def _build(robot: Robot, method: str, control_dt: float, torque_rate: np.ndarray | None) -> object:
    if torque_rate is None:
        return METHODS[method].make_filter(robot, control_dt)
    return METHODS[method].make_rate_filter(robot, control_dt, torque_rate)


def make_filter(robot: Robot, method: str, control_dt: float, torque_rate: np.ndarray | None = None) -> object:
    """A fresh filter of ``method``: a deep copy of one built once per robot, method, rate and
    torque-rate limit (``torque_rate`` [N·m/s] ``(nv,)``: the filter for a plant behind that
    clamp, :meth:`~jointshield.bench.baselines.Method.make_rate_filter`).

    Building a shield or the CBF-QP filter samples 256 configurations (about 15 ms on a 2-core
    Xeon); over the up to 120 rollouts of a task (the viability grid) that was about a quarter of
    the task's time. A deep copy of a filter that was never called (about 0.3 ms) is the same
    filter in the same state, so the rollouts do not change (``tests/test_bench.py`` checks this
    bit for bit). Falls back to building when a filter cannot be copied.
    """
    rate = None if torque_rate is None else tuple(float(x) for x in np.asarray(torque_rate, dtype=float))
    key = (id(robot), method, float(control_dt), rate)
    if key not in _PROTOTYPES:
        _PROTOTYPES[key] = (robot, _build(robot, method, control_dt, torque_rate))
    try:
        return copy.deepcopy(_PROTOTYPES[key][1])
    except Exception:  # noqa: BLE001 - not copyable: build it
        return _build(robot, method, control_dt, torque_rate)


def _controller(robot: Robot, method: str, rollout: Rollout, control_dt: float, deadline: float) -> TimedController:
    """The method on the rollout's nominal; behind an actuator, its filter is the one for that
    clamp, told the torque the actuator starts from when it takes it (``reset``).
    """
    if rollout.actuator is None:
        return TimedController(rollout.nominal, make_filter(robot, method, control_dt), deadline)
    filt = make_filter(robot, method, control_dt, rollout.actuator.rate(robot.nv))
    reset = getattr(filt, "reset", None)
    if callable(reset):
        reset(rollout.actuator_initial)
    return TimedController(rollout.nominal, filt, deadline)


def run_method(
    robot: Robot,
    method: str,
    rollout: Rollout,
    control_dt: float,
    deadline: float = math.inf,
    plant: str = DEFAULT_PLANT,
) -> tuple[Any, TimedController]:
    """Run ``method`` on ``rollout`` at ``control_dt`` [s] on the engine ``plant``; returns the
    trajectory and the controller (its timing). A run whose plant diverges is run again, stopped
    at the crossing.
    """
    ctrl = _controller(robot, method, rollout, control_dt, deadline)
    kwargs = dict(
        plant=plant_for(robot, rollout.plant, plant),
        q_noise=rollout.q_noise,
        v_noise=rollout.v_noise,
        delay=rollout.delay,
        seed=rollout.seed,
        label=f"{method}/{rollout.label}",
        actuator=rollout.actuator,
        actuator_initial=rollout.actuator_initial,
    )
    try:
        traj = simulate(robot, ctrl, rollout.q0, rollout.v0, rollout.duration, control_dt, **kwargs)  # type: ignore[arg-type]
    except InvalidInputError:  # the plant diverged (unfiltered runs far past a limit): stop at the crossing
        ctrl = _controller(robot, method, rollout, control_dt, deadline)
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


@dataclass
class _Measured:
    """What one method did on the rollouts of a task."""

    results: list[RolloutMetrics]
    seconds: float
    status: str = "ok"
    note: str = ""
    step_us: float = math.nan
    aba_us: float = math.nan


def _deadlines(end: float, n: int) -> list[float]:
    """Deadlines of ``n`` methods run in turn, sharing what is left until ``end`` [s]."""
    now = perf_counter()
    return [now + (end - now) * (i + 1) / n for i in range(n)]


def _measure(
    robot: Robot,
    method: str,
    rollouts: Sequence[Rollout],
    dt: float,
    band: np.ndarray,
    deadline: float,
    plant: str = DEFAULT_PLANT,
) -> _Measured:
    t0 = perf_counter()
    results: list[RolloutMetrics] = []
    seconds, calls, last = 0.0, 0, None
    try:
        for r in rollouts:
            traj, ctrl = run_method(robot, method, r, dt, deadline, plant)
            rate = None if r.actuator is None else r.actuator.rate(robot.nv)
            results.append(rollout_metrics(traj, robot, band, torque_rate=rate, initial=r.actuator_initial))
            seconds += ctrl.seconds
            calls += ctrl.calls
            last = traj
    except TaskTimeout:
        note = (
            f"timed out after {len(results)}/{len(rollouts)} rollouts: "
            f"its share of the task budget was {deadline - t0:.3g} s"
        )
        return _Measured(results, perf_counter() - t0, "timeout", note)
    except Exception as exc:  # noqa: BLE001 - a failing method is recorded, the others still run
        note = f"{type(exc).__name__}: {exc} (rollout {len(results) + 1}/{len(rollouts)})".replace("\n", " ")
        return _Measured(results, perf_counter() - t0, "error", note)
    aba = math.nan
    if last is not None:
        idx = np.linspace(0, len(last) - 2, min(200, len(last) - 1)).astype(int)
        states = [(last.q[k], last.v[k], np.nan_to_num(last.tau_applied[k])) for k in idx]
        aba = _aba_us(robot, states)
    step = seconds / max(1, calls) * 1e6 if calls else math.nan
    return _Measured(results, perf_counter() - t0, step_us=step, aba_us=aba)


def run_task(task: Task) -> list[dict[str, str]]:
    """Run one task; returns one row per method (see :data:`COLUMNS`).

    The task's wall-clock budget (``task.timeout`` [s], counted from its start) is shared by its
    methods in turn: when the methods start, method ``i`` of ``n`` gets until ``(i + 1) / n`` of
    what is left of the budget, so time a fast method leaves is passed on and a method that
    stalls costs at most its own share. A method past its deadline is stopped inside its rollout
    (:class:`~jointshield.bench.baselines.TaskTimeout`, checked once per control period) and its
    row has status ``timeout``; a method that raises has status ``error``; neither affects the
    other methods' rows.
    """
    end = perf_counter() + task.timeout
    robot = _robot(task.spec)
    dt = 1.0 / task.rate_hz
    if task.scenario == VIABILITY:
        return _run_viability(task, robot, dt, Shield(robot, control_dt=dt).parameters.band, end)
    scenario = get_scenario(task.scenario)
    # the band of the benchmark's shield in this scenario (told the clamp's rate, if any), for every method
    band = Shield(robot, control_dt=dt, torque_rate=scenario.torque_rate(robot)).parameters.band
    rollouts = scenario.rollouts(robot, quick=task.quick)
    rows = []
    for method, deadline in zip(task.methods, _deadlines(end, len(task.methods)), strict=True):
        m = _measure(robot, method, rollouts, dt, band, deadline, task.plant)
        if m.status != "ok":
            rows.append(_row(task, method, status=m.status, seconds=m.seconds, note=m.note))
            continue
        ratio = m.step_us / m.aba_us if m.aba_us else math.nan
        rows.append(
            _row(
                task,
                method,
                **aggregate(m.results),
                step_us=m.step_us,
                aba_us=m.aba_us,
                step_ratio=ratio,
                seconds=m.seconds,
            )
        )
    return rows


def _run_viability(task: Task, robot: Robot, dt: float, band: np.ndarray, end: float) -> list[dict[str, str]]:
    dists, speeds = GRID["quick" if task.quick else "full"]
    a_brake = Shield(robot, control_dt=dt).parameters.brake_acceleration
    grid = viability_grid(robot, dists, speeds)
    t0 = perf_counter()
    viable: list[tuple[ViabilityState, float]] = []
    for s in grid:
        if perf_counter() > end:
            note = f"timed out in the braking check of the grid after {len(viable)} viable of {len(grid)} states"
            return [_row(task, m, status="timeout", note=note) for m in task.methods]
        dur = viability_duration(robot, s, float(a_brake[s.joint]))
        if viable_by_braking(robot, s, dur, dt):
            viable.append((s, dur))
    check = perf_counter() - t0
    gravity = GravityCompensation(robot)
    rollouts = []
    for s, dur in viable:
        q0, v0 = s.initial_state(robot)
        rollouts.append(Rollout(f"j{s.joint}{s.side:+d}", gravity, q0, v0, dur, 0))
    note = f"{len(grid)} grid states (braking check {check:.3g} s), nominal: gravity compensation"
    rows = []
    for method, deadline in zip(task.methods, _deadlines(end, len(task.methods)), strict=True):
        m = _measure(robot, method, rollouts, dt, band, deadline, task.plant)
        if m.status != "ok":
            rows.append(_row(task, method, status=m.status, viable_states=len(viable), seconds=m.seconds, note=m.note))
            continue
        held = sum(not r.violated for r in m.results)
        cov = held / len(viable) if viable else math.nan
        rows.append(
            _row(
                task,
                method,
                **aggregate(m.results),
                viable_states=len(viable),
                held_states=held,
                coverage=cov,
                seconds=m.seconds,
                note=note,
            )
        )
    return rows


def load_results(path: Path) -> list[dict[str, str]]:
    """Rows of a results CSV (empty when the file does not exist)."""
    if not path.is_file():
        return []
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def _key(row: dict[str, str]) -> tuple[str, str, str, str, str]:
    return (row["robot"], row["scenario"], row["method"], row["rate_hz"], row.get("plant") or DEFAULT_PLANT)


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
    plant:
        The physics engine (:data:`~jointshield.bench.plants.PLANTS`).
    """

    robots: list[str]
    scenarios: list[str]
    rates: list[float]
    quick: bool = False
    plant: str = DEFAULT_PLANT

    @classmethod
    def default(cls, quick: bool = False) -> Suite:
        """The quick suite (three robots, 1 kHz) or the default one (every robot, 1 kHz and 250 Hz).

        Budget of the default suite (15 minutes on 2 cores): with example-robot-data 6 it has 17
        robots that load and have limited joints (so100 does not load, double_pendulum has no
        limits; both get a row), so 17 × 10 × 2 = 340 tasks. Measured one at a time on a 2-core
        Xeon they took 0.2 to 14 s; the last full run, before the ``rate_limited`` scenario (5
        rollouts a task, about 5 s on the panda), took 1254 s of compute with the shield's
        filter, so about 11 minutes with two workers.
        Where the time goes: the plant is integrated in 0.1 ms substeps whatever the control
        rate, so a 250 Hz task costs about 60 % of a 1 kHz one; the viability grid (about 20 %)
        and the velocity-limit starts (one rollout per joint, about 15 %) are the largest
        scenarios; building a shield or CBF-QP filter per rollout is avoided (see
        :func:`make_filter`). The rollouts are not shortened to save time: limits are first
        crossed as late as 1.45 s into the 1.5 s rollouts (the shield with a perturbed plant;
        after 1.2 s with sensor noise or delay) and 0.89 s into the 1 s velocity-limit starts
        (CBF-QP), see :class:`~jointshield.bench.scenarios.Scenario`.
        """
        scen = [*SCENARIOS, VIABILITY]
        if quick:
            return cls(list(QUICK_ROBOTS), scen, [1000.0], quick=True)
        return cls(default_robots(), scen, list(DEFAULT_RATES))


def _check_robot(spec: str) -> str | None:
    """Why a robot cannot be benchmarked, or ``None``."""
    try:
        robot = _robot(spec)
    except Exception as exc:  # noqa: BLE001 - any loader failure is reported, not fatal
        # file names only: the report is shared, the machine's install paths are not
        message = re.sub(r"(?:/[^/\s'\"]+)+/([^/\s'\"]+)", r"\1", str(exc))
        return f"load_error: {type(exc).__name__}: {message}".replace("\n", " ")
    if not robot.limited.any():
        return "skipped: no limited joint"
    try:
        Shield(robot)
    except JointShieldError as exc:
        return f"skipped: {type(exc).__name__}: {exc}".replace("\n", " ")
    return None


def _cpus() -> int:
    """CPUs this process may run on (the affinity mask where the platform has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def failed_rows(task: Task, status: str, note: str) -> list[dict[str, str]]:
    """One row per method of ``task`` with ``status`` (``timeout`` or ``error``) and ``note``."""
    return [_row(task, m, status=status, note=note.replace("\n", " ")) for m in task.methods]


def _timeout_rows(task: Task, note: str) -> list[dict[str, str]]:
    return [_row(task, m, status="timeout", note=note) for m in task.methods]


def _error_rows(task: Task, note: str) -> list[dict[str, str]]:
    return [_row(task, m, status="error", note=note.replace("\n", " ")) for m in task.methods]


def _kill_after(task: Task) -> float:
    """Seconds after its start at which a task's worker is killed: its budget plus :data:`KILL_GRACE`."""
    return task.timeout + KILL_GRACE


_started: Any = None


def _init_worker(started: Any) -> None:
    global _started
    _started = started


def _run_reported(index: int, task: Task) -> list[dict[str, str]]:
    """:func:`run_task` in a worker, first telling the runner which process started it when."""
    if _started is not None:
        _started.put((index, os.getpid(), time.monotonic()))
    return run_task(task)


def _mp_context() -> Any:
    """The platform's default start method, but ``forkserver`` once JAX is loaded here (the
    ``cbfpy`` method): JAX runs threads, and a child forked from a threaded process can deadlock.
    """
    if "jax" in sys.modules and "forkserver" in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("forkserver")
    return multiprocessing.get_context()


def execute_tasks(
    tasks: Sequence[Task], workers: int, kill_after: Callable[[Task], float] = _kill_after
) -> Iterator[tuple[Task, list[dict[str, str]]]]:
    """Run ``tasks`` in ``workers`` processes; yields ``(task, rows)`` as each one ends.

    The fallback behind the cooperative budget of :func:`run_task`: a task still running
    ``kill_after(task)`` seconds after it started has its worker process killed and is
    reported as timed out. The other tasks of that pool are run again in a new one. A worker
    that dies by itself is handled the same way, except that the tasks it may have been running
    are retried once before they are reported as errors.
    """
    ctx = _mp_context()
    remaining = dict(enumerate(tasks))
    crashes: dict[int, int] = {}
    while remaining:
        started_queue = ctx.SimpleQueue()
        pool = ProcessPoolExecutor(
            max_workers=max(1, min(workers, len(remaining))),
            mp_context=ctx,
            initializer=_init_worker,
            initargs=(started_queue,),
        )
        futures = {pool.submit(_run_reported, i, t): i for i, t in remaining.items()}
        started: dict[int, tuple[int, float]] = {}
        try:
            while futures:
                done, _ = wait(futures, timeout=POLL, return_when=FIRST_COMPLETED)
                while not started_queue.empty():
                    i, pid, t0 = started_queue.get()
                    started[i] = (pid, t0)
                broken = False
                for fut in done:
                    i = futures.pop(fut)
                    try:
                        rows = fut.result()
                    except BrokenProcessPool:
                        broken = True
                        continue
                    except Exception as exc:  # noqa: BLE001 - one failed task must not lose the others
                        rows = _error_rows(remaining[i], f"{type(exc).__name__}: {exc}")
                    yield remaining.pop(i), rows
                now = time.monotonic()
                late = [
                    (i, pid, now - t0)
                    for i, (pid, t0) in started.items()
                    if i in remaining and now - t0 > kill_after(remaining[i])
                ]
                for i, pid, age in late:
                    try:
                        os.kill(pid, getattr(signal, "SIGKILL", signal.SIGTERM))
                    except OSError:  # it ended in the meantime
                        pass
                    task = remaining.pop(i)
                    note = f"killed: still running {age:.3g} s after it started (task budget {task.timeout:g} s)"
                    yield task, _timeout_rows(task, note)
                if broken and not late:  # a worker died by itself, maybe while running these tasks
                    suspects = [i for i in started if i in remaining] or list(remaining)
                    for i in suspects:
                        crashes[i] = crashes.get(i, 0) + 1
                        if crashes[i] > 1:
                            yield remaining[i], _error_rows(remaining.pop(i), "the worker process died (twice)")
                if broken or late:
                    break
        finally:
            pool.shutdown(wait=True, cancel_futures=True)


def run_suite(
    suite: Suite,
    out: Path,
    jobs: int | None = None,
    progress: bool = True,
    task_timeout: float = TASK_TIMEOUT,
    scheduler: str | None = None,
) -> tuple[list[dict[str, str]], dict[str, Any]]:
    """Run the suite into ``out/results.csv`` (rows already there are skipped); returns every
    row of the file and the run's metadata (also written to ``out/run.json``).

    Parameters
    ----------
    suite:
        What to run.
    out:
        Output directory.
    jobs:
        Worker processes (default: the CPUs this process may use).
    progress:
        Print a progress bar on stderr.
    task_timeout:
        Wall-clock budget of one task [s] (``math.inf``: none); see :func:`run_task` and
        :func:`execute_tasks` for what happens past it.
    scheduler:
        ``None``: this machine's process pool (:func:`execute_tasks`); ``"local"`` or a Dask
        scheduler address (``tcp://host:8786``): on Dask distributed, ``jobs`` sizing the local
        cluster (:mod:`jointshield.bench.cluster`).
    """
    if not task_timeout > 0.0:
        raise ConfigurationError(f"task_timeout must be > 0 [s]; got {task_timeout!r}")
    for s in suite.scenarios:
        if s != VIABILITY:
            get_scenario(s)
    check_plant(suite.plant)
    methods, notes = available_methods()
    path = out / "results.csv"
    done = {_key(r) for r in load_results(path)}
    writer = _Writer(path)
    t0 = time.perf_counter()
    tasks: list[Task] = []
    workers = jobs or _cpus()
    try:
        for spec in suite.robots:
            label = _label(spec)
            problem = _check_robot(spec) or plant_problem(_robot(spec), suite.plant)
            if problem is not None:
                row = {c: "" for c in COLUMNS}
                row.update(
                    robot=label,
                    scenario="-",
                    method="-",
                    rate_hz="-",
                    plant=suite.plant,
                    status=problem.split(":")[0],
                    note=problem,
                )
                if _key(row) not in done:
                    writer.write([row])
                continue
            for scenario in suite.scenarios:
                for rate in suite.rates:
                    task = Task(
                        label,
                        spec,
                        scenario,
                        float(rate),
                        suite.quick,
                        tuple(methods),
                        float(task_timeout),
                        suite.plant,
                    )
                    skipped = [
                        _row(task, m, status="skipped", note=notes[m])
                        for m in notes
                        if (label, scenario, m, _rate(rate), suite.plant) not in done
                    ]
                    writer.write(skipped)
                    if not all(k in done for k in task.keys()):
                        tasks.append(task)
        with _executor(tasks, workers, scheduler) as (results, where):
            workers = where if scheduler else workers
            n = len(tasks)
            if progress:
                on = f" on Dask ({scheduler})" if scheduler else ""
                print(f"{n} tasks ({len(done)} rows already in {path}), {workers} processes{on}", file=sys.stderr)
            for i, (t, rows) in enumerate(results, 1):
                writer.write(r for r in rows if _key(r) not in done)
                if progress:
                    _progress(i, n, t, time.perf_counter() - t0)
    finally:
        writer.close()
    elapsed = time.perf_counter() - t0
    meta: dict[str, Any] = {
        "elapsed_s": elapsed,
        "jobs": workers,
        "scheduler": scheduler,
        "quick": suite.quick,
        "plant": suite.plant,
        "tasks_run": len(tasks),
        "task_timeout_s": task_timeout if math.isfinite(task_timeout) else None,
        "method_notes": notes,
    }
    (out / "run.json").write_text(json.dumps(meta, indent=2))
    return load_results(path), meta


@contextmanager
def _executor(
    tasks: Sequence[Task], workers: int, scheduler: str | None
) -> Iterator[tuple[Iterator[tuple[Task, list[dict[str, str]]]], int]]:
    """The ``(task, rows)`` of ``tasks`` as they end, and the number of workers running them:
    this machine's pool, or the Dask cluster of ``scheduler`` (connected only when there are tasks).
    """
    if scheduler is None or not tasks:
        yield execute_tasks(tasks, workers), workers
        return
    from .cluster import connect, execute_on_cluster, worker_count

    with connect(scheduler, workers) as client:
        yield execute_on_cluster(client, tasks), worker_count(client)


def _progress(i: int, n: int, task: Task, elapsed: float) -> None:
    width = 30
    filled = int(width * i / max(1, n))
    bar = "#" * filled + "-" * (width - filled)
    eta = elapsed / i * (n - i)
    msg = f"\r[{bar}] {i}/{n} {elapsed:6.1f}s eta {eta:5.0f}s  {task.robot}/{task.scenario}@{_rate(task.rate_hz)}Hz"
    print(f"{msg:<110}", end="\n" if i == n else "", file=sys.stderr, flush=True)


def main(argv: Sequence[str] | None = None, *, prog: str | None = None) -> int:
    """Command line of the benchmark; returns the exit status.

    ``prog`` names the command in its usage and help (default ``python -m jointshield.bench``).
    """
    from ..cli import bench_parser

    args = bench_parser(prog).parse_args(None if argv is None else list(argv))
    suite = Suite.default(quick=args.quick)
    if args.robots:
        suite.robots = list(args.robots)
        for spec in suite.robots:  # a name that cannot load is a usage error, not a load_error row
            Robot.check_spec(spec)
    if args.scenarios:
        suite.scenarios = list(args.scenarios)
    if args.rates:
        suite.rates = list(args.rates)
    suite.plant = check_plant(args.plant)
    if args.jobs is not None and args.jobs < 1:
        raise ConfigurationError(f"--jobs must be >= 1; got {args.jobs}")
    if not args.task_timeout > 0.0:
        raise ConfigurationError(f"--task-timeout must be > 0 [s] (inf for none); got {args.task_timeout:g}")
    from .report import write_report

    rows, meta = run_suite(
        suite,
        args.out,
        jobs=args.jobs,
        progress=not args.no_progress,
        task_timeout=args.task_timeout,
        scheduler=args.scheduler,
    )
    report = write_report(rows, meta, args.out / "report.md", suite)
    print(f"results: {args.out / 'results.csv'}\nreport:  {report}")
    return 0
