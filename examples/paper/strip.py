"""Particle kept in the strip 0 < y < 1 with the paper's Lagrangian L_P' (kappa = 1e4)."""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib.pyplot as plt
import numpy as np
from _common import parse, rollout, save

from jointshield import paper


def main(argv: Sequence[str] | None = None) -> None:
    args = parse(__doc__, 6.0, "figures/paper/strip.png", argv)
    run = rollout(paper.strip(1e4), [0.0, 0.5], [1.0, -0.5], args.duration)
    assert run.stopped is None, run.stopped
    assert np.all((run.q[:, 1] > 0.0) & (run.q[:, 1] < 1.0)), "left the strip"
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    ax[0].plot(run.q[:, 0], run.q[:, 1])
    ax[0].axhline(0.0, color="k")
    ax[0].axhline(1.0, color="k")
    ax[0].set_xlabel("x [m]")
    ax[0].set_ylabel("y [m]")
    ax[0].set_title("x(0)=0, y(0)=0.5, x'(0)=1, y'(0)=-0.5; kappa=1e4")
    ax[1].plot(run.t, run.u[:, 0], label="u1")
    ax[1].plot(run.t, run.u[:, 1], label="u2")
    ax[1].set_xlabel("t [s]")
    ax[1].set_ylabel("u [N]")
    ax[1].legend()
    print(f"y in [{run.q[:, 1].min():.4g}, {run.q[:, 1].max():.4g}]")
    save(fig, args.output)


if __name__ == "__main__":
    main()
