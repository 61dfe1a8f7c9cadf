"""Rollouts: a zero-order-hold control loop over Pinocchio forward dynamics.

The simulator knows nothing of barriers: it calls a controller ``(t, q, v) -> tau`` once per
control period, holds the torque, optionally clips it to the plant's effort limits, and
integrates the plant with :func:`pinocchio.aba` in substeps, or hands the period to another
physics engine (a :class:`PhysicsEngine`, e.g. :class:`~jointshield.bench.mujoco_plant.MujocoPlant`).
Where the compiled extension is there (:mod:`jointshield.shield.compiled`), the loop over the
periods runs compiled for the Pinocchio plant by semi-implicit Euler, calling the controller back.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal, NamedTuple, Protocol, runtime_checkable

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from .actuator import Actuator, ActuatorState
from .errors import ConfigurationError, InvalidInputError
from .record import robot_record, shield_record
from .robot import Robot
from .shield import compiled
from .trajectory import Trajectory
from .validation import real_array, real_number

Array = NDArray[np.float64]

__all__ = ["ContinuousResult", "Integrator", "PhysicsEngine", "simulate", "simulate_continuous"]


@runtime_checkable
class PhysicsEngine(Protocol):
    """A physics engine that :func:`simulate` integrates instead of :func:`pinocchio.aba`.

    ``robot`` is the model the engine was built from: its effort limits clip the torque, its
    gravity starts an :class:`~jointshield.Actuator`, and it must have the simulated robot's
    joints. States are in Pinocchio's layout, ``q`` ``(nq,)`` and ``v`` ``(nv,)``, whatever the
    engine's own.
    """

    robot: Robot

    def period(self, q: Array, v: Array, tau: Array, dt: float) -> tuple[Array, Array, Array]:
        """``(q, v, worst)`` after ``dt`` [s] under the torque ``tau`` ``(nv,)`` [N·m] held over
        it; ``worst`` the smallest distance to each limit over the engine's steps, ``(nv,)``
        (:meth:`~jointshield.Robot.limit_distance`).
        """
        ...


def _state(robot: Robot, q0: ArrayLike, v0: ArrayLike | None) -> tuple[Array, Array]:
    if not isinstance(robot, Robot):
        raise ConfigurationError(f"robot must be a jointshield.Robot; got {type(robot).__name__}")
    q = real_array(q0, "q0", InvalidInputError)
    v = np.zeros(robot.nv) if v0 is None else real_array(v0, "v0", InvalidInputError)
    if q.shape != (robot.nq,):
        raise InvalidInputError(f"q0 must have shape ({robot.nq},); got {q.shape}")
    if v.shape != (robot.nv,):
        raise InvalidInputError(f"v0 must have shape ({robot.nv},); got {v.shape}")
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
        raise InvalidInputError("q0 and v0 must be finite")
    return q, v


def simulate(
    robot: Robot,
    controller: Callable[[float, Array, Array], ArrayLike],
    q0: ArrayLike,
    v0: ArrayLike | None = None,
    duration: float = 5.0,
    control_dt: float = 1e-3,
    *,
    substeps: int | None = None,
    integrator: Literal["euler", "rk4"] = "euler",
    clip: bool = True,
    plant: Robot | PhysicsEngine | None = None,
    q_noise: float = 0.0,
    v_noise: float = 0.0,
    delay: int = 0,
    seed: int | None = None,
    label: str = "",
    stop_on_violation: bool = False,
    external: Callable[[float, Array, Array], ArrayLike] | None = None,
    actuator: Actuator | None = None,
    actuator_initial: ArrayLike | None = None,
    loop: Literal["auto", "compiled", "python"] = "auto",
) -> Trajectory:
    """Run ``controller`` on the robot in a zero-order-hold loop.

    Parameters
    ----------
    robot:
        The robot; also the plant unless ``plant`` is given.
    controller:
        ``(t, q, v) -> tau``, called once per control period with the measured state.
    q0, v0:
        Initial configuration ``(nq,)`` and velocity ``(nv,)`` (default zero).
    duration:
        Length of the run [s].
    control_dt:
        Control period [s]; the torque is held constant over it.
    substeps:
        Plant integration steps per control period (default: steps of at most 0.1 ms).
    integrator:
        ``"euler"`` (semi-implicit Euler) or ``"rk4"``; ``substeps`` and ``integrator`` are those
        of the Pinocchio plant (a :class:`PhysicsEngine` steps as it was built to).
    clip:
        Clip the applied torque to the plant's effort limits (default on).
    plant:
        A different model of the same robot to integrate (e.g. with perturbed inertias), or
        another physics engine (a :class:`PhysicsEngine`) to integrate instead of Pinocchio.
        ``meta["plant"]`` names the engine: ``"pinocchio"``, or the engine's ``name`` (else its class name).
    q_noise, v_noise:
        Standard deviation of Gaussian noise added to the measured q [rad] and v [rad/s].
    delay:
        Control periods between measuring the state and applying the torque.
    seed:
        Seed of the noise.
    label:
        Stored in ``Trajectory.meta["label"]``.
    stop_on_violation:
        End the run at the first control period in which a limit was crossed (the
        trajectory is truncated there); useful for unshielded runs that would diverge.
    external:
        A torque the environment applies to the joints, ``(t, q, v) -> (nv,)`` [N·m]: a
        disturbance, not the actuators' torque, so it is added after the clipping. Evaluated
        on the true state once per control period and held over it.
    actuator:
        The robot's torque interface (:class:`~jointshield.Actuator`): a rate limit, a low-pass
        filter, gravity added by the robot. It acts on the command after the ``delay``; the
        plant's effort clipping comes after it. ``meta["rate_excess_steps"]`` and
        ``meta["rate_excess"]`` [N·m per period] record the commands that changed faster than its
        ``torque_rate``.
    actuator_initial:
        The command the interface holds when the run starts [N·m], ``(nv,)``; default the arm
        held against gravity (see :meth:`~jointshield.Actuator.start`).
    loop:
        The loop over the control periods. ``"auto"`` (default): compiled where the compiled
        extension is there (:mod:`jointshield.shield.compiled`) and the plant is Pinocchio's by
        semi-implicit Euler, with the controller and ``external`` called back from it; else the
        Python loop. The two take the same steps (the same noise draws, delay, interface, clip
        and plant) and agree to rounding. ``"python"``: the Python loop; ``"compiled"``: the
        compiled one, or a :class:`~jointshield.ConfigurationError` saying why it cannot run.
        ``meta["loop"]`` says which one ran.
    """
    q, v = _state(robot, q0, v0)
    if not callable(controller):
        raise ConfigurationError(f"controller must be callable (t, q, v) -> tau; got {type(controller).__name__}")
    _check_period(duration, control_dt)
    delay = _check_options(integrator, delay, q_noise, v_noise, seed, external)
    nsub = _substeps(substeps, control_dt)
    engine = plant if isinstance(plant, PhysicsEngine) else None
    plant_robot = _plant(robot, plant if engine is None else engine.robot)
    integrate = Integrator(plant_robot, control_dt / nsub, nsub, integrator)
    effort = np.asarray(plant_robot.effort_limit, dtype=float)
    if actuator is not None and not isinstance(actuator, Actuator):
        raise ConfigurationError(f"actuator must be a jointshield.Actuator; got {type(actuator).__name__}")
    interface = None if actuator is None else actuator.start(plant_robot, q, control_dt, actuator_initial)
    n = int(round(duration / control_dt))
    T: Array = np.arange(n + 1, dtype=float) * control_dt
    rows = _Rows(T, np.empty((n + 1, robot.nq)), *(np.empty((n + 1, robot.nv)) for _ in range(5)))
    rows.Q[0], rows.V[0], rows.MAR[0] = q, v, plant_robot.limit_distance(q)
    rows.NOM[:] = rows.TAU[:] = rows.APP[:] = np.nan
    periods = _Loop(controller, external, integrate, engine, interface, effort if clip else None, control_dt,
                    (delay, q_noise, v_noise), loop)  # fmt: skip
    last = periods.run(rows, seed, stop_on_violation)
    if last < n:  # stopped at the first period in which a limit was crossed
        n = last
        rows = _Rows(*(np.array(x[: n + 1], dtype=float) for x in rows))
        rows.NOM[-1] = rows.TAU[-1] = rows.APP[-1] = np.nan
    T, Q, V, NOM, TAU, APP, MAR = rows
    meta = {
        "robot": robot.name,
        "control_dt": control_dt,
        "substeps": nsub,
        "integrator": integrator,
        "plant": "pinocchio" if engine is None else str(getattr(engine, "name", type(engine).__name__)),
        "loop": "python" if periods.native is None else "compiled",
        "clip": clip,
        "label": label,
        "delay": delay,
        "q_noise": q_noise,
        "v_noise": v_noise,
        "external": external is not None,
        "dof_names": robot.dof_names,
        "lower": robot.lower.tolist(),
        "upper": robot.upper.tolist(),
        "effort_limit": robot.effort_limit.tolist(),
        "velocity_limit": [x if math.isfinite(x) else None for x in robot.velocity_limit.tolist()],
        "robot_source": robot_record(robot),
        "shield": shield_record(controller),
        "actuator": None if actuator is None else _describe(actuator, robot.nv),
        "rate_excess_steps": 0 if interface is None else interface.excess_steps,
        "rate_excess": 0.0 if interface is None else interface.worst_excess,
    }
    meta = {k: (None if isinstance(val, float) and not math.isfinite(val) else val) for k, val in meta.items()}
    meta["lower"] = [x if math.isfinite(x) else None for x in robot.lower.tolist()]
    meta["upper"] = [x if math.isfinite(x) else None for x in robot.upper.tolist()]
    return Trajectory(T, Q, V, NOM, TAU, APP, MAR, meta)


def _describe(actuator: Actuator, nv: int) -> dict[str, object]:
    rate = actuator.rate(nv)
    return {
        "torque_rate": [x if math.isfinite(x) else None for x in rate.tolist()],
        "limit_rate": bool(actuator.limit_rate),
        "cutoff": actuator.cutoff,
        "adds_gravity": bool(actuator.adds_gravity),
    }


def _check_period(duration: float, control_dt: float) -> None:
    if not (math.isfinite(real_number(duration, "duration")) and duration > 0.0):
        raise ConfigurationError(f"duration must be a positive number of seconds; got {duration!r}")
    if not (math.isfinite(real_number(control_dt, "control_dt")) and control_dt > 0.0):
        raise ConfigurationError(f"control_dt must be a positive number of seconds; got {control_dt!r}")
    if duration < control_dt * (1.0 - 1e-9):
        raise ConfigurationError(
            f"duration ({duration!r} s) is shorter than one control period ({control_dt!r} s); nothing to simulate"
        )


def _check_options(
    integrator: str, delay: int, q_noise: float, v_noise: float, seed: int | None, external: object
) -> int:
    """Validate the loop's options; returns the delay as an int."""
    if integrator not in ("euler", "rk4"):
        raise ConfigurationError(f"integrator must be 'euler' or 'rk4'; got {integrator!r}")
    dl = real_number(delay, "delay")
    if not math.isfinite(dl) or dl < 0 or int(dl) != dl:
        raise ConfigurationError(f"delay must be a whole number of control periods >= 0; got {delay!r}")
    for name, val in (("q_noise", q_noise), ("v_noise", v_noise)):
        x = real_number(val, name)
        if not (math.isfinite(x) and x >= 0.0):
            raise ConfigurationError(f"{name} must be a finite standard deviation >= 0; got {val!r}")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer))):
        raise ConfigurationError(f"seed must be an integer or None; got {seed!r}")
    if external is not None and not callable(external):
        raise ConfigurationError(f"external must be callable (t, q, v) -> tau; got {type(external).__name__}")
    return int(dl)


