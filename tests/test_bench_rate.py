"""The benchmark behind a torque-rate clamp: the ``rate_limited`` scenario, the torque-rate and
wrong-way metrics against trajectories built by hand, and the rate-limited actuator as a fault
of the soak (drawn apart from the other faults, replayed from its seed)."""

from __future__ import annotations

import math
from dataclasses import asdict, replace

import numpy as np
import pytest

import jointshield as js
from jointshield.bench import metrics, runner, soak
from jointshield.bench.baselines import ToldShield
from jointshield.bench.scenarios import SCENARIOS, RateLimited, torque_rate_for

pytestmark = pytest.mark.bench


@pytest.fixture(scope="module")
def panda() -> js.Robot:
    return js.Robot.load("panda")


@pytest.fixture(scope="module")
def planar3() -> js.Robot:
    return js.Robot.load("planar3")


# ---------------------------------------------------------------------------- the scenario
def test_torque_rate_per_robot(panda, planar3) -> None:
    assert np.array_equal(torque_rate_for(panda), np.full(panda.nv, js.FRANKA_TORQUE_RATE))
    assert np.allclose(torque_rate_for(planar3), 5.0 * planar3.effort_limit)


def test_rate_limited_rollouts_run_behind_the_clamp(panda) -> None:
    scenario = SCENARIOS["rate_limited"]
    assert isinstance(scenario, RateLimited)
    rollouts = scenario.rollouts(panda, quick=True)
    assert [r.label for r in rollouts] == ["upper", "lower", "sign+1", "sign-1", "vmax_start"]
    lim = panda.limited
    start = rollouts[-1]
    assert np.allclose(np.abs(start.v0[lim]), panda.speed_limit(1.0)[lim])
    for r in rollouts:
        assert r.actuator is not None and r.actuator_initial is not None
        assert np.array_equal(r.actuator.rate(panda.nv), torque_rate_for(panda))
        # the arm starts held against gravity, what the actuator holds by default
        g = js.GravityCompensation(panda)(0.0, r.q0, np.zeros(panda.nv))
        assert np.allclose(r.actuator_initial, g)
    # the baselines are not told, the shield is: a filter with a reset, refusing to run untold
    assert not hasattr(runner.make_filter(panda, "cbf_qp", 1e-3, torque_rate_for(panda)), "reset")
    told = runner.make_filter(panda, "jointshield", 1e-3, torque_rate_for(panda))
    assert isinstance(told, ToldShield)
    with pytest.raises(js.InvalidInputError, match="no torque history"):
        told(start.q0, start.v0, np.zeros(panda.nv))


def test_the_told_shield_keeps_to_the_rate_where_the_unshielded_arm_crosses(panda) -> None:
    rollout = SCENARIOS["rate_limited"].rollouts(panda, quick=True)[2]  # bang-bang +
    rollout.duration = 0.3
    rate = torque_rate_for(panda)
    band = js.Shield(panda, torque_rate=rate).parameters.band
    out = {}
    for method in ("jointshield", "unshielded"):
        traj, _ = runner.run_method(panda, method, rollout, 1e-3)
        out[method] = metrics.rollout_metrics(traj, panda, band, rate, rollout.actuator_initial)
    assert out["jointshield"].rate_excess_steps == 0 and not out["jointshield"].violated
    assert out["jointshield"].torque_step_ratio <= 1.0 + 1e-9
    assert out["unshielded"].rate_excess_steps > 0 and out["unshielded"].torque_step_ratio > 10.0


@pytest.mark.slow
def test_rate_limited_task_on_panda(panda) -> None:
    task = runner.Task("panda", "panda", "rate_limited", 1000.0, True, ("jointshield", "unshielded"))
    rows = {r["method"]: r for r in runner.run_task(task)}
    shield, bare = rows["jointshield"], rows["unshielded"]
    assert shield["status"] == bare["status"] == "ok"
    assert shield["rollouts"] == "5" and shield["violations"] == "0" and shield["rate_excess_steps"] == "0"
    assert float(shield["torque_step_ratio"]) <= 1.0 + 1e-6
    assert float(shield["max_torque_step"]) <= js.FRANKA_TORQUE_RATE * 1e-3 * (1.0 + 1e-6)
    assert int(bare["violations"]) > 0 and int(bare["rate_excess_steps"]) > 0
    for col in ("wrong_way", "wrong_band"):
        assert shield[col] != "" and bare[col] != ""


def test_rows_without_an_actuator_leave_the_rate_columns_empty() -> None:
    task = runner.Task("planar3", "planar3", "free_fall", 1000.0, True, ("unshielded",))
    (row,) = runner.run_task(task)
    assert row["rate_excess_steps"] == "" and row["torque_step_ratio"] == ""
    assert float(row["max_torque_step"]) == 0.0  # zero torque throughout
    assert row["wrong_way"] == "0"


