"""Reconstruction benchmark (docs/benchmarks.md section 3): encode test clips, decode, measure errors."""

from __future__ import annotations

import torch

from nemf_core.data.dataset import DatasetFolder
from nemf_core.features.channels import POSITION, ROTATION
from nemf_core.features.representation import (
    integrate_root_velocity,
    local_features,
    local_rotations_from_global,
    motion_tensors_from_outputs,
)
from nemf_core.model.checkpoint import NeMFModel
from nemf_core.motion.kinematics import positions_from_global_rotations
from nemf_core.rotations import geodesic_distance, sixd_to_matrix
from nemf_core.training.data import iterate_batches, load_clips


def _geodesic_deg(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return torch.rad2deg(geodesic_distance(a, b, eps=0.0))


def true_motion(model: NeMFModel, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
    """Local rotations (B, T, J, 3, 3) and root positions (B, T, 3) of clips, from their features."""
    local_R, root = motion_tensors_from_outputs(
        batch["local"][..., ROTATION],
        batch["root_orientation"],
        batch["root_positions"],
        model.skeleton.parents,
    )
    return local_R, root


def latents(
    model: NeMFModel,
    batch: dict[str, torch.Tensor],
    iterations: int = 0,
    bf16: bool = False,
    config=None,
    start: tuple[torch.Tensor, torch.Tensor] | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Encoder means of the clips (or ``start``, latents (B, Zl), (B, Zg)), refined by ``iterations`` of
    batched test-time optimization (with ``bf16``, TTO's bfloat16 setting; other settings from
    ``config``, a TTOConfig, by default those of ``nemf reconstruct``)."""
    if start is None:
        with torch.no_grad():
            mu_l, _, mu_g, _ = model.prior.encode(batch["local"], batch["root_orientation"])
    else:
        mu_l, mu_g = start
    if iterations == 0:
        return mu_l, mu_g
    from dataclasses import replace

    from nemf_core.optimization import Targets, optimize_latents
    from nemf_core.tasks.reconstruct import FIT_TTO

    # the clips are one measurement: decode them together in bf16 and on any thread count too
    cfg = replace(config or FIT_TTO, iterations=iterations, bf16=bf16, batch_exact=False)
    res = optimize_latents(model, Targets.full(*true_motion(model, batch)), mu_l, mu_g, cfg)
    return res.z_local, res.z_global


def mean_joint_speed(
    model: NeMFModel, z_l: torch.Tensor, z_g: torch.Tensor, start: torch.Tensor, fps: float
) -> float:
    """Mean world joint speed (cm/s) of latents decoded at ``fps``: a smooth field keeps it constant."""
    from nemf_core.model.decoding import decode_tensors
    from nemf_core.motion.kinematics import forward_kinematics

    with torch.no_grad():
        R, root = decode_tensors(model, z_l, z_g, fps=fps, start=start)
        _, P = forward_kinematics(
            R, root, torch.as_tensor(model.skeleton.offsets, dtype=R.dtype), model.skeleton.parents
        )
    return float(100 * (P[:, 1:] - P[:, :-1]).norm(dim=-1).mean() * fps)


def reconstruction_errors(
    model: NeMFModel, batch: dict[str, torch.Tensor], iterations: int = 0, bf16: bool = False, config=None
) -> dict[str, torch.Tensor]:
    """Per-clip errors (B,) of a reconstruction: encoder means, refined by ``iterations`` of TTO (bf16
    products with ``bf16``, TTO's bfloat16 setting; the errors are measured in float32).

    rotation: mean geodesic (deg) of local rotations of non-root joints; position: mean distance (cm) of
    root-relative joint positions; orientation: root orientation geodesic (deg); translation: mean root
    position distance (cm), the GMP's velocity integrated from the true first frame, height direct.
    """
    sk, prior = model.skeleton, model.prior
    parents = sk.parents
    offsets = torch.as_tensor(sk.offsets, dtype=torch.float32)
    mu_l, mu_g = latents(model, batch, iterations, bf16, config)
    with torch.no_grad():
        rot6, root6 = prior.decode(mu_l, mu_g)
    G_pred = sixd_to_matrix(rot6)
    G_pred = torch.cat([torch.eye(3).expand_as(G_pred[..., :1, :, :]), G_pred[..., 1:, :, :]], dim=-3)
    G_true = sixd_to_matrix(batch["local"][..., ROTATION])
    L_pred, L_true = (
        local_rotations_from_global(G_pred, parents),
        local_rotations_from_global(G_true, parents),
    )
    P_pred = positions_from_global_rotations(G_pred, offsets, parents)
    out = {
        "rotation_deg": _geodesic_deg(L_pred[..., 1:, :, :], L_true[..., 1:, :, :]).mean(dim=(1, 2)),
        "position_cm": 100 * (P_pred - batch["local"][..., POSITION]).norm(dim=-1).mean(dim=(1, 2)),
        "orientation_deg": _geodesic_deg(
            sixd_to_matrix(root6), sixd_to_matrix(batch["root_orientation"])
        ).mean(dim=1),
    }
    if model.gmp is not None:
        local_R, _ = motion_tensors_from_outputs(rot6, root6, batch["root_positions"], parents)
        feats = local_features(local_R, offsets, parents, model.fps)
        with torch.no_grad():
            g = model.gmp(feats)
        trans = integrate_root_velocity(
            g["velocity"], g["height"], model.fps, sk.up_axis, batch["root_positions"][:, 0]
        )
        out["translation_cm"] = 100 * (trans - batch["root_positions"]).norm(dim=-1).mean(dim=1)
    return out


SUPER_SAMPLING_FPS = (30.0, 60.0, 120.0, 240.0)


def benchmark_reconstruction(
    model: NeMFModel,
    dataset: DatasetFolder,
    split: str = "test",
    batch_size: int = 32,
    iterations: int = 0,
    limit: int | None = None,
    smoothness: bool = False,
    bf16: bool = False,
    config=None,
) -> dict[str, float]:
    """Mean of each error over the full clips of a split (the first ``limit``), the clip count and the
    wall seconds it took; with ``smoothness``, the mean joint speed (cm/s) of the same latents decoded at
    30/60/120/240 fps. ``bf16`` runs the TTO with bfloat16 products (``TTOConfig.bf16``); ``config`` (a TTOConfig) sets the
    other TTO settings (energy weights)."""
    import time

    if dataset.skeleton.names != model.skeleton.names:
        model.check_skeleton(dataset.skeleton)
    clips = load_clips(dataset, split)
    if limit:
        clips = {k: v[:limit] for k, v in clips.items()}
    per: dict[str, list[torch.Tensor]] = {}
    began = time.perf_counter()
    speeds: dict[float, list[float]] = {f: [] for f in SUPER_SAMPLING_FPS}
    for batch in iterate_batches(clips, batch_size, drop_last=False):
        for k, v in reconstruction_errors(model, batch, iterations, bf16, config).items():
            per.setdefault(k, []).append(v.detach())
        if smoothness:
            z_l, z_g = latents(model, batch, 0)
            for f in SUPER_SAMPLING_FPS:
                speeds[f].append(mean_joint_speed(model, z_l, z_g, batch["root_positions"][:, 0], f))
    out = {k: float(torch.cat(v).mean()) for k, v in per.items()}
    out["clips"] = int(clips["local"].shape[0])
    out["seconds"] = time.perf_counter() - began
    if smoothness:
        out.update({f"speed_cm_s_{int(f)}fps": sum(v) / len(v) for f, v in speeds.items()})
    return out
