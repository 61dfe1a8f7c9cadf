"""What a new user hits first: saved runs shown truthfully, one-line errors, fast imports."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import jointshield as js
from jointshield import viz
from jointshield.cli import main

ROOT = Path(js.__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}


def _run(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, env=ENV, cwd=cwd, check=False)


def _limit_lines(fig, i: int) -> tuple[float, float]:
    ax = fig.axes[3 * i]
    lo = [ln.get_ydata()[0] for ln in ax.get_lines() if ln.get_gid() == "lower_limit"]
    up = [ln.get_ydata()[0] for ln in ax.get_lines() if ln.get_gid() == "upper_limit"]
    return float(lo[0]), float(up[0])


@pytest.fixture(scope="module")
def ur10_copy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A copy of ur10's URDF, elbow limits ±1.0, in a directory of its own (package:// meshes)."""
    text = (js.example_robot_data_dir() / "ur_description/urdf/ur10_robot.urdf").read_text()
    start = text.index('<joint name="elbow_joint"')
    end = text.index("</joint>", start)
    joint = re.sub(r'lower="[^"]*" upper="[^"]*"', 'lower="-1.0" upper="1.0"', text[start:end])
    path = tmp_path_factory.mktemp("ur10copy") / "ur10_copy.urdf"
    path.write_text(text[:start] + joint + text[end:])
    return path


def _pd_run(robot: js.Robot, duration: float = 0.3) -> js.Trajectory:
    shield = js.Shield(robot)
    pd = js.JointPD(robot, robot.past_limit_target(0.3))
    return js.simulate(robot, shield.wrap(pd), robot.neutral(), duration=duration, label="shielded")


# ---------------------------------------------------------------------------------------------- item 2
def test_view_plots_a_modified_urdf_against_its_own_limits(tmp_path: Path, ur10_copy: Path) -> None:
    robot = js.Robot.from_urdf(ur10_copy)
    assert robot.name == "ur10"  # the same <robot name> as the stock arm
    elbow = robot.dof_index("elbow_joint")
    run = _pd_run(robot).save(tmp_path / "run.npz")
    ur10_copy.rename(ur10_copy.with_suffix(".moved"))  # the run must not need the file any more
    try:
        trajs = viz.view.load_runs([str(run)])
        shown = viz.view.run_robot(trajs)
    finally:
        ur10_copy.with_suffix(".moved").rename(ur10_copy)
    np.testing.assert_array_equal(shown.upper, robot.upper)
    shield, _ = viz.view.run_shield(shown, trajs)
    fig = viz.plot(trajs, shown, tmp_path / "f.png", shield=shield)
    assert _limit_lines(fig, elbow) == (-1.0, 1.0)
    np.testing.assert_allclose(shield.parameters.band, js.Shield(robot).parameters.band)


def test_view_refuses_a_robot_whose_limits_are_not_the_runs(tmp_path: Path, ur10_copy: Path, capsys) -> None:
    run = _pd_run(js.Robot.from_urdf(ur10_copy), 0.05).save(tmp_path / "run.npz")
    assert main(["view", str(run), "--robot", "ur10", "--plot", str(tmp_path / "f.png")]) == 2
    err = capsys.readouterr().err
    assert "elbow_joint" in err and "lower limit -1 " in err and "-3.14159" in err
    assert not (tmp_path / "f.png").exists()


def test_view_a_custom_urdf_without_robot_flag(tmp_path: Path, capsys) -> None:
    text = (js.Robot.load("planar3").urdf_path).read_text()
    urdf = tmp_path / "mine.urdf"
    urdf.write_text(re.sub(r'<robot name="[^"]*"', '<robot name="my_arm"', text, count=1))
    run = _pd_run(js.Robot.from_urdf(urdf)).save(tmp_path / "run.npz")
    assert main(["view", str(run), "--plot", str(tmp_path / "f.png")]) == 0, capsys.readouterr().err
    assert (tmp_path / "f.png").stat().st_size > 10_000


