"""The cache of generated robot files, keyed by the hash of everything that shapes them.

Layout: ``<root>/<hash>/romeo_<variant>.xml`` and ``<root>/<hash>/assets/*.stl``, where
``<root>`` is ``$MCWALK_CACHE/models`` if ``MCWALK_CACHE`` is set, else
``~/.cache/mcwalk/models``. The hash covers the generator's code (the modules listed in
:data:`GENERATOR_MODULES`), :data:`CODE_VERSION`, the upstream URDF, SRDF and meshes, and
the trimesh version; a missing or incomplete directory is (re)built, atomically.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

from mcwalk.errors import ModelError

from .romeo import build_robot_mjcf, convert_meshes, write_mjcf
from .source import RomeoSource, romeo_source, safe_name
from .urdf import read_urdf
from .variants import VARIANTS, get_variant

#: Bump to force a rebuild when the output changes for a reason the hash cannot see.
CODE_VERSION = "1"
#: Modules whose source text enters the hash.
GENERATOR_MODULES = ("constants.py", "meshes.py", "romeo.py", "source.py", "urdf.py",
                     "variants.py", "cache.py")
ASSETS_DIR = "assets"
_COMPLETE = "manifest.json"


def cache_root() -> Path:
    """The directory holding one sub-directory per generated model version."""
    base = os.environ.get("MCWALK_CACHE")
    root = Path(base).expanduser() if base else Path.home() / ".cache" / "mcwalk"
    return root / "models"


def content_hash(source: RomeoSource) -> str:
    """Hash (hex, 16 characters) of the generator's inputs and code."""
    digest = hashlib.sha256()
    def feed(label: str, data: bytes) -> None:
        digest.update(f"{label}:{len(data)}:".encode())
        digest.update(data)
    feed("code_version", CODE_VERSION.encode())
    feed("trimesh", metadata.version("trimesh").encode())
    here = Path(__file__).parent
    for module in GENERATOR_MODULES:
        feed(module, (here / module).read_bytes())
    feed("urdf", source.urdf.read_bytes())
    feed("srdf", source.srdf.read_bytes())
    urdf = read_urdf(source.urdf)
    uris = sorted({u for link in urdf.links.values()
                   for u in (link.visual_mesh, link.collision_mesh) if u})
    for uri in uris:
        feed(uri, source.resolve(uri).read_bytes())
    return digest.hexdigest()[:16]


@dataclass(frozen=True)
class RobotFiles:
    """The generated files of one model version.

    Attributes:
        directory: The version's directory.
        content_hash: Its hash.
    """

    directory: Path
    content_hash: str

    @property
    def assets_dir(self) -> Path:
        """Directory of the STL meshes."""
        return self.directory / ASSETS_DIR

    def mjcf(self, variant: str | None = None) -> Path:
        """Path of the robot MJCF of a variant (``None``: ``default``).

        Raises:
            UnknownNameError: No such variant.
        """
        return self.directory / f"romeo_{safe_name(get_variant(variant).name)}.xml"


def generate(out_dir: Path, source: RomeoSource) -> None:
    """Generate the assets and every variant's MJCF into ``out_dir`` (which must exist)."""
    urdf = read_urdf(source.urdf)
    assets = convert_meshes(urdf, source, out_dir / ASSETS_DIR)
    for name, variant in VARIANTS.items():
        root = build_robot_mjcf(urdf, source.srdf, assets, variant, meshdir=ASSETS_DIR)
        write_mjcf(root, out_dir / f"romeo_{safe_name(name)}.xml")


def ensure_robot(force: bool = False) -> RobotFiles:
    """The generated robot files, built first if missing or stale.

    Args:
        force: Rebuild even if the cache holds this version.

    Raises:
        ModelError: The upstream files are missing or the generation fails.
    """
    source = romeo_source()
    key = content_hash(source)
    files = RobotFiles(directory=cache_root() / key, content_hash=key)
    if (files.directory / _COMPLETE).is_file() and not force:
        return files
    files.directory.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{key}-", dir=files.directory.parent))
    try:
        generate(staging, source)
        manifest = {"content_hash": key, "code_version": CODE_VERSION,
                    "example_robot_data": source.version, "urdf": str(source.urdf),
                    "variants": sorted(VARIANTS)}
        (staging / _COMPLETE).write_text(json.dumps(manifest, indent=2) + "\n")
        if (files.directory / _COMPLETE).is_file() and not force:
            return files  # a concurrent build finished first: never delete what it may read
        if files.directory.exists():
            shutil.rmtree(files.directory)
        try:
            staging.rename(files.directory)
        except OSError as exc:  # a concurrent build finished first: keep its result
            if not (files.directory / _COMPLETE).is_file():
                raise ModelError(f"cannot write the model cache '{files.directory}': {exc}") \
                    from exc
    finally:
        if staging.exists():
            shutil.rmtree(staging, ignore_errors=True)
    return files
