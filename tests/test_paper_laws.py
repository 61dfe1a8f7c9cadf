"""Every control law the paper prints, against the general machinery and an independent sympy derivation.

For each example three things are computed at many random states:

* ``ours``: :class:`jointshield.GeneralShield` on the Pinocchio model (numerical, dense path);
* ``el``: the Euler–Lagrange equations of the Lagrangian the paper states, derived with sympy;
* ``printed``: the closed form printed in the paper.

``ours == el`` always (the machinery is right); ``printed == el`` where the paper is right, and where
it is not the test pins down the discrepancy recorded in docs/paper-errata.md.
"""

from __future__ import annotations

import numpy as np
import pytest

sp = pytest.importorskip("sympy")

from jointshield import paper as P  # noqa: E402
from jointshield.maps import MovingHalfPlane  # noqa: E402

G = 9.81
N = 40
RTOL = 1e-6

t_, x, y, xd, yd = sp.symbols("t x y xd yd", real=True)
s_, ph, sd, phd = sp.symbols("s phi sd phid", real=True)


def el_accel(lagrangian, q, qd, t=None):
    """Return sympy expressions of qdd solving the Euler–Lagrange equations of ``lagrangian``."""
    n = len(q)
    w = sp.Matrix(n, n, lambda i, j: sp.diff(lagrangian, qd[i], qd[j]))
    rhs = sp.Matrix(
        [
            sp.diff(lagrangian, q[i])
            - sum(sp.diff(lagrangian, qd[i], q[j]) * qd[j] for j in range(n))
            - (sp.diff(lagrangian, qd[i], t) if t is not None else 0)
            for i in range(n)
        ]
    )
    return list(w.LUsolve(rhs))


def el_residual(lagrangian, q, qd, qdd):
    """Return d/dt dL/dqd - dL/dq as expressions of (q, qd, qdd)."""
    n = len(q)
    return [
        sum(sp.diff(lagrangian, qd[i], qd[j]) * qdd[j] + sp.diff(lagrangian, qd[i], q[j]) * qd[j] for j in range(n))
        - sp.diff(lagrangian, q[i])
        for i in range(n)
    ]


def close(a, b, rtol=RTOL):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return np.allclose(a, b, rtol=rtol, atol=rtol * max(1.0, float(np.max(np.abs(b)))))


rng = np.random.default_rng(20240611)


# ---------------------------------------------------------------------------- landing
def test_landing_law_agrees():
    lag = sp.Rational(1, 2) * (xd**2 + (1 + 1 / y**2) * yd**2) - G * y
    qdd = sp.lambdify((x, y, xd, yd), el_accel(lag, [x, y], [xd, yd]))
    shield = P.landing()
    for _ in range(N):
        q = np.array([rng.normal(), rng.uniform(0.05, 3.0)])
        v = rng.normal(size=2)
        ours = shield.control(q, v)[0]
        el = qdd(*q, *v)[1] + G
        printed = (G * q[1] + v[1] ** 2) / (q[1] ** 3 + q[1])
        assert close(ours, el) and close(printed, el)
        assert close(qdd(*q, *v)[0], 0.0)
        assert close(shield.acceleration(q, v), np.array(qdd(*q, *v), float))


def test_time_varying_floor_matches_euler_lagrange():
    floor = MovingHalfPlane(2, 1, offset=0.0, amplitude=0.2, omega=1.5)
    from jointshield.general import GeneralShield

    shield = GeneralShield(P.point_mass(vertical=True), [floor], actuation=np.array([[0.0], [1.0]]))
    c = 0.2 * sp.sin(sp.Rational(3, 2) * t_)
    fdot = (yd - sp.diff(c, t_)) / (y - c)
    lag = sp.Rational(1, 2) * (xd**2 + yd**2) + sp.Rational(1, 2) * fdot**2 - G * y
    qdd = sp.lambdify((t_, x, y, xd, yd), el_accel(lag, [x, y], [xd, yd], t=t_))
    for _ in range(N):
        tt = rng.uniform(0.0, 10.0)
        q = np.array([rng.normal(), floor.floor(tt)[0] + rng.uniform(0.05, 2.0)])
        v = rng.normal(size=2)
        assert close(shield.acceleration(q, v, t=tt), np.array(qdd(tt, *q, *v), float))