def _substeps(substeps: int | None, control_dt: float) -> int:
    if substeps is not None and (isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer))):
        raise ConfigurationError(f"substeps must be a whole number >= 1; got {substeps!r}")
    nsub = int(substeps) if substeps is not None else max(1, math.ceil(control_dt / 1e-4 - 1e-9))
    if nsub < 1:
        raise ConfigurationError(f"substeps must be >= 1; got {substeps!r}")
    return nsub


def _plant(robot: Robot, plant: object) -> Robot:
    """The robot to integrate: ``plant``, checked to have the robot's joints, or the robot."""
    if plant is not None and not isinstance(plant, Robot):
        raise ConfigurationError(
            f"plant must be a jointshield.Robot; got {type(plant).__name__} "
            "(or a jointshield.PhysicsEngine: .robot and .period(q, v, tau, dt))"
        )
    plant_robot = plant if plant is not None else robot
    if plant_robot.nq != robot.nq or plant_robot.nv != robot.nv:
        raise ConfigurationError(
            f"plant must have the same nq and nv as robot; got nq={plant_robot.nq}, nv={plant_robot.nv} "
            f"for nq={robot.nq}, nv={robot.nv}"
        )
    if plant_robot.dof_names != robot.dof_names:
        raise ConfigurationError(
            f"plant joints {plant_robot.dof_names} differ from the robot's joints {robot.dof_names}"
        )
    return plant_robot


