"""Theorems teo1 and teo-principal, the Section-3 blow-up, Remark remark-1, the disk obstacle's two laws
and the cart-pole's stability threshold, each against a closed form or an independent derivation.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp

from jointshield import paper
from jointshield.errors import ConfigurationError
from jointshield.general import GeneralShield

sp = pytest.importorskip("sympy")

rng = np.random.default_rng(1616)
G = 9.81


def integrate(shield, q0, v0, duration, events=None, **kw):
    n = shield.nv

    def rhs(t, x):
        return np.concatenate([x[n:], shield.acceleration(x[:n], x[n:])])

    opts = dict(method="DOP853", rtol=1e-11, atol=1e-13)
    opts.update(kw)
    return solve_ivp(rhs, (0.0, duration), np.concatenate([q0, v0]).astype(float), events=events, **opts)


# ---------------------------------------------------------------------------- Theorem teo1
def euclid(q):
    return np.eye(2)


def deuclid(q):
    return np.zeros((2, 2, 2))


def poincare(q):
    return np.eye(2) / q[1] ** 2


def dpoincare(q):
    d = np.zeros((2, 2, 2))
    d[1] = -2.0 * np.eye(2) / q[1] ** 3
    return d


def test_metric_sum_refuses_weights_outside_teo1():
    for s, t in ((0.0, 1.0), (-1.0, 1.0), (1.0, -0.5), (np.nan, 1.0)):
        with pytest.raises(ConfigurationError, match="teo1"):
            paper.metric_sum(s, (poincare, dpoincare), t, (euclid, deuclid))


@pytest.mark.parametrize("s,t", [(2e-4, 1.0), (1.0, 0.0), (0.3, 2.0)])
def test_teo1_vertical_geodesic_takes_infinite_time_to_the_boundary(s, t):
    """s g_Poi + t g_eucl on y > 0: the vertical geodesic from y = 1 reaches y at
    T(y) = (F(1) - F(y)) / |v0| sqrt(lambda(1)), F(y) = sqrt(s + t y²) - sqrt(s) ln((sqrt(s) + sqrt(s + t y²)) / y),
    which grows without bound as y -> 0 (complete); the integration follows it."""
    metric, derivative = paper.metric_sum(s, (poincare, dpoincare), t, (euclid, deuclid))
    shield = GeneralShield(paper.point_mass(), metric=metric, metric_derivative=derivative)
    v0 = 1.0
    duration = min(6.0, 300.0 / (v0 * np.sqrt((s + t) / s)))  # y falls like exp(-v0 sqrt((s+t)/s) t): keep y > 1e-130
    sol = integrate(shield, [0.0, 1.0], [0.0, -v0], duration, atol=1e-300, t_eval=np.linspace(0, duration, 61))
    assert sol.status == 0
    big_f = lambda y: np.sqrt(s + t * y * y) - np.sqrt(s) * np.log((np.sqrt(s) + np.sqrt(s + t * y * y)) / y)  # noqa: E731
    times = (big_f(1.0) - big_f(sol.y[1])) / (v0 * np.sqrt(s + t))
    assert np.allclose(times, sol.t, rtol=1e-7, atol=1e-7)
    assert np.all(sol.y[1] > 0.0) and np.all(np.abs(sol.y[0]) < 1e-12)
    # the closed form of the distance to the boundary diverges: no finite time reaches y = 0
    assert big_f(1.0) - big_f(1e-300) > np.sqrt(s) * 600


def test_poincare_lagrangian_violates_teo1_and_reaches_its_singular_line():
    """L_P has the Euclidean part with t = -1: lambda = 2/(kappa y²) - 1 vanishes at y* = a = sqrt(2/kappa).
    With lambda y'² conserved, a vertical start from y = 1, y' = -0.5 reaches y at
    T(y) = 2 (H(1) - H(y)) / sqrt(1 - a²), H(y) = sqrt(y² - a²) - a arccos(a / y): y* at a finite time."""
    kappa = 1e4
    a = np.sqrt(2.0 / kappa)
    shield = paper.poincare_half_plane(kappa)
    big_h = lambda y: np.sqrt(y * y - a * a) - a * np.arccos(a / y)  # noqa: E731
    t_of = lambda y: 2.0 * (big_h(1.0) - big_h(y)) / np.sqrt(1.0 - a * a)  # noqa: E731
    for gap in (1e-3, 1e-6):

        def near(t, x, gap=gap):
            return x[1] - a * (1 + gap)

        near.terminal = True
        sol = integrate(shield, [0.0, 1.0], [0.0, -0.5], 5.0, events=near)
        assert sol.t_events[0].size == 1
        assert abs(sol.t_events[0][0] - t_of(a * (1 + gap))) < 1e-7
    assert abs(sol.y_events[0][0][3]) > 1e2  # the speed grows without bound as y -> y*
    assert t_of(a) < 2.0  # reached at a finite time


# ---------------------------------------------------------------------------- Section 3 and teo-principal
@pytest.mark.parametrize("eps", [0.5, 1.0, 2.0])
def test_blow_up_time_closed_form(eps):
    ref = quad(lambda s: 1.0 / np.sqrt(s ** (2 + 2 * eps) - 1.0), 1.0, np.inf, limit=400)[0]
    assert np.isclose(paper.blow_up_time(eps), ref, rtol=1e-8)


def test_incomplete_system_blows_up_at_the_closed_form_time():
    eps, big = 1.0, 1e6

    def escape(t, x):
        return x[0] - big

    escape.terminal = True
    sol = integrate(paper.blow_up(eps), [1.0], [0.0], 10.0, events=escape)
    tail = big**-eps / eps  # int_X^inf s^-(1+eps) ds; the rest is O(X^-(3 + 3 eps))
    assert sol.t_events[0].size == 1
    assert abs(sol.t_events[0][0] - (paper.blow_up_time(eps) - tail)) < 1e-7
    x, xd = sol.y[0], sol.y[1]
    # the energy is 1/2 x'^2 - 1/2 x^(2(1+eps)) = -1/2 (the paper prints + 1/2 x^(2(1+eps)) = 1/2)
    assert np.allclose(xd**2 + 1.0, x ** (2 + 2 * eps), rtol=1e-8, atol=1e-10)  # relative: x reaches 1e6
    assert np.max(np.abs(0.5 * xd**2 + 0.5 * x ** (2 + 2 * eps) - 0.5)) > 1.0


def test_completed_metric_restores_existence():
    """g~ = 1 + f'² with the proper f = (1 + x²)^((1+eps)/2): the solution exists past the blow-up time;
    the time to reach x is the integral of sqrt(g~)/sqrt(x^(2+2 eps) - 1), which diverges like ln x."""
    eps = 1.0
    shield = paper.blow_up(eps, complete=True)
    fmap = next(iter(shield.maps))
    gt = lambda s: 1.0 + fmap.gradient(np.array([s]))[0] ** 2  # noqa: E731
    t_end = 3.0 * paper.blow_up_time(eps)
    sol = integrate(shield, [1.0], [0.0], t_end, t_eval=np.linspace(0.5, t_end, 12), rtol=1e-12, atol=1e-14)
    assert sol.status == 0 and np.all(np.isfinite(sol.y))
    for t, x in zip(sol.t, sol.y[0], strict=True):
        assert np.isclose(quad(lambda s: np.sqrt(gt(s) / (s**4 - 1.0)), 1.0, x, limit=200)[0], t, rtol=1e-6)
    e = np.array([shield.energy(y[:1], y[1:]) for y in sol.y.T])
    assert np.allclose(e, -0.5, rtol=1e-8)
    # the hypothesis of teo-principal: V(x) >= V0(d(x, 0)), V0(d) = -(d + 1)²/2 positively complete
    for x in (0.5, 2.0, 10.0, 100.0):
        d = quad(lambda s: np.sqrt(gt(s)), 0.0, x)[0]
        assert -0.5 * x**4 >= -0.5 * (d + 1.0) ** 2
    assert quad(lambda s: 1.0 / np.sqrt(1.0 + 0.5 * (s + 1) ** 2), 0, 1e8)[0] > 10.0  # int ds/sqrt(e - V0) grows


# ---------------------------------------------------------------------------- Remark remark-1
def lambdified(expr, order):
    """``expr`` of the sympy symbols ``order`` = (q..., v...) as a function ``(q, v) -> float``."""
    fn = sp.lambdify(order, expr)
    return lambda q, v: float(fn(*q, *v))


def test_remark_1_equals_the_general_shield():
    for shield, sample in (
        (paper.case_a(), lambda: (np.array([rng.uniform(-0.9, 0.9), rng.uniform(-3, 3)]), rng.normal(size=2))),
        (paper.landing(), lambda: (np.array([rng.normal(), rng.uniform(0.1, 3.0)]), rng.normal(size=2))),
    ):
        base, extra = paper.PlantLagrangian(shield.plant), paper.BarrierLagrangian(shield.maps, shield.nv)
        for _ in range(20):
            q, v = sample()
            res = paper.covariant_force(base, extra, q, v)
            st = shield.evaluate(q, v)
            assert np.allclose(res.a, st.a, rtol=1e-9, atol=1e-9)
            assert np.allclose(res.force, shield.plant.actuation(q) @ st.u, rtol=1e-9, atol=1e-9)


def test_remark_1_numeric_lagrangians_give_the_shaped_case_b():
    """L = L_o, L~ = (controlled-Lagrangian terms) + the barrier, both as plain functions: the force is
    the library's B u on case b)."""
    c = paper.cartpole_constants()
    kappa, kb, r = 1.2, 0.1, 1.0
    s, ph, sd, phd = sp.symbols("s phi sd phid", real=True)
    lo = sp.Rational(1, 2) * (c.alpha * phd**2 + 2 * c.beta * sp.cos(ph) * phd * sd + c.gamma * sd**2) + c.D * sp.cos(
        ph
    )
    z = s + kappa * c.beta / c.gamma * sp.sin(ph)
    zdot = sd + kappa * c.beta / c.gamma * sp.cos(ph) * phd
    extra = (
        sp.Rational(1, 2) * kappa * (kappa + 1) * c.beta**2 / c.gamma * sp.cos(ph) ** 2 * phd**2
        + kappa * c.beta * sp.cos(ph) * phd * sd
        + sp.Rational(1, 2) * (kb / sp.sqrt(r**2 - z**2)) ** 2 * zdot**2
    )
    order = (s, ph, sd, phd)
    base = paper.NumericLagrangian(lambdified(lo, order), 2)
    tilde = paper.NumericLagrangian(lambdified(extra, order), 2)
    shield = paper.case_b(kappa, kb, r)
    for _ in range(15):
        q, v = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.25, 0.25)]), rng.normal(size=2)
        res = paper.covariant_force(base, tilde, q, v)
        st = shield.evaluate(q, v)
        assert np.allclose(res.a, st.a, rtol=1e-5, atol=1e-5)
        assert np.allclose(res.force, shield.plant.actuation(q) @ st.u, rtol=1e-5, atol=1e-5)


