"""Test-time optimization speed: seconds per iteration at batch 1 and one clip (BENCHMARKS.md section 6).

"decoder" times the field and the pose terms only; "with GMP" adds the global motion predictor and the
translation term, as every task's energy does. Paper-sized networks are timed with random weights (speed
does not depend on training).
"""

from __future__ import annotations

import statistics
import time

import torch

from nemf_core.checkpoint import NeMFModel, build_networks
from nemf_core.model.config import ModelConfig
from nemf_core.optimization import Targets, TTOConfig
from nemf_core.optimization.engine import energy
from nemf_core.rotations import geodesic_distance, sixd_to_matrix
from nemf_core.synthesis import decode_tensors, sample_latents


def model_with_config(base: NeMFModel, config: ModelConfig) -> NeMFModel:
    """Networks of ``config`` on ``base``'s skeleton and statistics (random weights), frozen."""
    stats = {k: v.numpy() for k, v in base.normalizer.state_dict().items()}
    normalizer, prior, gmp = build_networks(config, base.skeleton, base.profile, stats)
    for m in (prior, gmp):
        m.eval().requires_grad_(False)
    return NeMFModel(config, base.skeleton, base.profile, normalizer, prior, gmp, base.metadata)


def _decoder_energy(model: NeMFModel, z_l, z_g, targets: Targets, bf16: bool) -> torch.Tensor:
    offsets = torch.as_tensor(model.skeleton.offsets, dtype=torch.float32)
    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
        rot6, root6 = model.prior.decode(z_l, z_g)
    G = sixd_to_matrix(rot6.float())
    G_t, _ = targets.pelvis_frame(offsets, model.skeleton.parents)
    return geodesic_distance(G[..., 1:, :, :], G_t[..., 1:, :, :]).mean() + geodesic_distance(
        sixd_to_matrix(root6.float()), targets.local_rotmats[..., 0, :, :]).mean()


def seconds_per_iteration(model: NeMFModel, with_gmp: bool, bf16: bool, iterations: int = 10) -> float:
    """Median seconds of one Adam iteration (energy, backward, step) on latents of batch 1."""
    z_l, z_g = sample_latents(model, 2, seed=0)
    with torch.no_grad():
        R, root = decode_tensors(model, z_l[:1], z_g[:1])
    targets = Targets.full(R, root)
    zl, zg = z_l[1:].clone().requires_grad_(True), z_g[1:].clone().requires_grad_(True)
    opt = torch.optim.Adam([zl, zg], lr=0.1)
    cfg = TTOConfig(bf16=bf16)
    times = []
    for i in range(iterations + 1):
        t0 = time.perf_counter()
        loss = energy(model, zl, zg, targets, cfg) if with_gmp else _decoder_energy(model, zl, zg, targets, bf16)
        opt.zero_grad()
        loss.backward()
        opt.step()
        if i:
            times.append(time.perf_counter() - t0)
    return statistics.median(times)


__all__ = ["model_with_config", "seconds_per_iteration"]
