"""Pendulum on a cart, case b): controlled Lagrangians (kappa = 1.2), unconstrained (kb = 0) and constrained."""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib.pyplot as plt
import numpy as np
from _common import parse, rollout, save

from jointshield import paper

KAPPA, KB, R = 1.2, 0.1, 1.0


def main(argv: Sequence[str] | None = None) -> None:
    args = parse(__doc__, 20.0, "figures/paper/poc_case_b.png", argv)
    c = paper.cartpole_constants()
    k = KAPPA * c.beta / c.gamma
    q0, v0 = [0.0, 0.25], [0.03, 0.0]  # the caption's [phi, s, phi', s'] = [0.25, 0, 0, 0.03]
    fig, ax = plt.subplots(3, 1, figsize=(8, 9), sharex=True)
    for kb in (0.0, KB):
        shield = paper.case_b(KAPPA, kb, R)
        det0 = float(np.linalg.det(shield.metric(np.array(q0))))
        # the shaped metric is indefinite (det < 0); stop where G + df⊗df turns singular
        run = rollout(
            shield, q0, v0, args.duration, stop=lambda q, v, s=shield, d0=det0: np.linalg.det(s.metric(q)) - 0.005 * d0
        )
        z = run.q[:, 0] + k * np.sin(run.q[:, 1])
        label = f"kb = {kb}"
        if kb == 0.0:
            assert run.stopped is None, run.stopped
            assert np.all(np.abs(run.q[:, 1]) <= 0.25 + 1e-6), "the controlled-Lagrangian loop lost the upright state"
        else:
            assert np.all(np.abs(z) < R), "|z| < r violated"
            label += f" ({run.stopped or 'ran to the end'})"
        print(
            f"kb = {kb}: max |s| = {np.abs(run.q[:, 0]).max():.4f} m (bound r + kappa beta/gamma = {R + k:.4f}), "
            f"max |z| = {np.abs(z).max():.4f}, {run.stopped or 'ran to the end'}"
        )
        ax[0].plot(run.t, run.q[:, 1], label=label)
        ax[1].plot(run.t, run.q[:, 0], label=label)
        ax[2].plot(run.t, [np.linalg.det(shield.metric(q)) for q in run.q], label=label)
    ax[1].axhline(R + k, color="k", ls=":")
    ax[1].axhline(-R - k, color="k", ls=":")
    ax[0].set_ylabel("phi [rad]")
    ax[1].set_ylabel("s [m]")
    ax[2].set_ylabel("det(G + df⊗df)")
    ax[2].set_xlabel("t [s]")
    ax[0].legend(fontsize=8)
    ax[0].set_title("Case b): [phi, s, phi', s'](0) = [0.25, 0, 0, 0.03], kappa = 1.2, r = 1")
    save(fig, args.output)


if __name__ == "__main__":
    main()
