"""The long runs behind docs/paper-errata.md, each against an independent integration.

The library's closed loop (:class:`jointshield.GeneralShield` on ``robots/cartpole.urdf``) and the
Euler–Lagrange equations of the paper's complete Lagrangian (derived here with sympy, integrated
with scipy) must give the same events and energies.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from jointshield import paper

sp = pytest.importorskip("sympy")

pytestmark = pytest.mark.slow

C = paper.cartpole_constants()
AL, BE, GA, D = C.alpha, C.beta, C.gamma, C.D
s_, ph, sd, phd = sp.symbols("s phi sd phid", real=True)
Q, QD = [s_, ph], [sd, phd]  # Pinocchio's order
LO = sp.Rational(1, 2) * (AL * phd**2 + 2 * BE * sp.cos(ph) * phd * sd + GA * sd**2) + D * sp.cos(ph)
KAPPA, R = 1.2, 1.0
K = KAPPA * BE / GA
Q0, V0 = [0.0, 0.25], [0.03, 0.0]
OPTS = dict(method="DOP853", rtol=1e-10, atol=1e-12)


class Model:
    """Euler–Lagrange of ``lagrangian`` (sympy), with its metric W, energy and the fields Y = M_o⁻¹ e_s."""

    def __init__(self, lagrangian):
        w = sp.Matrix([[sp.diff(lagrangian, a, b) for b in QD] for a in QD])
        pot = -lagrangian.subs({sd: 0, phd: 0})
        bias = sp.Matrix(
            [
                sum(sp.diff(lagrangian, QD[i], Q[k]) * QD[k] for k in range(2)) - sp.diff(lagrangian, Q[i])
                for i in range(2)
            ]
        )
        mo = sp.Matrix([[sp.diff(LO, a, b) for b in QD] for a in QD])
        y = mo.LUsolve(sp.Matrix([1, 0]))
        vel = sp.Matrix(QD)
        args = (s_, ph, sd, phd)
        self.accel = sp.lambdify(args, list(-w.LUsolve(bias)))
        self.y = sp.lambdify(args, list(y))
        self.passive = sp.lambdify(args, (y.T * w * vel)[0])
        self.energy = sp.lambdify(args, (vel.T * w * vel)[0] / 2 + pot)
        self.det = sp.lambdify(args, w.det())

    def run(self, duration, w=None, stop=None):
        def rhs(t, x):
            a = np.array(self.accel(*x), float)
            if w is not None:
                a = a + np.array(self.y(*x), float) * w(self, x)
            return np.concatenate([x[2:], a])

        events = None
        if stop is not None:
            stop.terminal = True
            events = [stop]
        return solve_ivp(rhs, (0, duration), np.array(Q0 + V0, float), events=events, **OPTS)


def library_run(shield, duration, w=None, stop=None, q0=Q0):
    def rhs(t, x):
        ww = None if w is None else w(x)
        return np.concatenate([x[2:], shield.acceleration(x[:2], x[2:], w=ww)])

    events = None
    if stop is not None:
        stop.terminal = True
        events = [stop]
    return solve_ivp(rhs, (0, duration), np.array(list(q0) + V0, float), events=events, **OPTS)


def case_b_lagrangian(kb):
    lbar = (
        LO
        + sp.Rational(1, 2) * KAPPA * (KAPPA + 1) * BE**2 / GA * sp.cos(ph) ** 2 * phd**2
        + KAPPA * BE * sp.cos(ph) * phd * sd
    )
    z = s_ + K * sp.sin(ph)
    zdot = sd + K * sp.cos(ph) * phd
    return lbar + sp.Rational(1, 2) * kb**2 / (R**2 - z**2) * zdot**2


def test_case_a_arcsin_cart_reaches_the_limit_in_finite_time():
    """Conservative case a): f = arcsin s is not proper, and the cart reaches |s| = 1 (at 33.56 s)."""
    q0 = [0.0, np.pi + 0.25]

    def edge(t, x):
        return 1.0 - 1e-9 - abs(x[0])

    lib = library_run(paper.case_a(), 40.0, stop=edge, q0=q0)
    model = Model(LO + sp.Rational(1, 2) * sd**2 / (1 - s_**2))

    def rhs(t, x):
        return np.concatenate([x[2:], np.array(model.accel(*x), float)])

    edge.terminal = True
    ref = solve_ivp(rhs, (0, 40.0), np.array(q0 + V0, float), events=[edge], **OPTS)
    assert lib.t_events[0].size == 1 and ref.t_events[0].size == 1
    assert abs(lib.t_events[0][0] - ref.t_events[0][0]) < 1e-5
    assert 20.0 < lib.t_events[0][0] < 40.0


def det_stop(det, det0):
    return lambda t, x: det(x) - 0.005 * det0


def test_case_b_constrained_run_ends_where_the_complete_metric_turns_singular():
    """kappa = 1.2, kb = 0.1, r = 1: det(g-bar + df⊗df) rises to 0 (stopped at 0.5 % of its start value,
    11.07 s) while |z| < r: the run ends in the singularity of the indefinite shaped metric, not at the
    barrier."""
    kb = 0.1
    shield = paper.case_b(KAPPA, kb, R)
    model = Model(case_b_lagrangian(kb))
    det0 = float(np.linalg.det(shield.metric(np.array(Q0))))
    assert det0 < 0.0 and np.isclose(det0, model.det(*Q0, *V0))
    lib = library_run(shield, 20.0, stop=det_stop(lambda x: np.linalg.det(shield.metric(x[:2])), det0))
    ref = model.run(20.0, stop=det_stop(lambda x: model.det(*x), det0))
    assert lib.t_events[0].size == 1 and ref.t_events[0].size == 1
    assert abs(lib.t_events[0][0] - ref.t_events[0][0]) < 1e-5
    x = lib.y_events[0][0]
    assert abs(x[0] + K * np.sin(x[1])) < 0.9 * R
    # the plant input grows without bound towards the singular set
    u = [abs(shield.control(y[:2], y[2:])[0]) for y in (lib.y[:, 0], x)]
    assert u[1] > 10 * max(u[0], 1e-3)


@pytest.mark.parametrize("kb", [0.0, 0.1])
def test_energy_level_storage_function(kb):
    """Proposition pr:diss_sg with H = (E - E*)²/2, kd = 10: H decreases; for kb = 0 the run lasts 20 s
    (E 0.969 -> 0.993), for kb = 0.1 it ends at 13.5 s where det(g-bar + df⊗df) -> 0 (completeness fails)."""
    kd, e_star = 10.0, 1.0
    shield = paper.case_b(KAPPA, kb, R)
    model = Model(case_b_lagrangian(kb))
    det0 = float(np.linalg.det(shield.metric(np.array(Q0))))
    lib = library_run(
        shield,
        20.0,
        w=lambda x: shield.energy_shaping(x[:2], x[2:], e_star, kd),
        stop=det_stop(lambda x: np.linalg.det(shield.metric(x[:2])), det0),
    )
    ref = model.run(
        20.0,
        w=lambda m, x: -kd * (m.energy(*x) - e_star) * m.passive(*x),
        stop=det_stop(lambda x: model.det(*x), det0),
    )
    assert lib.status == ref.status and lib.t_events[0].size == ref.t_events[0].size == (1 if kb else 0)
    assert abs(lib.t[-1] - ref.t[-1]) < 1e-5
    e_lib = np.array([shield.energy(x[:2], x[2:]) for x in lib.y.T])
    e_ref = np.array([model.energy(*x) for x in ref.y.T])
    assert abs(e_lib[-1] - e_ref[-1]) < 1e-6 and abs(e_lib[0] - e_ref[0]) < 1e-12
    h = 0.5 * (e_lib - e_star) ** 2
    assert np.all(np.diff(h) < 1e-12)
    assert abs(e_lib[-1] - e_star) < 0.5 * abs(e_lib[0] - e_star)
    if kb:
        assert lib.t[-1] < 20.0


def test_printed_energy_level_law_drives_the_energy_away():
    """The printed u_dis = -kd (E - E*)(s' + kappa beta/gamma cos(phi) phi') has the sign of the
    Proposition's law times |g_o| / |g-bar| < 0: E leaves E* and the run hits the singular set."""
    kd, e_star = 10.0, 1.0
    shield = paper.case_b(KAPPA, 0.0, R)
    model = Model(case_b_lagrangian(0.0))
    det0 = float(np.linalg.det(shield.metric(np.array(Q0))))

    def printed(x):
        return np.array([-kd * (shield.energy(x[:2], x[2:]) - e_star) * (x[2] + K * np.cos(x[1]) * x[3])])

    lib = library_run(shield, 5.0, w=printed, stop=det_stop(lambda x: np.linalg.det(shield.metric(x[:2])), det0))
    ref = model.run(
        5.0,
        w=lambda m, x: -kd * (m.energy(*x) - e_star) * (x[2] + K * np.cos(x[1]) * x[3]),
        stop=det_stop(lambda x: model.det(*x), det0),
    )
    assert lib.t_events[0].size == 1 and abs(lib.t_events[0][0] - ref.t_events[0][0]) < 1e-5
    e = [shield.energy(x[:2], x[2:]) for x in (lib.y[:, 0], lib.y_events[0][0])]
    assert abs(e[1] - e_star) > abs(e[0] - e_star)
