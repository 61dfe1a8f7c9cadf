"""Robots: a Pinocchio model with its joint position, velocity and effort limits.

Three ways in: a URDF (:meth:`Robot.from_urdf`), a model of the installed
``example-robot-data`` by name (:meth:`Robot.from_example`), or a TOML profile
(:meth:`Robot.from_profile`, examples in ``robots/``).
"""

from __future__ import annotations

import os
import site
import sys
import tomllib
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from .errors import ConfigurationError, LimitsError, RobotLoadError, UnknownJointError, UnknownRobotError
from .validation import real_number

Array = NDArray[np.float64]

__all__ = ["EXAMPLE_ROBOTS", "ExampleRobot", "Robot", "example_robot_data_dir", "profiles_dir"]


@dataclass(frozen=True)
class ExampleRobot:
    """Where an ``example-robot-data`` model lives and which of its joints to lock."""

    urdf: str
    locked: tuple[str, ...] = ()
    srdf: str | None = None


#: The arm-like models of ``example-robot-data`` that :meth:`Robot.from_example` knows.
EXAMPLE_ROBOTS: dict[str, ExampleRobot] = {
    "panda": ExampleRobot(
        "panda_description/urdf/panda.urdf",
        ("panda_finger_joint1", "panda_finger_joint2"),
        "panda_description/srdf/panda.srdf",
    ),
    "ur3": ExampleRobot("ur_description/urdf/ur3_robot.urdf"),
    "ur3_limited": ExampleRobot("ur_description/urdf/ur3_joint_limited_robot.urdf"),
    "ur5": ExampleRobot("ur_description/urdf/ur5_robot.urdf", srdf="ur_description/srdf/ur5.srdf"),
    "ur5_limited": ExampleRobot("ur_description/urdf/ur5_joint_limited_robot.urdf"),
    "ur10": ExampleRobot("ur_description/urdf/ur10_robot.urdf"),
    "ur10_limited": ExampleRobot("ur_description/urdf/ur10_joint_limited_robot.urdf"),
    "xarm7": ExampleRobot("xarm_description/urdf/xarm7.urdf", srdf="xarm_description/srdf/xarm7.srdf"),
    "z1": ExampleRobot("z1_description/urdf/z1.urdf", ("jointGripper",), "z1_description/srdf/z1.srdf"),
    "so100": ExampleRobot("so_arm_description/urdf/so100.urdf", ("gripper",)),
    "so101": ExampleRobot("so_arm_description/urdf/so101.urdf", ("gripper",)),
    "kinova": ExampleRobot("kinova_description/robots/kinova.urdf", srdf="kinova_description/srdf/kinova.srdf"),
    "baxter": ExampleRobot(
        "baxter_description/urdf/baxter.urdf",
        (
            "head_pan",
            "right_s0",
            "right_s1",
            "right_e0",
            "right_e1",
            "right_w0",
            "right_w1",
            "right_w2",
            "l_gripper_l_finger_joint",
            "l_gripper_r_finger_joint",
            "r_gripper_l_finger_joint",
            "r_gripper_r_finger_joint",
        ),
    ),
    "talos_arm": ExampleRobot("talos_data/robots/talos_left_arm.urdf", ("gripper_left_joint",)),
    "tiago": ExampleRobot("tiago_description/robots/tiago_no_hand.urdf"),
    "finger_edu": ExampleRobot("finger_edu_description/robots/finger_edu.urdf"),
    "double_pendulum": ExampleRobot("double_pendulum_description/urdf/double_pendulum.urdf"),
    "asr_twodof": ExampleRobot("asr_twodof_description/urdf/TwoDofs.urdf"),
}


def _candidate_roots() -> Iterable[Path]:
    env = os.environ.get("EXAMPLE_ROBOT_DATA_DIR")
    if env:
        yield Path(env)
    try:  # example-robot-data 4.x ships a Python package that knows its model directory
        from example_robot_data.path import EXAMPLE_ROBOT_DATA_MODEL_DIR  # type: ignore[import-not-found]

        yield Path(EXAMPLE_ROBOT_DATA_MODEL_DIR)
    except ImportError:
        pass
    prefixes = [*site.getsitepackages(), site.getusersitepackages(), *sys.path]
    for p in prefixes:
        yield Path(p) / "cmeel.prefix" / "share" / "example-robot-data" / "robots"
    for p in (sys.prefix, sys.base_prefix, "/usr/local", "/usr", "/opt/openrobots"):
        yield Path(p) / "share" / "example-robot-data" / "robots"


