"""Training clips in memory, and batches over them (sharded across ranks for distributed training)."""

from __future__ import annotations

import numpy as np
import torch

from nemf_core.data.dataset import DatasetFolder

BATCH_KEYS = ("local", "root_orientation", "root_velocity", "root_height", "contacts", "root_positions")


def load_clips(dataset: DatasetFolder, split: str) -> dict[str, torch.Tensor]:
    """All full clips of a split as float32 tensors (N, L, ...)."""
    clips = dataset.clips(split)
    return {k: torch.from_numpy(np.array(clips[k], dtype=np.float32)) for k in BATCH_KEYS}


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