def test_remark_1_printed_derivatives_and_lagrangian():
    """The remark prints d²L/dqd^i dqd^k qd^k where Euler-Lagrange needs d²L/dqd^i dq^k qd^k, and
    L~ = df⊗df where teore's L_f has (1/2)(df·qd)²."""
    x, y, xd, yd = sp.symbols("x y xd yd", real=True)
    q, qd = [x, y], [xd, yd]
    lag = sp.Rational(1, 2) * (xd**2 + yd**2) - G * y
    fdot = yd / y  # df·qd, f = ln y
    printed_law = lambda yy, ydd: (G * yy + ydd**2) / (yy**3 + yy)  # noqa: E731
    for tilde, agrees in ((fdot**2 / 2, True), (fdot**2, False)):
        big = lag + tilde
        w = sp.Matrix([[sp.diff(big, a, b) for b in qd] for a in qd])
        dq = sp.Matrix([sp.diff(big, c) for c in q])
        mixed = sp.Matrix([sum(sp.diff(big, qd[i], q[k]) * qd[k] for k in range(2)) for i in range(2)])
        hess_v = sp.Matrix([sum(sp.diff(big, qd[i], qd[k]) * qd[k] for k in range(2)) for i in range(2)])
        correct = sp.lambdify((x, y, xd, yd), list(-w.LUsolve(mixed - dq)))
        as_printed = sp.lambdify((x, y, xd, yd), list(-w.LUsolve(hess_v - dq)))
        base = paper.PlantLagrangian(paper.landing().plant)
        num = paper.NumericLagrangian(lambdified(tilde, (x, y, xd, yd)), 2)
        for _ in range(10):
            qq, vv = np.array([rng.normal(), rng.uniform(0.2, 2.0)]), rng.normal(size=2)
            res = paper.covariant_force(base, num, qq, vv)
            assert np.allclose(res.a, correct(*qq, *vv), rtol=1e-5, atol=1e-6)
            assert not np.allclose(as_printed(*qq, *vv), correct(*qq, *vv), rtol=1e-3)
            assert np.isclose(res.force[1], printed_law(qq[1], vv[1]), rtol=1e-5) == agrees


