"""Headless video of a run log: the attached MJCF replayed from ``/qpos``, with overlays.

The model is rebuilt from the log alone: ``model.xml`` and every ``assets/<path>``
attachment (``<path>`` relative to the MJCF's directory) are written to a temporary
directory and loaded from there, so mesh references resolve as they did in the run. Each
frame sets ``qpos`` (the last sample at or before the frame time), runs
``mujoco.mj_kinematics``, and adds user geoms to the scene: the measured CoM (red sphere,
and a red disc at its ground projection), the ZMP (yellow sphere) and, per contact, the
planned (blue) and measured (orange) force arrows, ``force_scale`` metres per newton.

Rendering is offscreen; ``MUJOCO_GL`` defaults to ``egl`` when this module imports MuJoCo
first (the backend is fixed when MuJoCo is imported, so a process that imported it before
must set ``MUJOCO_GL=egl`` itself).
"""

from __future__ import annotations

import os
import sys
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np

from mcwalk.errors import LogError
from mcwalk.sim import log_topics as topics
from mcwalk.sim.log_reader import LogData, TopicData

COM_RGBA = np.array([0.9, 0.1, 0.1, 1.0], dtype=np.float32)
ZMP_RGBA = np.array([1.0, 0.9, 0.0, 1.0], dtype=np.float32)
PLANNED_RGBA = np.array([0.15, 0.4, 1.0, 0.9], dtype=np.float32)
MEASURED_RGBA = np.array([1.0, 0.55, 0.0, 0.9], dtype=np.float32)


@dataclass(frozen=True)
class VideoResult:
    """A written video.

    Attributes:
        path: The file.
        frames: Number of frames.
        fps: Frames per second.
        size_bytes: File size.
    """

    path: Path
    frames: int
    fps: float
    size_bytes: int


def _mujoco() -> Any:
    if "mujoco" not in sys.modules:
        os.environ.setdefault("MUJOCO_GL", "egl")
    import mujoco

    return mujoco


def load_model(log: LogData, directory: Path) -> Any:
    """The log's MJCF as a ``mujoco.MjModel``, its assets written under ``directory``.

    Raises:
        LogError: No ``model.xml``, an asset path escaping the directory, or an MJCF
            that MuJoCo rejects (e.g. a mesh that was not attached).
    """
    mujoco = _mujoco()
    if topics.MODEL_ATTACHMENT not in log.attachments:
        raise LogError(f"{log.path}: no {topics.MODEL_ATTACHMENT} attachment to render")
    for name, data in log.attachments.items():
        if not name.startswith(topics.ASSET_PREFIX):
            continue
        relative = PurePosixPath(name[len(topics.ASSET_PREFIX):])
        if relative.is_absolute() or ".." in relative.parts:
            raise LogError(f"{log.path}: attachment '{name}' points outside the model dir")
        target = directory / relative
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(data)
    model_path = directory / topics.MODEL_ATTACHMENT
    model_path.write_bytes(log.attachments[topics.MODEL_ATTACHMENT])
    try:
        return mujoco.MjModel.from_xml_path(str(model_path))
    except ValueError as exc:
        first_line = str(exc).strip().splitlines()[0] if str(exc).strip() else "error"
        raise LogError(f"{log.path}: the attached model does not load: {first_line}") from exc


def _at(data: TopicData, times: np.ndarray) -> np.ndarray:
    """Index of the last message at or before each time (-1 before the first)."""
    return np.searchsorted(data.times, times, side="right") - 1


def _add_geom(mujoco: Any, scene: Any, geom_type: int, size: np.ndarray, pos: np.ndarray,
              rgba: np.ndarray) -> Any:
    if scene.ngeom >= scene.maxgeom:
        return None
    geom = scene.geoms[scene.ngeom]
    mujoco.mjv_initGeom(geom, geom_type, size, pos, np.eye(3).ravel(), rgba)
    scene.ngeom += 1
    return geom


def _add_arrow(mujoco: Any, scene: Any, tail: np.ndarray, force: np.ndarray,
               scale: float, rgba: np.ndarray) -> None:
    if np.linalg.norm(force) * scale < 1e-3:
        return
    geom = _add_geom(mujoco, scene, mujoco.mjtGeom.mjGEOM_ARROW, np.zeros(3), np.zeros(3), rgba)
    if geom is not None:
        mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_ARROW, 0.012, tail,
                             tail + scale * force)


