r"""CBFpy (``cbfpy``, JAX) as a torque filter: the ``cbfpy`` method.

CBFpy's :class:`cbfpy.CBF` with the arm as the control-affine system
:math:`\dot z = f(z) + g(z)\,\tau`, :math:`z = (q, v)`, :math:`f = (v, -M^{-1} n)`,
:math:`g = (0, M^{-1})` (:math:`n`: Coriolis, centrifugal and gravity). :math:`M^{-1}` and
:math:`n` come from Pinocchio at each call and enter CBFpy as its extra arguments (so they are
held over the step, as the QP only needs them at the current state). The barriers are CBFpy's
relative-degree-2 ``h_2``: :math:`u - q` and :math:`q - l` on every limited joint, with linear
class-K functions ``alpha(h) = p h`` and ``alpha_2(h) = p h``, which makes CBFpy's high-order
condition :math:`\ddot h + 2p\dot h + p^2 h \ge 0`, the same pole
:math:`p = a_{brake} / (2 v_{max})` per joint as ``cbf_qp`` (a continuous-time exponential CBF
too). Effort bounds are CBFpy's ``u_min``/``u_max``; the objective is
:math:`\sum_i ((\tau_i - \tau_{nom,i}) / \tau_{max,i})^2` (``P``, ``q``, as ``cbf_qp``), with CBFpy's
default relaxation (``relax_qp=True``: an elastic QP in which the barrier rows, penalty 1000,
and the effort bounds, penalty 10⁵, may give; the torque is clipped to the effort limits after
it) and its ``qpax`` solver (tolerance 10⁻³, so the torque strays from the nominal by up to about
1 % of the effort even where no barrier is active), float64 (``jax_enable_x64``). The first call
compiles the filter (JAX ``jit``, about a second); every filter of the same limits, efforts and
poles in a process shares one :class:`cbfpy.CBF` (:data:`_CBFS`), so it is compiled once per
robot and process, not once per control rate or torque-rate clamp the benchmark builds a
filter for. When this module imports JAX, it also turns off JAX's asynchronous dispatch on the
CPU: a filter call waits for its torque at once, so running the compiled QP in the calling
thread, instead of handing it to another and waiting, is the same computation in less time.
"""

from __future__ import annotations

import importlib.util
import os
import sys
import warnings
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from ..errors import ConfigurationError
from ..inertia import inverse_mass_matrix
from ..robot import Robot
from ..shield import Shield

Array = NDArray[np.float64]

__all__ = ["CBFpyFilter", "has_cbfpy"]


def has_cbfpy() -> bool:
    """Whether ``cbfpy`` and ``jax`` are importable (the ``bench`` extra)."""
    return importlib.util.find_spec("cbfpy") is not None and importlib.util.find_spec("jax") is not None


def _import_cbfpy() -> Any:
    """``cbfpy``, imported with the CPU settings it recommends (float64, single-threaded Eigen,
    set only if JAX is not imported yet and the variables are unset) and without its warning about them.

    When JAX is not imported yet, it is imported here first with its CPU computations run in the
    calling thread (``jax_cpu_enable_async_dispatch`` off, set before ``cbfpy``'s import starts
    the CPU backend, which reads it once).
    """
    if "jax" not in sys.modules:
        os.environ.setdefault("JAX_ENABLE_X64", "1")
        os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false")
        import jax

        jax.config.update("jax_cpu_enable_async_dispatch", False)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r"\[cbfpy\] CPU backend detected")
        import cbfpy
    import jax

    jax.config.update("jax_enable_x64", True)
    return cbfpy


def _config(robot: Robot, pole: Array) -> Any:
    """A ``cbfpy.CBFConfig`` for ``robot`` (see the module docstring)."""
    import jax.numpy as jnp

    CBFConfig = _import_cbfpy().CBFConfig
    nv = robot.nv
    lim = np.flatnonzero(robot.limited)
    lo, up = jnp.asarray(robot.lower[lim]), jnp.asarray(robot.upper[lim])
    eff = np.asarray(robot.effort_limit, dtype=float)
    p = jnp.asarray(np.concatenate([pole, pole]))
    weight = jnp.asarray(2.0 / eff**2)

    class ArmConfig(CBFConfig):  # type: ignore[misc,valid-type]
        def __init__(self) -> None:
            super().__init__(n=2 * nv, m=nv, u_min=-eff, u_max=eff, init_args=(np.eye(nv), np.zeros(nv)))

        def f(self, z: Any, minv: Any, nle: Any) -> Any:
            return jnp.concatenate([z[nv:], -minv @ nle])

        def g(self, z: Any, minv: Any, nle: Any) -> Any:
            return jnp.vstack([jnp.zeros((nv, nv)), minv])

        def h_2(self, z: Any, minv: Any, nle: Any) -> Any:
            x = z[:nv][lim]
            return jnp.concatenate([up - x, x - lo])

        def alpha(self, h: Any, *args: Any) -> Any:
            return p * h

        def alpha_2(self, h_2: Any, *args: Any) -> Any:
            return p * h_2

        def P(self, z: Any, u_des: Any, *args: Any) -> Any:
            return jnp.diag(weight)

        def q(self, z: Any, u_des: Any, *args: Any) -> Any:
            return -weight * u_des

    return ArmConfig()


