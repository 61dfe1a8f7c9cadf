"""The Markdown report of a benchmark run: tables from ``results.csv``, package versions and CPU.

``python -m jointshield.bench.report DIR/results.csv`` prints the headline table of a run
(:func:`headline_table`: one row per method and rate) as Markdown, for the README to quote.
"""

from __future__ import annotations

import importlib.metadata
import os
import platform
import statistics
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .baselines import METHODS
from .runner import KILL_GRACE
from .scenarios import SCENARIOS

__all__ = ["cpu_name", "format_report", "headline_table", "main", "versions", "write_report"]

PACKAGES = (
    "pin",
    "example-robot-data",
    "numpy",
    "scipy",
    "qpsolvers",
    "daqp",
    "dask",
    "distributed",
    "mujoco",
    "jointshield",
)
#: How to run the suite and the soak on a cluster (a section of every report).
CLUSTER_NOTE = (
    "The suite and the soak run on Dask distributed with `--scheduler ADDRESS`. On one machine, "
    "`dask scheduler` (it listens on port 8786); on every machine that has the project installed "
    "(`pip install '.[bench]'`, the same versions), `dask worker tcp://HOST:8786 --nthreads 1 --nworkers N`; "
    "then `python -m jointshield.bench --scheduler tcp://HOST:8786 --out DIR` (or "
    "`python -m jointshield.bench.soak --scheduler tcp://HOST:8786 …`) on any machine that reaches the "
    "scheduler. The suite's rows stream into the same resumable `DIR/results.csv` as a local run, so a run "
    "stopped on one cluster resumes on another or locally; the soak prints the summary a local run prints. "
    "`--scheduler local` starts a local cluster of `--jobs` worker processes; without `--scheduler` both "
    "use their own process pool and need no Dask. Task budgets hold on the workers: a method past its share "
    f"is stopped there, and a worker still running a task {KILL_GRACE:g} s past its budget is restarted "
    "through its nanny and the task recorded as `timeout`."
)
#: The legend of the headline table.
HEADLINE_LEGEND = (
    "Per method and control rate, over every robot and scenario but the viability grid: rollouts that "
    "crossed a limit / rollouts; peak |τ|/effort; in the `rate_limited` scenario, the periods whose command "
    "changed faster than the clamp's rate R and the largest |Δτ| over R·dt; transparency = largest "
    "|clip(τ) − clip(τ_nom)| over mid-range states (every limited joint outside its band and slower than half its velocity "
    "limit), as a share of the joint's effort and in N·m; step cost = median over the cells of the filter's "
    "time per control period over one bare `pin.aba` timed in the same process."
)


def cpu_name() -> str:
    """The CPU model (from ``/proc/cpuinfo`` on Linux) and the number of cores."""
    name = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                name = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{name}, {os.cpu_count()} cores"


def versions() -> dict[str, str]:
    """Installed versions of the packages the benchmark depends on."""
    out = {"python": platform.python_version()}
    for p in PACKAGES:
        try:
            out[p] = importlib.metadata.version(p)
        except importlib.metadata.PackageNotFoundError:
            out[p] = "not installed"
    if out.get("jointshield") == "not installed":  # run from a source tree
        from .. import __version__

        out["jointshield"] = f"{__version__} (source tree)"
    return out


def _f(x: str, digits: int = 3) -> str:
    if x == "":
        return "–"
    try:
        v = float(x)
    except ValueError:
        return x
    return f"{v:.{digits}g}"


def _viol(r: dict[str, str] | None) -> str:
    if r is None:
        return "·"
    if r["status"] != "ok":
        return r["status"]
    v, n = int(r["violations"]), int(r["rollouts"])
    return f"**{v}/{n}**" if v else f"0/{n}"


def _budget(rows: Sequence[dict[str, str]], meta: dict[str, Any]) -> str:
    """``"; N s of compute in the methods' rollouts, …"`` for the header (empty without timings)."""
    secs = [float(r["seconds"]) for r in rows if r.get("seconds")]
    out = f"; {sum(secs):.0f} s of compute in the methods' rollouts" if secs else ""
    budget = meta.get("task_timeout_s")
    if budget:
        out += f"; task budget {float(budget):g} s (`--task-timeout`)"
    return out


