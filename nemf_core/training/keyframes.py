"""Training the keyframe encoder (``model.keyframe_encoder``) against a frozen prior and GMP.

Each training clip gets a random pattern of what a user would give (:func:`sample_patterns`); the
clip is filled from it as in-betweening fills it (``model.fill.slerp_fill_tensors``), turned to
face forward at its first frame, encoded, decoded by the frozen field and GMP, and compared with the
whole captured clip over the frames of the request: geodesic global rotations (pelvis frame) and root
orientation, L1 FK positions (m) and L1 root translation (m), weighted as the test-time energy (1, 1,
10, 1). The decoder and GMP are not trained.
"""

from __future__ import annotations

import torch

from nemf_core.features.channels import POSITION, ROTATION
from nemf_core.features.representation import local_rotations_from_global
from nemf_core.model.checkpoint import NeMFModel
from nemf_core.model.decoding import decode_kinematics
from nemf_core.model.fill import slerp_fill_tensors
from nemf_core.model.keyframe_encoder import KeyframeEncoder, keyframe_latents
from nemf_core.motion.ops import face_forward_tensors
from nemf_core.rotations import geodesic_distance, matrix_to_quat, quat_to_matrix, sixd_to_matrix

PATTERNS = {
    "lafan1": 0.35,
    "gap": 0.2,
    "every": 0.2,
    "partial": 0.1,
    "root_only": 0.08,
    "full": 0.07,
}
"""The patterns and how often each is drawn:

- ``lafan1``: 10 context frames, a gap of 5-45 frames and one target frame (the LAFAN1 protocol),
  the request ending at the target;
- ``gap``: 128 frames with one gap of 5-45 frames near the centre (the NeMF protocol's gaps);
- ``every``: keyframes every 5-20 frames and at the last frame, over 128 frames or a shorter request;
- ``partial``: as ``every``, but each key gives each joint with probability 1/2 and the root position
  with probability 0.7;
- ``root_only``: keys every 5-20 frames that give only the root position and orientation;
- ``full``: every frame given (reconstruction).
"""


def _int(gen: torch.Generator, lo: int, hi: int) -> int:
    """A uniform integer in [lo, hi]."""
    return int(torch.randint(lo, hi + 1, (1,), generator=gen))


