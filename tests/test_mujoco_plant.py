"""The MuJoCo plant against Pinocchio: the same mass matrix and bias forces at random states, the
same free motion under the same integrator, the q layout of continuous joints, divergence and
conversion errors, and ``--plant mujoco`` through the benchmark runner.

Tolerances. Both engines evaluate the same model (MJCF written from the Pinocchio model), so at
one state they differ by the round-off of two algorithms (CRBA/RNEA vs MuJoCo's composite rigid
body and recursive Newton-Euler, MuJoCo also diagonalising each inertia): measured up to 5e-15 of
the largest entry, asserted 1e-11. Under the same scheme (semi-implicit Euler or RK4, 0.1 ms
steps) for 0.5 s the runs differ by that round-off grown along 5000 steps: measured up to 1e-13
rad and 3e-11 rad/s on the panda, ur5 and kinova, asserted 1e-9 rad and 1e-8 rad/s. That is far
below the schemes' own error (Euler and RK4 at 0.1 ms differ by about 1e-3 rad after 0.5 s of
free fall on the panda) and below what a modelling difference gives (an armature of 1e-4 kg·m²
on one panda joint moves the state by 4e-4 rad in 0.2 s, checked below).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
import pytest

import jointshield as js
from jointshield.bench import plants, runner
from jointshield.bench.mujoco_plant import INTEGRATORS, MujocoPlant, mujoco_version, to_mjcf
from jointshield.bench.report import format_report
from jointshield.bench.scenarios import SCENARIOS
from jointshield.controllers import JointPD, ZeroTorque
from jointshield.errors import ConfigurationError, InvalidInputError, RobotLoadError
from jointshield.robot import profiles_dir
from jointshield.simulation import Integrator, PhysicsEngine

pytestmark = pytest.mark.bench

#: Arms with every joint kind the converter takes: revolute about x/y/z (panda, ur5, talos_arm),
#: continuous (kinova, tiago), prismatic (tiago), an unaligned axis (finger_edu).
ROBOTS = ("panda", "ur5", "kinova", "tiago", "finger_edu", "talos_arm")
STATE_TOL = 1e-11
Q_TOL, V_TOL = 1e-9, 1e-8

PLANAR_JOINT = """<robot name="planar_joint"><link name="base"/>
<link name="b"><inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>
<joint name="slide_and_turn" type="planar"><parent link="base"/><child link="b"/><axis xyz="0 0 1"/></joint>
</robot>"""


@pytest.fixture(scope="module")
def loaded() -> dict[str, js.Robot]:
    return {name: js.Robot.load(name) for name in ROBOTS}


def _full(M: np.ndarray) -> np.ndarray:
    return np.triu(M) + np.triu(M, 1).T


def test_mujoco_is_installed_in_the_version_pyproject_asks_for() -> None:
    major = int(mujoco_version().split(".")[0])
    assert major >= 4 and mujoco_version() == mujoco.__version__  # mj_fullM(m, d, dst) is 4.0's signature


def test_the_plant_is_a_physics_engine(loaded) -> None:
    plant = MujocoPlant(loaded["panda"])
    assert isinstance(plant, PhysicsEngine) and not isinstance(loaded["panda"], PhysicsEngine)
    assert plant.model.nq == 7 and plant.model.ngeom == 0 and plant.model.nu == 0


@pytest.mark.parametrize("name", ROBOTS)
def test_mass_matrix_and_bias_match_pinocchio(loaded, name: str) -> None:
    robot = loaded[name]
    plant = MujocoPlant(robot)
    data = robot.model.createData()
    rng = np.random.default_rng(7)
    for _ in range(10):
        q = robot.random_configuration(rng)
        v = rng.normal(0.0, 1.0, robot.nv)
        M = _full(pin.crba(robot.model, data, q))
        h = pin.nonLinearEffects(robot.model, data, q, v)
        np.testing.assert_allclose(plant.mass_matrix(q), M, rtol=0, atol=STATE_TOL * np.abs(M).max())
        np.testing.assert_allclose(plant.bias(q, v), h, rtol=0, atol=STATE_TOL * max(1.0, np.abs(h).max()))


def test_armature_and_gravity_are_those_of_the_pinocchio_model(loaded) -> None:
    model = pin.Model(loaded["ur5"].model)
    model.armature[:] = np.linspace(0.01, 0.2, model.nv)
    model.gravity.linear = np.array([1.0, -2.0, -9.0])
    robot = js.Robot.from_model(model)
    plant = MujocoPlant(robot)
    data = model.createData()
    q, v = robot.random_configuration(np.random.default_rng(1)), np.full(robot.nv, 0.5)
    M = _full(pin.crba(model, data, q))
    assert np.abs(M - _full(pin.crba(loaded["ur5"].model, data, q))).max() > 0.009  # armature on the diagonal
    np.testing.assert_allclose(plant.mass_matrix(q), M, rtol=0, atol=1e-12)
    np.testing.assert_allclose(plant.bias(q, v), pin.nonLinearEffects(model, data, q, v), rtol=0, atol=1e-11)


def test_mjcf_turns_off_limits_contacts_and_damping(loaded) -> None:
    robot = loaded["panda"]  # its URDF has joint damping, which pin.aba does not apply
    assert np.abs(robot.model.damping).max() > 0.0
    text = to_mjcf(robot)
    assert "<geom" not in text and 'constraint="disable"' in text and 'contact="disable"' in text
    m = MujocoPlant(robot).model
    assert not m.jnt_limited.any() and not m.dof_damping.any() and not m.dof_frictionloss.any()
    np.testing.assert_allclose(m.opt.gravity, robot.model.gravity.linear)
    assert m.opt.timestep == 1e-4 and m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4


def _free_run(robot: js.Robot, integrator: str, controller, q0: np.ndarray, v0: np.ndarray):
    pin_traj = js.simulate(robot, controller, q0, v0, 0.5, 1e-3, integrator=integrator, clip=False)
    mj = MujocoPlant(robot, integrator=integrator)
    mj_traj = js.simulate(robot, controller, q0, v0, 0.5, 1e-3, plant=mj, clip=False)
    return pin_traj, mj_traj


@pytest.mark.parametrize("integrator", ["euler", "rk4"])
@pytest.mark.parametrize("name", ["panda", "ur5", "kinova"])
@pytest.mark.parametrize("control", ["zero", "gravity_pd"])
def test_free_motion_agrees_with_pinocchio(loaded, name: str, integrator: str, control: str) -> None:
    robot = loaded[name]
    rng = np.random.default_rng(11)
    q0 = robot.random_configuration(rng, margin=0.2)
    v0 = rng.normal(0.0, 0.5, robot.nv)
    if control == "zero":
        controller = ZeroTorque(robot)
    else:  # gravity compensation and a PD at 5 rad/s, critically damped, per joint's effective inertia
        inertia = 1.0 / np.diag(np.linalg.inv(_full(pin.crba(robot.model, robot.model.createData(), q0))))
        target = robot.random_configuration(rng, margin=0.2)
        controller = JointPD(robot, target, kp=25.0 * inertia, kd=10.0 * inertia)

    a, b = _free_run(robot, integrator, controller, q0, v0)
    assert b.meta["plant"] == "mujoco" and a.meta["plant"] == "pinocchio"
    dq = np.array([pin.difference(robot.model, x, y) for x, y in zip(a.q, b.q, strict=True)])
    moved = np.abs(np.array([pin.difference(robot.model, q0, x) for x in a.q])).max()
    assert moved > 0.05  # the arm moved, so agreement is not trivial
    assert np.abs(dq).max() < Q_TOL and np.abs(a.v - b.v).max() < V_TOL
    np.testing.assert_array_equal(a.margin < 0, b.margin < 0)


def test_a_modelling_difference_is_far_above_the_tolerance(loaded) -> None:
    robot = loaded["panda"]
    model = pin.Model(robot.model)
    model.armature[3] = 1e-4
    heavier = MujocoPlant(js.Robot.from_model(model))
    q0, v0 = robot.neutral(), np.full(robot.nv, 0.5)
    a = js.simulate(robot, ZeroTorque(robot), q0, v0, 0.2, 1e-3, integrator="rk4", clip=False)
    b = js.simulate(robot, ZeroTorque(robot), q0, v0, 0.2, 1e-3, plant=heavier, clip=False)
    assert np.abs(a.q - b.q).max() > 1e5 * Q_TOL


def test_continuous_joints_map_to_angles_and_back(loaded) -> None:
    robot = loaded["kinova"]
    plant = MujocoPlant(robot)
    rng = np.random.default_rng(2)
    q, v = robot.random_configuration(rng), rng.normal(size=robot.nv)
    qpos, qvel = plant.to_mujoco(q, v)
    assert qpos.shape == (plant.model.nq,) == (robot.nv,) and robot.nq == robot.nv + 3
    for j in range(1, robot.model.njoints):
        jm = robot.model.joints[j]
        if jm.nq == 2:
            c, s = q[jm.idx_q], q[jm.idx_q + 1]
            assert qpos[plant.qpos_index[j - 1]] == pytest.approx(np.arctan2(s, c), abs=1e-15)
        else:
            assert qpos[plant.qpos_index[j - 1]] == q[jm.idx_q]
        assert qvel[plant.dof_index[j - 1]] == v[jm.idx_v]
    back_q, back_v = plant.from_mujoco(qpos, qvel)
    np.testing.assert_allclose(pin.difference(robot.model, q, back_q), 0.0, atol=1e-15)
    np.testing.assert_array_equal(back_v, v)


def test_continuous_joint_past_pi_agrees(loaded) -> None:
    robot = loaded["kinova"]
    q0 = robot.neutral()
    jm = next(robot.model.joints[j] for j in range(1, robot.model.njoints) if robot.model.joints[j].nq == 2)
    q0[jm.idx_q : jm.idx_q + 2] = np.cos(3.1), np.sin(3.1)
    v0 = np.zeros(robot.nv)
    v0[jm.idx_v] = 2.0  # through θ = π within the run
    a = js.simulate(robot, ZeroTorque(robot), q0, v0, 0.2, 1e-3, integrator="rk4", clip=False)
    b = js.simulate(robot, ZeroTorque(robot), q0, v0, 0.2, 1e-3, plant=MujocoPlant(robot), clip=False)
    assert a.q[-1, jm.idx_q + 1] < 0.0  # sin θ changed sign: the joint passed π
    np.testing.assert_allclose(b.q, a.q, rtol=0, atol=Q_TOL)


def test_divergence_comes_back_as_the_simulator_error(loaded, tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    robot = loaded["panda"]
    huge = np.full(robot.nv, 1e13)
    plant = MujocoPlant(robot)
    with pytest.raises(InvalidInputError, match="diverged"):
        js.simulate(robot, lambda t, q, v: huge, robot.neutral(), None, 0.01, 1e-3, plant=plant, clip=False)
    assert "unstable" in str(plant.warning) and mujoco.get_mju_user_warning() is None
    assert list(tmp_path.iterdir()) == []  # MuJoCo wrote no MUJOCO_LOG.TXT


def test_bad_options_and_joints_raise_typed_errors(loaded) -> None:
    robot = loaded["panda"]
    with pytest.raises(ConfigurationError, match="integrator must be one of"):
        MujocoPlant(robot, integrator="verlet")
    with pytest.raises(ConfigurationError, match="timestep"):
        to_mjcf(robot, timestep=0.0)
    with pytest.raises(ConfigurationError, match="whole number of MuJoCo steps"):
        js.simulate(robot, ZeroTorque(robot), robot.neutral(), None, 0.01, 1.05e-3, plant=MujocoPlant(robot))
    with pytest.raises(RobotLoadError, match="'slide_and_turn'.*cannot be converted"):
        MujocoPlant(js.Robot.from_urdf_string(PLANAR_JOINT))
    with pytest.raises(RobotLoadError, match="MuJoCo rejected.*point_mass_planar.*inertia"):
        MujocoPlant(js.Robot.load(str(profiles_dir() / "point_mass_planar.urdf")))
    with pytest.raises(ConfigurationError, match="unknown plant 'bullet'; plants are: pinocchio, mujoco"):
        plants.check_plant("bullet")
    assert sorted(INTEGRATORS) == ["euler", "implicitfast", "rk4"]


def test_a_plant_of_another_robot_is_refused(loaded) -> None:
    with pytest.raises(ConfigurationError, match="same nq and nv"):
        js.simulate(
            loaded["panda"],
            ZeroTorque(loaded["panda"]),
            loaded["panda"].neutral(),
            None,
            0.01,
            1e-3,
            plant=MujocoPlant(loaded["ur5"]),
        )


def test_any_plant_object_replaces_pinocchio_in_the_loop(loaded) -> None:
    """The seam itself: a PhysicsEngine that integrates with Pinocchio gives the default rollout bit for bit."""
    robot = loaded["ur5"]

    class AbaEngine:
        name = "pinocchio-again"

        def __init__(self, robot: js.Robot) -> None:
            self.robot = robot

        def period(self, q, v, tau, dt):
            return Integrator(self.robot, dt / 10, 10, "euler").period(q, v, tau)

    shield = js.Shield(robot)
    pd = JointPD(robot, robot.past_limit_target(0.3), 100.0, 20.0)
    kw = dict(q_noise=1e-3, v_noise=1e-2, seed=4, delay=1, actuator=js.Actuator(torque_rate=robot.effort_limit * 5))
    a = js.simulate(robot, shield.wrap(pd), robot.neutral(), None, 0.3, 1e-3, **kw)
    b = js.simulate(robot, js.Shield(robot).wrap(pd), robot.neutral(), None, 0.3, 1e-3, plant=AbaEngine(robot), **kw)
    for field in ("q", "v", "tau", "tau_applied", "margin"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    assert b.meta["plant"] == "pinocchio-again"


def test_run_method_on_mujoco_is_simulate_on_the_mujoco_plant(loaded) -> None:
    robot = js.Robot.load("planar3")
    rollout = SCENARIOS["perturbed_plant"].rollouts(robot, quick=True)[0]
    rollout.duration = 0.2
    traj, _ = runner.run_method(robot, "unshielded", rollout, 1e-3, plant="mujoco")
    direct = js.simulate(
        robot, rollout.nominal, rollout.q0, rollout.v0, 0.2, 1e-3, plant=MujocoPlant(rollout.plant), seed=rollout.seed
    )
    assert traj.meta["plant"] == "mujoco"
    np.testing.assert_array_equal(traj.q, direct.q)  # the perturbed model, in MuJoCo
    nominal = js.simulate(robot, rollout.nominal, rollout.q0, rollout.v0, 0.2, 1e-3, plant=MujocoPlant(robot))
    assert np.abs(nominal.q - traj.q).max() > 1e-6  # not the nominal model
    again, _ = runner.run_method(robot, "unshielded", rollout, 1e-3, plant="mujoco")  # the plant built once is reused
    np.testing.assert_array_equal(again.q, traj.q)


@pytest.mark.slow
def test_suite_on_both_plants_in_one_results_file(tmp_path) -> None:
    point_mass = str(profiles_dir() / "point_mass_planar.urdf")
    args = ["--quick", "--robots", "planar3", point_mass, "--scenarios", "free_fall", "--out", str(tmp_path)]
    assert runner.main([*args, "--plant", "mujoco", "--jobs", "1", "--no-progress"]) == 0
    suite = runner.Suite(["planar3", point_mass], ["free_fall"], [1000.0], quick=True)
    rows, meta = runner.run_suite(suite, tmp_path, jobs=1, progress=False)
    assert meta["plant"] == "pinocchio" and meta["tasks_run"] == 2  # the MuJoCo rows did not count as done
    keys = [(r["robot"], r["method"], r["plant"]) for r in rows]
    assert len(keys) == len(set(keys))
    by = {(r["robot"], r["method"], r["plant"]): r for r in rows}
    for m in ("jointshield", "unshielded"):
        assert by[("planar3", m, "mujoco")]["status"] == by[("planar3", m, "pinocchio")]["status"] == "ok"
        assert by[("planar3", m, "mujoco")]["violations"] == by[("planar3", m, "pinocchio")]["violations"]
    error = by[("point_mass_planar", "-", "mujoco")]
    assert error["status"] == "error" and "MuJoCo rejected" in error["note"] and "inertia" in error["note"]
    assert by[("point_mass_planar", "jointshield", "pinocchio")]["status"] == "ok"
    text = format_report(rows, meta)
    assert "| planar3 | free_fall |" in text and "| planar3 [mujoco] | free_fall |" in text
    assert "point_mass_planar [mujoco]: error: cannot run on the mujoco plant" in text
    assert "On both plants: " in text


def _report_row(robot: str, plant: str, violations: int) -> dict[str, str]:
    row = dict.fromkeys(runner.COLUMNS, "")
    row.update(robot=robot, scenario="free_fall", method="jointshield", rate_hz="1000", plant=plant, status="ok")
    row.update(rollouts="2", violations=str(violations), seconds="1")
    return row


def test_report_sets_the_plants_side_by_side_and_lists_disagreements() -> None:
    rows = [
        _report_row("ur5", "mujoco", 0),
        _report_row("panda", "mujoco", 1),
        _report_row("panda", "pinocchio", 0),
        _report_row("ur5", "pinocchio", 0),
    ]
    text = format_report(rows, {"quick": True})
    assert "On both plants: 2 rows, the same violations in 1." in text
    assert "| panda | free_fall | jointshield | 1000 | 0/2 | **1/2** |" in text
    violations = [
        line.split(" | ")[0] for line in text.splitlines() if "| free_fall |" in line and line.count("|") == 4
    ]
    assert violations == ["| ur5", "| ur5 [mujoco]", "| panda", "| panda [mujoco]"]  # robots in first-seen order
    only_pin = format_report([_report_row("panda", "pinocchio", 0)], {})
    assert "This run: `pinocchio` (`--plant`)." in only_pin and "On both plants" not in only_pin


def test_bench_parser_takes_the_plant() -> None:
    from jointshield.cli import bench_parser

    assert bench_parser().parse_args([]).plant == "pinocchio"
    assert bench_parser().parse_args(["--plant", "mujoco"]).plant == "mujoco"
    with pytest.raises(SystemExit):
        bench_parser().parse_args(["--plant", "bullet"])
