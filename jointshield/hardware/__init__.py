"""Real control loops: a torque interface, the loop that puts the shield between a controller
and it, and adapters for the simulator, pylibfranka and ur_rtde.

``run_loop(interface, shield, controller, duration)`` reads ``(q, v, applied)``, asks the
controller for its nominal torque, passes both to the shield and writes the result, once per
period. :class:`SimulatedInterface` runs it on jointshield's simulator; :class:`FrankaInterface`
and :class:`URInterface` on a real arm (``pip install 'jointshield[hardware]'``; their
libraries are imported when they start). The hardware adapters have been exercised against
the simulator and their libraries' installed APIs only, never on a robot.
"""

from __future__ import annotations

from .franka import FRANKA_PERIOD, FrankaInterface
from .interface import Reading, TorqueInterface
from .loop import LoopResult, run_loop
from .simulated import SimulatedInterface
from .ur import URInterface

__all__ = [
    "FRANKA_PERIOD",
    "FrankaInterface",
    "LoopResult",
    "Reading",
    "SimulatedInterface",
    "TorqueInterface",
    "URInterface",
    "run_loop",
]