# ---------------------------------------------------------------------------- the metrics
def test_torque_steps_by_hand() -> None:
    tau = np.array([[0.0, 0.0], [0.5, -1.0], [0.5, 1.5], [np.nan, np.nan]])
    rate = np.array([100.0, 1000.0])  # R·dt = 0.1, 1 N·m per period
    # without the start: steps (0.5, 1) and (0, 2.5); ratios (5, 1) and (0, 2.5)
    assert metrics.torque_steps(tau, 1e-3, rate) == pytest.approx((2.5, 5.0))
    # from a start of (-1, 0): the first step is (1, 0), 10 times R·dt on joint 0
    assert metrics.torque_steps(tau, 1e-3, rate, np.array([-1.0, 0.0])) == pytest.approx((2.5, 10.0))
    step, ratio = metrics.torque_steps(tau, 1e-3)
    assert step == pytest.approx(2.5) and math.isnan(ratio)


def _reversing(n: int, at: int) -> np.ndarray:
    """A velocity from +0.1 to -0.1 rad/s through zero, slowly: samples ``at - 2 … at + 1`` are
    0.05, 5e-4, -5e-4, -0.05 (the two in the middle below the reversal speed).
    """
    v = np.where(np.arange(n) < at, 0.1, -0.1)
    v[at - 2 : at + 2] = [0.05, 5e-4, -5e-4, -0.05]
    return v


def test_wrong_way_by_hand() -> None:
    n = 40
    v = np.zeros((n, 5))
    nominal = np.ones((n, 5))
    free = np.ones(n, dtype=bool)
    # joint 0: pushed + and turning from + to −: wrong way, counted once (slow zero crossing)
    v[:, 0] = _reversing(n, 10)
    # joint 1: pushed − and turning from + to −: toward its nominal torque, not counted
    v[:, 1] = _reversing(n, 10)
    nominal[:, 1] = -1.0
    # joint 2: pushed +, turns at sample 20, but the nominal torque flips sign on the way
    v[:, 2] = _reversing(n, 20)
    nominal[19, 2] = -1.0
    # joint 3: pushed +, turns at sample 30 while a joint is in its band
    v[:, 3] = _reversing(n, 30)
    free[29] = False
    # joint 4: pushed +, turns at sample 25 (−0.05 reached there), and back at 35: one wrong way
    v[:, 4] = _reversing(n, 25)
    v[33:, 4] = [0.05, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1]
    assert metrics.wrong_way(v[:, [0]], nominal[:, [0]], free) == 1
    assert metrics.wrong_way(v[:, 1:4], nominal[:, 1:4], free) == 0
    assert metrics.wrong_way(v[:, [4]], nominal[:, [4]], free) == 1
    # joints 0 and 4 reverse in different periods (ending at samples 11 and 26): two periods
    assert metrics.wrong_way(v, nominal, free) == 2
    # the same period on two joints is one period
    both = np.column_stack([v[:, 0], v[:, 0]])
    assert metrics.wrong_way(both, np.ones((n, 2)), free) == 1
    # a faster threshold passes over the whole turn of joint 0 (|v| ≤ 0.1 everywhere)
    assert metrics.wrong_way(v[:, [0]], nominal[:, [0]], free, speed=0.2) == 0


def test_wrong_band_by_hand() -> None:
    n = 6
    nominal = np.ones((n, 4))
    lower = np.zeros((n, 4), dtype=bool)
    upper = np.zeros((n, 4), dtype=bool)
    lower[3:, 0] = True  # joint 0: pushed up, enters the lower band at sample 3: counted
    lower[:, 1] = True  # joint 1: pushed up, in the lower band from the start: not entering
    nominal[2, 2] = -1.0  # joint 2: pushed up until sample 2, then into the lower band: not pushed
    lower[4:, 2] = True
    nominal[:, 3] = -2.0  # joint 3: pushed down, enters the upper band: counted
    upper[5, 3] = True
    assert metrics.wrong_band(nominal, lower, upper) == 2
    # entering the band of the limit it is pushed toward is no wrong way
    assert metrics.wrong_band(nominal[:, [0]], upper[:, [0]], lower[:, [0]]) == 0