def _measured(
    model: pin.Model, q: Array, v: Array, q_noise: float, v_noise: float, rng: np.random.Generator
) -> tuple[Array, Array]:
    """The state the controller reads: the true one, with Gaussian noise when asked for."""
    if not (q_noise > 0.0 or v_noise > 0.0):
        return q, v
    qm = pin.integrate(model, q, rng.normal(0.0, q_noise, model.nv)) if q_noise > 0.0 else q
    vm = v + rng.normal(0.0, v_noise, model.nv) if v_noise > 0.0 else v
    return qm, vm


def _command(controller: Callable[[float, Array, Array], ArrayLike], t: float, q: Array, v: Array, nv: int) -> Array:
    """The controller's torque at ``t`` on copies of the measured state, checked."""
    return _checked_command(controller(t, q.copy(), v.copy()), t, nv)


def _checked_command(raw: ArrayLike, t: float, nv: int) -> Array:
    cmd = real_array(raw, "controller output", InvalidInputError)
    if cmd.shape != (nv,):
        raise InvalidInputError(f"controller returned shape {cmd.shape}; expected ({nv},)")
    if not np.all(np.isfinite(cmd)):
        raise InvalidInputError(f"controller returned non-finite torque at t={t:.6g}: {cmd.tolist()}")
    return cmd


