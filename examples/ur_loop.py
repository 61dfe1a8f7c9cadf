"""A shielded joint PD on a UR e-series arm through ur_rtde's direct torque, or the same loop on the simulator."""

from __future__ import annotations

import argparse
from collections.abc import Sequence

import numpy as np
import pinocchio as pin

import jointshield as js
from jointshield import hardware

#: Joint PD gains [N·m/rad], [N·m·s/rad].
KP = np.array([200.0, 200.0, 150.0, 20.0, 20.0, 10.0])
KD = np.array([30.0, 30.0, 20.0, 3.0, 3.0, 2.0])
#: UR's direct-torque control period [s] (500 Hz).
PERIOD = 0.002


class HoldAndPush:
    """Hold the configuration of the first call, with one joint's target ``past`` [rad] beyond
    its upper limit; torques without gravity (the robot adds it)."""

    def __init__(self, robot: js.Robot, joint: str, past: float) -> None:
        self.robot, self.past = robot, past
        self.index = robot.dof_names.index(joint)
        self.target: np.ndarray | None = None

    def __call__(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        if self.target is None:
            self.target = q.copy()
            self.target[self.index] = self.robot.upper[self.index] + self.past
        return KP * pin.difference(self.robot.model, q, self.target) - KD * v


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--ip", help="the robot's address; without it the loop runs on the simulator")
    parser.add_argument("--duration", type=float, default=3.0, help="length of the run [s] (default 3)")
    parser.add_argument("--simulate", action="store_true", help="run on the simulator (the default without --ip)")
    parser.add_argument("--robot", default="ur5", help="example robot name or URDF of the arm (default ur5)")
    parser.add_argument("--joint", default="wrist_3_joint", help="the joint pushed past its upper limit")
    parser.add_argument("--past", type=float, default=0.2, help="how far past the limit its target is [rad]")
    args = parser.parse_args(argv)

    robot = js.Robot.load(args.robot)
    # UR's direct torque adds gravity; its manual names no rate limit, so the shield is told a ramp
    # of 5 x effort per second to keep the command smooth.
    rate = 5.0 * robot.effort_limit
    shield = js.Shield(robot, torque_rate=rate, gravity="robot", control_dt=PERIOD)
    controller = HoldAndPush(robot, args.joint, args.past)
    if args.simulate or args.ip is None:
        actuator = js.Actuator(adds_gravity=True)
        interface: hardware.TorqueInterface = hardware.SimulatedInterface(
            robot, robot.neutral(), actuator=actuator, control_dt=PERIOD
        )
    else:
        interface = hardware.URInterface(args.ip, frequency=1.0 / PERIOD)
    # The UR reports no direct-torque command: the adapter reports the last one it sent, zero at first.
    result = hardware.run_loop(interface, shield, controller, args.duration, applied=np.zeros(robot.nv))

    print(f"{type(interface).__name__}: {result.periods} periods, {result.shielded_periods} shielded")
    allowed = f"{rate.min() * PERIOD:g}-{rate.max() * PERIOD:g} N·m"
    print(f"largest change of the command: {result.largest_change:.4f} N·m (the ramp allows {allowed} per joint)")
    print(f"smallest margin to a limit over the readings: {result.min_margin.min():+.4f} rad")
    if isinstance(interface, hardware.SimulatedInterface):
        return int(interface.violated)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
