"""Training throughput: clips per second of a full optimizer step, per config and precision."""

from __future__ import annotations

import statistics
import time
from dataclasses import replace

import numpy as np
import torch

from nemf_core.data.dataset import DatasetFolder
from nemf_core.model.checkpoint import build_networks
from nemf_core.model.config import TrainConfig, model_config
from nemf_core.training.data import load_clips
from nemf_core.training.trainer import Run, _Step, _weighted_total, training_optimizer


def measure_training_speed(
    dataset: DatasetFolder, config: str, kind: str, bf16: bool, steps: int = 5, batch_size: int = 16
) -> dict:
    """Median seconds per training step (forward, losses, backward, the trainer's Adam) on real
    training clips."""
    torch.manual_seed(0)
    cfg = model_config(config)
    _, prior, gmp = build_networks(cfg, dataset.skeleton, dataset.profile, dataset.stats)
    module = prior if kind == "prior" else gmp
    tcfg = replace(TrainConfig(), bf16=bf16)
    step = _Step(Run(kind, dataset.path, dataset.path, cfg, tcfg), dataset, module)
    opt = training_optimizer(module, tcfg)
    clips = load_clips(dataset, "train")
    batch = {k: v[:batch_size] for k, v in clips.items()}
    times = []
    for i in range(steps + 1):
        t0 = time.perf_counter()
        loss = _weighted_total(kind, step.terms(batch, sample=True), tcfg)
        opt.zero_grad()
        loss.backward()
        opt.step()
        if i:  # the first step warms up kernels and allocations
            times.append(time.perf_counter() - t0)
    sec = statistics.median(times)
    params = sum(p.numel() for p in module.parameters())
    return {
        "config": config,
        "network": kind,
        "precision": "bf16" if bf16 else "fp32",
        "params_M": params / 1e6,
        "s_per_step": sec,
        "clips_per_s": batch_size / sec,
        "spread": float(np.ptp(times) / sec),
    }
