"""The benchmark: the shield holds the limits on the quick suite where the unshielded arm
crosses them, the metrics agree with hand computation, reruns resume, the CBF-QP respects effort,
tasks past their time budget are recorded as timed out. No test asserts how long anything took:
the sharing of a budget is checked on a clock the test controls."""

from __future__ import annotations

import math
import runpy
import sys
import types

import numpy as np
import pytest

import jointshield as js
from jointshield.bench import baselines, metrics, report, runner, step_cost
from jointshield.bench.baselines import (
    METHODS,
    CBFQPFilter,
    Method,
    SoftLimitFilter,
    TaskTimeout,
    TimedController,
    has_qpsolvers,
)
from jointshield.bench.scenarios import SCENARIOS, Scenario, perturbed_plant

#: (robot, scenario) pairs of the quick suite in which the shield is known to cross a limit.
#: Empty: none found. A pair listed here is reported by the benchmark and excluded below.
KNOWN_SHIELD_FAILURES: set[tuple[str, str]] = set()
DURATION = 0.4

pytestmark = pytest.mark.bench


class _Clock:
    """A stand-in for :func:`time.perf_counter` that advances by ``tick`` [s] at every reading."""

    def __init__(self, tick: float) -> None:
        self.now, self.tick = 0.0, tick

    def __call__(self) -> float:
        self.now += self.tick
        return self.now


@pytest.fixture
def clock(monkeypatch: pytest.MonkeyPatch) -> _Clock:
    """The clock of the runner and of :class:`TimedController` in this process: 1 ms per reading."""
    fake = _Clock(1e-3)
    monkeypatch.setattr(runner, "perf_counter", fake)
    monkeypatch.setattr(baselines, "perf_counter", fake)
    return fake


@pytest.fixture(scope="module")
def robots() -> dict[str, js.Robot]:
    return {name: js.Robot.load(name) for name in runner.QUICK_ROBOTS}


def _short(rollouts: list) -> list:
    for r in rollouts:
        r.duration = min(r.duration, DURATION)
    return rollouts


def _simulate(robot: js.Robot, method: str, rollout) -> js.Trajectory:
    traj, _ = runner.run_method(robot, method, rollout, 1e-3)
    return traj


@pytest.mark.slow
@pytest.mark.parametrize("name", runner.QUICK_ROBOTS)
def test_shield_holds_where_unshielded_violates(robots, name: str) -> None:
    robot = robots[name]
    unshielded = set()
    for sname, scenario in SCENARIOS.items():
        for rollout in _short(scenario.rollouts(robot, quick=True)):
            if (name, sname) not in KNOWN_SHIELD_FAILURES:
                safe = _simulate(robot, "jointshield", rollout)
                lim = robot.limited
                assert np.all(safe.margin[:, lim] > 0.0), (
                    f"{name}/{sname}/{rollout.label}: min margin {safe.min_margin[lim].min():.3g} rad"
                )
            if sname not in unshielded and _simulate(robot, "unshielded", rollout).violated:
                unshielded.add(sname)
    assert unshielded, f"{name}: the unshielded arm never crossed a limit, so this test cannot fail"


@pytest.mark.parametrize("scenario", list(SCENARIOS.values()), ids=list(SCENARIOS))
def test_scenario_contract(robots, scenario: Scenario) -> None:
    robot = robots["planar3"]
    rollouts = scenario.rollouts(robot, quick=True)
    assert rollouts and scenario.name and scenario.description
    assert len({r.label for r in rollouts}) == len(rollouts)
    for r in rollouts:
        assert r.q0.shape == (robot.nq,) and r.v0.shape == (robot.nv,)
        assert np.all(np.isfinite(r.q0)) and 0.0 < r.duration <= scenario.duration
        assert np.asarray(r.nominal(0.0, r.q0, r.v0)).shape == (robot.nv,)
    again = scenario.rollouts(robot, quick=True)
    assert [r.seed for r in again] == [r.seed for r in rollouts]


