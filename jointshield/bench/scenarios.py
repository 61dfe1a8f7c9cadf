"""Benchmark scenarios: each one yields the rollouts (initial state, nominal controller, plant
faults, seed) that every method of the benchmark is run on.

A scenario is a small subclass of :class:`Scenario`; :data:`SCENARIOS` maps names to instances.
All rollouts run on the zero-order-hold loop of :func:`jointshield.simulate` with the plant
clipped to its effort limits.
"""

from __future__ import annotations

import zlib
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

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
    "Rollout",
    "SCENARIOS",
    "Scenario",
    "SensorNoise",
    "SinusoidSweep",
    "VelocityLimitStart",
    "get_scenario",
    "perturbed_plant",
    "rollout_seed",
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
    )
}


def get_scenario(name: str) -> Scenario:
    """Look a scenario up by name."""
    if name not in SCENARIOS:
        raise ConfigurationError(f"unknown scenario {name!r}; scenarios are: {', '.join(SCENARIOS)}")
    return SCENARIOS[name]