@cache
def example_robot_data_dir() -> Path:
    """Return the ``robots`` directory of the installed ``example-robot-data``.

    Works with the 6.x wheels (URDFs under ``cmeel.prefix/share``, no Python loader) and with
    4.x (whose ``example_robot_data`` package names its model directory). The environment
    variable ``EXAMPLE_ROBOT_DATA_DIR`` overrides the search.
    """
    tried = []
    for root in _candidate_roots():
        tried.append(str(root))
        if (root / "panda_description").is_dir() or (root / "ur_description").is_dir():
            return root.resolve()
    raise RobotLoadError(
        "example-robot-data is not installed (pip install example-robot-data); looked in: "
        + ", ".join(dict.fromkeys(tried))
    )


def profiles_dir() -> Path:
    """Return the directory of the profiles and URDFs shipped in ``robots/``.

    It is the package data ``jointshield.robots``: ``jointshield/robots`` of an installed
    wheel, and in a source checkout (editable install) the link ``jointshield/robots`` to the
    top-level ``robots/``.
    """
    import importlib

    try:
        package = importlib.import_module(f"{__package__}.robots")
    except ImportError as exc:
        raise RobotLoadError(f"the robots/ package data of jointshield is missing: {exc}") from exc
    return Path(next(iter(package.__path__))).resolve()


def _check_urdf(path: Path) -> None:
    if not path.is_file():
        raise RobotLoadError(f"URDF file not found: {path}", str(path))
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise RobotLoadError(f"malformed URDF {path}: {exc}", str(path)) from exc
    if root.tag != "robot":
        raise RobotLoadError(f"malformed URDF {path}: root element is <{root.tag}>, expected <robot>", str(path))


