r"""TSID (Task Space Inverse Dynamics, ``tsid`` 1.10.0) as a torque filter: the ``tsid`` method.

Del Prete's viability bounds (``TaskJointPosVelAccBounds``, RA-L 2018) as a priority-0
constraint of a TSID inverse-dynamics QP, with the effort bounds (``TaskActuationBounds``,
priority 0) and a cost tracking the nominal acceleration (a ``TaskJointPosture`` with
``Kp = Kd = 0`` whose reference acceleration is :math:`a_{nom} = \mathrm{ABA}(q, v, \tau_{nom})`,
weight 1, priority 1), solved by ``SolverHQuadProgFast``; the torque sent is TSID's
``getActuatorForces``. The settings, as in TSID's own exercises (``tsid_manipulator.py``: joint
bounds and actuation bounds at priority 0, the posture at priority 1, ``SolverHQuadProgFast``):

- position bounds: the joint limits (``±1e10`` on joints without limits);
- velocity bounds: the velocity limits;
- acceleration bound :math:`\ddot q_{max}` of the viability condition: the benchmark shield's
  braking deceleration (as for ``cbf_qp`` and ``dcbf_qp``); the acceleration box
  :math:`|\ddot q| \le \ddot q_{max}` itself is off (``setImposeBounds(True, True, True, False)``),
  so that the filter is transparent away from the limits;
- time step: the control period (TSID uses twice it in its bounds, as in its source);
- effort bounds: :math:`\pm` the effort limits.

When the QP has no solution (the bounds conflict with the effort limits) the effort-clipped
nominal torque is sent and the period is counted in ``failures``, as for ``cbf_qp``.

TSID runs in its own environment (:mod:`jointshield.bench.tsid_env`: ``pin`` 4.0.0, which the
``tsid`` wheels were built against, while jointshield uses ``pin`` 4.1) in a worker process
(:mod:`jointshield.bench.tsid_worker`) that gets ``q, v, tau_nominal`` on stdin and answers
``tau, a`` on stdout. The model is sent as a plain description (the joints, placements,
inertias and limits; Pinocchio's serialisation differs between the two versions). One worker per
robot and control period is kept for the life of the process, so copies of a filter share it.
Robots with ``nq != nv`` (continuous joints) are refused: ``TaskJointPosVelAccBounds`` reads the
joint positions as the last ``nv`` entries of ``q``.
"""

from __future__ import annotations

import atexit
import hashlib
import json
import os
import select
import struct
import subprocess
import tempfile
from pathlib import Path
from typing import IO, Any

import numpy as np
from numpy.typing import NDArray

from ..errors import ConfigurationError, JointShieldError
from ..robot import Robot
from ..shield import Shield
from .tsid_env import tsid_env_problem, tsid_python

Array = NDArray[np.float64]

__all__ = ["REPLY_TIMEOUT", "TSIDError", "TSIDFilter", "model_description", "tsid_setup"]

#: Longest wait for one reply of the worker [s] (its start: importing Pinocchio and TSID).
REPLY_TIMEOUT = 60.0
WORKER = Path(__file__).with_name("tsid_worker.py")


class TSIDError(JointShieldError):
    """The TSID worker failed: it could not start, refused the setup, or died (the message says which)."""


def model_description(robot: Robot) -> dict[str, Any]:
    """The robot's model as plain data for :func:`jointshield.bench.tsid_worker.build_model`."""
    m = robot.model
    joints = []
    for j in range(1, m.njoints):
        jm, inertia = m.joints[j], m.inertias[j]
        axis = getattr(jm.extract(), "axis", None) if "Unaligned" in jm.shortname() else None
        joints.append(
            {
                "parent": int(m.parents[j]),
                "type": jm.shortname(),
                "axis": None if axis is None else [float(x) for x in np.asarray(axis)],
                "name": m.names[j],
                "placement": np.asarray(m.jointPlacements[j].homogeneous).tolist(),
                "mass": float(inertia.mass),
                "lever": np.asarray(inertia.lever).tolist(),
                "inertia": np.asarray(inertia.inertia).tolist(),
            }
        )
    return {
        "name": robot.name,
        "joints": joints,
        "lower_position": np.asarray(m.lowerPositionLimit).tolist(),
        "upper_position": np.asarray(m.upperPositionLimit).tolist(),
        "effort": np.asarray(m.effortLimit).tolist(),
        "velocity": np.asarray(m.velocityLimit).tolist(),
        "armature": np.asarray(m.armature).tolist(),
        "gravity": np.asarray(m.gravity.linear).tolist(),
    }


def tsid_setup(robot: Robot, control_dt: float, a_brake: Array | None = None) -> dict[str, Any]:
    """The worker's setup for ``robot`` at ``control_dt`` [s] (see the module docstring)."""
    if robot.model.nq != robot.nv:
        raise ConfigurationError(
            f"TSID's TaskJointPosVelAccBounds reads the joint positions as q[-nv:]; {robot.name} has "
            f"nq = {robot.model.nq} != nv = {robot.nv} (continuous joints)"
        )
    if not control_dt > 0.0:
        raise ConfigurationError(f"control_dt must be > 0 [s]; got {control_dt!r}")
    if a_brake is None:
        a_brake = Shield(robot, control_dt=control_dt).parameters.brake_acceleration
    big = 1e10
    lim = robot.limited
    return {
        "model": model_description(robot),
        "dt": float(control_dt),
        "lower": np.where(lim, robot.lower, -big).tolist(),
        "upper": np.where(lim, robot.upper, big).tolist(),
        "velocity": robot.speed_limit(big).tolist(),
        "a_brake": np.where(lim, np.asarray(a_brake, dtype=float), big).tolist(),
        "effort": np.asarray(robot.effort_limit, dtype=float).tolist(),
        "w_posture": 1.0,
    }


