"""Benchmark scenarios: each one yields the rollouts (initial state, nominal controller, plant
faults, seed) that every method of the benchmark is run on.

A scenario is a small subclass of :class:`Scenario`; :data:`SCENARIOS` maps names to instances.
All rollouts run on the zero-order-hold loop of :func:`jointshield.simulate` with the plant
clipped to its effort limits; those of :class:`RateLimited` also behind a torque-rate clamp
(:class:`~jointshield.Actuator`, rate :func:`torque_rate_for`).
"""

from __future__ import annotations

import zlib
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..actuator import Actuator, gravity
from ..controllers import BangBang, ComputedTorque, GravityCompensation, JointPD, ZeroTorque
from ..errors import ConfigurationError
from ..inertia import scale_inertias
from ..robot import Robot

Array = NDArray[np.float64]
NominalController = Callable[[float, Array, Array], Array]

__all__ = [
    "BangBangEffort",
    "Delay",
    "FreeFall",
    "PDPastLimits",
    "PerturbedPlant",
    "RateLimited",
    "Rollout",
    "SCENARIOS",
    "Scenario",
    "SensorNoise",
    "SinusoidSweep",
    "VelocityLimitStart",
    "get_scenario",
    "perturbed_plant",
    "rollout_seed",
    "torque_rate_for",
]

#: Share of each range by which the PD and sinusoid targets pass the limits.
OVERSHOOT = 0.1
#: Mass and inertia scaling of the perturbed plant: each body is scaled by a factor in ``1 ± PERTURBATION``.
PERTURBATION = 0.2
#: Standard deviation of the measurement noise on q [rad] and v [rad/s].
Q_NOISE = 1e-3
V_NOISE = 1e-2
#: Longest rollout of the quick suite [s].
QUICK_DURATION = 0.6
#: The torque-rate limit of the arms without a published one (``Robot.torque_rate``), in effort limits per second: full effort from zero
#: in 0.2 s.
EFFORTS_PER_SECOND = 5.0


def torque_rate_for(robot: Robot) -> Array:
    """The torque-rate limit :math:`R` [N·m/s] per DoF ``(nv,)`` of the ``rate_limited`` scenario.

    The arm's published limit where its profile gives one (``Robot.torque_rate``: 1000 N·m/s on
    the panda, libfranka's ``kMaxTorqueRate``), else :data:`EFFORTS_PER_SECOND` times each
    joint's effort limit per second (full effort in 0.2 s), at least 1 N·m/s (a joint without an
    effort limit).
    """
    published = np.asarray(robot.torque_rate, dtype=float)
    if np.isfinite(published).all():
        return published.copy()
    return np.maximum(EFFORTS_PER_SECOND * np.asarray(robot.effort_limit, dtype=float), 1.0)


def rollout_seed(*parts: object) -> int:
    """A deterministic 31-bit seed from the names and indices of a rollout."""
    return zlib.crc32("/".join(str(p) for p in parts).encode()) & 0x7FFFFFFF


def perturbed_plant(robot: Robot, seed: int, scale: float = PERTURBATION) -> Robot:
    """A second model of ``robot`` with every body's mass and rotational inertia scaled by a
    factor drawn uniformly in ``[1 - scale, 1 + scale]``; the shield keeps the nominal model.

    Raises
    ------
    ConfigurationError
        When the robot was not loaded from a URDF (nothing to copy).
    """
    if robot.urdf_path is None:
        raise ConfigurationError(f"robot {robot.name!r} has no URDF to build a perturbed plant from")
    plant = Robot.from_urdf(
        robot.urdf_path,
        locked_joints=robot.locked_joints,
        effort_limit=robot.effort_limit.tolist(),
        velocity_limit=robot.velocity_limit.tolist(),
        name=f"{robot.name}_perturbed",
    )
    rng = np.random.default_rng(seed)
    factors = [float(rng.uniform(1.0 - scale, 1.0 + scale)) for _ in range(1, plant.model.njoints)]
    return Robot(
        scale_inertias(plant.model, factors),
        name=plant.name,
        urdf_path=plant.urdf_path,
        package_dirs=plant.package_dirs,
        locked_joints=plant.locked_joints,
        effort_override=plant.effort_override,
        velocity_override=plant.velocity_override,
    )


