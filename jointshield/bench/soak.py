r"""Soak test: randomised adversarial rollouts of the shield per arm.

Run ``python -m jointshield.bench.soak --robots panda ur5 ur10 xarm7 --rollouts 10000 --jobs N --seed S``;
replay one rollout with ``--robots ROBOT --replay SEED`` (the seed printed for it, with the same
``--faults`` and ``--shield``). ``--scheduler tcp://host:8786`` runs the rollouts on a Dask
cluster (``--scheduler local``: a local one of ``--jobs`` processes; see
:mod:`jointshield.bench.cluster`), with the same results as the local processes.

Each rollout (0.3–1 s; longer when it starts outside the held range, see below) draws from its
own seed: a start with every limited joint inside, near (in its band), exactly on, or beyond (up
to 0.05 rad) a limit, and a random speed up to ``v_max`` (toward the nearer limit no faster than
half the speed full braking stops in the remaining distance); a nominal controller (joint PD
with a target up to 0.5 rad past the limits and stiffness up to 2000 N·m/rad, bang-bang with
random signs, random torques up to 3× the effort limits switched every 20–100 ms, gravity
compensation); and faults, each drawn independently and combined. Two fault profiles (``--faults``):

``envelope`` (default): the faults the shield is documented to hold under, all at once: Gaussian
noise on q up to 1e-3 rad and on v up to 1e-2 rad/s, one control period of delay at 1 kHz, a
250 Hz loop (without delay), a plant whose inertias are off by ±20 %, and an external
disturbance torque on the joints of up to 10 % of each effort limit (``simulate(external=…)``:
added after the plant clips the shield's torque, since it is not the actuators'), scaled down
where needed so that it changes no joint's speed by more than 5 % of its velocity limit in one
period (through the plant's inverse inertia, coupling included: a light wrist without its rotor
inertia in the URDF is thrown by far less than 10 % of a shoulder's effort).

The shield (``--shield told``, the default) is the default one told what a user of such a loop
knows: its delay (``latency``) and the bound of the inertia error (``inertia_error=0.2``), with
the wider margin that error calls for (``margin=0.02`` rad, :data:`TOLD_MARGIN`);
``--shield default`` runs ``Shield(robot, control_dt=…)`` as it comes.

``wide``: the same faults without those restrictions (delay at 250 Hz, the disturbance at up
to 10 % of effort on every joint, not scaled, and added to the command, so the plant clips it
with a saturated torque: a steady push against a joint held at full effort), to find where the
guarantee ends.

The rate-limited actuator (``--rate-limited P``, default 0: never) is one more fault, drawn
for a share ``P`` of the rollouts from a stream of the seed of its own, so the other draws, and
every rollout that does not draw it, are as without it: the plant behind a clamp of each
period's applied torque to :math:`R\,\Delta t` per joint (:class:`~jointshield.Actuator`,
:math:`R` from :func:`~jointshield.bench.scenarios.torque_rate_for`: 1000 N·m/s on the panda,
5 effort limits per second elsewhere), starting from the model's :math:`g(q_0)`, in half of
those rollouts after libfranka's 100 Hz low-pass filter (:data:`RATE_CUTOFF`). The told shield
is then also told the rate (``torque_rate=R``), the torque applied at the start
(``reset(applied=g(q0))``) and, behind the filter, the filter (``filter_cutoff``), and the
start's speeds toward a limit are
bounded by the distance the rate-limited brake needs
(:func:`~jointshield.shield.braking.stopping_distance`); ``--shield default`` is not told. In
``wide``, the disturbance on the command goes through the clamp with it. The result records the periods the actuator counted as too fast (``rate_excess_steps``)
and the largest change of the shield's own torque over :math:`R\,\Delta t`
(``torque_step_ratio``; behind a told filter, of the filter's output the shield decided).

A rollout *violates* when a limited joint is outside its URDF limits after every joint has been
inside the range the shield holds (at least half its ``margin`` inside the URDF limits), or when
that never happens. A rollout whose start has a joint outside that range runs at least
:func:`return_time` (the time the shield's recovery plans to take) plus ``HELD_TIME``.
A joint that starts beyond that range, on a URDF limit or past it, is not a
violation until the shield has brought it back, but a joint that starts inside its URDF limits
and is pushed past them before that moment is a *start excursion*, counted and reported apart.
It is *non-finite* when the shield returns a NaN/inf torque or raises.
"""