def test_remark_1_refuses_a_singular_lagrangian():
    base = paper.NumericLagrangian(lambda q, v: 0.5 * v[0] ** 2, 2)
    with pytest.raises(ConfigurationError, match="regular"):
        paper.covariant_force(base, paper.NumericLagrangian(lambda q, v: 0.0, 2), [0.0, 0.0], [1.0, 0.0])


# ---------------------------------------------------------------------------- disk obstacle
Q0, V0 = np.array([-2.0, 0.2]), np.array([1.0, 0.53])


def disk_constants(weight):
    """E and the angular momentum L of the caption's start for the metric I + w df⊗df."""
    r2 = float(Q0 @ Q0)
    fdot = 2 * float(Q0 @ V0) / (r2 - 1)
    e = 0.5 * float(V0 @ V0) + 0.5 * weight * fdot**2
    return e, float(Q0[0] * V0[1] - Q0[1] * V0[0])


def test_disk_obstacle_stated_lagrangian_captures_the_orbit():
    """The force q u is radial: L is conserved. With E > L²/2 there is no radial turning point outside
    the disk: r -> 1 with ln(r - 1) falling at the rate sqrt(2E - L²)."""
    shield = paper.disk_obstacle()
    e, ang = disk_constants(1.0)
    assert 2 * e > ang**2
    sol = integrate(shield, Q0, V0, 8.0, t_eval=np.linspace(0, 8.0, 161), rtol=1e-10, atol=1e-12)
    assert sol.status == 0
    q, v = sol.y[:2].T, sol.y[2:].T
    gap = np.hypot(q[:, 0], q[:, 1]) - 1.0
    assert np.all(gap > 0.0) and np.all(np.diff(gap[sol.t > 2.0]) < 0.0)  # monotone approach, no turn
    assert np.allclose(q[:, 0] * v[:, 1] - q[:, 1] * v[:, 0], ang, rtol=1e-8)
    late = sol.t > 5.0
    slope = np.polyfit(sol.t[late], np.log(gap[late]), 1)[0]
    assert np.isclose(slope, -np.sqrt(2 * e - ang**2), rtol=2e-3)


