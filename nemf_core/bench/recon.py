"""Reconstruction benchmark (BENCHMARKS.md section 3): encode test clips, decode, measure errors."""

from __future__ import annotations

import numpy as np
import torch

from nemf_core.checkpoint import NeMFModel
from nemf_core.data.dataset import DatasetFolder
from nemf_core.features import ROTATION, integrate_root_velocity, local_features, motion_tensors_from_outputs
from nemf_core.kinematics import positions_from_global_rotations
from nemf_core.rotations import geodesic_distance, sixd_to_matrix
from nemf_core.training.data import iterate_batches, load_clips
from nemf_core.features import local_rotations_from_global


def _geodesic_deg(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return torch.rad2deg(geodesic_distance(a, b, eps=0.0))


def reconstruction_errors(model: NeMFModel, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Per-clip errors (B,) of an encoder-only reconstruction (latent means, no optimization).

    rotation: mean geodesic (deg) of local rotations of non-root joints; position: mean distance (cm) of
    root-relative joint positions; orientation: root orientation geodesic (deg); translation: mean root
    position distance (cm), the GMP's velocity integrated from the true first frame, height direct.
    """
    sk, prior = model.skeleton, model.prior
    parents = sk.parents
    offsets = torch.as_tensor(sk.offsets, dtype=torch.float32)
    mu_l, _, mu_g, _ = prior.encode(batch["local"], batch["root_orientation"])
    rot6, root6 = prior.decode(mu_l, mu_g)
    G_pred = sixd_to_matrix(rot6)
    G_pred = torch.cat([torch.eye(3).expand_as(G_pred[..., :1, :, :]), G_pred[..., 1:, :, :]], dim=-3)
    G_true = sixd_to_matrix(batch["local"][..., ROTATION])
    L_pred, L_true = local_rotations_from_global(G_pred, parents), local_rotations_from_global(G_true, parents)
    P_pred = positions_from_global_rotations(G_pred, offsets, parents)
    out = {
        "rotation_deg": _geodesic_deg(L_pred[..., 1:, :, :], L_true[..., 1:, :, :]).mean(dim=(1, 2)),
        "position_cm": 100 * (P_pred - batch["local"][..., :3]).norm(dim=-1).mean(dim=(1, 2)),
        "orientation_deg": _geodesic_deg(sixd_to_matrix(root6), sixd_to_matrix(batch["root_orientation"])).mean(dim=1),
    }
    if model.gmp is not None:
        local_R, _ = motion_tensors_from_outputs(rot6, root6, batch["root_positions"], parents)
        feats = local_features(local_R, offsets, parents, model.fps)
        g = model.gmp(feats)
        trans = integrate_root_velocity(g["velocity"], g["height"], model.fps, sk.up_axis, batch["root_positions"][:, 0])
        out["translation_cm"] = 100 * (trans - batch["root_positions"]).norm(dim=-1).mean(dim=1)
    return out


def benchmark_reconstruction(model: NeMFModel, dataset: DatasetFolder, split: str = "test", batch_size: int = 32) -> dict[str, float]:
    """Mean of each error over every full clip of a split, and the clip count."""
    if dataset.skeleton.names != model.skeleton.names:
        model.check_skeleton(dataset.skeleton)
    clips = load_clips(dataset, split)
    per: dict[str, list[torch.Tensor]] = {}
    with torch.no_grad():
        for batch in iterate_batches(clips, batch_size, drop_last=False):
            for k, v in reconstruction_errors(model, batch).items():
                per.setdefault(k, []).append(v)
    out = {k: float(torch.cat(v).mean()) for k, v in per.items()}
    out["clips"] = int(clips["local"].shape[0])
    return out
