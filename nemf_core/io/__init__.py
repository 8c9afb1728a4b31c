"""Reading and writing motions: BVH and the project's JSON motion format, chosen by file extension."""

from __future__ import annotations

from pathlib import Path

from nemf_core.io import bvh, json_motion
from nemf_core.motion import Motion

FORMATS = {".bvh": bvh, ".json": json_motion}


def _module_for(path: str | Path):
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        raise ValueError(f"{path}: unknown motion file extension {suffix!r}; use one of {sorted(FORMATS)}")
    return FORMATS[suffix]


def load_motion(path: str | Path, **options) -> Motion:
    """Read a ``.bvh`` or ``.json`` motion; options go to that format's ``load``."""
    return _module_for(path).load(path, **options)


def save_motion(motion: Motion, path: str | Path, **options) -> None:
    """Write a motion as ``.bvh`` or ``.json`` by the path's extension."""
    _module_for(path).save(motion, path, **options)


__all__ = ["FORMATS", "bvh", "json_motion", "load_motion", "save_motion"]
