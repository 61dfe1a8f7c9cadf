"""Run a 5 s, 1 kHz Panda demo shielded and unshielded, export HTML and PNG, print time and size."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import jointshield as js
from jointshield import viz


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--duration", type=float, default=5.0, help="length of each run [s] (default 5)")
    parser.add_argument("--output", default="panda_export", help="output directory (default panda_export)")
    args = parser.parse_args()

    robot = js.Robot.from_example("panda")
    shield = js.Shield(robot)
    q0 = robot.neutral()
    pd = js.JointPD(robot, robot.past_limit_target(0.3))  # 0.3 rad past every upper limit

    start = time.perf_counter()
    runs = {}
    for label, controller in (("shielded", shield.wrap(pd)), ("unshielded", pd)):
        print(f"simulating the {label} run ({args.duration:g} s at 1 kHz) ...", flush=True)
        runs[label] = js.simulate(robot, controller, q0, None, args.duration, 1e-3, label=label)
    sim_s = time.perf_counter() - start
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    for label, tr in runs.items():
        tr.save(out / f"{label}.npz")
        print(f"{label:>10}: min margin {tr.min_margin.min():+.3f} rad, violated: {tr.violated}")

    print("writing the HTML animation and the figure ...", flush=True)
    start = time.perf_counter()
    res = viz.export_html(robot, runs, out / "panda.html", shield=shield)
    html_s = time.perf_counter() - start
    start = time.perf_counter()
    viz.plot(runs, robot, out / "panda.png", shield=shield)
    plot_s = time.perf_counter() - start

    print(f"simulation: {sim_s:.1f} s for 2 x {args.duration:g} s at 1 kHz")
    size_mb = res.size_bytes / 1e6
    print(f"HTML export: {html_s:.2f} s, {size_mb:.2f} MB, {res.frames} frames, {res.duration:.2f} s -> {res.path}")
    print(f"figure: {plot_s:.2f} s -> {out / 'panda.png'}")


if __name__ == "__main__":
    main()