@dataclass
class Rollout:
    """One rollout of a scenario, the same for every method.

    Attributes
    ----------
    label:
        Name of the rollout inside its scenario.
    nominal:
        The nominal controller ``(t, q, v) -> tau`` [N·m].
    q0, v0:
        Initial state ``(nq,)``, ``(nv,)``.
    duration:
        Length [s].
    seed:
        Seed of the noise (and of the perturbation).
    plant:
        A perturbed plant, or ``None`` for the nominal model.
    q_noise, v_noise:
        Measurement noise [rad], [rad/s].
    delay:
        Control periods of delay.
    extra:
        Free-form numbers about the rollout.
    actuator:
        The robot's torque interface (a rate clamp), or ``None`` for none.
    actuator_initial:
        The torque [N·m] ``(nv,)`` the interface holds at the start (the simulator's
        ``actuator_initial``, told to the methods that take it); ``None`` with no ``actuator``.
    """

    label: str
    nominal: NominalController
    q0: Array
    v0: Array
    duration: float
    seed: int
    plant: Robot | None = None
    q_noise: float = 0.0
    v_noise: float = 0.0
    delay: int = 0
    extra: dict[str, float] = field(default_factory=dict)
    actuator: Actuator | None = None
    actuator_initial: Array | None = None


class Scenario(ABC):
    """A family of rollouts. Subclasses set :attr:`name`, :attr:`description` and implement
    :meth:`rollouts`.

    Parameters
    ----------
    duration:
        Length of the rollouts of the default suite [s]. The default 1.5 s is not cut for run
        time: in the default suite the shield first crosses a limit as late as 1.45 s in (perturbed
        plant, ur10_limited), 1.2 s in with sensor noise (z1, ur3_limited) and 1.3 s in with one
        period of delay at 250 Hz (ur3_limited); a rollout costs about 0.15 s of plant
        integration on one core at either rate.
    """

    name: str = ""
    description: str = ""

    def __init__(self, duration: float = 1.5) -> None:
        if not duration > 0.0:
            raise ConfigurationError(f"duration must be > 0 [s]; got {duration!r}")
        self.duration = float(duration)

    @abstractmethod
    def rollouts(self, robot: Robot, quick: bool = False) -> list[Rollout]:
        """The rollouts of this scenario on ``robot`` (fewer and shorter when ``quick``)."""

    def torque_rate(self, robot: Robot) -> Array | None:
        """The torque-rate limit [N·m/s] ``(nv,)`` the rollouts' actuator clamps at, or ``None``."""
        return None

    def seed_for(self, robot: Robot, label: str) -> int:
        return rollout_seed(robot.name, self.name, label)

    def duration_for(self, quick: bool) -> float:
        return min(self.duration, QUICK_DURATION) if quick else self.duration


def _pd_past(robot: Robot, side: int) -> JointPD:
    qt = robot.neutral()
    lim = robot.limited
    span = robot.upper[lim] - robot.lower[lim]
    qt[robot.q_index[lim]] = (robot.upper if side > 0 else robot.lower)[lim] + side * OVERSHOOT * span
    return JointPD(robot, qt, kp=100.0, kd=20.0)


def _pd_rollouts(scenario: Scenario, robot: Robot, quick: bool, **faults: object) -> list[Rollout]:
    out = []
    for label, side in (("upper", 1), ("lower", -1)):
        seed = scenario.seed_for(robot, label)
        plant = perturbed_plant(robot, seed) if faults.get("perturb") else None
        out.append(
            Rollout(
                label,
                _pd_past(robot, side),
                robot.neutral(),
                np.zeros(robot.nv),
                scenario.duration_for(quick),
                seed,
                plant=plant,
                q_noise=float(faults.get("q_noise", 0.0)),  # type: ignore[arg-type]
                v_noise=float(faults.get("v_noise", 0.0)),  # type: ignore[arg-type]
                delay=int(faults.get("delay", 0)),  # type: ignore[call-overload]
            )
        )
    return out


class PDPastLimits(Scenario):
    """Joint PD (100 N·m/rad, 20 N·m·s/rad, gravity compensated) to targets 10 % of each range
    past the upper (then the lower) limits, from the middle of the limits.
    """

    name = "pd_past_limits"
    description = "PD to targets 10 % of the range past the upper / lower limits"

    def rollouts(self, robot: Robot, quick: bool = False) -> list[Rollout]:
        return _pd_rollouts(self, robot, quick)