from __future__ import annotations

import math
import multiprocessing
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from functools import cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..actuator import Actuator, gravity
from ..controllers import BangBang, GravityCompensation, JointPD
from ..errors import ConfigurationError, JointShieldError
from ..inertia import inverse_mass_matrix, scale_inertias
from ..robot import Robot
from ..shield import Shield
from ..shield.braking import stopping_distance
from ..shield.parameters import MARGIN_SHARE
from ..simulation import simulate
from .scenarios import torque_rate_for

__all__ = [
    "Rollout",
    "RolloutResult",
    "crossings",
    "draw_rollout",
    "main",
    "return_time",
    "run_rollout",
    "run_rollouts",
    "scaled_plant",
]

Array = NDArray[np.float64]

CONTROLLERS = ("pd_past", "bangbang", "random", "gravity")
FAULT_PROFILES = ("envelope", "wide")
#: ``told``: the shield is told the loop's delay and the inertia error (and keeps a wider margin);
#: ``default``: ``Shield(robot)``.
SHIELD_KINDS = ("told", "default")
#: The inertia error the soak's plants are drawn within, and the shield is told of.
INERTIA_ERROR = 0.2
#: The margin [rad] of the told shield (at most 4 % of a joint's range): twice the default, room
#: for a joint held at full effort on the heavier plant that the reaction of other joints braking
#: at their own limits pushes out (with the default 0.01 rad, panda 3429 crosses by 4.2 mm).
TOLD_MARGIN = 0.02
#: How long [s] a rollout that starts outside the held range runs past :func:`return_time`.
HELD_TIME = 0.3
#: Cut-off [Hz] of the actuator's low-pass filter when one is drawn (libfranka's default).
RATE_CUTOFF = 100.0
#: Share of the rate-limited rollouts whose actuator also filters the command.
RATE_FILTER_SHARE = 0.5


@dataclass(frozen=True)
class Rollout:
    """The randomised settings of one rollout (all drawn from ``seed``; in a
    :class:`RolloutResult`, ``duration`` is the length run, at least the one drawn).
    """

    robot: str
    seed: int
    faults: str
    shield: str
    duration: float
    control_dt: float
    controller: str
    kp: float
    start_modes: tuple[str, ...]
    q_noise: float
    v_noise: float
    delay: int
    mass_scale: float
    disturbance: float
    rate_limited: bool = False
    cutoff: float | None = None


@dataclass(frozen=True)
class RolloutResult:
    r"""Outcome of one rollout.

    Attributes
    ----------
    violation_depth:
        Deepest excursion past a URDF limit after the first time every joint was inside the
        shield's range [rad] (0 when none; ``inf`` when that never happened).
    peak_effort_ratio:
        Largest ``|τ|/effort`` of the shield's torque (behind a told filter, of the filter's
        output the shield decided).
    peak_speed_ratio:
        Largest ``|v|/v_max`` over the limited joints (after the first 50 ms).
    finite:
        Every shield torque was finite and no exception was raised.
    error:
        The exception message when one was raised.
    start_excursion:
        Before that time, the deepest excursion past a URDF limit of a joint that started inside
        its URDF limits [rad] (0 when none).
    rate_excess_steps:
        With the rate-limited actuator, the periods whose command changed faster than its rate
        against the last command that went through (0 without it).
    torque_step_ratio:
        With the rate-limited actuator, the largest change of the shield's torque between periods
        (the first against the torque applied at the start; behind a told filter, of the filter's
        output, period by period while the first command is in flight) over :math:`R\,\Delta t`
        (0 without it).
    """

    rollout: Rollout
    violation_depth: float
    peak_effort_ratio: float
    peak_speed_ratio: float
    finite: bool
    error: str = ""
    start_excursion: float = 0.0
    rate_excess_steps: int = 0
    torque_step_ratio: float = 0.0


