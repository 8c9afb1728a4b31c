"""Training clips in memory, and batches over them (sharded across ranks for distributed training)."""

from __future__ import annotations

import numpy as np
import torch

from nemf_core.data.dataset import DatasetFolder
from nemf_core.features.channels import ROTATION
from nemf_core.features.representation import compute_features
from nemf_core.motion.mirror import Mirror
from nemf_core.motion.ops import face_forward_tensors
from nemf_core.rotations import quat_to_matrix, sixd_to_matrix

BATCH_KEYS = ("local", "root_orientation", "root_velocity", "root_height", "contacts", "root_positions")


def load_clips(dataset: DatasetFolder, split: str, mirror: bool = False) -> dict[str, torch.Tensor]:
    """All full clips of a split as float32 tensors (N, L, ...); with ``mirror``, followed by their
    left/right mirror images (2N clips, see :func:`mirrored_clips`)."""
    clips = dataset.clips(split)
    out = {k: torch.from_numpy(np.array(clips[k], dtype=np.float32)) for k in BATCH_KEYS}
    if mirror:
        extra = mirrored_clips(dataset, clips)
        out = {k: torch.cat([v, extra[k]]) for k, v in out.items()}
    return out


def mirrored_clips(
    dataset: DatasetFolder, clips: dict[str, np.ndarray], chunk: int = 64
) -> dict[str, torch.Tensor]:
    """The mirror image of every clip (``motion.mirror``; joint pairs by name), turned to face forward at
    its first frame like the originals, with its features and contacts computed again: BATCH_KEYS, each
    (N, L, ...) float32."""
    skeleton, profile = dataset.skeleton, dataset.profile
    mean = sixd_to_matrix(torch.from_numpy(dataset.stats["local_mean"][:, ROTATION]).double()).numpy()
    mirror = Mirror(skeleton, profile.root_forward, mean)
    fwd = torch.tensor(profile.root_forward, dtype=torch.float64)
    parts: dict[str, list[torch.Tensor]] = {k: [] for k in BATCH_KEYS}
    n = clips["rotations"].shape[0]
    for s in range(0, n, chunk):
        R = quat_to_matrix(torch.from_numpy(np.array(clips["rotations"][s : s + chunk], dtype=np.float64)))
        p = torch.from_numpy(np.array(clips["root_positions"][s : s + chunk], dtype=np.float64))
        R, p = mirror(R, p)
        root_R, p, _, _ = face_forward_tensors(R[:, :, 0], p, fwd, skeleton.up_axis)
        R = torch.cat([root_R[:, :, None], R[:, :, 1:]], dim=2)
        feats = compute_features(R, p, skeleton, profile, dataset.fps).as_dict()
        feats["root_positions"] = p
        for k in BATCH_KEYS:
            parts[k].append(feats[k].float())
    return {k: torch.cat(v) for k, v in parts.items()}


def iterate_batches(
    clips: dict[str, torch.Tensor],
    batch_size: int,
    generator: torch.Generator | None = None,
    rank: int = 0,
    world_size: int = 1,
    drop_last: bool = True,
):
    """Yield dicts of (B, L, ...) tensors; shuffled when a generator is given. Every rank sees the same
    permutation and takes every ``world_size``-th batch, so ranks step in lockstep."""
    n = next(iter(clips.values())).shape[0]
    order = torch.randperm(n, generator=generator) if generator is not None else torch.arange(n)
    starts = range(0, n - batch_size + 1 if drop_last else n, batch_size)
    starts = list(starts)[: len(starts) - len(starts) % world_size] if world_size > 1 else list(starts)
    for k, s in enumerate(starts):
        if k % world_size == rank:
            idx = order[s : s + batch_size]
            yield {key: v[idx] for key, v in clips.items()}
