"""The report's metrics against independent computations: transparency over mid-range states
(hand values, and a loop over a real rollout), the step cost's ratio to ``pin.aba``, and the
headline table from hand-made rows."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest

import jointshield as js
from jointshield.bench import metrics, report, runner
from jointshield.bench.scenarios import get_scenario

pytestmark = pytest.mark.bench

BAND = 0.1


@pytest.fixture(scope="module")
def planar3() -> js.Robot:
    return js.Robot.load("planar3")


def _trajectory(robot: js.Robot) -> js.Trajectory:
    """Six samples of planar3 (effort 40, 20, 8 N·m; velocity limits 3, 4, 5 rad/s; limits ±2,
    ±2.5, ±2.8 rad), the last one NaN as a trajectory's last torque is."""
    n, nv = 6, robot.nv
    q, v = np.zeros((n, nv)), np.zeros((n, nv))
    nom = np.tile([10.0, -5.0, 2.0], (n, 1))
    tau = nom.copy()
    tau[0, 0] += 4.0  # mid-range: 4 N·m, 0.1 of effort
    q[1, 0], tau[1, 2] = 1.95, nom[1, 2] - 8.0  # joint 0 in its band: 8 N·m = 1.0 of effort, not counted
    v[2, 1], tau[2, 0] = 2.5, nom[2, 0] + 30.0  # joint 1 above half its velocity limit: not counted
    v[3, 1], tau[3, 2] = -1.9, nom[3, 2] + 4.0  # mid-range: 4 N·m = 0.5 of joint 2's effort
    nom[4, 0] = tau[4, 0] = 100.0  # both past the effort limit: clipped to the same torque
    tau[4, 1] = nom[4, 1] + 6.0  # mid-range: 6 N·m = 0.3 of effort
    q[4, 2] = -2.8 + 0.1  # exactly a band from the lower limit: outside it
    tau[-1] = nom[-1] = np.nan
    margin = np.array([robot.limit_distance(x) for x in q])
    t = np.arange(n) * 1e-3
    return js.Trajectory(t, q, v, nom, tau, tau.copy(), margin, {"control_dt": 1e-3})


def test_transparency_against_hand_values(planar3: js.Robot) -> None:
    traj = _trajectory(planar3)
    band = np.full(planar3.nv, BAND)
    mid = metrics.mid_range(planar3, traj.q, traj.v, band)
    assert mid.tolist() == [True, False, False, True, True, True]
    m = metrics.rollout_metrics(traj, planar3, band)
    # the largest share is joint 2's 4 N·m at sample 3, the largest torque joint 1's 6 N·m at sample 4
    assert m.transparency == pytest.approx(0.5)
    assert m.transparency_nm == pytest.approx(6.0)
    other = metrics.RolloutMetrics(False, 0.0, 0.2, 0.9, 0.0, 0.7, transparency_nm=2.0)
    agg = metrics.aggregate([m, other])
    assert agg["transparency"] == pytest.approx(0.7) and agg["transparency_nm"] == pytest.approx(6.0)
    assert math.isnan(metrics.aggregate([])["transparency_nm"])


def test_behind_a_rate_limit_a_nominal_the_interface_cannot_follow_is_not_mid_range(planar3: js.Robot) -> None:
    traj = _trajectory(planar3)
    band = np.full(planar3.nv, BAND)
    # 5 N·m per period against the command before (sample 0 against the held torque): sample 0's
    # nominal is that torque; samples 3 and 4 follow commands 30 N·m away (sample 2's +30 on
    # joint 0, sample 3's 10 against the clipped 40) and drop out, and with them their 0.5 share
    # and 6 N·m; sample 5 is the NaN end
    rate = np.full(planar3.nv, 5000.0)
    m = metrics.rollout_metrics(traj, planar3, band, torque_rate=rate, initial=traj.tau_nominal[0])
    assert m.transparency_nm == pytest.approx(4.0)  # sample 0: 4 N·m on joint 0
    assert m.transparency == pytest.approx(0.1)
    slow = metrics.rollout_metrics(traj, planar3, band, torque_rate=np.full(planar3.nv, 1.0), initial=traj.tau[0])
    assert slow.transparency_nm == 0.0  # 1 N·m/s: no nominal follows, nothing is mid-range


def _transparency_by_loop(robot: js.Robot, traj: js.Trajectory, band: np.ndarray) -> tuple[float, float, int]:
    """``(share, N·m, mid-range samples)`` by a plain loop over the samples."""
    eff, vmax = robot.effort_limit, robot.velocity_limit
    share, torque, mid = 0.0, 0.0, 0
    for k in range(len(traj.t) - 1):
        d = robot.limit_distance(traj.q[k])
        if all(d[i] >= band[i] and abs(traj.v[k, i]) < 0.5 * vmax[i] for i in range(robot.nv)):
            mid += 1
            for i in range(robot.nv):
                off = abs(min(max(traj.tau[k, i], -eff[i]), eff[i]) - min(max(traj.tau_nominal[k, i], -eff[i]), eff[i]))
                share, torque = max(share, off / eff[i]), max(torque, off)
    return share, torque, mid


