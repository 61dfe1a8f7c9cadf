"""The paper's general formulas, evaluated: g~^{ij}, Gamma~ and u_* of Theorem teore, u_* of Theorem teo-2.

Each printed form is computed here from Pinocchio's mass matrix (its Christoffel symbols by central
differences of ``crba``) and compared with what :class:`jointshield.GeneralShield` computes (dense
linear algebra on the complete metric). A symbolic check with sympy covers the "straightforward to
check" identities of the proof of teore for a generic metric and map.
"""

from __future__ import annotations

import numpy as np
import pytest

from jointshield import Robot, paper
from jointshield.general import GeneralShield
from jointshield.maps import LogOutsideDisk
from jointshield.robot import profiles_dir

rng = np.random.default_rng(16)
N = 25


def christoffel(metric, q, h=1e-6):
    """Gamma[k, i, j] of ``metric`` at ``q`` by central differences of the metric."""
    n = q.size
    d = np.empty((n, n, n))  # d[l, i, j] = d_l g_ij
    for l_ in range(n):
        e = np.zeros(n)
        e[l_] = h
        d[l_] = (metric(q + e) - metric(q - e)) / (2 * h)
    first = 0.5 * (d.transpose(1, 0, 2) + d.transpose(2, 1, 0) - d)  # d_i g_lj + d_j g_li - d_l g_ij
    return np.einsum("kl,lij->kij", np.linalg.inv(metric(q)), first)


def polarised_christoffel(shield, q):
    """Gamma~[k, i, j] read off the library's closed loop: a(v) - a(0) = -Gamma~(v, v)."""
    n = q.size
    a0 = shield.acceleration(q, np.zeros(n))
    quad = lambda v: -(shield.acceleration(q, v) - a0)  # noqa: E731
    out = np.empty((n, n, n))
    for i in range(n):
        for j in range(n):
            ei, ej = np.eye(n)[i], np.eye(n)[j]
            out[:, i, j] = 0.5 * (quad(ei + ej) - quad(ei) - quad(ej))
    return out


class Teore:
    """The printed pieces of Theorem teore for one map ``f`` on a plant with metric M and fields Y = M⁻¹B."""

    def __init__(self, shield, q):
        plant = shield.plant
        self.g = plant.mass(q)
        self.gi = np.linalg.inv(self.g)
        self.gamma = christoffel(plant.mass, q)
        fmap = next(iter(shield.maps))
        self.df, self.ddf = fmap.gradient(q), fmap.hessian(q)
        self.fu = self.gi @ self.df  # f^i
        self.n2 = float(self.df @ self.fu)  # |grad_g f|²
        self.fcov = self.ddf - np.einsum("ijk,i->jk", self.gamma, self.df)  # f_jk
        self.b = plant.actuation(q)
        self.y = np.linalg.solve(self.g, self.b)  # Y_a
        self.c = self.y.T @ self.g @ self.y  # C_ab
        self.dv = plant.gravity(q)

    def inverse(self):
        """g~^{ij} = g^{ij} - (1 + |grad f|²)^{-1} f^i f^j (printed with f^k for f^j)."""
        return self.gi - np.outer(self.fu, self.fu) / (1 + self.n2)

    def christoffel(self):
        """Gamma~^k_ij = Gamma^k_ij + (1 + |grad f|²)^{-1} f_ij f^k."""
        return self.gamma + np.einsum("ij,k->kij", self.fcov, self.fu) / (1 + self.n2)

    def u_star(self, v):
        """u_*^a = C^{ab} (1 + |grad f|²)^{-1} (f^j dV/dq^j - f_jk v^j v^k) <df, Y_b>."""
        scalar = (self.fu @ self.dv - v @ self.fcov @ v) / (1 + self.n2)
        return np.linalg.solve(self.c, scalar * (self.y.T @ self.df))

    def u_star_lower(self, v):
        """u*_a = C_ab u^b = (1 + |grad f|²)^{-1} (...) <df, Y_a>."""
        return (self.fu @ self.dv - v @ self.fcov @ v) / (1 + self.n2) * (self.y.T @ self.df)


def planar3():
    robot = Robot.from_urdf(profiles_dir() / "planar3.urdf")
    fmap = LogOutsideDisk(3, indices=(0, 2), center=(0.4, -0.3), radius=0.35, k=0.7, name="coupled")
    shield = GeneralShield(robot, [fmap])

    def sample():
        while True:
            q = robot.random_configuration(rng, margin=0.05)
            if fmap.inside(q):
                return q

    return shield, sample


def case_a():
    return paper.case_a(), lambda: np.array([rng.uniform(-0.95, 0.95), rng.uniform(-np.pi, np.pi)])


def disk():
    def sample():
        rad, th = rng.uniform(1.05, 3.0), rng.uniform(0, 2 * np.pi)
        return rad * np.array([np.cos(th), np.sin(th)])

    return paper.disk_obstacle(), sample


