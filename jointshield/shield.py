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
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import daqp
import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import lsq_linear

from ._checks import real_array, real_number
from .barriers import Banded, Barrier, band_profile, band_slopes
from .errors import ConfigurationError, InvalidInputError, LimitsError, OutsideLimitsError
from .robot import Robot

Array = NDArray[np.float64]
Controller = Callable[[float, Array, Array], ArrayLike]

__all__ = ["Controller", "Shield", "ShieldedController", "ShieldParameters"]

#: Depth into a band (σ) past which the barrier is frozen and the recovery force acts.
SIGMA_MAX = 1.0 - 1e-3
#: Share of a speed's excess over its envelope that is kept at the next step (the rest is removed).
GOVERNOR_DECAY = 0.5
DAMPING_RATE = 3.0
#: Penalties of the envelope's soft constraints, per unit of the velocity limit, against a torque
#: change of one effort limit (cost 1).
POSITION_WEIGHT = 1e6
VELOCITY_WEIGHT = 1e4
#: Default margin [rad] the shield keeps from each URDF limit (at most ``MARGIN_SHARE`` of the range).
MARGIN = 0.01
MARGIN_SHARE = 0.02


@dataclass(frozen=True)
class ShieldParameters:
    """The per-DoF quantities the default shield is derived from, all ``(nv,)``.

    Zero (or NaN for the physical bounds) on DoFs that are not limited.

    Attributes
    ----------
    inertia_max:
        Largest diagonal entry of :math:`M(q)` over sampled configurations [kg·m²].
    gravity_max:
        Largest :math:`|g_i(q)|` over sampled configurations [N·m].
    brake_acceleration:
        :math:`(\\tau_{max} - (1+e) g_{max}) / ((1+e) M_{ii,max})` [rad/s²], ``e`` the shield's
        ``inertia_error``: the deceleration full effort guarantees against gravity.
    braking_distance:
        :math:`v_{max}^2 / (2 a_{brake})` [rad]: distance to stop from the velocity limit.
    band:
        Width of each barrier band [rad].
    damping:
        Largest damping rate inside the band [1/s].
    margin:
        Distance kept from each URDF limit [rad].
    """

    inertia_max: Array
    gravity_max: Array
    brake_acceleration: Array
    braking_distance: Array
    band: Array
    damping: Array
    margin: Array


_Context = tuple[Array, "Array | None", "Array | None"]
_Rows = tuple[Array, Array, Array, Array, Array]
_Solver = Callable[[Array, Array, Array, _Context], tuple[Array, Array]]


def _decayed(bound: Array, v: Array, upper: bool) -> Array:
    """Next-step bound on a speed: ``bound``, or for a speed already beyond it, the speed with
    ``1 − GOVERNOR_DECAY`` of its excess removed (not stopped in one step).
    """
    if upper:
        return bound + GOVERNOR_DECAY * np.maximum(v - bound, 0.0)
    return bound + GOVERNOR_DECAY * np.minimum(v - bound, 0.0)


def _soft_rows_lsq(A: Array, w: Array, bl: Array, bu: Array) -> Array:
    r"""The filter's problem solved as bounded least squares, the fallback when DAQP stops short:
    with :math:`z` a box variable per row, :math:`\min \lVert\xi\rVert^2 + \sum_k w_k (A_k\xi - z_k)^2`
    over the box bounds of :math:`\xi` and :math:`z`, which has the same minimiser.
    """
    r, n = A.shape
    sw = np.sqrt(w)
    M = np.zeros((n + r, n + r))
    M[:n, :n] = np.eye(n)
    M[n:, :n] = sw[:, None] * A
    M[n:, n:] = -np.diag(sw)
    lo = np.clip(bl, -1e12, 1e12)
    hi = np.clip(bu, -1e12, 1e12)
    # bounded least squares needs lo < hi: a fixed variable (zero effort) or a row pinned to one
    # value gets a width of one part in 10¹²
    mid = 0.5 * (lo + hi)
    tight = hi - lo <= 1e-12 * np.maximum(1.0, np.abs(mid))
    lo = np.where(tight, mid - 1e-12 * np.maximum(1.0, np.abs(mid)), lo)
    hi = np.where(tight, mid + 1e-12 * np.maximum(1.0, np.abs(mid)), hi)
    res = lsq_linear(M, np.zeros(n + r), bounds=(lo, hi), method="bvls")
    return np.clip(np.asarray(res.x[:n], dtype=float), lo[:n], hi[:n])


