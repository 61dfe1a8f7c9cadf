"""Shared plumbing of the paper's example scripts: flags, integration and figure output."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402

from jointshield.general import GeneralShield  # noqa: E402


def parse(doc: str, duration: float, output: str, argv: Sequence[str] | None) -> argparse.Namespace:
    """Parse ``--duration`` [s] and ``--output`` (figure path)."""
    parser = argparse.ArgumentParser(description=doc)
    parser.add_argument("--duration", type=float, default=duration, help="simulated time [s] (default %(default)s)")
    parser.add_argument("--output", type=Path, default=Path(output), help="figure path (default %(default)s)")
    return parser.parse_args(argv)


@dataclass
class Run:
    """A closed-loop rollout: times (k,), positions and velocities (k, nv), inputs (k, m), energies (k,)."""

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    u: np.ndarray
    energy: np.ndarray
    stopped: str | None


def rollout(
    shield: GeneralShield,
    q0: Sequence[float],
    v0: Sequence[float],
    duration: float,
    *,
    w: Callable[[float, np.ndarray, np.ndarray], np.ndarray] | None = None,
    u_nom: Callable[[float, np.ndarray, np.ndarray], np.ndarray] | None = None,
    stop: Callable[[np.ndarray, np.ndarray], float] | None = None,
    samples: int = 2001,
    rtol: float = 1e-10,
    atol: float | Sequence[float] = 1e-12,
) -> Run:
    """Integrate the closed loop with DOP853; ``stop(q, v) -> float`` ends it where it crosses zero."""
    nv = shield.nv

    def inputs(t: float, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray | None, np.ndarray | None]:
        return (None if u_nom is None else u_nom(t, q, v)), (None if w is None else w(t, q, v))

    shown = [0.0]  # progress on stderr: a line each tenth of the simulated time

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        if t >= shown[0] + 0.1 * duration:
            shown[0] = t
            print(f"  t = {t:.1f} / {duration:g} s", file=sys.stderr, flush=True)
        q, v = y[:nv], y[nv:]
        un, ww = inputs(t, q, v)
        return np.concatenate([v, shield.acceleration(q, v, un, ww, t=t)])

    events = []
    if stop is not None:

        def event(t: float, y: np.ndarray) -> float:
            return float(stop(y[:nv], y[nv:]))

        event.terminal = True  # type: ignore[attr-defined]
        events.append(event)
    sol = solve_ivp(
        rhs,
        (0.0, duration),
        np.concatenate([q0, v0]).astype(float),
        method="DOP853",
        t_eval=np.linspace(0.0, duration, samples),
        rtol=rtol,
        atol=atol,
        events=events or None,
    )
    ts = np.asarray(sol.t, dtype=float)
    ys = np.asarray(sol.y, dtype=float).reshape(2 * nv, -1).T
    stopped = None
    if events and sol.t_events[0].size:
        ts = np.append(ts, sol.t_events[0][0])
        ys = np.vstack([ys, sol.y_events[0][0]])
        stopped = f"stop condition at t = {sol.t_events[0][0]:.6g} s"
    elif sol.status != 0:
        stopped = f"integration failed at t = {ts[-1] if ts.size else 0.0:.6g} s: {sol.message}"
    us, es = [], []
    for t, y in zip(ts, ys, strict=True):
        q, v = y[:nv], y[nv:]
        try:
            un, ww = inputs(t, q, v)
            st = shield.evaluate(q, v, un, ww, t=t)
            us.append(st.u)
            es.append(st.energy)
        except Exception:  # noqa: BLE001 - the final sample may sit on a singular set
            us.append(np.full(len(us[-1]) if us else 1, np.nan))
            es.append(np.nan)
    return Run(ts, ys[:, :nv], ys[:, nv:], np.array(us), np.array(es), stopped)


def save(fig, output: Path) -> None:  # type: ignore[no-untyped-def]
    """Write the figure, creating the directory."""
    output.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(output, dpi=120)
    print(f"wrote {output}")
