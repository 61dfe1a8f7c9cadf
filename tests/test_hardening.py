"""Hardening: bad inputs, never NaN or unbounded, recovery from beyond a limit, faults in the loop."""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from urdfs import loadable_arms, write_urdf

import jointshield as js
from jointshield import cli
from jointshield.bench import faults, recovery, soak


def one_joint(tmp_path: Path, lower: float = -1.0, upper: float = 1.0) -> Path:
    return write_urdf(tmp_path, lower=lower, upper=upper)


@pytest.fixture(scope="module")
def planar3() -> js.Robot:
    return js.Robot.from_profile("planar3")


@pytest.fixture(scope="module")
def robots() -> dict[str, js.Robot]:
    return {name: js.Robot.load(name) for name in ("planar3", "panda", "ur5")}


@pytest.fixture(scope="module")
def shields(robots: dict[str, js.Robot]) -> dict[str, js.Shield]:
    return {name: js.Shield(r) for name, r in robots.items()}


# ---------------------------------------------------------------------- 1. input validation
def test_zero_width_limits_are_rejected(tmp_path: Path) -> None:
    with pytest.raises(js.LimitsError, match=r"'shoulder' has zero-width limits \[0.5, 0.5\]; lock it"):
        js.Robot.from_urdf(one_joint(tmp_path, 0.5, 0.5))


@pytest.mark.parametrize(
    ("kwargs", "error", "pattern"),
    [
        (
            {"effort_limit": -5.0},
            js.ConfigurationError,
            r"effort_limit must be finite and >= 0; got \{'shoulder': -5.0\}",
        ),
        ({"effort_limit": np.nan}, js.ConfigurationError, "effort_limit must be finite and >= 0"),
        ({"velocity_limit": np.inf}, js.ConfigurationError, "velocity_limit must be finite and >= 0"),
        ({"velocity_limit": {"shoulder": np.nan}}, js.ConfigurationError, r"got \{'shoulder': nan\}"),
        ({"effort_limit": "ten"}, js.ConfigurationError, "effort_limit must be a number, a sequence of 1 numbers"),
        ({"effort_limit": {"shoulder": "x"}}, js.ConfigurationError, r"effort_limit\['shoulder'\] must be a real"),
        ({"locked_joints": "shoulder"}, js.ConfigurationError, "locked_joints must be a list of joint names"),
        ({"locked_joints": {"shoulder": np.nan}}, js.ConfigurationError, "locked value of joint 'shoulder' must be"),
        ({"locked_joints": {"shoulder": 3.0}}, js.LimitsError, r"locked value 3 of joint 'shoulder' is outside"),
        ({"locked_joints": ["shoulder"]}, js.RobotLoadError, r"locking \['shoulder'\] leaves no movable joint"),
    ],
)
def test_bad_urdf_options(tmp_path: Path, kwargs: dict[str, object], error: type, pattern: str) -> None:
    with pytest.raises(error, match=pattern):
        js.Robot.from_urdf(one_joint(tmp_path), **kwargs)  # type: ignore[arg-type]


def test_package_dirs_may_be_one_string(tmp_path: Path) -> None:
    robot = js.Robot.from_urdf(one_joint(tmp_path), str(tmp_path))
    assert robot.package_dirs == (str(tmp_path),)


def test_robot_needs_a_pinocchio_model() -> None:
    with pytest.raises(js.ConfigurationError, match="model must be a pinocchio.Model; got str"):
        js.Robot("panda")  # type: ignore[arg-type]


def test_random_configuration_margin(planar3: js.Robot) -> None:
    rng = np.random.default_rng(0)
    for margin in (-0.1, 0.5, 0.7):
        with pytest.raises(js.ConfigurationError, match=r"margin must be in \[0, 0.5\)"):
            planar3.random_configuration(rng, margin=margin)


