"""The benchmark's physics engines (``--plant``): which one integrates a rollout.

``"pinocchio"`` (the default) is :func:`jointshield.simulate`'s own plant, :func:`pinocchio.aba`
in 0.1 ms semi-implicit Euler steps; ``"mujoco"`` is the same Pinocchio model integrated by
MuJoCo (:class:`~jointshield.bench.mujoco_plant.MujocoPlant`, RK4 in 0.1 ms steps). Every method
runs with the same controllers, scenarios, faults and actuator model on either.
"""

from __future__ import annotations

from ..errors import ConfigurationError, JointShieldError
from ..robot import Robot
from ..simulation import PhysicsEngine
from .mujoco_plant import MujocoPlant

__all__ = ["DEFAULT_PLANT", "PLANTS", "check_plant", "plant_for", "plant_problem"]

#: The engines the benchmark can run on.
PLANTS = ("pinocchio", "mujoco")
DEFAULT_PLANT = "pinocchio"
#: MuJoCo plants built in this process, by ``id`` of their robot (kept with it, so the id stays its own).
_BUILT: dict[int, tuple[Robot, MujocoPlant]] = {}
#: Built plants kept at most (a perturbed plant is a new robot for each rollout).
_KEEP = 64


def check_plant(name: str) -> str:
    """``name`` if it is one of :data:`PLANTS`.

    Raises
    ------
    ConfigurationError
        Any other name; the message lists the engines.
    """
    if name not in PLANTS:
        raise ConfigurationError(f"unknown plant {name!r}; plants are: {', '.join(PLANTS)}")
    return name


def _mujoco_plant(robot: Robot) -> MujocoPlant:
    key = id(robot)
    if key not in _BUILT:
        if len(_BUILT) >= _KEEP:
            _BUILT.clear()
        _BUILT[key] = (robot, MujocoPlant(robot))
    return _BUILT[key][1]


def plant_for(robot: Robot, model: Robot | None, plant: str) -> Robot | PhysicsEngine | None:
    """What :func:`jointshield.simulate` gets as ``plant=`` for a rollout of ``robot`` whose
    plant model is ``model`` (a perturbed robot, or ``None`` for the robot itself) on the engine
    ``plant``: the model unchanged for Pinocchio, that model in MuJoCo for ``"mujoco"`` (built
    once per model in a process; it is stateless between periods).
    """
    if check_plant(plant) == "pinocchio":
        return model
    return _mujoco_plant(model if model is not None else robot)


def plant_problem(robot: Robot, plant: str) -> str | None:
    """Why ``robot`` cannot run on ``plant`` (``"error: …"``, the status and the reason), or ``None``."""
    if check_plant(plant) == "pinocchio":
        return None
    try:
        _mujoco_plant(robot)
    except JointShieldError as exc:
        return f"error: cannot run on the {plant} plant: {type(exc).__name__}: {exc}".replace("\n", " ")
    return None