#: The :class:`cbfpy.CBF` of each robot and poles a filter was made for in this process, by
#: :func:`_cbf_key`. CBFpy's ``safety_filter`` is compiled once per ``CBF`` object, so filters
#: that share one share its compiled QP.
_CBFS: dict[tuple[object, ...], Any] = {}


def _cbf_key(robot: Robot, pole: Array) -> tuple[object, ...]:
    """What :func:`_config` builds the CBF of ``robot`` with ``pole`` from: the DoF count, the
    limited joints, their limits, the effort limits and the poles.
    """
    lim = np.flatnonzero(robot.limited)
    return (
        robot.nv,
        tuple(lim.tolist()),
        tuple(np.asarray(robot.lower, dtype=float)[lim].tolist()),
        tuple(np.asarray(robot.upper, dtype=float)[lim].tolist()),
        tuple(np.asarray(robot.effort_limit, dtype=float).tolist()),
        tuple(np.asarray(pole, dtype=float).tolist()),
    )


def _shared_cbf(robot: Robot, pole: Array) -> Any:
    """The :class:`cbfpy.CBF` of ``robot`` with ``pole`` (see :func:`_config`), built on first use
    and then taken from :data:`_CBFS`.
    """
    key = _cbf_key(robot, pole)
    if key not in _CBFS:
        _CBFS[key] = _import_cbfpy().CBF.from_config(_config(robot, pole))
    return _CBFS[key]


class CBFpyFilter:
    """CBFpy's CBF-QP as a torque filter ``(q, v, tau_nom) -> tau`` for ``robot``.

    Parameters
    ----------
    robot:
        The robot.
    rate:
        Pole :math:`p` [1/s] per DoF ``(nv,)`` or scalar; default :math:`a_{brake} / (2 v_{max})`
        as for ``cbf_qp``.

    Raises
    ------
    ConfigurationError
        When ``cbfpy`` or ``jax`` is not installed (``pip install 'jointshield[bench]'``).
    """

    def __init__(self, robot: Robot, rate: float | Array | None = None) -> None:
        if not has_cbfpy():
            raise ConfigurationError("the CBFpy baseline needs cbfpy and jax: pip install 'jointshield[bench]'")
        lim = np.flatnonzero(robot.limited)
        if rate is None:
            a_brake = Shield(robot).parameters.brake_acceleration[lim]
            pole = np.maximum(a_brake, 1e-3) / (2.0 * robot.speed_limit(1.0)[lim])
        else:
            pole = np.broadcast_to(np.asarray(rate, dtype=float), (robot.nv,))[lim]
        self.robot = robot
        self.pole = np.array(pole, dtype=float)
        self._model, self._data = robot.model, robot.model.createData()
        self._iq = robot.q_index
        self._eff = np.asarray(robot.effort_limit, dtype=float)
        self.cbf = _shared_cbf(robot, self.pole)

    def __deepcopy__(self, memo: dict[int, Any]) -> CBFpyFilter:
        other = object.__new__(CBFpyFilter)
        other.__dict__.update(self.__dict__)
        other._data = self._model.createData()
        return other

    def __call__(self, q: Array, v: Array, tau: Array) -> Array:
        minv = inverse_mass_matrix(self._model, self._data, q)
        nle = np.array(pin.nonLinearEffects(self._model, self._data, q, v))
        z = np.concatenate([q[self._iq], v])
        u = np.asarray(self.cbf.safety_filter(z, np.asarray(tau, dtype=float), minv, nle), dtype=float)
        if not np.all(np.isfinite(u)):
            return np.clip(tau, -self._eff, self._eff)
        return np.clip(u, -self._eff, self._eff)
