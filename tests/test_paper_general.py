"""Contract of the proper maps and of the general (dense) shield on real Pinocchio models."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from scipy.integrate import solve_ivp

from jointshield import Robot, paper
from jointshield.barriers import Arcsin, Atanh, Log
from jointshield.errors import ActuationError, ConfigurationError, InvalidInputError
from jointshield.general import GeneralShield, PinocchioPlant
from jointshield.maps import LogHalfPlane, LogOutsideDisk, MapSet, MovingHalfPlane, ProperMap, StripBarrier, ZMap
from jointshield.robot import profiles_dir

rng = np.random.default_rng(7)


def _z(q):
    return (
        float(q[0] + 0.3 * np.sin(q[1])),
        np.array([1.0, 0.3 * np.cos(q[1])]),
        np.array([[0, 0], [0, -0.3 * np.sin(q[1])]]),
    )


MAPS = [
    (LogHalfPlane(2, 1, offset=-0.5, k=2.0), lambda: np.array([rng.normal(), rng.uniform(-0.4, 2)])),
    (StripBarrier(2, 0, -1.0, 2.0, Atanh(), k=0.5), lambda: np.array([rng.uniform(-0.9, 1.9), rng.normal()])),
    (StripBarrier(2, 0, -1.0, 2.0, Log()), lambda: np.array([rng.uniform(-0.9, 1.9), rng.normal()])),
    (StripBarrier(2, 1, 0.0, 1.0, Arcsin()), lambda: np.array([rng.normal(), rng.uniform(0.05, 0.95)])),
    (LogOutsideDisk(2, center=(0.5, -0.2), radius=0.7, k=1.5), lambda: np.array([2.0, 1.0]) + rng.normal(size=2) * 0.5),
    (LogOutsideDisk(2, radius=1.0, inside_disk=True), lambda: rng.uniform(-0.6, 0.6, size=2)),
    (ZMap(2, _z, radius=1.0, barrier=Atanh(), k=0.2), lambda: rng.uniform(-0.5, 0.5, size=2)),
    (MovingHalfPlane(2, 1, amplitude=0.3, omega=2.0), lambda: np.array([rng.normal(), rng.uniform(0.35, 2)])),
]


@pytest.mark.parametrize("fmap,sample", MAPS, ids=lambda m: getattr(m, "name", ""))
def test_map_derivatives_against_finite_differences(fmap, sample):
    for _ in range(10):
        q, t = sample(), rng.uniform(0, 3)
        assert fmap.inside(q, t)
        fmap.check_derivatives(q, t)
        g_fd = ProperMap.gradient(fmap, q, t)
        assert np.allclose(fmap.gradient(q, t), g_fd, rtol=1e-6, atol=1e-6)
        if fmap.time_varying:
            ft, gt, ftt = fmap.time_derivatives(q, t)
            ft_fd, gt_fd, ftt_fd = ProperMap.time_derivatives(fmap, q, t)
            assert np.isclose(ft, ft_fd, rtol=1e-6) and np.allclose(gt, gt_fd, rtol=1e-5, atol=1e-6)
            assert np.isclose(ftt, ftt_fd, rtol=1e-3, atol=1e-4)


def test_wrong_analytic_derivative_is_caught():
    class Bad(LogHalfPlane):
        def hessian(self, q, t=0.0):
            return 2.0 * super().hessian(q, t)

    with pytest.raises(ConfigurationError, match="Hessian"):
        Bad(2, 1).check_derivatives([0.0, 0.5])


def test_unactuated_barrier_raises_actuation_error_naming_the_map():
    shield = GeneralShield(
        paper.point_mass(vertical=True),
        [LogHalfPlane(2, 1, name="floor"), LogHalfPlane(2, 0, -5.0, name="wall")],
        actuation=np.array([[0.0], [1.0]]),
    )
    with pytest.raises(ActuationError, match="'wall'"):
        shield.control([0.0, 1.0], [0.0, 0.0])


def test_failed_matching_raises_configuration_error():
    c = paper.cartpole_constants()

    def metric(q):  # controlled-Lagrangian-like but with a wrong coupling term
        cs = np.cos(q[1])
        return np.array([[c.gamma, 1.7 * c.beta * cs], [1.7 * c.beta * cs, c.alpha + 0.1 * c.beta**2 * cs * cs]])

    shield = GeneralShield(paper.cartpole(), actuation=np.array([[1.0], [0.0]]), metric=metric)
    with pytest.raises(ConfigurationError, match="matching"):
        shield.control([0.1, 0.3], [0.2, -0.4])


def test_outside_region_and_bad_shapes_raise():
    shield = paper.landing()
    with pytest.raises(InvalidInputError, match="ln y"):
        shield.control([0.0, -0.1], [0.0, 0.0])
    with pytest.raises(InvalidInputError, match="shape"):
        shield.control([0.0, 1.0, 2.0], [0.0, 0.0])
    with pytest.raises(InvalidInputError, match="finite"):
        shield.control([0.0, np.nan], [0.0, 0.0])


def planar3_shield():
    robot = Robot.from_urdf(profiles_dir() / "planar3.urdf")
    maps = MapSet(
        StripBarrier(robot.nv, i, robot.lower[i], robot.upper[i], Atanh(), k=0.3, name=robot.dof_names[i])
        for i in range(robot.nv)
    )
    return robot, GeneralShield(robot, maps)


def test_arm_closed_loop_is_what_the_plant_does_and_inputs_are_not_mutated():
    robot, shield = planar3_shield()
    data = robot.model.createData()
    for _ in range(20):
        q = robot.random_configuration(rng, margin=0.05)
        v, u_nom = rng.normal(size=3), rng.normal(size=3) * 5
        q0, v0, u0 = q.copy(), v.copy(), u_nom.copy()
        st = shield.evaluate(q, v, u_nom)
        assert np.allclose(pin.aba(robot.model, data, q, v, st.u), st.a, rtol=1e-9, atol=1e-9)
        jac = shield.maps.jacobian(q)
        assert np.allclose(st.u, u_nom - jac.T @ (jac @ st.a + shield.maps.drift(q, v)), rtol=1e-9, atol=1e-9)
        assert np.array_equal(q, q0) and np.array_equal(v, v0) and np.array_equal(u_nom, u0)


@pytest.mark.slow
def test_arm_complete_energy_is_conserved_and_damping_dissipates():
    robot, shield = planar3_shield()
    # near the hanging posture (q1 = pi/2): gravity does not pin a joint against its limit, where a proper
    # map makes it settle onto the limit asymptotically and the energy loses its digits
    q0, v0 = np.array([1.2, 0.3, -0.3]), np.array([1.0, -1.0, 1.0])
    for kd in (0.0, 2.0):

        def rhs(t, x, kd=kd):
            q, v = x[:3], x[3:]
            return np.concatenate([v, shield.acceleration(q, v, w=shield.damping(q, v, kd))])

        sol = solve_ivp(
            rhs,
            (0, 3.0),
            np.concatenate([q0, v0]),
            method="DOP853",
            rtol=1e-10,
            atol=1e-12,
            t_eval=np.linspace(0, 3.0, 301),
        )
        e = np.array([shield.energy(x[:3], x[3:]) for x in sol.y.T])
        assert sol.status == 0
        if kd == 0.0:
            assert np.ptp(e) < 1e-7 * max(1.0, abs(e[0]))
        else:
            assert np.all(np.diff(e) < 1e-9) and e[-1] < e[0] - 0.1
        qs = sol.y[:3].T
        assert np.all((qs > robot.lower) & (qs < robot.upper))


@pytest.mark.slow
def test_energy_shaping_drives_energy_to_the_target():
    robot, shield = planar3_shield()
    q0, v0 = np.array([1.2, 0.3, -0.3]), np.array([0.5, -0.5, 0.5])
    e0 = shield.energy(q0, v0)
    target = e0 + 0.5

    def rhs(t, x):
        q, v = x[:3], x[3:]
        return np.concatenate([v, shield.acceleration(q, v, w=shield.energy_shaping(q, v, target, 0.5))])

    sol = solve_ivp(rhs, (0, 10.0), np.concatenate([q0, v0]), method="DOP853", rtol=1e-10, atol=1e-12)
    e = shield.energy(sol.y[:3, -1], sol.y[3:, -1])
    assert abs(e - target) < 1e-3 * abs(target - e0)


def test_plant_validation():
    with pytest.raises(ConfigurationError, match="shape"):
        PinocchioPlant(paper.cartpole(), np.ones((3, 1)))
    with pytest.raises(ConfigurationError, match="nv"):
        GeneralShield(paper.cartpole(), [LogHalfPlane(3, 0)])