def _smoothstep(x: Array) -> Array:
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (10.0 + x * (-15.0 + 6.0 * x))


class Shield:
    r"""A torque-level joint-limit shield for one robot.

    Parameters
    ----------
    robot:
        The robot whose limited DoFs (``robot.limited``) are shielded.
    barrier:
        A :class:`~jointshield.barriers.Barrier`. Default: a :class:`~jointshield.Banded`
        barrier whose band is derived from the effort and velocity limits (see ``band``).
        With a non-banded family (``Atanh``, ``Log``, ``Arcsin``) the shield is active
        everywhere and ``band`` only sets where damping acts.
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
        ``e = 0.2``, keeps 0.02 rad).
    latency:
        Whole control periods between the state the shield reads and the moment its torque
        takes effect (the loop's delay; default 0). With a latency the shield evaluates the
        state the model predicts that many periods ahead under the torques already sent
        (:meth:`predict`), so a late torque does not overshoot the envelope. The history of
        sent torques lives in the controller :meth:`wrap` returns; a direct :meth:`torque`
        call sees no prediction.
    samples:
        Number of random configurations used to bound inertia and gravity.
    seed:
        Seed of those samples.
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
        samples: int = 256,
        seed: int = 0,
    ) -> None:
        if not isinstance(robot, Robot):
            raise ConfigurationError(f"robot must be a jointshield.Robot, got {type(robot).__name__}")
        control_dt = real_number(control_dt, "control_dt")
        gain = real_number(gain, "gain")
        band_factor = real_number(band_factor, "band_factor")
        inertia_error = real_number(inertia_error, "inertia_error")
        for name, flag in (("clip", clip), ("govern_velocity", govern_velocity)):
            if not isinstance(flag, (bool, np.bool_)):
                raise ConfigurationError(f"{name} must be True or False; got {flag!r}")
        if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)):
            raise ConfigurationError(f"samples must be a whole number; got {samples!r}")
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
            raise ConfigurationError(f"seed must be a whole number; got {seed!r}")
        if isinstance(latency, bool) or not isinstance(latency, (int, np.integer)) or latency < 0:
            raise ConfigurationError(f"latency must be a whole number of control periods >= 0; got {latency!r}")
        if not np.isfinite(control_dt) or control_dt <= 0.0:
            raise ConfigurationError(f"control_dt must be a positive number of seconds; got {control_dt!r}")
        if not np.isfinite(gain) or gain <= 0.0:
            raise ConfigurationError(f"gain must be positive; got {gain!r}")
        if not np.isfinite(band_factor) or band_factor < 1.0:
            raise ConfigurationError(
                f"band_factor must be >= 1 (it multiplies the braking distance); got {band_factor!r}"
            )
        if not np.isfinite(inertia_error) or not 0.0 <= inertia_error < 1.0:
            raise ConfigurationError(f"inertia_error must be a fraction in [0, 1); got {inertia_error!r}")
        if outside not in ("recover", "raise"):
            raise ConfigurationError(f"outside must be 'recover' or 'raise'; got {outside!r}")
        if barrier is not None and not isinstance(barrier, Barrier):
            raise ConfigurationError(f"barrier must be a jointshield Barrier, got {type(barrier).__name__}")
        if samples < 1:
            raise ConfigurationError(f"samples must be >= 1; got {samples!r}")
        if not robot.limited.any():
            raise LimitsError(f"robot {robot.name!r} has no limited joint; nothing to shield")
        self.robot = robot
        self.control_dt = float(control_dt)
        self.clip = bool(clip)
        self.govern_velocity = bool(govern_velocity)
        self.outside = outside
        self.gain = float(gain)
        self.latency = int(latency)
        self._model = pin.Model(robot.model)
        self._data = self._model.createData()
        self._armature0 = np.array(self._model.armature, dtype=float)
        self._effort = np.array(robot.effort_limit, dtype=float)
        self._vmax = np.array(robot.velocity_limit, dtype=float)
        lim = np.flatnonzero(robot.limited)
        bad = lim[~(self._effort[lim] > 0.0) | ~np.isfinite(self._effort[lim])]
        if bad.size:
            names = [robot.dof_names[i] for i in bad]
            raise LimitsError(f"effort limit missing (zero) for shielded joints {names}; pass effort_limit= to Robot")
        self._iv = lim
        self._iq = robot.q_index[lim]
        full = np.array(robot.upper[lim] - robot.lower[lim])
        mg = np.minimum(MARGIN, MARGIN_SHARE * full) if margin is None else self._per_limited(margin, "margin")
        if np.any(mg < 0.0) or np.any(mg > 0.25 * full):
            raise ConfigurationError(
                f"margin must be in [0, a quarter of the joint range]; got {mg.tolist()} for ranges {full.tolist()}"
            )
        self._margin = mg
        self._lo = np.array(robot.lower[lim]) + mg
        self._up = np.array(robot.upper[lim]) - mg
        rng = np.random.default_rng(seed)
        m_all, g_all, a_bound = self._bounds(rng, samples)
        m_max, g_max = m_all[lim], g_all[lim]
        # the braking deceleration (τ_max − g_max)/M_ii,max of the heaviest plant allowed for,
        # at least 5 % of τ_max/M_ii,max
        heavy = 1.0 + float(inertia_error)
        a_brake = np.maximum(self._effort[lim] - heavy * g_max, 0.05 * self._effort[lim]) / (heavy * m_max)
        vmax = self._vmax[lim]
        vmax = np.where((vmax > 0.0) & np.isfinite(vmax), vmax, np.inf)
        rng_w = self._up - self._lo
        with np.errstate(invalid="ignore", over="ignore"):
            d_brake = vmax**2 / (2.0 * a_brake)
            auto_band = band_factor * d_brake + 4.0 * vmax * self.control_dt
        auto_band = np.where(np.isfinite(auto_band), auto_band, 0.45 * rng_w)
        auto_band = np.minimum(np.maximum(auto_band, 0.02 * rng_w), 0.45 * rng_w)
        b = auto_band if band is None else self._per_limited(band, "band")
        if np.any(b <= 0.0) or np.any(b > 0.5 * rng_w):
            raise ConfigurationError(
                f"band must be in (0, half the joint range]; got {b.tolist()} for ranges {rng_w.tolist()}"
            )
        vref = np.where(np.isfinite(vmax), vmax, np.sqrt(a_brake * b))
        d = DAMPING_RATE * vref / b if damping is None else self._per_limited(damping, "damping")
        if np.any(d < 0.0):
            raise ConfigurationError(f"damping must be >= 0; got {d.tolist()}")
        self._m_ref = m_max
        self._band = b
        self._damp = d
        self._inner = 0.5 * rng_w - b  # half-width of the region where no band is active
        self._center = 0.5 * (self._lo + self._up)
        self._halfrange = 0.5 * rng_w
        self.barrier: Barrier = barrier if barrier is not None else Banded(b / self._halfrange)
        self._banded = barrier is None
        # f = k φ(s): with ds/dq = 1/halfrange, f' = k φ'(s)/halfrange = κ √m φ'(s)
        self._k = self.gain * np.sqrt(m_max) * self._halfrange
        self._sqrt_m = self.gain * np.sqrt(m_max)
        self.parameters = ShieldParameters(
            inertia_max=self._scatter(m_max),
            gravity_max=self._scatter(g_max),
            brake_acceleration=self._scatter(a_brake),
            braking_distance=self._scatter(np.where(np.isfinite(d_brake), d_brake, 0.0)),
            band=self._scatter(b),
            damping=self._scatter(d),
            margin=self._scatter(mg),
        )
        self._a_brake = a_brake
        self._inertia_error = float(inertia_error)
        self._tmp_arm = self._armature0.copy()
        self._neg_effort = -self._effort
        self._a_bound = a_bound
        self._vref = vref
        self._v_recover = np.where(np.isfinite(vmax), 0.25 * vmax, np.sqrt(a_brake * b))
        # the recovery speed ramps up over the margin, so a joint past its URDF limit is driven
        # back at the full recovery speed; over at least 4 periods at that speed, so the ramp's
        # gain stays below a quarter per period (a joint with placeholder limits of 1000 rad/s)
        self._rec_ramp = np.maximum(np.where(mg > 0.0, mg, 0.1 * b), 4.0 * self._v_recover * self.control_dt)
        vall = np.where((self._vmax > 0.0) & np.isfinite(self._vmax), self._vmax, np.inf)
        self._vcap_all = vall
        self._vrows = np.flatnonzero(np.isfinite(vall))
        # the torque scale of the filter: the effort limit
        eff_ok = (self._effort > 0.0) & np.isfinite(self._effort)
        self._tau_scale = np.where(eff_ok, self._effort, 1.0)

    # ------------------------------------------------------------------ setup helpers
    def _scatter(self, x: Array) -> Array:
        out = np.zeros(self.robot.nv)
        out[self._iv] = x
        out.setflags(write=False)
        return out

    def _per_limited(self, x: ArrayLike, what: str) -> Array:
        arr = np.asarray(x, dtype=float)
        if arr.ndim == 0:
            arr = np.full(self.robot.nv, float(arr))
        if arr.shape != (self.robot.nv,):
            raise ConfigurationError(f"{what} must be a scalar or shape ({self.robot.nv},); got {arr.shape}")
        if not np.all(np.isfinite(arr[self._iv])):
            raise ConfigurationError(f"{what} must be finite; got {arr.tolist()}")
        return np.array(arr[self._iv])

    def _bounds(self, rng: np.random.Generator, samples: int) -> tuple[Array, Array, Array]:
        """Over sampled configurations, per DoF ``(nv,)``: the largest M_ii, the largest |g_i|,
        and a bound on |q̈_i| under any torque within the effort limits (×1.5 for the velocity
        terms).
        """
        nv = self.robot.nv
        m_max, g_max, a_max = np.zeros(nv), np.zeros(nv), np.zeros(nv)
        model, data = self._model, self._data
        eff = self._effort
        for k in range(samples):
            q = self.robot.neutral() if k == 0 else self.robot.random_configuration(rng)
            pin.crba(model, data, q)
            g = np.array(pin.computeGeneralizedGravity(model, data, q))
            minv = pin.computeMinverse(model, data, q)
            minv = np.triu(minv) + np.triu(minv, 1).T
            m_max = np.maximum(m_max, np.diag(data.M))
            g_max = np.maximum(g_max, np.abs(g))
            a_max = np.maximum(a_max, np.abs(minv) @ (eff + np.abs(g)))
        return np.maximum(m_max, 1e-9), g_max, 1.5 * a_max

    # ------------------------------------------------------------------ validation
    def _vec(self, x: ArrayLike, n: int, what: str) -> Array:
        arr = real_array(x, what, InvalidInputError)
        if arr.shape != (n,):
            raise InvalidInputError(f"{what} must have shape ({n},); got {arr.shape}")
        if not math.isfinite(float(arr.sum())):
            bad = np.flatnonzero(~np.isfinite(arr)).tolist()
            if bad:  # a finite vector can still overflow its sum
                raise InvalidInputError(f"{what} has non-finite entries at indices {bad}")
        return arr

    def _check(self, q: ArrayLike, v: ArrayLike, tau: ArrayLike | None = None) -> tuple[Array, Array, Array | None]:
        qa = self._vec(q, self.robot.nq, "q")
        va = self._vec(v, self.robot.nv, "v")
        ta = None if tau is None else self._vec(tau, self.robot.nv, "tau_nominal")
        return qa, va, ta

    # ------------------------------------------------------------------ barrier terms
    def depth(self, q: ArrayLike) -> Array:
        r"""Depth :math:`\sigma` into the nearest band per limited DoF, ``(n_limited,)``:
        ``<= 0`` outside the bands, 1 at the limit, ``> 1`` beyond it.
        """
        qa = self._vec(q, self.robot.nq, "q")[self._iq]
        return (np.abs(qa - self._center) - self._inner) / self._band

    def barrier_terms(self, q: ArrayLike) -> tuple[Array, Array, Array]:
        r"""Return :math:`(f, f', f'')` of the per-joint maps, each ``(nv,)`` [zeros on DoFs
        that are not shielded]. Depths beyond ``SIGMA_MAX`` are evaluated at ``SIGMA_MAX``.
        """
        qa = self._vec(q, self.robot.nq, "q")[self._iq]
        f, f1, f2 = self._terms(qa, value=True)
        assert f is not None
        return self._scatter(f), self._scatter(f1), self._scatter(f2)

    def _terms(self, ql: Array, value: bool = False) -> tuple[Array | None, Array, Array]:
        """``(f, f', f'')`` on the limited DoFs; ``f`` only when ``value`` (it costs a quadrature)."""
        if self._banded:
            off = ql - self._center
            sig = np.minimum((np.abs(off) - self._inner) / self._band, SIGMA_MAX)
            p1, p2 = band_slopes(sig)
            f = self._k * self._band / self._halfrange * band_profile(sig)[0] if value else None
            return f, self._sqrt_m * np.sign(off) * p1, self._sqrt_m * p2 / self._band
        s = (ql - self._center) / self._halfrange
        smax = 1.0 - (1.0 - SIGMA_MAX) * np.min(self._band / self._halfrange)
        s = np.clip(s, -smax, smax)
        p, p1, p2 = self.barrier.derivatives(s)
        return self._k * p, self._sqrt_m * p1, self._sqrt_m * p2 / self._halfrange

    # ------------------------------------------------------------------ forces
    def _input(self, tau: Array, vl: Array, sig: Array, ql: Array, f1: Array | None = None) -> Array:
        """τ_in = sat(τ_nom) − band damping (Proposition pr:diss): the metric-weighted
        ``c(σ) (m + f'²) v``, dissipative in the complete metric.
        """
        if self.clip:
            tau_in = np.minimum(np.maximum(tau, self._neg_effort), self._effort)
        else:
            tau_in = tau.copy()
        if sig.max() > 0.0:
            f1 = self._terms(ql)[1] if f1 is None else f1
            tau_in[self._iv] -= self._damp * _smoothstep(sig) * (self._m_ref + f1 * f1) * vl
        return tau_in

    def _envelope(self, q: Array, v: Array, sig: Array, f1: Array | None) -> tuple[Array, Array]:
        r"""Bounds ``(lo, hi)`` on the next-step speed of each limited DoF [rad/s] from the
        position limits (``∓inf`` where none applies): toward the near limit, the reference
        speed measured in the complete metric, :math:`v_{ref}\sqrt{m/(m + f'^2)}`, at most half
        the remaining distance per control period; a negative (recovering) speed past the frozen
        depth, ramping up over the margin, that a joint already coming back reaches at no more
        than the gather rate of :meth:`_gather`. A speed already beyond the envelope keeps
        ``GOVERNOR_DECAY`` of its excess, never more than the half-distance cap. Without
        ``govern_velocity``, only the recovery bound.
        """
        ql, vl = q[self._iq], v[self._iv]
        n = ql.size
        lo, hi = np.full(n, -np.inf), np.full(n, np.inf)
        if f1 is None:
            return lo, hi
        toward = self._vref * np.sqrt(self._m_ref / (self._m_ref + f1 * f1))
        out = sig >= SIGMA_MAX
        hard = 0.5 * np.maximum(1.0 - sig, 0.0) * self._band / self.control_dt
        if out.any():
            excess = (sig - SIGMA_MAX) * self._band
            rec = np.minimum(self._v_recover, excess * self._v_recover / self._rec_ramp)
            toward = np.where(out, -rec, toward)
            hard = np.where(out, np.inf, hard)
        upper_side = ql > self._center
        speed_out = np.where(upper_side, vl, -vl)  # speed toward the near limit
        bound = np.minimum(_decayed(toward, speed_out, upper=True), hard)
        if out.any():  # a joint already coming back gathers its recovery speed at the gather rate
            gather = out & (speed_out <= 0.0)
            if gather.any():
                step = self._gather(q, v, upper_side) * self.control_dt
                bound = np.where(gather, np.maximum(bound, speed_out - step), bound)
        if not self.govern_velocity:  # only the recovery of a joint past the frozen depth
            bound = np.where(out, bound, np.inf)
        elif self._banded:
            bound = np.where(sig > 0.0, bound, np.inf)
        hi = np.where(upper_side, bound, np.inf)
        lo = np.where(upper_side, -np.inf, -bound)
        return lo, hi

    def _gather(self, q: Array, v: Array, upper_side: NDArray[np.bool_]) -> Array:
        r"""The acceleration [rad/s²] the model is asked for, per limited DoF, while a recovering
        joint gathers speed back inside: the braking deceleration :math:`a_b` on every plant
        ``1 ± inertia_error`` times the model. With the model's free acceleration
        :math:`a_f = -M^{-1}(C\dot q + g)` toward the limit, a model acceleration :math:`a` back
        gives :math:`a/h - (1 - 1/h) a_f` on a plant :math:`h` times the model, so it asks for
        :math:`a_b + e\,|a_b + a_f|`; :math:`a_b` without an inertia error.
        """
        e = self._inertia_error
        if e == 0.0:
            return self._a_brake
        a_free = np.array(pin.aba(self._model, self._data, q, v, np.zeros(self.robot.nv)))[self._iv]
        toward = np.where(upper_side, a_free, -a_free)
        return self._a_brake + e * np.abs(self._a_brake + toward)

    def _rows(self, q: Array, v: Array, sig: Array, ctx: _Context) -> _Rows:
        """The envelope as rows on the next-step speeds: ``(dof, lo, hi, weight, unit)``,
        position rows on the limited DoFs first, then velocity-limit rows on every DoF with a
        velocity limit. ``unit`` is the speed [rad/s] a row's slack is measured in: the
        velocity limit (the envelope's reference speed on a joint without one), so an overspeed
        costs the same share of the limit on a light wrist as on a heavy shoulder.
        """
        f1 = ctx[1]
        lo_p, hi_p = self._envelope(q, v, sig, f1)
        keep = np.isfinite(lo_p) | np.isfinite(hi_p)
        dofs, los, his = [self._iv[keep]], [lo_p[keep]], [hi_p[keep]]
        ws, units = [np.full(int(keep.sum()), POSITION_WEIGHT)], [self._vref[keep]]
        if self.govern_velocity and self._vrows.size:
            vr = self._vrows
            cap = self._vcap_all[vr]
            dofs.append(vr)
            los.append(_decayed(-cap, v[vr], upper=False))
            his.append(_decayed(cap, v[vr], upper=True))
            ws.append(np.full(vr.size, VELOCITY_WEIGHT))
            units.append(cap)
        return (
            np.concatenate(dofs),
            np.concatenate(los),
            np.concatenate(his),
            np.concatenate(ws),
            np.concatenate(units),
        )

    def _filter(self, v: Array, tau: Array, a: Array, rows: _Rows, minv: Array) -> tuple[Array, Array]:
        r"""The torque nearest to ``tau`` saturated at the effort limits (in units of the effort
        limits) within those limits whose next-step speeds stay inside the envelope ``rows``,
        each row a soft constraint with its weight. Returns ``(tau, a)``, ``a`` changed by
        :math:`M^{-1}\Delta\tau`.

        Variables: the torque change per effort limit :math:`\xi` and one slack per row, in
        the row's speed unit (see :meth:`_rows`), so the problem is well scaled on every robot.
        """
        dof, lo, hi, w, unit = rows
        n, r = self.robot.nv, dof.size
        scale = self._tau_scale
        tau0 = self._saturate(tau.copy())
        a0 = a + minv @ (tau0 - tau)
        vn = v[dof] + a0[dof] * self.control_dt
        A = np.zeros((r, n + r))
        A[:, :n] = (self.control_dt / unit)[:, None] * minv[dof] * scale
        A[:, n:] = -np.eye(r)
        H = np.ones(n + r)
        H[n:] = w
        if self.clip:
            bu_x = (self._effort - tau0) / scale
            bl_x = (self._neg_effort - tau0) / scale
        else:
            bu_x, bl_x = np.full(n, np.inf), np.full(n, -np.inf)
        bu = np.concatenate([bu_x, (hi - vn) / unit])
        bl = np.concatenate([bl_x, (lo - vn) / unit])
        x, _, flag, _ = daqp.solve(
            np.diag(H), np.zeros(n + r), A, bu, bl, np.zeros(n + r, dtype=np.int32), primal_tol=1e-10
        )
        if flag != 1 or not np.all(np.isfinite(x)):
            x = _soft_rows_lsq(A[:, :n], w, bl, bu)
        dtau = scale * np.asarray(x[:n], dtype=float)
        return tau0 + dtau, a0 + minv @ dtau

    # ------------------------------------------------------------------ public API
    def acceleration(self, q: ArrayLike, v: ArrayLike, tau_nominal: ArrayLike) -> Array:
        r"""The closed-loop (complete system's) acceleration :math:`\ddot q`, ``(nv,)`` [rad/s²]."""
        return self._shielded(*self._check(q, v, tau_nominal), self._solve_fast)[1]

    def torque(self, q: ArrayLike, v: ArrayLike, tau_nominal: ArrayLike) -> Array:
        r"""The torque to send to the robot for one control step, ``(nv,)`` [N·m].

        Equals ``tau_nominal`` exactly wherever every shielded joint is outside its band and
        every speed stays below its velocity limit over the next control period (and
        ``tau_nominal`` is within the effort limits).
        """
        qa, va, ta = self._check(q, v, tau_nominal)
        assert ta is not None
        ql = qa[self._iq]
        sig = (np.abs(ql - self._center) - self._inner) / self._band
        if self._banded and sig.max() <= 0.0:
            tau_c = np.minimum(np.maximum(ta, self._neg_effort), self._effort) if self.clip else ta.copy()
            vr = self._vrows
            if not self.govern_velocity or not vr.size:
                return tau_c
            if not (np.abs(va[vr]) + self._a_bound[vr] * self.control_dt > self._vcap_all[vr]).any():
                return tau_c
            # cheap prediction: one forward-dynamics call; filter only if a speed limit is exceeded
            a = pin.aba(self._model, self._data, qa, va, tau_c)
            if (np.abs(va[vr] + a[vr] * self.control_dt) <= self._vcap_all[vr]).all():
                return tau_c
        return self._shielded(qa, va, ta, self._solve_fast)[0]

    def torque_dense(self, q: ArrayLike, v: ArrayLike, tau_nominal: ArrayLike) -> Array:
        r"""Reference implementation of :meth:`torque` by dense linear algebra: builds
        :math:`J`, :math:`\dot J \dot q`, :math:`\tilde M = M + J^\top J` with
        :func:`pinocchio.crba` and :func:`pinocchio.nonLinearEffects`, and solves.
        """
        return self._shielded(*self._check(q, v, tau_nominal), self._solve_dense)[0]

    def acceleration_dense(self, q: ArrayLike, v: ArrayLike, tau_nominal: ArrayLike) -> Array:
        """Dense reference for :meth:`acceleration`."""
        return self._shielded(*self._check(q, v, tau_nominal), self._solve_dense)[1]

    def _shielded(self, q: Array, v: Array, tau: Array | None, solve: _Solver) -> tuple[Array, Array]:
        """The whole step: input forces, the complete closed loop, and, when its torque exceeds
        an effort limit or its next-step speeds leave the envelope, :meth:`_filter`.
        Returns ``(tau, a)``.
        """
        assert tau is not None
        iv = self._iv
        ql = q[self._iq]
        vl = v[iv]
        sig = (np.abs(ql - self._center) - self._inner) / self._band
        active = not self._banded or sig.max() > 0.0
        f1 = f2 = None
        if active:
            f1, f2 = self._terms(ql)[1:]
        if self.outside == "raise" and (sig >= 1.0 + self._margin / self._band).any():
            j = np.flatnonzero(sig >= 1.0 + self._margin / self._band)
            raise OutsideLimitsError(
                [self.robot.dof_names[iv[i]] for i in j],
                ql[j].tolist(),
                self.robot.lower[iv[j]].tolist(),
                self.robot.upper[iv[j]].tolist(),
            )
        ctx = (ql, f1, f2)
        tau_in = self._input(tau, vl, sig, ql, f1)
        tau_out, a = solve(q, v, tau_in, ctx)
        rows = self._rows(q, v, sig, ctx)
        dof, lo, hi = rows[:3]
        vn = v[dof] + a[dof] * self.control_dt
        over = self.clip and bool((np.abs(tau_out) > self._effort).any())
        if over or bool(((vn > hi) | (vn < lo)).any()):
            tau_out, a = self._filter(v, tau_out, a, rows, self._minv(q, solve))
        return self._saturate(tau_out), a

    def _minv(self, q: Array, solve: _Solver) -> Array:
        r""":math:`M(q)^{-1}` of the robot: Pinocchio's :func:`~pinocchio.computeMinverse` on
        the fast path, a dense inverse of :func:`~pinocchio.crba` on the reference path.
        """
        if solve == self._solve_dense:
            pin.crba(self._model, self._data, q)
            M = np.triu(self._data.M) + np.triu(self._data.M, 1).T
            return np.linalg.inv(M)
        minv = pin.computeMinverse(self._model, self._data, q)
        return np.triu(minv) + np.triu(minv, 1).T

    def _solve_fast(self, q: Array, v: Array, tau_in: Array, ctx: _Context) -> tuple[Array, Array]:
        ql, f1, f2 = ctx
        iv = self._iv
        model = self._model
        if f1 is None or f2 is None:
            return tau_in, np.array(pin.aba(model, self._data, q, v, tau_in))
        vv = v[iv] * v[iv]
        rhs = tau_in.copy()
        rhs[iv] -= f1 * f2 * vv  # J^T Jdot v = f' f'' v²
        arm = self._tmp_arm
        arm[iv] = self._armature0[iv] + f1 * f1
        model.armature = arm
        try:
            a = np.array(pin.aba(model, self._data, q, v, rhs))
        finally:
            model.armature = self._armature0
        tau_out = tau_in.copy()
        tau_out[iv] -= f1 * (f1 * a[iv] + f2 * vv)
        return tau_out, a

    def _solve_dense(self, q: Array, v: Array, tau_in: Array, ctx: _Context) -> tuple[Array, Array]:
        ql, f1, f2 = ctx
        nv = self.robot.nv
        iv = self._iv
        f1d = np.zeros(iv.size) if f1 is None else f1
        f2d = np.zeros(iv.size) if f2 is None else f2
        J = np.zeros((iv.size, nv))
        J[np.arange(iv.size), iv] = f1d
        jdv = f2d * v[iv] * v[iv]
        Mt = self._metric_from(q, f1d)
        h = pin.nonLinearEffects(self._model, self._data, q, v)
        a = np.linalg.solve(Mt, tau_in - h - J.T @ jdv)
        return tau_in - J.T @ (J @ a + jdv), a

    def metric(self, q: ArrayLike) -> Array:
        r"""The complete metric :math:`\tilde M(q) = M(q) + J^\top J`, ``(nv, nv)`` [kg·m²]."""
        qa = self._vec(q, self.robot.nq, "q")
        return self._metric_from(qa, self._terms(qa[self._iq])[1])

    def _saturate(self, tau: Array) -> Array:
        if self.clip:
            np.minimum(np.maximum(tau, self._neg_effort, out=tau), self._effort, out=tau)
        return tau

    def _metric_from(self, q: Array, f1: Array) -> Array:
        pin.crba(self._model, self._data, q)
        M = np.triu(self._data.M) + np.triu(self._data.M, 1).T
        M[self._iv, self._iv] += f1 * f1
        return M

    def energy(self, q: ArrayLike, v: ArrayLike) -> float:
        r"""Energy of the complete system :math:`E = \tfrac12 \dot q^\top \tilde M \dot q + V(q)` [J]."""
        qa, va, _ = self._check(q, v)
        V = float(pin.computePotentialEnergy(self._model, self._data, qa))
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
        qa, va, _ = self._check(q, v)
        taus = real_array(sent, "sent", InvalidInputError)
        if taus.size and (taus.ndim != 2 or taus.shape[1] != self.robot.nv):
            raise InvalidInputError(f"sent must have shape (k, {self.robot.nv}); got {taus.shape}")
        dt = self.control_dt
        for tau in taus.reshape(-1, self.robot.nv):
            if not np.all(np.isfinite(tau)):
                raise InvalidInputError(f"sent has non-finite entries: {tau.tolist()}")
            a = pin.aba(self._model, self._data, qa, va, tau)
            qa = pin.integrate(self._model, qa, (va + 0.5 * dt * a) * dt)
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

    def reset(self) -> None:
        """Forget the torques sent so far (call before a new run with a latency)."""
        self._sent.clear()

    def __call__(self, t: float, q: Array, v: Array) -> Array:
        shield = self.shield
        tau_nom = shield._vec(self.nominal(t, q, v), shield.robot.nv, "nominal controller output")
        self.last_nominal = tau_nom
        if not shield.latency:
            return shield.torque(q, v, tau_nom)
        sent = self._sent
        if sent:
            tau = shield.torque(*shield.predict(q, v, np.array(sent)), tau_nom)
            sent.append(tau.copy())
            del sent[: -shield.latency]
        else:  # the first call: no torque sent yet, the one returned is taken to be in flight too
            tau = shield.torque(q, v, tau_nom)
            sent.extend(tau.copy() for _ in range(shield.latency))
        return tau
