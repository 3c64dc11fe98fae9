"""Provenance of a run log: package versions, git revision, attachment media types."""

from __future__ import annotations

import datetime as _dt
import platform
import subprocess
from collections.abc import Mapping
from importlib import metadata as _metadata
from pathlib import Path

VERSIONED_DISTRIBUTIONS = (
    "mcwalk", "numpy", "scipy", "mujoco", "pin", "mink", "osqp", "clarabel", "daqp",
    "mcap", "foxglove-sdk",
)
"""Distributions whose versions go into the ``mcwalk`` metadata record."""

_MEDIA_TYPES = {
    ".xml": "application/xml", ".toml": "application/toml", ".json": "application/json",
    ".stl": "model/stl", ".obj": "model/obj", ".png": "image/png", ".urdf": "application/xml",
}


def media_type(name: str) -> str:
    """The MIME type of an attachment, from its file name."""
    return _MEDIA_TYPES.get(Path(name).suffix.lower(), "application/octet-stream")


def git_revision(directory: Path | None = None) -> str:
    """The git commit of the source tree, with ``-dirty`` if it has uncommitted changes.

    Args:
        directory: A directory inside the checkout (default: this package's).

    Returns:
        The revision, or ``unknown`` outside a git checkout or without git.
    """
    where = directory or Path(__file__).resolve().parent
    try:
        rev = subprocess.run(["git", "-C", str(where), "rev-parse", "HEAD"],
                             capture_output=True, text=True, timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(where), "status", "--porcelain",
                                "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5, check=True).stdout
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return f"{rev}-dirty" if dirty.strip() else rev


def provenance(passed: Mapping[str, str]) -> dict[str, str]:
    """The ``mcwalk`` metadata record: computed provenance, overridden by ``passed``.

    Args:
        passed: What the caller knows (scenario, planner, seed, horizon, rates, ...).
            Values are converted with ``str``.

    Returns:
        ``version.<distribution>`` for each of :data:`VERSIONED_DISTRIBUTIONS` that is
        installed, ``python``, ``git_revision``, ``created_utc``, then ``passed``.
    """
    record: dict[str, str] = {}
    for dist in VERSIONED_DISTRIBUTIONS:
        try:
            record[f"version.{dist}"] = _metadata.version(dist)
        except _metadata.PackageNotFoundError:
            continue
    record["python"] = platform.python_version()
    record["git_revision"] = git_revision()
    record["created_utc"] = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    record.update({str(k): str(v) for k, v in passed.items()})
    return record