def test_a_run_records_its_robot_and_shield(tmp_path: Path) -> None:
    robot = js.Robot.load("planar3")
    shield = js.Shield(robot, margin=0.02)
    tr = js.Trajectory.load(
        js.simulate(robot, shield.wrap(js.ZeroTorque(robot)), robot.neutral(), duration=0.01).save(tmp_path / "r.npz")
    )
    src = tr.meta["robot_source"]
    assert src["urdf"] == str(robot.urdf_path) and src["urdf_text"] == robot.urdf_path.read_text()
    np.testing.assert_allclose(tr.meta["shield"]["band"], shield.parameters.band)
    np.testing.assert_allclose(tr.meta["shield"]["margin"], 0.02)
    bare = js.simulate(robot, js.ZeroTorque(robot), robot.neutral(), duration=0.01)
    assert bare.meta["shield"] is None


# ---------------------------------------------------------------------------------------------- item 3
def test_view_html_of_a_copied_urdf_with_package_meshes(tmp_path: Path, ur10_copy: Path, capsys) -> None:
    run = _pd_run(js.Robot.from_urdf(ur10_copy), 0.1).save(tmp_path / "run.npz")
    html = tmp_path / "out.html"
    assert main(["view", str(run), "--html", str(html)]) == 2
    err = capsys.readouterr().err
    assert "could not be found" in err and "--package-dirs" in err and len(err.strip().splitlines()) == 1
    share = js.example_robot_data_dir().parent.parent  # the directory holding the package example-robot-data
    assert main(["view", str(run), "--html", str(html), "--package-dirs", str(share)]) == 0, capsys.readouterr().err
    assert html.stat().st_size > 100_000


# ---------------------------------------------------------------------------------------------- item 4
TOOLS = [
    ("two_link", "jointshield.bench.recovery", "--robots", "two_link"),
    ("nosuch", "jointshield.bench.faults", "faults", "--robots", "nosuch"),
    ("nosuch", "jointshield.bench.step_cost", "--robots", "nosuch"),
    ("nosuch", "jointshield.bench.soak", "--robots", "nosuch", "--rollouts", "1", "--jobs", "1"),
    ("nosuch", "jointshield.bench", "--quick", "--robots", "nosuch", "--no-progress"),
    ("nosuch", "jointshield", "bench", "--quick", "--robots", "nosuch", "--no-progress"),
    ("nosuch", "jointshield", "bench", "--quick", "--scenarios", "nosuch", "--no-progress"),
    ("nosuch", "jointshield", "info", "nosuch"),
    ("nosuch.npz", "jointshield", "view", "nosuch.npz", "--plot", "f.png"),
]


@pytest.mark.parametrize("argv", TOOLS, ids=[" ".join(t[1:]) for t in TOOLS])
def test_every_tool_fails_with_one_line(argv: tuple[str, ...], tmp_path: Path) -> None:
    named, *args = argv
    out = _run("-m", *args, cwd=tmp_path)
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in out.stderr, out.stderr
    assert "error:" in lines[0] and named in lines[0]
    assert not (tmp_path / "bench-results").exists()


@pytest.mark.parametrize("content", [b"junk\n", b"PK\x03\x04 truncated"])
def test_view_of_a_file_that_is_no_trajectory(tmp_path: Path, content: bytes, capsys) -> None:
    junk = tmp_path / "junk.npz"
    junk.write_bytes(content)
    assert main(["view", str(junk), "--plot", str(tmp_path / "f.png")]) == 2
    err = capsys.readouterr().err
    assert "is not a jointshield trajectory" in err and "pickle" not in err and len(err.strip().splitlines()) == 1
    np.save(tmp_path / "one.npy", np.zeros(3))
    (tmp_path / "one.npy").rename(tmp_path / "one.npz")
    assert main(["view", str(tmp_path / "one.npz"), "--plot", str(tmp_path / "f.png")]) == 2
    assert "single array" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------- item 6