# ---------------------------------------------------------------------------- Poincaré-type
@pytest.mark.parametrize("kappa", [1e4, 50.0])
def test_poincare_half_plane_law_agrees(kappa):
    lag = (xd**2 + yd**2) / (kappa * y**2) - sp.Rational(1, 2) * (xd**2 + yd**2)
    qdd = sp.lambdify((x, y, xd, yd), el_accel(lag, [x, y], [xd, yd]))
    shield = P.poincare_half_plane(kappa)
    for _ in range(N):
        q = np.array([rng.normal(), rng.uniform(0.02, 3.0)])
        v = rng.normal(size=2)
        yy = q[1]
        den = yy * (kappa * yy**2 - 2.0)
        printed = [-4.0 * v[0] * v[1] / den, 2.0 * (v[0] ** 2 - v[1] ** 2) / den]
        el = np.array(qdd(*q, *v), float)
        assert close(shield.control(q, v), el) and close(printed, el)


@pytest.mark.parametrize("kappa", [1e4, 50.0])
def test_strip_law_agrees(kappa):
    lag = (
        (xd**2 + yd**2) / (kappa * y**2)
        + (xd**2 + yd**2) / (kappa * (y - 1) ** 2)
        - sp.Rational(1, 2) * (xd**2 + yd**2)
    )
    qdd = sp.lambdify((x, y, xd, yd), el_accel(lag, [x, y], [xd, yd]))
    shield = P.strip(kappa)
    k = kappa
    for _ in range(N):
        q = np.array([rng.normal(), rng.uniform(0.02, 0.98)])
        v = rng.normal(size=2)
        yy, (a, b) = q[1], v
        u1 = -4 * a * b * (1 / (k * yy**3) + 1 / (k * (yy - 1) ** 3)) / (-2 / (k * yy**2) - 2 / (k * (yy - 1) ** 2) + 1)
        u2 = (
            2
            * (2 * k * yy**3 - 3 * k * yy**2 + 3 * k * yy - k)
            * (a**2 - b**2)
            / ((yy - 1) * yy * (k**2 * yy**4 - 2 * k**2 * yy**3 + (k * (k - 2) - 2 * k) * yy**2 + 4 * k * yy - 2 * k))
        )
        el = np.array(qdd(*q, *v), float)
        assert close(shield.control(q, v), el) and close([u1, u2], el)


def test_square_matches_its_lagrangian():
    kappa = 1e4
    lag = (1 / kappa * (1 / y**2 + 1 / (y - 1) ** 2 + 1 / x**2 + 1 / (x - 1) ** 2) - sp.Rational(1, 2)) * (
        xd**2 + yd**2
    )
    qdd = sp.lambdify((x, y, xd, yd), el_accel(lag, [x, y], [xd, yd]))
    shield = P.square(kappa)
    for _ in range(N):
        q = rng.uniform(0.02, 0.98, size=2)
        v = rng.normal(size=2)
        assert close(shield.control(q, v), np.array(qdd(*q, *v), float))


def test_disk_bouncing_equations_agree():
    kappa = 1e3
    w = x**2 + y**2 - 1
    lag = sp.Rational(1, 2) * (1 - 1 / (kappa * w**2)) * (xd**2 + yd**2)
    qdd = sp.lambdify((x, y, xd, yd), el_accel(lag, [x, y], [xd, yd]))
    shield = P.disk_bouncing(kappa)
    for _ in range(N):
        rad, th = rng.uniform(0.0, 0.95), rng.uniform(0, 2 * np.pi)
        q = rad * np.array([np.cos(th), np.sin(th)])
        v = rng.normal(size=2)
        a = shield.acceleration(q, v)
        assert close(a, np.array(qdd(*q, *v), float))
        ww = q @ q - 1.0
        (X, Y), (XD, YD), (XDD, YDD) = q, v, a
        e1 = (
            -4 * Y * XD * YD / (kappa * ww**3)
            - 2 * X * (XD**2 - YD**2) / (kappa * ww**3)
            + XDD * (1 / (kappa * ww**2) - 1)
        )
        e2 = (
            -4 * X * XD * YD / (kappa * ww**3)
            + 2 * Y * (XD**2 - YD**2) / (kappa * ww**3)
            + YDD * (1 / (kappa * ww**2) - 1)
        )
        scale = max(1.0, float(np.max(np.abs(a))), 4 * float(v @ v) / (kappa * abs(ww) ** 3))
        assert abs(e1) < RTOL * scale and abs(e2) < RTOL * scale


