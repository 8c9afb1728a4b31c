"""Sampling: new motions from the prior, latents drawn and decoded.

Latents come from the checkpoint's latent prior (``model.latent_prior``: the kernel density around the
training clips' encodings where it stores them, else the Gaussian of their mean and covariance) where it
has one, else from N(0, I) as in the paper; ``standard=True`` asks for N(0, I) anyway. All are the same
seeded standard normal draws, mapped or not (the kernel density's picks are drawn after them)."""

from __future__ import annotations

import torch

from nemf_core.model.checkpoint import NeMFModel
from nemf_core.model.decoding import decode_motions
from nemf_core.motion.motion import Motion
from nemf_core.motion.skeleton import Skeleton
from nemf_core.optimization.stopping import ShouldStop, checked, stepper, stop_point
from nemf_core.tasks.rigs import Rig, binding


def sample_latents(
    model: NeMFModel, count: int, seed: int, standard: bool = False
) -> tuple[torch.Tensor, torch.Tensor]:
    """z_l (count, Zl) and z_g (count, Zg) with a seeded generator: from the model's latent prior
    where it has one and ``standard`` is False, else from N(0, I)."""
    gen = torch.Generator().manual_seed(seed)
    cfg = model.config
    eps = torch.randn(count, cfg.z_local, generator=gen), torch.randn(count, cfg.z_global, generator=gen)
    prior = model.latent_prior
    if standard or prior is None:
        return eps
    picks = torch.randint(0, prior.centres, (count,), generator=gen) if prior.centres else None
    with torch.no_grad():
        return prior.draw(*eps, picks)


def sample_motions(
    model: NeMFModel,
    count: int,
    seed: int = 0,
    fps: float | None = None,
    standard: bool = False,
    skeleton: Skeleton | None = None,
    rig: Rig = "auto",
    should_stop: ShouldStop | None = None,
) -> list[Motion]:
    """``count`` new motions from the prior (:func:`sample_latents`), with translation from the GMP, at
    ``fps`` (default: the model's rate), on the model's skeleton or, given a target ``skeleton``, on
    that rig (mapped by ``rig``, ``tasks.rigs``; joints the model does not drive stay at rest).
    ``should_stop`` is checked after the decoding and before each motion's retargeting: TaskStopped
    once it says stop (``optimization.stopping``)."""
    motions = decode_motions(model, *sample_latents(model, count, seed, standard), fps=fps)
    stop_point(should_stop, "decoding")
    if skeleton is None:
        return motions
    bound = binding(model, skeleton, rig)
    step = stepper(should_stop, "retargeting")  # between the joints of the target rig
    return [bound.from_model(m, step=step) for m in checked(motions, should_stop, "retargeting")]