def sample_pattern(
    length: int, joints: int, gen: torch.Generator, kind: str | None = None
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, str]:
    """One clip's pattern: (joint_mask (L, J), root_mask (L,), valid (L,)) booleans and its kind
    (drawn with ``PATTERNS``' weights unless given). Frame 0 is always a key with the root given."""
    names = list(PATTERNS)
    if kind is None:
        weights = torch.tensor([PATTERNS[n] for n in names])
        kind = names[int(torch.multinomial(weights, 1, generator=gen))]
    L, J = length, joints
    jm = torch.zeros(L, J, dtype=torch.bool)
    rm = torch.zeros(L, dtype=torch.bool)
    valid = torch.zeros(L, dtype=torch.bool)
    if kind == "lafan1":
        T = min(L, 10 + _int(gen, 5, 45) + 1)
        valid[:T] = True
        for f in (*range(10), T - 1):
            jm[f], rm[f] = True, True
    elif kind == "gap":
        valid[:] = True
        g = _int(gen, 5, 45)
        start = max(1, min(L - g - 1, (L - g) // 2 + _int(gen, -16, 16)))
        jm[:], rm[:] = True, True
        jm[start : start + g], rm[start : start + g] = False, False
    elif kind in ("every", "partial", "root_only"):
        T = L if bool(torch.rand(1, generator=gen) < 0.5) else _int(gen, 24, L)
        valid[:T] = True
        k = _int(gen, 5, 20)
        keys = sorted({*range(0, T, k), T - 1})
        for f in keys:
            if kind == "every":
                jm[f], rm[f] = True, True
            elif kind == "partial":
                jm[f] = torch.rand(J, generator=gen) < 0.5
                rm[f] = bool(torch.rand(1, generator=gen) < 0.7)
            else:
                jm[f, 0], rm[f] = True, True
        jm[0, 0], rm[0] = True, True
    elif kind == "full":
        valid[:], jm[:], rm[:] = True, True, True
    else:
        raise ValueError(f"unknown pattern {kind!r}; known: {names}")
    return jm, rm, valid, kind


def sample_patterns(
    batch: int, length: int, joints: int, gen: torch.Generator
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Patterns of a batch: joint_mask (B, L, J), root_mask (B, L), valid (B, L), booleans."""
    parts = [sample_pattern(length, joints, gen)[:3] for _ in range(batch)]
    return tuple(torch.stack(p) for p in zip(*parts))  # type: ignore[return-value]


def clip_rotations(batch: dict[str, torch.Tensor], parents: tuple[int, ...]) -> torch.Tensor:
    """Local rotations (B, L, J, 3, 3) of training clips from their features (the root's: its world
    orientation)."""
    G = sixd_to_matrix(batch["local"][..., ROTATION])
    R = local_rotations_from_global(G, parents)
    return torch.cat([sixd_to_matrix(batch["root_orientation"])[:, :, None], R[:, :, 1:]], dim=2)


class KeyframeStep:
    """Loss terms of the keyframe encoder on a batch, against the frozen ``base`` model; ``run`` is the
    trainer's ``Run`` (its ``train`` config gives bf16 and the seed)."""

    def __init__(self, run, base: NeMFModel, module: torch.nn.Module):
        self.run, self.base, self.module, self.bf16 = run, base, module, run.train.bf16
        seed = run.train.seed
        self.gen = torch.Generator().manual_seed(seed)
        self.val_seed = seed + 1
        self.val_gen = torch.Generator().manual_seed(self.val_seed)

    def reset(self) -> None:
        """Start the validation patterns again (each evaluation sees the same ones)."""
        self.val_gen = torch.Generator().manual_seed(self.val_seed)

    def terms(self, batch: dict[str, torch.Tensor], sample: bool) -> dict[str, torch.Tensor]:
        base = self.base
        parents = base.skeleton.parents
        R_true = clip_rotations(batch, parents)
        p_true = batch["root_positions"]
        B, L, J = R_true.shape[:3]
        jm, rm, valid = sample_patterns(B, L, J, self.gen if sample else self.val_gen)
        jm, rm = jm & valid[..., None], rm & valid
        with torch.no_grad():
            q, p = slerp_fill_tensors(base, matrix_to_quat(R_true), p_true, jm, rm)
            fill_R = quat_to_matrix(q).float()
            fwd = torch.as_tensor(base.profile.root_forward, dtype=torch.float32)
            root_R, fill_p, C, shift = face_forward_tensors(
                fill_R[:, :, 0], p.float(), fwd, base.skeleton.up_axis
            )
            fill_R = torch.cat([root_R[:, :, None], fill_R[:, :, 1:]], dim=2)
            true_root = C[:, None] @ R_true[:, :, 0]  # the same turn for the captured clip
            true_p = (p_true + shift[:, None]) @ C.transpose(-1, -2)
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=self.bf16):
            z_l, z_g = keyframe_latents(
                base, fill_R, fill_p, jm, rm, valid, encoder=self.module, clipwise=False
            )
        local_R, root, G, P = decode_kinematics(
            base, z_l.float(), z_g.float(), start=true_p[:, 0], bf16=self.bf16
        )
        w = valid.float()
        n = w.sum()
        G_true = sixd_to_matrix(batch["local"][..., ROTATION])
        rot = geodesic_distance(G[:, :, 1:], G_true[:, :, 1:]).mean(-1)
        ori = geodesic_distance(local_R[:, :, 0], true_root)
        pos = (P - batch["local"][..., POSITION]).abs().mean((-2, -1))
        trans = (root - true_p).abs().mean(-1)
        return {k: (v * w).sum() / n for k, v in dict(rot=rot, ori=ori, pos=pos, trans=trans).items()}


def warm_started(base: NeMFModel) -> KeyframeEncoder:
    """A keyframe encoder that starts as the base prior's encoders (``KeyframeEncoder.from_prior``)."""
    return KeyframeEncoder.from_prior(base.prior, base.skeleton.parents)


__all__ = ["PATTERNS", "KeyframeStep", "clip_rotations", "sample_pattern", "sample_patterns", "warm_started"]
