"""Robots load from example-robot-data, URDFs and profiles with the limits their URDFs declare."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import jointshield as js
from jointshield.robot import profiles_dir


def urdf_limits(path: Path) -> dict[str, dict[str, float]]:
    """Joint limits read straight from the URDF XML."""
    out = {}
    for joint in ET.parse(path).getroot().iter("joint"):
        limit = joint.find("limit")
        if joint.get("type") in ("revolute", "prismatic") and limit is not None:
            out[str(joint.get("name"))] = {
                k: float(limit.get(k, "nan")) for k in ("lower", "upper", "effort", "velocity")
            }
    return out


def test_panda_has_seven_dofs_with_fingers_locked() -> None:
    r = js.Robot.from_example("panda")
    assert (r.nq, r.nv) == (7, 7)
    assert r.dof_names == [f"panda_joint{i}" for i in range(1, 8)]
    assert set(r.locked_joints) == {"panda_finger_joint1", "panda_finger_joint2"}
    assert r.limited.all()


def test_panda_limits_match_the_urdf() -> None:
    r = js.Robot.from_example("panda")
    assert r.urdf_path is not None
    xml = urdf_limits(r.urdf_path)
    for i, name in enumerate(r.dof_names):
        assert r.lower[i] == pytest.approx(xml[name]["lower"], abs=1e-12)
        assert r.upper[i] == pytest.approx(xml[name]["upper"], abs=1e-12)
        assert r.effort_limit[i] == pytest.approx(xml[name]["effort"], abs=1e-12)
        assert r.velocity_limit[i] == pytest.approx(xml[name]["velocity"], abs=1e-12)


@pytest.mark.parametrize(("name", "nv"), [("ur5", 6), ("ur10", 6), ("xarm7", 7), ("talos_arm", 6)])
def test_example_arms_load_with_their_urdf_limits(name: str, nv: int) -> None:
    r = js.Robot.from_example(name)
    assert r.nv == nv and r.nq == nv
    assert r.limited.all()
    assert np.all(r.lower < r.upper)
    assert np.all(r.effort_limit > 0.0)
    assert r.urdf_path is not None
    xml = urdf_limits(r.urdf_path)
    for i, joint in enumerate(r.dof_names):
        assert r.upper[i] == pytest.approx(xml[joint]["upper"], abs=1e-12)


def test_kinova_continuous_joints_are_not_limited() -> None:
    r = js.Robot.from_example("kinova")
    assert (r.nq, r.nv) == (9, 6)
    continuous = [r.model.joints[r.model.getJointId(n)].nq == 2 for n in r.dof_names]
    assert continuous == [True, False, False, True, False, True]
    np.testing.assert_array_equal(r.limited, ~np.array(continuous))
    assert np.all(np.isinf(r.lower[~r.limited])) and np.all(np.isinf(r.upper[~r.limited]))
    assert np.all(r.q_index[~r.limited] == -1)
    # A shield works on it and leaves the continuous joints alone.
    shield = js.Shield(r)
    assert np.all(shield.parameters.band[~r.limited] == 0.0)


def test_planar3_profile() -> None:
    r = js.Robot.from_profile("planar3")
    assert r.name == "planar3" and r.nv == 3
    np.testing.assert_array_equal(r.effort_limit, [40.0, 20.0, 8.0])
    np.testing.assert_array_equal(r.velocity_limit, [3.0, 4.0, 5.0])
    assert r.urdf_path is not None and r.urdf_path.name == "planar3.urdf"
    xml = urdf_limits(r.urdf_path)
    for i, name in enumerate(r.dof_names):
        assert (r.lower[i], r.upper[i]) == (xml[name]["lower"], xml[name]["upper"])


def test_example_profile_and_load() -> None:
    r = js.Robot.load("panda")
    assert r.name == "panda" and r.nv == 7
    assert js.Robot.load("ur5").nv == 6
    assert js.Robot.load(profiles_dir() / "planar3.toml").nv == 3


def test_load_from_urdf_path() -> None:
    path = js.example_robot_data_dir() / "ur_description/urdf/ur5_robot.urdf"
    r = js.Robot.load(str(path))
    assert r.nv == 6 and r.urdf_path == path.resolve()


def test_profile_with_limit_tables(tmp_path: Path) -> None:
    profile = tmp_path / "arm.toml"
    urdf = profiles_dir() / "planar3.urdf"
    first = js.Robot.from_profile("planar3").dof_names[0]
    profile.write_text(
        f'name = "arm"\nurdf = "{urdf}"\n[effort_limit]\n{first} = 12.5\n[velocity_limit]\n{first} = 1.5\n'
    )
    r = js.Robot.from_profile(profile)
    assert r.effort_limit[0] == 12.5 and r.velocity_limit[0] == 1.5
    assert r.effort_limit[1] == 20.0


def test_overrides_and_locking_by_value() -> None:
    r = js.Robot.from_example("ur5", effort_limit=10.0, velocity_limit={"shoulder_pan_joint": 0.5})
    np.testing.assert_array_equal(r.effort_limit, np.full(6, 10.0))
    assert r.velocity_limit[r.dof_index("shoulder_pan_joint")] == 0.5
    locked = js.Robot.from_example("ur5", locked_joints={"wrist_3_joint": 0.25})
    assert locked.nv == 5 and "wrist_3_joint" not in locked.dof_names


def test_limits_are_read_only() -> None:
    r = js.Robot.from_example("ur5")
    with pytest.raises(ValueError):
        r.lower[0] = 0.0


def test_random_configuration_and_neutral() -> None:
    r = js.Robot.from_example("panda")
    rng = np.random.default_rng(0)
    q0 = r.neutral()
    np.testing.assert_allclose(q0, 0.5 * (r.lower + r.upper))
    for _ in range(20):
        q = r.random_configuration(rng, margin=0.1)
        span = r.upper - r.lower
        assert np.all(q >= r.lower + 0.1 * span - 1e-12) and np.all(q <= r.upper - 0.1 * span + 1e-12)


def test_model_is_a_real_pinocchio_model() -> None:
    r = js.Robot.from_example("panda")
    data = r.model.createData()
    tau = pin.rnea(r.model, data, r.neutral(), np.zeros(7), np.zeros(7))
    np.testing.assert_allclose(tau, pin.computeGeneralizedGravity(r.model, data, r.neutral()))
