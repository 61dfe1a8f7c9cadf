"""The real peers of the benchmark: the discrete-time braking CBF (``dcbf_qp``), TSID (``tsid``,
in its own environment) and CBFpy (``cbfpy``). The barrier conditions and TSID's torque are
checked against computations made here with Pinocchio; both hold a PD-past-limits run where the unshielded arm
crosses; a small suite has their rows, and a robot TSID cannot take gets an error row saying why.

The TSID tests need the environment of ``python -m jointshield.bench.tsid_env`` (``.ci/run``
creates it); without it they fail, saying so, instead of skipping.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import jointshield as js
from jointshield.bench import baselines, dcbf, runner
from jointshield.bench.cbfpy_filter import CBFpyFilter
from jointshield.bench.tsid_env import ENV_VARIABLE, tsid_env_path, tsid_env_problem, tsid_python
from jointshield.bench.tsid_filter import TSIDFilter, model_description, tsid_setup
from jointshield.bench.tsid_worker import build_model

pytestmark = pytest.mark.bench


@pytest.fixture(scope="module")
def panda() -> js.Robot:
    return js.Robot.load("panda")


@pytest.fixture(scope="module")
def tsid_env() -> None:
    problem = tsid_env_problem()
    if problem is not None:
        pytest.fail(f"the TSID tests need the TSID environment: {problem}")


def _h(q: np.ndarray, v: np.ndarray, lo: np.ndarray, up: np.ndarray, ab: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The braking barriers, written out again: distance to the limit less the stopping distance."""
    stop = v * v / (2.0 * ab)
    return q - lo - np.where(v < 0.0, stop, 0.0), up - q - np.where(v > 0.0, stop, 0.0)


