"""The fill of partial observations on a model's skeleton: what in-betweening starts from and what the
keyframe encoder reads. Per-joint SLERP of the given rotations and LERP of the given root positions
(``motion.fill``), with the training data's mean pose for joints never given and its mean root height
for a clip whose root is never given."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import torch

from nemf_core.features.channels import ROTATION
from nemf_core.features.representation import local_rotations_from_global
from nemf_core.motion.fill import fill_points, fill_quats
from nemf_core.motion.ops import up_index
from nemf_core.rotations import matrix_to_quat, sixd_to_matrix

if TYPE_CHECKING:
    from nemf_core.model.checkpoint import NeMFModel


def mean_pose(model: NeMFModel) -> np.ndarray:
    """(J, 4) local quaternions of the training data's mean pose (from the normalization statistics of
    the pelvis-frame 6D rotations), the root unrotated: a neutral fill for joints nobody specified."""
    mean = model.normalizer.local_mean[:, ROTATION].double()
    G = sixd_to_matrix(mean)
    G[0] = torch.eye(3, dtype=G.dtype)
    return matrix_to_quat(local_rotations_from_global(G, model.skeleton.parents)).numpy()


def slerp_fill_tensors(
    model: NeMFModel,
    quats: torch.Tensor,
    root: torch.Tensor,
    rotation_mask: torch.Tensor,
    root_mask: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The paper's initialization, batched: per-joint SLERP and root LERP between the observed values.

    quats (B, T, J, 4) local wxyz, root (B, T, 3) metres, valid where rotation_mask (B, T, J) and
    root_mask (B, T) are true. Joints never observed take the training data's mean pose; a clip whose
    root is never observed stands at the origin at the training data's mean root height.
    """
    q = fill_quats(quats, rotation_mask, default=torch.from_numpy(mean_pose(model)))
    p = fill_points(root, root_mask)
    stand = torch.zeros(3, dtype=root.dtype)
    stand[up_index(model.skeleton.up_axis)] = float(model.normalizer.root_height_mean)
    p = torch.where(root_mask.any(-1)[:, None, None], p, stand.expand_as(p))
    return q, p
