"""Avoiding the unit disk with x'' = x u, y'' = y u: the stated metric I + df⊗df and the printed law's I + df⊗df/30."""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib.pyplot as plt
import numpy as np
from _common import parse, rollout, save

from jointshield import paper

Q0, V0 = np.array([-2.0, 0.2]), np.array([1.0, 0.53])  # the caption's start (top path)


def main(argv: Sequence[str] | None = None) -> None:
    args = parse(__doc__, 10.0, "figures/paper/disk_obstacle.png", argv)
    fig, ax = plt.subplots(1, 2, figsize=(12, 5))
    th = np.linspace(0, 2 * np.pi, 200)
    ax[0].fill(np.cos(th), np.sin(th), color="0.85")
    laws = {"stated L (weight 1): captured": 1.0, "printed u (weight 1/30): fly-by": 1.0 / 30.0}
    for (label, weight), style in zip(laws.items(), ("-", "--"), strict=True):
        shield = paper.disk_obstacle(weight=weight)
        # conserved: the angular momentum (the force q u is radial) and the complete energy
        ang = float(Q0[0] * V0[1] - Q0[1] * V0[0])
        energy = shield.energy(Q0, V0)
        turn = abs(ang) / np.sqrt(2 * energy)  # radial turning point, if > 1
        for sign, color in ((1.0, "C0"), (-1.0, "C1")):  # the caption's path and its mirror image in y = 0
            run = rollout(shield, Q0 * [1, sign], V0 * [1, sign], args.duration)
            r = np.hypot(run.q[:, 0], run.q[:, 1])
            assert run.stopped is None, run.stopped
            assert np.all(r > 1.0), "entered the disk"
            ax[0].plot(run.q[:, 0], run.q[:, 1], style, color=color, label=label if sign > 0 else None)
            if sign > 0:
                ax[1].semilogy(run.t, r - 1.0, style, color="k", label=label)
        if turn > 1.0:
            if r[-1] > r.min():  # past the turning point (a short --duration may stop before it)
                assert np.isclose(r.min(), turn, rtol=1e-4), "the fly-by does not turn at |L| / sqrt(2E)"
            print(f"{label}: turns at r = |L|/sqrt(2E) = {turn:.5f} m, leaves to r = {r[-1]:.3f} m")
        else:
            print(f"{label}: |L|/sqrt(2E) = {turn:.3f} < 1, r - 1 = {r[-1] - 1:.3g} m at t = {run.t[-1]:g} s")
    ax[0].set_aspect("equal")
    ax[0].set_xlim(-2.2, 2.5)
    ax[0].set_ylim(-2.0, 2.0)
    ax[0].set_xlabel("x [m]")
    ax[0].set_ylabel("y [m]")
    ax[0].legend(fontsize=8, loc="lower right")
    ax[0].set_title("x(0)=-2, y(0)=±0.2, x'(0)=1, y'(0)=±0.53")
    ax[1].set_xlabel("t [s]")
    ax[1].set_ylabel("r - 1 [m]")
    ax[1].legend(fontsize=8)
    ax[1].set_title("distance to the obstacle")
    save(fig, args.output)


if __name__ == "__main__":
    main()