def _external(external: Callable[[float, Array, Array], ArrayLike], t: float, q: Array, v: Array, nv: int) -> Array:
    return _checked_external(external(t, q.copy(), v.copy()), t, nv)


def _checked_external(raw: ArrayLike, t: float, nv: int) -> Array:
    ext = real_array(raw, "external torque", InvalidInputError)
    if ext.shape != (nv,) or not np.all(np.isfinite(ext)):
        raise InvalidInputError(f"external torque must be finite with shape ({nv},); got {ext.tolist()} at t={t:.6g}")
    return ext


class _Rows(NamedTuple):
    """A run's rows, ``n + 1`` each: times, states, torques and limit distances (:class:`Trajectory`)."""

    T: Array
    Q: Array
    V: Array
    NOM: Array
    TAU: Array
    APP: Array
    MAR: Array


#: Control periods the compiled loop runs per call (their noise is drawn per call).
LOOP_CHUNK = 1024


class _Loop:
    """:func:`simulate`'s loop over the control periods: in Python, or, for the Pinocchio plant
    by semi-implicit Euler where the extension is there (:mod:`jointshield.shield.compiled`),
    compiled (the controller and ``external`` called back), with the same steps.
    """

    def __init__(
        self,
        controller: Callable[[float, Array, Array], ArrayLike],
        external: Callable[[float, Array, Array], ArrayLike] | None,
        integrate: Integrator,
        engine: PhysicsEngine | None,
        interface: ActuatorState | None,
        effort: Array | None,
        control_dt: float,
        options: tuple[int, float, float],
        kind: str = "auto",
    ) -> None:
        self.controller, self.external = controller, external
        self.integrate, self.engine, self.interface = integrate, engine, interface
        self.effort, self.control_dt = effort, control_dt  # effort None: no clip
        self.delay, self.q_noise, self.v_noise = options
        self.nv = integrate.robot.nv
        if kind not in ("auto", "compiled", "python"):
            raise ConfigurationError(f"loop must be 'auto', 'compiled' or 'python'; got {kind!r}")
        why = None
        if engine is not None:
            why = "the plant is another physics engine"
        elif integrate.native is None:
            why = "the plant is integrated by RK4" if integrate.rk4 else f"the extension is not used: {integrate.why}"
        if kind == "compiled" and why is not None:
            raise ConfigurationError(f"loop='compiled' cannot run here: {why}")
        #: The compiled loop, or ``None``: the Python one.
        self.native = None if kind == "python" or why is not None else self._compiled()

    def _compiled(self) -> Any:
        it, a = self.integrate, self.interface
        actuator = None
        if a is not None:
            actuator = {
                "gain": float(a.gain),
                "step_limit": np.asarray(a.step_limit, dtype=float),
                "limit_rate": bool(a.actuator.limit_rate),
                "adds_gravity": bool(a.actuator.adds_gravity),
                "last": a.last,
            }
        effort = np.full(self.nv, np.inf) if self.effort is None else self.effort
        return compiled.make_loop(
            it.native, it.h, it.nsub, it.q_limited, it.lower, it.upper, np.flatnonzero(it.robot.limited),
            effort, self.effort is not None, self.delay, self.q_noise, self.v_noise, actuator,
        )  # fmt: skip

    def run(self, rows: _Rows, seed: int | None, stop: bool) -> int:
        """Fill ``rows`` from their first state; returns the last row written (fewer than the
        periods where ``stop`` ended the run at a crossing).
        """
        rng = np.random.default_rng(seed)
        if self.native is None:
            return self._python(rows, rng, stop)
        return self._native(self.native, rows, rng, stop)

    def _native(self, native: Any, rows: _Rows, rng: np.random.Generator, stop: bool) -> int:
        n, nv = len(rows.T) - 1, self.nv
        kinds = int(self.q_noise > 0.0) + int(self.v_noise > 0.0)
        k = 0
        while k < n:
            k1 = min(n, k + LOOP_CHUNK)
            # the draws of simulation._measured, period by period: q's noise, then v's
            noise = rng.standard_normal((k1 - k, kinds, nv)) if kinds else np.empty((0, 0, 0))
            last, status = native.run(
                self.controller, self.external, lambda raw, t: _checked_command(raw, t, nv),
                lambda raw, t: _checked_external(raw, t, nv), *rows, noise, k, k1, stop,
            )  # fmt: skip
            if status == 1:
                raise InvalidInputError(f"the plant diverged at t={rows.T[last]:.6g} (non-finite state)")
            k = last if status == 2 else k1
            if status == 2:
                break
        if self.interface is not None:  # the actuator's state as the Python loop leaves it
            self.interface.last = native.last
            self.interface.excess_steps = int(native.excess_steps)
            self.interface.worst_excess = float(native.worst_excess)
        return k

    def _python(self, rows: _Rows, rng: np.random.Generator, stop: bool) -> int:
        model, nv, n = self.integrate.model, self.nv, len(rows.T) - 1
        q, v = rows.Q[0].copy(), rows.V[0].copy()
        pending: list[Array] = []
        for k in range(n):
            t = float(rows.T[k])
            qm, vm = _measured(model, q, v, self.q_noise, self.v_noise, rng)
            cmd = _command(self.controller, t, qm, vm, nv)
            nominal = getattr(self.controller, "last_nominal", None)
            rows.NOM[k] = cmd if nominal is None else nominal
            rows.TAU[k] = cmd
            pending.append(cmd)
            applied = pending.pop(0) if len(pending) > self.delay else pending[0]
            if self.interface is not None:
                applied = self.interface(applied, q)
            if self.effort is not None:
                applied = np.clip(applied, -self.effort, self.effort)
            rows.APP[k] = applied
            if self.external is not None:
                applied = applied + _external(self.external, t, q, v, nv)
            if self.engine is None:
                q, v, worst = self.integrate.period(q, v, applied)
            else:
                q, v, worst = self.engine.period(q, v, applied, self.control_dt)
            if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
                raise InvalidInputError(f"the plant diverged at t={rows.T[k + 1]:.6g} (non-finite state)")
            rows.Q[k + 1], rows.V[k + 1], rows.MAR[k + 1] = q, v, worst
            if stop and bool((worst < 0.0).any()):
                return k + 1
        return n


