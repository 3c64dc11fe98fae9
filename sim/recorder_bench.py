"""A synthetic producer of realistic recorder traffic, and the recorder's cost per tick.

The tick mirrors what the closed loop logs at its 100 Hz control rate for a Romeo-scale
humanoid: ``/tf`` with 35 frames, ``/joint_states`` of 31 joints, ``/qpos``,
CoM (measured and reference), ZMP, ``/scene`` and ``/contacts`` with 4 contacts, ``/balance``
and ``/ik``; every ``mpc_every`` ticks an MPC update (``/mpc``, a 40-step ``/com/plan``) and
a :meth:`~mcwalk.sim.recorder.Recorder.flush`. Tests use it as the fake loop.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mcwalk.sim.recorder import Frame, Recorder

NUM_FRAMES = 35
NUM_JOINTS = 31
NUM_CONTACTS = 4
PLAN_STEPS = 40
CONTROL_DT = 0.01  # [s], 100 Hz
MINIMAL_MJCF = b"""<mujoco model="synthetic">
  <worldbody>
    <light pos="0 0 3"/>
    <geom name="floor" type="plane" size="3 3 0.1" rgba="0.8 0.8 0.8 1"/>
    <body name="base" pos="0 0 0.8"><freejoint/><geom type="box" size="0.1 0.15 0.3"/></body>
  </worldbody>
