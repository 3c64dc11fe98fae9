"""The Romeo-scale humanoid: MJCF generated from example-robot-data, scenes, Pinocchio twin.

Public API (imported lazily, so that ``mcwalk.models.constants`` stays light):

- :func:`build_scene`, :func:`load_model`, :func:`cli_build` (from :mod:`.scene`);
- :func:`ensure_robot`, :func:`cache_root` (from :mod:`.cache`);
- :class:`PinocchioTwin`, :class:`CentroidalState`, :func:`load_twin` (from :mod:`.twin`);
- :func:`get_variant`, :data:`VARIANTS` (from :mod:`.variants`).
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

_EXPORTS = {
    "build_scene": "scene", "load_model": "scene", "cli_build": "scene",
    "ensure_robot": "cache", "cache_root": "cache", "RobotFiles": "cache",
    "PinocchioTwin": "twin", "CentroidalState": "twin", "load_twin": "twin",
    "q_from_mujoco": "twin", "v_from_mujoco": "twin",
    "get_variant": "variants", "VARIANTS": "variants", "ActuatorVariant": "variants",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module 'mcwalk.models' has no attribute '{name}'")
    return getattr(import_module(f".{_EXPORTS[name]}", __name__), name)