class Integrator:
    """The plant's forward dynamics over one control period: ``nsub`` steps of ``h`` [s] of
    :func:`pinocchio.aba`, by semi-implicit Euler (``integrator="euler"``) or ``"rk4"``, the
    torque held over the period. :func:`simulate` runs one per rollout;
    :class:`~jointshield.hardware.SimulatedInterface` steps one period per command. Where the
    compiled extension is there (:mod:`jointshield.shield.compiled`), a semi-implicit Euler
    period runs in one call of it, the same steps as the Python loop.
    """

    def __init__(self, plant: Robot, h: float, nsub: int, integrator: str) -> None:
        self.robot = plant
        self.model = plant.model
        self.data = self.model.createData()
        self.h = h
        self.nsub = nsub
        self.rk4 = integrator == "rk4"
        lim = plant.limited
        self._limited = lim
        self._iq = plant.q_index[lim]
        #: The limited DoFs' configuration indices and their limits (the ``worst`` of :meth:`period`).
        self.q_limited = [int(i) for i in self._iq]
        self.lower, self.upper = plant.lower[lim], plant.upper[lim]
        rebuilt = compiled.rebuild(self.model) if compiled.available() and not self.rk4 else None
        #: The plant rebuilt by the compiled extension, which runs a semi-implicit Euler period
        #: in one call (:mod:`jointshield.shield.compiled`), or ``None``: the Python loop.
        self.native = None if rebuilt is None or isinstance(rebuilt, str) else rebuilt
        #: Why :attr:`native` is ``None`` (``""`` where it is not).
        self.why = rebuilt if isinstance(rebuilt, str) else (compiled.unavailable_reason() or "")

    def _limit_distance(self, q: Array) -> Array:
        """The limited DoFs' distances to their nearer limit (:meth:`Robot.limit_distance`)."""
        qd = q[self._iq]
        return np.minimum(qd - self.lower, self.upper - qd)

    def _accel(self, q: Array, v: Array, tau: Array) -> Array:
        return np.array(pin.aba(self.model, self.data, q, v, tau))

    def period(self, q: Array, v: Array, tau: Array) -> tuple[Array, Array, Array]:
        """``(q, v, worst)`` after one period under ``tau``; ``worst`` the smallest distance to
        each limit over the period's steps (``(nv,)``).
        """
        done = None
        if self.native is not None:  # the same steps in one compiled call (None: a non-finite input)
            done = self.native.euler_period(q, v, tau, self.h, self.nsub, self.q_limited, self.lower, self.upper)
        if done is not None:
            q, v, worst = done
        else:
            worst = self._limit_distance(q)
            for _ in range(self.nsub):
                q, v = self._rk4(q, v, tau) if self.rk4 else self._euler(q, v, tau)
                worst = np.minimum(worst, self._limit_distance(q))
        out = np.full(self.robot.nv, np.inf)
        out[self._limited] = worst
        return q, v, out

    def _euler(self, q: Array, v: Array, tau: Array) -> tuple[Array, Array]:
        h = self.h
        v = v + h * self._accel(q, v, tau)
        return pin.integrate(self.model, q, v * h), v

    def _rk4(self, q: Array, v: Array, tau: Array) -> tuple[Array, Array]:
        h, model, accel = self.h, self.model, self._accel
        k1v = accel(q, v, tau)
        k1q = v
        q2 = pin.integrate(model, q, 0.5 * h * k1q)
        k2q = v + 0.5 * h * k1v
        k2v = accel(q2, k2q, tau)
        q3 = pin.integrate(model, q, 0.5 * h * k2q)
        k3q = v + 0.5 * h * k2v
        k3v = accel(q3, k3q, tau)
        q4 = pin.integrate(model, q, h * k3q)
        k4q = v + h * k3v
        k4v = accel(q4, k4q, tau)
        q = pin.integrate(model, q, h / 6.0 * (k1q + 2 * k2q + 2 * k3q + k4q))
        return q, v + h / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)


