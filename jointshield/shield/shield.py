r"""The shield: a nominal torque in, the torque of the complete Riemannian system out.

With per-joint proper maps :math:`f_i(q_i)` (Jacobian :math:`J = \operatorname{diag}(f')`) the
closed loop is the robot with the complete metric :math:`\tilde M = M + J^\top J`,

.. math::

    (M + J^\top J)\,\ddot q + h(q, \dot q) + J^\top \dot J \dot q = \tau_{in},
    \qquad
    \tau = \tau_{in} - J^\top (J \ddot q + \dot J \dot q),

where :math:`\tau_{in}` is the nominal torque (saturated at the effort limits) minus the
damping of Proposition (pr:diss) inside the barrier bands. Away from the limits and below the
velocity limits the damping is zero and :math:`\tau = \tau_{nom}` exactly.

The control loop holds each torque for one period :math:`\Delta t`, and the effort is bounded,
which the continuous-time argument does not see. So the torque of the complete system is sent
unchanged only when it is within the effort limits and the next velocity,
:math:`v + \ddot q\,\Delta t`, is inside the speed envelope (the velocity limit measured in
the complete metric, which falls to zero at a limit, and at most half the remaining distance
per period). Otherwise the torque is the nearest one, in effort-normalised units, that keeps the
effort limits and the envelope: a small quadratic program solved with DAQP, with the
envelope as soft constraints (position rows weighted far above velocity rows), so it always
has a solution. A loop whose torque takes effect ``latency`` periods late is shielded at the
state the model predicts for that moment (:meth:`Shield.predict`).

Because :math:`J^\top J = \operatorname{diag}(f'^2)` is a configuration-dependent joint
armature, the fast path is one :func:`pinocchio.aba` with ``model.armature`` raised by
:math:`f'^2`. :meth:`Shield.torque_dense` is the dense reference (CRBA, non-linear effects and
a linear solve) that the fast path is tested against.

This module validates and orchestrates; the parts live beside it: ``parameters`` (what the
shield is sized from), ``terms`` (the barrier maps), ``dynamics`` (the two closed-loop paths),
``envelope`` (the speed bounds) and ``filter`` (the quadratic program and its fallback). Where
the extension is built, :meth:`Shield.torque` runs the same step compiled (``compiled``, the C++
in ``cpp/``), and this Python step is the reference it is tested against.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Any, Literal, NamedTuple, cast

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from ..actuator import low_pass_gain
from ..barriers import Banded, Barrier
from ..errors import ConfigurationError, InvalidInputError, LimitsError, OutsideLimitsError
from ..robot import Robot
from ..validation import flag, real_array, real_number, torque_rates, vector, whole_number
from . import compiled
from .dynamics import ClosedLoop
from .envelope import Envelope, GatherRate, RateLimitedBrake
from .filter import Recovery, filter_torque
from .parameters import ShieldParameters, derive_parameters, reversal_time
from .terms import BarrierTerms

Array = NDArray[np.float64]
Controller = Callable[[float, Array, Array], ArrayLike]

__all__ = ["Controller", "RateBox", "Shield", "ShieldedController"]


#: The options fixed at construction (the compiled step holds a copy of what they decide).
_OPTIONS = frozenset(
    {"clip", "control_dt", "filter_cutoff", "filter_gain", "gain", "govern_velocity", "gravity", "outside",
     "step", "torque_rate"}
)  # fmt: skip


class RateBox(NamedTuple):
    """The torques [N·m] (with gravity) a rate limit allows this step, ``(nv,)`` each."""

    lower: Array
    upper: Array
    #: The torque applied now, which the box is centred on (within the effort limits).
    held: Array


def _smoothstep(x: Array) -> Array:
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (10.0 + x * (-15.0 + 6.0 * x))


def _check_options(
    robot: object,
    barrier: object,
    band: object,
    control_dt: object,
    gain: object,
    band_factor: object,
    inertia_error: object,
    outside: object,
) -> tuple[float, float, float, float]:
    """Validate the constructor's scalar options; returns ``(control_dt, gain, band_factor,
    inertia_error)`` as floats.
    """
    if not isinstance(robot, Robot):
        raise ConfigurationError(f"robot must be a jointshield.Robot, got {type(robot).__name__}")
    dt = real_number(control_dt, "control_dt")
    k = real_number(gain, "gain")
    kb = real_number(band_factor, "band_factor")
    e = real_number(inertia_error, "inertia_error")
    if not np.isfinite(dt) or dt <= 0.0:
        raise ConfigurationError(f"control_dt must be a positive number of seconds; got {control_dt!r}")
    if not np.isfinite(k) or k <= 0.0:
        raise ConfigurationError(f"gain must be positive; got {gain!r}")
    if not np.isfinite(kb) or kb < 1.0:
        raise ConfigurationError(f"band_factor must be >= 1 (it multiplies the braking distance); got {band_factor!r}")
    if not np.isfinite(e) or not 0.0 <= e < 1.0:
        raise ConfigurationError(f"inertia_error must be a fraction in [0, 1); got {inertia_error!r}")
    if outside not in ("recover", "raise"):
        raise ConfigurationError(f"outside must be 'recover' or 'raise'; got {outside!r}")
    if barrier is not None and not isinstance(barrier, Barrier):
        raise ConfigurationError(f"barrier must be a jointshield Barrier, got {type(barrier).__name__}")
    if isinstance(barrier, Banded) and band is not None:
        raise ConfigurationError(
            f"band and barrier={barrier!r} both set the band width; give one of them (band [rad] or Banded(width))"
        )
    return dt, k, kb, e


def _band_share(barrier: Barrier | None, n_limited: int) -> Array | None:
    """A ``Banded`` barrier's width per limited DoF, or ``None`` for any other barrier."""
    if not isinstance(barrier, Banded):
        return None
    w = np.asarray(barrier.width, dtype=float)
    if w.ndim and w.shape != (n_limited,):
        raise ConfigurationError(
            f"Banded width must be a scalar or one value per limited joint ({n_limited}); got shape {w.shape}"
        )
    return np.broadcast_to(w, (n_limited,))