def scaled_plant(robot: Robot, scale: float) -> Robot:
    """A copy of ``robot`` whose link masses and inertias are multiplied by ``scale``."""
    return Robot(scale_inertias(robot.model, scale), name=f"{robot.name}×{scale:g}")


@cache
def _robot(name: str) -> Robot:
    return Robot.load(name)


@cache
def cached_shield(
    name: str, control_dt: float, latency: int, kind: str, rate_limited: bool = False, cutoff: float | None = None
) -> Shield:
    """The shield of a rollout, built once per robot, period, latency, kind and actuator: the
    told one is told the latency, the inertia error and, behind the rate-limited actuator, its
    rate (:func:`~jointshield.bench.scenarios.torque_rate_for`) and its filter's ``cutoff``; the
    default one nothing.
    """
    if kind == "default":
        return Shield(_robot(name), control_dt=control_dt)
    r = _robot(name)
    margin = np.minimum(TOLD_MARGIN, 2.0 * MARGIN_SHARE * (r.upper - r.lower))
    rate = torque_rate_for(r) if rate_limited else None
    return Shield(
        r,
        control_dt=control_dt,
        latency=latency,
        inertia_error=INERTIA_ERROR,
        margin=margin,
        torque_rate=rate,
        filter_cutoff=cutoff if rate_limited else None,
    )


@cache
def _plant(name: str, scale: float) -> Robot:
    return scaled_plant(_robot(name), scale)


def draw_rollout(
    robot: str, seed: int, faults: str = "envelope", shield_kind: str = "told", rate_limited: float = 0.0
) -> Rollout:
    """Draw the settings of rollout ``seed`` on ``robot`` under the fault profile ``faults``, for
    the shield ``shield_kind`` (one of :data:`SHIELD_KINDS`), with the rate-limited actuator
    drawn with probability ``rate_limited`` (from its own stream of the seed: the other draws do
    not depend on it).
    """
    if not 0.0 <= rate_limited <= 1.0:
        raise ConfigurationError(f"rate_limited must be a probability in [0, 1]; got {rate_limited!r}")
    if faults not in FAULT_PROFILES:
        raise ConfigurationError(f"unknown fault profile {faults!r}; choose from {list(FAULT_PROFILES)}")
    if shield_kind not in SHIELD_KINDS:
        raise ConfigurationError(f"unknown shield {shield_kind!r}; choose from {list(SHIELD_KINDS)}")
    limited, cutoff = _draw_actuator(seed, rate_limited)
    rng = np.random.default_rng(seed)
    r = _robot(robot)
    n = int(r.limited.sum())
    modes = tuple(str(m) for m in rng.choice(["inside", "near", "on", "beyond"], size=n, p=[0.4, 0.3, 0.15, 0.15]))
    duration = float(rng.uniform(0.3, 1.0))
    control_dt = float(rng.choice([1e-3, 4e-3], p=[0.8, 0.2]))
    return Rollout(
        robot=robot,
        seed=seed,
        faults=faults,
        shield=shield_kind,
        duration=duration,
        control_dt=control_dt,
        controller=str(rng.choice(CONTROLLERS, p=[0.4, 0.2, 0.3, 0.1])),
        kp=float(np.exp(rng.uniform(np.log(50.0), np.log(2000.0)))),
        start_modes=modes,
        q_noise=float(rng.uniform(0.0, 1e-3)) if rng.random() < 0.3 else 0.0,
        v_noise=float(rng.uniform(0.0, 1e-2)) if rng.random() < 0.3 else 0.0,
        delay=int(rng.random() < 0.2 and (faults == "wide" or control_dt == 1e-3)),
        mass_scale=float(rng.choice([1.0 - INERTIA_ERROR, 1.0, 1.0 + INERTIA_ERROR], p=[0.15, 0.7, 0.15])),
        disturbance=float(rng.uniform(0.0, 0.1)) if rng.random() < 0.2 else 0.0,
        rate_limited=limited,
        cutoff=cutoff,
    )


