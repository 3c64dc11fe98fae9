"""Scenarios: a TOML file holding a contact plan, the CoM boundary conditions and a terrain.

The schema is documented in the README ("Scenario files"). :func:`load_scenario` accepts a
built-in name (see :func:`builtin_scenarios`) or a path, and raises
:class:`~mcwalk.errors.ScenarioError` naming the offending field on any malformed input.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from mcwalk.controller.contact_plan import (
    CONTACT_KINDS,
    TIME_EPS,
    Contact,
    ContactPlan,
    FloatArray,
    Phase,
)
from mcwalk.errors import ScenarioError, UnknownNameError

SCENARIO_PACKAGE = "mcwalk.controller"
SCENARIO_DIR = "scenarios"


@dataclass(frozen=True)
class TerrainBox:
    """A static box of the world (a step, a wall, a rail).

    Attributes:
        name: Name of the box (becomes the MuJoCo geom name).
        center: Centre of the box in the world, in [m], shape (3,).
        size: Full extents along x, y, z, in [m], shape (3,).
        yaw: Rotation about the world z axis, in [rad].
    """

    name: str
    center: FloatArray
    size: FloatArray
    yaw: float = 0.0

    @property
    def top(self) -> float:
        """Height of the top face, in [m] (for a box with no yaw)."""
        return float(self.center[2] + self.size[2] / 2.0)


@dataclass(frozen=True)
class Scenario:
    """Everything a planner and a closed-loop run need to know about one motion.

    Attributes:
        name: Scenario name.
        description: One paragraph on what it is and where its numbers come from.
        source: Where it was loaded from (a path or ``builtin:NAME``).
        mass: Robot mass in [kg], or ``None`` to take it from the robot model.
        robot_variant: Name of the actuator variant of the model (``default``...).
        hand_pad: Thickness of the compliant pad on each hand, in [m] (``[robot]
            hand_pad``; 0: the bare rigid hand sphere). See
            :data:`mcwalk.models.constants.HAND_PAD_IMPEDANCE`.
        gravity: Gravity vector, in [m/s^2], shape (3,).
        dt: Planner time step, in [s].
        duration: Duration, in [s], a multiple of ``dt``.
        com_initial_position: ``x(0)``, in [m].
        com_initial_velocity: ``xd(0)``, in [m/s].
        com_final_position: ``x(T)``, in [m].
        com_reference_height: Reference height of the CoM above the support surface, [m].
        a_max: Bound on ``||xdd||_inf``, in [m/s^2].
        terminal_velocity_zero: Addition to (8): also impose ``xd(T) = 0``.
        max_height_above_support: Addition to (8): while any foot is active, the CoM stays
            at most this high above the highest active sole point, in [m]
            (``None``: no bound).
        min_height_above_support: Lower counterpart of the bound above, in [m].
        max_height_above_lowest_support: Addition to (8): while any foot is active, the
            CoM stays at most this high above the *lowest* active sole point, in [m]
            (``None``: no bound). On flat ground it is the bound above; across a step it
            is the reach of the trailing leg, which the bound above does not limit.
        contact_plan: The contacts and their phases.
        terrain: Static boxes of the world besides the floor.
        planner_options: Per planner (``aqp``, ``fpp_sca``), option overrides.
        closed_loop: Raw table of closed-loop settings (used by ``mcwalk run``).
    """

    name: str
    description: str
    source: str
    mass: float | None
    robot_variant: str
    gravity: FloatArray
    dt: float
    duration: float
    com_initial_position: FloatArray
    com_initial_velocity: FloatArray
    com_final_position: FloatArray
    com_reference_height: float
    a_max: float
    terminal_velocity_zero: bool
    max_height_above_support: float | None
    min_height_above_support: float | None
    contact_plan: ContactPlan
    terrain: tuple[TerrainBox, ...] = ()
    planner_options: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    closed_loop: Mapping[str, Any] = field(default_factory=dict)
    max_height_above_lowest_support: float | None = None
    hand_pad: float = 0.0

    @property
    def num_steps(self) -> int:
        """``K = duration / dt``."""
        return int(round(self.duration / self.dt))

    def times(self) -> FloatArray:
        """The instants ``t_i = i dt``, ``i = 0..K``, in [s]."""
        return np.arange(self.num_steps + 1, dtype=np.float64) * self.dt

    def com_reference(self, times: FloatArray,
                      support_height: FloatArray | None = None) -> FloatArray:
        """The reference CoM trajectory ``x_r(t)`` of (13), in [m], shape (T, 3).

        Horizontally the straight line from ``x(0)`` to ``x(T)``; vertically
        ``com_reference_height`` above the support surface (the mean height of the
        active feet), as in Section 4.3.

        Args:
            times: Instants, in [s], shape (T,).
            support_height: The support surface at ``times`` if already sampled
                (``ContactSamples.support_height``), in [m]; else it is sampled here.
        """
        times = np.asarray(times, dtype=float)
        s = np.clip(times / self.duration, 0.0, 1.0)[:, None]
        ref = (1.0 - s) * self.com_initial_position + s * self.com_final_position
        support = (self.contact_plan.sample(times).support_height if support_height is None
                   else np.asarray(support_height, dtype=float))
        ref[:, 2] = support + self.com_reference_height
        return np.asarray(ref, dtype=np.float64)

    def with_mass(self, mass: float) -> Scenario:
        """A copy with the robot mass set, in [kg]."""
        from dataclasses import replace

        return replace(self, mass=float(mass))


# --------------------------------------------------------------------------- parsing


class _Reader:
    """Typed access to a TOML table that reports the dotted path of a bad field."""

    def __init__(self, table: Mapping[str, Any], path: str, source: str) -> None:
        self.table = table
        self.path = path
        self.source = source

    def _name(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def fail(self, key: str, message: str) -> ScenarioError:
        return ScenarioError(self._name(key), message, self.source)

    def has(self, key: str) -> bool:
        return key in self.table

    def raw(self, key: str, default: Any = ...) -> Any:
        if key not in self.table:
            if default is ...:
                raise self.fail(key, "missing required field")
            return default
        return self.table[key]

    def optional_number(self, key: str, positive: bool = False,
                        non_negative: bool = False) -> float | None:
        if self.raw(key, None) is None:
            return None
        return self.number(key, positive=positive, non_negative=non_negative)

    def number(self, key: str, default: Any = ..., positive: bool = False,
               non_negative: bool = False) -> float:
        value = self.raw(key, default)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(key, f"expected a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise self.fail(key, f"must be finite, got {value}")
        if positive and value <= 0.0:
            raise self.fail(key, f"must be > 0, got {value}")
        if non_negative and value < 0.0:
            raise self.fail(key, f"must be >= 0, got {value}")
        return value

    def vector(self, key: str, size: int = 3, default: Any = ...) -> FloatArray:
        value = self.raw(key, default)
        if not isinstance(value, list | tuple) or len(value) != size:
            raise self.fail(key, f"expected a list of {size} numbers, got {value!r}")
        out = []
        for v in value:
            if isinstance(v, bool) or not isinstance(v, int | float):
                raise self.fail(key, f"expected numbers, got {v!r}")
            if not math.isfinite(float(v)):
                raise self.fail(key, f"must be finite, got {v}")
            out.append(float(v))
        return np.array(out)

    def string(self, key: str, default: Any = ...) -> str:
        value = self.raw(key, default)
        if not isinstance(value, str):
            raise self.fail(key, f"expected a string, got {value!r}")
        return value

    def boolean(self, key: str, default: Any = ...) -> bool:
        value = self.raw(key, default)
        if not isinstance(value, bool):
            raise self.fail(key, f"expected true or false, got {value!r}")
        return value

    def sub(self, key: str, default: Any = ...) -> _Reader:
        value = self.raw(key, default)
        if not isinstance(value, Mapping):
            raise self.fail(key, "expected a table")
        return _Reader(value, self._name(key), self.source)

    def tables(self, key: str, default: Any = ...) -> list[_Reader]:
        value = self.raw(key, default)
        if not isinstance(value, list) or not all(isinstance(v, Mapping) for v in value):
            raise self.fail(key, "expected an array of tables")
        return [_Reader(v, f"{self._name(key)}[{i}]", self.source) for i, v in enumerate(value)]


def _parse_contact(r: _Reader, duration: float) -> Contact:
    name = r.string("name")
    kind = r.string("kind")
    if kind not in CONTACT_KINDS:
        raise r.fail("kind", f"unknown contact kind '{kind}'; expected one of "
                             f"{', '.join(CONTACT_KINDS)}")
    if kind == "rectangle":
        size_arr = r.vector("size", 2)
        if (size_arr <= 0).any():
            raise r.fail("size", "length and width must be > 0")
        size = (float(size_arr[0]), float(size_arr[1]))
    else:
        size = (0.0, 0.0)
    mu = r.number("mu", positive=True)
    max_force = r.optional_number("max_force", positive=True)
    phases: list[Phase] = []
    phase_readers = r.tables("phases")
    if not phase_readers:
        raise r.fail("phases", "a contact needs at least one phase")
    for p in phase_readers:
        start = p.number("start", non_negative=True)
        end = p.number("end")
        if end <= start:
            raise p.fail("end", f"must be after start ({start}), got {end}")
        if end > duration + TIME_EPS:
            raise p.fail("end", f"is past the scenario's duration ({duration} s)")
        normal = p.vector("normal", default=[0.0, 0.0, 1.0])
        if np.linalg.norm(normal) < 1e-9:
            raise p.fail("normal", "must be a non-zero vector")
        if phases and start < phases[-1].end - TIME_EPS:
            raise p.fail("start", f"phases of one contact must be in time order and not "
                                  f"overlap: starts at {start} before the previous phase "
                                  f"ends ({phases[-1].end})")
        phases.append(Phase(start=start, end=end, position=p.vector("position"),
                            normal=normal / np.linalg.norm(normal),
                            yaw=p.number("yaw", default=0.0)))
    return Contact(name=name, kind=kind,  # type: ignore[arg-type]
                   size=size, mu=mu, phases=tuple(phases), max_force=max_force)


def parse_scenario(data: Mapping[str, Any], source: str = "") -> Scenario:
    """Build a :class:`Scenario` from a parsed TOML document.

    Raises:
        ScenarioError: On any missing, mistyped, non-finite or inconsistent field.
    """
    r = _Reader(data, "", source)
    name = r.string("name")
    timing = r.sub("timing")
    dt = timing.number("dt", positive=True)
    duration = timing.number("duration", positive=True)
    steps = duration / dt
    if abs(steps - round(steps)) > 1e-6:
        raise timing.fail("duration", f"must be a multiple of dt ({dt} s), got {duration}")
    robot = r.sub("robot", default={})
    mass_value = robot.raw("mass", default="model")
    mass = None if mass_value == "model" else robot.number("mass", positive=True)
    com = r.sub("com")
    a_max = com.number("a_max", positive=True)
    max_h = com.optional_number("max_height_above_support", positive=True)
    min_h = com.optional_number("min_height_above_support", non_negative=True)
    if max_h is not None and min_h is not None and min_h >= max_h:
        raise com.fail("min_height_above_support", "must be below max_height_above_support")
    max_low = com.optional_number("max_height_above_lowest_support", positive=True)
    contacts = tuple(_parse_contact(c, duration) for c in r.tables("contacts"))
    if not contacts:
        raise r.fail("contacts", "a scenario needs at least one contact")
    names = [c.name for c in contacts]
    for i, n in enumerate(names):
        if n in names[:i]:
            raise ScenarioError(f"contacts[{i}].name", f"duplicate contact name '{n}'", source)
    terrain = tuple(
        TerrainBox(name=t.string("name"), center=t.vector("center"),
                   size=t.vector("size"), yaw=t.number("yaw", default=0.0))
        for t in r.tables("terrain", default=[])
    )
    for i, box in enumerate(terrain):
        if (box.size <= 0).any():
            raise ScenarioError(f"terrain[{i}].size", "extents must be > 0", source)
    options = r.raw("planner", default={})
    if not isinstance(options, Mapping):
        raise r.fail("planner", "expected a table")
    closed_loop = r.raw("closed_loop", default={})
    if not isinstance(closed_loop, Mapping):
        raise r.fail("closed_loop", "expected a table")
    return Scenario(
        name=name,
        description=r.string("description", default=""),
        source=source,
        mass=mass,
        robot_variant=robot.string("variant", default="default"),
        hand_pad=robot.number("hand_pad", default=0.0, non_negative=True),
        gravity=r.vector("gravity", default=[0.0, 0.0, -9.81]),
        dt=dt,
        duration=duration,
        com_initial_position=com.vector("initial_position"),
        com_initial_velocity=com.vector("initial_velocity", default=[0.0, 0.0, 0.0]),
        com_final_position=com.vector("final_position"),
        com_reference_height=com.number("reference_height", positive=True),
        a_max=a_max,
        terminal_velocity_zero=com.boolean("terminal_velocity_zero", default=False),
        max_height_above_support=max_h,
        min_height_above_support=min_h,
        contact_plan=ContactPlan(contacts=contacts, duration=duration),
        terrain=terrain,
        planner_options={str(k): dict(v) for k, v in options.items()},
        closed_loop=dict(closed_loop),
        max_height_above_lowest_support=max_low,
    )


def builtin_scenarios() -> dict[str, Path]:
    """Built-in scenario names mapped to their ``.toml`` files (sorted by name)."""
    folder = resources.files(SCENARIO_PACKAGE).joinpath(SCENARIO_DIR)
    out: dict[str, Path] = {}
    for entry in folder.iterdir():
        if entry.name.endswith(".toml"):
            out[entry.name[: -len(".toml")]] = Path(str(entry))
    return dict(sorted(out.items()))


def closed_loop_scenarios() -> dict[str, Path]:
    """Built-in names that have a closed-loop variant, mapped to its ``.toml`` file.

    ``mcwalk run NAME`` uses the variant (values the simulated Romeo can follow, each change
    stated in the file); ``mcwalk plan NAME`` keeps the paper's values.
    """
    folder = resources.files(SCENARIO_PACKAGE).joinpath(SCENARIO_DIR).joinpath("closed_loop")
    out = {e.name[: -len(".toml")]: Path(str(e)) for e in folder.iterdir()
           if e.name.endswith(".toml")}
    return dict(sorted(out.items()))


def load_run_scenario(name_or_path: str | Path) -> Scenario:
    """The scenario ``mcwalk run`` uses: a built-in's closed-loop variant, else as given."""
    variants = closed_loop_scenarios()
    text = str(name_or_path)
    if text in variants:
        return load_scenario(variants[text], source=f"builtin:closed_loop/{text}")
    return load_scenario(name_or_path)


def load_scenario(name_or_path: str | Path, source: str | None = None) -> Scenario:
    """Load a built-in scenario by name, or a scenario ``.toml`` file by path.

    Raises:
        UnknownNameError: ``name_or_path`` is neither a built-in name nor a file.
        ScenarioError: The file is not valid TOML or breaks the schema.
    """
    text = str(name_or_path)
    builtins = builtin_scenarios()
    if text in builtins:
        path, source = builtins[text], f"builtin:{text}"
    else:
        path, source = Path(text), source or text
        if not path.is_file():
            raise UnknownNameError("scenario", text, list(builtins))
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError("<file>", f"not valid TOML: {exc}", source) from None
    except UnicodeDecodeError:
        raise ScenarioError("<file>", "not a UTF-8 text file", source) from None
    return parse_scenario(data, source)
