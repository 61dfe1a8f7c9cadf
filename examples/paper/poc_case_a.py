"""Pendulum on a cart, case a): hanging pendulum, cart kept in |s| < 1 by f = arcsin(s), with and without damping."""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib.pyplot as plt
import numpy as np
from _common import parse, rollout, save

from jointshield import paper
from jointshield.barriers import Atanh

KD = 0.3


def main(argv: Sequence[str] | None = None) -> None:
    args = parse(__doc__, 40.0, "figures/paper/poc_case_a.png", argv)
    shield, proper = paper.case_a(), paper.case_a(Atanh())
    # the caption's [phi, s, phi', s'] = [0.25, 0, 0, 0.03], phi read as the offset from the hanging state pi;
    # Pinocchio's q is (s, phi)
    q0, v0 = [0.0, np.pi + 0.25], [0.03, 0.0]

    def edge(q: np.ndarray, v: np.ndarray) -> float:
        return 1.0 - 1e-9 - abs(q[0])

    runs = {
        "conservative, arcsin": rollout(shield, q0, v0, args.duration, stop=edge),
        f"damped kd = {KD}, arcsin": rollout(shield, q0, v0, args.duration, w=lambda t, q, v: np.array([-KD * v[0]])),
        "conservative, atanh": rollout(proper, q0, v0, args.duration, stop=edge),
    }
    fig, ax = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    for label, run in runs.items():
        assert np.all(np.abs(run.q[:, 0]) < 1.0), "the cart left |s| < 1"
        if not label.startswith("conservative, arcsin"):
            assert run.stopped is None, run.stopped
        else:
            # arcsin is bounded, not proper: the cart drifts (double zero root) and reaches |s| = 1
            # in finite time; the script reports when, instead of asserting the paper's |s| < 1 for all t
            print(f"{label}: {run.stopped or 'did not reach |s| = 1 in this horizon'}")
        ax[0].plot(run.t, run.q[:, 1] - np.pi, label=label)
        ax[1].plot(run.t, run.q[:, 0], label=label)
        ax[2].plot(run.t, run.energy, label=label)
        print(f"{label}: max |s| = {np.abs(run.q[:, 0]).max():.4f} m, final E = {run.energy[-1]:.6f} J")
    cons, damped, _ = runs.values()
    assert np.nanmax(cons.energy) - np.nanmin(cons.energy) < 1e-6, (
        "the conservative closed loop does not conserve the complete energy"
    )
    assert np.all(np.diff(damped.energy) < 1e-9), "u_dis = -kd s' does not dissipate the complete energy"
    if args.duration >= 20.0:
        assert abs(damped.q[-1, 1] - np.pi) < 0.5 * 0.25, "the damped pendulum does not settle towards phi = pi"
    ax[0].set_ylabel("phi - pi [rad]")
    ax[1].set_ylabel("s [m]")
    ax[2].set_ylabel("E [J]")
    ax[2].set_xlabel("t [s]")
    ax[0].legend()
    ax[0].set_title("Case a): [phi - pi, s, phi', s'](0) = [0.25, 0, 0, 0.03], f = arcsin(s)")
    save(fig, args.output)


if __name__ == "__main__":
    main()