class _Worker:
    """One worker process serving one setup."""

    def __init__(self, python: Path, setup: dict[str, Any]) -> None:
        self._log: IO[bytes] = tempfile.TemporaryFile()
        try:
            self._proc = subprocess.Popen(
                [str(python), str(WORKER)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._log
            )
        except OSError as exc:
            raise TSIDError(f"could not start the TSID worker with {python}: {exc}") from exc
        raw = json.dumps(setup).encode()
        self._send(b"S" + struct.pack("<I", len(raw)) + raw)
        (n,) = struct.unpack("<I", self._recv(4))
        reply = json.loads(self._recv(n))
        if not reply.get("ok"):
            self.close()
            raise TSIDError(f"the TSID worker refused the setup: {reply.get('error')}")
        self.versions: dict[str, str] = reply.get("versions", {})
        self.nq, self.nv = len(setup["model"]["lower_position"]), len(setup["model"]["armature"])

    def _stderr(self) -> str:
        self._log.seek(0)
        text = self._log.read().decode(errors="replace").strip()
        return text[-2000:] if text else "(no output)"

    def _send(self, data: bytes) -> None:
        stdin = self._proc.stdin
        if stdin is None:
            raise TSIDError("the TSID worker has no input pipe")
        try:
            stdin.write(data)
            stdin.flush()
        except (BrokenPipeError, OSError) as exc:
            raise TSIDError(f"the TSID worker died: {self._stderr()}") from exc

    def _recv(self, n: int) -> bytes:
        out = self._proc.stdout
        if out is None:
            raise TSIDError("the TSID worker has no output pipe")
        buf = b""
        while len(buf) < n:
            ready, _, _ = select.select([out], [], [], REPLY_TIMEOUT)
            if not ready:
                self.close()
                raise TSIDError(f"the TSID worker did not answer within {REPLY_TIMEOUT:g} s")
            chunk = os.read(out.fileno(), n - len(buf))
            if not chunk:
                code = self._proc.wait()
                raise TSIDError(f"the TSID worker exited with status {code}: {self._stderr()}")
            buf += chunk
        return buf

    def step(self, q: Array, v: Array, tau: Array) -> Array:
        x = np.concatenate([q, v, tau]).astype("<f8")
        self._send(b"T" + x.tobytes())
        return np.frombuffer(self._recv(8 * (2 * self.nv + 1)), dtype="<f8").astype(float)

    def close(self) -> None:
        if self._proc.poll() is None:
            try:
                self._send(b"Q")
                self._proc.wait(timeout=5.0)
            except (TSIDError, subprocess.TimeoutExpired):
                self._proc.kill()
                self._proc.wait()
        self._log.close()


#: The workers of this process by setup digest, with the process id that started them (a forked
#: benchmark worker starts its own).
_WORKERS: dict[str, tuple[int, _Worker]] = {}


def _close_all() -> None:
    for pid, w in list(_WORKERS.values()):
        if pid == os.getpid():
            w.close()
    _WORKERS.clear()


atexit.register(_close_all)


class TSIDFilter:
    """TSID's torque filter ``(q, v, tau_nom) -> tau`` for ``robot`` at ``control_dt`` [s].

    The worker starts on the first call. Copies (:func:`copy.deepcopy`) share it.

    Attributes
    ----------
    failures:
        Control periods in which TSID's QP had no solution (the effort-clipped nominal was sent).
    last_acceleration:
        TSID's joint acceleration [rad/s²] ``(nv,)`` of the last call (``None`` before it, or
        after a failure).

    Raises
    ------
    ConfigurationError
        When the TSID environment is missing (:func:`~jointshield.bench.tsid_env.tsid_env_problem`)
        or the robot cannot be handled (``nq != nv``).
    """

    def __init__(self, robot: Robot, control_dt: float, env: Path | None = None) -> None:
        problem = tsid_env_problem(env)
        if problem is not None:
            raise ConfigurationError(problem)
        self.python = tsid_python(env)
        self.setup = tsid_setup(robot, control_dt)
        self.key = hashlib.sha256(json.dumps([str(self.python), self.setup]).encode()).hexdigest()
        self.nv = robot.nv
        self._eff = np.asarray(robot.effort_limit, dtype=float)
        self.failures = 0
        self.last_acceleration: Array | None = None

    def __deepcopy__(self, memo: dict[int, Any]) -> TSIDFilter:
        other = object.__new__(TSIDFilter)
        other.__dict__.update(self.__dict__)
        other.failures, other.last_acceleration = 0, None
        return other

    def worker(self) -> _Worker:
        """The worker of this process for this filter's setup (started if need be)."""
        entry = _WORKERS.get(self.key)
        if entry is None or entry[0] != os.getpid():
            entry = (os.getpid(), _Worker(self.python, self.setup))
            _WORKERS[self.key] = entry
        return entry[1]

    @property
    def versions(self) -> dict[str, str]:
        """The worker's Pinocchio, TSID and NumPy versions."""
        return dict(self.worker().versions)

    def __call__(self, q: Array, v: Array, tau: Array) -> Array:
        out = self.worker().step(np.asarray(q, dtype=float), np.asarray(v, dtype=float), np.asarray(tau, dtype=float))
        n = self.nv
        if out[-1] != 0.0 or not np.all(np.isfinite(out[: 2 * n])):
            self.failures += 1
            self.last_acceleration = None
            return np.clip(tau, -self._eff, self._eff)
        self.last_acceleration = out[n : 2 * n].copy()
        return out[:n].copy()