def _hand_trajectory(robot: js.Robot) -> js.Trajectory:
    n, nv = 5, robot.nv
    q = np.tile(robot.neutral(), (n, 1))
    j = int(np.flatnonzero(robot.limited)[0])
    q[:, robot.q_index[j]] = robot.upper[j] - np.array([0.3, 0.01, -0.02, -0.05, 0.02])
    margin = np.full((n, nv), 1.0)
    margin[:, j] = np.minimum(q[:, robot.q_index[j]] - robot.lower[j], robot.upper[j] - q[:, robot.q_index[j]])
    eff = robot.effort_limit
    tau = np.zeros((n, nv))
    tau[:, j] = eff[j] * np.array([0.1, 0.5, -0.5, 0.2, np.nan])
    nom = np.zeros((n, nv))
    nom[:, j] = eff[j] * np.array([0.4, 0.0, 0.0, 0.0, np.nan])
    tau[-1] = nom[-1] = np.nan
    return js.Trajectory(np.arange(n) * 1e-3, q, np.zeros((n, nv)), nom, tau, tau.copy(), margin, {"control_dt": 1e-3})


def test_metrics_against_hand_computation(robots) -> None:
    robot = robots["planar3"]
    traj = _hand_trajectory(robot)
    j = int(np.flatnonzero(robot.limited)[0])
    band = np.full(robot.nv, 0.1)
    m = metrics.rollout_metrics(traj, robot, band)
    assert m.violated
    assert m.depth == pytest.approx(0.05)
    span = robot.upper[j] - robot.lower[j]
    assert m.min_norm_margin == pytest.approx(-0.05 / span)
    assert m.peak_effort == pytest.approx(0.5)
    # in band at steps 1, 2, 3: |Δτ|/effort of 1→2 is 1.0, 2→3 is 0.7
    assert m.chatter == pytest.approx(1.0)
    # only step 0 is outside every band: |0.1 - 0.4|
    assert m.transparency == pytest.approx(0.3)
    agg = metrics.aggregate([m, metrics.RolloutMetrics(False, 0.0, 0.2, 0.9, 0.0, 0.0)])
    assert agg["rollouts"] == 2 and agg["violations"] == 1 and agg["depth_rad"] == pytest.approx(0.05)


def test_viability_grid_and_brake(robots) -> None:
    robot = robots["planar3"]
    grid = metrics.viability_grid(robot, (0.05,), (0.5, 1.0))
    assert len(grid) == 2 * 2 * int(robot.limited.sum())
    s = grid[0]
    q0, v0 = s.initial_state(robot)
    j = s.joint
    assert robot.upper[j] - q0[robot.q_index[j]] == pytest.approx(s.distance) and v0[j] == pytest.approx(s.speed)
    # at rest far from the limit braking trivially holds; at the limit at full speed it cannot
    easy = metrics.ViabilityState(j, 1, 0.5 * (robot.upper[j] - robot.lower[j]) - 1e-3, 1e-3)
    assert metrics.viable_by_braking(robot, easy, 0.2, 1e-3)
    hard = metrics.ViabilityState(j, 1, 1e-4, float(robot.velocity_limit[j]))
    assert not metrics.viable_by_braking(robot, hard, 0.2, 1e-3)


@pytest.mark.slow
def test_resume_writes_no_duplicate_rows(tmp_path) -> None:
    suite = runner.Suite(["planar3"], ["free_fall"], [1000.0], quick=True)
    rows, _ = runner.run_suite(suite, tmp_path, jobs=1, progress=False)
    keys = [(r["robot"], r["scenario"], r["method"], r["rate_hz"]) for r in rows]
    assert len(keys) == len(set(keys)) == len(METHODS)
    again, meta = runner.run_suite(suite, tmp_path, jobs=1, progress=False)
    assert meta["tasks_run"] == 0
    assert again == rows
    text = (tmp_path / "results.csv").read_text().splitlines()
    assert text[0].split(",") == list(runner.COLUMNS) and len(text) == len(rows) + 1


def test_robot_that_cannot_be_benchmarked_is_reported(tmp_path) -> None:
    suite = runner.Suite(["double_pendulum", "no_such_robot"], ["free_fall"], [1000.0], quick=True)
    rows, _ = runner.run_suite(suite, tmp_path, jobs=1, progress=False)
    status = {r["robot"]: r["status"] for r in rows}
    assert status == {"double_pendulum": "skipped", "no_such_robot": "load_error"}