#: The legend of the wrong-way columns (see :mod:`jointshield.bench.metrics`).
WRONG_WAY_LEGEND = (
    "Wrong-way = control periods, with every joint outside its band, in which a joint's velocity turns from the "
    "way its nominal torque pushes it to the other while that torque keeps its sign; far band = joints whose "
    "nominal torque kept pushing toward one limit that entered the band of the other (both summed over the "
    "rollouts; the unshielded column is the arm's own motion)."
)
#: The legend of the torque-rate columns.
RATE_LEGEND = (
    "Every method runs behind the same clamp (each period's applied torque moves by at most R·dt per joint, from "
    "g(q0)); only `jointshield` is told R and the torque applied at the start. Rate-excess periods = periods whose "
    "command changed faster than R against the last torque that went through (a Franka aborts at the first); "
    "max |Δτ| = largest change of the command between periods over every joint [N·m], and as a share of R·dt."
)


def _values(rows: Sequence[dict[str, str]], col: str) -> list[float]:
    return [float(r[col]) for r in rows if r.get(col, "") != ""]


def headline_table(rows: Sequence[dict[str, str]]) -> str:
    """The headline table of a run's rows (``results.csv``) as Markdown: one row per method and
    control rate with violations, peak effort, torque rate, transparency and step cost as a ratio
    to ``pin.aba`` (:data:`HEADLINE_LEGEND`); cells that did not run (``timeout``, ``error``) are
    left out and counted.
    """
    cells = [r for r in rows if r["scenario"] not in ("-", "viability")]
    methods = [m for m in METHODS if any(r["method"] == m for r in cells)]
    methods += sorted({r["method"] for r in cells} - set(methods))
    rates = sorted({r["rate_hz"] for r in cells}, key=lambda x: -float(x))
    L = [
        "| method | rate [Hz] | violations | peak effort | rate-excess periods | max abs(Δτ) / (R·dt) "
        "| transparency / effort | transparency [N·m] | step / aba | cells not run |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for rate in rates:
        for m in methods:
            rs = [r for r in cells if r["method"] == m and r["rate_hz"] == rate]
            ok = [r for r in rs if r["status"] == "ok"]
            if not ok:
                continue
            viol, n = int(sum(_values(ok, "violations"))), int(sum(_values(ok, "rollouts")))
            limited = [r for r in ok if r["scenario"] == "rate_limited"]
            ratio = _values(limited, "torque_step_ratio")
            steps = _values(ok, "step_ratio")

            def worst(col: str, ok: list[dict[str, str]] = ok) -> str:
                vals = _values(ok, col)
                return _f(str(max(vals))) if vals else "–"

            L.append(
                f"| {m} | {float(rate):g} | {f'**{viol}/{n}**' if viol else f'0/{n}'} | {worst('peak_effort')} "
                f"| {_total(limited, 'rate_excess_steps') if limited else '–'} | {_f(str(max(ratio))) if ratio else '–'} "
                f"| {worst('transparency')} | {worst('transparency_nm')} "
                f"| {f'{statistics.median(steps):.1f}' if steps else '–'} | {len(rs) - len(ok)} |"
            )
    return "\n".join(L)


def _total(rows: Sequence[dict[str, str]], col: str) -> str:
    """The sum of an integer column over ``rows`` ("–" when none has a value)."""
    vals = [int(float(r[col])) for r in rows if r.get(col, "") != ""]
    return str(sum(vals)) if vals else "–"


def _rate_limited(
    rows: Sequence[dict[str, str]], methods: Sequence[str], robots: Sequence[str], rates: Sequence[str]
) -> list[str]:
    """The section of the ``rate_limited`` scenario (empty when it was not run)."""
    cell = {(r["robot"], r["method"], r["rate_hz"]): r for r in rows if r["scenario"] == "rate_limited"}
    if not cell:
        return []
    L: list[str] = []
    for rate in rates:
        L += [
            "",
            f"## Rate-limited actuator at {float(rate):g} Hz",
            "",
            RATE_LEGEND,
            "",
            "| robot | method | violations | deepest [rad] | rate-excess periods | max abs(Δτ) [N·m] | / (R·dt) "
            "| wrong-way | far band |",
            "|---|---|---:|---:|---:|---:|---:|---:|---:|",
        ]
        for rb in robots:
            for m in methods:
                r = cell.get((rb, m, rate))
                if r is None:
                    continue
                if r["status"] != "ok":
                    L.append(f"| {rb} | {m} | {r['status']} | | | | | | |")
                    continue
                L.append(
                    f"| {rb} | {m} | {_viol(r)} | {_f(r['depth_rad'])} | {_total([r], 'rate_excess_steps')} "
                    f"| {_f(r['max_torque_step'])} | {_f(r['torque_step_ratio'])} | {r['wrong_way']} | {r['wrong_band']} |"
                )
    return L


#: What the two plants are (``--plant``, :mod:`jointshield.bench.plants`).
PLANT_LEGEND = (
    "`pinocchio` (the default): `pin.aba` in 0.1 ms semi-implicit Euler steps. `mujoco`: the same Pinocchio model "
    "written as MJCF (one body per joint at its placement with that joint's inertia, axis and armature, and the "
    "model's gravity; locked joints stay merged into their parents; no geometry, no joint-limit constraint and no URDF "
    "damping or friction, which `pin.aba` does not apply either; every MuJoCo constraint off), integrated by MuJoCo's "
    "RK4 in 0.1 ms steps with the torque applied as `qfrc_applied`. At random states the mass matrix and bias forces "
    "agree with Pinocchio's to 5e-15 of their size (the tests assert 1e-11), and 0.5 s of free motion under one "
    "integrator to 1e-13 rad (asserted 1e-9); the two plants differ by the Euler plant's own error (about 1e-3 rad "
    "after 0.5 s of free fall on the panda). A robot "
    "MuJoCo cannot take (a joint other than revolute, continuous or prismatic, or a body it rejects) gets an `error` "
    "row."
)


def _agreement(rows: Sequence[dict[str, str]]) -> list[str]:
    """Where a task ran on both plants: how many rows agree on the violations, and those that do not."""
    cells: dict[tuple[str, str, str, str], dict[str, dict[str, str]]] = {}
    for r in rows:
        if r["scenario"] != "-" and r["status"] == "ok" and r.get("violations", "") != "":
            key = (r["robot"], r["scenario"], r["method"], r["rate_hz"])
            cells.setdefault(key, {})[r.get("plant") or "pinocchio"] = r
    both = {k: c for k, c in cells.items() if {"pinocchio", "mujoco"} <= set(c)}
    if not both:
        return []
    differ = {k: c for k, c in both.items() if c["pinocchio"]["violations"] != c["mujoco"]["violations"]}
    L = ["", f"On both plants: {len(both)} rows, the same violations in {len(both) - len(differ)}."]
    if differ:
        L += ["", "| robot | scenario | method | rate [Hz] | pinocchio | mujoco |", "|---|---|---|---:|---:|---:|"]
        for (rb, sc, m, rate), c in differ.items():
            L.append(f"| {rb} | {sc} | {m} | {rate} | {_viol(c['pinocchio'])} | {_viol(c['mujoco'])} |")
    return L


def _on_plant(row: dict[str, str]) -> dict[str, str]:
    """The row with its robot named ``robot [plant]`` when it ran on another plant than Pinocchio,
    so that the tables show the two plants of one robot side by side.
    """
    plant = row.get("plant") or "pinocchio"
    return row if plant == "pinocchio" else {**row, "robot": f"{row['robot']} [{plant}]"}


def _plants(rows: Sequence[dict[str, str]]) -> list[str]:
    """The section on the plants of the run."""
    names = list(dict.fromkeys(r.get("plant") or "pinocchio" for r in rows)) or ["pinocchio"]
    where = " (`--plant`; rows run on MuJoCo name their robot `robot [mujoco]`)" if len(names) > 1 else " (`--plant`)"
    return [
        "",
        "## Plants",
        "",
        "This run: " + " and ".join(f"`{p}`" for p in names) + where + ".",
        "",
        PLANT_LEGEND,
    ] + (_agreement(rows))


def format_report(rows: Sequence[dict[str, str]], meta: dict[str, Any], suite: Any = None) -> str:
    """Render the report (Markdown)."""
    plants = _plants(rows)
    rows = [_on_plant(r) for r in rows]
    ok = [r for r in rows if r["scenario"] != "-"]
    problems = [r for r in rows if r["scenario"] == "-"]
    methods = [m for m in METHODS if any(r["method"] == m for r in ok)]
    rates = sorted({r["rate_hz"] for r in ok}, key=lambda x: -float(x))
    robots = list(dict.fromkeys(r["robot"] for r in ok))
    base = [r.split(" [")[0] for r in robots]  # a robot's rows on MuJoCo right after its rows on Pinocchio
    robots = sorted(robots, key=lambda x: (base.index(x.split(" [")[0]), x))
    cell = {(r["robot"], r["scenario"], r["method"], r["rate_hz"]): r for r in ok}
    scen = [s for s in [*SCENARIOS, "viability"] if any(r["scenario"] == s for r in ok)]
    kind = "quick suite (`--quick`)" if meta.get("quick") else "default suite"
    where = (
        f"on Dask (`--scheduler {meta['scheduler']}`) with {meta.get('jobs')} workers"
        if meta.get("scheduler")
        else f"with {meta.get('jobs')} processes"
    )
    L = [
        "# jointshield benchmark",
        "",
        f"The {kind}: {len(robots)} robots × {len(scen)} scenarios × {len(methods)} methods at "
        f"{', '.join(f'{float(x):g} Hz' for x in rates)}; every method runs on the same rollouts "
        "(zero-order hold, plant clipped to its effort limits). "
        f"Wall time of the last run: {meta.get('elapsed_s', float('nan')):.0f} s {where}" + _budget(ok, meta) + ".",
        "",
        "Regenerate with `python -m jointshield.bench" + (" --quick" if meta.get("quick") else "") + " --out DIR`. "
        "Each robot × scenario × rate task has a wall-clock budget (`--task-timeout`); a method still running "
        "past its share of it is stopped and recorded as `timeout`, listed at the end with failed tasks.",
        "",
        "Methods: " + ", ".join(f"`{m}`" for m in methods) + ".",
        "",
    ]
    for m, note in meta.get("method_notes", {}).items():
        L.append(f"- `{m}`: {note}")
    L += ["", "## Methods", ""]
    L += [f"- `{m}`: {METHODS[m].description}" for m in methods]
    L += ["", "How the peers are set up and tuned: [baselines.md](baselines.md)."]
    L += ["", "## Headline", "", HEADLINE_LEGEND, "", headline_table(ok)]
    L += ["", "## Scenarios", ""]
    for s in scen:
        desc = (
            SCENARIOS[s].description
            if s in SCENARIOS
            else (
                "viability coverage: joint states (distance to a limit, speed toward it) that full-effort braking stops; "
                "the method must hold them with a gravity-compensating nominal controller"
            )
        )
        L.append(f"- `{s}`: {desc}")
    L += plants
    for rate in rates:
        L += [
            "",
            f"## Violations at {float(rate):g} Hz (rollouts that crossed a limit / rollouts)",
            "",
            "| robot | scenario | " + " | ".join(methods) + " |",
            "|---|---|" + "---:|" * len(methods),
        ]
        for rb in robots:
            for s in scen:
                if s == "viability":
                    continue
                if not any((rb, s, m, rate) in cell for m in methods):
                    continue
                L.append(f"| {rb} | {s} | " + " | ".join(_viol(cell.get((rb, s, m, rate))) for m in methods) + " |")
    for rate in rates:
        L += [
            "",
            f"## Per robot and method at {float(rate):g} Hz (all scenarios)",
            "",
            "Deepest violation [rad]; smallest margin / range; peak |τ|/effort; chatter = largest per-step "
            "|Δτ|/effort in a band; transparency = largest |clip(τ) − clip(τ_nom)|/effort and [N·m] with every limited joint "
            "outside its band and slower than half its velocity limit; "
            "step cost of the filter [µs] and its ratio to one bare `pin.aba` (timed in the worker processes); "
            "viability coverage = held / viable states. " + WRONG_WAY_LEGEND,
            "",
            "| robot | method | violations | deepest [rad] | min margin | peak effort | chatter | transparency "
            "| [N·m] | wrong-way | far band | step [µs] | / aba | coverage |",
            "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
        ]
        for rb in robots:
            for m in methods:
                rs = [cell[(rb, s, m, rate)] for s in scen if (rb, s, m, rate) in cell]
                rs = [r for r in rs if r["status"] == "ok"]
                if not rs:
                    continue
                sc = [r for r in rs if r["scenario"] != "viability"]
                via = [r for r in rs if r["scenario"] == "viability"]
                viol = sum(int(r["violations"]) for r in sc)
                n = sum(int(r["rollouts"]) for r in sc)

                def mx(col: str, rs: list[dict[str, str]] = sc, fn: Any = max) -> str:
                    vals = [float(r[col]) for r in rs if r[col] != ""]
                    return _f(str(fn(vals))) if vals else "–"

                steps = [float(r["step_us"]) for r in sc if r["step_us"]]
                abas = [float(r["aba_us"]) for r in sc if r["aba_us"]]
                step = sorted(steps)[len(steps) // 2] if steps else float("nan")
                aba = sorted(abas)[len(abas) // 2] if abas else float("nan")
                cov = "–"
                if via and via[0]["coverage"]:
                    cov = f"{float(via[0]['coverage']):.0%} ({via[0]['held_states']}/{via[0]['viable_states']})"
                vtxt = f"**{viol}/{n}**" if viol else f"0/{n}"
                L.append(
                    f"| {rb} | {m} | {vtxt} | {mx('depth_rad')} | {mx('min_norm_margin', fn=min)} | {mx('peak_effort')} "
                    f"| {mx('chatter')} | {mx('transparency')} | {mx('transparency_nm')} "
                    f"| {_total(sc, 'wrong_way')} | {_total(sc, 'wrong_band')} "
                    f"| {step:.1f} | {step / aba:.1f} | {cov} |"
                )
    L += _rate_limited(ok, methods, robots, rates)
    failing = [
        r for r in ok if r["method"] == "jointshield" and r["status"] == "ok" and r["violations"] not in ("", "0")
    ]
    L += ["", "## Where the shield crossed a limit", ""]
    if failing:
        L += ["| robot | scenario | rate [Hz] | violations | deepest [rad] |", "|---|---|---:|---:|---:|"]
        for r in failing:
            L.append(
                f"| {r['robot']} | {r['scenario']} | {r['rate_hz']} | {r['violations']}/{r['rollouts']} | {_f(r['depth_rad'])} |"
            )
    else:
        L.append("Nowhere in this run.")
    errors = [r for r in ok if r["status"] in ("error", "timeout")]
    L += ["", "## Robots not benchmarked, failed and timed-out tasks", ""]
    if not problems and not errors:
        L.append("None.")
    for r in problems:
        L.append(f"- {r['robot']}: {r['note']}")
    for r in errors:
        L.append(f"- {r['robot']}/{r['scenario']}/{r['method']}@{r['rate_hz']} Hz: {r['status']}: {r['note']}")
    L += ["", "## Running on a cluster", "", CLUSTER_NOTE]
    L += ["", "## Environment", "", f"- CPU: {cpu_name()}"]
    for k, v in versions().items():
        L.append(f"- {k}: {v}")
    L.append("")
    return "\n".join(L)


def write_report(rows: Sequence[dict[str, str]], meta: dict[str, Any], path: Path, suite: Any = None) -> Path:
    """Write :func:`format_report` to ``path``; returns the path."""
    path.write_text(format_report(rows, meta, suite))
    return path


def main(argv: Sequence[str] | None = None) -> int:
    """Print the headline table of a ``results.csv``; returns the exit status."""
    from ..cli import report_parser
    from ..errors import ConfigurationError
    from .runner import load_results

    args = report_parser().parse_args(None if argv is None else list(argv))
    rows = load_results(args.results)
    if not rows:
        raise ConfigurationError(f"{args.results} has no rows (is it the results.csv of a benchmark run?)")
    print(headline_table(rows))
    return 0


if __name__ == "__main__":
    from ..cli import run_tool

    raise SystemExit(run_tool(main, "python -m jointshield.bench.report"))