# ---------------------------------------------------------------------------- disk obstacle
def disk_obstacle_law(weight):
    """Plant input of x'' = x u, y'' = y u moving as L = |v|²/2 + weight/2 (df·v)², f = ln(x²+y²-1)."""
    f = sp.log(x**2 + y**2 - 1)
    fdot = sp.diff(f, x) * xd + sp.diff(f, y) * yd
    lag = sp.Rational(1, 2) * (xd**2 + yd**2) + weight / 2 * fdot**2
    qdd = el_accel(lag, [x, y], [xd, yd])
    return sp.lambdify((x, y, xd, yd), [(x * qdd[0] + y * qdd[1]) / (x**2 + y**2), x * qdd[1] - y * qdd[0]])


def disk_printed(q, v):
    (X, Y), (XD, YD) = q, v
    num = 2 * (4 * X * Y * XD * YD - Y**2 * XD**2 + X**2 * XD**2 + XD**2 - X**2 * YD**2 + Y**2 * YD**2 + YD**2)
    den = (X**2 + Y**2 - 1) * (30 * X**2 * Y**2 + 15 * X**4 - 28 * X**2 + 15 * Y**4 - 28 * Y**2 + 15)
    return num / den


def disk_corrected(q, v):
    (X, Y), (XD, YD) = q, v
    r2 = X**2 + Y**2
    num = 4 * (4 * X * Y * XD * YD - Y**2 * XD**2 + X**2 * XD**2 + XD**2 - X**2 * YD**2 + Y**2 * YD**2 + YD**2)
    return num / ((r2 - 1) * (r2 + 1) ** 2)


def test_disk_obstacle_paper_law_is_wrong_for_the_stated_lagrangian():
    stated = disk_obstacle_law(1)
    thirtieth = disk_obstacle_law(sp.Rational(1, 30))
    shield = P.disk_obstacle()
    for _ in range(N):
        rad, th = rng.uniform(1.2, 4.0), rng.uniform(0, 2 * np.pi)
        q = rad * np.array([np.cos(th), np.sin(th)])
        v = rng.normal(size=2)
        el, tangential = stated(*q, *v)
        assert abs(tangential) < 1e-9 * max(1.0, abs(el))  # the closed loop is radial: matched by B = (x, y)
        assert close(shield.control(q, v)[0], el)
        assert close(disk_corrected(q, v), el)
        # printed/correct = (r²+1)² / (2(15r⁴-28r²+15)): 1 only on the boundary r = 1
        r2 = float(q @ q)
        assert np.isclose(disk_printed(q, v) / el, (r2 + 1) ** 2 / (2 * (15 * r2**2 - 28 * r2 + 15)), rtol=1e-6)
        assert abs((r2 + 1) ** 2 / (2 * (15 * r2**2 - 28 * r2 + 15)) - 1.0) > 0.1
        # what the paper printed is the law of the metric I + (1/30) df⊗df
        assert close(disk_printed(q, v), thirtieth(*q, *v)[0])


# ---------------------------------------------------------------------------- pendulum on a cart
C = P.cartpole_constants()
AL, BE, GA, D = C.alpha, C.beta, C.gamma, C.D
LO = sp.Rational(1, 2) * (AL * phd**2 + 2 * BE * sp.cos(ph) * phd * sd + GA * sd**2) + D * sp.cos(ph)
Q, QD = [ph, s_], [phd, sd]  # the paper's order


def cart_input(complete_lagrangian):
    """Return (u, unmatched) of the plant L_o driven to move as ``complete_lagrangian``."""
    qdd = el_accel(complete_lagrangian, Q, QD)
    res = el_residual(LO, Q, QD, qdd)
    return sp.lambdify((ph, s_, phd, sd), [res[1], res[0]])


def test_cartpole_constants_from_pinocchio():
    m, l_, M = 0.2038735983690112, 0.5, 0.2
    assert np.allclose([AL, BE, GA, D], [m * l_**2, m * l_, M + m, -m * G * l_], rtol=1e-12)


