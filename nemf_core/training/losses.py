"""Loss terms of docs/method.md section 3, in metres and radians."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from nemf_core.features.channels import POSITION, ROTATION
from nemf_core.features.representation import integrate_root_velocity
from nemf_core.model.config import TrainConfig
from nemf_core.motion.kinematics import positions_from_global_rotations
from nemf_core.rotations import geodesic_distance, sixd_to_matrix


def kl_divergence(mu: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """KL(N(mu, exp(logvar)) || N(0, I)) summed over dimensions, averaged over the batch: (B, Z) -> ()."""
    return (-0.5 * (1 + logvar - mu.square() - logvar.exp()).sum(dim=-1)).mean()


def kl_weight(epoch: float, cfg: TrainConfig) -> float:
    """Cyclical annealing (Fu et al. 2019): every ``kl_cycle_epochs`` the weight restarts at
    ``kl_floor`` and rises linearly to ``lambda_kl`` over the first ``kl_ramp_fraction`` of the cycle,
    then holds. ``epoch`` may be fractional (the schedule advances every step)."""
    phase = (epoch % cfg.kl_cycle_epochs) / (cfg.kl_cycle_epochs * cfg.kl_ramp_fraction)
    return cfg.kl_floor + (cfg.lambda_kl - cfg.kl_floor) * min(1.0, phase)


def prior_losses(
    rot6: torch.Tensor,
    root6: torch.Tensor,
    batch: dict[str, torch.Tensor],
    offsets: torch.Tensor,
    parents: tuple[int, ...],
) -> dict[str, torch.Tensor]:
    """Reconstruction terms of the VAE.

    rot6: (B, T, J, 6) decoded pelvis-frame global rotations; root6: (B, T, 6) decoded root orientation;
    batch: ``local`` (B, T, J, 15) and ``root_orientation`` (B, T, 6) ground truth.
    Returns ``rot`` (mean geodesic over non-root joints, rad), ``ori`` (root orientation, rad) and
    ``pos`` (mean L1 of pelvis-frame FK positions, m).
    """
    G = sixd_to_matrix(rot6.float())
    G_true = sixd_to_matrix(batch["local"][..., ROTATION])
    eye = torch.eye(3, device=G.device).expand_as(G[..., :1, :, :])
    G = torch.cat([eye, G[..., 1:, :, :]], dim=-3)
    pos = positions_from_global_rotations(G, offsets, parents)
    return {
        "rot": geodesic_distance(G[..., 1:, :, :], G_true[..., 1:, :, :]).mean(),
        "ori": geodesic_distance(
            sixd_to_matrix(root6.float()), sixd_to_matrix(batch["root_orientation"])
        ).mean(),
        "pos": (pos - batch["local"][..., POSITION]).abs().mean(),
    }


def integrated_losses(
    root_out: torch.Tensor, batch: dict[str, torch.Tensor], normalizer, fps: float, up_axis: str
) -> dict[str, torch.Tensor]:
    """An integrated model's root terms, as the GMP's (:func:`gmp_losses` without contacts): its global
    head's normalized root velocity and height (B, T, 4) against the clip's."""
    out = {
        "velocity": normalizer.denormalize("root_velocity", root_out[..., :3].float()),
        "height": normalizer.denormalize("root_height", root_out[..., 3:4].float()),
    }
    vel, height = out["velocity"], out["height"]
    trans = integrate_root_velocity(vel, height, fps, up_axis, batch["root_positions"][:, 0])
    return {
        "vel": (vel - batch["root_velocity"]).abs().mean(),
        "trans": (trans - batch["root_positions"]).abs().mean(),
        "height": (height - batch["root_height"]).abs().mean(),
    }


def gmp_losses(
    out: dict[str, torch.Tensor], batch: dict[str, torch.Tensor], fps: float, up_axis: str
) -> dict[str, torch.Tensor]:
    """Supplement eqs. 2-3 plus height and contacts: L1 velocity (m/s), L1 integrated translation (m)
    from the clip's first root position, L1 height (m) and contact BCE."""
    vel, height = out["velocity"].float(), out["height"].float()
    start = batch["root_positions"][:, 0]
    trans = integrate_root_velocity(vel, height, fps, up_axis, start)
    return {
        "vel": (vel - batch["root_velocity"]).abs().mean(),
        "trans": (trans - batch["root_positions"]).abs().mean(),
        "height": (height - batch["root_height"]).abs().mean(),
        "contact": F.binary_cross_entropy_with_logits(out["contact_logits"].float(), batch["contacts"]),
    }