def test_disk_obstacle_printed_law_flies_by_at_the_closed_form_distance():
    """The printed law is that of I + (1/30) df⊗df: E < L²/2, so the orbit turns at r = |L| / sqrt(2E)."""
    shield = paper.disk_obstacle(weight=1 / 30)
    e, ang = disk_constants(1 / 30)
    assert 2 * e < ang**2
    sol = integrate(shield, Q0, V0, 10.0, dense_output=True)
    ts = np.linspace(0, 10.0, 20001)
    r = np.hypot(*sol.sol(ts)[:2])
    k = int(np.argmin(r))
    assert 0 < k < ts.size - 1 and r[-1] > 2.0  # a fly-by: it comes back out
    assert np.isclose(r[k], abs(ang) / np.sqrt(2 * e), rtol=1e-6)


def test_disk_obstacle_close_to_the_rim_is_not_refused():
    """Near r = 1 the barrier terms grow like 1/(r - 1)² and cancel; the range(B) check is relative to
    them. The input is the closed form u = 4(...)/((r² - 1)(r² + 1)²) of Theorem teore."""
    shield = paper.disk_obstacle()
    for gap in (1e-2, 1e-3, 1e-4, 1e-5):
        th = rng.uniform(0, 2 * np.pi)
        q = (1 + gap) * np.array([np.cos(th), np.sin(th)])
        v = 1.26 * np.array([-np.sin(th), np.cos(th)]) - gap * np.array([np.cos(th), np.sin(th)])
        st = shield.evaluate(q, v)
        (x, y), (xd, yd), r2 = q, v, float(q @ q)
        num = 4 * (4 * x * y * xd * yd - y**2 * xd**2 + x**2 * xd**2 + xd**2 - x**2 * yd**2 + y**2 * yd**2 + yd**2)
        assert np.isclose(st.u[0], num / ((r2 - 1) * (r2 + 1) ** 2), rtol=1e-6)
        assert np.allclose(st.a, q * st.u[0], rtol=1e-6, atol=1e-6)