def test_case_a_law_agrees():
    law = cart_input(LO + sp.Rational(1, 2) * sd**2 / (1 - s_**2))
    shield = P.case_a()
    det_go = lambda p: AL * GA - BE**2 * np.cos(p) ** 2  # noqa: E731
    for _ in range(N):
        phi, s, dphi, ds = rng.uniform(-np.pi, np.pi), rng.uniform(-0.95, 0.95), *rng.normal(size=2)
        el, unmatched = law(phi, s, dphi, ds)
        assert abs(unmatched) < 1e-9 * max(1.0, abs(el))
        ours = shield.control([s, phi], [ds, dphi])[0]
        rho = AL / (det_go(phi) * (1 - s**2))
        printed = (
            -rho
            / (1 + rho)
            * (BE / AL * np.sin(phi) * (AL * dphi**2 + D * np.cos(phi)) + det_go(phi) / AL * s / (1 - s**2) * ds**2)
        )
        assert close(ours, el) and close(printed, el)


def case_b_lagrangian(kappa, kb, r):
    lbar = (
        LO
        + sp.Rational(1, 2) * kappa * (kappa + 1) * BE**2 / GA * sp.cos(ph) ** 2 * phd**2
        + kappa * BE * sp.cos(ph) * phd * sd
    )
    z = s_ + kappa * BE / GA * sp.sin(ph)
    zs = sp.Symbol("z", real=True)
    dphi = sp.diff(kb * sp.asin(zs / r), zs).subs(zs, z) if kb else 0
    mu = sp.Matrix([kappa * BE / GA * sp.cos(ph), 1])
    vel = sp.Matrix([phd, sd])
    return lbar + sp.Rational(1, 2) * (vel.T * mu * mu.T * vel)[0] * dphi**2, z


@pytest.mark.parametrize("analytic", [True, False])
def test_case_b_law_agrees(analytic):
    kappa, kb, r = 1.2, 0.1, 1.0
    lag, z = case_b_lagrangian(kappa, kb, r)
    law = cart_input(lag)
    law0 = cart_input(case_b_lagrangian(kappa, 0, r)[0])
    zf = sp.lambdify((ph, s_), z)
    shield, shield0 = P.case_b(kappa, kb, r, analytic=analytic), P.case_b(kappa, 0.0, r, analytic=analytic)
    wrong = 0
    for _ in range(N):
        phi, s, dphi, ds = rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6), *rng.normal(size=2)
        zz = zf(phi, s)
        el, unmatched = law(phi, s, dphi, ds)
        assert abs(unmatched) < 1e-7 * max(1.0, abs(el))  # matching conditions of the shaped metric hold
        ours = shield.control([s, phi], [ds, dphi])[0]
        assert close(ours, el, rtol=1e-5)
        # the paper's bar u is the barrier part of the input: u(kb) - u(kb = 0)
        ubar = el - law0(phi, s, dphi, ds)[0]
        assert close(ours - shield0.control([s, phi], [ds, dphi])[0], ubar, rtol=1e-5)
        cs, sn = np.cos(phi), np.sin(phi)
        dz = kb / (r * np.sqrt(1 - (zz / r) ** 2))
        ddz = kb * zz / (r**3 * (1 - (zz / r) ** 2) ** 1.5)
        delta = AL - kappa * BE**2 / GA * cs**2
        det_gbar = AL * GA - (1 + kappa) * BE**2 * cs**2
        rho = delta / det_gbar * dz**2
        printed = (
            -rho
            / (1 + rho)
            * (
                BE / delta * sn * ((kappa + 1) * delta * dphi**2 + D * cs)
                - kappa * BE / GA * sn * dphi**2 * dz**2
                + dz * ddz * (ds + kappa * BE / GA * cs * dphi) ** 2
            )
        )
        det_go = AL * GA - BE**2 * cs**2
        zdot = ds + kappa * BE / GA * cs * dphi
        corrected = (
            -(det_go / det_gbar)
            / (1 + rho)
            * (
                rho * BE / delta * sn * ((kappa + 1) * delta * dphi**2 + D * cs)
                - kappa * BE / GA * sn * dphi**2 * dz**2
                + dz * ddz * zdot**2
            )
        )
        assert close(corrected, ubar, rtol=1e-5)
        wrong += not close(printed, ubar, rtol=1e-3)
    assert wrong >= N - 2


