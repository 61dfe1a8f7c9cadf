"""The real control loop: run_loop on the simulator behind the interface a Franka or a UR has,
its errors, the examples, and the hardware adapters against their installed libraries (no
connection is ever made).
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from functools import cache
from pathlib import Path

import numpy as np
import pytest

import jointshield as js
from jointshield import hardware
from jointshield.hardware import Reading, SimulatedInterface, run_loop

ROOT = Path(__file__).resolve().parent.parent
#: Only loopback appears in these tests, and no adapter is ever started.
LOOPBACK = "127.0.0.1"
HAS_PYLIBFRANKA = importlib.util.find_spec("pylibfranka") is not None
HAS_UR_RTDE = (
    importlib.util.find_spec("rtde_control") is not None and importlib.util.find_spec("rtde_receive") is not None
)


@cache
def panda() -> js.Robot:
    return js.Robot.load("panda")


def franka_like(report_applied: bool = True) -> SimulatedInterface:
    """Panda behind a 1000 N·m/s clamp that adds gravity, holding zero (the arm held) at the start."""
    r = panda()
    actuator = js.Actuator(torque_rate=1000.0, adds_gravity=True)
    return SimulatedInterface(r, r.neutral(), actuator=actuator, report_applied=report_applied)


def past_upper_pd() -> js.JointPD:
    """A joint PD (kp 100, kd 20) to 0.3 rad past every upper limit, without gravity (the robot adds it)."""
    r = panda()
    return js.JointPD(r, r.past_limit_target(0.3, "upper"), kp=100.0, kd=20.0, gravity=False)


def robot_shield() -> js.Shield:
    r = panda()
    return js.Shield(r, torque_rate=r.torque_rate, gravity="robot", control_dt=1e-3)


class Recorder(SimulatedInterface):
    """The simulated Franka, recording whether the loop stopped it."""

    stopped = False

    def stop(self) -> None:
        self.stopped = True


class FaultyEncoder(Recorder):
    """Reads joint 3 as NaN from period ``at`` on."""

    at = 5

    def read(self) -> Reading:
        q, v, applied = super().read()
        if self.writes >= self.at:
            q[2] = np.nan
        return Reading(q, v, applied)


class ShortReading(Recorder):
    """Reports six joint velocities for a seven-joint arm."""

    def read(self) -> Reading:
        q, v, applied = super().read()
        return Reading(q, v[:6], applied)


# ---------------------------------------------------------------------------------------------- the loop
def test_the_loop_holds_the_limits_behind_the_rate_clamp_where_the_bare_loop_crosses() -> None:
    r, lim = panda(), panda().limited
    shielded = franka_like()
    result = run_loop(shielded, robot_shield(), past_upper_pd(), 1.5)
    assert result.periods == shielded.writes == 1500
    assert shielded.largest_step <= 1.0 + 1e-9, "a command changed by more than 1 N·m in one period"
    assert result.largest_change <= 1.0 + 1e-9
    assert shielded.excess_steps == 0
    assert float(shielded.min_margin[lim].min()) >= 0.0, "the shielded loop crossed a limit"
    assert float(np.max(shielded.peak_speed[lim] / r.velocity_limit[lim])) <= 1.05

    bare = franka_like()
    run_loop(bare, None, past_upper_pd(), 1.5)
    assert bare.violated, "the same loop without the shield never crossed"
    assert bare.largest_step > 1.0


def test_the_simulated_interface_steps_the_simulator() -> None:
    r = panda()
    actuator = js.Actuator(torque_rate=1000.0, adds_gravity=True)
    pd = past_upper_pd()
    stepped = SimulatedInterface(r, r.neutral(), actuator=actuator)
    run_loop(stepped, None, pd, 0.2)
    run = js.simulate(r, pd, r.neutral(), duration=0.2, actuator=actuator)
    np.testing.assert_allclose(stepped.read().q, run.q[-1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(stepped.read().v, run.v[-1], rtol=0, atol=1e-10)
    assert stepped.excess_steps == run.meta["rate_excess_steps"] > 0


# ---------------------------------------------------------------------------------------------- errors
def test_a_nan_reading_stops_the_loop_before_anything_is_written() -> None:
    sim = FaultyEncoder(panda(), panda().neutral(), actuator=js.Actuator(torque_rate=1000.0, adds_gravity=True))
    with pytest.raises(
        js.InvalidInputError, match=r"FaultyEncoder.read\(\) at period 5: q has non-finite entries at indices \[2\]"
    ):
        run_loop(sim, robot_shield(), past_upper_pd(), 0.05)
    assert sim.writes == 5
    assert sim.stopped


def test_a_reading_of_the_wrong_shape_is_refused() -> None:
    sim = ShortReading(panda(), panda().neutral(), actuator=js.Actuator(torque_rate=1000.0, adds_gravity=True))
    with pytest.raises(js.InvalidInputError, match=r"v must have shape \(7,\); got \(6,\)"):
        run_loop(sim, robot_shield(), past_upper_pd(), 0.05)
    assert sim.writes == 0
    assert sim.stopped


def test_a_rate_limited_shield_needs_the_first_applied_torque() -> None:
    blind = franka_like(report_applied=False)
    with pytest.raises(js.InvalidInputError, match="reports no applied torque"):
        run_loop(blind, robot_shield(), past_upper_pd(), 0.05)
    assert blind.writes == 0
    told = franka_like(report_applied=False)
    result = run_loop(told, robot_shield(), past_upper_pd(), 0.05, applied=np.zeros(7))
    assert told.writes == result.periods == 50
    assert told.largest_step <= 1.0 + 1e-9


def test_a_nan_from_the_controller_is_never_written() -> None:
    sim = franka_like()

    def broken(t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        return np.full(7, np.nan) if t >= 0.003 else np.zeros(7)

    with pytest.raises(js.InvalidInputError, match="controller output at t=0.003"):
        run_loop(sim, robot_shield(), broken, 0.05)
    assert sim.writes == 3
    with pytest.raises(js.InvalidInputError, match="finite|non-finite"):
        franka_like().write(np.full(7, np.nan))


def test_the_loop_checks_its_setup() -> None:
    r = panda()
    with pytest.raises(js.ConfigurationError, match="control_dt=0.002"):
        run_loop(
            franka_like(),
            js.Shield(r, torque_rate=r.torque_rate, gravity="robot", control_dt=2e-3),
            past_upper_pd(),
            0.1,
        )
    with pytest.raises(js.ConfigurationError, match="latency"):
        run_loop(franka_like(), js.Shield(r, latency=1), past_upper_pd(), 0.1)
    with pytest.raises(js.ConfigurationError, match="TorqueInterface"):
        run_loop(object(), robot_shield(), past_upper_pd(), 0.1)  # type: ignore[arg-type]
    with pytest.raises(js.ConfigurationError, match="duration"):
        run_loop(franka_like(), robot_shield(), past_upper_pd(), 0.0)


# ---------------------------------------------------------------------------------------------- examples
@pytest.mark.parametrize(("script", "periods"), [("franka_loop.py", 300), ("ur_loop.py", 150)])
def test_the_loop_examples_run_on_the_simulator(script: str, periods: int) -> None:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.run(
        [sys.executable, str(ROOT / "examples" / script), "--simulate", "--duration", "0.3"],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
        check=False,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert f"SimulatedInterface: {periods} periods" in proc.stdout


# ---------------------------------------------------------------------------------------------- adapters
def test_the_adapters_connect_only_when_started() -> None:
    franka, ur = hardware.FrankaInterface(LOOPBACK), hardware.URInterface(LOOPBACK)
    assert franka.period == 1e-3 and ur.period == 0.002
    for interface in (franka, ur):
        with pytest.raises(js.InterfaceError, match="start"):
            interface.read()
        interface.stop()  # not started: nothing to do, and it never raises
    with pytest.raises(js.ConfigurationError, match="ip"):
        hardware.FrankaInterface("")
    with pytest.raises(js.ConfigurationError, match="viscous_scale"):
        hardware.URInterface(LOOPBACK, viscous_scale=[2.0] * 6)


@pytest.mark.skipif(not HAS_PYLIBFRANKA, reason="pylibfranka is not installed (pip install 'jointshield[hardware]')")
def test_the_franka_adapter_builds_pylibfranka_commands() -> None:
    import pylibfranka

    interface = hardware.FrankaInterface(LOOPBACK, realtime=False)
    assert interface.library() is pylibfranka
    tau = np.linspace(-1.0, 1.0, 7)
    command = interface.command(tau)
    assert isinstance(command, pylibfranka.Torques)
    np.testing.assert_array_equal(command.tau_J, tau)
    assert command.motion_finished is False
    with pytest.raises(js.InvalidInputError, match="non-finite"):
        interface.command([0.0] * 6 + [np.nan])  # pylibfranka.Torques itself takes NaN
    with pytest.raises(js.InvalidInputError, match=r"shape \(7,\)"):
        interface.command(np.zeros(6))
    # What the adapter calls exists in the installed bindings.
    assert hasattr(pylibfranka.Robot, "start_torque_control") and hasattr(pylibfranka.Robot, "stop")
    assert hasattr(pylibfranka.ActiveControlBase, "readOnce") and hasattr(pylibfranka.ActiveControlBase, "writeOnce")
    assert {"q", "dq", "tau_J_d"} <= set(dir(pylibfranka.RobotState))
    assert {"kEnforce", "kIgnore"} <= set(pylibfranka.RealtimeConfig.__members__)


@pytest.mark.skipif(not HAS_UR_RTDE, reason="ur_rtde is not installed (pip install 'jointshield[hardware]')")
def test_the_ur_adapter_speaks_the_installed_ur_rtde() -> None:
    control, receive = hardware.URInterface.library()
    for name in ("directTorque", "initPeriod", "waitPeriod", "stopScript", "disconnect"):
        assert hasattr(control.RTDEControlInterface, name), f"ur_rtde has no RTDEControlInterface.{name}"
    for name in ("getActualQ", "getActualQd", "disconnect"):
        assert hasattr(receive.RTDEReceiveInterface, name), f"ur_rtde has no RTDEReceiveInterface.{name}"
    doc = control.RTDEControlInterface.directTorque.__doc__ or ""
    assert "viscous_scale" in doc and "coulomb_scale" in doc
    interface = hardware.URInterface(LOOPBACK, viscous_scale=[0.5] * 6)
    assert interface.command(np.arange(6.0)) == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
    with pytest.raises(js.InvalidInputError, match="non-finite"):
        interface.command([np.inf] + [0.0] * 5)


@pytest.mark.skipif(HAS_PYLIBFRANKA and HAS_UR_RTDE, reason="pylibfranka and ur_rtde are both installed")
def test_a_missing_library_says_how_to_install_it() -> None:
    if not HAS_PYLIBFRANKA:
        with pytest.raises(js.ConfigurationError, match=r"pip install 'jointshield\[hardware\]'"):
            hardware.FrankaInterface(LOOPBACK).command(np.zeros(7))
    if not HAS_UR_RTDE:
        with pytest.raises(js.ConfigurationError, match=r"pip install 'jointshield\[hardware\]'"):
            hardware.URInterface.library()
