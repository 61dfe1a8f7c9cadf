r"""The TSID torque filter's worker process: run by the Python of the TSID environment
(:mod:`jointshield.bench.tsid_env`) as a script, it needs only NumPy, Pinocchio and TSID and
imports nothing of jointshield.

Protocol on stdin/stdout, little-endian, one request and one reply at a time:

- ``b"S"`` + ``uint32`` length + JSON setup (:func:`build_model`'s description, the bounds and
  the settings, see :class:`~jointshield.bench.tsid_filter.TSIDFilter`); reply ``uint32`` length +
  JSON ``{"ok": true, "versions": …}`` or ``{"ok": false, "error": "…"}``.
- ``b"T"`` + ``float64`` × (nq + 2 nv): ``q``, ``v``, ``tau_nominal``; reply ``float64`` ×
  (2 nv + 1): the torque ``tau``, TSID's acceleration ``a`` and the solver status (0: solved).
- ``b"Q"``: quit.

The filter: the nominal acceleration :math:`a_{nom} = \mathrm{ABA}(q, v, \tau_{nom})` is tracked by
a ``TaskJointPosture`` with zero gains (its desired acceleration is its reference's second
derivative), weight 1 at priority 1; ``TaskJointPosVelAccBounds`` (position, velocity and
viability bounds, the acceleration box off) and ``TaskActuationBounds`` (the effort limits) are
priority-0 constraints; ``SolverHQuadProgFast`` solves; the torque is
``formulation.getActuatorForces``.
"""

from __future__ import annotations

import json
import struct
import sys
from typing import Any, BinaryIO

import numpy as np

__all__ = ["TSIDWorker", "build_model", "main"]


def build_model(desc: dict[str, Any]) -> Any:
    """A ``pinocchio.Model`` from a plain description (joints, placements, inertias, limits).

    ``desc["joints"]`` lists, after the universe, each joint's ``parent``, ``type`` (the
    Pinocchio short name, e.g. ``"JointModelRZ"``), ``axis`` (unaligned joints), ``name``,
    ``placement`` (4×4), ``mass``, ``lever`` (3,) and ``inertia`` (3×3, at the centre of mass).
    """
    import pinocchio as pin

    model = pin.Model()
    model.name = str(desc.get("name", "robot"))
    for j in desc["joints"]:
        kind = j["type"]
        if kind in ("JointModelRevoluteUnaligned", "JointModelPrismaticUnaligned"):
            jm = getattr(pin, kind)(np.asarray(j["axis"], dtype=float))
        elif kind in {f"JointModel{k}{a}" for k in ("R", "P", "RUB") for a in "XYZ"}:
            jm = getattr(pin, kind)()
        else:
            raise ValueError(f"joint {j['name']!r} has type {kind}, which the TSID worker does not rebuild")
        placement = pin.SE3(np.asarray(j["placement"], dtype=float))
        jid = model.addJoint(int(j["parent"]), jm, placement, str(j["name"]))
        inertia = pin.Inertia(float(j["mass"]), np.asarray(j["lever"]), np.asarray(j["inertia"]))
        model.appendBodyToJoint(jid, inertia, pin.SE3.Identity())
    model.lowerPositionLimit = np.asarray(desc["lower_position"], dtype=float)
    model.upperPositionLimit = np.asarray(desc["upper_position"], dtype=float)
    model.effortLimit = np.asarray(desc["effort"], dtype=float)
    model.velocityLimit = np.asarray(desc["velocity"], dtype=float)
    model.armature = np.asarray(desc["armature"], dtype=float)
    model.gravity.linear = np.asarray(desc["gravity"], dtype=float)
    return model


