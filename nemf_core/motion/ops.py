"""Operations on whole motions: dropping a static root, resampling, turning to face forward."""

from __future__ import annotations

import numpy as np
import torch

from nemf_core.motion.motion import Motion
from nemf_core.motion.skeleton import FOLD_TOLERANCE
from nemf_core.rotations import matrix_to_quat, quat_multiply, quat_slerp, quat_to_matrix


def drop_root(motion: Motion) -> Motion:
    """Remove the root joint, folding its transform into its only child, which becomes the root.

    World joint positions of the remaining joints are unchanged. Raises ValueError if the root has
    other than one child.
    """
    sk = motion.skeleton
    kids = sk.children(0)
    if len(kids) != 1:
        raise ValueError(f"root {sk.names[0]!r} has {len(kids)} children; can only drop a root with one")
    c = kids[0]
    offsets = motion.local_offsets()
    child_t = offsets[:, c] if offsets.ndim == 3 else np.broadcast_to(offsets[c], (motion.num_frames, 3))
    R0 = quat_to_matrix(torch.from_numpy(motion.rotations[:, 0])).numpy()
    root_positions = motion.root_positions + np.einsum("tij,tj->ti", R0, child_t)
    rotations = motion.rotations[:, 1:].copy()
    rotations[:, c - 1] = quat_multiply(
        torch.from_numpy(motion.rotations[:, 0]), torch.from_numpy(motion.rotations[:, c])
    ).numpy()
    keep = [i for i, p in enumerate(sk.end_site_parents) if p != 0]
    new_offsets = sk.offsets[1:].copy()
    new_offsets[c - 1] = child_t[0] if len(child_t) else sk.offsets[c]
    skeleton = sk.replace(
        names=sk.names[1:],
        parents=tuple(p - 1 if p > 0 else -1 for p in sk.parents[1:]),
        offsets=new_offsets,
        end_site_parents=tuple(sk.end_site_parents[i] - 1 for i in keep),
        end_sites=sk.end_sites[keep],
        euler_orders=sk.euler_orders[1:],
    )
    translations = None
    if motion.joint_translations is not None:
        rest = motion.joint_translations[:, 1:]
        if np.abs(rest[:, 1:] - skeleton.offsets[1:]).max(initial=0.0) > FOLD_TOLERANCE:
            translations = rest
    return Motion(skeleton, rotations, root_positions, motion.fps, translations)


def is_static_root(motion: Motion) -> bool:
    """A root that never moves or turns, with one child: a placeholder joint like ``joint_Root``."""
    if len(motion.skeleton.children(0)) != 1 or motion.num_frames == 0:
        return False
    still = np.ptp(motion.root_positions, axis=0).max() < 1e-9
    unrotated = np.abs(np.abs(motion.rotations[:, 0, 0]) - 1.0).max() < 1e-9
    return bool(still and unrotated)


def resampled_frames(num_frames: int, src_fps: float, fps: float) -> int:
    """How many frames ``resample`` gives a motion of ``num_frames`` at ``src_fps`` sampled at ``fps``."""
    if abs(fps - src_fps) < 1e-9 * fps or num_frames < 2:
        return num_frames
    return int(np.floor((num_frames - 1) / src_fps * fps + 1e-6)) + 1


def resample(motion: Motion, fps: float) -> Motion:
    """The motion sampled at ``fps``: SLERP of rotations, linear root positions, frames at k / fps.

    The new clip covers the old one's span [0, (T - 1) / fps_old]; no frame is extrapolated.
    """
    if abs(fps - motion.fps) < 1e-9 * fps or motion.num_frames < 2:
        return motion.replace(fps=fps) if motion.num_frames < 2 else motion
    n = resampled_frames(motion.num_frames, motion.fps, fps)
    src = np.arange(n) * (motion.fps / fps)
    i0 = np.minimum(np.floor(src).astype(int), motion.num_frames - 2)
    w = src - i0
    q = torch.from_numpy(motion.rotations)
    w_t = torch.from_numpy(w)[:, None]
    rotations = quat_slerp(q[i0], q[i0 + 1], w_t).numpy()

    def lerp(a: np.ndarray) -> np.ndarray:
        ww = w.reshape(-1, *([1] * (a.ndim - 1)))
        return a[i0] * (1 - ww) + a[i0 + 1] * ww

    trans = None if motion.joint_translations is None else lerp(motion.joint_translations)
    return motion.replace(
        rotations=rotations, root_positions=lerp(motion.root_positions), fps=fps, joint_translations=trans
    )


