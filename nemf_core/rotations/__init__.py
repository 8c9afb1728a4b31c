"""Rotation conversions in PyTorch, with the conventions pinned once for the whole project.

Conventions (tested in ``tests/rotations``):

- Rotation matrices act on column vectors: ``v_parent = R @ v_child``. Shape ``(..., 3, 3)``.
- Quaternions are unit quaternions in **wxyz** order (scalar first). Shape ``(..., 4)``.
- 6D is the **first two rows** of the rotation matrix, concatenated: ``[R[0, :], R[1, :]]``.
  Shape ``(..., 6)``. Gram-Schmidt on the rows maps any 6D vector back to a rotation.
- Euler angles are intrinsic, in the order the BVH ``CHANNELS`` line lists them: order ``"ZXY"`` with
  angles ``(a, b, c)`` means ``R = Rz(a) @ Rx(b) @ Ry(c)``. Shape ``(..., 3)``, degrees or radians as asked.
- Angular velocities and axis-angle vectors are in radians (per second for velocities).

Every function accepts any leading batch dimensions and keeps dtype and device.
"""

from nemf_core.rotations.euler import euler_to_matrix, matrix_to_euler
from nemf_core.rotations.quaternion import (
    matrix_to_quat,
    quat_conjugate,
    quat_make_continuous,
    quat_multiply,
    quat_normalize,
    quat_slerp,
    quat_to_matrix,
)
from nemf_core.rotations.sixd import matrix_to_sixd, sixd_to_matrix
from nemf_core.rotations.vectors import (
    axis_angle_to_matrix,
    geodesic_distance,
    matrix_to_axis_angle,
    skew_to_vector,
)

__all__ = [
    "axis_angle_to_matrix",
    "euler_to_matrix",
    "geodesic_distance",
    "matrix_to_axis_angle",
    "matrix_to_euler",
    "matrix_to_quat",
    "matrix_to_sixd",
    "quat_conjugate",
    "quat_make_continuous",
    "quat_multiply",
    "quat_normalize",
    "quat_slerp",
    "quat_to_matrix",
    "sixd_to_matrix",
    "skew_to_vector",
]
