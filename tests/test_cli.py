"""The command line, run in-process through ``main([...])``."""

from __future__ import annotations

import runpy
import sys
from pathlib import Path

import numpy as np
import pytest

import jointshield as js
from jointshield.cli import main


def test_info_prints_limits_and_bands(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["info", "planar3"]) == 0
    out = capsys.readouterr().out
    robot = js.Robot.load("planar3")
    shield = js.Shield(robot)
    assert "planar3: nq=3, nv=3, limited DoFs=3" in out
    for i, name in enumerate(robot.dof_names):
        line = next(row for row in out.splitlines() if row.startswith(f"| {name} "))
        cells = [c.strip() for c in line.strip("|").split("|")]
        assert float(cells[1]) == pytest.approx(robot.lower[i], abs=1e-4)
        assert float(cells[2]) == pytest.approx(robot.upper[i], abs=1e-4)
        assert float(cells[3]) == pytest.approx(robot.effort_limit[i])
        assert float(cells[5]) == pytest.approx(shield.parameters.band[i], abs=1e-4)
        assert float(cells[7]) == pytest.approx(shield.parameters.braking_distance[i], abs=1e-4)


def test_info_on_a_urdf_with_continuous_joints(capsys: pytest.CaptureFixture[str]) -> None:
    path = js.example_robot_data_dir() / "kinova_description/robots/kinova.urdf"
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "nq=9, nv=6, limited DoFs=3" in out


def test_simulate_writes_a_trajectory(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    output = tmp_path / "run.npz"
    argv = ["simulate", "--robot", "planar3", "--controller", "bangbang", "--duration", "0.3", "--output", str(output)]
    assert main(argv) == 0
    out = capsys.readouterr().out
    traj = js.Trajectory.load(output)
    assert len(traj) == 301 and traj.meta["label"] == "bangbang shielded"
    robot = js.Robot.load("planar3")
    np.testing.assert_array_equal(traj.tau_nominal[0], robot.effort_limit)
    for i, name in enumerate(robot.dof_names):
        line = next(row for row in out.splitlines() if row.startswith(f"| {name} "))
        assert float(line.strip("|").split("|")[1]) == pytest.approx(traj.min_margin[i], abs=1e-4)


def test_simulate_without_shield_matches_the_api(tmp_path: Path) -> None:
    output = tmp_path / "bare.npz"
    argv = ["simulate", "--robot", "planar3", "--controller", "pd", "--target", "mid", "--no-shield"]
    assert main([*argv, "--duration", "0.1", "--output", str(output)]) == 0
    robot = js.Robot.load("planar3")
    expected = js.simulate(robot, js.JointPD(robot, robot.neutral(), kp=200.0, kd=20.0), robot.neutral(), duration=0.1)
    np.testing.assert_allclose(js.Trajectory.load(output).q, expected.q, rtol=0, atol=1e-12)


def test_demo_writes_both_runs_and_prints_the_table(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["demo", "--robot", "planar3", "--duration", "0.5", "--output-dir", str(tmp_path), "--no-html", "--no-plot"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    shielded = js.Trajectory.load(tmp_path / "shielded.npz")
    unshielded = js.Trajectory.load(tmp_path / "unshielded.npz")
    assert not shielded.violated and unshielded.violated
    assert "shielded: limits held; unshielded: VIOLATED" in out
    robot = js.Robot.load("planar3")
    for i, name in enumerate(robot.dof_names):
        line = next(row for row in out.splitlines() if row.startswith(f"| {name} "))
        cells = [float(c) for c in line.strip("|").split("|")[1:]]
        assert cells[0] == pytest.approx(shielded.min_margin[i], abs=1e-4)
        assert cells[2] == pytest.approx(unshielded.min_margin[i], abs=1e-4)
        assert cells[1] <= 1.0 + 1e-9


def test_errors_print_and_return_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["info", "no_such_robot"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: unknown robot 'no_such_robot'") and "panda" in err
    assert main(["simulate", "--robot", str(tmp_path / "x.urdf"), "--output", str(tmp_path / "o.npz")]) == 2
    assert "URDF file not found" in capsys.readouterr().err
    assert main(["simulate", "--robot", "planar3", "--control-dt", "0", "--output", str(tmp_path / "o.npz")]) == 2
    assert "control_dt must be a positive number" in capsys.readouterr().err
    assert not (tmp_path / "o.npz").exists()


def test_usage_errors_return_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([]) == 2
    assert main(["simulate", "--robot", "planar3", "--controller", "magic", "--output", "x.npz"]) == 2
    assert "invalid choice: 'magic'" in capsys.readouterr().err


def test_view_delegates_to_the_viewer(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("jointshield.viz")
    run = tmp_path / "run.npz"
    assert main(["simulate", "--robot", "planar3", "--duration", "0.1", "--output", str(run)]) == 0
    figure = tmp_path / "view.png"
    assert main(["view", str(run), "--robot", "planar3", "--plot", str(figure)]) == 0
    assert figure.is_file() and figure.stat().st_size > 1000
    assert main(["view", str(tmp_path / "missing.npz"), "--robot", "planar3", "--plot", str(figure)]) == 2


def test_python_m_jointshield_runs_the_command_line(monkeypatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr(sys, "argv", ["jointshield", "info", "planar3"])
    with pytest.raises(SystemExit) as info:
        runpy.run_module("jointshield", run_name="__main__")
    assert info.value.code == 0
    assert "planar3: nq=3, nv=3, limited DoFs=3" in capsys.readouterr().out