def up_index(up_axis: str) -> int:
    """Coordinate index of the up axis ("y" -> 1, "z" -> 2)."""
    return {"y": 1, "z": 2}[up_axis]


def heading_angles(root_rotmats: torch.Tensor, root_forward: torch.Tensor, up_axis: str) -> torch.Tensor:
    """Yaw (...,) in radians of the root's forward direction about the up axis.

    root_rotmats: (..., 3, 3) world rotations of the root; root_forward: (3,) the root-local axis that
    points forward. Zero yaw means facing the reference axis (+z for y-up, +y for z-up); positive
    yaw turns counter-clockwise seen from above.
    """
    f = root_rotmats @ root_forward.to(root_rotmats)
    if up_axis == "y":
        return torch.atan2(f[..., 0], f[..., 2])
    return torch.atan2(-f[..., 0], f[..., 1])


def yaw_matrix(angle: torch.Tensor, up_axis: str) -> torch.Tensor:
    """Rotations (..., 3, 3) by ``angle`` (...,) radians about the up axis (counter-clockwise from above)."""
    c, s = torch.cos(angle), torch.sin(angle)
    o, z = torch.ones_like(c), torch.zeros_like(c)
    if up_axis == "y":
        rows = [[c, z, s], [z, o, z], [-s, z, c]]
    else:
        rows = [[c, -s, z], [s, c, z], [z, z, o]]
    return torch.stack([torch.stack(r, dim=-1) for r in rows], dim=-2)


def face_forward_tensors(
    root_rotmats: torch.Tensor,
    root_positions: torch.Tensor,
    root_forward: torch.Tensor,
    up_axis: str,
    frame: int = 0,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Turn and move clips so that at ``frame`` the root faces the reference axis above the origin.

    root_rotmats: (..., T, 3, 3) world root rotations; root_positions: (..., T, 3).
    Returns (root_rotmats', root_positions', R (..., 3, 3), shift (..., 3)) with
    ``canonical = R @ (world + shift)``; the shift is horizontal, so heights are kept.
    """
    up = up_index(up_axis)
    yaw = heading_angles(root_rotmats[..., frame, :, :], root_forward, up_axis)
    R = yaw_matrix(-yaw, up_axis)
    shift = -root_positions[..., frame, :].clone()
    shift[..., up] = 0.0
    new_rot = R[..., None, :, :] @ root_rotmats
    new_pos = ((root_positions + shift[..., None, :])[..., None, :] @ R[..., None, :, :].transpose(-1, -2))[
        ..., 0, :
    ]
    return new_rot, new_pos, R, shift


def face_forward(
    motion: Motion, root_forward: np.ndarray, frame: int = 0
) -> tuple[Motion, np.ndarray, np.ndarray]:
    """The motion turned and moved so that at ``frame`` the root faces the reference axis above the origin.

    Returns (canonical motion, R (3, 3), shift (3,)) with ``canonical_world = R @ (world + shift)``.
    """
    fwd = torch.as_tensor(np.asarray(root_forward, dtype=np.float64))
    R_root = quat_to_matrix(torch.from_numpy(motion.rotations[:, 0]))
    new_rot, new_pos, R, shift = face_forward_tensors(
        R_root, torch.from_numpy(motion.root_positions), fwd, motion.skeleton.up_axis, frame
    )
    rotations = motion.rotations.copy()
    rotations[:, 0] = matrix_to_quat(new_rot).numpy()
    return motion.replace(rotations=rotations, root_positions=new_pos.numpy()), R.numpy(), shift.numpy()
