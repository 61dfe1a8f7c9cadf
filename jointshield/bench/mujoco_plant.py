"""A second physics engine for the benchmark: the robot's Pinocchio model in MuJoCo.

:func:`to_mjcf` writes MJCF from the Pinocchio model itself (not from the URDF), so what the
benchmark's two plants integrate is the same model: the same locked joints (Pinocchio's reduced
model, fixed links merged into their parents), the same inertias (also those of a perturbed
plant), joint placements, axes, armature and gravity. Every Pinocchio joint becomes one body
with one MuJoCo joint at its origin: a revolute joint a ``hinge``, a continuous one (``cos, sin``
in Pinocchio) a ``hinge`` without range, a prismatic one a ``slide``; other joints cannot be
converted (:class:`~jointshield.errors.RobotLoadError`, naming the joint). What is left out is
what the Pinocchio plant (:func:`pinocchio.aba`) does not integrate either: no geometry (so no
contacts or collisions), no joint limit constraint (the benchmark counts crossings of the URDF
limits, so the plant must not stop a joint there), no URDF damping or friction (Pinocchio's ABA
ignores ``model.damping`` and ``model.friction``). All MuJoCo constraints are disabled.

:class:`MujocoPlant` is a :class:`~jointshield.simulation.PhysicsEngine`: ``simulate(..., plant=
MujocoPlant(robot))`` runs any controller on MuJoCo, the torque applied as ``qfrc_applied`` and
held over the control period, integrated by MuJoCo's ``RK4`` (default) in 0.1 ms steps.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from ..errors import ConfigurationError, RobotLoadError
from ..robot import Robot

Array = NDArray[np.float64]

__all__ = ["INTEGRATORS", "MujocoPlant", "TIMESTEP", "mujoco_version", "to_mjcf"]

#: MuJoCo's integrators a :class:`MujocoPlant` can use, by the name MJCF gives them.
INTEGRATORS = {"rk4": "RK4", "euler": "Euler", "implicitfast": "implicitfast"}
#: Default MuJoCo step [s]: the Pinocchio plant's substep.
TIMESTEP = 1e-4


def mujoco_version() -> str:
    """The installed MuJoCo's version.

    Raises
    ------
    ConfigurationError
        The ``mujoco`` package is not installed (it comes with ``pip install jointshield[bench]``).
    """
    return str(_mujoco().__version__)


def _mujoco() -> Any:
    try:
        import mujoco
    except ImportError as exc:
        raise ConfigurationError(
            f"the MuJoCo plant needs the mujoco package (pip install 'jointshield[bench]'): {exc}"
        ) from exc
    return mujoco


def _num(x: float) -> str:
    return repr(float(x))


def _vec(xs: ArrayLike) -> str:
    return " ".join(_num(x) for x in np.asarray(xs, dtype=float).ravel())


def _joint_kind(robot: Robot, j: int, S: Array) -> tuple[str, Array]:
    """MuJoCo joint type and axis (in the joint's frame) of Pinocchio joint ``j``; ``S`` its
    motion subspace ``(6, nv)``.
    """
    jm = robot.model.joints[j]
    name = robot.model.names[j]
    if jm.nv != 1 or jm.nq not in (1, 2) or S.shape != (6, 1):
        raise RobotLoadError(
            f"robot {robot.name!r}: joint {name!r} ({jm.shortname()}, nq={jm.nq}, nv={jm.nv}) cannot be "
            "converted to MuJoCo; only revolute, continuous and prismatic joints can"
        )
    lin, ang = S[:3, 0], S[3:, 0]
    if np.linalg.norm(lin) < 1e-12 and np.linalg.norm(ang) > 0.0:
        return "hinge", ang / np.linalg.norm(ang)
    if np.linalg.norm(ang) < 1e-12 and np.linalg.norm(lin) > 0.0 and jm.nq == 1:
        return "slide", lin / np.linalg.norm(lin)
    raise RobotLoadError(
        f"robot {robot.name!r}: joint {name!r} ({jm.shortname()}) is neither a pure rotation nor a pure "
        "translation and cannot be converted to MuJoCo"
    )


def _inertial(inertia: pin.Inertia) -> ET.Element:
    I = np.asarray(inertia.inertia, dtype=float)  # noqa: E741 - the rotational inertia about the centre of mass
    full = [I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]
    return ET.Element("inertial", pos=_vec(inertia.lever), mass=_num(inertia.mass), fullinertia=_vec(np.asarray(full)))


def to_mjcf(robot: Robot, *, timestep: float = TIMESTEP, integrator: str = "rk4") -> str:
    """The MJCF text of ``robot``'s Pinocchio model (see the module's docstring for what is matched).

    Bodies and joints are named after Pinocchio's joints; ``timestep`` [s] and ``integrator``
    (a key of :data:`INTEGRATORS`) set MuJoCo's ``<option>``.

    Raises
    ------
    RobotLoadError
        A joint that is not revolute, continuous or prismatic.
    ConfigurationError
        An unknown integrator or a step that is not a positive number of seconds.
    """
    if not isinstance(robot, Robot):
        raise ConfigurationError(f"robot must be a jointshield.Robot; got {type(robot).__name__}")
    if integrator not in INTEGRATORS:
        raise ConfigurationError(f"integrator must be one of {sorted(INTEGRATORS)}; got {integrator!r}")
    if isinstance(timestep, bool) or not isinstance(timestep, (int, float)) or not (0.0 < timestep < math.inf):
        raise ConfigurationError(f"timestep must be a positive number of seconds; got {timestep!r}")
    model = robot.model
    data = model.createData()
    pin.forwardKinematics(model, data, pin.neutral(model))
    root = ET.Element("mujoco", model=robot.name)
    ET.SubElement(root, "compiler", angle="radian", autolimits="false", inertiafromgeom="false")
    option = ET.SubElement(
        root, "option", timestep=_num(timestep), integrator=INTEGRATORS[integrator], gravity=_vec(model.gravity.linear)
    )
    ET.SubElement(option, "flag", constraint="disable", contact="disable", autoreset="disable")
    bodies = {0: ET.SubElement(root, "worldbody")}
    for j in range(1, model.njoints):
        kind, axis = _joint_kind(robot, j, np.asarray(data.joints[j].S, dtype=float).reshape(6, -1))
        placement = model.jointPlacements[j]
        quat = pin.Quaternion(placement.rotation)  # x, y, z, w in Pinocchio; w, x, y, z in MJCF
        body = ET.SubElement(
            bodies[int(model.parents[j])],
            "body",
            name=model.names[j],
            pos=_vec(placement.translation),
            quat=_vec([quat.w, quat.x, quat.y, quat.z]),
        )
        body.append(_inertial(model.inertias[j]))
        iv = model.joints[j].idx_v
        ET.SubElement(
            body,
            "joint",
            name=model.names[j],
            type=kind,
            axis=_vec(axis),
            limited="false",
            damping="0",
            frictionloss="0",
            armature=_num(model.armature[iv]),
        )
        bodies[j] = body
    ET.indent(root)
    return ET.tostring(root, encoding="unicode")


class MujocoPlant:
    """``robot``'s Pinocchio model integrated by MuJoCo (a :class:`~jointshield.simulation.PhysicsEngine`).

    Parameters
    ----------
    robot:
        The robot (or a perturbed model of it) to build the MuJoCo model from (:func:`to_mjcf`).
    timestep:
        MuJoCo's step [s]; a control period must be a whole number of them.
    integrator:
        ``"rk4"`` (default), ``"euler"`` (semi-implicit, as the Pinocchio plant's default) or
        ``"implicitfast"``.

    Attributes
    ----------
    name:
        ``"mujoco"`` (``Trajectory.meta["plant"]``).
    model, data:
        The ``mujoco.MjModel`` and its ``mujoco.MjData``.
    qpos_index, dof_index:
        Where each Pinocchio joint's position and velocity live in MuJoCo's ``qpos``/``qvel``
        (by joint, in Pinocchio's joint order, ``(njoints - 1,)``).
    warning:
        The last warning MuJoCo gave while the plant stepped (e.g. its divergence check), or
        ``None``. While it steps the plant takes MuJoCo's warnings, so none goes to a
        ``MUJOCO_LOG.TXT`` in the working directory.

    Raises
    ------
    RobotLoadError
        The model cannot be converted, or MuJoCo rejects it (its message says why, e.g. an
        inertia that breaks the triangle inequality).
    """

    name = "mujoco"

    def __init__(self, robot: Robot, *, timestep: float = TIMESTEP, integrator: str = "rk4") -> None:
        mujoco = _mujoco()
        self.robot = robot
        self.timestep = float(timestep)
        self.integrator = integrator
        self.mjcf = to_mjcf(robot, timestep=timestep, integrator=integrator)
        try:
            self.model = mujoco.MjModel.from_xml_string(self.mjcf)
        except ValueError as exc:
            raise RobotLoadError(
                f"MuJoCo rejected the model of robot {robot.name!r}: {exc}".replace("\n", " ")
            ) from exc
        self.data = mujoco.MjData(self.model)
        self._mj = mujoco
        self.warning: str | None = None
        m = robot.model
        ids = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, m.names[j]) for j in range(1, m.njoints)]
        self.qpos_index = np.array([self.model.jnt_qposadr[i] for i in ids], dtype=np.int64)
        self.dof_index = np.array([self.model.jnt_dofadr[i] for i in ids], dtype=np.int64)
        self._pin_q = np.array([m.joints[j].idx_q for j in range(1, m.njoints)], dtype=np.int64)
        self._pin_v = np.array([m.joints[j].idx_v for j in range(1, m.njoints)], dtype=np.int64)
        self._circle = np.array([m.joints[j].nq == 2 for j in range(1, m.njoints)], dtype=bool)
        self._perm = np.empty(m.nv, dtype=np.int64)  # MuJoCo dof of each Pinocchio dof
        self._perm[self._pin_v] = self.dof_index
        lim = robot.limited
        self._lim_adr = self.qpos_index[np.searchsorted(self._pin_v, np.flatnonzero(lim))]
        self._lower, self._upper = robot.lower[lim], robot.upper[lim]
        self._bad = [
            mujoco.mjtWarning.mjWARN_BADQACC,
            mujoco.mjtWarning.mjWARN_BADQVEL,
            mujoco.mjtWarning.mjWARN_BADQPOS,
        ]

    def __repr__(self) -> str:
        return f"MujocoPlant({self.robot.name!r}, integrator={self.integrator!r}, timestep={self.timestep:g})"

    # ------------------------------------------------------------------ layouts
    def to_mujoco(self, q: ArrayLike, v: ArrayLike) -> tuple[Array, Array]:
        """MuJoCo's ``(qpos, qvel)`` of a Pinocchio state ``q`` ``(nq,)``, ``v`` ``(nv,)``: a
        continuous joint's ``(cos θ, sin θ)`` becomes the angle ``θ`` [rad].
        """
        qa, va = np.asarray(q, dtype=float), np.asarray(v, dtype=float)
        qpos = np.empty(self.model.nq)
        line = ~self._circle
        qpos[self.qpos_index[line]] = qa[self._pin_q[line]]
        cq = self._pin_q[self._circle]
        qpos[self.qpos_index[self._circle]] = np.arctan2(qa[cq + 1], qa[cq])
        qvel = np.empty(self.model.nv)
        qvel[self._perm] = va
        return qpos, qvel

    def from_mujoco(self, qpos: ArrayLike, qvel: ArrayLike) -> tuple[Array, Array]:
        """The Pinocchio state ``(q, v)`` of MuJoCo's ``qpos``, ``qvel`` (the inverse of :meth:`to_mujoco`)."""
        qp, qv = np.asarray(qpos, dtype=float), np.asarray(qvel, dtype=float)
        q = np.empty(self.robot.nq)
        line = ~self._circle
        q[self._pin_q[line]] = qp[self.qpos_index[line]]
        th = qp[self.qpos_index[self._circle]]
        cq = self._pin_q[self._circle]
        q[cq], q[cq + 1] = np.cos(th), np.sin(th)
        return q, np.array(qv[self._perm], dtype=float)

    # ------------------------------------------------------------------ stepping
    def steps(self, dt: float) -> int:
        """MuJoCo steps in a control period of ``dt`` [s].

        Raises
        ------
        ConfigurationError
            ``dt`` is not a whole number of steps.
        """
        n = round(dt / self.timestep)
        if n < 1 or abs(n * self.timestep - dt) > 1e-9 * dt:
            raise ConfigurationError(
                f"the control period {dt!r} s is not a whole number of MuJoCo steps of {self.timestep!r} s"
            )
        return int(n)

    def period(self, q: Array, v: Array, tau: Array, dt: float) -> tuple[Array, Array, Array]:
        """``(q, v, worst)`` after ``dt`` [s] of MuJoCo under ``tau`` [N·m] ``(nv,)``, held as
        ``qfrc_applied``; ``worst`` the smallest distance to each limit over the steps ``(nv,)``.
        A state MuJoCo flags as diverged (a bad ``qacc``, ``qvel`` or ``qpos`` warning) comes back
        non-finite, as the Pinocchio plant's would.
        """
        mj, d = self._mj, self.data
        d.qpos[:], d.qvel[:] = self.to_mujoco(q, v)
        d.qfrc_applied[:] = 0.0
        d.qfrc_applied[self._perm] = tau
        before = [int(d.warning[w].number) for w in self._bad]
        worst = self.robot.limit_distance(q)
        lim = worst[self.robot.limited]
        previous = mj.get_mju_user_warning()
        mj.set_mju_user_warning(self._warn)
        try:
            for _ in range(self.steps(dt)):
                mj.mj_step(self.model, d)
                x = d.qpos[self._lim_adr]
                lim = np.minimum(lim, np.minimum(x - self._lower, self._upper - x))
        finally:
            mj.set_mju_user_warning(previous)
        worst[self.robot.limited] = lim
        if [int(d.warning[w].number) for w in self._bad] != before:
            nan_q, nan_v = np.full(self.robot.nq, np.nan), np.full(self.robot.nv, np.nan)
            return nan_q, nan_v, worst
        q1, v1 = self.from_mujoco(d.qpos, d.qvel)
        return q1, v1, worst

    def _warn(self, message: str) -> None:
        self.warning = str(message)

    # ------------------------------------------------------------------ dynamics at a state
    def mass_matrix(self, q: ArrayLike) -> Array:
        """MuJoCo's joint-space inertia (``mj_fullM``, armature included) at ``q`` ``(nq,)``, in
        Pinocchio's DoF order ``(nv, nv)``.
        """
        mj, d = self._mj, self.data
        d.qpos[:], d.qvel[:] = self.to_mujoco(q, np.zeros(self.robot.nv))
        mj.mj_forward(self.model, d)
        full = np.zeros((self.model.nv, self.model.nv))
        mj.mj_fullM(self.model, d, full)
        return full[np.ix_(self._perm, self._perm)]

    def bias(self, q: ArrayLike, v: ArrayLike) -> Array:
        """MuJoCo's bias forces ``qfrc_bias`` (Coriolis, centrifugal and gravity) [N·m] at ``(q, v)``,
        in Pinocchio's DoF order ``(nv,)``.
        """
        mj, d = self._mj, self.data
        d.qpos[:], d.qvel[:] = self.to_mujoco(q, v)
        mj.mj_forward(self.model, d)
        return np.array(d.qfrc_bias[self._perm], dtype=float)