def test_import_jointshield_loads_no_heavy_module() -> None:
    code = (
        "import sys, jointshield, jointshield.cli; "
        "print(sorted({m.split('.')[0] for m in sys.modules} & {'scipy', 'pinocchio', 'matplotlib', 'meshcat'}))"
    )
    out = _run("-c", code)
    assert out.returncode == 0 and out.stdout.strip() == "[]", out.stderr


def test_help_loads_no_heavy_module() -> None:
    code = (
        "import sys\nfrom jointshield.cli import main\n"
        "for cmd in ([], ['view'], ['demo'], ['simulate'], ['info']):\n"
        "    try:\n        main([*cmd, '--help'])\n    except SystemExit:\n        pass\n"
        "print(sorted({m.split('.')[0] for m in sys.modules} & {'scipy', 'pinocchio', 'matplotlib', 'meshcat'}))"
    )
    out = _run("-c", code)
    assert out.returncode == 0 and out.stdout.strip().splitlines()[-1] == "[]", out.stderr


def test_public_names_still_resolve() -> None:
    for name in js.__all__:
        assert getattr(js, name) is not None
    assert js.Robot.from_model is not None and "Shield" in dir(js)
    with pytest.raises(AttributeError, match="no attribute 'nosuch'"):
        js.nosuch  # noqa: B018


# ---------------------------------------------------------------------------------------------- Robot.from_model
def test_robot_from_model_built_in_code(tmp_path: Path) -> None:
    model = pin.Model()
    model.name = "two_link"
    parent = 0
    for k in range(2):
        placement = pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.5 * k]))
        parent = model.addJoint(parent, pin.JointModelRY(), placement, f"j{k}")
        inertia = pin.Inertia(1.0, np.array([0.0, 0.0, 0.25]), np.diag([0.02, 0.02, 0.001]))
        model.appendBodyToJoint(parent, inertia, pin.SE3.Identity())
    model.lowerPositionLimit[:] = -1.0
    model.upperPositionLimit[:] = 1.0
    model.effortLimit[:] = 40.0
    model.velocityLimit[:] = 3.0
    before = model.upperPositionLimit.copy()
    robot = js.Robot.from_model(model, velocity_limit={"j1": 2.0})
    model.upperPositionLimit[:] = 9.0  # the robot holds its own copy
    assert robot.name == "two_link" and robot.limited.all()
    np.testing.assert_array_equal(robot.upper, before)
    np.testing.assert_array_equal(robot.velocity_limit, [3.0, 2.0])
    tr = _pd_run(robot, 1.0)
    assert not tr.violated
    with pytest.raises(js.ConfigurationError, match="visual_model"):
        viz.export_html(robot, tr, tmp_path / "x.html")
    with pytest.raises(js.ConfigurationError, match="pinocchio.Model"):
        js.Robot.from_model("not a model")  # type: ignore[arg-type]
    # a run of a model built in code names no URDF: view asks for the robot
    run = tr.save(tmp_path / "r.npz")
    assert main(["view", str(run), "--plot", str(tmp_path / "f.png")]) == 2


# ---------------------------------------------------------------------------------------------- live viewer
def test_live_viewer_loads_and_plays_the_runs() -> None:
    import base64

    robot = js.Robot.load("planar3")
    tr = js.simulate(robot, js.JointPD(robot, robot.upper + 0.3), robot.neutral(), duration=0.3)
    urls: list[str] = []
    viewer = viz.live(robot, {"a": tr, "b": tr}, speed=float("inf"), on_ready=urls.append)
    assert urls == [viewer.url()] and urls[0].startswith("http://127.0.0.1:")
    html = viewer.static_html()  # the scene as the meshcat server holds it
    blobs = b"".join(base64.b64decode(b) for b in re.findall(r"base64,([A-Za-z0-9+/=]+)", html))
    for label in ("a", "b"):
        assert f"/meshcat/jointshield/{label}/visuals".encode() in blobs
    with pytest.raises(js.ConfigurationError, match="speed"):
        viz.live(robot, tr, speed=0.0)
