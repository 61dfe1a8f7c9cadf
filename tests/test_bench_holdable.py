"""The holdable check: a brake-and-return law in the shield's place, judged as the soak judges it."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import jointshield as js
from jointshield.bench.holdable import GAINS, BrakeAndReturn, holdable, main
from jointshield.bench.soak import run_rollout


def test_the_law_is_computed_torque_toward_the_inset_range() -> None:
    """Against Pinocchio's inverse dynamics, M a + g = rnea(q, 0, a), on an arm with continuous
    joints; a joint inside the inset is pulled back, one beyond a limit too.
    """
    robot = js.Robot.from_example("kinova")  # nq 9, nv 6
    model, data = robot.model, robot.model.createData()
    lim = robot.limited
    law = BrakeAndReturn(robot, kd=7.0, kp=30.0, inset=0.1)
    rng = np.random.default_rng(0)
    effort = np.where(robot.effort_limit > 0.0, robot.effort_limit, np.inf)
    for k in range(4):
        q = robot.random_configuration(rng)
        i = np.flatnonzero(lim)[k % lim.sum()]
        q[robot.q_index[i]] = robot.lower[i] + (0.02 if k % 2 else -0.03)  # in the inset, or beyond
        v = rng.uniform(-1.0, 1.0, robot.nv)
        q_in, v_in = q.copy(), v.copy()
        acc = -7.0 * v
        ql = q[robot.q_index[lim]]
        acc[lim] += 30.0 * (np.clip(ql, robot.lower[lim] + 0.1, robot.upper[lim] - 0.1) - ql)
        assert acc[i] > -7.0 * v[i] + 1.0  # the pull back is in it
        expected = np.clip(pin.rnea(model, data, q, np.zeros(robot.nv), acc), -effort, effort)
        np.testing.assert_allclose(law(0.0, q, v), expected, rtol=1e-12, atol=1e-9)
        np.testing.assert_array_equal(q, q_in)
        np.testing.assert_array_equal(v, v_in)
    with pytest.raises(js.ConfigurationError, match="kd, kp and inset"):
        BrakeAndReturn(robot, kd=-1.0, kp=0.0, inset=0.0)


@pytest.mark.slow
def test_the_law_runs_the_soak_rollout_and_is_judged_as_the_shield() -> None:
    shield = run_rollout("ur5", 120000, rate_limited=1.0)
    held, ran_away = holdable("ur5", 120000, gains=[(20.0, 100.0, 0.05), (0.0, 400.0, 0.05)])
    # the same drawn rollout, the same length
    assert held.result.rollout == shield.rollout == ran_away.result.rollout
    assert held.holds and held.result.violation_depth == 0.0 and held.result.start_excursion == 0.0
    # the judge can tell: a stiff law without damping crosses on the same start
    assert not ran_away.holds and ran_away.result.violation_depth > 0.0
    # behind the same clamp: the rate the actuator counts as exceeded is the law's own
    assert held.result.rate_excess_steps > 0 and shield.rate_excess_steps == 0


@pytest.mark.slow
def test_main_prints_the_shield_and_every_gain(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--robot", "ur5", "--seed", "120000", "--jobs", "2"]) == 0
    out = capsys.readouterr().out
    rows = [line for line in out.splitlines() if line.startswith("| shield") or line.startswith("| brake")]
    assert len(rows) == 1 + len(GAINS)
    assert "gains hold every limit without a start excursion; the shield holds" in out
