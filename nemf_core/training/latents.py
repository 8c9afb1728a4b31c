"""Fitting the latent Gaussian that sampling draws from (``model.latent_prior``) to a dataset's clips."""

from __future__ import annotations

from pathlib import Path

import torch
from safetensors.torch import load_file

from nemf_core.data.dataset import DatasetFolder
from nemf_core.model.checkpoint import NeMFModel, load_checkpoint, read_metadata, write_safetensors
from nemf_core.model.latent_prior import DEFAULT_BANDWIDTH, LatentGaussian
from nemf_core.training.data import load_clips


def encode_clips(
    model: NeMFModel, clips: dict[str, torch.Tensor], batch: int = 64
) -> tuple[torch.Tensor, ...]:
    """Posterior means (z_l (N, Zl), z_g (N, Zg)) of clips as ``training.data.load_clips`` gives them."""
    out_l, out_g = [], []
    n = clips["local"].shape[0]
    with torch.no_grad():
        for s in range(0, n, batch):
            part = {k: v[s : s + batch] for k, v in clips.items()}
            mu_l, _, mu_g, _ = model.prior.encode(
                part["local"], part["root_orientation"], part["root_velocity"], part["root_height"]
            )
            out_l.append(mu_l)
            out_g.append(mu_g)
    return torch.cat(out_l), torch.cat(out_g)


def add_latent_prior(
    checkpoint: str | Path,
    data: str | Path,
    out: str | Path,
    mirror: bool = False,
    centres: bool = True,
    bandwidth: float = DEFAULT_BANDWIDTH,
) -> dict:
    """Write ``out``: ``checkpoint`` with a latent prior fitted to the encodings of the dataset's
    training clips (and their mirror images with ``mirror``): the Gaussian of their mean and covariance,
    with ``centres`` the encodings too, for the kernel density of ``bandwidth``
    (``model.latent_prior``). Returns what was fitted: clip count, centres, bandwidth and the mean
    per-dimension standard deviations of z_l and z_g (those of N(0, I) are 1)."""
    model = load_checkpoint(checkpoint, parts=("prior",))
    dataset = DatasetFolder(data)
    model.check_skeleton(dataset.skeleton)
    z_l, z_g = encode_clips(model, load_clips(dataset, "train", mirror=mirror))
    gauss = LatentGaussian.fit(z_l, z_g, centres=centres, bandwidth=bandwidth)
    tensors = {k: v for k, v in load_file(str(checkpoint)).items() if not k.startswith("latent_prior.")}
    tensors.update({f"latent_prior.{k}": _stored(k, v) for k, v in gauss.state_dict().items()})
    meta = read_metadata(checkpoint)
    fitted = {
        "clips": int(z_l.shape[0]),
        "mirror": mirror,
        "centres": gauss.centres,
        "bandwidth": bandwidth if centres else None,
        "dataset": str(dataset.path.resolve()),
        "z_local_std": float(z_l.std(0).mean()),
        "z_global_std": float(z_g.std(0).mean()),
    }
    meta["parts"] = [p for p in meta["parts"] if p != "latent_prior"] + ["latent_prior"]
    meta["latent_prior"] = fitted
    write_safetensors(out, tensors, meta)
    return fitted


def _stored(name: str, value: torch.Tensor) -> torch.Tensor:
    """A latent prior's tensor as written: the centres as float16 (half the size; encodings spread about
    0.4 per dimension, so float16's relative 1e-3 is far below the kernel's noise), the rest float32."""
    return (value.half() if name.endswith("_centres") else value).contiguous()


__all__ = ["add_latent_prior", "encode_clips"]