def test_case_b_shaped_metric_is_indefinite_at_the_upright_state():
    """Theorem teo-2 asks for a Riemannian bar g; the stabilising kappa = 1.2 makes it indefinite."""
    shield = P.case_b(1.2, 0.1, 1.0)
    g0 = shield.target_metric(np.zeros(2))
    assert np.linalg.det(g0) < 0.0
    assert np.isclose(np.linalg.det(g0), AL * GA - (1 + 1.2) * BE**2)
    gf = shield.metric(np.zeros(2))
    delta0 = AL - 1.2 * BE**2 / GA
    # |g~| = |g bar| + delta(0) kb²/r² (the paper prints kb⁴/r⁴)
    assert np.isclose(np.linalg.det(gf), np.linalg.det(g0) + delta0 * 0.1**2)
    assert not np.isclose(np.linalg.det(gf), np.linalg.det(g0) + delta0 * 0.1**4)


# ---------------------------------------------------------------------------- local stability
KD = 0.3
X_PI = np.array([0.0, np.pi, 0.0, 0.0])  # ours: (s, phi, sd, phid)
PERM = [1, 0, 3, 2]  # ours -> the paper's (phi, s, phid, sd)


def numeric_jacobian(shield, x0, w=None, u_nom=None, h=1e-6):
    """Jacobian of our closed loop (v, a) by central differences, in the paper's state order."""

    def field(xx):
        q, v = xx[:2], xx[2:]
        return np.concatenate(
            [
                v,
                shield.acceleration(
                    q, v, u_nom=None if u_nom is None else u_nom(q, v), w=None if w is None else w(q, v)
                ),
            ]
        )

    a = np.zeros((4, 4))
    for i in range(4):
        e = np.zeros(4)
        e[i] = h
        a[:, i] = (field(x0 + e) - field(x0 - e)) / (2 * h)
    return a[np.ix_(PERM, PERM)]


def sympy_jacobian(lagrangian, x0_paper, udis=None):
    """Independent linearisation: qdd = EL(complete L) + M_o^{-1} e_s u_dis, at x0 (paper order)."""
    qdd = sp.Matrix(el_accel(lagrangian, Q, QD))
    if udis is not None:
        m_o = sp.Matrix(2, 2, lambda i, j: sp.diff(LO, QD[i], QD[j]))
        qdd = qdd + m_o.LUsolve(sp.Matrix([0, 1])) * udis
    field = sp.Matrix([phd, sd, qdd[0], qdd[1]])
    jac = field.jacobian(sp.Matrix([ph, s_, phd, sd]))
    return np.array(jac.subs(dict(zip([ph, s_, phd, sd], x0_paper, strict=True))).evalf(), dtype=float)


def paper_matrix(gt, a31, a41, a33=0.0, a34=0.0, a43=0.0, a44=0.0):
    """The paper's A with the identity block kept (its 1/|g~| prefactor applies to the a_ij only)."""
    return np.array([[0, 0, 1, 0], [0, 0, 0, 1], [a31 / gt, 0, a33 / gt, a34 / gt], [a41 / gt, 0, a43 / gt, a44 / gt]])