@pytest.mark.skipif(not has_qpsolvers(), reason="qpsolvers/daqp not installed (extra 'bench')")
def test_cbf_qp_respects_effort_bounds(robots) -> None:
    robot = robots["panda"]
    filt = CBFQPFilter(robot)
    rng = np.random.default_rng(3)
    eff = robot.effort_limit
    for _ in range(50):
        q = robot.random_configuration(rng)
        v = rng.uniform(-1.0, 1.0, robot.nv) * robot.velocity_limit
        tau = filt(q, v, rng.uniform(-3.0, 3.0, robot.nv) * eff)
        assert np.all(np.abs(tau) <= eff * (1 + 1e-9))
    assert filt.failures == 0
    # in the middle of the limits, at rest, gravity compensation (no acceleration) passes through
    q = robot.neutral()
    tau_nom = js.GravityCompensation(robot)(0.0, q, np.zeros(robot.nv))
    assert np.allclose(filt(q, np.zeros(robot.nv), tau_nom), tau_nom, atol=1e-6 * eff.max())


def test_soft_limits_clamp_toward_the_limit(robots) -> None:
    robot = robots["panda"]
    filt = SoftLimitFilter(robot)
    assert filt.params.from_urdf.any()  # panda's URDF has <safety_controller> tags
    j = 0
    q = robot.neutral()
    q[robot.q_index[j]] = filt.params.soft_upper[j] + 0.01
    tau = filt(q, np.zeros(robot.nv), robot.effort_limit.copy())
    assert tau[j] < 0.0  # past the soft limit the effort bound pushes back


def test_perturbed_plant_leaves_the_model_alone(robots) -> None:
    robot = robots["panda"]
    before = [robot.model.inertias[i].mass for i in range(robot.model.nbodies)]
    plant = perturbed_plant(robot, seed=1)
    ratios = [plant.model.inertias[i].mass / m for i, m in enumerate(before) if m > 0]
    assert all(0.8 - 1e-12 <= r <= 1.2 + 1e-12 for r in ratios) and any(abs(r - 1) > 1e-3 for r in ratios)
    assert [robot.model.inertias[i].mass for i in range(robot.model.nbodies)] == before
    ctrl = TimedController(js.ZeroTorque(robot), METHODS["unshielded"].make_filter(robot, 1e-3))
    assert ctrl(0.0, robot.neutral(), np.zeros(robot.nv)).shape == (robot.nv,)


@pytest.mark.parametrize("method", baselines.available_methods()[0])
def test_method_contract(robots, clock, method: str) -> None:
    robot = robots["planar3"]
    ctrl = TimedController(js.GravityCompensation(robot), METHODS[method].make_filter(robot, 1e-3))
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = robot.random_configuration(rng, margin=0.01)
        tau = ctrl(0.0, q, rng.uniform(-0.5, 0.5, robot.nv))
        assert tau.shape == (robot.nv,) and np.all(np.isfinite(tau))
        assert ctrl.last_nominal is not None and ctrl.last_nominal.shape == (robot.nv,)
    # the time spent in the filter: one tick of the test's clock per call
    assert ctrl.calls == 5 and ctrl.seconds == pytest.approx(5 * clock.tick)


def test_task_past_its_budget_is_recorded_as_timed_out(tmp_path) -> None:
    # a real task with a budget far below what its rollouts need: every method is stopped inside
    # its first rollout and recorded, the run goes on, the report lists the rows
    suite = runner.Suite(["planar3"], ["pd_past_limits", "free_fall"], [1000.0], quick=True)
    rows, meta = runner.run_suite(suite, tmp_path, jobs=1, progress=False, task_timeout=0.05)
    assert len(rows) == 2 * len(METHODS) and meta["task_timeout_s"] == 0.05
    ran = [r for r in rows if r["method"] in baselines.available_methods()[0]]
    assert {r["status"] for r in ran} == {"timeout"}
    assert all(r["note"].startswith("timed out after") and r["rollouts"] == "" for r in ran)
    text = report.format_report(rows, meta)
    assert "planar3/pd_past_limits/jointshield@1000 Hz: timeout: timed out after" in text
    again, meta = runner.run_suite(suite, tmp_path, jobs=1, progress=False, task_timeout=0.05)
    assert meta["tasks_run"] == 0 and again == rows


def test_task_budget_is_shared_by_the_methods_in_turn(robots, clock) -> None:
    methods = baselines.available_methods()[0]
    task = runner.Task("planar3", "planar3", "free_fall", 1000.0, True, tuple(methods), timeout=0.5)
    rows = runner.run_task(task)
    # each method gets its share, so no row is far past the budget and the rows are all there; on the
    # test's clock (three readings per control period) every method needs more than its share
    assert [r["method"] for r in rows] == methods
    share = task.timeout / len(methods)
    assert [float(r["seconds"]) for r in rows] == pytest.approx([share] * len(rows), abs=5 * clock.tick)
    assert all(r["status"] in ("ok", "timeout") for r in rows)


