"""Landing-type trajectory: x'' = 0, y'' = u - g with the proper map f = ln y keeps y > 0."""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib.pyplot as plt
import numpy as np
from _common import parse, rollout, save

from jointshield import paper


def main(argv: Sequence[str] | None = None) -> None:
    args = parse(__doc__, 10.0, "figures/paper/landing.png", argv)
    shield = paper.landing()
    # the caption's initial state; y decays exponentially, so its absolute tolerance is tiny
    run = rollout(shield, [0.5, 0.5], [0.5, 1.0], args.duration, atol=[1e-12, 1e-200, 1e-12, 1e-200])
    y, ydot = run.q[:, 1], run.v[:, 1]
    printed = (9.81 * y + ydot**2) / (y**3 + y)
    assert run.stopped is None, run.stopped
    assert np.all(y > 0.0), "y left the half plane"
    assert np.allclose(run.u[:, 0], printed, rtol=1e-8), "the printed law differs from the general machinery"
    assert np.ptp(run.energy) < 1e-6 * abs(run.energy[0]), "the complete system's energy is not conserved"
    fig, ax = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    ax[0].plot(run.t, y)
    ax[0].set_ylabel("y [m]")
    ax[0].set_title("Landing, f = ln y; x(0)=0.5, y(0)=0.5, x'(0)=0.5, y'(0)=1")
    ax[1].semilogy(run.t, y)
    ax[1].set_ylabel("y [m] (log)")
    ax[2].plot(run.t, run.u[:, 0], label="u (general path)")
    ax[2].plot(run.t, printed, "--", label="u = (g y + y'²)/(y³ + y)")
    ax[2].set_ylabel("u [N]")
    ax[2].set_xlabel("t [s]")
    ax[2].legend()
    print(f"min y = {y.min():.3e} m; energy drift {np.ptp(run.energy):.1e} J")
    save(fig, args.output)


if __name__ == "__main__":
    main()