def landing():
    return paper.landing(), lambda: np.array([rng.normal(), rng.uniform(0.05, 3.0)])


SYSTEMS = {"planar3 arm, B = I": planar3, "cart-pole, B = e_s": case_a, "disk, B = q": disk, "landing": landing}


def close(a, b, rtol=1e-6):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return np.allclose(a, b, rtol=rtol, atol=rtol * max(1.0, float(np.max(np.abs(b)))))


@pytest.mark.parametrize("system", SYSTEMS.values(), ids=SYSTEMS.keys())
def test_teore_printed_formulas_agree_with_the_library(system):
    shield, sample = system()
    for _ in range(N):
        q = sample()
        v = rng.normal(size=q.size)
        p = Teore(shield, q)
        assert close(p.inverse(), np.linalg.inv(shield.metric(q)), 1e-9)
        assert close(p.christoffel(), polarised_christoffel(shield, q), 1e-5)
        assert close(p.christoffel(), christoffel(shield.metric, q), 1e-5)
        u = shield.control(q, v)
        assert close(p.u_star(v), u, 1e-5)
        assert close(p.u_star_lower(v), p.c @ u, 1e-5)


def test_teo2_printed_control_agrees_with_the_library():
    """u_* of teo-2 = C^{ab}(mu_b)_k([Gamma - Gamma-bar]vv + [g^{-1} - g-bar^{-1}] dV) + the teore law on g-bar."""
    worse = 0
    for kb in (0.0, 0.1):
        shield = paper.case_b(1.2, kb, 1.0)
        for _ in range(N):
            q = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.25, 0.25)])
            v = rng.normal(size=2)
            plant = shield.plant
            g, gbar = plant.mass(q), shield.target_metric(q)
            gam, gambar = christoffel(plant.mass, q), christoffel(shield.target_metric, q)
            dv = plant.gravity(q)
            b = plant.actuation(q)
            y = np.linalg.solve(g, b)
            c, cbar = y.T @ g @ y, y.T @ gbar @ y
            mu = g @ y  # mu_b = flat_g(Y_b)
            diff = np.einsum("kij,i,j->k", gam - gambar, v, v) + (np.linalg.inv(g) - np.linalg.inv(gbar)) @ dv
            u = np.linalg.solve(c, mu.T @ diff)
            alt = u.copy()
            if kb:
                fmap = next(iter(shield.maps))
                df, ddf = fmap.gradient(q), fmap.hessian(q)
                fbar = np.linalg.solve(gbar, df)
                n2 = float(df @ fbar)
                fcov = ddf - np.einsum("ijk,i->jk", gambar, df)
                scalar = fbar @ dv - v @ fcov @ v
                u = u + np.linalg.solve(cbar, scalar / (1 + n2) * (y.T @ df))
                # the proof's (equation:control-1) writes |grad_{g~} f|² = n2/(1 + n2) for |grad_{g-bar} f|²
                n2t = float(df @ np.linalg.solve(shield.metric(q), df))
                assert np.isclose(n2t, n2 / (1 + n2))
                alt = alt + np.linalg.solve(cbar, scalar / (1 + n2t) * (y.T @ df))
            ours = shield.control(q, v)
            assert close(u, ours, 1e-5)
            worse += kb > 0 and not close(alt, ours, 1e-4)
    assert worse >= N - 2


@pytest.mark.slow
def test_teore_identities_symbolically():
    """For a generic 2-D metric g and map f: g~^{ij} and Gamma~^k_ij of the proof of teore, exactly."""
    sp = pytest.importorskip("sympy")
    x, y = sp.symbols("x y", real=True)
    q = [x, y]
    g = sp.Matrix(2, 2, lambda i, j: sp.Function(f"g{min(i, j)}{max(i, j)}")(x, y))
    f = sp.Function("f")(x, y)
    df = sp.Matrix([sp.diff(f, c) for c in q])

    def gamma(m):
        mi = m.inv()
        return [
            [
                [
                    sum(
                        mi[k, l_] * (sp.diff(m[l_, j], q[i]) + sp.diff(m[l_, i], q[j]) - sp.diff(m[i, j], q[l_]))
                        for l_ in range(2)
                    )
                    / 2
                    for j in range(2)
                ]
                for i in range(2)
            ]
            for k in range(2)
        ]

    gt = g + df * df.T
    gi = g.inv()
    fu = gi * df
    n2 = (df.T * gi * df)[0]
    assert sp.simplify((gi - fu * fu.T / (1 + n2)) * gt - sp.eye(2)) == sp.zeros(2, 2)
    g0, g1 = gamma(g), gamma(gt)
    for k in range(2):
        for i in range(2):
            for j in range(2):
                fij = sp.diff(f, q[i], q[j]) - sum(g0[l_][i][j] * df[l_] for l_ in range(2))
                assert sp.simplify(sp.together(g1[k][i][j] - g0[k][i][j] - fij * fu[k] / (1 + n2))) == 0
