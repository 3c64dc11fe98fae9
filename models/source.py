"""Where the upstream robot description lives: example-robot-data's ``romeo_description``.

The generator reads only the files named by :class:`RomeoSource`; their bytes enter the
cache key (see :mod:`mcwalk.models.cache`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

from mcwalk.errors import ModelError

#: The URDF variant used (31 joints, no fingers, about 40.5 kg).
URDF_FILENAME = "romeo_small.urdf"
SRDF_FILENAME = "romeo_small.srdf"
_PACKAGE_PREFIX = "package://example-robot-data/robots/"


@dataclass(frozen=True)
class RomeoSource:
    """The upstream files of the Romeo description.

    Attributes:
        robots_dir: example-robot-data's ``robots`` directory.
        urdf: Path of ``romeo_small.urdf``.
        srdf: Path of ``romeo_small.srdf`` (holds the ``half_sitting`` state).
        version: Version of the installed example-robot-data distribution.
    """

    robots_dir: Path
    urdf: Path
    srdf: Path
    version: str

    def resolve(self, uri: str) -> Path:
        """Turn a URDF ``package://example-robot-data/robots/...`` URI into a path.

        Raises:
            ModelError: The URI is not of that form or the file does not exist.
        """
        if not uri.startswith(_PACKAGE_PREFIX):
            raise ModelError(f"unexpected mesh URI '{uri}' (expected {_PACKAGE_PREFIX}...)")
        path = self.robots_dir / uri[len(_PACKAGE_PREFIX):]
        if not path.is_file():
            raise ModelError(f"mesh file '{path}' of URI '{uri}' does not exist")
        return path


def romeo_source() -> RomeoSource:
    """Locate Romeo's description in the installed example-robot-data.

    Raises:
        ModelError: example-robot-data is not installed or lacks ``romeo_description``.
    """
    subpath = f"romeo_description/urdf/{URDF_FILENAME}"
    try:
        from example_robot_data.robots_loader import getModelPath
    except ImportError:
        # example-robot-data >= 6 ships the data only (its Python loader moved to
        # example-robot-data-loaders): find the robots folder among the distribution's files.
        robots_dir = _robots_dir_from_distribution(subpath)
    else:
        try:
            robots_dir = Path(getModelPath(subpath)).resolve()
        except OSError as exc:
            raise ModelError(f"example-robot-data has no {subpath}: {exc}") from None
    description = robots_dir / "romeo_description"
    urdf = description / "urdf" / URDF_FILENAME
    srdf = description / "srdf" / SRDF_FILENAME
    for path in (urdf, srdf):
        if not path.is_file():
            raise ModelError(f"missing upstream file '{path}'")
    return RomeoSource(robots_dir=robots_dir, urdf=urdf, srdf=srdf,
                       version=_distribution_version("example-robot-data"))


def _robots_dir_from_distribution(subpath: str) -> Path:
    try:
        files = metadata.files("example-robot-data") or []
    except metadata.PackageNotFoundError:
        raise ModelError("example-robot-data is not installed") from None
    for entry in files:
        text = str(entry).replace("\\", "/")
        if text.endswith(f"robots/{subpath}"):
            path = Path(str(entry.locate())).resolve()
            return path.parents[len(Path(subpath).parts) - 1]
    raise ModelError(f"example-robot-data has no {subpath}")


def _distribution_version(name: str) -> str:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return "unknown"


def safe_name(text: str) -> str:
    """A file-name-safe version of ``text`` (letters, digits, ``_``, ``-``)."""
    return re.sub(r"[^A-Za-z0-9_-]+", "_", text)
