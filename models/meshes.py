"""Conversion of Romeo's COLLADA (``.dae``) meshes, which MuJoCo cannot read, to STL.

A visual mesh becomes one STL per material colour (so the render keeps Romeo's white
shells and dark joints); a collision mesh becomes the STL of its convex hull (MuJoCo
collides meshes through their convex hull anyway; storing the hull keeps files small).
STL files are written by :func:`write_stl` itself so that the bytes are reproducible.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh
from numpy.typing import NDArray

from mcwalk.errors import ModelError

#: Colour of a part whose material has none, RGBA in [0, 1].
DEFAULT_RGBA = (0.8, 0.8, 0.8, 1.0)


@dataclass(frozen=True)
class MeshPart:
    """One converted mesh file.

    Attributes:
        file_name: Name of the STL file (relative to the assets directory).
        rgba: Colour of the part, RGBA in [0, 1].
    """

    file_name: str
    rgba: tuple[float, float, float, float]


def write_stl(path: Path, vertices: NDArray[np.float64], faces: NDArray[np.int64]) -> None:
    """Write a binary STL with a fixed header (byte-reproducible).

    Args:
        path: Output file.
        vertices: Vertex positions in [m], shape (V, 3).
        faces: Triangles as vertex indices, shape (F, 3).
    """
    triangles = vertices[faces].astype(np.float32)  # (F, 3, 3)
    normals = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    norms = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = np.where(norms > 0, normals / np.maximum(norms, 1e-30), 0.0).astype(np.float32)
    record = np.zeros(len(faces), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    record["n"] = normals
    record["v"] = triangles
    header = b"mcwalk romeo mesh".ljust(80, b" ")
    path.write_bytes(header + struct.pack("<I", len(faces)) + record.tobytes())


def _load_scene(path: Path) -> trimesh.Scene:
    try:
        loaded = trimesh.load(str(path), force="scene")
    except Exception as exc:  # trimesh/pycollada raise many types on a broken file
        raise ModelError(f"cannot read mesh '{path}': {exc}") from exc
    if not isinstance(loaded, trimesh.Scene) or not loaded.geometry:
        raise ModelError(f"mesh '{path}' holds no geometry")
    return loaded


def _baked_parts(scene: trimesh.Scene) -> list[tuple[tuple[float, ...], trimesh.Trimesh]]:
    """Every geometry of the scene with its node transform applied, with its colour."""
    parts = []
    for node in sorted(scene.graph.nodes_geometry):
        transform, geometry_name = scene.graph[node]
        mesh = scene.geometry[geometry_name].copy()
        mesh.apply_transform(transform)
        material = getattr(mesh.visual, "material", None)
        color = getattr(material, "baseColorFactor", None)
        if color is None:
            color = getattr(material, "diffuse", None)
        rgba = (tuple(round(float(c) / 255.0, 4) for c in color) if color is not None
                else DEFAULT_RGBA)
        parts.append((rgba, mesh))
    return parts


def _concatenate(meshes: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    merged = trimesh.util.concatenate(meshes)
    if not isinstance(merged, trimesh.Trimesh):
        raise ModelError("mesh parts did not merge into one triangle mesh")
    return merged


def convert_visual(source: Path, out_dir: Path, stem: str) -> list[MeshPart]:
    """Convert a visual ``.dae`` into one STL per colour.

    Args:
        source: The ``.dae`` file.
        out_dir: Directory receiving ``{stem}_{k}.stl``.
        stem: Base name of the output files.

    Returns:
        The parts, ordered by colour.
    """
    by_color: dict[tuple[float, ...], list[trimesh.Trimesh]] = {}
    for rgba, mesh in _baked_parts(_load_scene(source)):
        by_color.setdefault(rgba, []).append(mesh)
    parts = []
    for k, rgba in enumerate(sorted(by_color)):
        merged = _concatenate(by_color[rgba])
        file_name = f"{stem}_{k}.stl"
        write_stl(out_dir / file_name, np.asarray(merged.vertices), np.asarray(merged.faces))
        r, g, b, a = (tuple(rgba) + (1.0,))[:4]
        parts.append(MeshPart(file_name=file_name, rgba=(r, g, b, a)))
    return parts


def convert_collision_hull(source: Path, out_dir: Path, stem: str) -> str:
    """Convert a collision ``.dae`` into the STL of its convex hull; return the file name."""
    meshes = [mesh for _, mesh in _baked_parts(_load_scene(source))]
    hull = _concatenate(meshes).convex_hull
    file_name = f"{stem}_hull.stl"
    write_stl(out_dir / file_name, np.asarray(hull.vertices), np.asarray(hull.faces))
    return file_name
