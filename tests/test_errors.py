"""Every bad input raises a typed error whose message names the problem."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from urdfs import write_urdf

import jointshield as js


@pytest.fixture(scope="module")
def planar3() -> js.Robot:
    return js.Robot.from_profile("planar3")


@pytest.fixture(scope="module")
def shield(planar3: js.Robot) -> js.Shield:
    return js.Shield(planar3)


def test_small_urdf_loads(tmp_path: Path) -> None:
    # The template itself is valid, so the failures below are caused by what each test changes.
    r = js.Robot.from_urdf(write_urdf(tmp_path))
    assert r.nv == 1 and r.limited.tolist() == [True]
    assert (r.lower[0], r.upper[0]) == (-1.0, 1.0)


def test_unknown_robot_lists_the_valid_names() -> None:
    with pytest.raises(js.UnknownRobotError, match="unknown robot 'pandaa'") as info:
        js.Robot.from_example("pandaa")
    for name in ("panda", "ur5", "kinova"):
        assert name in str(info.value)
    assert info.value.valid == sorted(js.EXAMPLE_ROBOTS)
    with pytest.raises(js.UnknownRobotError, match="planar3"):
        js.Robot.load("no_such_robot")


def test_missing_urdf(tmp_path: Path) -> None:
    path = tmp_path / "absent.urdf"
    with pytest.raises(js.RobotLoadError, match="not found") as info:
        js.Robot.from_urdf(path)
    assert str(path) in str(info.value)
    assert info.value.path == str(path)


def test_malformed_urdf(tmp_path: Path) -> None:
    path = tmp_path / "broken.urdf"
    path.write_text('<robot name="x"><link name="a"></robot>')
    with pytest.raises(js.RobotLoadError, match="malformed URDF"):
        js.Robot.from_urdf(path)


def test_urdf_with_wrong_root(tmp_path: Path) -> None:
    path = tmp_path / "wrong_root.urdf"
    path.write_text("<sdf><model/></sdf>")
    with pytest.raises(js.RobotLoadError, match="root element is <sdf>"):
        js.Robot.from_urdf(path)


def test_urdf_with_lower_above_upper(tmp_path: Path) -> None:
    path = write_urdf(tmp_path, lower=1.0, upper=-1.0)
    with pytest.raises(js.LimitsError, match=r"'shoulder' has lower limit 1 > upper limit -1"):
        js.Robot.from_urdf(path)


def test_urdf_without_limited_joint_cannot_be_shielded(tmp_path: Path) -> None:
    robot = js.Robot.from_urdf(write_urdf(tmp_path, kind="continuous"))
    assert not robot.limited.any()
    with pytest.raises(js.LimitsError, match="no limited joint"):
        js.Shield(robot)
    pendulum = js.Robot.from_example("double_pendulum")
    with pytest.raises(js.LimitsError, match="'double_pendulum' has no limited joint"):
        js.Shield(pendulum)


def test_missing_effort_limit(tmp_path: Path) -> None:
    robot = js.Robot.from_urdf(write_urdf(tmp_path), effort_limit=0.0)
    with pytest.raises(js.LimitsError, match=r"effort limit missing .*shoulder"):
        js.Shield(robot)


def test_unknown_locked_joint() -> None:
    with pytest.raises(js.UnknownJointError, match="joint 'panda_joint9' not found; joints are: .*panda_joint1"):
        js.Robot.from_example("panda", locked_joints=["panda_joint9"])


def test_unknown_joint_in_limit_override() -> None:
    with pytest.raises(js.UnknownJointError, match="'elbow_typo'"):
        js.Robot.from_example("ur5", effort_limit={"elbow_typo": 10.0})


def test_missing_profile_lists_profiles() -> None:
    with pytest.raises(js.RobotLoadError, match="profile not found: nope.*planar3"):
        js.Robot.from_profile("nope")


@pytest.mark.parametrize("what", ["q", "v", "tau_nominal"])
@pytest.mark.parametrize("bad", ["nan", "inf", "shape", "type"])
def test_bad_state_inputs(shield: js.Shield, planar3: js.Robot, what: str, bad: str) -> None:
    args = {"q": planar3.neutral(), "v": np.zeros(planar3.nv), "tau_nominal": np.zeros(planar3.nv)}
    x = args[what].copy()
    if bad == "nan":
        x[1] = np.nan
        pattern = rf"{what} has non-finite entries at indices \[1\]"
    elif bad == "inf":
        x[2] = np.inf
        pattern = rf"{what} has non-finite entries at indices \[2\]"
    elif bad == "shape":
        x = np.zeros(planar3.nv + 1)
        pattern = rf"{what} must have shape \(3,\); got \(4,\)"
    else:
        x = "abc"  # type: ignore[assignment]
        pattern = rf"{what} must be a real numeric array"
    args[what] = x
    for method in (shield.torque, shield.acceleration, shield.torque_dense):
        with pytest.raises(js.InvalidInputError, match=pattern):
            method(args["q"], args["v"], args["tau_nominal"])


def test_bad_state_in_metric_and_energy(shield: js.Shield, planar3: js.Robot) -> None:
    with pytest.raises(js.InvalidInputError, match="q must have shape"):
        shield.metric(np.zeros(2))
    with pytest.raises(js.InvalidInputError, match="v has non-finite"):
        shield.energy(planar3.neutral(), np.array([0.0, np.nan, 0.0]))


@pytest.mark.parametrize("dt", [0.0, -1e-3, np.nan, np.inf])
def test_nonpositive_control_dt(planar3: js.Robot, dt: float) -> None:
    with pytest.raises(js.ConfigurationError, match="control_dt must be a positive number"):
        js.Shield(planar3, control_dt=dt)
    with pytest.raises(js.ConfigurationError, match="control_dt must be a positive number"):
        js.simulate(planar3, js.ZeroTorque(planar3), planar3.neutral(), duration=0.01, control_dt=dt)


def test_bad_simulate_options(planar3: js.Robot) -> None:
    ctrl = js.ZeroTorque(planar3)
    q0 = planar3.neutral()
    with pytest.raises(js.ConfigurationError, match="duration must be a positive"):
        js.simulate(planar3, ctrl, q0, duration=0.0)
    with pytest.raises(js.ConfigurationError, match="integrator must be 'euler' or 'rk4'"):
        js.simulate(planar3, ctrl, q0, duration=0.01, integrator="rk5")  # type: ignore[arg-type]
    with pytest.raises(js.ConfigurationError, match="delay must be a whole number"):
        js.simulate(planar3, ctrl, q0, duration=0.01, delay=-1)
    with pytest.raises(js.InvalidInputError, match=r"q0 must have shape \(3,\)"):
        js.simulate(planar3, ctrl, np.zeros(4), duration=0.01)
    with pytest.raises(js.InvalidInputError, match="q0 and v0 must be finite"):
        js.simulate(planar3, ctrl, q0, np.array([np.nan, 0.0, 0.0]), duration=0.01)
    with pytest.raises(js.InvalidInputError, match=r"controller returned shape \(2,\)"):
        js.simulate(planar3, lambda t, q, v: np.zeros(2), q0, duration=0.01)
    with pytest.raises(js.InvalidInputError, match="controller returned non-finite torque"):
        js.simulate(planar3, lambda t, q, v: np.full(3, np.nan), q0, duration=0.01)


@pytest.mark.parametrize(
    ("options", "pattern"),
    [
        ({"gain": 0.0}, "gain must be positive"),
        ({"gain": -1.0}, "gain must be positive"),
        ({"band_factor": 0.5}, "band_factor must be >= 1"),
        ({"outside": "x"}, "outside must be 'recover' or 'raise'; got 'x'"),
        ({"barrier": "atanh"}, "barrier must be a jointshield Barrier"),
        ({"band": -0.1}, r"band must be in \(0, half the joint range\]"),
        ({"band": [0.1, 0.1]}, r"band must be a scalar or shape \(3,\)"),
        ({"damping": -1.0}, "damping must be >= 0"),
        ({"samples": 0}, "samples must be >= 1"),
    ],
)
def test_bad_shield_options(planar3: js.Robot, options: dict[str, object], pattern: str) -> None:
    with pytest.raises(js.ConfigurationError, match=pattern):
        js.Shield(planar3, **options)  # type: ignore[arg-type]


def test_shield_needs_a_robot() -> None:
    with pytest.raises(js.ConfigurationError, match="robot must be a jointshield.Robot"):
        js.Shield("panda")  # type: ignore[arg-type]


def test_wrap_needs_a_callable(shield: js.Shield) -> None:
    with pytest.raises(js.ConfigurationError, match="controller must be callable"):
        shield.wrap(3.0)  # type: ignore[arg-type]


def test_bad_controller_gains(planar3: js.Robot) -> None:
    with pytest.raises(js.ConfigurationError, match="kp must be >= 0"):
        js.JointPD(planar3, planar3.neutral(), kp=-1.0)
    with pytest.raises(js.ConfigurationError, match=r"q_target must have shape \(3,\)"):
        js.JointPD(planar3, np.zeros(5))


def test_missing_trajectory_file(tmp_path: Path) -> None:
    with pytest.raises(js.InvalidInputError, match="trajectory file not found"):
        js.Trajectory.load(tmp_path / "none.npz")
    other = tmp_path / "other.npz"
    np.savez(other, x=np.zeros(3))
    with pytest.raises(js.InvalidInputError, match="not a jointshield trajectory: missing"):
        js.Trajectory.load(other)


def test_every_error_derives_from_the_base() -> None:
    for cls in (
        js.RobotLoadError,
        js.UnknownRobotError,
        js.UnknownJointError,
        js.LimitsError,
        js.InvalidInputError,
        js.ConfigurationError,
        js.OutsideLimitsError,
        js.ActuationError,
    ):
        assert issubclass(cls, js.JointShieldError)
