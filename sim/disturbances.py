"""Pushes, model mismatch, measurement noise and delay: what a robustness campaign does to a run.

:class:`Disturbances` implements the :class:`mcwalk.sim.loop.Disturbance` protocol:

- **pushes** (:class:`Push`): an impulse ``J`` [N s] spread over ``duration`` [s] as a
  constant force ``F = J / duration`` [N] on a body's centre of mass
  (``data.xfrc_applied``), in the world frame. Each physics step gets the force times the
  fraction of the step that overlaps the push, so that the impulse is exact whatever the
  push's start;
- **mass mismatch** (``mass_scale``): the MPC plans with ``mass_scale`` times the robot's
  mass (``loop.mass``); the simulated robot keeps its own;
- **CoM offset** (``com_offset_m``): the controller measures the CoM displaced by this
  vector (world frame) from the true one, i.e. its model of the mass distribution is off;
- **friction**: the simulated Coulomb coefficient of every contact between the robot's
  soles and hands and the environment (floor, walls, steps). MuJoCo takes the larger of
  the two geoms' coefficients, so both sides are set. The planners keep the scenario's
  ``mu``: they do not know the floor is slippery;
- **CoM noise** (``com_noise``): zero-mean Gaussian noise of standard deviation
  ``(position [m], velocity [m/s])`` on each axis of every CoM measurement, drawn from
  ``loop.rng`` (seeded by the run's seed);
- **delay** (``delay_ticks``): the controller gets the measurement of ``delay_ticks``
  *IK ticks* earlier (one IK tick is ``LoopOptions.ik_period``, 4 ms by default; the MPC,
  at 100 ms, reads the same delayed measurement). Offset and noise are applied at
  measurement time, before the delay.

Each of these is a ``mcwalk run`` option (``shared/CONTRACT.md``); the ``parse_*``
functions read their command-line spelling and raise :class:`~mcwalk.errors.InputError`
naming the argument.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from mcwalk.errors import InputError
from mcwalk.models.constants import FOOT_GEOMS, HAND_GEOMS, PELVIS_BODY

if TYPE_CHECKING:
    from mcwalk.sim.loop import ClosedLoop

#: Named push directions, unit vectors in the world frame (x forward, y left).
DIRECTIONS: dict[str, tuple[float, float, float]] = {
    "lateral": (0.0, 1.0, 0.0),
    "-lateral": (0.0, -1.0, 0.0),
    "forward": (1.0, 0.0, 0.0),
    "backward": (-1.0, 0.0, 0.0),
}
PUSH_SYNTAX = "t=SECONDS,impulse=NS,dir=DIR[,body=NAME][,duration=SECONDS]"
DEFAULT_PUSH_DURATION = 0.1  # [s]


def parse_float(text: str, argument: str, minimum: float | None = None,
                strict: bool = False) -> float:
    """A finite number, optionally bounded below.

    Args:
        text: The text to read.
        argument: What to name in the error (``--friction``, ``--push impulse``).
        minimum: Lower bound (``None``: none).
        strict: Whether the bound excludes ``minimum`` itself.

    Raises:
        InputError: Not a finite number, or below the bound.
    """
    try:
        value = float(text)
    except ValueError:
        raise InputError(f"{argument}: '{text}' is not a number") from None
    if not math.isfinite(value):
        raise InputError(f"{argument}: '{text}' is not finite")
    if minimum is not None and (value <= minimum if strict else value < minimum):
        raise InputError(f"{argument}: {value:g} must be {'>' if strict else '>='} {minimum:g}")
    return value


def parse_vector(text: str, argument: str, length: int = 3) -> tuple[float, ...]:
    """A vector written ``x;y;z`` (``length`` numbers separated by semicolons).

    Raises:
        InputError: Not ``length`` finite numbers.
    """
    parts = [p.strip() for p in text.split(";")]
    if len(parts) != length:
        raise InputError(f"{argument}: '{text}' must be {length} numbers separated by ';' "
                         f"(e.g. '{';'.join(['0'] * length)}')")
    return tuple(parse_float(p, argument) for p in parts)


def parse_direction(text: str, argument: str = "--push dir") -> tuple[float, float, float]:
    """A unit direction: a name of :data:`DIRECTIONS` or a vector ``x;y;z`` (normalized).

    Raises:
        InputError: Neither a known name nor a non-zero vector.
    """
    if text in DIRECTIONS:
        return DIRECTIONS[text]
    if ";" not in text:
        raise InputError(f"{argument}: unknown direction '{text}'. Available directions: "
                         f"{', '.join(DIRECTIONS)}, or a vector 'x;y;z'")
    v = np.array(parse_vector(text, argument))
    norm = float(np.linalg.norm(v))
    if norm < 1e-12:
        raise InputError(f"{argument}: the vector '{text}' is zero")
    x, y, z = (float(c) for c in v / norm)
    return (x, y, z)


@dataclass(frozen=True)
class Push:
    """An impulse on a body.

    Attributes:
        time_s: Start of the push, in [s] of simulated time.
        impulse_ns: Impulse, in [N s] (>= 0).
        direction: Unit direction in the world frame.
        direction_name: How the direction was written (``lateral`` or ``x;y;z``).
        body: Name of the MuJoCo body pushed.
        duration_s: Duration of the push, in [s] (> 0).
    """

    time_s: float
    impulse_ns: float
    direction: tuple[float, float, float]
    direction_name: str
    body: str = PELVIS_BODY
    duration_s: float = DEFAULT_PUSH_DURATION

    def __post_init__(self) -> None:
        if self.time_s < 0.0 or self.impulse_ns < 0.0 or self.duration_s <= 0.0:
            raise InputError(f"--push: need t >= 0, impulse >= 0 and duration > 0 "
                             f"(got {self.to_text()})")

    @property
    def force_n(self) -> float:
        """Magnitude of the constant force, in [N]."""
        return self.impulse_ns / self.duration_s

    def impulse_in_step(self, t: float, dt: float) -> float:
        """Impulse delivered during the physics step ``[t, t + dt]``, in [N s]."""
        overlap = min(t + dt, self.time_s + self.duration_s) - max(t, self.time_s)
        return self.force_n * max(overlap, 0.0)

    def to_text(self) -> str:
        """The ``--push`` spelling of this push."""
        return (f"t={self.time_s:g},impulse={self.impulse_ns:g},dir={self.direction_name},"
                f"body={self.body},duration={self.duration_s:g}")


def parse_push(text: str) -> Push:
    """Read ``t=SECONDS,impulse=NS,dir=DIR[,body=NAME][,duration=SECONDS]``.

    ``DIR`` is a name of :data:`DIRECTIONS` or a vector ``x;y;z`` in the world frame.
    The body name is checked against the model when the run starts.

    Raises:
        InputError: A missing, unknown, repeated or malformed field.
    """
    fields: dict[str, str] = {}
    for item in text.split(","):
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise InputError(f"--push '{text}': '{item}' is not KEY=VALUE "
                             f"(format: {PUSH_SYNTAX})")
        if key not in ("t", "impulse", "dir", "body", "duration"):
            raise InputError(f"--push '{text}': unknown field '{key}'. Available fields: "
                             f"t, impulse, dir, body, duration")
        if key in fields:
            raise InputError(f"--push '{text}': field '{key}' given twice")
        fields[key] = value.strip()
    for key in ("t", "impulse", "dir"):
        if key not in fields:
            raise InputError(f"--push '{text}': missing '{key}=' (format: {PUSH_SYNTAX})")
    return Push(
        time_s=parse_float(fields["t"], "--push t", minimum=0.0),
        impulse_ns=parse_float(fields["impulse"], "--push impulse", minimum=0.0),
        direction=parse_direction(fields["dir"]),
        direction_name=fields["dir"],
        body=fields.get("body") or PELVIS_BODY,
        duration_s=parse_float(fields.get("duration", str(DEFAULT_PUSH_DURATION)),
                               "--push duration", minimum=0.0, strict=True),
    )


def parse_com_noise(text: str) -> tuple[float, float]:
    """Read ``--com-noise "POS_STD;VEL_STD"`` ([m], [m/s], each >= 0)."""
    pos, vel = parse_vector(text, "--com-noise", length=2)
    if pos < 0.0 or vel < 0.0:
        raise InputError(f"--com-noise: standard deviations must be >= 0, got '{text}'")
    return pos, vel


@dataclass
class _RunState:
    """What a :class:`Disturbances` keeps during one run (reset by ``configure``)."""

    body_ids: dict[str, int] = field(default_factory=dict)
    measurements: deque[tuple[float, np.ndarray, np.ndarray]] = field(default_factory=deque)


@dataclass(frozen=True)
class Disturbances:
    """The disturbances and mismatch of one run (see the module docstring).

    The fields are plain data (the loop records them in ``loop_options``); the state of a
    run (body ids, the delay buffer) lives in a private record reset by :meth:`configure`,
    so one instance serves several runs one after the other, not concurrently.

    Attributes:
        pushes: The pushes, in any order.
        mass_scale: Controller's mass / true mass (> 0).
        com_offset_m: Measured CoM - true CoM, world frame, in [m].
        friction: Simulated friction coefficient of the robot-environment contacts
            (``None``: the model's).
        com_noise: Standard deviations of the CoM position [m] and velocity [m/s] noise.
        delay_ticks: Measurement delay, in IK ticks (``LoopOptions.ik_period`` each).
    """

    pushes: tuple[Push, ...] = ()
    mass_scale: float = 1.0
    com_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    friction: float | None = None
    com_noise: tuple[float, float] = (0.0, 0.0)
    delay_ticks: int = 0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.mass_scale) and self.mass_scale > 0.0):
            raise InputError(f"--mass-scale: must be > 0, got {self.mass_scale}")
        if self.friction is not None and not self.friction > 0.0:
            raise InputError(f"--friction: must be > 0, got {self.friction}")
        if min(self.com_noise) < 0.0:
            raise InputError(f"--com-noise: standard deviations must be >= 0, "
                             f"got {self.com_noise}")
        if self.delay_ticks < 0:
            raise InputError(f"--delay: must be >= 0 ticks, got {self.delay_ticks}")
        # Not a dataclass field: run state is neither configuration nor recorded.
        object.__setattr__(self, "_state", _RunState())

    @property
    def is_empty(self) -> bool:
        """Whether this changes nothing."""
        return self == Disturbances()

    def with_pushes(self, *pushes: Push) -> Disturbances:
        """A copy with ``pushes`` added."""
        return replace(self, pushes=self.pushes + pushes)

    # ------------------------------------------------------------------ the protocol

    def configure(self, loop: ClosedLoop) -> None:
        """Resolve the pushed bodies, set the friction, scale the controller's mass.

        Raises:
            InputError: A pushed body that the model does not have.
        """
        state: _RunState = self._state  # type: ignore[attr-defined]
        state.body_ids.clear()
        state.measurements.clear()
        model = loop.model
        bodies = [model.body(i).name for i in range(model.nbody)]
        for push in self.pushes:
            if push.body not in bodies:
                raise InputError(f"--push body: unknown body '{push.body}'. Available bodies: "
                                 f"{', '.join(bodies[1:])}")
            state.body_ids[push.body] = bodies.index(push.body)
        loop.mass = loop.mass * self.mass_scale
        if self.friction is not None:
            robot = {model.geom(name).id for name in FOOT_GEOMS + HAND_GEOMS}
            world = {g for g in range(model.ngeom) if model.body_rootid[model.geom_bodyid[g]] == 0}
            for g in robot | world:
                model.geom_friction[g, 0] = self.friction
            if model.npair:  # explicit pairs override the geoms' coefficients
                model.pair_friction[:, :2] = self.friction

    def before_step(self, loop: ClosedLoop) -> None:
        """Apply the pushes active during the coming physics step (clear the others)."""
        if not self.pushes:
            return
        state: _RunState = self._state  # type: ignore[attr-defined]
        dt = float(loop.model.opt.timestep)
        for body_id in state.body_ids.values():
            loop.data.xfrc_applied[body_id, :] = 0.0
        for push in self.pushes:
            impulse = push.impulse_in_step(loop.t, dt)
            if impulse > 0.0:
                loop.data.xfrc_applied[state.body_ids[push.body], :3] += (
                    np.asarray(push.direction) * impulse / dt)

    def corrupt(self, loop: ClosedLoop, com: np.ndarray,
                com_vel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Offset, noise, then delay of the measured CoM position [m] and velocity [m/s]."""
        com = com + np.asarray(self.com_offset_m)
        pos_std, vel_std = self.com_noise
        if pos_std > 0.0:
            com = com + loop.rng.normal(0.0, pos_std, 3)
        if vel_std > 0.0:
            com_vel = com_vel + loop.rng.normal(0.0, vel_std, 3)
        if self.delay_ticks == 0:
            return com, com_vel
        buffer = self._state.measurements  # type: ignore[attr-defined]
        if buffer and abs(buffer[-1][0] - loop.t) < 1e-12:
            buffer.pop()  # measured twice at one instant (the loop's start): keep the last
        buffer.append((loop.t, com, com_vel))
        while len(buffer) > self.delay_ticks + 1:
            buffer.popleft()
        _, old_com, old_vel = buffer[0]  # the oldest: the first one until the buffer fills
        return old_com.copy(), old_vel.copy()

    # ------------------------------------------------------------------ records

    def as_metadata(self) -> dict[str, str]:
        """A flat record for MCAP metadata (``disturbance.*`` keys, string values)."""
        record = {
            "disturbance.pushes": str(len(self.pushes)),
            "disturbance.mass_scale": repr(self.mass_scale),
            "disturbance.com_offset_m": ";".join(repr(v) for v in self.com_offset_m),
            "disturbance.friction": "model" if self.friction is None else repr(self.friction),
            "disturbance.com_noise": ";".join(repr(v) for v in self.com_noise),
            "disturbance.delay_ticks": str(self.delay_ticks),
            "disturbance.delay_unit": "ik_tick",
        }
        for i, push in enumerate(self.pushes):
            record[f"disturbance.push.{i}"] = push.to_text()
        return record

    @classmethod
    def from_metadata(cls, record: dict[str, str]) -> Disturbances:
        """The inverse of :meth:`as_metadata` (extra keys are ignored).

        Raises:
            InputError: A malformed record.
        """
        count = int(record.get("disturbance.pushes", "0"))
        friction = record.get("disturbance.friction", "model")
        offset = parse_vector(record.get("disturbance.com_offset_m", "0;0;0"),
                              "disturbance.com_offset_m")
        noise = parse_com_noise(record.get("disturbance.com_noise", "0;0"))
        return cls(
            pushes=tuple(parse_push(record[f"disturbance.push.{i}"]) for i in range(count)),
            mass_scale=parse_float(record.get("disturbance.mass_scale", "1"),
                                   "disturbance.mass_scale"),
            com_offset_m=(offset[0], offset[1], offset[2]),
            friction=None if friction == "model" else parse_float(friction,
                                                                   "disturbance.friction"),
            com_noise=noise,
            delay_ticks=int(record.get("disturbance.delay_ticks", "0")),
        )

    def label(self) -> str:
        """A short description for tables (``-`` when empty)."""
        parts = [f"push({p.direction_name},{p.impulse_ns:g}Ns,t={p.time_s:g})"
                 for p in self.pushes]
        if self.mass_scale != 1.0:
            parts.append(f"mass x{self.mass_scale:g}")
        if any(self.com_offset_m):
            parts.append("com offset " + ";".join(f"{v:g}" for v in self.com_offset_m) + " m")
        if self.friction is not None:
            parts.append(f"friction {self.friction:g}")
        if any(self.com_noise):
            parts.append(f"noise {self.com_noise[0]:g} m;{self.com_noise[1]:g} m/s")
        if self.delay_ticks:
            parts.append(f"delay {self.delay_ticks} ticks")
        return " + ".join(parts) or "-"