def _ahead(q: np.ndarray, v: np.ndarray, a: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    return q + v * dt + 0.5 * a * dt * dt, v + a * dt


def test_dcbf_acceleration_bounds_are_the_roots_of_the_barrier_condition() -> None:
    rng = np.random.default_rng(11)
    n, dt, gamma = 400, 4e-3, 0.2
    lo, up = np.full(n, -1.0), np.full(n, 1.0)
    ab = rng.uniform(2.0, 50.0, n)
    q = rng.uniform(-0.999, 0.999, n)
    v = rng.uniform(-3.0, 3.0, n)
    a_min, a_max = dcbf.acceleration_bounds(q, v, lo, up, ab, dt, gamma)
    h_lo, h_up = _h(q, v, lo, up, ab)
    # at a_max the upper condition holds with equality; just above it fails; by bisection the same root
    for a, side in ((a_max, 1), (a_min, 0)):
        qn, vn = _ahead(q, v, a, dt)
        assert np.allclose(_h(qn, vn, lo, up, ab)[side], (1 - gamma) * (h_up if side else h_lo), atol=1e-9)
    qn, vn = _ahead(q, v, a_max + 1e-3, dt)
    assert np.all(_h(qn, vn, lo, up, ab)[1] < (1 - gamma) * h_up)
    lo_a, hi_a = np.full(n, -1e6), np.full(n, 1e6)  # bracket of the root of the upper condition
    for _ in range(80):
        mid = 0.5 * (lo_a + hi_a)
        ok = _h(*_ahead(q, v, mid, dt), lo, up, ab)[1] >= (1 - gamma) * h_up
        lo_a, hi_a = np.where(ok, mid, lo_a), np.where(ok, hi_a, mid)
    assert np.allclose(a_max, lo_a, rtol=1e-9, atol=1e-6)


def test_dcbf_filter_keeps_the_barrier_condition_on_the_arm(panda) -> None:
    dt = 1e-3
    filt = dcbf.DiscreteCBFFilter(panda, dt)
    model, data = panda.model, panda.model.createData()
    lo, up, ab = panda.lower, panda.upper, filt.a_brake
    rng = np.random.default_rng(4)
    eff, vmax = panda.effort_limit, panda.velocity_limit
    checked = 0
    for _ in range(60):
        # near a limit, moving toward it, with a nominal torque pushing on
        q = panda.random_configuration(rng, margin=0.0)
        j = rng.integers(panda.nv)
        side = rng.choice([-1.0, 1.0])
        q[j] = (up[j] if side > 0 else lo[j]) - side * rng.uniform(0.005, 0.1)
        v = rng.uniform(-0.3, 0.3, panda.nv) * vmax
        v[j] = side * rng.uniform(0.0, 0.5) * vmax[j]
        h_lo, h_up = _h(q, v, lo, up, ab)
        if np.any(np.minimum(h_lo, h_up) < 0.0):
            continue  # not a state the barrier can keep
        relaxed = filt.relaxed
        tau = filt(q, v, side * eff * rng.uniform(0.5, 2.0, panda.nv))
        assert np.all(np.abs(tau) <= eff * (1 + 1e-9))
        if filt.relaxed > relaxed:
            continue
        a = pin.aba(model, data, q, v, tau)
        hn_lo, hn_up = _h(*_ahead(q, v, a, dt), lo, up, ab)
        assert np.all(hn_up >= (1 - filt.gamma) * h_up - 1e-9) and np.all(hn_lo >= (1 - filt.gamma) * h_lo - 1e-9)
        assert np.all(np.abs(v + a * dt) <= vmax + 1e-9)
        checked += 1
    assert checked >= 30
    # in the middle of the range, at rest, gravity compensation passes through
    q = panda.neutral()
    tau_nom = js.GravityCompensation(panda)(0.0, q, np.zeros(panda.nv))
    assert np.allclose(filt(q, np.zeros(panda.nv), tau_nom), tau_nom, atol=1e-6 * eff.max())


def test_dcbf_parameters_are_checked(panda) -> None:
    with pytest.raises(js.ConfigurationError, match="rate must be > 0"):
        dcbf.DiscreteCBFFilter(panda, 1e-3, rate=0.0)
    with pytest.raises(js.ConfigurationError, match="a_brake must be > 0"):
        dcbf.DiscreteCBFFilter(panda, 1e-3, a_brake=-1.0)


def test_a_missing_tsid_environment_is_reported(monkeypatch, tmp_path, panda) -> None:
    monkeypatch.setenv(ENV_VARIABLE, str(tmp_path / "none"))
    names, notes = baselines.available_methods()
    assert "tsid" not in names and notes["tsid"].startswith("skipped: the TSID environment is missing")
    with pytest.raises(js.ConfigurationError, match="python -m jointshield.bench.tsid_env"):
        TSIDFilter(panda, 1e-3)


@pytest.mark.slow
def test_tsid_torque_is_the_inverse_dynamics_of_its_acceleration(tsid_env, panda) -> None:
    filt = TSIDFilter(panda, 1e-3)
    assert filt.versions["tsid"] == "1.10.0" and filt.versions["pinocchio"].startswith("4.0")
    model, data = panda.model, panda.model.createData()
    rng = np.random.default_rng(2)
    eff = panda.effort_limit
    for _ in range(40):
        q = panda.random_configuration(rng)
        v = rng.uniform(-0.5, 0.5, panda.nv) * panda.velocity_limit
        tau = filt(q, v, rng.uniform(-2.0, 2.0, panda.nv) * eff)
        assert filt.last_acceleration is not None
        # TSID's torque is the rigid-body inverse dynamics of TSID's acceleration (computed here, pin 4.1)
        assert np.allclose(tau, pin.rnea(model, data, q, v, filt.last_acceleration), rtol=1e-9, atol=1e-9 * eff.max())
        assert np.all(np.abs(tau) <= eff * (1 + 1e-9))
    assert filt.failures == 0
    # away from the limits and slow, the nominal torque passes through
    q, v = panda.neutral(), np.zeros(panda.nv)
    tau_nom = js.GravityCompensation(panda)(0.0, q, v) + 0.05 * eff
    assert np.allclose(filt(q, v, tau_nom), tau_nom, atol=1e-6 * eff.max())


@pytest.mark.slow
def test_the_peers_hold_pd_past_limits_where_the_unshielded_arm_crosses(tsid_env) -> None:
    task = runner.Task("panda", "panda", "pd_past_limits", 1000.0, True, ("unshielded", "dcbf_qp", "tsid"))
    rows = {r["method"]: r for r in runner.run_task(task)}
    assert all(r["status"] == "ok" for r in rows.values()), rows
    assert int(rows["unshielded"]["violations"]) > 0 and float(rows["unshielded"]["depth_rad"]) > 0.1
    assert rows["dcbf_qp"]["violations"] == "0" and rows["tsid"]["violations"] == "0"


@pytest.mark.slow
def test_a_small_suite_has_the_peers_rows_and_the_reasons_of_failures(tsid_env, tmp_path) -> None:
    # kinova has continuous joints (nq != nv), which TSID's bounds task cannot read: an error row says so
    suite = runner.Suite(["planar3", "kinova"], ["free_fall"], [1000.0], quick=True)
    rows, meta = runner.run_suite(suite, tmp_path, jobs=1, progress=False)
    cell = {(r["robot"], r["method"]): r for r in rows}
    assert "tsid" not in meta["method_notes"] and "dcbf_qp" not in meta["method_notes"]
    assert float(cell[("planar3", "unshielded")]["depth_rad"]) > 1.0
    for method in ("dcbf_qp", "tsid"):
        # both drive the braking barrier to zero, so model error within a period (the acceleration is not
        # constant over it) can touch the limit: at most micro-radians here, against the free fall's radians
        assert cell[("planar3", method)]["status"] == "ok" and float(cell[("planar3", method)]["depth_rad"]) < 1e-5
    assert cell[("kinova", "dcbf_qp")]["status"] == "ok"
    assert cell[("kinova", "tsid")]["status"] == "error"
    assert "nq = 9 != nv = 6" in cell[("kinova", "tsid")]["note"]


@pytest.mark.parametrize("name", ["panda", "ur5", "finger_edu", "kinova"])
def test_the_model_sent_to_the_tsid_worker_has_the_same_dynamics(name: str) -> None:
    # finger_edu has an unaligned revolute joint, kinova continuous ones
    robot = js.Robot.load(name)
    rebuilt = build_model(json.loads(json.dumps(model_description(robot))))
    assert (rebuilt.nq, rebuilt.nv, list(rebuilt.names)) == (robot.model.nq, robot.nv, list(robot.model.names))
    d0, d1 = robot.model.createData(), rebuilt.createData()
    rng = np.random.default_rng(8)
    for _ in range(10):
        q = robot.random_configuration(rng)
        v, a = rng.uniform(-1.0, 1.0, (2, robot.nv))
        assert np.allclose(pin.rnea(rebuilt, d1, q, v, a), pin.rnea(robot.model, d0, q, v, a), atol=1e-10)
    assert np.array_equal(rebuilt.upperPositionLimit, robot.model.upperPositionLimit)
    with pytest.raises(js.ConfigurationError, match="nq = 9 != nv = 6"):
        tsid_setup(robot, 1e-3) if name == "kinova" else tsid_setup(js.Robot.load("kinova"), 1e-3)


def test_the_tsid_environment_path(monkeypatch, tmp_path) -> None:
    monkeypatch.setenv(ENV_VARIABLE, str(tmp_path / "env"))
    assert tsid_env_path() == tmp_path / "env" and tsid_python() == tmp_path / "env" / "bin" / "python"
    monkeypatch.delenv(ENV_VARIABLE)
    assert tsid_env_path() == Path.home() / ".cache" / "jointshield" / "tsid-env"


def test_cbfpy_filters_of_one_robot_and_poles_share_one_cbf(panda) -> None:
    # so CBFpy's jitted safety_filter is compiled once per robot, not once per filter built
    a, b = CBFpyFilter(panda), CBFpyFilter(js.Robot.load("panda"))
    assert a.cbf is b.cbf
    assert CBFpyFilter(panda, rate=2.0 * a.pole.max()).cbf is not a.cbf


@pytest.mark.slow
def test_cbfpy_keeps_the_exponential_barrier_condition_and_agrees_with_cbf_qp(panda) -> None:
    # CBFpy's HOCBF with linear class-K functions p·h is ḧ + 2p ḣ + p² h >= 0, checked here with pin.aba
    filt, ref = CBFpyFilter(panda), baselines.CBFQPFilter(panda)
    model, data = panda.model, panda.model.createData()
    p, lo, up, eff = filt.pole, panda.lower, panda.upper, panda.effort_limit
    rng = np.random.default_rng(4)
    for _ in range(20):
        q = panda.random_configuration(rng, margin=0.05)
        j, side = rng.integers(panda.nv), rng.choice([-1.0, 1.0])
        q[j] = (up[j] if side > 0 else lo[j]) - side * rng.uniform(0.01, 0.1)
        v = rng.uniform(-0.2, 0.2, panda.nv) * panda.velocity_limit
        tau_nom = side * eff * rng.uniform(0.0, 0.3, panda.nv)
        tau = filt(q, v, tau_nom)
        assert np.all(np.abs(tau) <= eff)
        a = pin.aba(model, data, q, v, tau)
        assert np.all(-a - 2 * p * v + p * p * (up - q) >= -1e-6)
        assert np.all(a + 2 * p * v + p * p * (q - lo) >= -1e-6)
        # the same QP as cbf_qp up to CBFpy's solver tolerance (1e-3) and relaxation
        assert np.abs(tau - ref(q, v, tau_nom)).max() <= 0.02 * eff.max()
