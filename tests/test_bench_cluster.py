"""The benchmark and the soak on Dask distributed: a cluster of two worker processes on loopback
gives the rows and results of a local run (timings aside), resumes into the same CSV, and keeps
each task's wall-clock budget, cooperative and enforced."""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path

import pytest
from dask.distributed import Client, LocalCluster

import jointshield as js
from jointshield.bench import cluster, runner, soak
from jointshield.bench.baselines import METHODS

pytestmark = pytest.mark.bench

#: Columns that hold wall-clock timings, which differ between any two runs.
TIMING = {"step_us", "aba_us", "step_ratio", "seconds"}
ROBOT, SCENARIOS = "planar3", ["free_fall", "pd_past_limits"]


@pytest.fixture(scope="module")
def address() -> Iterator[str]:
    """The address of a cluster of two single-threaded worker processes on loopback."""
    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    ) as local:
        yield str(local.scheduler_address)


def _by_key(rows: list[dict[str, str]]) -> dict[tuple[str, ...], dict[str, str]]:
    return {(r["robot"], r["scenario"], r["method"], r["rate_hz"]): r for r in rows}


def _untimed(rows: list[dict[str, str]]) -> dict[tuple[str, ...], dict[str, str]]:
    return {k: {c: v for c, v in r.items() if c not in TIMING} for k, r in _by_key(rows).items()}


@pytest.mark.slow
def test_suite_on_dask_gives_the_rows_of_a_local_run(address: str, tmp_path: Path) -> None:
    argv = ["--robots", ROBOT, "--scenarios", *SCENARIOS, "--quick", "--no-progress"]
    assert runner.main([*argv, "--scheduler", address, "--out", str(tmp_path / "dask")]) == 0
    on_dask = runner.load_results(tmp_path / "dask" / "results.csv")
    local, _ = runner.run_suite(
        runner.Suite([ROBOT], SCENARIOS, [1000.0], quick=True), tmp_path / "local", jobs=1, progress=False
    )
    assert len(on_dask) == len(local) == len(SCENARIOS) * len(METHODS)
    assert _untimed(on_dask) == _untimed(local)
    assert all(r["status"] == "ok" and r["step_us"] and r["seconds"] for r in on_dask)
    # resumed on the cluster: nothing runs again, the file is unchanged
    again, meta = runner.run_suite(
        runner.Suite([ROBOT], SCENARIOS, [1000.0], quick=True), tmp_path / "dask", progress=False, scheduler=address
    )
    assert meta["tasks_run"] == 0 and meta["scheduler"] == address and again == on_dask


@pytest.mark.slow
def test_task_budget_holds_on_dask_workers(address: str, tmp_path: Path) -> None:
    suite = runner.Suite([ROBOT], ["pd_past_limits"], [1000.0], quick=True)
    rows, meta = runner.run_suite(suite, tmp_path, progress=False, task_timeout=0.05, scheduler=address)
    assert meta["jobs"] == 2 and len(rows) == len(METHODS)
    assert {r["status"] for r in rows} == {"timeout"}
    assert all(r["note"].startswith("timed out after") for r in rows)


@pytest.mark.slow
def test_stuck_task_on_dask_is_killed_and_the_others_still_run(address: str) -> None:
    # no cooperative budget (inf): only the watchdog can end the first task, by restarting its worker
    slow = runner.Task(ROBOT, ROBOT, "pd_past_limits", 1000.0, False, tuple(METHODS))
    fast = runner.Task(ROBOT, ROBOT, "free_fall", 1000.0, True, ("unshielded",))
    with Client(address) as client:
        out = dict(cluster.execute_on_cluster(client, [slow, fast], lambda t: 0.3 if t is slow else math.inf))
        assert cluster.worker_count(client) == 2  # the restarted worker is back
    assert {r["status"] for r in out[slow]} == {"timeout"} and len(out[slow]) == len(METHODS)
    assert out[slow][0]["note"].startswith("killed: still running") and "restarting" not in out[slow][0]["note"]
    assert [r["status"] for r in out[fast]] == ["ok"] and out[fast][0]["violations"] == "2"


@pytest.mark.slow
def test_soak_on_dask_gives_the_local_results(address: str, capsys: pytest.CaptureFixture[str]) -> None:
    tasks = [(ROBOT, seed, "envelope", "told", 0.5) for seed in range(4)]
    local = [soak.run_rollout(*t) for t in tasks]
    assert soak.run_rollouts(tasks, scheduler=address) == local
    assert any(r.rollout.rate_limited for r in local) and all(r.finite for r in local)
    argv = ["--robots", ROBOT, "--rollouts", "3", "--jobs", "1", "--rate-limited", "0.5"]
    assert soak.main(argv) == 0
    local_out = capsys.readouterr().out
    assert soak.main([*argv, "--scheduler", address]) == 0
    assert capsys.readouterr().out == local_out and "3 rollouts, 0 with a violation" in local_out


def test_bad_scheduler_is_a_configuration_error() -> None:
    with pytest.raises(js.ConfigurationError, match="scheduler must be 'local' or an address"):
        with cluster.connect("", 1):
            pass
    with pytest.raises(js.ConfigurationError, match="jobs must be >= 1"):
        with cluster.connect(cluster.LOCAL, 0):
            pass
    with pytest.raises(js.ConfigurationError, match="cannot reach the Dask scheduler at 'tcp://127.0.0.1:9'"):
        with cluster.connect("tcp://127.0.0.1:9", 1, timeout=1.0):
            pass
