"""The MCAP recorder: the passive tap that the closed loop calls at each stage.

Why foxglove-sdk's writer and not the ``mcap`` package's: foxglove-sdk (0.30) does all that a
run log needs, attachments (``MCAPWriter.attach``), metadata (``write_metadata``) and an
explicit ``flush`` that finishes the current chunk and writes it to the file, and it encodes
``foxglove.FrameTransforms`` / ``foxglove.SceneUpdate`` in Rust, 35 transforms in a few tens of
microseconds, with the exact schemas Foxglove expects. The ``mcap`` package is used only to
read and to repair.

Crash safety. The writer is opened with ``disable_seeking=True``: by default the Rust writer
streams a chunk to the file behind a placeholder length (``0xFFFF...``) and seeks back to fill
it in, so a killed process leaves a half record at the end; with seeking disabled it buffers a
chunk in memory and writes it whole on :meth:`Recorder.flush`. After ``kill -9`` the file then
ends on a record boundary after the last flush, and :func:`mcwalk.sim.log_reader.read_log`
(a non-seeking reader) recovers every message written before it. Metadata and attachments are
written and flushed at open, so even a file killed at the first tick keeps them.

Time stamps: every message is logged at its simulation time ``t`` (in [s]) as its MCAP log
time (in [ns] since an epoch at the start of the run), so logs of the same run are identical
whatever the wall clock, and Foxglove's timeline reads in simulation seconds.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

import foxglove
import numpy as np
from foxglove.channels import SceneUpdateChannel
from foxglove.mcap import MCAPCompression, MCAPWriteOptions
from foxglove.messages import FrameTransform, FrameTransforms, Quaternion, Vector3

from mcwalk.sim import log_topics as topics
from mcwalk.sim.log_json import dumps as _dumps
from mcwalk.sim.log_json import plain as _plain
from mcwalk.sim.log_json import vec3 as _vec3
from mcwalk.sim.log_provenance import media_type, provenance
from mcwalk.sim.scene_markers import SceneMarkers

ArrayLike = Sequence[float] | np.ndarray
Frame = tuple[str, str, ArrayLike, ArrayLike]
"""A transform: (parent frame, child frame, child origin in parent [m], quaternion xyzw)."""


def _ns(t: float) -> int:
    """Simulation time in [s] to MCAP log time in [ns]."""
    if not (math.isfinite(t) and t >= 0.0):
        raise ValueError(f"simulation time must be finite and >= 0, got {t!r} s")
    return int(round(t * 1e9))


MPC_FIELDS = ("status", "iterations", "solve_ms", "objective", "max_slack", "failures")


class Recorder:
    """Writes one closed-loop run to an MCAP file that Foxglove opens as-is.

    Use as a context manager; call :meth:`flush` once per MPC update. Every method takes the
    simulation time ``t`` in [s]; vectors are in the world frame unless their name says
    otherwise. Methods raise ``ValueError`` on a closed recorder or malformed arguments: these
    are programming errors of the caller, not user input, so they keep their traceback.

    Args:
        path: The ``.mcap`` file to create.
        metadata: Provenance of the run (``scenario``, ``planner``, ``seed``, ``horizon``,
            rates, ...); written as the ``mcwalk`` metadata record together with the
            package versions and git revision computed here (passed keys win).
        attachments: File name -> bytes. Must hold ``model.xml`` (the MJCF) and
            ``scenario.toml``; mesh and texture files go under ``assets/<name>``.
        overwrite: Replace an existing file instead of failing.
        compress: Zstd-compress chunks (single-threaded, for a steady per-tick cost).
        force_scale: Length of a drawn force arrow per newton, in [m/N].
    """

    def __init__(
        self,
        path: str | Path,
        metadata: Mapping[str, str],
        attachments: Mapping[str, bytes],
        *,
        overwrite: bool = False,
        compress: bool = True,
        force_scale: float = 1e-3,
    ) -> None:
        missing = [name for name in topics.REQUIRED_ATTACHMENTS if name not in attachments]
        if missing:
            raise ValueError(f"attachments lack {', '.join(missing)}; given: {sorted(attachments)}")
        self.path = Path(path)
        self._closed = False
        self._context = foxglove.Context()
        options = MCAPWriteOptions(
            compression=MCAPCompression.Zstd if compress else None,
            disable_seeking=True,
            compression_threads=0,
        )
        self._writer = foxglove.open_mcap(
            self.path, allow_overwrite=overwrite, context=self._context, writer_options=options
        )
        self._writer.write_metadata(topics.METADATA_NAME, provenance(metadata))
        for name, data in attachments.items():
            self._writer.attach(log_time=0, create_time=0, name=name,
                                media_type=media_type(name), data=bytes(data))
        # A plain channel with Foxglove's own schema: it takes both the messages encoded
        # here and the ones :class:`~mcwalk.sim.tf_encoding.FrameTransformsEncoder` makes.
        self._tf = foxglove.Channel(topics.TF, schema=FrameTransforms.get_schema(),
                                    message_encoding="protobuf", context=self._context)
        self._scene = SceneUpdateChannel(topics.SCENE, context=self._context)
        self._json: dict[str, foxglove.Channel] = {
            topic: foxglove.Channel(
                topic,
                schema=foxglove.Schema(name=name, encoding="jsonschema",
                                       data=json.dumps(schema).encode()),
                message_encoding="json",
                context=self._context,
            )
            for topic, (name, schema) in topics.JSON_SCHEMAS.items()
        }
        self._markers = SceneMarkers(force_scale=force_scale)
        self._writer.flush()

    # -- context manager -------------------------------------------------------------------

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` has run."""
        return self._closed

    def _log_json(self, topic: str, t: float, fields: dict[str, Any]) -> None:
        if self._closed:
            raise ValueError(f"recorder of {self.path} is closed")
        self._json[topic].log(_dumps({"t": t, **fields}), log_time=_ns(t))

    # -- the taps --------------------------------------------------------------------------

    def tf(self, t: float, frames: Sequence[Frame]) -> None:
        """Log ``/tf`` (``foxglove.FrameTransforms``): world to base and to every link.

        Args:
            t: Simulation time, in [s].
            frames: (parent, child, translation of child in parent [m], rotation xyzw).
        """
        if self._closed:
            raise ValueError(f"recorder of {self.path} is closed")
        log_time = _ns(t)
        stamp = foxglove.messages.Timestamp(sec=log_time // 10**9, nsec=log_time % 10**9)
        transforms = []
        for parent, child, p, q in frames:
            # One tolist() per vector beats indexing NumPy scalars (35 frames a tick).
            pl = p.tolist() if isinstance(p, np.ndarray) else p
            ql = q.tolist() if isinstance(q, np.ndarray) else q
            transforms.append(FrameTransform(
                timestamp=stamp, parent_frame_id=parent, child_frame_id=child,
                translation=Vector3(x=float(pl[0]), y=float(pl[1]), z=float(pl[2])),
                rotation=Quaternion(x=float(ql[0]), y=float(ql[1]), z=float(ql[2]),
                                    w=float(ql[3]))))
        self._tf.log(FrameTransforms(transforms=transforms).encode(), log_time=log_time)

    def tf_encoded(self, t: float, message: bytes) -> None:
        """Log ``/tf`` from an already encoded ``foxglove.FrameTransforms`` (protobuf).

        Args:
            t: Simulation time, in [s] (the transforms' stamps should be this time).
            message: The encoded message, e.g. from
                :class:`~mcwalk.sim.tf_encoding.FrameTransformsEncoder`.
        """
        if self._closed:
            raise ValueError(f"recorder of {self.path} is closed")
        self._tf.log(message, log_time=_ns(t))

    def joint_states(self, t: float, names: Sequence[str], positions: ArrayLike,
                     velocities: ArrayLike, efforts: ArrayLike) -> None:
        """Log ``/joint_states``: positions [rad], velocities [rad/s], efforts [N m]."""
        position = np.asarray(positions, dtype=float).tolist()
        velocity = np.asarray(velocities, dtype=float).tolist()
        effort = np.asarray(efforts, dtype=float).tolist()
        if not len(names) == len(position) == len(velocity) == len(effort):
            raise ValueError("joint_states: names, positions, velocities, efforts differ in size")
        self._log_json(topics.JOINT_STATES, t, {
            "name": list(names), "position": position, "velocity": velocity, "effort": effort})

    def qpos(self, t: float, qpos: ArrayLike) -> None:
        """Log ``/qpos``: MuJoCo's full ``qpos`` (call at 30 Hz or more; video replays it)."""
        self._log_json(topics.QPOS, t, {"qpos": np.asarray(qpos, dtype=float).tolist()})

    def com(self, t: float, position: ArrayLike, velocity: ArrayLike,
            topic: str = topics.COM_MEASURED) -> None:
        """Log a CoM state: position in world [m], velocity [m/s].

        Args:
            t: Simulation time, in [s].
            position: CoM position in world, in [m].
            velocity: CoM velocity in world, in [m/s].
            topic: ``/com/measured`` or ``/com/reference`` (the IK's target).
        """
        if topic not in (topics.COM_MEASURED, topics.COM_REFERENCE):
            raise ValueError(f"com topic must be {topics.COM_MEASURED} or "
                             f"{topics.COM_REFERENCE}, got {topic!r}")
        self._log_json(topic, t, {"position": _vec3(position), "velocity": _vec3(velocity)})

    def com_plan(self, t: float, times: ArrayLike, positions: ArrayLike) -> None:
        """Log ``/com/plan`` (the MPC's CoM plan) and draw it as a line strip on ``/scene``.

        Args:
            t: Simulation time of the MPC update, in [s].
            times: Plan instants in simulation time, in [s], shape (K+1,).
            positions: Planned CoM positions in world, in [m], shape (K+1, 3).
        """
        times_s = np.asarray(times, dtype=float)
        com = np.asarray(positions, dtype=float)
        if com.ndim != 2 or com.shape != (times_s.shape[0], 3):
            raise ValueError(f"com_plan: positions {com.shape} do not match times "
                             f"{times_s.shape} x 3")
        current = [float(np.interp(t, times_s, com[:, i])) for i in range(3)]
        self._log_json(topics.COM_PLAN, t, {
            "times": times_s.tolist(), "positions": com.tolist(), "current": _vec3(current)})
        self._scene.log(self._markers.com_plan(t, com), log_time=_ns(t))

    def zmp(self, t: float, point: ArrayLike) -> None:
        """Log ``/zmp``: the projected ZMP (10), in world [m]."""
        self._log_json(topics.ZMP, t, {"position": _vec3(point)})

    def scene(self, t: float, support_polygons: Sequence[ArrayLike], contact_points: ArrayLike,
              planned_forces: ArrayLike, measured_forces: ArrayLike, com: ArrayLike,
              zmp: ArrayLike | None = None) -> None:
        """Log ``/scene`` (``foxglove.SceneUpdate``) for Foxglove's 3D panel.

        Args:
            t: Simulation time, in [s].
            support_polygons: One (M, 3) array of vertices in world [m] per active surface.
            contact_points: Contact points in world, in [m], shape (N, 3).
            planned_forces: Planned contact forces in world, in [N], shape (N, 3).
            measured_forces: Measured contact forces in world, in [N], shape (N, 3).
            com: CoM position in world, in [m].
            zmp: Projected ZMP in world, in [m], if any.
        """
        if self._closed:
            raise ValueError(f"recorder of {self.path} is closed")
        update = self._markers.scene(t, support_polygons, contact_points, planned_forces,
                                     measured_forces, com, zmp)
        self._scene.log(update, log_time=_ns(t))

    def mpc(self, t: float, record: Mapping[str, Any]) -> None:
        """Log ``/mpc``: one MPC update.

        Args:
            t: Simulation time of the update, in [s].
            record: ``status`` (``"solved"`` or what went wrong), ``iterations``,
                ``solve_ms`` [ms], ``objective``, ``max_slack``, ``failures`` (failed
                updates so far); extra loggable keys are kept.
        """
        missing = [key for key in MPC_FIELDS if key not in record]
        if missing:
            raise ValueError(f"mpc record lacks {', '.join(missing)}")
        self._log_json(topics.MPC, t, {key: _plain(value) for key, value in record.items()})

    def ik(self, t: float, solve_ms: float, status: str = "solved") -> None:
        """Log ``/ik``: one whole-body IK solve, its wall time in [ms]."""
        self._log_json(topics.IK, t, {"status": status, "solve_ms": float(solve_ms)})

    def contacts(self, t: float, names: Sequence[str], planned_forces: ArrayLike,
                 measured_forces: ArrayLike, *, active: Sequence[bool] | None = None,
                 positions: ArrayLike | None = None,
                 polygons: Sequence[ArrayLike] | None = None,
                 needed_forces: ArrayLike | None = None) -> None:
        """Log ``/contacts``: per contact, planned and measured force.

        Args:
            t: Simulation time, in [s].
            names: Contact names, N of them.
            planned_forces: Planned forces in world, in [N], shape (N, 3).
            measured_forces: Measured forces in world, in [N], shape (N, 3).
            active: Which contacts the plan uses now (default: all).
            positions: Contact points in world, in [m], shape (N, 3) (the video draws
                forces there).
            polygons: Each contact's surface vertices in world, in [m] (the plots draw
                footprints from them).
            needed_forces: The least force of each contact with which the planned instant
                is balanced, in world [N], shape (N, 3); a row with NaN (a foot's, or none
                balances) is left out of that contact's entry.
        """
        planned = np.asarray(planned_forces, dtype=float).reshape(-1, 3)
        measured = np.asarray(measured_forces, dtype=float).reshape(-1, 3)
        needed = (None if needed_forces is None
                  else np.asarray(needed_forces, dtype=float).reshape(-1, 3))
        if not len(names) == planned.shape[0] == measured.shape[0]:
            raise ValueError("contacts: names, planned_forces, measured_forces differ in size")
        entries: list[dict[str, Any]] = []
        for i, name in enumerate(names):
            entry: dict[str, Any] = {
                "name": name, "active": True if active is None else bool(active[i]),
                "planned_force": _vec3(planned[i]), "measured_force": _vec3(measured[i])}
            if positions is not None:
                entry["position"] = _vec3(np.asarray(positions, dtype=float).reshape(-1, 3)[i])
            if polygons is not None:
                entry["polygon"] = np.asarray(polygons[i], dtype=float).tolist()
            if needed is not None and np.isfinite(needed[i]).all():
                entry["needed_force"] = _vec3(needed[i])
            entries.append(entry)
        self._log_json(topics.CONTACTS, t, {"contacts": entries})

    def balance(self, t: float, angular_momentum_rate: ArrayLike, oracle_residual: float) -> None:
        """Log ``/balance``: dL/dt about the CoM [N m] and the balance oracle's residual [N]."""
        rate = np.asarray(angular_momentum_rate, dtype=float)
        self._log_json(topics.BALANCE, t, {
            "angular_momentum_rate": _vec3(rate),
            "angular_momentum_rate_norm": float(np.linalg.norm(rate)),
            "oracle_residual": float(oracle_residual)})

    def status(self, t: float, fell: bool, reason: str | None = None) -> None:
        """Log ``/status``: whether the robot has fallen, and why (see the contract)."""
        self._log_json(topics.STATUS, t, {"fell": bool(fell), "reason": reason})

    def summary(self, t: float, fields: Mapping[str, Any]) -> None:
        """Log ``/summary``: the ``run --json`` object, once, at the end of the run."""
        self._log_json(topics.SUMMARY, t, {k: _plain(v) for k, v in fields.items()})

    # -- file ------------------------------------------------------------------------------

    def flush(self) -> None:
        """Finish the current chunk and write it to the file (call once per MPC update)."""
        if self._closed:
            raise ValueError(f"recorder of {self.path} is closed")
        self._writer.flush()

    def close(self) -> None:
        """Write the summary section (indexes, statistics) and close the file; idempotent."""
        if self._closed:
            return
        self._closed = True
        self._writer.close()
        self._tf.close()
        self._scene.close()
        for channel in self._json.values():
            channel.close()
