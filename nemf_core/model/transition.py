"""The transition model: in-betweening in pose space, as a learned correction of interpolation.

A window of T <= ``max_frames`` frames (the model's clip length) is filled as in-betweening fills it
(``model.fill.slerp_fill_tensors``: per-joint SLERP of the given rotations, LERP of the given root
positions, the training data's mean pose for joints never given) and turned to face forward at its
first frame (``motion.ops.face_forward_tensors``, the frame ``tasks.inbetween`` works in). A
transformer encoder reads, per frame (``input_channels``, ``transition_inputs``):

- the fill's local rotations, 6D (first two matrix rows), every joint: J x 6 (the root's: its
  orientation in the canonical frame);
- the fill's root position (3, metres, canonical frame) and its velocity (3, m/s, forward difference);
- what is given there: the rotation mask per joint (J) and the root mask (1), in {0, 1};
- the frames since the previous key and until the next (2; a key is a frame where anything is given;
  0 at a key, clipped at ``key_distance_clip`` frames, also where there is none, and divided by it).

It returns, per frame, a correction of every local rotation's 6D (J x 6, added to the fill's 6D, then
orthonormalized by Gram-Schmidt), a correction of the root position (3, metres) and foot-contact
logits for the profile's contact joints (C). The output layer starts at zero, so an untrained model
returns the interpolation itself.

Why a transformer rather than a temporal convolution: a gap of 60 frames needs every frame to see both
of its keys; self-attention gives each frame the whole window in one layer, where a convolution needs a
deep stack (or dilations) to reach that far, and the window is short (<= 128 tokens), so attention's
quadratic cost is small next to the per-frame products.

:func:`transition_fill` completes dense keys with a model's (or a given) network, clip by clip, and
restores every given value exactly (``motion.fill.restore_quats`` / ``restore_points``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import TYPE_CHECKING

import torch
from torch import nn

from nemf_core.errors import TaskInputError
from nemf_core.features.representation import forward_difference
from nemf_core.model.fill import slerp_fill_tensors
from nemf_core.motion.fill import restore_points, restore_quats
from nemf_core.motion.ops import face_forward_tensors
from nemf_core.rotations import matrix_to_quat, matrix_to_sixd, quat_to_matrix, sixd_to_matrix

if TYPE_CHECKING:
    from nemf_core.model.checkpoint import NeMFModel


@dataclass(frozen=True)
class TransitionConfig:
    """Sizes of the transition model (saved in a checkpoint's ``transition_config`` metadata).

    ``width``: channels per frame token; ``layers``: pre-norm transformer encoder layers of ``heads``
    attention heads and a GELU feed-forward of ``feedforward`` channels; ``dropout`` in training;
    ``max_frames``: the longest window (the NeMF model's clip length), one learned position embedding
    per frame; ``key_distance_clip``: frames at which the distance-to-key inputs saturate.
    The default has 0.66 M parameters for a 21-joint skeleton, sized for an hour or two of training on
    one core of a CPU (the products dominate a step, so its cost grows with parameters x frames; on the
    AMD EPYC AVX2 development machine, after 600 steps the 0.66 M one was already x0.81 of interpolation
    on LAFAN1 validation windows where a 1.3 M one, 160 x 4 layers on a mix of patterns, was still x1.0
    after 1,200: their runs' ``val_pose_lafan1`` against ``val_fill_pose_lafan1``). No dropout: the runs this size allows
    see each clip a few hundred times at most, each in new windows.
    """

    width: int = 128
    layers: int = 3
    heads: int = 4
    feedforward: int = 512
    dropout: float = 0.0
    max_frames: int = 128
    key_distance_clip: int = 64

    def __post_init__(self) -> None:
        if self.width % self.heads:
            raise ValueError(f"width {self.width} must be divisible by heads {self.heads}")
        if self.max_frames < 1 or self.key_distance_clip < 1:
            raise ValueError("max_frames and key_distance_clip must be positive")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> TransitionConfig:
        names = {f.name for f in fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"unknown transition config fields {sorted(unknown)}")
        return cls(**d)


TINY_TRANSITION = TransitionConfig(width=32, layers=1, heads=2, feedforward=64, dropout=0.0)
"""For tests and smoke runs only."""


def input_channels(num_joints: int) -> int:
    """Channels per frame of :func:`transition_inputs`: J x 6 + 3 + 3 + J + 1 + 2."""
    return 7 * num_joints + 9


def key_distances(keys: torch.Tensor, clip: int) -> torch.Tensor:
    """keys (B, T) bool -> (B, T, 2): frames since the previous key and until the next (0 at a key),
    clipped at ``clip`` (also where there is none on that side) and divided by it, in [0, 1]."""
    B, T = keys.shape
    t = torch.arange(T, device=keys.device).expand(B, T)
    far = T + clip
    prev = torch.where(keys, t, -far).cummax(dim=-1).values
    after = torch.where(keys, t, far).flip(-1).cummin(dim=-1).values.flip(-1)
    d = torch.stack([t - prev, after - t], dim=-1).clamp(max=clip)
    return d.float() / clip


def transition_inputs(
    fill_R: torch.Tensor,
    fill_p: torch.Tensor,
    rotation_mask: torch.Tensor,
    root_mask: torch.Tensor,
    fps: float,
    key_distance_clip: int,
) -> torch.Tensor:
    """Per-frame inputs (B, T, 7J + 9) of a canonical fill: local rotations fill_R (B, T, J, 3, 3),
    root fill_p (B, T, 3) metres, rotation_mask (B, T, J) and root_mask (B, T) of what is given; ``fps``
    the frame rate (for the root velocity, m/s). Layout: 6D rotations, root, root velocity, rotation
    mask, root mask, key distances (:func:`key_distances`)."""
    B, T, J = fill_R.shape[:3]
    keys = rotation_mask.any(-1) | root_mask
    parts = [
        matrix_to_sixd(fill_R).reshape(B, T, J * 6),
        fill_p,
        forward_difference(fill_p, fps, dim=-2),
        rotation_mask.to(fill_p.dtype),
        root_mask.to(fill_p.dtype)[..., None],
        key_distances(keys, key_distance_clip).to(fill_p.dtype),
    ]
    return torch.cat(parts, dim=-1)


class TransitionModel(nn.Module):
    """Per-frame inputs (B, T, 7J + 9) -> (rotation corrections (B, T, J, 6), root corrections (B, T, 3)
    metres, contact logits (B, T, C)), T <= ``cfg.max_frames``."""

    def __init__(self, cfg: TransitionConfig, num_joints: int, num_contacts: int):
        super().__init__()
        self.cfg, self.num_joints, self.num_contacts = cfg, num_joints, num_contacts
        self.embed = nn.Linear(input_channels(num_joints), cfg.width)
        self.position = nn.Parameter(torch.zeros(cfg.max_frames, cfg.width))
        nn.init.normal_(self.position, std=0.02)
        layer = nn.TransformerEncoderLayer(
            cfg.width,
            cfg.heads,
            cfg.feedforward,
            cfg.dropout,
            activation="gelu",
            batch_first=True,
            norm_first=True,
        )
        self.encoder = nn.TransformerEncoder(layer, cfg.layers, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(cfg.width)
        self.head = nn.Linear(cfg.width, num_joints * 6 + 3 + num_contacts)
        nn.init.zeros_(self.head.weight)  # an untrained model returns the interpolation
        nn.init.zeros_(self.head.bias)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        B, T, _ = x.shape
        if T > self.cfg.max_frames:
            raise ValueError(f"{T} frames; the transition model takes at most {self.cfg.max_frames}")
        h = self.embed(x) + self.position[:T]  # (B, T, W)
        out = self.head(self.norm(self.encoder(h)))  # (B, T, 6J + 3 + C)
        J = self.num_joints
        return out[..., : 6 * J].unflatten(-1, (J, 6)), out[..., 6 * J : 6 * J + 3], out[..., 6 * J + 3 :]


def apply_transition(
    net: TransitionModel,
    fill_R: torch.Tensor,
    fill_p: torch.Tensor,
    rotation_mask: torch.Tensor,
    root_mask: torch.Tensor,
    fps: float,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The network's completion of a canonical fill, batched and differentiable: fill_R (B, T, J, 3, 3)
    local rotations, fill_p (B, T, 3) metres, masks (B, T, J) and (B, T) -> (local rotations
    (B, T, J, 3, 3), root (B, T, 3) metres, contact logits (B, T, C)), float32, keys not restored."""
    fill_R, fill_p = fill_R.float(), fill_p.float()
    x = transition_inputs(fill_R, fill_p, rotation_mask, root_mask, fps, net.cfg.key_distance_clip)
    d_rot, d_root, logits = net(x)
    R = sixd_to_matrix(matrix_to_sixd(fill_R) + d_rot.float())
    return R, fill_p + d_root.float(), logits.float()


def canonical_fill(
    model: NeMFModel,
    quats: torch.Tensor,
    root: torch.Tensor,
    rotation_mask: torch.Tensor,
    root_mask: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """The SLERP/LERP fill of keys (as :func:`transition_fill` takes them), turned to face forward at
    its first frame: (local rotations (B, T, J, 3, 3) float32, root (B, T, 3) metres float32, R (B, 3, 3),
    shift (B, 3)) with ``canonical = R @ (world + shift)``."""
    fill_q, fill_p = slerp_fill_tensors(model, quats, root, rotation_mask, root_mask)
    local_R = quat_to_matrix(fill_q).float()
    fwd = torch.as_tensor(model.profile.root_forward, dtype=torch.float32)
    root_R, canon_p, R, shift = face_forward_tensors(
        local_R[:, :, 0], fill_p.float(), fwd, model.skeleton.up_axis
    )
    return torch.cat([root_R[:, :, None], local_R[:, :, 1:]], dim=2), canon_p, R, shift


def transition_fill(
    model: NeMFModel,
    quats: torch.Tensor,
    root: torch.Tensor,
    rotation_mask: torch.Tensor,
    root_mask: torch.Tensor,
    net: TransitionModel | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """In-between B clips of T <= the model's clip frames with the transition model.

    quats (B, T, J, 4) local wxyz and root (B, T, 3) metres on the model's skeleton, in any world
    frame, given where rotation_mask (B, T, J) and root_mask (B, T) are true (elsewhere ignored).
    ``net``: the network to run (default ``model.transition``). Returns (quats (B, T, J, 4), root
    (B, T, 3)) in the dtype of the inputs, equal to them bit for bit where given, and contact
    probabilities (B, T, C) float32 of the profile's contact joints. Each clip is computed alone, on
    tensors of its own, so it comes out as it does alone, whatever the batch.
    """
    net = net if net is not None else model.transition
    if net is None:
        raise ValueError("this checkpoint has no transition model")
    B, T, J = quats.shape[:3]
    if T > net.cfg.max_frames or T < 1:
        raise TaskInputError(f"length {T}: the transition model takes 1 to {net.cfg.max_frames} frames")
    if J != net.num_joints:
        raise TaskInputError(f"{J} joints; the transition model was built for {net.num_joints}")
    was_training = net.training
    net.eval()
    try:
        clips = zip(*([c.clone() for c in x.split(1)] for x in (quats, root, rotation_mask, root_mask)))
        with torch.no_grad():
            outs = [_transition_clip(model, net, *clip) for clip in clips]
    finally:
        net.train(was_training)
    return tuple(torch.cat(part) for part in zip(*outs))  # type: ignore[return-value]


def _transition_clip(model: NeMFModel, net: TransitionModel, quats, root, rotation_mask, root_mask):
    """One clip (batch of one) of :func:`transition_fill`."""
    fill_R, fill_p, R, shift = canonical_fill(model, quats, root, rotation_mask, root_mask)
    out_R, out_p, logits = apply_transition(net, fill_R, fill_p, rotation_mask, root_mask, model.fps)
    # back to the caller's frame: world = R^T canonical - shift
    out_R, Rq, Rp = out_R.to(quats.dtype), R.to(quats.dtype), R.to(root.dtype)
    out_R = torch.cat([(Rq.transpose(-1, -2)[:, None] @ out_R[:, :, 0])[:, :, None], out_R[:, :, 1:]], dim=2)
    out_p = out_p.to(root.dtype) @ Rp - shift.to(root.dtype)[:, None]
    out_q = restore_quats(matrix_to_quat(out_R), quats, rotation_mask)
    return out_q, restore_points(out_p, root, root_mask), torch.sigmoid(logits)


__all__ = [
    "TINY_TRANSITION",
    "TransitionConfig",
    "TransitionModel",
    "apply_transition",
    "canonical_fill",
    "input_channels",
    "key_distances",
    "transition_fill",
    "transition_inputs",
]
