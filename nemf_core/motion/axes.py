"""Up-axis changes of whole motions: Y up and Z up, both right-handed.

A Y-up point ``(x, y, z)`` is the Z-up point ``(x, -z, y)``: a quarter turn about +X (``Y_TO_Z``), so that
Y-up's forward +Z becomes Z-up's -Y (Blender's and 3ds Max's convention) and up stays up. A motion changes
axes by turning every offset, End Site and root position by that matrix ``C`` and conjugating every local
rotation, ``C @ R @ C.T``: world rotations conjugate the same way, and a rest pose (identity rotations)
stays one, so joint names, rotations at rest and bone lengths are unchanged.
"""

from __future__ import annotations

import numpy as np
import torch

from nemf_core.motion.motion import Motion
from nemf_core.motion.skeleton import Skeleton
from nemf_core.rotations import matrix_to_quat, quat_to_matrix

Y_TO_Z = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
"""(3, 3) Y-up coordinates to Z-up coordinates: ``p_zup = Y_TO_Z @ p_yup``."""

UP_AXES = ("y", "z")


def axis_change(src: str, dst: str) -> np.ndarray:
    """(3, 3) rotation taking ``src``-up coordinates to ``dst``-up coordinates ("y" or "z")."""
    for axis in (src, dst):
        if axis not in UP_AXES:
            raise ValueError(f"up axis must be one of {list(UP_AXES)}, got {axis!r}")
    if src == dst:
        return np.eye(3)
    return Y_TO_Z.copy() if src == "y" else Y_TO_Z.T.copy()


def conjugate_quats(quats: np.ndarray, C: np.ndarray) -> np.ndarray:
    """Rotations (..., 4) wxyz written in coordinates turned by ``C`` (3, 3): ``C @ R @ C.T``."""
    R = quat_to_matrix(torch.from_numpy(np.asarray(quats, dtype=np.float64)))
    Ct = torch.from_numpy(np.asarray(C, dtype=np.float64))
    return matrix_to_quat(Ct @ R @ Ct.T).numpy()


def skeleton_to_up_axis(skeleton: Skeleton, up_axis: str) -> Skeleton:
    """The skeleton's offsets and End Sites in ``up_axis`` coordinates (the same rig, turned)."""
    C = axis_change(skeleton.up_axis, up_axis)
    return skeleton.replace(
        offsets=skeleton.offsets @ C.T, end_sites=skeleton.end_sites @ C.T, up_axis=up_axis
    )


def to_up_axis(motion: Motion, up_axis: str) -> Motion:
    """The same motion in ``up_axis`` coordinates: world joint positions turn by :func:`axis_change`,
    local rotations are conjugated, names, units and fps are kept."""
    src = motion.skeleton.up_axis
    if src == up_axis:
        axis_change(src, up_axis)  # validates the name
        return motion
    C = axis_change(src, up_axis)
    translations = None if motion.joint_translations is None else motion.joint_translations @ C.T
    return motion.replace(
        skeleton=skeleton_to_up_axis(motion.skeleton, up_axis),
        rotations=conjugate_quats(motion.rotations, C),
        root_positions=motion.root_positions @ C.T,
        joint_translations=translations,
    )