def test_case_a_local_stability():
    shield = P.case_a()
    gt = float(np.linalg.det(shield.metric(X_PI[:2])))
    assert np.isclose(gt, AL * (GA + 1) - BE**2)
    det_go = AL * GA - BE**2
    lag = LO + sp.Rational(1, 2) * sd**2 / (1 - s_**2)
    x0p = [np.pi, 0.0, 0.0, 0.0]
    # conservative: the paper agrees
    ours = numeric_jacobian(shield, X_PI)
    assert np.allclose(ours, sympy_jacobian(lag, x0p), atol=1e-7)
    printed = paper_matrix(gt, (1 + GA) * D, BE * D)
    assert np.allclose(ours, printed, atol=1e-7)
    ev = np.linalg.eigvals(ours)
    assert np.allclose(np.sort(np.abs(ev.imag))[2:], np.sqrt(-(1 + GA) * D / gt)) and np.allclose(ev.real, 0, atol=1e-7)
    # damped, u_dis = -kd sd added to the plant input (the paper's Prop. pr:diss reading)
    ours_w = numeric_jacobian(shield, X_PI, w=lambda q, v: np.array([-KD * v[0]]))
    assert np.allclose(ours_w, sympy_jacobian(lag, x0p, -KD * sd), atol=1e-7)
    assert np.allclose(
        ours_w,
        paper_matrix(gt, (1 + GA) * D, BE * D, a34=-KD * BE * gt / det_go, a44=-KD * AL * gt / det_go),
        atol=1e-7,
    )
    # damped, u_dis = -kd sd as a force on the complete system: the paper's a34, but a44 = -kd alpha
    ours_f = numeric_jacobian(shield, X_PI, u_nom=lambda q, v: np.array([-KD * v[0]]))
    assert np.allclose(ours_f, paper_matrix(gt, (1 + GA) * D, BE * D, a34=-KD * BE, a44=-KD * AL), atol=1e-7)
    as_printed = paper_matrix(gt, (1 + GA) * D, BE * D, a34=-KD * BE, a44=+KD * AL)
    assert np.max(np.linalg.eigvals(as_printed).real) > 0.0  # the printed a44 contradicts the stability claim
    for a in (ours_w, ours_f):  # the claim itself holds: one zero root, the rest in the open left half-plane
        ev = np.sort_complex(np.linalg.eigvals(a))
        assert np.sum(np.abs(ev) < 1e-7) == 1 and np.all(ev.real[np.abs(ev) > 1e-7] < 0.0)


def test_case_b_local_stability():
    kappa, r = 1.2, 1.0
    for kb in (0.0, 0.1):
        shield = P.case_b(kappa, kb, r)
        lag = case_b_lagrangian(kappa, kb, r)[0]
        gt = float(np.linalg.det(shield.metric(np.zeros(2))))
        det_gbar = AL * GA - (1 + kappa) * BE**2
        assert np.isclose(gt, det_gbar + (AL - kappa * BE**2 / GA) * kb**2 / r**2)
        assert gt < 0.0  # indefinite shaped metric: this is what makes the upright state a centre
        ours = numeric_jacobian(shield, np.zeros(4))
        assert np.allclose(ours, sympy_jacobian(lag, [0.0] * 4), atol=1e-7)
        c2 = kb**2 / (GA * r**2)  # the paper prints kb⁴/(gamma r⁴)
        corrected = paper_matrix(gt, -GA * D * (1 + c2), BE * D * (1 + kappa * (1 + c2)))
        assert np.allclose(ours, corrected, atol=1e-7)
        c4 = kb**4 / (GA * r**4)
        printed = paper_matrix(
            det_gbar + (AL - kappa * BE**2 / GA) * kb**4 / r**4, -GA * D * (1 + c4), BE * D * (1 + kappa * (1 + c4))
        )
        assert np.allclose(ours, printed, atol=1e-7) == (kb == 0.0)
        ev = np.linalg.eigvals(ours)
        assert np.allclose(ev.real, 0.0, atol=1e-6)  # conservative: zero (double) and a centre, as claimed
        # damped with the paper's u_dis = -kd (sd + kappa beta/gamma cos(phi) phid), either sign of kd
        for kd in (KD, -KD):
            udis = lambda q, v, kd=kd: np.array([-kd * (v[0] + kappa * BE / GA * np.cos(q[1]) * v[1])])  # noqa: E731
            ours_w = numeric_jacobian(shield, np.zeros(4), w=udis)
            sym = sympy_jacobian(lag, [0.0] * 4, -kd * (sd + kappa * BE / GA * sp.cos(ph) * phd))
            assert np.allclose(ours_w, sym, atol=1e-7)
            det_go = AL * GA - BE**2
            f = gt / det_go
            corrected = paper_matrix(
                gt,
                -GA * D * (1 + c2),
                BE * D * (1 + kappa * (1 + c2)),
                a33=kd * kappa * BE**2 / GA * f,
                a34=kd * BE * f,
                a43=-kd * kappa * AL * BE / GA * f,
                a44=-kd * AL * f,
            )
            assert np.allclose(ours_w, corrected, atol=1e-7)
            assert np.max(np.linalg.eigvals(ours_w).real) > 1e-3  # the claim holds: unstable for any kd