def _stepped_torque(t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """1 N·m on every joint from 10 ms, 2 N·m from 20 ms, 0 from 30 ms."""
    level = 1.0 if 0.01 <= t < 0.02 else 2.0 if 0.02 <= t < 0.03 else 0.0
    return np.full(3, level)


def test_rate_metrics_of_a_run_with_known_jumps(planar3) -> None:
    # three jumps of 1 N·m against a rate of 100 N·m/s (0.1 N·m per period), no clamp: the
    # actuator counts three periods too fast, the largest step is 1 N·m, 10 times R·dt
    actuator = js.Actuator(torque_rate=100.0, limit_rate=False)
    traj = js.simulate(planar3, _stepped_torque, planar3.neutral(), duration=0.05, actuator=actuator,
                       actuator_initial=np.zeros(3))  # fmt: skip
    band = np.full(planar3.nv, 1e-3)
    m = metrics.rollout_metrics(traj, planar3, band, actuator.rate(3), np.zeros(3))
    assert m.rate_excess_steps == 3
    assert m.max_torque_step == pytest.approx(2.0)  # 2 → 0 at 30 ms
    assert m.torque_step_ratio == pytest.approx(20.0)
    bare = metrics.rollout_metrics(js.simulate(planar3, _stepped_torque, planar3.neutral(), duration=0.05),
                                   planar3, band)  # fmt: skip
    assert bare.rate_excess_steps == -1 and math.isnan(bare.torque_step_ratio)
    agg = metrics.aggregate([m, bare, m])
    assert agg["rate_excess_steps"] == 6 and agg["torque_step_ratio"] == pytest.approx(20.0)


# ---------------------------------------------------------------------------- the soak
def test_the_rate_fault_is_drawn_apart_from_the_others() -> None:
    drawn = [soak.draw_rollout("panda", s, rate_limited=0.3) for s in range(200)]
    plain = [soak.draw_rollout("panda", s) for s in range(200)]
    for d, p in zip(drawn, plain, strict=True):
        assert replace(d, rate_limited=False, cutoff=None) == p
        assert not p.rate_limited and p.cutoff is None
    rated = [d for d in drawn if d.rate_limited]
    assert 30 <= len(rated) <= 90  # 60 expected
    assert {d.cutoff for d in rated} == {None, soak.RATE_CUTOFF}
    # a larger share draws the fault on a superset of the rollouts
    more = {s for s in range(200) if soak.draw_rollout("panda", s, rate_limited=0.6).rate_limited}
    assert {d.seed for d in rated} < more
    with pytest.raises(js.ConfigurationError, match="probability"):
        soak.draw_rollout("panda", 0, rate_limited=1.5)


def test_a_rollout_without_the_fault_replays_as_before() -> None:
    seed = next(s for s in range(50) if not soak.draw_rollout("panda", s, rate_limited=0.5).rate_limited)
    assert asdict(soak.run_rollout("panda", seed, rate_limited=0.5)) == asdict(soak.run_rollout("panda", seed))


def _rated_seed(controller: str, cutoff: float | None) -> int:
    return next(
        s
        for s in range(500)
        if (ro := soak.draw_rollout("panda", s, rate_limited=1.0)).controller == controller and ro.cutoff == cutoff
    )


@pytest.mark.parametrize("cutoff", [None, soak.RATE_CUTOFF])
def test_a_rate_limited_rollout_replays_and_the_told_shield_keeps_to_the_rate(cutoff: float | None) -> None:
    seed = _rated_seed("bangbang", cutoff)
    res = soak.run_rollout("panda", seed, rate_limited=1.0)
    assert res.rollout.rate_limited and res.rollout.cutoff == cutoff and res.finite
    assert res.violation_depth == 0.0 and res.rate_excess_steps == 0
    assert 0.5 < res.torque_step_ratio <= 1.0 + 1e-9  # bang-bang asks for more: the shield is at its rate
    assert asdict(soak.run_rollout("panda", seed, rate_limited=1.0)) == asdict(res)
    # the shield that is not told runs behind the same clamp and asks for jumps it cannot have
    untold = soak.run_rollout("panda", seed, shield_kind="default", rate_limited=1.0)
    assert untold.rate_excess_steps > 0 and untold.torque_step_ratio > 1.0


def test_behind_a_delay_and_the_filter_the_soak_counts_each_period_the_first_command_is_in_flight() -> None:
    # with a period of delay the shield's history after its first call is the filter's output a
    # period on: counted against the torque at the start as one step, it looked 1.6 R·dt
    seed = next(
        s
        for s in range(500)
        if (ro := soak.draw_rollout("panda", s, rate_limited=1.0)).delay == 1
        and ro.cutoff is not None
        and ro.controller == "bangbang"
    )
    res = soak.run_rollout("panda", seed, rate_limited=1.0)
    assert res.rate_excess_steps == 0
    assert 0.5 < res.torque_step_ratio <= 1.0 + 1e-9


def test_soak_command_line_replays_a_rate_limited_rollout(capsys) -> None:
    seed = _rated_seed("gravity", None)
    assert soak.main(["--robots", "panda", "--replay", str(seed), "--rate-limited", "1"]) == 0
    out = capsys.readouterr().out
    assert "'rate_limited': True" in out and "'rate_excess_steps': 0" in out
