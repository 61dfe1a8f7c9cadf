"""Pendulum on a cart, case b): storage-function control H = (E - E*)^2 / 2 driving the complete energy to E* = 1."""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib.pyplot as plt
import numpy as np
from _common import parse, rollout, save

from jointshield import paper

KAPPA, KB, R, KD, E_STAR = 1.2, 0.1, 1.0, 10.0, 1.0


def main(argv: Sequence[str] | None = None) -> None:
    args = parse(__doc__, 20.0, "figures/paper/poc_energy_level.png", argv)
    c = paper.cartpole_constants()
    k = KAPPA * c.beta / c.gamma
    q0, v0 = [0.0, 0.25], [0.03, 0.0]
    fig, ax = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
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
            print(
                f"kb = {kb}, {name}: E {run.energy[0]:.5f} -> {run.energy[-1]:.5f} J, "
                f"max |s| = {np.abs(run.q[:, 0]).max():.3f} m; {run.stopped or 'ran to the end'}"
            )
            label = f"kb = {kb}, {name}" + (" (stopped)" if run.stopped else "")
            ax[0].plot(run.t, run.energy, label=label)
            ax[1].semilogy(run.t, np.maximum(h, 1e-16), label=label)
    ax[0].axhline(E_STAR, color="k", ls=":")
    ax[0].set_ylabel("E [J]")
    ax[1].set_ylabel("H [J²]")
    ax[1].set_xlabel("t [s]")
    ax[0].legend(fontsize=7)
    ax[0].set_title(f"E* = {E_STAR} J, kd = {KD}, kappa = {KAPPA}, r = {R}")
    save(fig, args.output)


if __name__ == "__main__":
    main()
