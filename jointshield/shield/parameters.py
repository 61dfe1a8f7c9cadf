r"""What the shield is sized from: named constants and the per-DoF quantities derived from
the robot's limits, each by a pure function of the numbers before it.

The chain, per limited DoF (``e`` the ``inertia_error``, ``dt`` the control period):

.. math::

    a_{brake} = \frac{\max(\tau_{max} - (1+e) g_{max},\ 0.05\,\tau_{max})}{(1+e) M_{ii,max}},
    \qquad
    b = \mathrm{clip}\Big(k_b \frac{v_{max}^2}{2 a_{brake}} + 4 v_{max} dt,\
    0.02\,r,\ 0.45\,r\Big),

``r`` the held range, then the reference speed (``v_max``, or :math:`\sqrt{a_{brake} b}` on a
joint without a velocity limit), the damping rate, the recovery speed and its ramp.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from ..errors import ConfigurationError
from ..inertia import inverse_mass_matrix
from ..robot import Robot
from .braking import stopping_distance

Array = NDArray[np.float64]

__all__ = [
    "ACCELERATION_SAFETY",
    "BAND_MAX_SHARE",
    "BAND_MIN_SHARE",
    "BAND_PERIODS",
    "BRAKING_WATCH",
    "BVLS_TOLERANCE",
    "CONFIGURATION_JERK_SHARE",
    "DAMPING_RATE",
    "GATHER_HEADROOM",
    "GOVERNOR_DECAY",
    "INERTIA_FLOOR",
    "JERK_SHARE",
    "LOOKAHEAD_PASSES",
    "MARGIN",
    "MARGIN_MAX_SHARE",
    "MARGIN_SHARE",
    "MIN_BRAKE_SHARE",
    "POSITION_WEIGHT",
    "RAMP_BAND_SHARE",
    "RAMP_END_WEIGHT",
    "RAMP_PERIODS",
    "RECOVERY_SHARE",
    "SIGMA_MAX",
    "ShieldParameters",
    "UNREACHABLE_SHARE",
    "VELOCITY_WEIGHT",
    "brake_acceleration",
    "braking_distance",
    "braking_jerk",
    "default_band",
    "default_damping",
    "default_margin",
    "derive_parameters",
    "dynamic_bounds",
    "per_limited",
    "rate_limited_braking_distance",
    "recovery_ramp",
    "recovery_speed",
    "reference_speed",
    "reversal_time",
]

#: Depth into a band (σ) past which the barrier is frozen and the recovery force acts.
SIGMA_MAX = 1.0 - 1e-3
#: Share of a speed's excess over its envelope that is kept at the next step (the rest is removed).
GOVERNOR_DECAY = 0.5
#: Default damping rate inside a band, per reference speed per band width [1].
DAMPING_RATE = 3.0
#: Penalties of the envelope's soft constraints, per unit of the velocity limit, against a torque
#: change of one effort limit (cost 1).
POSITION_WEIGHT = 1e6
VELOCITY_WEIGHT = 1e4
#: Default margin [rad] the shield keeps from each URDF limit (at most ``MARGIN_SHARE`` of the range).
MARGIN = 0.01
MARGIN_SHARE = 0.02
#: Largest margin a user may ask for, as a share of the range.
MARGIN_MAX_SHARE = 0.25
#: Floor on the braking torque, as a share of the effort limit (a joint whose gravity load
#: nearly equals its effort still gets a finite braking distance).
MIN_BRAKE_SHARE = 0.05
#: Control periods at the velocity limit added to the default band (the loop's reaction time).
BAND_PERIODS = 4.0
#: Bounds of the default band, as shares of the held range.
BAND_MIN_SHARE = 0.02
BAND_MAX_SHARE = 0.45
#: Recovery speed as a share of the velocity limit.
RECOVERY_SHARE = 0.25
#: Recovery ramp on a joint without a margin, as a share of its band.
RAMP_BAND_SHARE = 0.1
#: Least number of control periods, at the recovery speed, that the recovery ramp spans.
RAMP_PERIODS = 4.0
#: Factor on the sampled acceleration bound that covers the velocity terms.
ACCELERATION_SAFETY = 1.5
#: Share of the distance left to the held limit past which the rate-limited brake's rows act.
BRAKING_WATCH = 0.5
#: Share of a joint's own rate-limited jerk the braking analysis counts on.
JERK_SHARE = 0.25
#: Share of a joint's own jerk at the configuration the arm is in that the braking rows count
#: on (where it is more than ``JERK_SHARE`` of the heaviest configuration's): that jerk changes
#: as the arm moves while it brakes. ``JERK_SHARE`` itself let panda cross at 1 kHz.
CONFIGURATION_JERK_SHARE = 0.0625
#: Share of its weight a filter row keeps once its own joint's torque, at the bound of a rate
#: limit's box, cannot meet it this step (the filter's ``own_first``): the other joints' rows
#: come first.
UNREACHABLE_SHARE = 0.1
#: How many times its gather rate a recovering joint's acceleration back may reach under a rate
#: limit before it stops pushing its own torque further (the filter's ``own_first``): 1 left
#: recoveries behind their plan (the torque ramps up first), 4 let xarm7 cross again from a
#: light configuration.
GATHER_HEADROOM = 2.0
#: Tolerance of the bounded least squares the filter falls back on (the filter's
#: ``soft_rows_least_squares``): at SciPy's default, 1e-10, with row weights up to 10⁶ it stopped
#: at a cost 1 % above the minimum, half a newton-metre from the solution on panda.
BVLS_TOLERANCE = 1e-13
#: Cost, per effort limit, of the lookahead's ramp heading away from the candidate torque,
#: against 1 for this period's torque change.
RAMP_END_WEIGHT = 0.1
#: Most problems the filter solves with the lookahead in one step: it solves again while its
#: solution takes a joint without lookahead rows past ``BRAKING_WATCH`` (the filter's
#: ``_ramped``).
LOOKAHEAD_PASSES = 3
#: Floor on a sampled diagonal inertia [kg·m²].
INERTIA_FLOOR = 1e-9


@dataclass(frozen=True)
class ShieldParameters:
    r"""The per-DoF quantities the shield is derived from, all ``(nv,)`` and read-only.

    Zero on DoFs that are not shielded, except ``speed_limit``, ``acceleration_bound``,
    ``torque_rate`` and ``braking_jerk``, which are given on every DoF.

    Attributes
    ----------
    inertia_max:
        Largest diagonal entry of :math:`M(q)` over sampled configurations [kg·m²].
    gravity_max:
        Largest :math:`|g_i(q)|` over sampled configurations [N·m].
    brake_acceleration:
        :math:`(\tau_{max} - (1+e) g_{max}) / ((1+e) M_{ii,max})` [rad/s²], ``e`` the shield's
        ``inertia_error``: the deceleration full effort guarantees against gravity.
    braking_distance:
        Distance [rad] to stop from the velocity limit: :math:`v_{max}^2 / (2 a_{brake})`, or
        under a torque-rate limit the rate-limited brake's, from zero acceleration
        (:func:`rate_limited_braking_distance`).
    band:
        Width of each barrier band [rad].
    damping:
        Largest damping rate inside the band [1/s].
    margin:
        Distance kept from each URDF limit [rad].
    held_lower, held_upper:
        The held range ``[lower + margin, upper − margin]`` [rad].
    reference_speed:
        The speed the envelope is measured in [rad/s]: the velocity limit, or
        :math:`\sqrt{a_{brake} b}` on a joint without one.
    recovery_speed:
        The speed back inside asked of a joint past its URDF limit [rad/s].
    recovery_ramp:
        Depth past the frozen band depth [rad] over which the recovery speed ramps up to
        ``recovery_speed``.
    speed_limit:
        Velocity limit of every DoF [rad/s], ``inf`` where the robot has none.
    acceleration_bound:
        Bound on :math:`|\ddot q_i|` under any torque within the effort limits over sampled
        configurations, with a factor 1.5 for the velocity terms [rad/s²].
    torque_rate:
        The torque-rate limit [N·m/s], ``inf`` where there is none.
    braking_jerk:
        The jerk [rad/s³] the braking analysis counts on under the rate limit:
        ``JERK_SHARE · torque_rate / ((1 + e) M_ii,max)``; ``inf`` without a rate limit.
    """

    inertia_max: Array
    gravity_max: Array
    brake_acceleration: Array
    braking_distance: Array
    band: Array
    damping: Array
    margin: Array
    held_lower: Array
    held_upper: Array
    reference_speed: Array
    recovery_speed: Array
    recovery_ramp: Array
    speed_limit: Array
    acceleration_bound: Array
    torque_rate: Array
    braking_jerk: Array


def dynamic_bounds(robot: Robot, model: pin.Model, samples: int, seed: int) -> tuple[Array, Array, Array]:
    """Over ``samples`` configurations (the neutral one, then drawn with ``seed``), per DoF
    ``(nv,)``: the largest :math:`M_{ii}` [kg·m²], the largest :math:`|g_i|` [N·m], and a bound on
    :math:`|\\ddot q_i|` under any torque within the effort limits [rad/s²].
    """
    rng = np.random.default_rng(seed)
    nv = robot.nv
    m_max, g_max, a_max = np.zeros(nv), np.zeros(nv), np.zeros(nv)
    data = model.createData()
    eff = np.array(robot.effort_limit, dtype=float)
    for k in range(samples):
        q = robot.neutral() if k == 0 else robot.random_configuration(rng)
        pin.crba(model, data, q)
        g = np.array(pin.computeGeneralizedGravity(model, data, q))
        minv = inverse_mass_matrix(model, data, q)
        m_max = np.maximum(m_max, np.diag(data.M))
        g_max = np.maximum(g_max, np.abs(g))
        a_max = np.maximum(a_max, np.abs(minv) @ (eff + np.abs(g)))
    return np.maximum(m_max, INERTIA_FLOOR), g_max, ACCELERATION_SAFETY * a_max


def default_margin(full_range: Array) -> Array:
    """``min(MARGIN, MARGIN_SHARE · range)`` [rad] per joint."""
    return np.minimum(MARGIN, MARGIN_SHARE * full_range)


def brake_acceleration(effort: Array, gravity_max: Array, inertia_max: Array, inertia_error: float) -> Array:
    """The deceleration [rad/s²] full effort guarantees against gravity on the heaviest plant
    ``1 + inertia_error`` times the model, at least ``MIN_BRAKE_SHARE`` of effort over inertia.
    """
    heavy = 1.0 + float(inertia_error)
    return np.maximum(effort - heavy * gravity_max, MIN_BRAKE_SHARE * effort) / (heavy * inertia_max)


def braking_distance(speed_limit: Array, a_brake: Array) -> Array:
    """:math:`v_{max}^2/(2 a_{brake})` [rad]; ``inf`` where there is no velocity limit."""
    with np.errstate(invalid="ignore", over="ignore"):
        return speed_limit**2 / (2.0 * a_brake)


def default_band(speed_limit: Array, d_brake: Array, held_range: Array, band_factor: float, control_dt: float) -> Array:
    """``band_factor · d_brake + BAND_PERIODS · v_max · dt`` [rad], within ``BAND_MIN_SHARE`` and
    ``BAND_MAX_SHARE`` of the held range (the largest where there is no velocity limit).
    """
    with np.errstate(invalid="ignore", over="ignore"):
        band = band_factor * d_brake + BAND_PERIODS * speed_limit * control_dt
    band = np.where(np.isfinite(band), band, BAND_MAX_SHARE * held_range)
    return np.minimum(np.maximum(band, BAND_MIN_SHARE * held_range), BAND_MAX_SHARE * held_range)


def reference_speed(speed_limit: Array, a_brake: Array, band: Array) -> Array:
    """The velocity limit [rad/s], or :math:`\\sqrt{a_{brake} b}` on a joint without one."""
    return np.where(np.isfinite(speed_limit), speed_limit, np.sqrt(a_brake * band))


def default_damping(v_ref: Array, band: Array) -> Array:
    """``DAMPING_RATE · v_ref / band`` [1/s]."""
    return DAMPING_RATE * v_ref / band


def recovery_speed(speed_limit: Array, a_brake: Array, band: Array) -> Array:
    """``RECOVERY_SHARE`` of the velocity limit [rad/s], :math:`\\sqrt{a_{brake} b}` without one."""
    return np.where(np.isfinite(speed_limit), RECOVERY_SHARE * speed_limit, np.sqrt(a_brake * band))


def recovery_ramp(margin: Array, band: Array, v_recover: Array, control_dt: float) -> Array:
    """Depth [rad] over which the recovery speed ramps up: the margin (``RAMP_BAND_SHARE`` of
    the band without one), so a joint past its URDF limit is driven back at the full recovery
    speed; over at least ``RAMP_PERIODS`` periods at that speed, so the ramp's gain stays below
    a quarter per period (a joint with placeholder limits of 1000 rad/s).
    """
    return np.maximum(np.where(margin > 0.0, margin, RAMP_BAND_SHARE * band), RAMP_PERIODS * v_recover * control_dt)


def braking_jerk(torque_rate: Array | None, inertia_max: Array, inertia_error: float) -> Array:
    """The jerk [rad/s³] a rate-limited brake is counted on for, per DoF: ``JERK_SHARE`` of
    the rate over the largest inertia of the heaviest plant (the share leaves room for the
    other joints' reactions and for gravity changing with q); ``inf`` without a rate limit.
    """
    if torque_rate is None:
        return np.full(inertia_max.shape, np.inf)
    return JERK_SHARE * torque_rate / ((1.0 + float(inertia_error)) * inertia_max)


def rate_limited_braking_distance(speed_limit: Array, a_brake: Array, jerk: Array) -> Array:
    """Distance [rad] to stop from the velocity limit at zero acceleration under the rate-limited
    brake (:func:`~jointshield.shield.braking.stopping_distance`); ``inf`` without a limit.
    """
    finite = np.isfinite(speed_limit)
    v = np.where(finite, speed_limit, 0.0)
    s = stopping_distance(v, np.zeros_like(v), a_brake, jerk)[0]
    return np.where(finite, s, np.inf)


def reversal_time(effort: Array, rate: Array) -> float:
    """The lookahead's horizon [s]: the longest time a torque rate ``rate`` [N·m/s] takes to
    take a torque from one effort limit ``effort`` [N·m] to the other, ``2 τ_max / R``, over the
    DoFs given (the limited ones).
    """
    return float(np.max(2.0 * effort / rate)) if effort.size else 0.0


def per_limited(x: ArrayLike, robot: Robot, what: str) -> Array:
    """A user's scalar or ``(nv,)`` value, as ``(n_limited,)`` on the limited DoFs (finite)."""
    arr = np.asarray(x, dtype=float)
    if arr.ndim == 0:
        arr = np.full(robot.nv, float(arr))
    if arr.shape != (robot.nv,):
        raise ConfigurationError(f"{what} must be a scalar or shape ({robot.nv},); got {arr.shape}")
    if not np.all(np.isfinite(arr[robot.limited])):
        raise ConfigurationError(f"{what} must be finite; got {arr.tolist()}")
    return np.array(arr[robot.limited])


def _scatter(robot: Robot, x: Array) -> Array:
    out = np.zeros(robot.nv)
    out[robot.limited] = x
    out.setflags(write=False)
    return out


def _read_only(x: Array) -> Array:
    out = np.array(x, dtype=float)
    out.setflags(write=False)
    return out


def derive_parameters(
    robot: Robot,
    model: pin.Model,
    *,
    control_dt: float,
    band_factor: float,
    inertia_error: float,
    margin: ArrayLike | None = None,
    band: ArrayLike | None = None,
    band_share: Array | None = None,
    damping: ArrayLike | None = None,
    torque_rate: Array | None = None,
    samples: int = 256,
    seed: int = 0,
) -> ShieldParameters:
    """Every per-DoF quantity of a shield (see :class:`ShieldParameters`); ``margin``,
    ``band`` and ``damping`` as the user gave them (``None``: the defaults), or ``band_share``,
    the band as a share of half the held range (a :class:`~jointshield.barriers.Banded`
    barrier's width). With a ``torque_rate`` ``(nv,)`` [N·m/s] the braking distance, and so the
    default band, is that of the rate-limited brake (:func:`rate_limited_braking_distance`). Raises :class:`~jointshield.errors.ConfigurationError` for a value out of
    its range.
    """
    lim = robot.limited
    full = np.array(robot.upper[lim] - robot.lower[lim])
    mg = default_margin(full) if margin is None else per_limited(margin, robot, "margin")
    if np.any(mg < 0.0) or np.any(mg > MARGIN_MAX_SHARE * full):
        raise ConfigurationError(
            f"margin must be in [0, a quarter of the joint range]; got {mg.tolist()} for ranges {full.tolist()}"
        )
    lo, up = np.array(robot.lower[lim]) + mg, np.array(robot.upper[lim]) - mg
    m_all, g_all, a_bound = dynamic_bounds(robot, model, samples, seed)
    m_max, g_max = m_all[lim], g_all[lim]
    effort = np.array(robot.effort_limit[lim], dtype=float)
    a_brake = brake_acceleration(effort, g_max, m_max, inertia_error)
    vmax = robot.speed_limit()[lim]
    held = up - lo
    jerk = braking_jerk(torque_rate, m_all, inertia_error)
    if torque_rate is None:
        d_brake = braking_distance(vmax, a_brake)
    else:
        d_brake = rate_limited_braking_distance(vmax, a_brake, jerk[lim])
    if band_share is not None:
        b = np.broadcast_to(band_share, held.shape) * (0.5 * held)
    elif band is None:
        b = default_band(vmax, d_brake, held, band_factor, control_dt)
    else:
        b = per_limited(band, robot, "band")
    if np.any(b <= 0.0) or np.any(b > 0.5 * held):
        raise ConfigurationError(
            f"band must be in (0, half the joint range]; got {b.tolist()} for ranges {held.tolist()}"
        )
    vref = reference_speed(vmax, a_brake, b)
    d = default_damping(vref, b) if damping is None else per_limited(damping, robot, "damping")
    if np.any(d < 0.0):
        raise ConfigurationError(f"damping must be >= 0; got {d.tolist()}")
    v_rec = recovery_speed(vmax, a_brake, b)
    return ShieldParameters(
        inertia_max=_scatter(robot, m_max),
        gravity_max=_scatter(robot, g_max),
        brake_acceleration=_scatter(robot, a_brake),
        braking_distance=_scatter(robot, np.where(np.isfinite(d_brake), d_brake, 0.0)),
        band=_scatter(robot, b),
        damping=_scatter(robot, d),
        margin=_scatter(robot, mg),
        held_lower=_scatter(robot, lo),
        held_upper=_scatter(robot, up),
        reference_speed=_scatter(robot, vref),
        recovery_speed=_scatter(robot, v_rec),
        recovery_ramp=_scatter(robot, recovery_ramp(mg, b, v_rec, control_dt)),
        speed_limit=_read_only(robot.speed_limit()),
        acceleration_bound=_read_only(a_bound),
        torque_rate=_read_only(np.full(robot.nv, np.inf) if torque_rate is None else torque_rate),
        braking_jerk=_read_only(jerk),
    )
