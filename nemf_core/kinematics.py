"""Forward kinematics and time derivatives, in PyTorch (differentiable, any leading batch dims)."""

from __future__ import annotations

import numpy as np
import torch

from nemf_core.motion import Motion
from nemf_core.rotations import quat_to_matrix, skew_to_vector
from nemf_core.skeleton import Skeleton


def forward_kinematics(
    local_rotmats: torch.Tensor,
    root_positions: torch.Tensor,
    offsets: torch.Tensor,
    parents: tuple[int, ...] | list[int],
) -> tuple[torch.Tensor, torch.Tensor]:
    """Global rotations and positions of every joint.

    local_rotmats: (..., J, 3, 3) parent-relative rotations (the root's is its world rotation).
    root_positions: (..., 3) world position of the root.
    offsets: (J, 3) rest bone translations, or (..., J, 3) per frame; row 0 is ignored.
    parents: J parent indices in depth-first order, -1 for the root.
    Returns (global_rotmats (..., J, 3, 3), global_positions (..., J, 3)), positions in offset units.
    """
    J = local_rotmats.shape[-3]
    if len(parents) != J:
        raise ValueError(f"{len(parents)} parents for {J} joints")
    offsets = offsets.to(local_rotmats)
    rots = [local_rotmats[..., 0, :, :]]
    poss = [root_positions]
    for j in range(1, J):
        p = parents[j]
        rots.append(rots[p] @ local_rotmats[..., j, :, :])
        poss.append(poss[p] + (rots[p] @ offsets[..., j, :, None])[..., 0])
    return torch.stack(rots, dim=-3), torch.stack(poss, dim=-2)


def end_site_positions(
    global_rotmats: torch.Tensor, global_positions: torch.Tensor, skeleton: Skeleton
) -> torch.Tensor:
    """World positions (..., E, 3) of the skeleton's End Sites from FK output (..., J, 3, 3), (..., J, 3)."""
    idx = list(skeleton.end_site_parents)
    ends = torch.as_tensor(skeleton.end_sites).to(global_positions)
    return global_positions[..., idx, :] + (global_rotmats[..., idx, :, :] @ ends[..., None])[..., 0]


def time_derivative(x: torch.Tensor, fps: float, dim: int) -> torch.Tensor:
    """d/dt of samples along ``dim`` at ``fps``: central differences inside, one-sided at both ends.

    Same shape as x; units of x per second. A single frame has derivative zero.
    """
    T = x.shape[dim]
    if T < 2:
        return torch.zeros_like(x)
    x = x.movedim(dim, 0)
    inner = (x[2:] - x[:-2]) * (fps / 2.0)
    first = (x[1:2] - x[0:1]) * fps
    last = (x[-1:] - x[-2:-1]) * fps
    return torch.cat([first, inner, last], dim=0).movedim(0, dim)


def angular_velocity(rotmats: torch.Tensor, fps: float, dim: int) -> torch.Tensor:
    """Angular velocity (rad/s) of rotations (..., 3, 3) sampled along ``dim``, from (dR/dt) R^T.

    The result is expressed in the frame the rotations map into (the parent frame for local rotations).
    ``dim`` counts the axes of ``rotmats`` (so it must not be one of the last two). Returns (..., 3)
    with the two matrix axes replaced by one vector axis.
    """
    if dim < 0:
        dim = rotmats.ndim + dim
    if dim >= rotmats.ndim - 2:
        raise ValueError("dim must index a frame axis, not a matrix axis")
    dR = time_derivative(rotmats, fps, dim)
    return skew_to_vector(dR @ rotmats.transpose(-1, -2))


def motion_global_positions(motion: Motion, include_end_sites: bool = False) -> np.ndarray:
    """World positions (T, J, 3) of every joint (then the End Sites, (T, J + E, 3)), float64 numpy."""
    sk = motion.skeleton
    rot = quat_to_matrix(torch.from_numpy(motion.rotations))
    G, P = forward_kinematics(rot, torch.from_numpy(motion.root_positions), torch.from_numpy(motion.local_offsets()), sk.parents)
    if include_end_sites and sk.end_site_parents:
        P = torch.cat([P, end_site_positions(G, P, sk)], dim=-2)
    return P.numpy()


def positions_from_global_rotations(global_rotmats: torch.Tensor, offsets: torch.Tensor, parents: tuple[int, ...] | list[int]) -> torch.Tensor:
    """Joint positions (..., J, 3) from global rotations (..., J, 3, 3), the root at the origin:
    p[j] = p[parent] + G[parent] @ offset[j]. Offsets (J, 3) in metres."""
    offsets = offsets.to(global_rotmats)
    pos = [global_rotmats.new_zeros(global_rotmats.shape[:-3] + (3,))]
    for j in range(1, len(parents)):
        p = parents[j]
        pos.append(pos[p] + (global_rotmats[..., p, :, :] @ offsets[j, :, None])[..., 0])
    return torch.stack(pos, dim=-2)
