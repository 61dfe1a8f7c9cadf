"""The tests' robots: small URDFs written on the fly for the error and hardening tests, and the
example arms that load.
"""

from __future__ import annotations

from pathlib import Path

import jointshield as js

ONE_JOINT = """<?xml version="1.0"?>
<robot name="one_joint">
  <link name="base"/>
  <link name="arm">
    <inertial>
      <origin xyz="0.5 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>
    </inertial>
  </link>
  <joint name="shoulder" type="{kind}">
    <parent link="base"/>
    <child link="arm"/>
    <axis xyz="0 1 0"/>
    {limit}
  </joint>
</robot>
"""


def write_urdf(tmp_path: Path, kind: str = "revolute", lower: float = -1.0, upper: float = 1.0) -> Path:
    """A one-joint arm with the given joint type and limits, written into ``tmp_path``."""
    limit = f'<limit lower="{lower}" upper="{upper}" effort="10" velocity="2"/>'
    path = tmp_path / "one_joint.urdf"
    path.write_text(ONE_JOINT.format(kind=kind, limit=limit))
    return path


def loadable_arms() -> list[str]:
    """The example robots that load and have a limited joint, in :data:`jointshield.EXAMPLE_ROBOTS` order."""
    names = []
    for name in js.EXAMPLE_ROBOTS:
        try:
            robot = js.Robot.load(name)
        except js.JointShieldError:
            continue  # so100: Pinocchio cannot lock its gripper (test_so100_lock_failure_is_a_load_error)
        if robot.limited.any():  # double_pendulum has no limited joint
            names.append(name)
    return names
