"""The command line, run in-process through ``main([...])``."""

from __future__ import annotations

import importlib
import os
import runpy
import subprocess
import sys
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

import jointshield as js
from jointshield import cli
from jointshield.cli import main
from jointshield.robot import profiles_dir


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


# ---------------------------------------------------------------------------------------------- parsers
SUBCOMMAND_FLAGS = {
    "demo": ["--output-dir", "--no-html", "--kp"],
    "simulate": ["--controller", "--target", "--output"],
    "info": ["--control-dt", "robot"],
    "view": ["--html", "--plot", "--fps", "--no-shield", "runs"],
    "bench": ["--quick", "--scenarios", "--task-timeout", "--no-progress"],
}


@pytest.mark.parametrize("command", sorted(SUBCOMMAND_FLAGS))
def test_every_subcommand_has_its_own_help(command: str, capsys: pytest.CaptureFixture[str]) -> None:
    for flag in ("--help", "-h"):
        assert main([command, flag]) == 0
        out = capsys.readouterr().out
        assert out.startswith(f"usage: jointshield {command} [-h]")
        for name in SUBCOMMAND_FLAGS[command]:
            assert name in out, f"'jointshield {command} {flag}' does not mention {name}:\n{out}"
        assert "arguments for the" not in out  # not the placeholder of a forwarding subparser


def test_view_and_bench_help_is_the_tools_own(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["view", "--help"]) == 0
    assert capsys.readouterr().out == cli.view_parser().format_help()
    assert main(["bench", "-h"]) == 0
    assert capsys.readouterr().out == cli.bench_parser("jointshield bench").format_help()
    # options before --help are handed on too, as before
    assert main(["bench", "--quick", "--help"]) == 0
    assert "--task-timeout" in capsys.readouterr().out


def test_forwarded_usage_errors_return_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["view"]) == 2
    assert "the following arguments are required: runs" in capsys.readouterr().err
    assert main(["view", str(tmp_path / "run.npz")]) == 2  # neither --html nor --plot
    assert "nothing to do" in capsys.readouterr().err
    assert main(["bench", "--jobs", "x"]) == 2
    assert "jointshield bench: error: argument --jobs: invalid int value: 'x'" in capsys.readouterr().err


TOOLS = [
    ("jointshield.bench.runner", cli.bench_parser, "python -m jointshield.bench", "--task-timeout"),
    ("jointshield.bench.soak", cli.soak_parser, "python -m jointshield.bench.soak", "--rollouts"),
    ("jointshield.bench.holdable", cli.holdable_parser, "python -m jointshield.bench.holdable", "--seed"),
    ("jointshield.bench.recovery", cli.recovery_parser, "python -m jointshield.bench.recovery", "--past"),
    ("jointshield.bench.faults", cli.faults_parser, "python -m jointshield.bench.faults", "--wide"),
    ("jointshield.bench.step_cost", cli.step_cost_parser, "python -m jointshield.bench.step_cost", "--repeat"),
    ("jointshield.bench.tsid_env", cli.tsid_env_parser, "python -m jointshield.bench.tsid_env", "--force"),
    ("jointshield.viz.view", cli.view_parser, "jointshield view", "--html"),
]


@pytest.mark.parametrize(("module", "builder", "prog", "flag"), TOOLS, ids=[t[0] for t in TOOLS])
def test_each_tool_takes_its_parser_from_the_cli(
    module: str, builder, prog: str, flag: str, capsys: pytest.CaptureFixture[str]
) -> None:
    tool = importlib.import_module(module)
    tool_main = tool.view_main if module.endswith(".view") else tool.main
    with pytest.raises(SystemExit) as exc:
        tool_main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert out == builder().format_help()
    assert out.startswith(f"usage: {prog} [-h]") and flag in out


def test_tool_parsers_keep_their_defaults() -> None:
    soak = cli.soak_parser().parse_args([])
    assert (soak.robots, soak.rollouts, soak.seed, soak.faults, soak.shield, soak.replay, soak.list) == (
        ["panda", "ur5", "ur10", "xarm7"], 1000, 0, "envelope", "told", None, False
    )  # fmt: skip
    assert soak.jobs == (os.cpu_count() or 1)
    rec = cli.recovery_parser().parse_args([])
    assert (rec.past, rec.share, rec.sides, rec.duration, rec.control_dt, rec.json) == (
        0.05, 0.0, ["upper", "lower"], 1.5, 1e-3, False
    )  # fmt: skip
    faults = cli.faults_parser().parse_args(["chatter"])
    assert (faults.what, faults.settle, faults.duration, faults.wide, faults.figure) == (
        "chatter",
        1.0,
        2.0,
        False,
        None,
    )
    cost = cli.step_cost_parser().parse_args([])
    assert (cost.robots, cost.repeat, cost.number, cost.step, cost.json) == (
        ["panda", "ur5", "talos_reduced"],
        7,
        None,
        "both",
        False,
    )
    bench = cli.bench_parser().parse_args([])
    assert (bench.quick, bench.out, bench.jobs, bench.task_timeout) == (False, Path("bench-results"), None, 120.0)
    view = cli.view_parser().parse_args(["a.npz"])
    assert (view.runs, view.robot, view.html, view.plot, view.fps, view.no_shield) == (
        ["a.npz"], None, None, None, 30.0, False
    )  # fmt: skip


def test_importing_the_cli_imports_no_tool() -> None:
    root = Path(js.__file__).resolve().parents[1]
    code = (
        "import sys, jointshield.cli; "
        "print(sorted(m for m in sys.modules if m.startswith(('jointshield.bench', 'matplotlib', 'meshcat'))))"
    )
    env = {**os.environ, "PYTHONPATH": str(root)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=root, check=True)
    assert out.stdout.strip() == "[]"


# ---------------------------------------------------------------------------------------------- profiles
def test_profiles_dir_is_the_package_data() -> None:
    import jointshield.robots

    found = profiles_dir()
    assert found.is_dir()
    assert {"panda.toml", "planar3.toml", "planar3.urdf", "cartpole.urdf"} <= {p.name for p in found.iterdir()}
    assert [Path(p).resolve() for p in jointshield.robots.__path__] == [found]
    shipped = resources.files("jointshield.robots").joinpath("planar3.toml")
    assert shipped.is_file() and shipped.read_text(encoding="utf-8") == (found / "planar3.toml").read_text()


def test_profiles_load_from_the_package_data(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["info", "planar3"]) == 0
    assert f"URDF: {profiles_dir() / 'planar3.urdf'}" in capsys.readouterr().out
    assert js.Robot.load("planar3").urdf_path == profiles_dir() / "planar3.urdf"


def test_python_m_jointshield_runs_the_command_line(monkeypatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr(sys, "argv", ["jointshield", "info", "planar3"])
    with pytest.raises(SystemExit) as info:
        runpy.run_module("jointshield", run_name="__main__")
    assert info.value.code == 0
    assert "planar3: nq=3, nv=3, limited DoFs=3" in capsys.readouterr().out
