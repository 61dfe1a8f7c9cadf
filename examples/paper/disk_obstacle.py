"""Avoiding the unit disk with x'' = x u, y'' = y u and the proper map f = ln(x^2 + y^2 - 1)."""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib.pyplot as plt
import numpy as np
from _common import parse, rollout, save

from jointshield import paper


def main(argv: Sequence[str] | None = None) -> None:
    args = parse(__doc__, 5.0, "figures/paper/disk_obstacle.png", argv)
    shield = paper.disk_obstacle()
    fig, ax = plt.subplots(figsize=(6, 5))
    th = np.linspace(0, 2 * np.pi, 200)
    ax.fill(np.cos(th), np.sin(th), color="0.85")
    for sign in (1.0, -1.0):  # the caption's path and its mirror image in y = 0
        run = rollout(shield, [-2.0, 0.2 * sign], [1.0, 0.53 * sign], args.duration)
        r = np.hypot(run.q[:, 0], run.q[:, 1])
        assert run.stopped is None, run.stopped
        assert np.all(r > 1.0), "entered the disk"
        ax.plot(run.q[:, 0], run.q[:, 1])
        print(f"closest approach r - 1 = {r.min() - 1:.4g} m")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("x(0)=-2, y(0)=±0.2, x'(0)=1, y'(0)=±0.53")
    save(fig, args.output)


if __name__ == "__main__":
    main()
