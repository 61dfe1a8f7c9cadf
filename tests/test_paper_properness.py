"""Properness measured: the bounded arcsin map lets the joint reach its limit in finite time; atanh and log do not."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp

from jointshield import paper
from jointshield.barriers import Arcsin, Atanh, Log
from jointshield.general import GeneralShield
from jointshield.maps import StripBarrier

V0 = 1.0  # initial speed towards the upper limit [m/s]


def shield(barrier):
    return GeneralShield(paper.point_mass(), [StripBarrier(2, 1, -1.0, 1.0, barrier, name=type(barrier).__name__)])


def coast(barrier, duration, push=0.0, eps=1e-10):
    """Coast (or push with a constant nominal force) from y = 0 at speed V0 towards y = 1."""
    sh = shield(barrier)

    def rhs(t, x):
        return np.concatenate([x[2:], sh.acceleration(x[:2], x[2:], u_nom=[0.0, push])])

    def edge(t, x):
        return 1.0 - eps - x[1]

    edge.terminal = True
    sol = solve_ivp(
        rhs, (0, duration), [0.0, 0.0, 0.0, V0], method="DOP853", rtol=1e-11, atol=1e-13, events=edge, dense_output=True
    )
    reached = sol.t_events[0][0] if sol.t_events[0].size else None
    ts = np.linspace(0, sol.t[-1], 400)
    ys = sol.sol(ts)
    u = np.array([sh.control(y[:2], y[2:], u_nom=[0.0, push]) for y in ys.T])
    return reached, sol.y[:, -1], u


def arcsin_time_to_limit(e):
    """t = ∫0^1 dy / y'(y) with (1 + 1/(1 - y²)) y'² = 2e (energy of the complete system)."""
    return quad(lambda y: np.sqrt((2 - y * y) / (2 * e * (1 - y * y))), 0.0, 1.0, limit=200)[0]


def test_arcsin_reaches_the_limit_in_finite_time_with_zero_speed_and_bounded_torque():
    e = 0.5 * (1 + 1) * V0**2  # f'(0)^2 = 1 for arcsin on (-1, 1)
    t_ref = arcsin_time_to_limit(e)
    reached, state, u = coast(Arcsin(), 10.0)
    assert reached is not None and abs(reached - t_ref) < 1e-4
    assert abs(state[3]) < 1e-4  # arrives with (almost) zero speed: y' ~ sqrt(1 - y)
    # the shield's input stays bounded: y'' = -2 e y / (2 - y²)² -> -2e at the limit
    assert np.isclose(np.max(np.abs(u)), 2 * e, rtol=1e-3) and np.isclose(u[-1, 1], -2 * e, rtol=1e-3)


@pytest.mark.parametrize("barrier", [Atanh(), Log()], ids=["atanh", "log"])
def test_proper_maps_never_reach_the_limit(barrier):
    reached, state, u = coast(barrier, 8.0)
    assert reached is None
    gap = 1.0 - state[1]
    assert 1e-12 < gap < 1e-3  # it approaches the limit (exponentially) but stays inside
    assert np.max(np.abs(u)) < 2.0


@pytest.mark.parametrize(
    "barrier,proper", [(Arcsin(), False), (Atanh(), True), (Log(), True)], ids=["arcsin", "atanh", "log"]
)
def test_a_constant_push_into_the_limit(barrier, proper):
    """A nominal force of 1 N into the limit: the complete energy grows only by its work (≤ 1 J here)."""
    reached, state, _ = coast(barrier, 5.0, push=1.0, eps=1e-12)
    assert (reached is None) == proper
    if proper:
        assert state[1] < 1.0