def iter_frames(log: LogData, fps: float = 30.0, width: int = 640, height: int = 480,
                force_scale: float = 1e-3, distance: float = 3.0) -> Iterator[np.ndarray]:
    """RGB frames (height, width, 3) of the run, at ``fps`` frames per simulated second.

    Args:
        log: A log with ``model.xml`` and a ``/qpos`` stream.
        fps: Frames per second of simulated time.
        width: Frame width, in pixels.
        height: Frame height, in pixels.
        force_scale: Drawn arrow length per newton, in [m/N].
        distance: Camera distance to the CoM, in [m].

    Raises:
        LogError: No ``/qpos`` messages, or ``qpos`` sizes that do not match the model.
    """
    mujoco = _mujoco()
    qpos = log.topic(topics.QPOS)
    if not len(qpos):
        raise LogError(f"{log.path}: no {topics.QPOS} messages to replay")
    with tempfile.TemporaryDirectory(prefix="mcwalk-replay-") as tmp:
        model = load_model(log, Path(tmp))
    sizes = {len(m["qpos"]) for m in qpos.messages}
    if sizes != {model.nq}:
        raise LogError(f"{log.path}: {topics.QPOS} has sizes {sorted(sizes)}, the attached "
                       f"model has nq = {model.nq}")
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, height)
    data = mujoco.MjData(model)
    times = np.arange(qpos.times[0], qpos.times[-1] + 1e-9, 1.0 / fps)
    com, zmp, contacts = (log.topic(t) for t in (topics.COM_MEASURED, topics.ZMP,
                                                 topics.CONTACTS))
    com_xyz, zmp_xyz = com.vectors("position"), zmp.vectors("position")
    i_q, i_com, i_zmp, i_contacts = _at(qpos, times), _at(com, times), _at(zmp, times), \
        _at(contacts, times)
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    # From the front left: the walls and rails of the scenarios stand on the right (-y).
    camera.distance, camera.azimuth, camera.elevation = distance, -135.0, -15.0
    renderer = mujoco.Renderer(model, height, width)
    try:
        for k in range(times.size):
            data.qpos[:] = qpos.messages[max(int(i_q[k]), 0)]["qpos"]
            mujoco.mj_kinematics(model, data)
            # Follow the CoM; before the first CoM sample, the root body.
            camera.lookat[:] = (com_xyz[i_com[k]] if i_com[k] >= 0
                                else data.xpos[min(1, model.nbody - 1)])
            renderer.update_scene(data, camera)
            scene = renderer.scene
            sphere = mujoco.mjtGeom.mjGEOM_SPHERE
            if i_zmp[k] >= 0:
                _add_geom(mujoco, scene, sphere, np.full(3, 0.03), zmp_xyz[i_zmp[k]], ZMP_RGBA)
            if i_com[k] >= 0:
                # The CoM is inside the body: also draw its vertical projection, at the
                # ZMP's height (the ground) when there is one.
                c = com_xyz[i_com[k]]
                ground = zmp_xyz[i_zmp[k], 2] if i_zmp[k] >= 0 else 0.0
                _add_geom(mujoco, scene, sphere, np.full(3, 0.04), c, COM_RGBA)
                _add_geom(mujoco, scene, mujoco.mjtGeom.mjGEOM_CYLINDER,
                          np.array([0.03, 0.03, 0.002]), np.array([c[0], c[1], ground]),
                          COM_RGBA)
            if i_contacts[k] >= 0:
                for c in contacts.messages[i_contacts[k]]["contacts"]:
                    if "position" not in c:
                        continue
                    tail = np.array([c["position"][a] for a in "xyz"])
                    for key, rgba in (("planned_force", PLANNED_RGBA),
                                      ("measured_force", MEASURED_RGBA)):
                        force = np.array([c[key][a] for a in "xyz"])
                        _add_arrow(mujoco, scene, tail, force, force_scale, rgba)
            yield renderer.render().copy()
    finally:
        renderer.close()


def render_video(log: LogData, out_path: str | Path, fps: float = 30.0, width: int = 640,
                 height: int = 480) -> VideoResult:
    """Write an MP4 (H.264, via imageio-ffmpeg) of the run at ``fps`` frames per second.

    Raises:
        LogError: The log cannot be rendered (see :func:`iter_frames`).
    """
    import imageio.v2 as imageio

    out = Path(out_path)
    count = 0
    with imageio.get_writer(out, fps=fps, codec="libx264", quality=7,
                            macro_block_size=16) as writer:
        for frame in iter_frames(log, fps, width, height):
            writer.append_data(frame)  # type: ignore[attr-defined]
            count += 1
    return VideoResult(path=out, frames=count, fps=fps, size_bytes=out.stat().st_size)


def render_gif(log: LogData, out_path: str | Path, fps: float = 10.0, width: int = 320,
               height: int = 240, max_bytes: int = 3_000_000) -> VideoResult:
    """Write a looping GIF (for the README), dropping frames until it is under ``max_bytes``.

    Raises:
        LogError: The log cannot be rendered, or even one frame in ten is too large.
    """
    from PIL import Image

    out = Path(out_path)
    frames = [Image.fromarray(f) for f in iter_frames(log, fps, width, height)]
    for stride in (1, 2, 3, 5, 10):
        kept = frames[::stride]
        kept[0].save(out, save_all=True, append_images=kept[1:], loop=0,
                     duration=int(round(1000 * stride / fps)), optimize=True)
        if out.stat().st_size <= max_bytes:
            return VideoResult(path=out, frames=len(kept), fps=fps / stride,
                               size_bytes=out.stat().st_size)
    raise LogError(f"{out}: the GIF stays over {max_bytes} bytes; use a smaller size")


def render_frame(log: LogData, out_path: str | Path, t: float | None = None, width: int = 640,
                 height: int = 480) -> Path:
    """Write one PNG frame of the run at simulation time ``t`` in [s] (default: mid-run).

    Raises:
        LogError: The log cannot be rendered (see :func:`iter_frames`).
    """
    from PIL import Image

    fps = 30.0
    qpos = log.topic(topics.QPOS)
    if not len(qpos):
        raise LogError(f"{log.path}: no {topics.QPOS} messages to replay")
    start, end = float(qpos.times[0]), float(qpos.times[-1])
    when = 0.5 * (start + end) if t is None else min(max(float(t), start), end)
    target = int(round((when - start) * fps))
    for k, frame in enumerate(iter_frames(log, fps, width, height)):
        if k >= target:
            out = Path(out_path)
            Image.fromarray(frame).save(out)
            return out
    raise LogError(f"{log.path}: no frame at t = {when:.3f} s")