</mujoco>
"""


def synthetic_recorder(path: str | Path, mjcf: bytes = MINIMAL_MJCF) -> Recorder:
    """A recorder with made-up provenance and a minimal MJCF, for tests and benchmarks."""
    return Recorder(
        path,
        metadata={"scenario": "synthetic", "planner": "aqp", "seed": "0", "horizon": "40",
                  "control_rate_hz": "100", "mpc_rate_hz": "20"},
        attachments={"model.xml": mjcf, "scenario.toml": b'name = "synthetic"\n'},
        overwrite=True,
    )


@dataclass(frozen=True)
class TickInputs:
    """What the loop would hand the recorder at one control tick (all in world, SI units)."""

    k: int
    t: float
    frames: list[Frame]
    joint_names: list[str]
    joint_positions: np.ndarray
    qpos: np.ndarray
    com: np.ndarray
    com_vel: np.ndarray
    zmp: np.ndarray
    contact_names: list[str]
    contact_points: np.ndarray
    polygons: list[np.ndarray]
    planned_forces: np.ndarray
    measured_forces: np.ndarray
    angular_momentum_rate: np.ndarray
    plan_times: np.ndarray
    plan_com: np.ndarray


def make_tick(k: int) -> TickInputs:
    """Made-up inputs of control tick ``k``, at ``t = k * CONTROL_DT``.

    The base walks forward at 0.2 m/s and sways laterally; the four contact forces carry
    the weight of a 40 kg robot. ``qpos`` is that of :data:`MINIMAL_MJCF` (its free joint),
    so the video replays it.
    """
    t = k * CONTROL_DT
    x, y = 0.2 * t, 0.05 * np.sin(np.pi * t)
    frames: list[Frame] = [("world", "base", np.array([x, y, 0.8]), np.array([0, 0, 0, 1.0]))]
    frames += [("base", f"link_{i}", np.array([0.01 * i, 0.0, -0.02 * i]),
                np.array([0, 0, 0, 1.0])) for i in range(NUM_FRAMES - 1)]
    q = 0.1 * np.sin(t + np.arange(NUM_JOINTS))
    points = np.array([[x + 0.1, 0.1, 0.0], [x - 0.1, 0.1, 0.0],
                       [x + 0.1, -0.1, 0.0], [x - 0.1, -0.1, 0.0]])
    footprint = np.array([[0.05, 0.03, 0], [-0.05, 0.03, 0], [-0.05, -0.03, 0],
                          [0.05, -0.03, 0]])
    planned = np.tile([0.0, 0.0, 98.1], (NUM_CONTACTS, 1))
    times = t + 0.05 * np.arange(PLAN_STEPS + 1)
    return TickInputs(
        k=k, t=t, frames=frames, joint_names=[f"joint_{i}" for i in range(NUM_JOINTS)],
        joint_positions=q, qpos=np.array([x, y, 0.8, 1.0, 0.0, 0.0, 0.0]),
        com=np.array([x, y, 0.75]), com_vel=np.array([0.2, 0.05 * np.pi * np.cos(np.pi * t), 0]),
        zmp=np.array([x, 0.5 * y, 0.0]), contact_names=[f"c{i}" for i in range(NUM_CONTACTS)],
        contact_points=points, polygons=[p + footprint for p in points],
        planned_forces=planned, measured_forces=planned + np.array([1.0, -1.0, 2 * np.sin(t)]),
        angular_momentum_rate=np.array([0.1 * np.sin(t), 0.0, 0.0]), plan_times=times,
        plan_com=np.column_stack([0.2 * times, 0.05 * np.sin(np.pi * times),
                                  np.full_like(times, 0.75)]),
    )


def write_tick(recorder: Recorder, tick: TickInputs, mpc_every: int = 5) -> bool:
    """Log one control tick as the loop would; returns whether it was an MPC update (flushed).

    Contact polygons are logged at MPC updates only (they change with the contact plan).
    """
    t, mpc_update = tick.t, tick.k % mpc_every == 0
    recorder.tf(t, tick.frames)
    q = tick.joint_positions
    recorder.joint_states(t, tick.joint_names, q, np.cos(q), 10 * q)
    recorder.qpos(t, tick.qpos)
    recorder.com(t, tick.com, tick.com_vel)
    recorder.com(t, tick.com + 0.002, tick.com_vel, topic="/com/reference")
    recorder.zmp(t, tick.zmp)
    recorder.scene(t, tick.polygons, tick.contact_points, tick.planned_forces,
                   tick.measured_forces, tick.com, tick.zmp)
    recorder.contacts(t, tick.contact_names, tick.planned_forces, tick.measured_forces,
                      positions=tick.contact_points,
                      polygons=tick.polygons if mpc_update else None)
    recorder.balance(t, tick.angular_momentum_rate, 1e-6)
    recorder.ik(t, 0.8)
    if not mpc_update:
        return False
    recorder.com_plan(t, tick.plan_times, tick.plan_com)
    recorder.mpc(t, {"status": "solved", "iterations": 12, "solve_ms": 3.0 + tick.k % 7,
                     "objective": 1.5, "max_slack": 0.0, "failures": 0})
    recorder.flush()
    return True


def write_synthetic_run(recorder: Recorder, n_ticks: int, mpc_every: int = 5,
                        on_flush: Callable[[int], None] | None = None) -> None:
    """Log ``n_ticks`` control ticks (:func:`make_tick`), then ``/status`` and ``/summary``.

    Args:
        recorder: Where to write.
        n_ticks: Number of control ticks (at 100 Hz).
        mpc_every: Control ticks per MPC update (and flush).
        on_flush: Called with the tick index after each flush (tests use it).
    """
    for k in range(n_ticks):
        if write_tick(recorder, make_tick(k), mpc_every) and on_flush is not None:
            on_flush(k)
    t_end = (n_ticks - 1) * CONTROL_DT
    recorder.status(t_end, fell=False, reason=None)
    recorder.summary(t_end, {"wall_time_s": 1.0, "final_com_error_m": 0.01,
                             "final_foot_error_m": 0.002, "peak_torque_ratio": 0.5,
                             "peak_velocity_ratio": 0.4})


def bench_recorder(n_ticks: int = 1000, mpc_every: int = 5) -> float:
    """Wall time of recording one realistic 100 Hz control tick, in [ms].

    Includes message building, encoding, compression and the per-MPC-update flush, to a
    file in a temporary directory; excludes opening and closing the file.

    Args:
        n_ticks: Number of control ticks to time.
        mpc_every: Control ticks per MPC update.
    """
    if n_ticks < 1:
        raise ValueError(f"n_ticks must be >= 1, got {n_ticks}")
    ticks = [make_tick(k) for k in range(n_ticks)]
    with tempfile.TemporaryDirectory() as tmp, synthetic_recorder(Path(tmp) / "b.mcap") as rec:
        start = time.perf_counter()
        for tick in ticks:
            write_tick(rec, tick, mpc_every)
        elapsed = time.perf_counter() - start
    return 1e3 * elapsed / n_ticks
