"""Where bfloat16 holds: how far a test-time optimization with the fused paths' bfloat16 products
(``TTOConfig.bf16``, ``fused.bf16_products``) ends from the same optimization in float32.

Both runs start from the same latents and targets; the figures compare their end results with each
other, not with the ground truth: the root orientation (degrees, the geodesic angle) and the root
position (cm), the mean over every clip and frame scored, and the largest clip's mean.
"""

from __future__ import annotations

import numpy as np
import torch

from nemf_core.rotations import geodesic_distance, quat_to_matrix


def root_agreement(
    a: tuple[torch.Tensor, torch.Tensor],
    b: tuple[torch.Tensor, torch.Tensor],
    frames: torch.Tensor | None = None,
) -> dict[str, float]:
    """Two results (rotations (B, T, J, 4) quaternions or (B, T, J, 3, 3) matrices, root (B, T, 3) m),
    compared over ``frames`` (T,) bool (None: all): ``orientation_deg`` / ``orientation_deg_max`` (the
    mean root-orientation angle, and the largest clip's mean) and ``position_cm`` /
    ``position_cm_max`` (the same for the root position)."""
    Ra, Rb = (_matrices(x[0][:, :, 0]) for x in (a, b))
    angle = torch.rad2deg(geodesic_distance(Ra.double(), Rb.double(), eps=0.0))  # (B, T)
    dist = 100 * (a[1].double() - b[1].double()).norm(dim=-1)  # (B, T)
    if frames is not None:
        angle, dist = angle[:, frames], dist[:, frames]
    return {
        "orientation_deg": float(angle.mean()),
        "orientation_deg_max": float(angle.mean(dim=1).max()),
        "position_cm": float(dist.mean()),
        "position_cm_max": float(dist.mean(dim=1).max()),
        "clips": int(angle.shape[0]),
    }


def _matrices(rotations: torch.Tensor) -> torch.Tensor:
    return rotations if rotations.shape[-2:] == (3, 3) else quat_to_matrix(rotations)


def merged(parts: list[dict[str, float]]) -> dict[str, float]:
    """One :func:`root_agreement` of several batches (their means weighted by clips, maxima of maxima)."""
    n = np.array([p["clips"] for p in parts], dtype=float)
    out = {"clips": int(n.sum())}
    for key in ("orientation_deg", "position_cm"):
        out[key] = float(np.dot(n, [p[key] for p in parts]) / n.sum())
        out[key + "_max"] = max(p[key + "_max"] for p in parts)
    return out


def agreement_lines(rows: list[tuple[str, dict[str, float]]]) -> list[str]:
    """Markdown lines of (what, agreement) rows."""
    lines = [
        "against the fp32 optimization's end results (mean over clips and frames; the largest clip's mean)",
        "| what | clips | root orientation (deg) | largest (deg) | root position (cm) | largest (cm) |",
        "|---|---|---|---|---|---|",
    ]
    for what, r in rows:
        lines.append(
            f"| {what} | {r['clips']} | {r['orientation_deg']:.3f} | {r['orientation_deg_max']:.3f} "
            f"| {r['position_cm']:.3f} | {r['position_cm_max']:.3f} |"
        )
    return lines


PERTURBATION = 1e-6
"""The float32 reference's start latents scaled by 1 + this times unit normal noise: how far two float32
optimizations end apart when their starts differ by float rounding (the chaos floor of a comparison)."""


def recon_agreement(
    model, dataset, split: str = "test", iterations: int = 200, limit: int | None = None, config=None,
    batch_size: int = 32,
) -> dict[str, dict[str, float]]:  # fmt: skip
    """:func:`root_agreement` of reconstructions (``nemf bench recon``'s: encoder means, ``iterations``
    of batched TTO with ``config``, default ``nemf reconstruct``'s) of a split's clips, decoded in
    float32 with the GMP's path from each clip's true first root position: ``{"bf16": bfloat16 against
    float32, "fp32 perturbed": float32 from starts perturbed by PERTURBATION against float32}``."""
    from nemf_apps.bench.recon import latents
    from nemf_core.model.decoding import decode_tensors
    from nemf_core.training.data import iterate_batches, load_clips

    clips = load_clips(dataset, split)
    if limit:
        clips = {k: v[:limit] for k, v in clips.items()}
    noise = torch.Generator().manual_seed(0)
    parts: dict[str, list[dict[str, float]]] = {"bf16": [], "fp32 perturbed": []}
    for batch in iterate_batches(clips, batch_size, drop_last=False):
        start = batch["root_positions"][:, 0]

        def end(bf16=False, latent_start=None, batch=batch, start=start):
            z_l, z_g = latents(model, batch, iterations, bf16, config, latent_start)
            with torch.no_grad():
                return decode_tensors(model, z_l.detach(), z_g.detach(), start=start)

        means = latents(model, batch)
        reference = end()
        parts["bf16"].append(root_agreement(reference, end(bf16=True)))
        shaken = tuple(z * (1 + PERTURBATION * torch.randn(z.shape, generator=noise)) for z in means)
        parts["fp32 perturbed"].append(root_agreement(reference, end(latent_start=shaken)))
    return {k: merged(v) for k, v in parts.items()}


def inbetween_agreement(
    model, windows, transitions=(5, 15, 30, 45), config=None, batch_size: int = 64
) -> list[tuple[str, int, dict[str, float]]]:
    """:func:`root_agreement` over the transition frames of LAFAN1 in-betweenings (``nemf bench
    inbetween``'s windows and masks, the model's default in-betweening from ``config``, None: its
    ``default_config``), per transition length: ``("bf16", n, ...)`` bfloat16 against float32, and
    ``("fp32 perturbed", n, ...)`` float32 on inputs whose rotations and root positions are scaled by
    1 + PERTURBATION times unit normal noise, against float32 on the inputs as they are (the chaos
    floor: how far two float32 in-betweenings end apart when their inputs differ by float rounding)."""
    from dataclasses import replace

    from nemf_apps.bench.inbetween import CONTEXT, lafan_masks, nemf_completion, transition_frames
    from nemf_core.tasks.inbetween import default_config

    base = config or default_config(model)
    noise = torch.Generator().manual_seed(0)
    rows = []
    B, _, J = windows.quats.shape[:3]
    for n in transitions:
        T = CONTEXT + n + 1
        quats, root = windows.quats[:, :T], windows.root[:, :T]
        rot_mask, root_mask = lafan_masks(T, J, n, B)
        fp32, bf16 = (nemf_completion(model, replace(base, bf16=b), batch_size) for b in (False, True))
        reference = fp32(quats, root, rot_mask, root_mask)
        frames = transition_frames(T, n)
        rows.append(("bf16", n, root_agreement(reference, bf16(quats, root, rot_mask, root_mask), frames)))
        shaken = [
            x * (1 + PERTURBATION * torch.randn(x.shape, generator=noise, dtype=x.dtype))
            for x in (quats, root)
        ]
        rows.append(
            ("fp32 perturbed", n, root_agreement(reference, fp32(*shaken, rot_mask, root_mask), frames))
        )
    return rows


__all__ = [
    "PERTURBATION",
    "agreement_lines",
    "inbetween_agreement",
    "merged",
    "recon_agreement",
    "root_agreement",
]