def _rates(torque_rate: ArrayLike | None, robot: Robot) -> Array | None:
    """The torque-rate limit as ``(nv,)`` [N·m/s] (``inf`` on a DoF without one), or ``None``
    (none given, or ``inf`` on every DoF).
    """
    if torque_rate is None:
        return None
    r = torque_rates(torque_rate, robot.nv)
    if np.isinf(r).all():  # no DoF has a limit: the same as none
        return None
    r.setflags(write=False)
    return r


class Shield:
    r"""A torque-level joint-limit shield for one robot.

    Parameters
    ----------
    robot:
        The robot whose limited DoFs (``robot.limited``) are shielded.
    barrier:
        A :class:`~jointshield.barriers.Barrier`. Default: a :class:`~jointshield.Banded`
        barrier whose band is derived from the effort and velocity limits (see ``band``).
        A ``Banded(width)`` of your own sets the band to ``width`` times half the held range
        (do not pass ``band`` too) and takes the same per-step path as the default. With a
        non-banded family (``Atanh``, ``Log``, ``Arcsin``) the shield is active everywhere and
        ``band`` only sets where damping acts.
    band:
        Band width [rad], a scalar or ``(nv,)``. Default:
        ``band_factor · v_max²/(2 a_brake) + 4 v_max · control_dt``, at least 2 % and at most
        45 % of the range.
    band_factor:
        Safety factor on the braking distance in the default band (default 3; the band's
        envelope needs at least 16/9, see :func:`~jointshield.barriers.band_envelope`; the rest
        is room for a plant heavier than the model, or less effort than the URDF states).
    gain:
        :math:`\kappa`, the barrier's strength: :math:`f'^2 = \kappa^2 M_{ii,max} P'(\sigma)^2`
        (default 1).
    damping:
        Damping rate inside the bands [1/s], scalar or ``(nv,)``: the force is
        ``rate · (M_ii,max + f'²) · v``, the rate ramping smoothly from 0 at the band edge to
        this value. Default ``3 v_max / band``; 0 disables it.
    control_dt:
        The control period [s] the shield runs at (sizes the default band and the one-step envelope).
    clip:
        Saturate the nominal torque and the returned torque at the effort limits (default on).
    govern_velocity:
        Keep every speed inside its envelope at the next control step (default on): ``|v| <=
        velocity_limit`` on every DoF with a velocity limit (a zero or missing one in the URDF
        means none: pass ``velocity_limit=`` to :class:`~jointshield.Robot`), and toward a limit
        the velocity limit measured in the complete metric, ``v_max sqrt(m/(m + f'²))``, which
        falls to zero at the limit, and at most half the remaining distance per period. Off: the
        torque of the complete system, saturated, and the recovery only.
    outside:
        What to do when a shielded joint is beyond its shielded range (inside ``margin`` of a
        limit, or past it): ``"recover"`` (default) drives it back inside with a bounded torque
        and speed; ``"raise"`` raises :class:`~jointshield.errors.OutsideLimitsError` once it is
        past the URDF limit (inside the margin it recovers).
    margin:
        Distance [rad] kept from each URDF limit, scalar or ``(nv,)``: the shield holds the
        joint in ``[lower + margin, upper − margin]``, so sensor noise, model error and delay
        smaller than the margin do not reach the URDF limit. Default ``min(0.01 rad, 2 % of the
        range)``; at most a quarter of the range.
    inertia_error:
        How much heavier than the model the plant's masses and inertias may be, as a fraction
        (default 0; 0.2 for ±20 %). The braking deceleration, and so the default band, is that
        of the heaviest such plant: :math:`(\tau_{max} - (1+e) g_{max}) / ((1+e) M_{ii,max})`.
        A recovering joint gathers its speed back at no less than that deceleration on every
        plant ``1 ± e`` times the model: the model is asked for :math:`a_b + e|a_b + a_f|`, with
        :math:`a_f` its free acceleration toward the limit. The filter still works in the
        model, so on a heavier plant a joint held at full effort can be pushed into its margin
        by the reaction of other joints braking: keep a wider ``margin`` (the soak, at
        ``e = 0.2``, keeps 0.02 rad). Under a ``torque_rate`` every envelope row holds on each
        plant ``1 ± e`` times the model (:meth:`Envelope.robust
        <jointshield.shield.envelope.Envelope.robust>`).
    latency:
        Whole control periods between the state the shield reads and the moment its torque
        takes effect (the loop's delay; default 0). With a latency the shield evaluates the
        state the model predicts that many periods ahead under the torques already sent
        (:meth:`predict`), so a late torque does not overshoot the envelope. The history of
        sent torques lives in the controller :meth:`wrap` returns; a direct :meth:`torque`
        call sees no prediction. Behind an interface that low-pass filters the torque, tell the
        shield the filter (``filter_cutoff``) rather than the delay it adds.
    torque_rate:
        The torque-rate limit of the robot's torque interface [N·m/s], a scalar or ``(nv,)``
        (``inf`` on a DoF without one; default none; ``robot.torque_rate`` has a profile's):
        every torque :meth:`torque` returns differs from the torque applied before it by at
        most ``torque_rate · control_dt`` per DoF, a hard guarantee. The shield is told the
        applied torque (``applied=`` on the first call or when the robot reports it,
        :meth:`reset`) and keeps its own history otherwise. Its braking analysis then counts
        the torque as part of the state: a brake whose torque ramps at the rate
        (:mod:`jointshield.shield.braking`), which sizes the default band (at the jerk every
        configuration allows) and adds rows to the envelope wherever its stopping distance, at
        the jerk of the configuration the arm is in, nears the distance left, and velocity rows
        that leave room to ramp the acceleration down. A joint past its velocity limit brakes
        with its own torque first. The recovery and the velocity governor stay within the rate.
        A recovering joint pushes its own torque no further than where its acceleration back
        is twice its gather rate once it moves back; while it still moves out, no further than
        where its torque, ramped back down, leaves it no faster back than its velocity limit.
    filter_cutoff:
        The cut-off frequency [Hz] of a first-order low-pass filter the robot's torque interface
        runs each command through before its rate limit (libfranka's ``lowpassFilter``, on at
        100 Hz in ``franka::Robot::control``; :class:`~jointshield.Actuator` models it); needs a
        ``torque_rate``. The shield then decides the torque that comes out of the filter, holds
        the rate and the limits for it, and returns the command that the filter turns into it:
        :math:`u = y_{k-1} + (y_k - y_{k-1})/\gamma`, with :math:`\gamma` the filter's gain per
        period (:attr:`filter_gain`). Its history, ``applied`` and :attr:`last_torque` are the
        filter's output (Franka's ``tau_J_d``). Where the nominal command, filtered, needs no
        shielding, the nominal command goes out unchanged. The command itself may change faster
        than the rate and lie up to :math:`(1/\gamma - 1)\,R\,\Delta t` beyond the effort
        limits; the filter's output does neither. Default ``None``: no filter.
    gravity:
        ``"included"`` (default): nominal torques in and torques out include :math:`g(q)`.
        ``"robot"``: the robot's torque interface adds :math:`g(q)` itself (Franka, UR direct
        torque), so ``tau_nominal``, ``applied`` and the returned torque exclude it; the rate
        limit applies to those torques and the effort limits to the joint torque with gravity,
        where the robot applies them.
    samples:
        Number of random configurations used to bound inertia and gravity.
    seed:
        Seed of those samples.
    step:
        Which implementation of :meth:`torque` runs: ``"auto"`` (default) the compiled step
        where it is built and covers this shield (:mod:`jointshield.shield.compiled`: a banded
        barrier and 1-DoF revolute or prismatic joints; ``JOINTSHIELD_STEP=python`` in the
        environment switches it off), else the Python step; ``"compiled"`` the compiled step or a
        :class:`~jointshield.errors.ConfigurationError` saying why it cannot; ``"python"`` the
        Python step, the reference. Both return the same torques to rounding, except where DAQP,
        the Python step's solver, stops short on a problem that eiquadprog, the compiled one's,
        solves (:attr:`step_counts`). :attr:`step` says which one this shield took.

    The options are fixed at construction: setting one of them afterwards raises
    :class:`AttributeError` (build a new shield instead).
    """

    def __init__(
        self,
        robot: Robot,
        *,
        barrier: Barrier | None = None,
        band: ArrayLike | None = None,
        band_factor: float = 3.0,
        gain: float = 1.0,
        damping: ArrayLike | None = None,
        control_dt: float = 1e-3,
        clip: bool = True,
        govern_velocity: bool = True,
        outside: Literal["recover", "raise"] = "recover",
        margin: ArrayLike | None = None,
        inertia_error: float = 0.0,
        latency: int = 0,
        torque_rate: ArrayLike | None = None,
        filter_cutoff: float | None = None,
        gravity: Literal["included", "robot"] = "included",
        samples: int = 256,
        seed: int = 0,
        step: Literal["auto", "compiled", "python"] = "auto",
    ) -> None:
        self._native: Any = None
        self._history: Array | None = None
        self._counts = {"compiled": 0, "python": 0, "filtered": 0, "stopped_short": 0}
        dt, k, kb, e = _check_options(robot, barrier, band, control_dt, gain, band_factor, inertia_error, outside)
        if gravity not in ("included", "robot"):
            raise ConfigurationError(f"gravity must be 'included' or 'robot'; got {gravity!r}")
        self.clip = flag(clip, "clip")
        self.govern_velocity = flag(govern_velocity, "govern_velocity")
        samples = whole_number(samples, "samples")
        seed = whole_number(seed, "seed")
        self.latency = whole_number(latency, "latency", 0, "of control periods")
        if samples < 1:
            raise ConfigurationError(f"samples must be >= 1; got {samples!r}")
        if not robot.limited.any():
            raise LimitsError(f"robot {robot.name!r} has no limited joint; nothing to shield")
        self.robot = robot
        self.control_dt = dt
        self.outside = outside
        self.gain = k
        self._effort = np.array(robot.effort_limit, dtype=float)
        lim = np.flatnonzero(robot.limited)
        bad = lim[~(self._effort[lim] > 0.0) | ~np.isfinite(self._effort[lim])]
        if bad.size:
            names = [robot.dof_names[i] for i in bad]
            raise LimitsError(f"effort limit missing (zero) for shielded joints {names}; pass effort_limit= to Robot")
        self._iv = lim
        self._iq = robot.q_index[lim]
        #: The torque-rate limit per DoF [N·m/s] (``inf`` where none), or ``None``.
        self.torque_rate = _rates(torque_rate, robot)
        #: The closed loop on the shield's own copy of the model.
        self.dynamics = ClosedLoop(robot.model, lim)
        self.parameters: ShieldParameters = derive_parameters(
            robot,
            self.dynamics.model,
            control_dt=dt,
            band_factor=kb,
            inertia_error=e,
            margin=margin,
            band=band,
            band_share=_band_share(barrier, lim.size),
            damping=damping,
            torque_rate=self.torque_rate,
            samples=samples,
            seed=seed,
        )
        self._setup(barrier, e)
        #: ``"robot"``: nominal torques in and torques out exclude :math:`g(q)` (the robot adds it).
        self.gravity = gravity
        self._step = None if self.torque_rate is None else self.torque_rate * dt
        if filter_cutoff is not None and self.torque_rate is None:
            raise ConfigurationError(
                "filter_cutoff models the low-pass filter of a rate-limited torque interface; give torque_rate too"
            )
        fc = None if filter_cutoff is None else real_number(filter_cutoff, "filter_cutoff")
        if fc is not None and not (np.isfinite(fc) and fc > 0.0):
            raise ConfigurationError(f"filter_cutoff must be a positive frequency [Hz] or None; got {filter_cutoff!r}")
        #: The cut-off [Hz] of the interface's low-pass filter the shield is told of, or ``None``.
        self.filter_cutoff = fc
        #: The filter's gain per period (1 without one): it passes on ``y + filter_gain (u − y)``
        #: for a command ``u``, ``y`` the torque it passed on before.
        self.filter_gain = low_pass_gain(self.filter_cutoff, dt)
        self._last = None
        self._native = self._compiled(step)
        #: Which implementation of :meth:`torque` this shield runs: ``"compiled"`` or ``"python"``.
        self.step: Literal["compiled", "python"] = "python" if self._native is None else "compiled"
        self._fixed = True

    def __copy__(self) -> Shield:
        """A shallow copy with its own torque history and counts (the compiled step copied)."""
        out = object.__new__(type(self))
        out.__dict__.update(self.__dict__)
        out.__dict__["_counts"] = dict(self._counts)
        if self._native is not None:
            out.__dict__["_native"] = copy.copy(self._native)
        return out

    def __setattr__(self, name: str, value: object) -> None:
        if name in _OPTIONS and getattr(self, "_fixed", False):
            raise AttributeError(f"Shield.{name} is fixed at construction; build a new Shield with {name}={value!r}")
        object.__setattr__(self, name, value)

    @property
    def step_counts(self) -> dict[str, int]:
        """How many :meth:`torque` calls returned a torque so far: ``"compiled"`` from the compiled
        step, ``"python"`` from the Python step (on a compiled shield, the calls it hands on:
        input the Python step converts, ``outside="raise"`` past a limit, a quadratic program
        eiquadprog stopped short on); ``"filtered"`` of both, those the filter decided; and
        ``"stopped_short"`` of the Python ones, those where DAQP stopped short on a problem (then
        the filter solves without the lookahead, or by bounded least squares).
        """
        counts = dict(self._counts)
        n = self._native
        if n is not None:
            counts["compiled"] = int(n.answered)
            counts["filtered"] += int(n.filtered)
        return counts

    @property
    def _last(self) -> Array | None:
        """The torque history: the compiled step's when it runs, else the shield's own."""
        return self._history if self._native is None else self._native.last

    @_last.setter
    def _last(self, value: Array | None) -> None:
        if self._native is None:
            self._history = value
        else:
            self._native.last = value

    def _compiled(self, step: object) -> Any:
        """The compiled step for this shield, or ``None`` for the Python step (``step``
        ``"auto"``, ``"compiled"`` or ``"python"``).
        """
        if step not in ("auto", "compiled", "python"):
            raise ConfigurationError(f"step must be 'auto', 'compiled' or 'python'; got {step!r}")
        if step == "python":
            return None
        model = self.dynamics.model
        # an explicit step="compiled" overrides JOINTSHIELD_STEP=python, not a missing extension
        reason = compiled.unavailable_reason() if step == "auto" or compiled.native is None else None
        if reason is None and not self.terms.banded:
            reason = f"the compiled step implements the Banded barrier only, not {type(self.barrier).__name__}"
        rebuilt = None if reason is not None else compiled.rebuild(model)
        if isinstance(rebuilt, str):
            reason = rebuilt
        if reason is not None:
            if step == "compiled":
                raise ConfigurationError(f"step='compiled' is not available for this shield: {reason}")
            return None
        return compiled.make_step(rebuilt, self._native_config())

    def _native_config(self) -> dict[str, Any]:
        """What the compiled step mirrors of this shield (see ``cpp/step.hpp``)."""
        env, terms, nv = self.envelope, self.terms, self.robot.nv
        brake = env.rate_limited
        return {
            "nq": self.robot.nq,
            "nv": nv,
            "limited": [int(i) for i in self._iv],
            "q_limited": [int(i) for i in self._iq],
            "effort": self._effort,
            "clip": self.clip,
            "rate_limited": self._step is not None,
            "filter_gain": float(self.filter_gain),
            "gravity_from_robot": self.gravity == "robot",
            "outside_raise": self.outside == "raise",
            "margin": self._margin,
            "center": terms.center,
            "inner": terms.inner,
            "band": terms.band,
            "strength": terms.strength,
            "damping": self._damp,
            "inertia": self._m_ref,
            "brake_acceleration": self._a_brake,
            "inertia_error": float(self._inertia_error),
            "reference_speed": env.reference_speed,
            "recovery_speed": env.recovery_speed,
            "recovery_ramp": env.recovery_ramp,
            "speed_limit": env.speed_limit,
            "velocity_rows": [int(i) for i in env.velocity_rows],
            "control_dt": float(self.control_dt),
            "govern_velocity": self.govern_velocity,
            "brake_jerk": np.zeros(nv) if brake is None else brake.jerk,
            "halfrange": terms.halfrange,
            "acceleration_bound": self._a_bound,
            "torque_rate": self.parameters.torque_rate,
            "horizon": float(self._horizon) if self.torque_rate is not None else 0.0,
        }

    def _setup(self, barrier: Barrier | None, inertia_error: float) -> None:
        """The per-step parts, from :attr:`parameters` on the limited DoFs."""
        p, iv = self.parameters, self._iv
        lo, up = np.array(p.held_lower[iv]), np.array(p.held_upper[iv])
        band, m_max = np.array(p.band[iv]), np.array(p.inertia_max[iv])
        halfrange = 0.5 * (up - lo)
        center = 0.5 * (lo + up)
        self.barrier: Barrier = barrier if barrier is not None else Banded(band / halfrange)
        #: The per-joint barrier maps.
        self.terms = BarrierTerms(self.barrier, center, halfrange, band, self.gain * np.sqrt(m_max))
        #: The speed envelope.
        self.envelope = Envelope(
            iv,
            center,
            band,
            m_max,
            np.array(p.reference_speed[iv]),
            np.array(p.recovery_speed[iv]),
            np.array(p.recovery_ramp[iv]),
            np.array(p.speed_limit),
            self.control_dt,
            self.govern_velocity,
            self.terms.banded,
            None
            if self.torque_rate is None
            else RateLimitedBrake(np.array(p.brake_acceleration[iv]), np.array(p.braking_jerk), halfrange),
            inertia_error,
        )
        self._m_ref = m_max
        self._margin = np.array(p.margin[iv])
        self._damp = np.array(p.damping[iv])
        self._a_brake = np.array(p.brake_acceleration[iv])
        #: Under a rate limit, the filter's lookahead horizon [s] (the time to reverse full effort;
        #: none where it is not longer than a period, as without a rate on any limited joint).
        self._horizon = 0.0 if self.torque_rate is None else reversal_time(self._effort[iv], self.torque_rate[iv])
        self._a_bound = np.array(p.acceleration_bound)
        self._inertia_error = inertia_error
        self._neg_effort = -self._effort
        self._scale = np.where((self._effort > 0.0) & np.isfinite(self._effort), self._effort, 1.0)
        free = np.full(self.robot.nv, np.inf)
        #: The torques [N·m] allowed without a rate limit: the effort limits when clipping.
        self._box = (self._neg_effort, self._effort) if self.clip else (-free, free)

    # ------------------------------------------------------------------ validation
    def _check(self, q: ArrayLike, v: ArrayLike, tau: ArrayLike | None = None) -> tuple[Array, Array, Array | None]:
        qa = vector(q, self.robot.nq, "q")
        va = vector(v, self.robot.nv, "v")
        ta = None if tau is None else vector(tau, self.robot.nv, "tau_nominal")
        return qa, va, ta

    # ------------------------------------------------------------------ barrier terms
    def depth(self, q: ArrayLike) -> Array:
        r"""Depth :math:`\sigma` into the nearest band per limited DoF, ``(n_limited,)``:
        ``<= 0`` outside the bands, 1 at the limit, ``> 1`` beyond it.
        """
        return self.terms.depth(vector(q, self.robot.nq, "q")[self._iq])

    def barrier_terms(self, q: ArrayLike) -> tuple[Array, Array, Array]:
        r"""Return :math:`(f, f', f'')` of the per-joint maps, each ``(nv,)`` [zeros on DoFs
        that are not shielded]. Depths beyond ``SIGMA_MAX`` are evaluated at ``SIGMA_MAX``.
        """
        f, f1, f2 = self.terms.values(vector(q, self.robot.nq, "q")[self._iq])
        return self._scatter(f), self._scatter(f1), self._scatter(f2)

    def _scatter(self, x: Array) -> Array:
        out = np.zeros(self.robot.nv)
        out[self._iv] = x
        out.setflags(write=False)
        return out

    # ------------------------------------------------------------------ forces
    def _input(self, tau: Array, vl: Array, sig: Array, f1: Array | None) -> Array:
        """τ_in = sat(τ_nom) − band damping (Proposition pr:diss): the metric-weighted
        ``c(σ) (m + f'²) v``, dissipative in the complete metric.
        """
        tau_in = np.minimum(np.maximum(tau, self._neg_effort), self._effort) if self.clip else tau.copy()
        if f1 is not None and sig.max() > 0.0:
            tau_in[self._iv] -= self._damp * _smoothstep(sig) * (self._m_ref + f1 * f1) * vl
        return tau_in

    def _gather_rate(self, q: Array, v: Array, a_free: Array | None = None) -> Callable[[NDArray[np.bool_]], Array]:
        r"""The acceleration [rad/s²] the model is asked for, per limited DoF, while a recovering
        joint gathers speed back inside: the braking deceleration :math:`a_b` on every plant
        ``1 ± inertia_error`` times the model. With the model's free acceleration
        :math:`a_f = -M^{-1}(C\dot q + g)` toward the limit, a model acceleration :math:`a` back
        gives :math:`a/h - (1 - 1/h) a_f` on a plant :math:`h` times the model, so it asks for
        :math:`a_b + e\,|a_b + a_f|`; :math:`a_b` without an inertia error. ``a_free`` ``(nv,)``
        is :math:`a_f` when already computed.
        """

        def rate(upper_side: NDArray[np.bool_]) -> Array:
            e = self._inertia_error
            if e == 0.0:
                return self._a_brake
            af = self.dynamics.forward(q, v, np.zeros(self.robot.nv)) if a_free is None else a_free
            toward = np.where(upper_side, af[self._iv], -af[self._iv])
            return self._a_brake + e * np.abs(self._a_brake + toward)

        return rate

    def _free(self, q: Array, v: Array) -> Array | None:
        """The model's free acceleration (zero torque) [rad/s²] where the envelope makes its rows
        hold on every plant within the ``inertia_error`` (under a rate limit), else ``None``.
        """
        if not self.envelope.inertia_error:
            return None
        return self.dynamics.forward(q, v, np.zeros(self.robot.nv))

    # ------------------------------------------------------------------ public API
    def acceleration(self, q: ArrayLike, v: ArrayLike, tau_nominal: ArrayLike) -> Array:
        r"""The closed-loop (complete system's) acceleration :math:`\ddot q`, ``(nv,)`` [rad/s²].

        With a ``torque_rate`` it reads the shield's torque history but does not add to it.
        """
        qa, va, ta, offset = self._inputs(q, v, tau_nominal)
        box = self._rate_box(offset, None)
        return self._shielded(qa, va, self._filtered(ta, offset), dense=False, box=box)[1]

    def torque(self, q: ArrayLike, v: ArrayLike, tau_nominal: ArrayLike, applied: ArrayLike | None = None) -> Array:
        r"""The torque to send to the robot for one control step, ``(nv,)`` [N·m].

        Equals ``tau_nominal`` exactly wherever every shielded joint is outside its band and
        every speed stays below its velocity limit over the next control period (and
        ``tau_nominal`` is within the effort limits, and within the rate limit's reach of the
        last torque).

        With a ``torque_rate``, the result differs from the torque currently applied by at
        most ``torque_rate · control_dt`` per joint. That torque is ``applied`` when given (the
        robot's report; required on the first call and after :meth:`reset`), else the one
        this method returned last. With ``gravity="robot"``, ``tau_nominal``, ``applied`` and the
        result exclude :math:`g(q)`. With a ``filter_cutoff`` the result is the command that
        the interface's filter turns into such a torque (``applied`` is the filter's output),
        and ``tau_nominal`` itself wherever the filtered nominal needs no shielding.
        """
        native = self._native
        if native is not None:  # the compiled step, or None where this call needs the Python one
            out = native.torque(q, v, tau_nominal, applied)
            if out is not None:
                return cast(Array, out)
        qa, va, command, offset = self._inputs(q, v, tau_nominal)
        box = self._rate_box(offset, applied)
        ta = self._filtered(command, offset)
        sig = self.terms.depth(qa[self._iq])
        free = self._free(qa, va)
        minv = self.dynamics.inverse_mass(qa, False) if box is not None and self.govern_velocity else None
        tau = None
        if self.terms.banded and sig.max() <= 0.0:
            tau = self._transparent(qa, va, ta, box, free, minv)
            if tau is not None and self.filter_gain != 1.0 and np.array_equal(tau, ta):
                self._counts["python"] += 1
                return self._sent(tau, offset, command)  # the nominal command itself gives it
        if tau is None:
            tau = self._shielded(qa, va, ta, dense=False, sig=sig, box=box, free=free, minv=minv, count=True)[0]
        self._counts["python"] += 1
        return self._sent(tau, offset)

    def torque_dense(
        self, q: ArrayLike, v: ArrayLike, tau_nominal: ArrayLike, applied: ArrayLike | None = None
    ) -> Array:
        r"""Reference implementation of :meth:`torque` by dense linear algebra: builds
        :math:`J`, :math:`\dot J \dot q`, :math:`\tilde M = M + J^\top J` with
        :func:`pinocchio.crba` and :func:`pinocchio.nonLinearEffects`, and solves.
        """
        qa, va, ta, offset = self._inputs(q, v, tau_nominal)
        box = self._rate_box(offset, applied)
        return self._sent(self._shielded(qa, va, self._filtered(ta, offset), dense=True, box=box)[0], offset)

    def acceleration_dense(self, q: ArrayLike, v: ArrayLike, tau_nominal: ArrayLike) -> Array:
        """Dense reference for :meth:`acceleration`."""
        qa, va, ta, offset = self._inputs(q, v, tau_nominal)
        box = self._rate_box(offset, None)
        return self._shielded(qa, va, self._filtered(ta, offset), dense=True, box=box)[1]

    def reset(self, applied: ArrayLike | None = None) -> None:
        """Forget the torque history, or set it to the torque ``applied`` now [N·m], ``(nv,)``
        (without gravity when ``gravity="robot"``; behind a told filter, its output).
        """
        self._last = None if applied is None else vector(applied, self.robot.nv, "applied")

    @property
    def last_torque(self) -> Array | None:
        """The torque the shield takes to be applied now (its history; behind a told filter,
        the filter's output), or ``None``.
        """
        return None if self._last is None else self._last.copy()

    def _inputs(self, q: ArrayLike, v: ArrayLike, tau: ArrayLike) -> tuple[Array, Array, Array, Array | None]:
        """The checked state and nominal torque, the nominal with gravity, and the gravity
        offset between the robot's torques and the shield's (``None`` when torques include it).
        """
        qa, va, ta = self._check(q, v, tau)
        if ta is None:  # pragma: no cover - _check returns a torque when given one
            raise InvalidInputError("tau_nominal is required")
        if self.gravity == "included":
            return qa, va, ta, None
        offset = self.dynamics.gravity(qa)
        return qa, va, ta + offset, offset

    def _rate_box(self, offset: Array | None, applied: ArrayLike | None) -> RateBox | None:
        """The torques [N·m] (with gravity) the rate limit allows this step, clipped to the
        effort limits, or ``None`` without a rate limit. Where the two do not meet (a torque
        applied beyond the effort limit), the torque moves back at the full rate.
        """
        if self._step is None:
            return None
        if applied is not None:
            self._last = vector(applied, self.robot.nv, "applied")
        if self._last is None:
            raise InvalidInputError(
                "the shield has a torque_rate but no torque history: pass applied= (the torque the robot "
                "applies now) on the first call, or call reset(applied)"
            )
        last = self._last if offset is None else self._last + offset
        lo = np.maximum(self._box[0], last - self._step)
        hi = np.minimum(self._box[1], last + self._step)
        back = last + np.clip(np.clip(last, *self._box) - last, -self._step, self._step)
        return RateBox(np.where(lo > hi, back, lo), np.where(lo > hi, back, hi), last)

    def _filtered(self, command: Array, offset: Array | None) -> Array:
        """The torque [N·m] (with gravity) the interface's low-pass filter passes on for
        ``command`` (with gravity), from the torque it passes on now (:attr:`last_torque`);
        ``command`` itself without a filter.
        """
        if self.filter_gain == 1.0 or self._last is None:
            return command
        last = self._last if offset is None else self._last + offset
        return last + self.filter_gain * (command - last)

    def _sent(self, tau: Array, offset: Array | None, command: Array | None = None) -> Array:
        """The command [N·m] (in the robot's convention) that has the interface pass on the
        torque ``tau`` (with gravity): ``tau`` itself without a filter, else the command the
        filter turns into ``tau`` (``command`` when given, the one known to give it); the
        history becomes ``tau``.
        """
        out = tau if offset is None else tau - offset
        if self._step is None:
            return out
        last, self._last = self._last, out.copy()
        if self.filter_gain == 1.0:
            return out
        if command is not None:
            return command if offset is None else command - offset
        assert last is not None
        return last + (out - last) / self.filter_gain

    def _transparent(
        self,
        q: Array,
        v: Array,
        tau: Array,
        box: RateBox | None,
        free: Array | None,
        minv: Array | None = None,
    ) -> Array | None:
        """Outside every band: the nominal torque (saturated) when no speed would pass its
        velocity limit over the next period and the rate limit allows it, else ``None`` (the
        full step decides). ``minv`` is :math:`M^{-1}` where the braking rows need it (a rate
        limit and ``govern_velocity``).
        """
        tau_c = np.minimum(np.maximum(tau, self._neg_effort), self._effort) if self.clip else tau.copy()
        if box is not None and ((tau_c < box.lower) | (tau_c > box.upper)).any():
            return None
        vr = self.envelope.velocity_rows
        cap = self.envelope.speed_limit
        if box is not None and self.govern_velocity:
            a = self.dynamics.forward(q, v, tau_c)
            jerk = None if minv is None else self.envelope.configuration_jerk(minv)
            return tau_c if self.envelope.holds(q[self._iq], v, a, free, jerk) else None
        if not self.govern_velocity or not vr.size:
            return tau_c
        if not (np.abs(v[vr]) + self._a_bound[vr] * self.control_dt > cap[vr]).any():
            return tau_c
        # cheap prediction: one forward-dynamics call; filter only if a speed limit is exceeded
        a = self.dynamics.forward(q, v, tau_c)
        if (np.abs(v[vr] + a[vr] * self.control_dt) <= cap[vr]).all():
            return tau_c
        return None

    def _shielded(
        self,
        q: Array,
        v: Array,
        tau: Array,
        *,
        dense: bool,
        sig: Array | None = None,
        box: RateBox | None = None,
        free: Array | None = None,
        minv: Array | None = None,
        count: bool = False,
    ) -> tuple[Array, Array]:
        """The whole step: input forces, the complete closed loop, and, when its torque leaves
        the effort limits or the rate ``box``, or its next-step speeds leave the envelope, the
        filter. Returns ``(tau, a)``. ``free`` is :meth:`_free` and ``minv`` :math:`M^{-1}`
        when already computed; with ``count``, a filter call and its solver go into
        :attr:`step_counts`.
        """
        iv, ql = self._iv, q[self._iq]
        sig = self.terms.depth(ql) if sig is None else sig
        f1 = f2 = None
        if not self.terms.banded or sig.max() > 0.0:
            f1, f2 = self.terms.slopes(ql, sig)
        self._check_outside(ql, sig)
        tau_in = self._input(tau, v[iv], sig, f1)
        solve = self.dynamics.dense if dense else self.dynamics.fast
        tau_out, a = solve(q, v, tau_in, f1, f2)
        lower, upper = self._box if box is None else (box.lower, box.upper)
        if box is None:
            outside = self.clip and bool((np.abs(tau_out) > self._effort).any())
            a_rows = a
        else:  # the braking rows are linearised where the torque can be: inside the rate's box
            outside = bool(((tau_out < lower) | (tau_out > upper)).any())
            a_rows = self.dynamics.forward(q, v, np.minimum(np.maximum(tau_out, lower), upper)) if outside else a
        free = self._free(q, v) if free is None else free
        jerk = None
        if box is not None and self.govern_velocity:  # the braking rows count on this configuration's jerk
            minv = self.dynamics.inverse_mass(q, dense) if minv is None else minv
            jerk = self.envelope.configuration_jerk(minv)
        gather = self._gather_rate(q, v, free)
        rows = self.envelope.rows(ql, v, sig, f1, gather, a_rows, free, jerk)
        vn = v[rows.dof] + a[rows.dof] * self.control_dt
        if outside or bool(((vn > rows.hi) | (vn < rows.lo)).any()):
            minv = self.dynamics.inverse_mass(q, dense) if minv is None else minv
            recovery = None if box is None else self._recovery(ql, v, tau_out, a, minv, box, gather)
            ahead = None
            if jerk is not None and self.torque_rate is not None and self._horizon > self.control_dt:
                ahead = self.envelope.lookahead(ql, sig, jerk, minv, free, self.torque_rate, self._box, self._horizon)
            tau_out, a, solver = filter_torque(
                v, tau_out, a, rows, minv, self._scale, lower, upper, self.control_dt, box is not None, recovery, ahead
            )
            if count:
                self._counts["filtered"] += 1
                self._counts["stopped_short"] += solver != "daqp"
        if box is not None:
            np.minimum(np.maximum(tau_out, lower, out=tau_out), upper, out=tau_out)
        elif self.clip:
            np.minimum(np.maximum(tau_out, self._neg_effort, out=tau_out), self._effort, out=tau_out)
        return tau_out, a

    def _recovery(
        self, ql: Array, v: Array, tau: Array, a: Array, minv: Array, box: RateBox, gather: GatherRate
    ) -> Recovery:
        """What caps a recovering joint's push in the filter: the gather rate per DoF, the torque
        applied now and the model's acceleration under it (``a`` is the one under ``tau``), the
        velocities ``v``, the velocity limits and the rates.
        """
        rate = np.full(self.robot.nv, np.inf)
        rate[self._iv] = gather(ql > self.envelope.center)
        p, a_held = self.parameters, a + minv @ (box.held - tau)
        return Recovery(rate, box.held, a_held, v, p.speed_limit, p.torque_rate)

    def _check_outside(self, ql: Array, sig: Array) -> None:
        """With ``outside="raise"``: :class:`OutsideLimitsError` for joints past their URDF limit."""
        if self.outside != "raise":
            return
        past = sig >= 1.0 + self._margin / self.terms.band
        if past.any():
            j, iv = np.flatnonzero(past), self._iv
            raise OutsideLimitsError(
                [self.robot.dof_names[iv[i]] for i in j],
                ql[j].tolist(),
                self.robot.lower[iv[j]].tolist(),
                self.robot.upper[iv[j]].tolist(),
            )

    def metric(self, q: ArrayLike) -> Array:
        r"""The complete metric :math:`\tilde M(q) = M(q) + J^\top J`, ``(nv, nv)`` [kg·m²]."""
        qa = vector(q, self.robot.nq, "q")
        ql = qa[self._iq]
        return self.dynamics.metric(qa, self.terms.slopes(ql, self.terms.depth(ql))[0])

    def energy(self, q: ArrayLike, v: ArrayLike) -> float:
        r"""Energy of the complete system :math:`E = \tfrac12 \dot q^\top \tilde M \dot q + V(q)` [J]."""
        qa, va, _ = self._check(q, v)
        V = self.dynamics.potential_energy(qa)
        return 0.5 * float(va @ self.metric(qa) @ va) + V

    def in_band(self, q: ArrayLike) -> NDArray[np.bool_]:
        """Mask ``(nv,)`` of DoFs inside their barrier band (or beyond the limit)."""
        out = np.zeros(self.robot.nv, dtype=bool)
        out[self._iv] = self.depth(q) > 0.0
        return out

    def predict(self, q: ArrayLike, v: ArrayLike, sent: ArrayLike) -> tuple[Array, Array]:
        r"""The state after the torques ``sent`` (``(k, nv)``, oldest first), each held for one
        control period, by the model: per period one :func:`pinocchio.aba` and
        :math:`v^+ = v + \ddot q\,\Delta t`, :math:`q^+ = q \oplus (v + \tfrac12 \ddot q\,\Delta t)\,\Delta t`.
        Returns ``(q, v)``, new arrays.
        """
        native = self._native
        if native is not None:  # the same steps compiled (None: an input the checks below convert or refuse)
            out = native.predict(q, v, sent)
            if out is not None:
                return cast(tuple[Array, Array], out)
        qa, va, _ = self._check(q, v)
        taus = real_array(sent, "sent", InvalidInputError)
        if taus.size and (taus.ndim != 2 or taus.shape[1] != self.robot.nv):
            raise InvalidInputError(f"sent must have shape (k, {self.robot.nv}); got {taus.shape}")
        dt = self.control_dt
        model, data = self.dynamics.model, self.dynamics.data
        for tau in taus.reshape(-1, self.robot.nv):
            if not np.all(np.isfinite(tau)):
                raise InvalidInputError(f"sent has non-finite entries: {tau.tolist()}")
            if self.gravity == "robot":  # the robot adds g(q) to what it is sent
                tau = tau + self.dynamics.gravity(qa)
            a = pin.aba(model, data, qa, va, tau)
            qa = pin.integrate(model, qa, (va + 0.5 * dt * a) * dt)
            va = va + dt * a
        return np.array(qa, dtype=float), np.array(va, dtype=float)

    def wrap(self, controller: Controller) -> ShieldedController:
        """Return ``controller`` shielded: a callable ``(t, q, v) -> tau`` of shape ``(nv,)``."""
        if not callable(controller):
            raise ConfigurationError(f"controller must be callable (t, q, v) -> tau; got {type(controller).__name__}")
        return ShieldedController(self, controller)

    def __repr__(self) -> str:
        return f"Shield({self.robot.name!r}, barrier={type(self.barrier).__name__}, dt={self.control_dt})"


