"""What the readers and writers accept, without importing them (the command line checks paths with it).

``MOTION_SUFFIXES``: file extensions of motion files that are read (and written); ``OUTPUT_SUFFIXES``: those
that are written, binary glTF (``.glb``, writing only) included. ``ROTATION_FORMATS``: the rotation formats of the
JSON motion and keyframe documents, each with the shape of one joint's rotation. ``MAX_ABS_VALUE`` and
``FPS_RANGE``: the numbers every reader (BVH, JSON motion, keyframes) accepts; ``MAX_END_SITES``: the End
Sites a skeleton may have; ``MAX_RIG_MAP_ENTRIES``: the entries of a rig map (a file, or a request's
``rig``). The joint limit is the skeleton's (``nemf_core.motion.skeleton.MAX_JOINTS``, 1,024).
"""

from __future__ import annotations

from pathlib import Path

MOTION_SUFFIXES = (".bvh", ".json")
OUTPUT_SUFFIXES = (".bvh", ".json", ".glb")
ROTATION_FORMATS = {"quat_wxyz": (4,), "quat_xyzw": (4,), "matrix": (3, 3), "6d": (6,), "euler": (3,)}
MAX_ABS_VALUE = 1e7
"""Largest magnitude of any number in a motion (10 km in millimetres, ten million degrees): beyond it a
value is a mistake, its square would overflow float32 in the networks, and an Euler angle of 1e300
degrees turns into NaN on the way to a rotation matrix."""
FPS_RANGE = (0.5, 1000.0)
"""Frame rates a motion may have, inclusive (a BVH Frame Time of 0.001 to 2 seconds)."""
MAX_END_SITES = 1024
"""End Sites a skeleton may have (BVH ``End Site`` blocks, a JSON skeleton block's ``end_sites``): as many
as it may have joints (``MAX_JOINTS``), since exporters write one on each leaf joint. Beyond it a file is
refused at the first End Site over the limit; 100,000 of them were once read and carried into every
result and glTF file."""
MAX_RIG_MAP_ENTRIES = 1024
"""Entries of a rig map (model joint -> user joint): one per model joint at most, and a skeleton has at most
``MAX_JOINTS`` joints; a larger map is refused by its size, before any entry is looked at."""


def check_motion_path(path: str | Path) -> str:
    """The lower-case extension of a motion file path; ``ValueError`` naming it if it is not one of
    ``MOTION_SUFFIXES``."""
    suffix = Path(path).suffix.lower()
    if suffix not in MOTION_SUFFIXES:
        raise ValueError(
            f"{path}: unknown motion file extension {suffix!r}; use one of {list(MOTION_SUFFIXES)}"
        )
    return suffix


def check_output_path(path: str | Path) -> str:
    """The lower-case extension of a path to write a motion to; ``ValueError`` naming it if it is not one
    of ``OUTPUT_SUFFIXES``."""
    suffix = Path(path).suffix.lower()
    if suffix not in OUTPUT_SUFFIXES:
        raise ValueError(
            f"{path}: unknown motion file extension {suffix!r}; use one of {list(OUTPUT_SUFFIXES)}"
        )
    return suffix