@pytest.mark.parametrize(
    ("body", "pattern"),
    [
        ("urdf = 3\n", "'urdf' must be a string; got 3"),
        ('example = "panda"\nname = 3\n', "'name' must be a string"),
        ('example = "panda"\nlocked_joints = 3\n', "'locked_joints' must be an array or a table"),
        ('example = "panda"\npackage_dirs = 3\n', "'package_dirs' must be an array"),
        ('example = "panda"\npackage_dirs = [3]\n', "'package_dirs' must be an array of strings"),
        ('example = "panda"\neffort_limit = "a"\n', "'effort_limit' must be a table or a number or an array"),
    ],
)
def test_bad_profile_values(tmp_path: Path, body: str, pattern: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(body)
    with pytest.raises(js.RobotLoadError, match=pattern):
        js.Robot.from_profile(path)


def test_bad_profile_limit_value(tmp_path: Path) -> None:
    path = tmp_path / "neg.toml"
    path.write_text('example = "panda"\n[effort_limit]\npanda_joint1 = -3\n')
    with pytest.raises(js.ConfigurationError, match=r"effort_limit must be finite and >= 0; got \{'panda_joint1'"):
        js.Robot.from_profile(path)


def test_so100_lock_failure_is_a_load_error() -> None:
    # Pinocchio refuses to lock the gripper of this model (a link and a joint share a name).
    with pytest.raises(js.RobotLoadError, match=r"Pinocchio could not lock \['gripper'\]"):
        js.Robot.from_example("so100")


@pytest.mark.parametrize(
    ("options", "error", "pattern"),
    [
        ({"control_dt": "fast"}, js.ConfigurationError, "control_dt must be a real number; got 'fast'"),
        ({"duration": None}, js.ConfigurationError, "duration must be a real number"),
        ({"duration": 1e-5}, js.ConfigurationError, "shorter than one control period"),
        ({"q_noise": np.nan}, js.ConfigurationError, "q_noise must be a finite standard deviation"),
        ({"v_noise": np.inf}, js.ConfigurationError, "v_noise must be a finite standard deviation"),
        ({"v_noise": "a"}, js.ConfigurationError, "v_noise must be a real number"),
        ({"delay": np.nan}, js.ConfigurationError, "delay must be a whole number"),
        ({"delay": "1"}, js.ConfigurationError, "delay must be a real number"),
        ({"substeps": 1.5}, js.ConfigurationError, "substeps must be a whole number"),
        ({"seed": "a"}, js.ConfigurationError, "seed must be an integer or None"),
        ({"plant": "panda"}, js.ConfigurationError, "plant must be a jointshield.Robot; got str"),
    ],
)
def test_bad_simulate_option_types(planar3: js.Robot, options: dict[str, object], error: type, pattern: str) -> None:
    kwargs: dict[str, object] = {"duration": 0.01, **options}
    with pytest.raises(error, match=pattern):
        js.simulate(planar3, js.ZeroTorque(planar3), planar3.neutral(), **kwargs)  # type: ignore[arg-type]


def test_simulate_rejects_non_robots_and_non_callables(planar3: js.Robot) -> None:
    with pytest.raises(js.ConfigurationError, match="robot must be a jointshield.Robot; got str"):
        js.simulate("planar3", js.ZeroTorque(planar3), planar3.neutral(), duration=0.01)  # type: ignore[arg-type]
    with pytest.raises(js.ConfigurationError, match="controller must be callable"):
        js.simulate(planar3, 3.0, planar3.neutral(), duration=0.01)  # type: ignore[arg-type]


def test_simulate_plant_with_other_joints(planar3: js.Robot) -> None:
    other = js.Robot.from_example("asr_twodof")
    with pytest.raises(js.ConfigurationError, match=r"plant must have the same nq and nv as robot; got nq=2"):
        js.simulate(planar3, js.ZeroTorque(planar3), planar3.neutral(), duration=0.01, plant=other)


def test_simulate_adds_the_external_torque_after_the_clipping(planar3: js.Robot) -> None:
    effort = np.asarray(planar3.effort_limit)
    ext = 0.3 * effort * np.array([1.0, -1.0, 1.0])
    q0 = planar3.neutral()
    seen: list[np.ndarray] = []

    def external(t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        seen.append(q)
        return ext

    run = js.simulate(planar3, lambda t, q, v: 2.0 * effort, q0, duration=0.05, external=external, q_noise=1e-3, seed=1)
    # the same torque sent unclipped, and the external torque sent on the command, clipped with it
    sum_ = js.simulate(planar3, lambda t, q, v: effort + ext, q0, duration=0.05, clip=False)
    cmd = js.simulate(planar3, lambda t, q, v: 2.0 * effort + ext, q0, duration=0.05)
    np.testing.assert_allclose(run.q, sum_.q, rtol=0.0, atol=1e-12)
    assert np.abs(cmd.q - run.q).max() > 1e-3
    np.testing.assert_array_equal(run.tau_applied[:-1], np.tile(effort, (run.t.size - 1, 1)))
    # it sees the true state, not the noisy measurement
    np.testing.assert_array_equal(np.array(seen), run.q[:-1])
    assert run.meta["external"] and not cmd.meta["external"]


def test_simulate_rejects_bad_external_torques(planar3: js.Robot) -> None:
    zero = js.ZeroTorque(planar3)
    q0 = planar3.neutral()
    with pytest.raises(js.ConfigurationError, match="external must be callable"):
        js.simulate(planar3, zero, q0, duration=0.01, external=np.zeros(3))  # type: ignore[arg-type]
    for bad in (np.zeros(2), np.array([0.0, np.nan, 0.0])):
        with pytest.raises(js.InvalidInputError, match=r"external torque must be finite with shape \(3,\)"):
            js.simulate(planar3, zero, q0, duration=0.01, external=lambda t, q, v, bad=bad: bad)


@pytest.mark.parametrize("bad", [np.zeros(3) + 1j, np.array(["0", "0", "0"]), np.array([0.0, None, 0.0], dtype=object)])
def test_simulate_rejects_non_real_states_and_torques(planar3: js.Robot, bad: np.ndarray) -> None:
    with pytest.raises(js.InvalidInputError, match="q0 must be a real numeric array; got dtype"):
        js.simulate(planar3, js.ZeroTorque(planar3), bad, duration=0.01)
    with pytest.raises(js.InvalidInputError, match="v0 must be a real numeric array"):
        js.simulate(planar3, js.ZeroTorque(planar3), planar3.neutral(), bad, duration=0.01)
    with pytest.raises(js.InvalidInputError, match="controller output must be a real numeric array"):
        js.simulate(planar3, lambda t, q, v: bad, planar3.neutral(), duration=0.01)


def test_controllers_validate(planar3: js.Robot) -> None:
    q = planar3.neutral()
    with pytest.raises(js.ConfigurationError, match="robot must be a jointshield.Robot"):
        js.ZeroTorque("planar3")  # type: ignore[arg-type]
    with pytest.raises(js.ConfigurationError, match="q_target must be finite"):
        js.JointPD(planar3, np.full(3, np.nan))
    with pytest.raises(js.ConfigurationError, match="q_target must be a real numeric array"):
        js.JointPD(planar3, "abc")
    with pytest.raises(js.ConfigurationError, match="kp must be a real numeric array"):
        js.JointPD(planar3, q, kp="stiff")  # type: ignore[arg-type]
    with pytest.raises(js.ConfigurationError, match=r"sign must be a scalar or shape \(3,\)"):
        js.BangBang(planar3, [1.0, -1.0])
    with pytest.raises(js.ConfigurationError, match=r"sign must be \+1 or -1 per DoF"):
        js.BangBang(planar3, [1.0, 0.0, np.nan])
    with pytest.raises(js.ConfigurationError, match="reference must be callable"):
        js.ComputedTorque(planar3, 3.0)  # type: ignore[arg-type]


def test_cli_bad_flags_exit_2(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    out = str(tmp_path / "t.npz")
    cases = [
        (["simulate", "--robot", "planar3", "--duration", "-1", "--output", out], "duration must be a positive"),
        (["simulate", "--robot", "planar3", "--control-dt", "0", "--output", out], "control_dt must be a positive"),
        (["simulate", "--robot", "nope", "--output", out], "unknown robot 'nope'"),
        (["info", str(tmp_path / "absent.urdf")], "URDF file not found"),
    ]
    for argv, pattern in cases:
        assert cli.main(argv) == 2
        assert pattern in capsys.readouterr().err


def test_nothing_passed_in_is_mutated(robots: dict[str, js.Robot], shields: dict[str, js.Shield]) -> None:
    robot, shield = robots["panda"], shields["panda"]
    q = robot.neutral()
    q[robot.q_index[0]] = robot.upper[0] + 0.01  # beyond a limit: the recovery path
    v = np.linspace(-3.0, 3.0, robot.nv)
    tau = np.full(robot.nv, 1e4)
    arm = np.array(robot.model.armature)
    copies = [x.copy() for x in (q, v, tau)]
    shield.torque(q, v, tau)
    shield.acceleration(q, v, tau)
    shield.torque_dense(q, v, tau)
    shield.metric(q)
    shield.energy(q, v)
    js.simulate(robot, shield.wrap(js.JointPD(robot, q)), q, v, duration=0.005)
    for x, c in zip((q, v, tau), copies, strict=True):
        np.testing.assert_array_equal(x, c)
    np.testing.assert_array_equal(np.array(robot.model.armature), arm)


# Inputs the shield must refuse.
def test_shield_rejects_complex_state(shields: dict[str, js.Shield], robots: dict[str, js.Robot]) -> None:
    r = robots["planar3"]
    with pytest.raises(js.InvalidInputError):
        shields["planar3"].torque(r.neutral() + 1j, np.zeros(3), np.zeros(3))


def test_shield_rejects_string_arrays(shields: dict[str, js.Shield]) -> None:
    with pytest.raises(js.InvalidInputError):
        shields["planar3"].torque(np.array(["0", "0", "0"]), np.zeros(3), np.zeros(3))


def test_shield_depth_validates(shields: dict[str, js.Shield]) -> None:
    with pytest.raises(js.InvalidInputError):
        shields["planar3"].depth(np.full(3, np.nan))


def test_shield_control_dt_type(planar3: js.Robot) -> None:
    with pytest.raises(js.ConfigurationError):
        js.Shield(planar3, control_dt="x")  # type: ignore[arg-type]


# ---------------------------------------------------------------------- 2. never NaN, never unbounded
def _state(robot: js.Robot, shield: js.Shield, data: st.DataObject) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    q = robot.neutral()
    v = np.zeros(robot.nv)
    for i in np.flatnonzero(robot.limited):
        lo, up = robot.lower[i], robot.upper[i]
        kind = data.draw(st.sampled_from(["inside", "band", "hair", "on", "beyond"]))
        upper = data.draw(st.booleans())
        lim, sign = (up, 1.0) if upper else (lo, -1.0)
        if kind == "inside":
            x = data.draw(st.floats(lo, up))
        elif kind == "band":
            x = lim - sign * data.draw(st.floats(0.0, 1.0)) * shield.parameters.band[i]
        elif kind == "hair":
            x = lim - sign * data.draw(st.sampled_from([1e-12, 1e-9, 1e-6, 1e-4]))
        elif kind == "on":
            x = lim
        else:
            x = lim + sign * data.draw(st.floats(1e-9, 0.5))
        q[robot.q_index[i]] = x
        v[i] = data.draw(st.floats(-10.0, 10.0)) * robot.velocity_limit[i]
    scale = data.draw(st.sampled_from([0.0, 1.0, 10.0, 1e3, 1e9]))
    tau = np.array([data.draw(st.floats(-1.0, 1.0)) for _ in range(robot.nv)]) * scale * robot.effort_limit
    return q, v, tau


@pytest.mark.parametrize("name", ["planar3", "panda", "ur5"])
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_torque_finite_and_within_effort(
    name: str, robots: dict[str, js.Robot], shields: dict[str, js.Shield], data: st.DataObject
) -> None:
    robot, shield = robots[name], shields[name]
    q, v, tau = _state(robot, shield, data)
    out = shield.torque(q, v, tau)
    assert out.shape == (robot.nv,)
    assert np.all(np.isfinite(out))
    assert np.all(np.abs(out) <= robot.effort_limit * (1 + 1e-12))
    assert np.all(np.isfinite(shield.acceleration(q, v, tau)))


# ---------------------------------------------------------------------- 3. recovery
@pytest.mark.bench
@pytest.mark.parametrize(
    ("name", "joint", "side"),
    [
        ("panda", "panda_joint2", "upper"),
        ("panda", "panda_joint7", "lower"),
        ("ur5", "elbow_joint", "upper"),
        ("xarm7", "joint4", "lower"),
    ],  # fmt: skip
)
def test_recovery_from_beyond_a_limit(name: str, joint: str, side: str) -> None:
    robot = js.Robot.load(name)
    r = recovery.measure_recovery(robot, joint, side=side, past=0.05, duration=0.4)
    assert r.finite
    assert r.time_to_return < 0.1
    assert r.stayed_inside
    assert r.peak_effort_ratio <= 1.0 + 1e-12


@pytest.mark.bench
def test_recovery_from_five_percent_of_the_range() -> None:
    robot = js.Robot.load("panda")
    r = recovery.measure_recovery(robot, "panda_joint4", past=0.0, share=0.05, duration=0.4)
    assert r.stayed_inside and r.time_to_return < 0.1 and r.peak_effort_ratio <= 1.0 + 1e-12


def test_a_joint_past_its_urdf_limit_returns_at_the_full_recovery_speed() -> None:
    # The recovery speed (a quarter of v_max) ramps down only inside the margin, not over a
    # tenth of the band (83 mm on panda_joint2), so the joint is not slow while still past the limit.
    robot = js.Robot.load("panda")
    i = robot.dof_index("panda_joint2")
    q0 = robot.neutral()
    q0[robot.q_index[i]] = robot.upper[i] + 0.05
    shield = js.Shield(robot)
    traj = js.simulate(robot, shield.wrap(js.JointPD(robot, q0, kp=100.0, kd=20.0)), q0, duration=0.2)
    past = (traj.margin[:, i] < -1e-3) & (traj.t > 0.03)
    assert past.sum() >= 10
    assert np.all(-traj.v[past, i] >= 0.9 * 0.25 * robot.velocity_limit[i]), traj.v[past, i].max()
    assert traj.margin[-1, i] > 0.0


@pytest.mark.bench
def test_recovery_rejects_an_unlimited_joint() -> None:
    robot = js.Robot.load("kinova")
    free = [n for n, lim in zip(robot.dof_names, robot.limited, strict=True) if not lim][0]
    with pytest.raises(js.ConfigurationError, match=f"joint '{free}' is not limited; limited joints are"):
        recovery.measure_recovery(robot, free)


def test_recovery_step_keeps_every_joint_within_its_velocity_limit() -> None:
    # The recovering joint pulls on the light wrist through the coupling; the filter's velocity
    # rows keep the next-step speed of every joint within its limit.
    robot = js.Robot.load("xarm7")
    shield = js.Shield(robot)
    i = robot.dof_index("joint2")
    q = robot.neutral()
    q[robot.q_index[i]] = robot.lower[i] - 0.05
    v = np.zeros(robot.nv)
    tau = shield.torque(q, v, js.GravityCompensation(robot)(0.0, q, v))
    a = pin.aba(robot.model, robot.model.createData(), q, v, tau)
    assert np.abs(tau[i]) > 0.5 * robot.effort_limit[i]  # the recovery acts
    assert np.all(np.abs(a * shield.control_dt) <= robot.velocity_limit * (1.0 + 1e-6))


def test_outside_raise_names_the_joint(robots: dict[str, js.Robot]) -> None:
    robot = robots["panda"]
    shield = js.Shield(robot, outside="raise")
    q = robot.neutral()
    q[robot.q_index[3]] = robot.upper[3] + 0.05
    with pytest.raises(js.OutsideLimitsError, match=r"panda_joint4: q=.* not in") as info:
        shield.torque(q, np.zeros(robot.nv), np.zeros(robot.nv))
    assert info.value.joints == ["panda_joint4"]


# ---------------------------------------------------------------------- 4./5. velocity limits and faults
def test_ur5_bang_bang_holds_the_limits_within_1_3_v_max() -> None:
    # Measured: 1.245 (+) and 1.249 (−) × v_max; the velocity limit itself is not held exactly.
    robot = js.Robot.load("ur5")
    shield = js.Shield(robot)
    for sign in (1.0, -1.0):
        traj = js.simulate(robot, shield.wrap(js.BangBang(robot, sign)), robot.neutral(), duration=1.5)
        assert not traj.violated
        assert np.max(np.abs(traj.v) / robot.velocity_limit) < 1.3


def test_z1_bang_bang_holds_the_limits() -> None:
    robot = js.Robot.load("z1")
    traj = js.simulate(robot, js.Shield(robot).wrap(js.BangBang(robot, -1.0)), robot.neutral(), duration=0.6)
    assert not traj.violated


def test_plant_inertias_off_by_20_percent_cross_by_less_than_1e_4_rad(push_past_limits, scaled_plant) -> None:
    # Measured on panda: the limits are crossed by 1.6e-5 (×0.8) and 2.9e-5 rad (×1.2); what holds is 1e-4 rad.
    robot = js.Robot.load("panda")
    for scale in (0.8, 1.2):
        run = push_past_limits(robot, plant=scaled_plant(robot, scale), duration=2.0)
        assert run.min_margin > -1e-4, run


@pytest.mark.bench
@pytest.mark.slow
def test_a_shield_told_the_inertia_error_holds_a_heavier_plant() -> None:
    # Soak rollout panda 686: random torques up to 3 × effort on a plant 20 % heavier than the
    # model; panda_joint2 carries a gravity load of 64 % of its effort, and the default band's
    # braking room is not enough for the heavier arm. The band sized for inertia_error=0.2 is.
    ro = soak.draw_rollout("panda", 686)
    assert (ro.mass_scale, ro.delay, ro.disturbance, ro.q_noise, ro.v_noise) == (1.2, 0, 0.0, 0.0, 0.0)
    assert soak.run_rollout("panda", 686, shield_kind="default").violation_depth > 0.01
    assert soak.run_rollout("panda", 686).violation_depth == 0.0


def test_inertia_error_sizes_the_braking_for_the_heaviest_plant() -> None:
    robot = js.Robot.load("ur10")
    exact = js.Shield(robot).parameters
    heavy = js.Shield(robot, inertia_error=0.2).parameters
    lim = robot.limited
    tau = robot.effort_limit[lim]
    expected = np.maximum(tau - 1.2 * exact.gravity_max[lim], 0.05 * tau) / (1.2 * exact.inertia_max[lim])
    np.testing.assert_allclose(heavy.brake_acceleration[lim], expected, rtol=1e-12)
    assert np.all(heavy.band[lim] >= exact.band[lim]) and np.any(heavy.band[lim] > exact.band[lim])
    for bad in (-0.1, 1.0, float("nan")):
        with pytest.raises(js.ConfigurationError, match="inertia_error must be a fraction in"):
            js.Shield(robot, inertia_error=bad)


def test_limits_hold_with_sensor_noise_and_250_hz(push_past_limits) -> None:
    robot = js.Robot.load("ur5")
    for fault, level in (("q_noise", 1e-3), ("v_noise", 1e-2), ("control_dt", 4e-3), ("delay", 1)):
        run = push_past_limits(robot, duration=1.0, **{fault: level})
        assert run.min_margin > 0.0, run


@pytest.mark.bench
def test_scaled_plant_scales_masses_and_leaves_the_robot() -> None:
    robot = js.Robot.load("panda")
    plant = soak.scaled_plant(robot, 1.2)
    for i in range(1, robot.model.njoints):
        assert plant.model.inertias[i].mass == pytest.approx(1.2 * robot.model.inertias[i].mass)
    assert plant.model is not robot.model


@pytest.mark.bench
def test_return_time_covers_a_return_from_beyond_a_limit() -> None:
    # panda_joint2 4 cm past its lower limit, the arm stretched, moving further out at its
    # velocity limit, on a plant 20 % heavier than the model: the shield told of it has it back in time.
    robot = js.Robot.load("panda")
    shield = js.Shield(robot, inertia_error=0.2)
    lim = robot.limited
    q = 0.5 * (robot.lower + robot.upper)
    q[3] = -0.3
    v = np.zeros(robot.nv)
    q[1], v[1] = robot.lower[1] - 0.04, -robot.velocity_limit[1]
    planned = soak.return_time(shield, q, v)
    assert soak.return_time(shield, q, 0.0 * v) < planned
    run = js.simulate(robot, shield.wrap(js.GravityCompensation(robot)), q, v, duration=planned + 0.2,
                      plant=soak.scaled_plant(robot, 1.2))  # fmt: skip
    inside = (run.margin[:, lim] >= 0.5 * shield.parameters.margin[lim]).all(axis=1)
    first = int(np.argmax(inside))
    assert inside.any() and inside[first:].all()
    assert run.t[first] <= planned
    assert soak.return_time(shield, 0.5 * (robot.lower + robot.upper), v) == 0.0


def test_a_told_shield_gathers_its_recovery_speed_at_the_braking_deceleration_on_every_plant(scaled_plant) -> None:
    # panda_joint2 at rest 3 cm past its lower limit with the arm stretched, gravity pulling it
    # further out: on plants 0.8, 1 and 1.2 times the model, the shield's first torque brings it
    # back at no less than its braking deceleration (the plant's acceleration by Pinocchio's ABA;
    # the filter's rows are soft, within 0.1 %). Asking the model for a_brake, the heavier
    # plant fell further out.
    robot = js.Robot.load("panda")
    shield = js.Shield(robot, inertia_error=0.2)
    q = 0.5 * (robot.lower + robot.upper)
    q[1], q[3] = robot.lower[1] - 0.03, -0.1
    v = np.zeros(robot.nv)
    tau = shield.torque(q, v, np.zeros(robot.nv))
    a_brake = shield.parameters.brake_acceleration[1]
    for scale in (0.8, 1.0, 1.2):
        plant = scaled_plant(robot, scale)
        back = pin.aba(plant.model, plant.model.createData(), q, v, tau)[1]
        assert back >= a_brake * (1.0 - 1e-3), (scale, back, a_brake)
    assert np.all(np.abs(tau) <= robot.effort_limit)


@pytest.mark.bench
@pytest.mark.slow
def test_soak_rollout_892_is_back_inside_before_it_ends() -> None:
    # panda_joint2 starts 3 cm past its lower limit on the plant 20 % heavier. Gathering its
    # recovery speed at the model's a_brake, the model's gravity error ate most of each step and
    # it was back only after the rollout's end.
    ro = soak.draw_rollout("panda", 892)
    assert ro.mass_scale == 1.2
    assert soak.run_rollout("panda", 892).violation_depth == 0.0


@pytest.mark.bench
@pytest.mark.slow
# ---------------------------------------------------------------------- 7. soak
def test_a_soak_start_beyond_a_limit_runs_until_the_shield_can_have_brought_it_back(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # Rollout panda 6161 starts with panda_joint2 4 cm out and moving further out at 0.98 v_max
    # on the heavier plant: it runs for return_time + HELD_TIME, longer than its drawn 0.5 s.
    # It is back within the drawn 0.5 s as well; gathering its recovery speed at the model's
    # a_brake, it was not.
    drawn = soak.draw_rollout("panda", 6161)
    res = soak.run_rollout("panda", 6161)
    assert res.rollout.duration > drawn.duration + soak.HELD_TIME
    assert res.violation_depth == 0.0
    monkeypatch.setattr(soak, "HELD_TIME", -math.inf)
    short = soak.run_rollout("panda", 6161)
    assert short.rollout.duration == drawn.duration and short.violation_depth == 0.0


@pytest.fixture
def fresh_shields() -> Iterator[None]:
    """The soak's cached shields are rebuilt before and after the test."""
    soak.cached_shield.cache_clear()
    yield
    soak.cached_shield.cache_clear()


@pytest.mark.bench
@pytest.mark.slow
def test_the_soak_disturbance_is_an_external_torque(monkeypatch: pytest.MonkeyPatch, fresh_shields: None) -> None:
    # Rollout panda 1237, with the default margin: panda_joint2 is held at full effort on the
    # heavier plant. A disturbance on the command is clipped with the saturated torque, a steady
    # push out (the wide profile); the envelope's, an external torque, is not.
    monkeypatch.setattr(soak, "TOLD_MARGIN", js.shield.parameters.MARGIN)
    assert soak.run_rollout("panda", 1237, "wide").violation_depth > 1e-3
    assert soak.run_rollout("panda", 1237).violation_depth == 0.0


@pytest.mark.bench
@pytest.mark.slow
def test_the_told_margin_holds_a_joint_at_full_effort_against_the_others_braking(
    monkeypatch: pytest.MonkeyPatch, fresh_shields: None
) -> None:
    # Rollout panda 3429, on the plant 20 % heavier and without noise or disturbance:
    # panda_joint2 is held at its upper limit with gravity at 74 % of its effort while
    # panda_joint4 and the wrists brake at their own limits; their reaction takes it past the
    # default 0.01 rad margin and 4 mm past its URDF limit. Within TOLD_MARGIN it stays.
    ro = soak.draw_rollout("panda", 3429)
    assert (ro.mass_scale, ro.q_noise, ro.v_noise, ro.disturbance) == (1.2, 0.0, 0.0, 0.0)
    assert soak.run_rollout("panda", 3429).violation_depth == 0.0
    soak.cached_shield.cache_clear()
    monkeypatch.setattr(soak, "TOLD_MARGIN", js.shield.parameters.MARGIN)
    assert soak.run_rollout("panda", 3429).violation_depth > 3e-3


@pytest.mark.bench
@pytest.mark.slow
def test_soak_rollout_replays_identically() -> None:
    a = soak.run_rollout("panda", 3)
    b = soak.run_rollout("panda", 3)
    assert a == b
    assert a.finite


@pytest.mark.bench
def test_soak_counts_crossings_after_the_shield_holds_every_joint() -> None:
    held = np.array([0.01, 0.01])
    # joint 0 starts on its limit and is pushed 2 mm out; both are inside by step 3; joint 1 crosses by 3 mm
    margin = np.array([[0.0, 0.02], [-0.002, 0.02], [0.004, 0.02], [0.006, 0.02], [0.006, -0.003], [0.01, 0.0]])
    assert soak.crossings(margin, held) == (0.003, 0.002)
    # a start beyond a limit is no excursion; a run that never gets every joint in is a violation
    assert soak.crossings(np.array([[-0.05, 0.02], [-0.01, 0.02], [0.006, 0.02]]), held) == (0.0, 0.0)
    assert soak.crossings(np.array([[-0.05, 0.02], [0.004, 0.02]]), held) == (math.inf, 0.0)


@pytest.mark.bench
def test_soak_fault_profiles() -> None:
    # The envelope profile never draws a delay at 250 Hz; the wide one does; the same seed draws
    # the same controller and start either way.
    draws = {f: [soak.draw_rollout("ur5", s, f) for s in range(300)] for f in soak.FAULT_PROFILES}
    assert not any(r.delay and r.control_dt != 1e-3 for r in draws["envelope"])
    assert any(r.delay and r.control_dt != 1e-3 for r in draws["wide"])
    for a, b in zip(draws["envelope"], draws["wide"], strict=True):
        assert (a.controller, a.start_modes, a.mass_scale) == (b.controller, b.start_modes, b.mass_scale)
    with pytest.raises(js.ConfigurationError, match="unknown fault profile 'harsh'; choose from"):
        soak.draw_rollout("ur5", 0, "harsh")
    with pytest.raises(js.ConfigurationError, match="unknown shield 'naive'; choose from"):
        soak.draw_rollout("ur5", 0, "envelope", "naive")


# ---------------------------------------------------------------------- every loadable arm
ARMS = loadable_arms()
#: Arms whose URDF limits no 1 kHz torque loop can hold, with the measured reason.
UNHOLDABLE = {
    "finger_edu": "placeholder limits: 1000 N·m on 5e-3 kg·m² change a speed by 200 rad/s per period",
    "talos_arm": "arm_left_1 effort (22 N·m) is below its gravity load (27.5 N·m); bang-bang reaches 1.73 v_max",
}
#: Measured worst: 1.27 × v_max (baxter under bang-bang); in the recoveries 1.23 (finger_edu).
VELOCITY_TOLERANCE = 1.3


def test_the_arm_list_is_what_the_installed_models_give() -> None:
    assert {"panda", "ur5", "ur10", "xarm7", "kinova"} <= set(ARMS)
    assert "so100" not in ARMS and "double_pendulum" not in ARMS


#: The arm the fast tier runs the every-arm tests on; the others are marked slow.
FAST_ARM = "panda"


def _arm_param(name: str, *, unholdable: bool = False):
    """``name`` as a parameter, slow unless it is FAST_ARM; with ``unholdable``, UNHOLDABLE arms xfail."""
    marks = [] if name == FAST_ARM else [pytest.mark.slow]
    if unholdable and name in UNHOLDABLE:
        marks.append(pytest.mark.xfail(strict=True, reason=UNHOLDABLE[name]))
    return pytest.param(name, marks=marks, id=name)


@pytest.mark.bench
@pytest.mark.parametrize("name", [_arm_param(n) for n in ARMS])
def test_recovery_on_every_arm(name: str) -> None:
    # Every limited joint, 0.05 rad beyond its upper or lower limit (alternating), a PD holding it
    # there: back inside within 0.4 s (baxter, the slowest arm, takes 0.15 s), or at the
    # recovery speed (a quarter of v_max) plus 0.1 s on a slow joint (tiago's torso, 0.07 m/s).
    robot = js.Robot.load(name)
    shield = js.Shield(robot)
    for k, i in enumerate(np.flatnonzero(robot.limited)):
        side = "upper" if k % 2 == 0 else "lower"
        bound = max(0.4, (0.05 + shield.parameters.margin[i]) / (0.25 * robot.velocity_limit[i]) + 0.1)
        r = recovery.measure_recovery(
            robot, robot.dof_names[i], side=side, past=0.05, duration=bound + 0.2, shield=shield
        )
        where = f"{name}/{robot.dof_names[i]} {side}"
        assert r.finite, where
        assert r.time_to_return <= bound, f"{where}: returned after {r.time_to_return} s"
        assert r.stayed_inside, where
        assert r.peak_effort_ratio <= 1.0 + 1e-12, where
        assert r.peak_speed_ratio <= VELOCITY_TOLERANCE, (
            f"{where}: {r.peak_speed_ratio:.3f} v_max at {r.peak_speed_joint}"
        )


@pytest.mark.bench
@pytest.mark.parametrize("name", [_arm_param(n, unholdable=True) for n in ARMS])
def test_velocity_limits_on_every_arm(name: str) -> None:
    # A stiff PD from 10 % of each range to past the upper limits, and bang-bang both ways:
    # every speed within VELOCITY_TOLERANCE × v_max and the URDF limits held; unshielded, they are not.
    robot = js.Robot.load(name)
    out = faults.velocity_tolerance(robot, duration=1.0)
    for run in ("pd", "bangbang+", "bangbang-"):
        assert out[f"{run} speed"] <= VELOCITY_TOLERANCE, f"{name}/{run}: {out[f'{run} speed']:.3f} v_max"
        assert out[f"{run} margin"] > 0.0, f"{name}/{run}: crossed by {-out[f'{run} margin']:.3g} rad"
    bare = js.simulate(robot, js.BangBang(robot, 1.0), robot.neutral(), duration=1.0, stop_on_violation=True)
    vmax = np.where(robot.velocity_limit > 0, robot.velocity_limit, np.inf)
    assert bare.violated or np.max(np.abs(bare.v) / vmax) > VELOCITY_TOLERANCE