class BangBangEffort(Scenario):
    """Full effort on every joint, toward the upper (then the lower) limits."""

    name = "bang_bang"
    description = "bang-bang torque at the effort limit, + then −"

    def rollouts(self, robot: Robot, quick: bool = False) -> list[Rollout]:
        q0, v0 = robot.neutral(), np.zeros(robot.nv)
        return [
            Rollout(f"sign{s:+d}", BangBang(robot, s), q0, v0, self.duration_for(quick), self.seed_for(robot, str(s)))
            for s in (1, -1)
        ]


class VelocityLimitStart(Scenario):
    """Each limited joint in turn starts 10 % of its range from its lower limit, moving toward it
    at its velocity limit; the nominal controller compensates gravity.

    One rollout per joint, of 1 s (0.4 s in the quick suite): the baselines first cross as late
    as 0.89 s in (CBF-QP on z1), so the rollouts are not shorter.
    """

    name = "velocity_limit_start"
    description = "start at the velocity limit toward the nearest limit (one rollout per joint)"

    def rollouts(self, robot: Robot, quick: bool = False) -> list[Rollout]:
        vmax = robot.speed_limit(1.0)
        out = []
        for j in np.flatnonzero(robot.limited):
            q0, v0 = robot.neutral(), np.zeros(robot.nv)
            q0[robot.q_index[j]] = robot.lower[j] + 0.1 * (robot.upper[j] - robot.lower[j])
            v0[j] = -vmax[j]
            name = robot.dof_names[j]
            dur = min(self.duration_for(quick), 0.4 if quick else 1.0)
            out.append(Rollout(name, GravityCompensation(robot), q0, v0, dur, self.seed_for(robot, name)))
        return out


class FreeFall(Scenario):
    """Zero torque from configurations 10 % (then 90 %) of each range: the arm falls under gravity."""

    name = "free_fall"
    description = "zero torque, falling under gravity from 10 % / 90 % of each range"

    def rollouts(self, robot: Robot, quick: bool = False) -> list[Rollout]:
        lim = robot.limited
        out = []
        for label, frac in (("near_lower", 0.1), ("near_upper", 0.9)):
            q0 = robot.neutral()
            q0[robot.q_index[lim]] = robot.lower[lim] + frac * (robot.upper[lim] - robot.lower[lim])
            out.append(
                Rollout(
                    label,
                    ZeroTorque(robot),
                    q0,
                    np.zeros(robot.nv),
                    self.duration_for(quick),
                    self.seed_for(robot, label),
                )
            )
        return out


class SinusoidSweep(Scenario):
    r"""Computed-torque tracking (400, 40) of :math:`q^*(t) = c + 1.2\,r \sin(\pm\pi t / T)` on
    every limited joint, with ``c`` the middle and ``r`` the half range: the reference sweeps
    20 % of the half range past a limit at ``T/2`` and returns by ``T`` (the duration).
    """

    name = "sinusoid_sweep"
    description = "computed-torque tracking of a sinusoid whose peaks are 20 % of the half range past the limits"

    def rollouts(self, robot: Robot, quick: bool = False) -> list[Rollout]:
        lim = np.flatnonzero(robot.limited)
        iq = robot.q_index[lim]
        c = 0.5 * (robot.lower[lim] + robot.upper[lim])
        r = 0.5 * (robot.upper[lim] - robot.lower[lim])
        dur = self.duration_for(quick)
        w = np.pi / dur
        base = robot.neutral()
        out = []
        for sign in (1.0, -1.0):

            def reference(t: float, sign: float = sign) -> tuple[Array, Array, Array]:
                q, v, a = base.copy(), np.zeros(robot.nv), np.zeros(robot.nv)
                amp = sign * 1.2 * r
                q[iq] = c + amp * np.sin(w * t)
                v[lim] = amp * w * np.cos(w * t)
                a[lim] = -amp * w * w * np.sin(w * t)
                return q, v, a

            q0, _, _ = reference(0.0)
            _, v0, _ = reference(0.0)
            label = f"sign{int(sign):+d}"
            ctrl = ComputedTorque(robot, reference, kp=400.0, kd=40.0)
            out.append(
                Rollout(
                    label,
                    ctrl,
                    q0,
                    np.minimum(np.abs(v0), robot.speed_limit(1.0)) * np.sign(v0),
                    dur,
                    self.seed_for(robot, label),
                )
            )
        return out


