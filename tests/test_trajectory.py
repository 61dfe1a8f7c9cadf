"""Rollouts: shapes, saving and loading, integrators, a perturbed plant."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import jointshield as js
from jointshield.simulation import Integrator

ARRAYS = ("t", "q", "v", "tau_nominal", "tau", "tau_applied", "margin")


@pytest.fixture(scope="module")
def planar3() -> js.Robot:
    return js.Robot.from_profile("planar3")


def test_simulate_shapes(planar3: js.Robot) -> None:
    traj = js.simulate(planar3, js.ZeroTorque(planar3), planar3.neutral(), duration=0.05, control_dt=1e-3, label="x")
    n = 51
    assert traj.t.shape == (n,) and len(traj) == n
    assert traj.q.shape == (n, planar3.nq)
    for name in ("v", "tau_nominal", "tau", "tau_applied", "margin"):
        assert getattr(traj, name).shape == (n, planar3.nv)
    np.testing.assert_allclose(np.diff(traj.t), 1e-3)
    assert np.all(np.isnan(traj.tau[-1])) and np.all(np.isfinite(traj.tau[:-1]))
    assert traj.meta["label"] == "x" and traj.meta["robot"] == "planar3"
    assert traj.dt == 1e-3
    assert traj.min_margin.shape == (planar3.nv,)


def test_margin_is_the_distance_to_the_nearest_limit(planar3: js.Robot) -> None:
    traj = js.simulate(planar3, js.ZeroTorque(planar3), planar3.neutral(), duration=0.02)
    q0 = traj.q[0]
    expected = np.minimum(q0 - planar3.lower, planar3.upper - q0)
    np.testing.assert_allclose(traj.margin[0], expected)


def test_a_period_margin_is_the_smallest_over_its_substeps() -> None:
    """Each joint turns inside the period: the period's margin is an interior substep's, here
    against the substeps integrated one by one with Pinocchio and measured by the robot.
    """
    kinova = js.Robot.from_example("kinova")  # limited and continuous joints (nq 9, nv 6)
    model, data = kinova.model, kinova.model.createData()
    lim = kinova.limited
    q = kinova.neutral()
    q[kinova.q_index[lim]] = kinova.lower[lim] + 0.01
    v = np.where(lim, -0.5, 1.0)  # toward the lower limits
    tau = pin.rnea(model, data, q, v, np.where(lim, 1000.0, 0.0))  # and turned back within 1 ms
    q1, v1, worst = Integrator(kinova, 1e-4, 10, "euler").period(q, v, tau)
    qs, vs, margins = q.copy(), v.copy(), [kinova.limit_distance(q)]
    for _ in range(10):
        vs = vs + 1e-4 * pin.aba(model, data, qs, vs, tau)
        qs = pin.integrate(model, qs, vs * 1e-4)
        margins.append(kinova.limit_distance(qs))
    np.testing.assert_array_equal(worst, np.min(margins, axis=0))
    np.testing.assert_array_equal(q1, qs)
    np.testing.assert_array_equal(v1, vs)
    assert np.all(worst[lim] < margins[-1][lim]) and np.all(np.isinf(worst[~lim]))


def test_shielded_rollout_records_nominal_and_shielded_torques(planar3: js.Robot) -> None:
    shield = js.Shield(planar3)
    nominal = js.BangBang(planar3, 1.0)
    traj = js.simulate(planar3, shield.wrap(nominal), planar3.neutral(), duration=0.5)
    np.testing.assert_array_equal(traj.tau_nominal[:-1], np.tile(nominal.tau, (len(traj) - 1, 1)))
    assert np.max(np.abs(traj.tau[:-1] - traj.tau_nominal[:-1])) > 1.0
    ratio = traj.peak_effort_ratio(planar3.effort_limit)
    assert ratio.shape == (planar3.nv,) and np.all(ratio <= 1.0 + 1e-12)
    np.testing.assert_allclose(ratio, np.max(np.abs(traj.tau[:-1]), axis=0) / planar3.effort_limit)


def test_save_load_round_trip(planar3: js.Robot, tmp_path: Path) -> None:
    traj = js.simulate(planar3, js.GravityCompensation(planar3), planar3.neutral(), duration=0.03, label="round trip")
    written = traj.save(tmp_path / "sub" / "run")
    assert written == tmp_path / "sub" / "run.npz" and written.is_file()
    back = js.Trajectory.load(written)
    for name in ARRAYS:
        np.testing.assert_array_equal(getattr(back, name), getattr(traj, name))
    assert back.meta == traj.meta
    assert back.meta["lower"] == planar3.lower.tolist()


def test_save_keeps_infinite_margins_and_null_limits(tmp_path: Path) -> None:
    kinova = js.Robot.from_example("kinova")
    traj = js.simulate(kinova, js.GravityCompensation(kinova), kinova.neutral(), duration=0.005)
    back = js.Trajectory.load(traj.save(tmp_path / "k.npz"))
    assert np.all(np.isinf(back.margin[:, ~kinova.limited]))
    assert back.meta["lower"][0] is None
    assert back.meta == traj.meta


def test_euler_and_rk4_agree_on_a_passive_run(planar3: js.Robot) -> None:
    q0 = planar3.neutral() + np.array([0.3, -0.2, 0.1])
    ctrl = js.ZeroTorque(planar3)
    euler = js.simulate(planar3, ctrl, q0, duration=0.2, integrator="euler")
    rk4 = js.simulate(planar3, ctrl, q0, duration=0.2, integrator="rk4")
    assert np.max(np.abs(rk4.q[-1] - q0)) > 0.05  # it fell
    np.testing.assert_allclose(euler.q, rk4.q, atol=2e-3)
    # RK4 against an independent adaptive integrator of the same dynamics.
    data = planar3.model.createData()
    zero = np.zeros(planar3.nv)
    ref = js.simulate_continuous(
        planar3, lambda t, q, v: np.array(pin.aba(planar3.model, data, q, v, zero)), q0, duration=0.2, samples=201
    )
    np.testing.assert_allclose(rk4.q, ref.q, atol=1e-8)
    assert np.max(np.abs(euler.q - ref.q)) > np.max(np.abs(rk4.q - ref.q))


def test_plant_with_perturbed_inertias(planar3: js.Robot) -> None:
    model = pin.Model(planar3.model)
    for i in range(1, model.njoints):
        inertia = model.inertias[i]
        model.inertias[i] = pin.Inertia(1.2 * inertia.mass, inertia.lever, 1.2 * inertia.inertia)
    plant = js.Robot(model=model, name="planar3_heavy")
    assert plant.limited.all()
    shield = js.Shield(planar3)
    ctrl = shield.wrap(js.GravityCompensation(planar3))
    q0 = planar3.neutral()
    nominal = js.simulate(planar3, ctrl, q0, duration=0.3)
    perturbed = js.simulate(planar3, ctrl, q0, duration=0.3, plant=plant)
    # Gravity compensation of the nominal model holds the nominal plant and not the heavier one.
    np.testing.assert_allclose(nominal.q[-1], q0, atol=1e-9)
    assert np.max(np.abs(perturbed.q[-1] - q0)) > 1e-3
    assert np.all(np.isfinite(perturbed.q))


def test_plant_must_match(planar3: js.Robot) -> None:
    with pytest.raises(js.ConfigurationError, match="same nq and nv"):
        js.simulate(planar3, js.ZeroTorque(planar3), planar3.neutral(), duration=0.01, plant=js.Robot.load("ur5"))


def test_noise_and_delay_are_seeded(planar3: js.Robot) -> None:
    ctrl = js.JointPD(planar3, planar3.neutral() + 0.2, kp=50.0, kd=5.0)
    runs = [
        js.simulate(planar3, ctrl, planar3.neutral(), duration=0.05, q_noise=1e-3, v_noise=1e-2, delay=2, seed=4)
        for _ in range(2)
    ]
    np.testing.assert_array_equal(runs[0].q, runs[1].q)
    clean = js.simulate(planar3, ctrl, planar3.neutral(), duration=0.05)
    assert np.max(np.abs(runs[0].q - clean.q)) > 0.0