class ShieldedController:
    """A nominal controller behind a :class:`Shield`; ``last_nominal`` holds the nominal
    torque of the latest call.

    The nominal controller sees the state as measured. With ``shield.latency = k`` the shield
    sees the state :meth:`Shield.predict` gives from it under the last ``k`` torques this
    controller returned. On the first call (or the first after :meth:`reset`) it sees the state
    as measured, and the torque it returns is taken to be the one in flight.
    """

    def __init__(self, shield: Shield, nominal: Controller) -> None:
        self.shield = shield
        self.nominal = nominal
        self.last_nominal: Array = np.zeros(shield.robot.nv)
        self._sent: list[Array] = []

    def reset(self, applied: ArrayLike | None = None) -> None:
        """Forget the torques sent so far (call before a new run), and with ``applied`` tell the
        shield the torque the robot applies now (see :meth:`Shield.reset`).
        """
        self._sent.clear()
        self.shield.reset(applied)

    def __call__(self, t: float, q: Array, v: Array) -> Array:
        shield = self.shield
        tau_nom = vector(self.nominal(t, q, v), shield.robot.nv, "nominal controller output")
        self.last_nominal = tau_nom
        if not shield.latency:
            return shield.torque(q, v, tau_nom)
        sent = self._sent
        if sent:
            tau = shield.torque(*shield.predict(q, v, np.array(sent)), tau_nom)
            sent.append(self._passed_on(tau))
            del sent[: -shield.latency]
        else:  # the first call: no torque sent yet, the one returned is taken to be in flight too
            tau = shield.torque(q, v, tau_nom)
            sent.extend(self._in_flight(tau))
        return tau

    def _passed_on(self, tau: Array) -> Array:
        """The torque the interface passes on for the command ``tau``: behind a told filter,
        the shield's history; else ``tau``.
        """
        last = self.shield.last_torque
        return last if self.shield.filter_cutoff is not None and last is not None else tau.copy()

    def _in_flight(self, tau: Array) -> list[Array]:
        """The torques the joints get in the ``latency`` periods the first command ``tau`` is
        in flight for: ``tau``; behind a told filter, the filter's output as it gets ``tau``
        again each period (the shield's history then ends there).
        """
        shield = self.shield
        last = shield.last_torque
        if shield.filter_cutoff is None or last is None:
            return [tau.copy() for _ in range(shield.latency)]
        out = []
        for _ in range(shield.latency):
            last = last + shield.filter_gain * (tau - last)
            out.append(last)
        shield.reset(last)
        return out
