"""The benchmark: the shield holds the limits on the quick suite where the unshielded arm
crosses them, the metrics agree with hand computation, reruns resume, the CBF-QP respects effort."""

from __future__ import annotations

import numpy as np
import pytest

import jointshield as js
from jointshield.bench import metrics, runner
from jointshield.bench.baselines import METHODS, CBFQPFilter, SoftLimitFilter, TimedController, has_qpsolvers
from jointshield.bench.scenarios import SCENARIOS, Scenario, perturbed_plant

#: (robot, scenario) pairs of the quick suite in which the shield is known to cross a limit.
#: Empty: none found. A pair listed here is reported by the benchmark and excluded below.
KNOWN_SHIELD_FAILURES: set[tuple[str, str]] = set()
DURATION = 0.4


@pytest.fixture(scope="module")
def robots() -> dict[str, js.Robot]:
    return {name: js.Robot.load(name) for name in runner.QUICK_ROBOTS}


def _short(rollouts: list) -> list:
    for r in rollouts:
        r.duration = min(r.duration, DURATION)
    return rollouts


def _simulate(robot: js.Robot, method: str, rollout) -> js.Trajectory:
    traj, _ = runner._run(robot, method, rollout, 1e-3)
    return traj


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


@pytest.mark.parametrize("method", [m for m in METHODS if m != "cbf_qp" or has_qpsolvers()])
def test_method_contract(robots, method: str) -> None:
    robot = robots["planar3"]
    ctrl = TimedController(js.GravityCompensation(robot), METHODS[method].make_filter(robot, 1e-3))
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = robot.random_configuration(rng, margin=0.01)
        tau = ctrl(0.0, q, rng.uniform(-0.5, 0.5, robot.nv))
        assert tau.shape == (robot.nv,) and np.all(np.isfinite(tau))
        assert ctrl.last_nominal is not None and ctrl.last_nominal.shape == (robot.nv,)
    assert ctrl.calls == 5 and ctrl.seconds > 0.0
