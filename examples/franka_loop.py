"""A shielded joint PD on a Franka arm through pylibfranka, or the same loop on the simulator."""

from __future__ import annotations

import argparse
from collections.abc import Sequence

import numpy as np
import pinocchio as pin

import jointshield as js
from jointshield import hardware

#: Joint PD gains [N·m/rad], [N·m·s/rad]: full effort on joint 7 past 1.2 rad of error.
KP = np.array([60.0, 60.0, 60.0, 60.0, 10.0, 10.0, 10.0])
KD = np.array([10.0, 10.0, 10.0, 10.0, 2.0, 2.0, 1.0])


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
    parser.add_argument("--ip", help="the robot's FCI address; without it the loop runs on the simulator")
    parser.add_argument("--duration", type=float, default=3.0, help="length of the run [s] (default 3)")
    parser.add_argument("--simulate", action="store_true", help="run on the simulator (the default without --ip)")
    parser.add_argument("--joint", default="panda_joint7", help="the joint pushed past its upper limit")
    parser.add_argument("--past", type=float, default=0.2, help="how far past the limit its target is [rad]")
    args = parser.parse_args(argv)

    robot = js.Robot.load("panda")
    # Franka adds gravity and rejects commands faster than 1000 N·m/s: tell the shield both.
    shield = js.Shield(robot, torque_rate=robot.torque_rate, gravity="robot", control_dt=hardware.FRANKA_PERIOD)
    controller = HoldAndPush(robot, args.joint, args.past)
    if args.simulate or args.ip is None:
        # pylibfranka's torque control: gravity added, no filter, no clamp, the rate checked.
        actuator = js.Actuator(torque_rate=js.FRANKA_TORQUE_RATE, limit_rate=False, cutoff=None, adds_gravity=True)
        interface: hardware.TorqueInterface = hardware.SimulatedInterface(
            robot, robot.neutral(), actuator=actuator, control_dt=hardware.FRANKA_PERIOD
        )
    else:
        interface = hardware.FrankaInterface(args.ip)
    result = hardware.run_loop(interface, shield, controller, args.duration)

    step = float(robot.torque_rate.max()) * hardware.FRANKA_PERIOD
    print(f"{type(interface).__name__}: {result.periods} periods, {result.shielded_periods} shielded")
    print(f"largest change of the command: {result.largest_change:.4f} N·m (the rate allows {step:g} N·m)")
    print(f"smallest margin to a limit over the readings: {result.min_margin.min():+.4f} rad")
    if isinstance(interface, hardware.SimulatedInterface):
        print(f"commands a Franka would have rejected as too fast: {interface.excess_steps}")
        return int(interface.violated or interface.excess_steps > 0)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