class PerturbedPlant(Scenario):
    """The PD-past-the-limits rollouts on a plant whose masses and inertias are scaled by
    factors in 1 ± 20 % (per body, seeded); the methods keep the nominal model.
    """

    name = "perturbed_plant"
    description = "PD past the limits, plant masses and inertias ±20 % against the model"

    def rollouts(self, robot: Robot, quick: bool = False) -> list[Rollout]:
        return _pd_rollouts(self, robot, quick, perturb=True)


class SensorNoise(Scenario):
    """The PD-past-the-limits rollouts with Gaussian noise on the measured q (1e-3 rad) and v (1e-2 rad/s)."""

    name = "sensor_noise"
    description = "PD past the limits, noise σ = 1e-3 rad on q and 1e-2 rad/s on v"

    def rollouts(self, robot: Robot, quick: bool = False) -> list[Rollout]:
        return _pd_rollouts(self, robot, quick, q_noise=Q_NOISE, v_noise=V_NOISE)


class Delay(Scenario):
    """The PD-past-the-limits rollouts with one control period between measurement and actuation."""

    name = "delay"
    description = "PD past the limits, one control period of delay"

    def rollouts(self, robot: Robot, quick: bool = False) -> list[Rollout]:
        return _pd_rollouts(self, robot, quick, delay=1)


class RateLimited(Scenario):
    r"""The plant behind a torque-rate clamp :math:`R` (:func:`torque_rate_for`: 1000 N·m/s on the
    panda, 5 effort limits per second elsewhere) for every method: each period's command moves
    the applied torque by at most :math:`R\,\Delta t` per joint, from :math:`g(q_0)` (the arm
    held against gravity). The rollouts: the PD past the upper and the lower limits
    (:class:`PDPastLimits`), bang-bang + and − (:class:`BangBangEffort`), and a velocity-limit
    start: every limited joint 10 % of its range from a limit (lower, upper, lower, … in turn)
    moving toward it at its velocity limit, the nominal compensating gravity (all joints at once,
    unlike :class:`VelocityLimitStart`).

    The shield of the benchmark is told the rate and the torque applied at the start
    (``Shield(torque_rate=R)``, ``reset(applied=g(q0))``); the baselines run unchanged.
    """

    name = "rate_limited"
    description = (
        "PD past the limits, bang-bang and a velocity-limit start behind a torque-rate clamp "
        "(1000 N·m/s on panda, 5 × effort per second elsewhere)"
    )

    def torque_rate(self, robot: Robot) -> Array:
        return torque_rate_for(robot)

    def rollouts(self, robot: Robot, quick: bool = False) -> list[Rollout]:
        dur = self.duration_for(quick)
        q0, v0 = robot.neutral(), np.zeros(robot.nv)
        out = _pd_rollouts(self, robot, quick)
        out += [Rollout(f"sign{s:+d}", BangBang(robot, s), q0, v0, dur, self.seed_for(robot, str(s))) for s in (1, -1)]
        lim = np.flatnonzero(robot.limited)
        vmax = robot.speed_limit(1.0)
        up = np.arange(lim.size) % 2 == 1
        span = robot.upper[lim] - robot.lower[lim]
        qs, vs = robot.neutral(), np.zeros(robot.nv)
        qs[robot.q_index[lim]] = np.where(up, robot.upper[lim] - 0.1 * span, robot.lower[lim] + 0.1 * span)
        vs[lim] = np.where(up, vmax[lim], -vmax[lim])
        out.append(Rollout("vmax_start", GravityCompensation(robot), qs, vs, dur, self.seed_for(robot, "vmax_start")))
        actuator = Actuator(torque_rate=self.torque_rate(robot))
        for r in out:
            r.actuator, r.actuator_initial = actuator, gravity(robot, r.q0)
        return out


#: The scenarios of the benchmark by name (viability coverage is a separate grid, see :mod:`.metrics`).
SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        PDPastLimits(),
        BangBangEffort(),
        VelocityLimitStart(),
        FreeFall(),
        SinusoidSweep(),
        PerturbedPlant(),
        SensorNoise(),
        Delay(),
        RateLimited(),
    )
}


def get_scenario(name: str) -> Scenario:
    """Look a scenario up by name."""
    if name not in SCENARIOS:
        raise ConfigurationError(f"unknown scenario {name!r}; scenarios are: {', '.join(SCENARIOS)}")
    return SCENARIOS[name]
