"""Bouncing on the half plane y > 0: the paper's Lagrangian L_P (kappa = 1e4) against a complete metric."""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib.pyplot as plt
import numpy as np
from _common import parse, rollout, save

from jointshield import paper

KAPPA = 1e4


def main(argv: Sequence[str] | None = None) -> None:
    args = parse(__doc__, 4.0, "figures/paper/poincare_half_plane.png", argv)
    y_sing = np.sqrt(2.0 / KAPPA)  # where the paper's metric (2/(kappa y^2) - 1) I vanishes
    runs = {}
    for variant in ("paper", "complete"):
        shield = paper.poincare_half_plane(KAPPA, variant)
        runs[variant] = rollout(shield, [0.0, 1.0], [1.0, -0.5], args.duration, atol=[1e-12, 1e-200, 1e-12, 1e-200])
        assert runs[variant].stopped is None, runs[variant].stopped
        assert np.all(runs[variant].q[:, 1] > 0.0)
    assert np.all(runs["paper"].q[:, 1] > y_sing), "the paper's metric changed sign on the path"
    assert np.ptp(runs["paper"].energy) < 1e-6, "the paper's closed loop is not conservative"
    # the same metric with no tangential speed reaches its singular line y* in finite time
    vertical = rollout(
        paper.poincare_half_plane(KAPPA), [0.0, 1.0], [0.0, -0.5], 3.0, stop=lambda q, v: q[1] - 1.0001 * y_sing
    )
    fig, ax = plt.subplots(1, 3, figsize=(13, 4))
    for variant, run in runs.items():
        ax[0].plot(run.q[:, 0], run.q[:, 1], label=variant)
        ax[1].plot(run.t, run.q[:, 1], label=variant)
    ax[0].set_xlabel("x [m]")
    ax[0].set_ylabel("y [m]")
    ax[0].set_title("x(0)=0, y(0)=1, x'(0)=1, y'(0)=-0.5")
    ax[0].legend()
    ax[1].set_yscale("log")
    ax[1].axhline(y_sing, color="k", ls=":", label="y* = sqrt(2/kappa)")
    ax[1].set_xlabel("t [s]")
    ax[1].set_ylabel("y [m]")
    ax[1].legend()
    ax[2].semilogy(vertical.t, np.abs(vertical.v[:, 1]))
    assert vertical.stopped is not None and vertical.t[-1] < 3.0, "expected a finite-time singularity"
    ax[2].set_title(f"paper's L_P, x'(0)=0: |y'| blows up at y*\n(t = {vertical.t[-1]:.3g} s)", fontsize=10)
    ax[2].set_xlabel("t [s]")
    ax[2].set_ylabel("|y'| [m/s]")
    print(f"min y (paper) = {runs['paper'].q[:, 1].min():.4g} m, (complete) = {runs['complete'].q[:, 1].min():.4g} m")
    print(f"vertical start: {vertical.stopped}; final |y'| = {abs(vertical.v[-1, 1]):.3g} m/s")
    save(fig, args.output)


if __name__ == "__main__":
    main()