def test_disk_obstacle_weight_is_validated():
    for w in (0.0, -1.0, np.inf):
        with pytest.raises(ConfigurationError, match="weight"):
            paper.disk_obstacle(weight=w)


# ---------------------------------------------------------------------------- cart-pole threshold
def linearisation(shield, h=1e-6):
    def field(x):
        return np.concatenate([x[2:], shield.acceleration(x[:2], x[2:])])

    return np.column_stack([(field(h * e) - field(-h * e)) / (2 * h) for e in np.eye(4)])


def test_cartpole_upright_stability_threshold_is_kappa_above_M_over_m():
    """|g-bar(0)| = m l²(M - kappa m): the upright state of case b) is a centre iff kappa > M/m."""
    robot = paper.cartpole()
    model = robot.model
    masses = [model.inertias[model.getJointId(n)].mass for n in ("cart", "pole")]
    ratio = masses[0] / masses[1]
    c = paper.cartpole_constants()
    for kappa in (0.95 * ratio, 1.05 * ratio, 0.5):
        shield = paper.case_b(kappa, 0.0)
        det = np.linalg.det(shield.target_metric(np.zeros(2)))
        assert np.isclose(det, c.alpha * (masses[0] - kappa * masses[1]), rtol=1e-9)
        ev = np.linalg.eigvals(linearisation(shield))
        assert (np.max(ev.real) < 1e-6) == (kappa > ratio)
    assert ratio < 1.0 + 0.5  # kappa = 0.5 meets M/m < 1 + kappa, yet is unstable (checked above)


def test_case_b_damped_is_unstable_for_every_nonzero_kd():
    """A(kd) is affine in kd: char poly p(p³ + a2 p² + a1 p + a0) with a2 = c2 kd, a0 = c0 kd and
    c0 c2 < 0, so one of a2, a0 is negative for any kd != 0 (and a0 != 0: no root on the axis)."""
    kappa, k = 1.2, None
    c = paper.cartpole_constants()
    k = kappa * c.beta / c.gamma
    for kb in (0.0, 0.1):
        shield = paper.case_b(kappa, kb, 1.0)

        def lin(kd, shield=shield):
            def field(x):
                w = np.array([-kd * (x[2] + k * np.cos(x[1]) * x[3])])
                return np.concatenate([x[2:], shield.acceleration(x[:2], x[2:], w=w)])

            h = 1e-6
            return np.column_stack([(field(h * e) - field(-h * e)) / (2 * h) for e in np.eye(4)])

        a0_, a1_ = lin(0.0), lin(1.0) - lin(0.0)
        assert np.allclose(lin(-2.7), a0_ - 2.7 * a1_, atol=1e-6)
        kd = sp.Symbol("kd", real=True)
        p = sp.Symbol("p")
        mat = sp.Matrix(a0_.tolist()) + kd * sp.Matrix(a1_.tolist())
        coeffs = sp.Poly(sp.expand(mat.charpoly(p).as_expr() / p), p).all_coeffs()
        a2, a0 = sp.Poly(coeffs[1], kd), sp.Poly(coeffs[3], kd)
        c2 = float(a2.coeff_monomial(kd))
        c0 = float(a0.coeff_monomial(kd))
        assert abs(float(a2.coeff_monomial(1))) < 1e-6 and abs(float(a0.coeff_monomial(1))) < 1e-6
        assert c0 * c2 < 0.0