class TSIDWorker:
    """One TSID formulation for one robot and control period (see the module docstring)."""

    def __init__(self, setup: dict[str, Any]) -> None:
        import pinocchio as pin
        import tsid

        self._pin, self._tsid = pin, tsid
        self.model = build_model(setup["model"])
        self.data = self.model.createData()
        self.nq, self.nv = self.model.nq, self.model.nv
        self.dt = float(setup["dt"])
        self.t = 0.0
        robot = tsid.RobotWrapper(self.model, tsid.FIXED_BASE_SYSTEM, False)
        self._robot = robot
        form = tsid.InverseDynamicsFormulationAccForce("tsid", robot, False)
        q0, v0 = pin.neutral(self.model), np.zeros(self.nv)
        form.computeProblemData(0.0, q0, v0)
        bounds = tsid.TaskJointPosVelAccBounds("task-joint-bounds", robot, self.dt, False)
        bounds.setPositionBounds(np.asarray(setup["lower"]), np.asarray(setup["upper"]))
        bounds.setVelocityBounds(np.asarray(setup["velocity"]))
        bounds.setAccelerationBounds(np.asarray(setup["a_brake"]))
        bounds.setImposeBounds(True, True, True, False)  # the acceleration box would cap every motion
        form.addMotionTask(bounds, 1.0, 0, 0.0)
        actuation = tsid.TaskActuationBounds("task-actuation-bounds", robot)
        effort = np.asarray(setup["effort"], dtype=float)
        actuation.setBounds(-effort, effort)
        form.addActuationTask(actuation, 1.0, 0, 0.0)
        posture = tsid.TaskJointPosture("task-posture", robot)
        posture.setKp(np.zeros(self.nv))
        posture.setKd(np.zeros(self.nv))
        form.addMotionTask(posture, float(setup.get("w_posture", 1.0)), 1, 0.0)
        self._sample = tsid.TrajectorySample(self.nq, self.nv)
        self._posture, self._bounds, self._actuation, self.formulation = posture, bounds, actuation, form
        self.solver = tsid.SolverHQuadProgFast("qp solver")
        self.solver.resize(form.nVar, form.nEq, form.nIn)

    def step(self, q: np.ndarray, v: np.ndarray, tau_nominal: np.ndarray) -> np.ndarray:
        """``(tau, a, status)`` as one array ``(2 nv + 1,)``."""
        a_nom = self._pin.aba(self.model, self.data, q, v, tau_nominal)
        self._sample.value(q)
        self._sample.derivative(v)
        self._sample.second_derivative(np.asarray(a_nom))
        self._posture.setReference(self._sample)
        hqp = self.formulation.computeProblemData(self.t, q, v)
        self.t += self.dt
        sol = self.solver.solve(hqp)
        out = np.empty(2 * self.nv + 1)
        if sol.status != 0:
            out[:] = np.nan
            out[-1] = float(sol.status)
            return out
        out[: self.nv] = self.formulation.getActuatorForces(sol)
        out[self.nv : 2 * self.nv] = self.formulation.getAccelerations(sol)
        out[-1] = 0.0
        return out


def _read(stream: BinaryIO, n: int) -> bytes:
    buf = stream.read(n)
    if len(buf) != n:
        raise EOFError("the client closed the pipe")
    return buf


def _reply(out: BinaryIO, obj: dict[str, Any]) -> None:
    raw = json.dumps(obj).encode()
    out.write(struct.pack("<I", len(raw)) + raw)
    out.flush()


def _versions() -> dict[str, str]:
    from importlib.metadata import version

    import pinocchio as pin

    return {"pinocchio": pin.__version__, "tsid": version("tsid"), "numpy": np.__version__}


def main() -> int:
    """Serve requests on stdin/stdout until ``b"Q"`` or the end of stdin."""
    inp, out = sys.stdin.buffer, sys.stdout.buffer
    worker: TSIDWorker | None = None
    while True:
        try:
            op = _read(inp, 1)
        except EOFError:
            return 0
        if op == b"Q":
            return 0
        if op == b"S":
            (n,) = struct.unpack("<I", _read(inp, 4))
            try:
                worker = TSIDWorker(json.loads(_read(inp, n)))
                _reply(out, {"ok": True, "versions": _versions()})
            except Exception as exc:  # noqa: BLE001 - told to the client, which raises it
                worker = None
                _reply(out, {"ok": False, "error": f"{type(exc).__name__}: {exc}"})
        elif op == b"T" and worker is not None:
            x = np.frombuffer(_read(inp, 8 * (worker.nq + 2 * worker.nv)), dtype="<f8")
            q, v, tau = x[: worker.nq], x[worker.nq : worker.nq + worker.nv], x[worker.nq + worker.nv :]
            out.write(worker.step(q.copy(), v.copy(), tau.copy()).astype("<f8").tobytes())
            out.flush()
        else:
            sys.stderr.write(f"unexpected request {op!r} (no setup yet?)\n")
            return 2


if __name__ == "__main__":
    sys.exit(main())