@pytest.mark.parametrize("method", ["cbf_qp", "jointshield"])
def test_transparency_of_a_real_rollout_against_a_loop(planar3: js.Robot, method: str) -> None:
    rollout = get_scenario("bang_bang").rollouts(planar3, quick=True)[0]  # from rest: mid-range at first
    traj, _ = runner.run_method(planar3, method, rollout, 1e-3)
    band = js.Shield(planar3, control_dt=1e-3).parameters.band
    m = metrics.rollout_metrics(traj, planar3, band)
    share, torque, mid = _transparency_by_loop(planar3, traj, band)
    assert 0 < mid < len(traj.t) - 1, "the rollout must have mid-range samples and others"
    if method == "cbf_qp":  # it acts in the middle of the range, so the comparison can fail
        assert torque > 0.0
    assert m.transparency == pytest.approx(share, rel=1e-12, abs=1e-15)
    assert m.transparency_nm == pytest.approx(torque, rel=1e-12, abs=1e-12)
    unshielded, _ = runner.run_method(planar3, "unshielded", rollout, 1e-3)
    assert metrics.rollout_metrics(unshielded, planar3, band).transparency_nm == 0.0


def test_step_cost_ratio_column_is_the_step_over_aba() -> None:
    task = runner.Task("planar3", "planar3", "free_fall", 1000.0, True, ("unshielded", "jointshield"))
    rows = runner.run_task(task)
    for r in rows:
        step, aba = float(r["step_us"]), float(r["aba_us"])
        assert step > 0.0 and aba > 0.0
        assert float(r["step_ratio"]) == pytest.approx(step / aba, rel=1e-5)
        assert r["transparency_nm"] != "" and list(r) == list(runner.COLUMNS)


def _row(method: str, scenario: str, rate: str = "1000", status: str = "ok", **values: object) -> dict[str, str]:
    row = {c: "" for c in runner.COLUMNS}
    row.update(robot="planar3", scenario=scenario, method=method, rate_hz=rate, status=status)
    row.update({k: str(v) for k, v in values.items()})
    return row


HAND_ROWS = [
    _row(
        "jointshield",
        "pd_past_limits",
        violations=0,
        rollouts=2,
        peak_effort=0.5,
        transparency=0.25,
        transparency_nm=3,
        step_ratio=10,
    ),  # fmt: skip
    _row(
        "jointshield",
        "rate_limited",
        violations=1,
        rollouts=5,
        peak_effort=0.9,
        transparency=0.125,
        transparency_nm=7,
        step_ratio=30,
        rate_excess_steps=0,
        torque_step_ratio=0.75,
    ),  # fmt: skip
    _row(
        "jointshield",
        "free_fall",
        violations=0,
        rollouts=2,
        peak_effort=0.25,
        transparency=0.0,
        transparency_nm=0,
        step_ratio=20,
    ),  # fmt: skip
    _row("jointshield", "viability", violations=3, rollouts=9, peak_effort=2.0, step_ratio=99),
    _row("jointshield", "delay", status="timeout"),
    _row(
        "unshielded",
        "pd_past_limits",
        violations=2,
        rollouts=2,
        peak_effort=4.0,
        transparency=0.0,
        transparency_nm=0,
        step_ratio=0.5,
    ),  # fmt: skip
    _row(
        "unshielded",
        "pd_past_limits",
        rate="250",
        violations=1,
        rollouts=2,
        peak_effort=3.0,
        transparency=0.0,
        transparency_nm=0,
        step_ratio=0.25,
    ),  # fmt: skip
]


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def test_headline_table_against_hand_rows() -> None:
    lines = report.headline_table(HAND_ROWS).splitlines()
    header = _cells(lines[0])
    assert header[:3] == ["method", "rate [Hz]", "violations"] and len(lines) == 2 + 3
    rows = [dict(zip(header, _cells(line), strict=True)) for line in lines[2:]]
    shield, free, slow = rows
    # the viability row is not counted, the timed-out cell is counted apart; step / aba is the median
    assert shield == {
        "method": "jointshield",
        "rate [Hz]": "1000",
        "violations": "**1/9**",
        "peak effort": "0.9",
        "rate-excess periods": "0",
        "max abs(Δτ) / (R·dt)": "0.75",
        "transparency / effort": "0.25",
        "transparency [N·m]": "7",
        "step / aba": "20.0",
        "cells not run": "1",
    }
    assert (free["method"], free["rate [Hz]"], free["violations"], free["peak effort"]) == (
        "unshielded",
        "1000",
        "**2/2**",
        "4",
    )
    assert (free["rate-excess periods"], free["step / aba"], free["cells not run"]) == ("–", "0.5", "0")
    assert (slow["rate [Hz]"], slow["violations"], slow["step / aba"]) == ("250", "**1/2**", "0.2")


def test_report_has_the_headline_and_the_cluster_note(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    meta = {"elapsed_s": 3.0, "jobs": 2, "scheduler": "tcp://127.0.0.1:8786", "quick": True}
    text = report.format_report(HAND_ROWS, meta)
    assert "## Headline\n\n" + report.HEADLINE_LEGEND + "\n\n" + report.headline_table(HAND_ROWS) in text
    assert "on Dask (`--scheduler tcp://127.0.0.1:8786`) with 2 workers" in text
    assert report.CLUSTER_NOTE in text
    path = tmp_path / "results.csv"
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=runner.COLUMNS)
        w.writeheader()
        w.writerows(HAND_ROWS)
    assert report.main([str(path)]) == 0
    assert capsys.readouterr().out == report.headline_table(HAND_ROWS) + "\n"
    with pytest.raises(js.ConfigurationError, match="has no rows"):
        report.main([str(tmp_path / "missing.csv")])


def test_benchmark_doc_says_how_to_run_on_a_cluster() -> None:
    doc = (Path(__file__).resolve().parent.parent / "docs" / "benchmark.md").read_text()
    assert "## Running on a cluster\n\n" + report.CLUSTER_NOTE + "\n" in doc
