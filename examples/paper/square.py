"""Particle confined within the square 0 < x, y < 1 with the paper's Lagrangian L_P'' (kappa = 1e4)."""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib.pyplot as plt
import numpy as np
from _common import parse, rollout, save

from jointshield import paper


def main(argv: Sequence[str] | None = None) -> None:
    args = parse(__doc__, 10.0, "figures/paper/square.png", argv)
    run = rollout(paper.square(1e4), [0.2, 0.5], [0.5, -0.7], args.duration)
    assert run.stopped is None, run.stopped
    assert np.all((run.q > 0.0) & (run.q < 1.0)), "left the square"
    fig, ax = plt.subplots(figsize=(5, 5))
    ax.plot(run.q[:, 0], run.q[:, 1])
    ax.plot([0, 1, 1, 0, 0], [0, 0, 1, 1, 0], "k")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("x(0)=0.2, y(0)=0.5, x'(0)=0.5, y'(0)=-0.7")
    print(f"closest approach to the sides: {min(run.q.min(), 1 - run.q.max()):.4g} m")
    save(fig, args.output)


if __name__ == "__main__":
    main()
