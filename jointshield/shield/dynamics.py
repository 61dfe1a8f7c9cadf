r"""The complete system's closed loop on the shield's copy of the model.

With per-joint maps, :math:`J = \operatorname{diag}(f')` on the limited DoFs, so
:math:`J^\top J = \operatorname{diag}(f'^2)` is a joint armature and the closed loop

.. math::

    (M + J^\top J)\,\ddot q + h(q, \dot q) + J^\top \dot J \dot q = \tau_{in},
    \qquad \tau = \tau_{in} - J^\top (J \ddot q + \dot J \dot q)

is one :func:`pinocchio.aba` with the armature raised by :math:`f'^2`
(:meth:`ClosedLoop.fast`). :meth:`ClosedLoop.dense` is the reference it is tested against:
:func:`pinocchio.crba`, :func:`pinocchio.nonLinearEffects` and a dense solve.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from ..inertia import inverse_mass_matrix, mass_matrix

Array = NDArray[np.float64]

__all__ = ["ClosedLoop"]


class ClosedLoop:
    """The closed loop of a model whose DoFs ``limited`` carry the maps.

    Parameters
    ----------
    model:
        A Pinocchio model; copied, so the caller's is never touched. Each fast step raises
        the copy's armature and restores it before returning.
    limited:
        ``(nv,)`` indices of the DoFs with a map.
    """

    def __init__(self, model: pin.Model, limited: NDArray[np.intp]) -> None:
        self.model = pin.Model(model)
        self.data = self.model.createData()
        self.limited = limited
        self._armature0 = np.array(self.model.armature, dtype=float)
        self._armature = self._armature0.copy()

    def forward(self, q: Array, v: Array, tau: Array) -> Array:
        r"""The robot's own acceleration :math:`M^{-1}(\tau - h)` [rad/s²] (:func:`pinocchio.aba`)."""
        return np.array(pin.aba(self.model, self.data, q, v, tau))

    def fast(self, q: Array, v: Array, tau_in: Array, f1: Array | None, f2: Array | None) -> tuple[Array, Array]:
        """``(tau, a)`` of the closed loop by one armature-raised ABA; without maps
        (``f1 is None``) the robot's own dynamics.
        """
        if f1 is None or f2 is None:
            return tau_in, self.forward(q, v, tau_in)
        iv = self.limited
        vv = v[iv] * v[iv]
        rhs = tau_in.copy()
        rhs[iv] -= f1 * f2 * vv  # J^T Jdot v = f' f'' v²
        arm = self._armature
        arm[iv] = self._armature0[iv] + f1 * f1
        self.model.armature = arm
        try:
            a = np.array(pin.aba(self.model, self.data, q, v, rhs))
        finally:
            self.model.armature = self._armature0
        tau_out = tau_in.copy()
        tau_out[iv] -= f1 * (f1 * a[iv] + f2 * vv)
        return tau_out, a

    def dense(self, q: Array, v: Array, tau_in: Array, f1: Array | None, f2: Array | None) -> tuple[Array, Array]:
        """``(tau, a)`` of the closed loop by dense linear algebra (the reference)."""
        nv, iv = self.model.nv, self.limited
        f1d = np.zeros(iv.size) if f1 is None else f1
        f2d = np.zeros(iv.size) if f2 is None else f2
        J = np.zeros((iv.size, nv))
        J[np.arange(iv.size), iv] = f1d
        jdv = f2d * v[iv] * v[iv]
        Mt = self.metric(q, f1d)
        h = pin.nonLinearEffects(self.model, self.data, q, v)
        a = np.linalg.solve(Mt, tau_in - h - J.T @ jdv)
        return tau_in - J.T @ (J @ a + jdv), a

    def metric(self, q: Array, f1: Array) -> Array:
        r"""The complete metric :math:`M(q) + J^\top J`, ``(nv, nv)`` [kg·m²]."""
        M = mass_matrix(self.model, self.data, q)
        M[self.limited, self.limited] += f1 * f1
        return M

    def inverse_mass(self, q: Array, dense: bool) -> Array:
        r""":math:`M(q)^{-1}` of the robot: :func:`pinocchio.computeMinverse`, or with ``dense`` a
        dense inverse of :func:`pinocchio.crba`.
        """
        if dense:
            return np.asarray(np.linalg.inv(mass_matrix(self.model, self.data, q)), dtype=float)
        return inverse_mass_matrix(self.model, self.data, q)

    def gravity(self, q: Array) -> Array:
        """:math:`g(q)` [N·m], ``(nv,)``."""
        return np.array(pin.computeGeneralizedGravity(self.model, self.data, q))

    def potential_energy(self, q: Array) -> float:
        """The robot's potential energy [J]."""
        return float(pin.computePotentialEnergy(self.model, self.data, q))
