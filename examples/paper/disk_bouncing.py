"""Bouncing inside the unit disk with the paper's Lagrangian (1 - 1/(kappa (x^2+y^2-1)^2)) |v|^2 / 2."""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib.pyplot as plt
import numpy as np
from _common import parse, rollout, save

from jointshield import paper

KAPPA = 1e3


def main(argv: Sequence[str] | None = None) -> None:
    args = parse(__doc__, 6.0, "figures/paper/disk_bouncing.png", argv)
    shield = paper.disk_bouncing(KAPPA)
    r_sing = np.sqrt(1.0 - 1.0 / np.sqrt(KAPPA))  # where the paper's metric vanishes
    starts = [([0.5, 0.0], [0.1, 0.1]), ([0.25, np.sqrt(3) / 4], [1.5, -np.sqrt(3) / 2])]
    fig, ax = plt.subplots(1, 2, figsize=(11, 5))
    th = np.linspace(0, 2 * np.pi, 300)
    for axis, (q0, v0) in zip(ax, starts, strict=True):
        run = rollout(shield, q0, v0, args.duration, stop=lambda q, v: r_sing - np.hypot(*q))
        r = np.hypot(run.q[:, 0], run.q[:, 1])
        assert run.stopped is None, run.stopped
        assert np.all(r < 1.0), "left the disk"
        axis.plot(np.cos(th), np.sin(th), "k")
        axis.plot(r_sing * np.cos(th), r_sing * np.sin(th), "k:", lw=0.8)
        axis.plot(run.q[:, 0], run.q[:, 1])
        axis.set_aspect("equal")
        axis.set_title(f"q0={np.round(q0, 3).tolist()}, v0={np.round(v0, 3).tolist()}")
        print(f"max r = {r.max():.5f} (metric singular at r = {r_sing:.5f})")
    save(fig, args.output)


if __name__ == "__main__":
    main()