def _draw_actuator(seed: int, share: float) -> tuple[bool, float | None]:
    """``(rate_limited, cutoff)``: the rate-limited actuator fault of rollout ``seed``, drawn with
    probability ``share``, and its filter's cut-off [Hz] (``None``: no filter).
    """
    u = np.random.default_rng([seed, 2]).random(2)
    if not u[0] < share:
        return False, None
    return True, RATE_CUTOFF if u[1] < RATE_FILTER_SHARE else None


def stoppable_speed(d: ArrayLike, a_brake: ArrayLike, jerk: ArrayLike, vmax: ArrayLike) -> Array:
    """The largest speed [rad/s], at most ``vmax``, from which the rate-limited brake
    (deceleration ``a_brake`` [rad/s²], jerk ``jerk`` [rad/s³]) stops a joint at rest in
    acceleration within ``d`` [rad] (:func:`~jointshield.shield.braking.stopping_distance`, by
    bisection to 1e-9 of ``vmax``). Elementwise: each entry bisects on its own.
    """
    args = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (d, a_brake, jerk, vmax)))
    shape = args[0].shape
    d, a, j, top = (x.reshape(-1) for x in args)
    lo, hi = np.zeros(d.shape), top.copy()
    zero = np.zeros(d.shape)
    full = stopping_distance(hi, zero, a, j)[0] <= d
    searching = (d > 0.0) & ~full
    while True:
        searching &= hi - lo > 1e-9 * top
        if not searching.any():
            break
        mid = 0.5 * (lo[searching] + hi[searching])
        ok = stopping_distance(mid, zero[searching], a[searching], j[searching])[0] <= d[searching]
        at = np.flatnonzero(searching)
        lo[at[ok]] = mid[ok]
        hi[at[~ok]] = mid[~ok]
    return np.where(d <= 0.0, 0.0, np.where(full, hi, lo)).reshape(shape)