def test_timed_controller_deadline(robots) -> None:
    robot = robots["planar3"]
    ctrl = TimedController(js.ZeroTorque(robot), METHODS["unshielded"].make_filter(robot, 1e-3), deadline=-math.inf)
    with pytest.raises(TaskTimeout):
        ctrl(0.0, robot.neutral(), np.zeros(robot.nv))


@pytest.mark.slow
def test_stuck_worker_is_killed_and_the_others_still_run() -> None:
    # no cooperative budget (inf): only the runner's watchdog can end the first task, by killing
    # its worker; the second task runs in a new pool
    slow = runner.Task("planar3", "planar3", "pd_past_limits", 1000.0, False, tuple(METHODS))
    fast = runner.Task("planar3", "planar3", "free_fall", 1000.0, True, ("unshielded",))
    out = dict(runner.execute_tasks([slow, fast], 1, kill_after=lambda t: 0.3 if t is slow else math.inf))
    assert {r["status"] for r in out[slow]} == {"timeout"} and len(out[slow]) == len(METHODS)
    assert out[slow][0]["note"].startswith("killed: still running")
    assert [r["status"] for r in out[fast]] == ["ok"]


class _Failing(Method):
    name = "failing"

    def make_filter(self, robot: js.Robot, control_dt: float) -> object:
        def filt(q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
            raise RuntimeError("solver blew up")

        return filt


def test_a_failing_method_is_recorded_and_the_others_still_run(monkeypatch) -> None:
    monkeypatch.setitem(METHODS, "failing", _Failing())
    task = runner.Task("planar3", "planar3", "free_fall", 1000.0, True, ("failing", "unshielded"))
    rows = {r["method"]: r for r in runner.run_task(task)}
    assert rows["failing"]["status"] == "error" and "solver blew up" in rows["failing"]["note"]
    assert rows["unshielded"]["status"] == "ok" and rows["unshielded"]["violations"] == "2"


def test_task_timeout_option_is_checked() -> None:
    with pytest.raises(js.ConfigurationError):
        runner.main(["--task-timeout", "0", "--robots", "planar3"])


@pytest.mark.parametrize("method", baselines.available_methods()[0])
def test_copied_filter_is_the_same_filter(robots, method: str) -> None:
    # the runner deep-copies one filter per robot, method and rate instead of building one per rollout
    robot = robots["panda"]
    fresh, copied = METHODS[method].make_filter(robot, 1e-3), runner.make_filter(robot, method, 1e-3)
    if not isinstance(copied, types.FunctionType):  # plain functions have no state to share
        assert copied is not runner.make_filter(robot, method, 1e-3)
    rng = np.random.default_rng(5)
    for _ in range(30):
        q = robot.random_configuration(rng)
        v = rng.uniform(-1.0, 1.0, robot.nv) * robot.velocity_limit
        tau = rng.uniform(-2.0, 2.0, robot.nv) * robot.effort_limit
        assert np.array_equal(copied(q, v, tau), fresh(q, v, tau))  # type: ignore[operator]


def test_step_cost_measures_a_free_and_an_in_band_state() -> None:
    robot = step_cost.load_bench_robot("panda")
    results = step_cost.measure(robot, repeat=1, number=1)
    assert [(r.robot, r.nv, r.state, r.step) for r in results] == [
        ("panda", 7, "free", "python"),
        ("panda", 7, "band", "python"),
    ]
    table = step_cost.format_table(results).splitlines()
    assert len(table) == 2 + len(results) and table[3].startswith("| panda | 7 | band | python |")
    with pytest.raises(js.ConfigurationError, match="repeat must be >= 1"):
        step_cost.measure(robot, repeat=0)
    with pytest.raises(js.UnknownRobotError, match="talos_reduced"):
        step_cost.load_bench_robot("no_such_robot")


def test_python_m_jointshield_bench_runs_the_runner(monkeypatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr(sys, "argv", ["jointshield.bench", "--task-timeout", "0", "--robots", "planar3"])
    with pytest.raises(SystemExit) as exit_info:
        runpy.run_module("jointshield.bench", run_name="__main__")
    assert exit_info.value.code == 2
    assert "--task-timeout must be > 0" in capsys.readouterr().err
