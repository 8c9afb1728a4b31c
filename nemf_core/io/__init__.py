"""Reading and writing motions, chosen by file extension: BVH and the project's JSON motion format both
ways, binary glTF (``.glb``) for writing only."""

from __future__ import annotations

from importlib import import_module
from pathlib import Path
from typing import TYPE_CHECKING

from nemf_core.io.formats import check_motion_path, check_output_path

if TYPE_CHECKING:
    from nemf_core.motion.motion import Motion

_MODULES = {".bvh": "bvh", ".json": "json_motion", ".glb": "gltf"}


def _module(suffix: str):
    """The reader/writer module of an extension, imported on first use (``nemf_core.io.formats`` stays
    free of torch, and only a ``.glb`` imports pygltflib)."""
    return import_module(f"nemf_core.io.{_MODULES[suffix]}")


def load_motion(path: str | Path, **options) -> Motion:
    """Read a ``.bvh`` or ``.json`` motion; options go to that format's ``load``. A ``.glb`` (which this
    project writes but does not read) or any other extension raises ``ValueError`` naming the path."""
    if Path(path).suffix.lower() == ".glb":
        raise ValueError(f"{path}: .glb files are written, not read; read a .bvh or .json motion")
    return _module(check_motion_path(path)).load(path, **options)


def save_motion(motion: Motion, path: str | Path, **options) -> None:
    """Write a motion as ``.bvh``, ``.json`` or ``.glb`` by the path's extension; options go to that
    format's ``save``."""
    _module(check_output_path(path)).save(motion, path, **options)


__all__ = ["load_motion", "save_motion"]