def _start(r: Robot, shield: Shield, ro: Rollout, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A start the shield can be held to: every joint inside its limits moves toward the nearer
    limit no faster than half the speed from which full braking stops it there, nor than covers
    half the distance before the shield's first torque acts (one period, two with a delay), and
    at most ``v_max``; away from it at up to ``v_max``. A joint beyond a limit may move further out.
    """
    q = r.random_configuration(rng, margin=0.0)
    lag = (1 + ro.delay) * ro.control_dt  # time before the shield's first torque has acted [s]
    vmax = r.speed_limit(1.0)
    v = rng.uniform(-1.0, 1.0, r.nv) * vmax
    band = shield.parameters.band
    # (DoF, direction, distance, draw): each speed toward a limit, uniform in [-v_max, its bound]
    # (rng.uniform(lo, hi) is lo + (hi - lo) · rng.random()), drawn here, bounded after the loop
    toward: list[tuple[int, float, float, float]] = []
    for k, i in enumerate(np.flatnonzero(r.limited)):
        lo, up = r.lower[i], r.upper[i]
        upper = rng.random() < 0.5
        sign = 1.0 if upper else -1.0
        mode = ro.start_modes[k]
        if mode == "inside":
            x = q[r.q_index[i]]
            sign = 1.0 if x > 0.5 * (lo + up) else -1.0
            toward.append((int(i), sign, up - x if sign > 0 else x - lo, rng.random()))
            continue
        if mode == "near":
            d = band[i] * rng.uniform(0.0, 1.0) ** 2  # biased toward a hair from the limit
            q[r.q_index[i]] = up - d if upper else lo + d
        elif mode == "on":
            d = 0.0
            q[r.q_index[i]] = up if upper else lo
        else:
            q[r.q_index[i]] = up + rng.uniform(0.0, 0.05) if upper else lo - rng.uniform(0.0, 0.05)
            continue
        toward.append((int(i), sign, d, rng.random()))
    if toward:
        idx, sign_, dist, draw = (np.array(x) for x in zip(*toward, strict=True))
        low = -vmax[idx]
        v[idx] = sign_ * (low + (_toward_max(shield, ro, idx, dist, lag) - low) * draw)
    return q, v


def _toward_max(shield: Shield, ro: Rollout, i: np.ndarray, d: np.ndarray, lag: float) -> Array:
    """The largest start speeds [rad/s] of the DoFs ``i`` toward a limit ``d`` [rad] away: half
    the speed full braking stops in ``d`` (behind the rate-limited actuator, the rate-limited
    brake's of a shield told the rate), half the speed that covers ``d`` in ``lag`` [s], and
    ``v_max``.
    """
    vmax = shield.robot.speed_limit(1.0)[i]
    brake = shield.parameters.brake_acceleration[i]
    jerk = shield.parameters.braking_jerk[i]  # inf for a shield not told of a rate limit
    rated = np.isfinite(jerk) & ro.rate_limited
    stop = np.sqrt(2.0 * brake * d)
    if rated.any():
        stop[rated] = stoppable_speed(d[rated], brake[rated], jerk[rated], 2.0 * vmax[rated])
    return np.minimum(np.minimum(vmax, 0.5 * stop), 0.5 * d / lag)


def return_time(shield: Shield, q: np.ndarray, v: np.ndarray) -> float:
    """The time [s] the shield's recovery plans to take to bring every joint of the state
    ``(q, v)`` that is outside the range :func:`crossings` holds it to (half its margin inside
    the URDF limits) back into it, on the heaviest plant the shield was told of
    (``inertia_error``): per joint, stop its outward speed ``u`` at the shield's braking
    deceleration ``a`` (``ShieldParameters.brake_acceleration``, that plant's), gather the
    recovery speed ``v_rec`` (a quarter of ``v_max``) at ``a``, and cover the distance out, the
    stopping distance and the recovery's ramp at ``v_rec``:
    ``(u + v_rec)/a + (d + u²/(2a) + ramp)/v_rec``. 0 when every joint is inside. A plan, not
    a bound: the filter trades its rows off against each other and against the effort limits.
    """
    r, p = shield.robot, shield.parameters
    lim = np.flatnonzero(r.limited)
    x = q[r.q_index[lim]]
    mg = p.margin[lim]
    upper = x > 0.5 * (r.lower[lim] + r.upper[lim])
    out = np.where(upper, x - (r.upper[lim] - 0.5 * mg), (r.lower[lim] + 0.5 * mg) - x)
    if not (out > 0.0).any():
        return 0.0
    a = p.brake_acceleration[lim]
    v_rec, ramp = p.recovery_speed[lim], p.recovery_ramp[lim]  # the shield's own recovery speed and its ramp
    u = np.maximum(np.where(upper, v[lim], -v[lim]), 0.0)
    t = (u + v_rec) / a + (out + 0.5 * u * u / a + ramp) / v_rec
    return float(np.max(np.where(out > 0.0, t, 0.0)))


def crossings(margin: np.ndarray, held: np.ndarray) -> tuple[float, float]:
    """``(violation depth, start excursion)`` [rad] of a run from its margins to the URDF limits
    ``(N, n)`` (negative: past a limit) and the shield's margin per joint ``(n,)``: the deepest
    crossing after the first sample with every joint at least half its ``held`` margin inside
    (``inf`` when there is none), and before it, the deepest crossing of a joint that started
    inside its limits.
    """
    inside = np.asarray((margin >= 0.5 * held).all(axis=1))
    k = int(np.argmax(inside)) if inside.any() else inside.size
    depth = float(max(0.0, -margin[k:].min())) if k < inside.size else math.inf
    started_in = margin[0] >= 0.0
    excursion = float(max(0.0, -margin[:k, started_in].min())) if k and started_in.any() else 0.0
    return depth, excursion


def run_rollout(
    robot: str,
    seed: int,
    faults: str = "envelope",
    shield_kind: str = "told",
    rate_limited: float = 0.0,
    in_place: Callable[[Robot], Callable[[float, np.ndarray, np.ndarray], np.ndarray]] | None = None,
) -> RolloutResult:
    """Run rollout ``seed`` on ``robot`` (deterministic: the same seed, with the same
    ``faults``, ``shield_kind`` and share ``rate_limited`` of rate-limited actuators, replays the
    same run). With ``in_place``, the controller ``in_place(robot)`` runs in the shielded
    nominal's place, from the same start, behind the same actuator and faults, and is judged the
    same way (:mod:`jointshield.bench.holdable`).
    """
    ro = draw_rollout(robot, seed, faults, shield_kind, rate_limited)
    r = _robot(robot)
    told_rate = ro.rate_limited and ro.shield == "told"
    shield = cached_shield(robot, ro.control_dt, ro.delay, ro.shield, told_rate, ro.cutoff)
    rng = np.random.default_rng([seed, 1])
    q0, v0 = _start(r, shield, ro, rng)
    # a start outside the held range runs until the shield can have brought it back, and then some
    ro = replace(ro, duration=max(ro.duration, return_time(shield, q0, v0) + HELD_TIME))
    effort = np.asarray(r.effort_limit, dtype=float)
    lim = r.limited
    nominal: Callable[[float, np.ndarray, np.ndarray], np.ndarray]
    if ro.controller == "pd_past":
        target = r.neutral()
        over = rng.uniform(0.0, 0.5, r.nv)
        side = rng.random(r.nv) < 0.5
        idx = r.q_index[lim]
        target[idx] = np.where(side[lim], r.upper[lim] + over[lim], r.lower[lim] - over[lim])
        nominal = JointPD(r, target, kp=ro.kp, kd=2.0 * math.sqrt(ro.kp))
    elif ro.controller == "bangbang":
        nominal = BangBang(r, np.where(rng.random(r.nv) < 0.5, -1.0, 1.0))
    elif ro.controller == "gravity":
        nominal = GravityCompensation(r)
    else:
        period = rng.uniform(0.02, 0.1)
        levels = rng.uniform(-3.0, 3.0, (int(ro.duration / period) + 2, r.nv)) * effort

        def random_torque(t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
            return np.array(levels[int(t / period)])

        nominal = random_torque

    scale = ro.disturbance * effort
    dist = rng.normal(0.0, 1.0, (int(round(ro.duration / ro.control_dt)) + 2, r.nv)) * scale
    dist = np.clip(dist, -scale, scale)
    shielded = shield.wrap(nominal)
    run = shielded if in_place is None else in_place(r)
    outputs: list[np.ndarray] = []
    plant = _plant(robot, ro.mass_scale) if ro.mass_scale != 1.0 else None
    pmodel = (plant or r).model
    pdata = pmodel.createData()
    dv_max = 0.05 * r.speed_limit()

    def disturbance(t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        d = dist[int(round(t / ro.control_dt))]
        if ro.faults == "envelope":
            # no joint's speed changes by more than 5 % of its velocity limit in one period
            dv = np.abs(inverse_mass_matrix(pmodel, pdata, q) @ d) * ro.control_dt
            d = d * min(1.0, float(np.min(dv_max / np.maximum(dv, 1e-300))))
        return d

    def controller(t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        first = not outputs
        tau = run(t, q, v)
        # behind a told filter, the torque the shield decided is the filter's output
        decided = shield.last_torque if shield.filter_cutoff is not None and in_place is None else None
        if decided is not None and first and held is not None:
            outputs.extend(_in_flight(held, tau, shield.filter_gain, shield.latency))
        outputs.append(tau if decided is None else decided)
        if ro.faults == "wide" and ro.disturbance > 0.0:  # on the command: clipped with it
            return tau + disturbance(t, q, v)
        return tau

    external = disturbance if ro.faults == "envelope" and ro.disturbance > 0.0 else None
    actuator, held = _actuator(r, ro, q0)
    shielded.reset(applied=held if shield.torque_rate is not None else None)
    try:
        traj = simulate(r, controller, q0, v0, duration=ro.duration, control_dt=ro.control_dt, plant=plant,
                        q_noise=ro.q_noise, v_noise=ro.v_noise, delay=ro.delay, seed=seed,
                        external=external, actuator=actuator, actuator_initial=held)  # fmt: skip
    except (JointShieldError, FloatingPointError, ValueError, np.linalg.LinAlgError) as exc:
        return RolloutResult(ro, math.nan, math.nan, math.nan, False, f"{type(exc).__name__}: {exc}")
    taus = np.array(outputs)
    finite = bool(np.isfinite(taus).all())
    depth, excursion = crossings(traj.margin[:, lim], shield.parameters.margin[lim])
    vmax = r.speed_limit()
    skip = int(round(0.05 / ro.control_dt))
    speed = np.abs(traj.v[skip:, lim]) / vmax[lim]
    return RolloutResult(
        ro,
        violation_depth=depth,
        peak_effort_ratio=float(np.max(np.abs(taus) / effort)) if finite else math.inf,
        peak_speed_ratio=float(speed.max()) if speed.size else 0.0,
        finite=finite,
        start_excursion=excursion,
        rate_excess_steps=int(traj.meta["rate_excess_steps"]),
        torque_step_ratio=_step_ratio(taus, held, actuator, ro.control_dt) if finite else math.inf,
    )


def _actuator(r: Robot, ro: Rollout, q0: np.ndarray) -> tuple[Actuator | None, np.ndarray | None]:
    """The rollout's actuator and the torque [N·m] it holds at the start (the model's
    :math:`g(q_0)`), or ``(None, None)`` without the rate-limited actuator.
    """
    if not ro.rate_limited:
        return None, None
    return Actuator(torque_rate=torque_rate_for(r), cutoff=ro.cutoff), gravity(r, q0)


def _in_flight(held: np.ndarray, command: np.ndarray, gain: float, periods: int) -> list[np.ndarray]:
    """The filter's outputs [N·m] over the first ``periods`` periods, from ``held``, while the
    first ``command`` is in flight: with a latency the shield's first torque after its first call
    is the one ``periods`` periods on, and each period between is a step of its own.
    """
    out, y = [], held
    for _ in range(periods):
        y = y + gain * (command - y)
        out.append(y)
    return out


def _step_ratio(taus: np.ndarray, held: np.ndarray | None, actuator: Actuator | None, dt: float) -> float:
    """The largest change of the shield's torques ``taus`` ``(N, nv)`` [N·m] between periods,
    the first against ``held``, over the actuator's ``R·dt`` (0 without an actuator).
    """
    if actuator is None or held is None or not len(taus):
        return 0.0
    steps = np.abs(np.diff(np.vstack([held[None, :], taus]), axis=0))
    return float(np.max(steps / (actuator.rate(taus.shape[1]) * dt)))


def _job(args: tuple[str, int, str, str, float]) -> RolloutResult:
    return run_rollout(*args)


#: Rollouts handed to a worker at a time.
CHUNK = 8


def run_rollouts(
    tasks: Sequence[tuple[str, int, str, str, float]], jobs: int = 1, scheduler: str | None = None
) -> list[RolloutResult]:
    """:func:`run_rollout` of each ``(robot, seed, faults, shield_kind, rate_limited)`` in
    ``tasks``, in order: in this process (``jobs`` 1), in ``jobs`` forked processes, or on Dask
    distributed (``scheduler``: an address or ``"local"`` for a local cluster of ``jobs``
    processes, see :mod:`jointshield.bench.cluster`). Every way gives the same results.
    """
    if jobs < 1:
        raise ConfigurationError(f"jobs must be >= 1; got {jobs}")
    if scheduler is not None:
        from .cluster import connect, map_on_cluster

        with connect(scheduler, jobs) as client:
            return map_on_cluster(client, _job, list(tasks), chunk=CHUNK)
    if jobs == 1:
        return [_job(t) for t in tasks]
    with multiprocessing.get_context("fork").Pool(jobs) as pool:
        return pool.map(_job, tasks, chunksize=CHUNK)


def summarise(results: Sequence[RolloutResult]) -> str:
    """One Markdown table row per robot: counts and worst cases."""
    lines = [
        "| robot | rollouts | violations | never returned | non-finite/errors | worst depth [rad] (seed) |"
        " start excursions | deepest [rad] (seed) | peak abs(τ)/effort (seed) | peak abs(v)/vmax (seed) |"
        " rate-limited | with rate excess | max abs(Δτ)/(R·dt) (seed) |",
        "|---|---:|---:|---:|---:|---|---:|---|---|---|---:|---:|---|",
    ]
    for name in dict.fromkeys(r.rollout.robot for r in results):
        rs = [r for r in results if r.rollout.robot == name]
        ok = [r for r in rs if r.finite]
        viol = [r for r in ok if r.violation_depth > 0.0]
        never = [r for r in ok if math.isinf(r.violation_depth)]
        bad = [r for r in rs if not r.finite]
        exc = [r for r in ok if r.start_excursion > 0.0]
        wx = max(ok, key=lambda r: r.start_excursion, default=None)
        wd = max(ok, key=lambda r: r.violation_depth, default=None)
        we = max(ok, key=lambda r: r.peak_effort_ratio, default=None)
        wv = max(ok, key=lambda r: r.peak_speed_ratio, default=None)
        rated = [r for r in ok if r.rollout.rate_limited]
        wr = max(rated, key=lambda r: r.torque_step_ratio, default=None)

        def cell(r: RolloutResult | None, x: float) -> str:
            return "-" if r is None else f"{x:.3g} ({r.rollout.seed})"

        lines.append(
            f"| {name} | {len(rs)} | {len(viol)} | {len(never)} | {len(bad)} | "
            f"{cell(wd, wd.violation_depth if wd else 0.0)} | {len(exc)} | "
            f"{cell(wx, wx.start_excursion if wx else 0.0)} | {cell(we, we.peak_effort_ratio if we else 0.0)} | "
            f"{cell(wv, wv.peak_speed_ratio if wv else 0.0)} | {len(rated)} | "
            f"{sum(r.rate_excess_steps > 0 for r in rated)} | {cell(wr, wr.torque_step_ratio if wr else 0.0)} |"
        )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the soak and print the summary; returns 1 when a violation or a NaN was found."""
    from ..cli import soak_parser

    args = soak_parser().parse_args(None if argv is None else list(argv))
    if args.rollouts < 1 or args.jobs < 1:
        raise ConfigurationError(f"--rollouts and --jobs must be >= 1; got {args.rollouts}, {args.jobs}")
    if args.replay is not None:
        for name in args.robots:
            res = run_rollout(name, args.replay, args.faults, args.shield, args.rate_limited)
            print(asdict(res))
        return 0
    tasks = [
        (name, args.seed + i, args.faults, args.shield, args.rate_limited)
        for name in args.robots
        for i in range(args.rollouts)
    ]
    results = run_rollouts(tasks, args.jobs, args.scheduler)
    print(summarise(results))
    failures = [r for r in results if not r.finite or r.violation_depth > 0.0]
    excursions = [r for r in results if r.start_excursion > 0.0]
    if args.list:
        for r in results:
            if r.finite and r.violation_depth == 0.0 and r.start_excursion == 0.0:
                continue
            print(r.rollout.robot, r.rollout.seed, f"depth={r.violation_depth:.3g}",
                  f"start_excursion={r.start_excursion:.3g}", r.error, asdict(r.rollout))  # fmt: skip
    print(f"\n{len(results)} rollouts, {len(failures)} with a violation, a NaN or an error; "
          f"{len(excursions)} with a start excursion")  # fmt: skip
    return 1 if failures else 0


if __name__ == "__main__":
    from ..cli import run_tool

    raise SystemExit(run_tool(main, "python -m jointshield.bench.soak"))