@dataclass
class ContinuousResult:
    """Result of :func:`simulate_continuous`.

    Attributes
    ----------
    t, q, v:
        Dense output at the requested times, ``(N,)``, ``(N, nq)``, ``(N, nv)``.
    crossed:
        Whether a limit was crossed (the integration stops there).
    crossing_time:
        Time of the crossing [s], or ``None``.
    min_margin:
        Smallest distance to a limit over the run per DoF ``(nv,)`` [rad].
    """

    t: Array
    q: Array
    v: Array
    crossed: bool
    crossing_time: float | None
    min_margin: Array


def simulate_continuous(
    robot: Robot,
    acceleration: Callable[[float, Array, Array], Array],
    q0: ArrayLike,
    v0: ArrayLike | None = None,
    duration: float = 5.0,
    *,
    rtol: float = 1e-9,
    atol: float = 1e-11,
    max_step: float = np.inf,
    samples: int = 1001,
) -> ContinuousResult:
    r"""Integrate a continuous-time closed loop :math:`\ddot q = a(t, q, \dot q)` with
    :func:`scipy.integrate.solve_ivp` (``DOP853``), stopping on a limit crossing.

    Only robots whose ``nq == nv`` are supported (configuration vectors are integrated
    directly). ``acceleration`` is typically
    ``lambda t, q, v: shield.acceleration(q, v, controller(t, q, v))``.
    """
    q, v = _state(robot, q0, v0)
    if robot.nq != robot.nv:
        raise ConfigurationError("simulate_continuous needs nq == nv (no continuous joints)")
    nv = robot.nv
    lim = robot.limited

    def rhs(t: float, y: Array) -> Array:
        return np.concatenate([y[nv:], acceleration(t, y[:nv], y[nv:])])

    def event(t: float, y: Array) -> float:
        return float(np.min(robot.limit_distance(y[:nv])[lim]))

    event.terminal = True  # type: ignore[attr-defined]
    event.direction = -1  # type: ignore[attr-defined]
    t_eval = np.linspace(0.0, duration, samples)
    from scipy.integrate import solve_ivp  # only the continuous-time runs need SciPy's integrator

    sol = solve_ivp(
        rhs,
        (0.0, duration),
        np.concatenate([q, v]),
        method="DOP853",
        t_eval=t_eval,
        events=event,
        rtol=rtol,
        atol=atol,
        max_step=max_step,
    )
    crossed = bool(sol.t_events[0].size)
    ys = sol.y.T
    margins = np.array([robot.limit_distance(y[:nv]) for y in ys]) if ys.size else np.full((1, nv), np.inf)
    return ContinuousResult(
        t=sol.t,
        q=ys[:, :nv],
        v=ys[:, nv:],
        crossed=crossed,
        crossing_time=float(sol.t_events[0][0]) if crossed else None,
        min_margin=margins.min(axis=0),
    )
