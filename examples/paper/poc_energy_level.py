"""Pendulum on a cart, case b): storage-function control H = (E - E*)^2 / 2 driving the complete energy to E* = 1."""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib.pyplot as plt
import numpy as np
from _common import parse, rollout, save

from jointshield import paper

KAPPA, KB, R, KD, E_STAR = 1.2, 0.1, 1.0, 10.0, 1.0


def level_set(shield, phi: np.ndarray, phidot: np.ndarray) -> list[np.ndarray]:  # type: ignore[no-untyped-def]
    """The two sheets s'(phi, phi') of E = E* (kb = 0: E does not depend on s); NaN where there is none."""
    sheets = [np.full(phi.shape, np.nan), np.full(phi.shape, np.nan)]
    for idx in np.ndindex(phi.shape):
        q = np.array([0.0, phi[idx]])
        g = shield.metric(q)
        a, b = g[0, 0], g[0, 1] * phidot[idx]
        c = g[1, 1] * phidot[idx] ** 2 + 2.0 * (shield.plant.potential(q) - E_STAR)
        disc = b * b - a * c
        if disc >= 0.0:
            for k, sign in enumerate((1.0, -1.0)):
                sheets[k][idx] = (-b + sign * np.sqrt(disc)) / a
    return sheets


def main(argv: Sequence[str] | None = None) -> None:
    args = parse(__doc__, 20.0, "figures/paper/poc_energy_level.png", argv)
    c = paper.cartpole_constants()
    k = KAPPA * c.beta / c.gamma
    q0, v0 = [0.0, 0.25], [0.03, 0.0]
    fig = plt.figure(figsize=(14, 7))
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    ax = [fig.add_subplot(2, 2, 2), fig.add_subplot(2, 2, 4)]
    surface_run = None
    for kb in (0.0, KB):
        shield = paper.case_b(KAPPA, kb, R)
        det0 = float(np.linalg.det(shield.metric(np.array(q0))))

        def stop(q: np.ndarray, v: np.ndarray, s=shield, det0=det0) -> float:
            return float(np.linalg.det(s.metric(q)) - 0.005 * det0)

        laws = {
            "Prop. pr:diss_sg": lambda t, q, v, s=shield: s.energy_shaping(q, v, E_STAR, KD),
            "printed u_dis": lambda t, q, v, s=shield: np.array(
                [-KD * (s.energy(q, v) - E_STAR) * (v[0] + k * np.cos(q[1]) * v[1])]
            ),
        }
        for name, law in laws.items():
            run = rollout(shield, q0, v0, args.duration, w=law, stop=stop)
            h = 0.5 * (run.energy - E_STAR) ** 2
            if name.startswith("Prop"):
                assert np.all(np.diff(h) < 1e-12), "H increased under the Proposition's law"
                if kb == 0.0:
                    surface_run = (shield, run)
            print(
                f"kb = {kb}, {name}: E {run.energy[0]:.5f} -> {run.energy[-1]:.5f} J, "
                f"max |s| = {np.abs(run.q[:, 0]).max():.3f} m; {run.stopped or 'ran to the end'}"
            )
            label = f"kb = {kb}, {name}" + (" (stopped)" if run.stopped else "")
            ax[0].plot(run.t, run.energy, label=label)
            ax[1].semilogy(run.t, np.maximum(h, 1e-16), label=label)
    assert surface_run is not None
    shield, run = surface_run
    span = 1.1 * max(np.abs(run.q[:, 1]).max(), 0.05)
    vspan = 1.1 * max(np.abs(run.v[:, 1]).max(), 0.1)
    phi, phidot = np.meshgrid(np.linspace(-span, span, 41), np.linspace(-vspan, vspan, 41))
    for sheet in level_set(shield, phi, phidot):
        ok = np.isfinite(sheet)
        i = np.argwhere(ok)[len(np.argwhere(ok)) // 2]
        q, v = np.array([0.0, phi[tuple(i)]]), np.array([sheet[tuple(i)], phidot[tuple(i)]])
        assert np.isclose(shield.energy(q, v), E_STAR, rtol=1e-9), "the drawn surface is not E = E*"
        ax3.plot_surface(phi, phidot, sheet, color="C0", alpha=0.25, linewidth=0)
    ax3.plot(run.q[:, 1], run.v[:, 1], run.v[:, 0], color="C3", lw=1.2, label="trajectory, kb = 0, Prop. pr:diss_sg")
    ax3.scatter([run.q[0, 1]], [run.v[0, 1]], [run.v[0, 0]], color="k", s=20, label="start")
    ax3.set_xlabel("phi [rad]")
    ax3.set_ylabel("phi' [rad/s]")
    ax3.set_zlabel("s' [m/s]")
    ax3.set_title(f"level set E = {E_STAR} J (kb = 0) and the trajectory")
    ax3.legend(fontsize=7, loc="upper left")
    ax[0].axhline(E_STAR, color="k", ls=":")
    ax[0].set_ylabel("E [J]")
    ax[1].set_ylabel("H [J²]")
    ax[1].set_xlabel("t [s]")
    ax[0].legend(fontsize=7)
    ax[0].set_title(f"E* = {E_STAR} J, kd = {KD}, kappa = {KAPPA}, r = {R}")
    save(fig, args.output)


if __name__ == "__main__":
    main()