def _per_dof(values: Mapping[str, float] | Sequence[float] | float | None, names: list[str], what: str) -> Array | None:
    """Per-DoF override ``(nv,)``: NaN where the URDF's value is kept. Values must be finite and >= 0."""
    if values is None:
        return None
    out = np.full(len(names), np.nan)
    if isinstance(values, Mapping):
        for k, val in values.items():
            if k not in names:
                raise UnknownJointError(k, names)
            out[names.index(k)] = real_number(val, f"{what}[{k!r}]")
        arr = out
    else:
        if isinstance(values, (str, bytes)):
            raise ConfigurationError(
                f"{what} must be a number, a sequence of {len(names)} numbers or a mapping; got {values!r}"
            )
        try:
            arr = np.asarray(values, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ConfigurationError(
                f"{what} must be a number, a sequence of {len(names)} numbers or a mapping; got {values!r}"
            ) from exc
        if arr.ndim == 0:
            arr = np.full(len(names), float(arr))
        if arr.shape != (len(names),):
            raise ConfigurationError(f"{what} must be a scalar, a mapping or shape ({len(names)},); got {arr.shape}")
    given = np.array([n in values for n in names]) if isinstance(values, Mapping) else np.ones(len(names), dtype=bool)
    bad = [names[i] for i in np.flatnonzero(given & ~(np.isfinite(arr) & (arr >= 0.0)))]
    if bad:
        vals = {names[i]: float(arr[i]) for i in range(len(names)) if names[i] in bad}
        raise ConfigurationError(f"{what} must be finite and >= 0; got {vals}")
    return arr


@dataclass(eq=False)
class Robot:
    """A fixed-base robot and its per-DoF limits, all of shape ``(nv,)``.

    Attributes
    ----------
    model:
        The Pinocchio model (locked joints removed). jointshield never modifies it.
    name:
        A label for tables and figures.
    dof_names:
        Joint name of each velocity DoF, ``(nv,)``.
    lower, upper:
        Position limits [rad or m]; ``-inf``/``+inf`` where a DoF is not limited.
    effort_limit:
        Effort limits [N·m or N].
    velocity_limit:
        Velocity limits [rad/s or m/s].
    torque_rate:
        Torque-rate limits of the robot's torque interface [N·m/s] (``inf`` where none is
        known), from ``torque_rate=`` or a profile (panda's is Franka's 1000 N·m/s). The shield
        uses it only when told: ``Shield(robot, torque_rate=robot.torque_rate)``.
    limited:
        Boolean mask: DoFs with finite limits ``lower < upper`` on a one-DoF joint whose
        ``nq == nv``. Continuous and unbounded joints are not shielded.
    urdf_path, urdf_text:
        The URDF the model was read from and its text (``None`` for a model built in code).
    package_dirs:
        Directories that ``package://`` mesh URIs resolve against.
    visual_model:
        A ``pin.GeometryModel`` of the visuals, for a model built in code; by default
        :meth:`visual_geometry` reads them from the URDF.
    """

    model: pin.Model
    name: str = "robot"
    urdf_path: Path | None = None
    package_dirs: tuple[str, ...] = ()
    locked_joints: dict[str, float] = field(default_factory=dict)
    effort_override: Array | None = None
    velocity_override: Array | None = None
    torque_rate_override: Array | None = None
    urdf_text: str | None = field(default=None, repr=False)
    visual_model: Any = field(default=None, repr=False)
    dof_names: list[str] = field(init=False)
    lower: Array = field(init=False)
    upper: Array = field(init=False)
    effort_limit: Array = field(init=False)
    velocity_limit: Array = field(init=False)
    torque_rate: Array = field(init=False)
    limited: NDArray[np.bool_] = field(init=False)
    q_index: NDArray[np.int64] = field(init=False)

    def __post_init__(self) -> None:
        if not isinstance(self.model, pin.Model):
            raise ConfigurationError(f"model must be a pinocchio.Model; got {type(self.model).__name__}")
        m = self.model
        nv = m.nv
        self.dof_names = [""] * nv
        self.lower = np.full(nv, -np.inf)
        self.upper = np.full(nv, np.inf)
        self.limited = np.zeros(nv, dtype=bool)
        self.q_index = np.full(nv, -1, dtype=np.int64)
        for j in range(1, m.njoints):
            jm = m.joints[j]
            for k in range(jm.nv):
                self.dof_names[jm.idx_v + k] = m.names[j] if jm.nv == 1 else f"{m.names[j]}[{k}]"
            if jm.nq == jm.nv:
                for k in range(jm.nv):
                    iq, iv = jm.idx_q + k, jm.idx_v + k
                    self.q_index[iv] = iq
                    lo, up = float(m.lowerPositionLimit[iq]), float(m.upperPositionLimit[iq])
                    if lo > up:
                        raise LimitsError(
                            f"joint {self.dof_names[iv]!r} has lower limit {lo:.6g} > upper limit {up:.6g}"
                        )
                    if lo == up and lo != 0.0:
                        # lower == upper == 0 is how URDF parsers report "no limits given"
                        raise LimitsError(
                            f"joint {self.dof_names[iv]!r} has zero-width limits [{lo:.6g}, {up:.6g}]; "
                            "lock it (locked_joints=) or give it a range"
                        )
                    if np.isfinite(lo) and np.isfinite(up) and lo < up and abs(up - lo) < 1e30:
                        self.lower[iv], self.upper[iv] = lo, up
                        self.limited[iv] = True
        eff = np.array(m.effortLimit, dtype=float)
        vel = np.array(m.velocityLimit, dtype=float)
        for override, arr in ((self.effort_override, eff), (self.velocity_override, vel)):
            if override is not None:
                mask = np.isfinite(override)
                arr[mask] = override[mask]
        self.effort_limit = eff
        self.velocity_limit = vel
        rate = np.full(nv, np.inf)
        if self.torque_rate_override is not None:
            given = np.isfinite(self.torque_rate_override)
            if np.any(self.torque_rate_override[given] <= 0.0):
                raise ConfigurationError(f"torque_rate must be > 0 [N·m/s]; got {self.torque_rate_override.tolist()}")
            rate[given] = self.torque_rate_override[given]
        self.torque_rate = rate
        for v in (self.lower, self.upper, self.effort_limit, self.velocity_limit, self.limited, self.torque_rate):
            v.setflags(write=False)

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_urdf(
        cls,
        path: str | os.PathLike[str],
        package_dirs: Sequence[str | os.PathLike[str]] = (),
        *,
        locked_joints: Mapping[str, float] | Sequence[str] = (),
        effort_limit: Mapping[str, float] | Sequence[float] | float | None = None,
        velocity_limit: Mapping[str, float] | Sequence[float] | float | None = None,
        torque_rate: Mapping[str, float] | Sequence[float] | float | None = None,
        name: str | None = None,
    ) -> Robot:
        """Load a fixed-base robot from a URDF.

        Parameters
        ----------
        path:
            The URDF file.
        package_dirs:
            Directories that ``package://`` mesh URIs resolve against (for visualisation).
        locked_joints:
            Joints to remove from the model: a mapping ``name -> value`` [rad or m], or a list
            of names, locked at the middle of their limits (or 0 when unlimited).
        effort_limit, velocity_limit:
            Overrides of the URDF's limits: a scalar, one value per DoF of the reduced model,
            or a mapping ``joint name -> value``.
        torque_rate:
            The torque interface's rate limits [N·m/s], in the same forms (a URDF has none).
        name:
            A label; default the URDF's ``<robot name>``.
        """
        p = Path(path)
        _check_urdf(p)
        text = p.read_text(encoding="utf-8", errors="replace")
        return cls.from_urdf_string(
            text,
            package_dirs,
            locked_joints=locked_joints,
            effort_limit=effort_limit,
            velocity_limit=velocity_limit,
            torque_rate=torque_rate,
            name=name or None,
            urdf_path=p,
        )

    @classmethod
    def from_urdf_string(
        cls,
        text: str,
        package_dirs: Sequence[str | os.PathLike[str]] = (),
        *,
        locked_joints: Mapping[str, float] | Sequence[str] = (),
        effort_limit: Mapping[str, float] | Sequence[float] | float | None = None,
        velocity_limit: Mapping[str, float] | Sequence[float] | float | None = None,
        torque_rate: Mapping[str, float] | Sequence[float] | float | None = None,
        name: str | None = None,
        urdf_path: str | os.PathLike[str] | None = None,
    ) -> Robot:
        """Load a fixed-base robot from the text of a URDF; the parameters are those of :meth:`from_urdf`.

        ``urdf_path`` is where the text came from (recorded, and the directory relative mesh
        paths resolve against); it need not exist.
        """
        if isinstance(package_dirs, (str, os.PathLike)):
            package_dirs = [package_dirs]
        where = str(urdf_path) if urdf_path is not None else "<URDF text>"
        try:
            full = pin.buildModelFromXML(text)
        except Exception as exc:  # noqa: BLE001 - Pinocchio raises bare exceptions
            raise RobotLoadError(f"Pinocchio could not parse URDF {where}: {exc}", where) from exc
        if full.nv == 0:
            raise RobotLoadError(f"URDF {where} has no movable joint", where)
        model, locks = cls._locked_model(full, locked_joints, where)
        names = cls._dof_names(model)
        stem = Path(urdf_path).stem if urdf_path is not None else "robot"
        return cls(
            model=model,
            name=name or full.name or stem,
            urdf_path=Path(urdf_path).resolve() if urdf_path is not None else None,
            package_dirs=tuple(str(d) for d in package_dirs),
            locked_joints=locks,
            effort_override=_per_dof(effort_limit, names, "effort_limit"),
            velocity_override=_per_dof(velocity_limit, names, "velocity_limit"),
            torque_rate_override=_per_dof(torque_rate, names, "torque_rate"),
            urdf_text=text,
        )

    @classmethod
    def from_model(
        cls,
        model: pin.Model,
        *,
        name: str | None = None,
        effort_limit: Mapping[str, float] | Sequence[float] | float | None = None,
        velocity_limit: Mapping[str, float] | Sequence[float] | float | None = None,
        torque_rate: Mapping[str, float] | Sequence[float] | float | None = None,
        visual_model: Any = None,
    ) -> Robot:
        """Wrap a Pinocchio model built in code (``pin.Model``) without a URDF.

        Parameters
        ----------
        model:
            The model; its ``lowerPositionLimit``/``upperPositionLimit`` [rad or m],
            ``effortLimit`` [N·m or N] and ``velocityLimit`` [rad/s or m/s] are read. It is
            copied, so later changes to it do not reach the robot.
        name:
            A label; default ``model.name`` (or ``"robot"``).
        effort_limit, velocity_limit:
            Overrides of the model's limits, as in :meth:`from_urdf`.
        torque_rate:
            The torque interface's rate limits [N·m/s], as in :meth:`from_urdf`.
        visual_model:
            A ``pin.GeometryModel`` of the visuals (for :func:`~jointshield.viz.export_html`
            and the live viewer); without one the robot cannot be drawn.
        """
        if not isinstance(model, pin.Model):
            raise ConfigurationError(f"model must be a pinocchio.Model; got {type(model).__name__}")
        if model.nv == 0:
            raise RobotLoadError(f"model {model.name!r} has no movable joint")
        if visual_model is not None and not isinstance(visual_model, pin.GeometryModel):
            raise ConfigurationError(
                f"visual_model must be a pinocchio.GeometryModel; got {type(visual_model).__name__}"
            )
        names = cls._dof_names(model)
        return cls(
            model=pin.Model(model),
            name=name or model.name or "robot",
            effort_override=_per_dof(effort_limit, names, "effort_limit"),
            velocity_override=_per_dof(velocity_limit, names, "velocity_limit"),
            torque_rate_override=_per_dof(torque_rate, names, "torque_rate"),
            visual_model=visual_model,
        )

    @classmethod
    def from_example(cls, name: str, /, **kwargs: Any) -> Robot:
        """Load a model of the installed ``example-robot-data`` by name.

        ``name`` is a key of :data:`EXAMPLE_ROBOTS` (``"panda"``, ``"ur5"``, …). The fingers
        and grippers listed there are locked; ``kwargs`` go to :meth:`from_urdf` and replace
        those defaults.
        """
        if name not in EXAMPLE_ROBOTS:
            raise UnknownRobotError(name, EXAMPLE_ROBOTS)
        spec = EXAMPLE_ROBOTS[name]
        root = example_robot_data_dir()
        urdf = root / spec.urdf
        kwargs.setdefault("locked_joints", spec.locked)
        kwargs.setdefault("name", name)
        return cls.from_urdf(urdf, [str(root.parent.parent), str(root.parent), str(root)], **kwargs)

    @classmethod
    def from_profile(cls, profile: str | os.PathLike[str]) -> Robot:
        """Load a robot from a TOML profile: a path, or the stem of a file in ``robots/``.

        Keys: ``name``; exactly one of ``urdf`` (relative to the profile) or ``example``;
        ``package_dirs`` (relative paths allowed); ``locked_joints`` (a table name → value, or
        a list of names); tables ``effort_limit``, ``velocity_limit`` and ``torque_rate``
        (joint → value), or one number for every joint.
        """
        p = Path(profile)
        if not p.suffix and not p.exists():
            p = profiles_dir() / f"{p}.toml"
        if not p.is_file():
            known = sorted(x.stem for x in profiles_dir().glob("*.toml"))
            raise RobotLoadError(f"profile not found: {profile}; profiles in robots/ are: {', '.join(known)}")
        try:
            data = tomllib.loads(p.read_text())
        except tomllib.TOMLDecodeError as exc:
            raise RobotLoadError(f"malformed profile {p}: {exc}", str(p)) from exc
        allowed = {
            "name",
            "urdf",
            "example",
            "package_dirs",
            "locked_joints",
            "effort_limit",
            "velocity_limit",
            "torque_rate",
            "description",
        }
        unknown = sorted(set(data) - allowed)
        if unknown:
            raise RobotLoadError(f"profile {p}: unknown keys {unknown}; valid keys are: {sorted(allowed)}", str(p))
        if ("urdf" in data) == ("example" in data):
            raise RobotLoadError(f"profile {p} must give exactly one of 'urdf' or 'example'", str(p))
        types: dict[str, tuple[type, ...]] = {
            "name": (str,),
            "urdf": (str,),
            "example": (str,),
            "description": (str,),
            "package_dirs": (list,),
            "locked_joints": (list, dict),
            "effort_limit": (dict, int, float, list),
            "velocity_limit": (dict, int, float, list),
            "torque_rate": (dict, int, float, list),
        }
        for key, ok in types.items():
            if key in data and (not isinstance(data[key], ok) or isinstance(data[key], bool)):
                words = {
                    "str": "a string",
                    "list": "an array",
                    "dict": "a table",
                    "int": "a number",
                    "float": "a number",
                }
                kinds = " or ".join(dict.fromkeys(words[t.__name__] for t in ok))
                raise RobotLoadError(f"profile {p}: {key!r} must be {kinds}; got {data[key]!r}", str(p))
        if not all(isinstance(d, str) for d in data.get("package_dirs", [])):
            raise RobotLoadError(f"profile {p}: 'package_dirs' must be an array of strings", str(p))
        kwargs: dict[str, Any] = {"name": data.get("name", p.stem)}
        for key in ("locked_joints", "effort_limit", "velocity_limit", "torque_rate"):
            if key in data:
                kwargs[key] = data[key]
        if "example" in data:
            return cls.from_example(str(data["example"]), **kwargs)
        dirs = [str((p.parent / d).resolve()) for d in data.get("package_dirs", [])]
        return cls.from_urdf(p.parent / str(data["urdf"]), dirs or [str(p.parent)], **kwargs)

    @classmethod
    def load(cls, spec: str | os.PathLike[str], package_dirs: Sequence[str | os.PathLike[str]] = ()) -> Robot:
        """Load from a URDF path, a profile path or name, or an example robot name.

        ``package_dirs`` are added to the directories ``package://`` mesh URIs resolve against.
        """
        kind = cls.check_spec(spec)
        s = str(spec)
        extra = [str(d) for d in ([package_dirs] if isinstance(package_dirs, (str, os.PathLike)) else package_dirs)]
        if kind == "urdf":
            return cls.from_urdf(s, extra)
        robot = cls.from_profile(s) if kind == "profile" else cls.from_example(s)
        if extra:
            robot.package_dirs = (*extra, *robot.package_dirs)
        return robot

    @staticmethod
    def check_spec(spec: str | os.PathLike[str]) -> str:
        """Say how :meth:`load` reads ``spec`` without loading it: ``"urdf"``, ``"profile"`` or ``"example"``.

        Raises
        ------
        RobotLoadError
            ``spec`` names a URDF or profile file that does not exist.
        UnknownRobotError
            ``spec`` is no file, profile or example robot; the message lists the known names.
        """
        s = str(spec)
        if s.endswith(".urdf"):
            if not Path(s).is_file():
                raise RobotLoadError(f"URDF file not found: {s}", s)
            return "urdf"
        if s.endswith(".toml"):
            if not Path(s).is_file():
                raise RobotLoadError(f"profile not found: {s}", s)
            return "profile"
        if (profiles_dir() / f"{s}.toml").is_file():
            return "profile"
        if s in EXAMPLE_ROBOTS:
            return "example"
        profiles = [x.stem for x in profiles_dir().glob("*.toml")]
        raise UnknownRobotError(s, dict.fromkeys([*EXAMPLE_ROBOTS, *profiles]))

    def visual_geometry(self) -> Any:
        """The visual ``pin.GeometryModel`` of :attr:`model`: :attr:`visual_model` if given, else
        read from the URDF (its file, or its recorded text when the file is gone or changed).

        Raises
        ------
        ConfigurationError
            The robot has neither a URDF nor a visual model, or a mesh cannot be found (the
            message names the ``package_dirs`` searched).
        """
        if self.visual_model is not None:
            return self.visual_model
        if self.urdf_text is None and self.urdf_path is None:
            raise ConfigurationError(
                f"robot {self.name!r} has no URDF and no visual_model; give Robot.from_model a visual_model to draw it"
            )
        dirs = list(self.package_dirs)
        path = Path(self.urdf_path) if self.urdf_path is not None else None
        if path is not None:
            dirs.append(str(path.parent))
        use_file = (
            path is not None
            and path.is_file()
            and (self.urdf_text is None or path.read_text(errors="replace") == self.urdf_text)
        )
        where = str(self.urdf_path) if self.urdf_path is not None else "the URDF text"
        try:
            if use_file:
                return pin.buildGeomFromUrdf(
                    self.model, str(self.urdf_path), pin.GeometryType.VISUAL, package_dirs=dirs
                )
            return pin.buildGeomFromUrdfString(self.model, self.urdf_text, pin.GeometryType.VISUAL, package_dirs=dirs)
        except Exception as exc:  # noqa: BLE001 - Pinocchio raises bare exceptions
            raise ConfigurationError(
                f"could not build the visual geometry of {where}: {exc} (package_dirs searched: {dirs}; "
                "for package:// meshes give the directory that holds the package, e.g. --package-dirs)"
            ) from exc

    # ------------------------------------------------------------------ helpers
    @staticmethod
    def _dof_names(model: pin.Model) -> list[str]:
        names = [""] * model.nv
        for j in range(1, model.njoints):
            jm = model.joints[j]
            for k in range(jm.nv):
                names[jm.idx_v + k] = model.names[j] if jm.nv == 1 else f"{model.names[j]}[{k}]"
        return names

    @classmethod
    def _locked_model(
        cls, full: pin.Model, locked_joints: Mapping[str, float] | Sequence[str], where: str
    ) -> tuple[pin.Model, dict[str, float]]:
        """The model with ``locked_joints`` removed, and the values they are locked at."""
        locks = cls._lock_values(full, locked_joints)
        if not locks:
            return full, locks
        q_ref = pin.neutral(full)
        ids = []
        joint_names = list(full.names)
        for jname, val in locks.items():
            jid = joint_names.index(jname)
            q_ref[full.joints[jid].idx_q] = val
            ids.append(jid)
        if full.nv == sum(full.joints[i].nv for i in ids):
            raise RobotLoadError(f"URDF {where}: locking {sorted(locks)} leaves no movable joint", where)
        try:
            return pin.buildReducedModel(full, ids, q_ref), locks
        except Exception as exc:  # noqa: BLE001 - Pinocchio raises bare exceptions
            raise RobotLoadError(f"Pinocchio could not lock {sorted(locks)} in URDF {where}: {exc}", where) from exc

    @staticmethod
    def _lock_values(model: pin.Model, locked: Mapping[str, float] | Sequence[str]) -> dict[str, float]:
        joint_names = list(model.names)[1:]
        if isinstance(locked, (str, bytes)) or not isinstance(locked, Iterable):
            raise ConfigurationError(
                f"locked_joints must be a list of joint names or a mapping name -> value; got {locked!r}"
            )
        items = locked.items() if isinstance(locked, Mapping) else ((n, None) for n in locked)
        out: dict[str, float] = {}
        for jname, val in items:
            if jname not in joint_names:
                raise UnknownJointError(str(jname), joint_names)
            jm = model.joints[joint_names.index(jname) + 1]
            if jm.nq != 1:
                raise ConfigurationError(f"joint {jname!r} has nq={jm.nq}; only one-DoF joints can be locked")
            lo, up = float(model.lowerPositionLimit[jm.idx_q]), float(model.upperPositionLimit[jm.idx_q])
            bounded = np.isfinite(lo) and np.isfinite(up) and lo < up and abs(up - lo) < 1e30
            if val is None:
                val = 0.5 * (lo + up) if bounded else 0.0
            x = real_number(val, f"locked value of joint {jname!r}")
            if not np.isfinite(x):
                raise ConfigurationError(f"locked value of joint {jname!r} must be finite; got {x!r}")
            if bounded and not lo <= x <= up:
                raise LimitsError(f"locked value {x:.6g} of joint {jname!r} is outside its limits [{lo:.6g}, {up:.6g}]")
            out[jname] = x
        return out

    @property
    def nq(self) -> int:
        """Configuration size."""
        return int(self.model.nq)

    @property
    def nv(self) -> int:
        """Velocity size."""
        return int(self.model.nv)

    def dof_index(self, joint: str) -> int:
        """Index in ``(nv,)`` vectors of a one-DoF joint's velocity."""
        if joint not in self.dof_names:
            raise UnknownJointError(joint, self.dof_names)
        return self.dof_names.index(joint)

    def speed_limit(self, fallback: float = np.inf) -> Array:
        """The velocity limits ``(nv,)`` [rad/s or m/s], ``fallback`` where the robot has none (a
        zero, missing or non-finite value in the URDF).
        """
        v = self.velocity_limit
        return np.where((v > 0.0) & np.isfinite(v), v, fallback)

    def past_limit_target(self, overshoot: float, side: str = "upper") -> Array:
        """A configuration ``(nq,)`` with every limited DoF ``overshoot`` [rad or m] past its
        ``side`` (``"upper"`` or ``"lower"``) limit, the rest neutral: the target of a PD that
        pushes every joint past a limit.
        """
        x = real_number(overshoot, "overshoot")
        if side not in ("upper", "lower"):
            raise ConfigurationError(f"side must be 'upper' or 'lower'; got {side!r}")
        q = self.neutral()
        lim = self.limited
        q[self.q_index[lim]] = self.upper[lim] + x if side == "upper" else self.lower[lim] - x
        return q

    def limit_distance(self, q: ArrayLike) -> Array:
        """Distance to the nearer limit of each DoF, ``(..., nv)`` for ``q`` of shape
        ``(..., nq)`` [rad or m]: negative past a limit, ``inf`` on DoFs without limits.
        """
        qa = np.asarray(q, dtype=float)
        out = np.full((*qa.shape[:-1], self.nv), np.inf)
        lim = self.limited
        qd = qa[..., self.q_index[lim]]
        out[..., lim] = np.minimum(qd - self.lower[lim], self.upper[lim] - qd)
        return out

    def neutral(self) -> Array:
        """A reference configuration ``(nq,)``: the middle of the limits on limited DoFs,
        Pinocchio's neutral configuration elsewhere.
        """
        q = pin.neutral(self.model).copy()
        lim = self.limited
        q[self.q_index[lim]] = 0.5 * (self.lower[lim] + self.upper[lim])
        return q

    def dof_positions(self, q: Array) -> Array:
        """The positions of the one-DoF joints, ``(nv,)`` (NaN on multi-DoF joints)."""
        out = np.full(self.nv, np.nan)
        ok = self.q_index >= 0
        out[ok] = np.asarray(q)[..., self.q_index[ok]] if np.ndim(q) == 1 else np.nan
        return out

    def random_configuration(self, rng: np.random.Generator, margin: float = 0.0) -> Array:
        """A configuration ``(nq,)`` drawn uniformly inside the limits, ``margin`` (a share of
        each range) away from them; unlimited revolute DoFs in ``[-π, π]``.
        """
        m = real_number(margin, "margin")
        if not 0.0 <= m < 0.5:
            raise ConfigurationError(f"margin must be in [0, 0.5) (a share of each range); got {margin!r}")
        q = self.neutral()
        for j in range(1, self.model.njoints):
            jm = self.model.joints[j]
            if jm.nq == jm.nv:
                for k in range(jm.nv):
                    iv, iq = jm.idx_v + k, jm.idx_q + k
                    if self.limited[iv]:
                        lo, up = self.lower[iv], self.upper[iv]
                        w = (up - lo) * margin
                        q[iq] = rng.uniform(lo + w, up - w)
                    else:
                        q[iq] = rng.uniform(-np.pi, np.pi)
            elif jm.nq == 2 and jm.nv == 1:
                th = rng.uniform(-np.pi, np.pi)
                q[jm.idx_q : jm.idx_q + 2] = (np.cos(th), np.sin(th))
        return q

    def __repr__(self) -> str:
        return f"Robot({self.name!r}, nq={self.nq}, nv={self.nv}, limited={int(self.limited.sum())})"
