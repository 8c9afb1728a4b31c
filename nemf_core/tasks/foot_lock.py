"""Foot lock: a post-process that pins planted feet with analytic two-bone IK.

A leg is the chain hip -> knee -> ankle, found from the profile: an *ankle* is a contact joint with no
contact joint above it, its *toes* are the contact joints below it, the knee is its parent and the hip
the knee's parent. A foot is planted on the frames where its ankle's or a toe's contact is on. Over each
contiguous planted run the ankle is moved to one lock target, its world position averaged over the run
(all three coordinates), by rotating the hip and knee; the ankle's local rotation then undoes the change
so the foot keeps its world orientation. Corrections fade in and out over ``blend_frames`` frames with
smoothstep weights (SLERP towards identity). Root positions and every joint outside the legs are left
alone. Lengths are handled in metres inside; rotations carry no units, so the result is in the input's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from nemf_core.features.representation import foot_contacts
from nemf_core.motion.fill import fill_quats, smoothstep
from nemf_core.motion.kinematics import forward_kinematics
from nemf_core.motion.motion import Motion
from nemf_core.motion.profile import SkeletonProfile
from nemf_core.motion.skeleton import Skeleton
from nemf_core.rotations import (
    axis_angle_to_matrix,
    matrix_to_quat,
    quat_multiply,
    quat_slerp,
    quat_to_matrix,
)

REACH_EPSILON = 1e-4
"""Metres: a target out of reach is pulled in to this much short of the leg's full (or least) reach."""
CONTACT_THRESHOLD = 0.5
"""A contact value (boolean or probability) above this is on."""
_TINY = 1e-12


@dataclass(frozen=True)
class Leg:
    """Joint indices of one leg (``pelvis`` is the hip's parent) and the contact columns (the ankle's,
    then its toes') that plant it."""

    pelvis: int
    hip: int
    knee: int
    ankle: int
    contact_columns: tuple[int, ...]


def find_legs(skeleton: Skeleton, profile: SkeletonProfile) -> list[Leg]:
    """The legs of ``skeleton`` by the profile's contact joints, in the profile's order of ankles.

    ValueError when an ankle's knee or hip would be the root (it cannot be rotated without moving the body).
    """
    contact = [skeleton.index(n) for n in profile.contact_joints]

    def ancestors(j: int) -> set[int]:
        out = set()
        while skeleton.parents[j] >= 0:
            j = skeleton.parents[j]
            out.add(j)
        return out

    legs = []
    for c, ankle in enumerate(contact):
        if ancestors(ankle) & set(contact):
            continue  # a toe: it plants the ankle above it
        knee = skeleton.parents[ankle]
        hip = skeleton.parents[knee] if knee > 0 else -1
        if hip <= 0:
            raise ValueError(
                f"contact joint {skeleton.names[ankle]!r} needs a knee and a hip below the root to be locked"
            )
        toes = tuple(c2 for c2, j in enumerate(contact) if ankle in ancestors(j))
        legs.append(Leg(skeleton.parents[hip], hip, knee, ankle, (c, *toes)))
    return legs


def foot_lock(
    motion: Motion,
    profile: SkeletonProfile,
    contacts: np.ndarray | None = None,
    keep: np.ndarray | None = None,
    blend_frames: int = 4,
) -> Motion:
    """``motion`` with its planted feet held still by two-bone IK on the legs (see the module docstring).

    motion: T frames in any units, on a skeleton with the profile's contact joints (rigid or animated
        bones; bone lengths are measured per frame).
    contacts: (T, C) booleans or probabilities in [0, 1], one column per ``profile.contact_joints``;
        a value above 0.5 is on. None: ``foot_contacts`` of the motion's own world positions.
    keep: optional (T, J) booleans, the rotation values that must come back unchanged (given keyframes).
        Rule: on a frame where the leg's hip, knee or ankle is kept, that whole leg is left exactly as
        given (all three joints, so the foot's world orientation never changes on its own); the leg's
        correction fades out before such a frame and back in after it over ``blend_frames`` frames, with
        the same smoothstep weights as at the ends of a planted run. A planted foot therefore slides
        near its leg's keyframes rather than break them. Keys on other joints change nothing here.
    blend_frames: frames over which a correction fades in before a run and out after it (0: none).
    Returns a new Motion on the same skeleton with only the legs' hip, knee and ankle rotations changed,
    bit-identical on every frame where a leg's weight is zero (far from runs, or kept). Root positions
    are never changed.

    Per frame of a run the ankle reaches the target exactly when it can; targets beyond the leg's
    reach (or closer to the hip than the bones allow) are clamped to ``REACH_EPSILON`` inside it. The
    knee stays in its bending plane on the side of its current position (the pole); a straight leg
    bends towards the character's forward (``profile.root_forward`` turned by the root).
    """
    if blend_frames < 0:
        raise ValueError(f"blend_frames must be >= 0, got {blend_frames}")
    sk = motion.skeleton
    T, J = motion.num_frames, sk.num_joints
    legs = find_legs(sk, profile)
    metres = motion.to_units("m")
    offsets = torch.as_tensor(metres.local_offsets())
    root = torch.as_tensor(metres.root_positions)
    quats = torch.as_tensor(motion.rotations).clone()
    _, positions = forward_kinematics(quat_to_matrix(quats), root, offsets, sk.parents)

    if contacts is None:
        on = foot_contacts(positions, metres.skeleton, profile, metres.fps).numpy() > CONTACT_THRESHOLD
    else:
        on = np.asarray(contacts, dtype=np.float64)
        if on.shape != (T, len(profile.contact_joints)):
            raise ValueError(f"contacts must have shape ({T}, {len(profile.contact_joints)}), got {on.shape}")
        on = on > CONTACT_THRESHOLD
    if keep is not None:
        keep = np.asarray(keep, dtype=bool)
        if keep.shape != (T, J):
            raise ValueError(f"keep must have shape ({T}, {J}), got {keep.shape}")

    forward = torch.as_tensor(profile.root_forward, dtype=torch.float64)
    for leg in legs:
        planted = on[:, list(leg.contact_columns)].any(axis=1)
        if not planted.any():
            continue
        kept = np.zeros(T, bool) if keep is None else keep[:, [leg.hip, leg.knee, leg.ankle]].any(axis=1)
        weight = _ramp(_distance_to(planted), blend_frames, rising=False)
        weight = weight * _ramp(_distance_to(kept), blend_frames, rising=True)
        if not (weight > 0).any():
            continue
        G, P = forward_kinematics(quat_to_matrix(quats), root, offsets, sk.parents)  # earlier legs done
        quats = _lock_leg(quats, G, P, leg, planted, _run_targets(P[:, leg.ankle], planted), weight, forward)
    return motion.replace(rotations=quats.numpy())


def _lock_leg(
    quats: torch.Tensor,
    G: torch.Tensor,
    P: torch.Tensor,
    leg: Leg,
    planted: np.ndarray,
    targets: torch.Tensor,
    weight: np.ndarray,
    forward: torch.Tensor,
) -> torch.Tensor:
    """``quats`` (T, J, 4) with one leg's corrections applied at ``weight`` (T,) where it is positive.

    G, P: (T, J, 3, 3), (T, J, 3) world FK in metres; targets: (T, 3) ankle targets on planted frames.
    The IK corrections, as rotations pre-multiplying the hip's and the knee's local rotations, are solved
    on the planted frames, carried to the others by smoothstep SLERP (held past the first and last run),
    then scaled by the weight; the ankle's local rotation is solved to keep its world rotation.
    """
    hip, knee, ankle = leg.hip, leg.knee, leg.ankle
    parent = G[:, leg.pelvis]  # unchanged by the lock
    idx = torch.as_tensor(np.flatnonzero(planted))
    facing = G[idx, 0] @ forward
    R_hip, R_knee = two_bone_ik(P[idx, hip], P[idx, knee], P[idx, ankle], targets[idx], facing)
    G_par, G_hip = parent[idx], G[idx, hip]
    c_hip = G_par.transpose(-1, -2) @ R_hip @ G_par  # the hip's world turn in its parent's frame
    c_knee = G_hip.transpose(-1, -2) @ R_knee @ G_hip  # the knee's world turn in the hip's frame
    T = quats.shape[0]
    corr = quats.new_zeros(1, T, 2, 4)
    corr[0, idx] = matrix_to_quat(torch.stack([c_hip, c_knee], dim=1))
    mask = torch.zeros(1, T, 2, dtype=torch.bool)
    mask[0, idx] = True
    corr = fill_quats(corr, mask, smooth=True)[0]  # (T, 2, 4)

    on = torch.as_tensor(np.flatnonzero(weight > 0))
    w = torch.as_tensor(weight[weight > 0])[:, None]
    identity = quats.new_tensor([1.0, 0.0, 0.0, 0.0]).expand(len(on), 2, 4)
    corr = quat_slerp(identity, corr[on], w)
    new_hip = quat_multiply(corr[:, 0], quats[on, hip])
    new_knee = quat_multiply(corr[:, 1], quats[on, knee])
    G_knee = parent[on] @ quat_to_matrix(new_hip) @ quat_to_matrix(new_knee)
    new_ankle = matrix_to_quat(G_knee.transpose(-1, -2) @ G[on, ankle])
    out = quats.clone()
    for j, q in ((hip, new_hip), (knee, new_knee), (ankle, new_ankle)):
        old = quats[on, j]
        out[on, j] = torch.where(((q * old).sum(-1) < 0)[:, None], -q, q)  # keep the input's signs
    return out


def two_bone_ik(
    hip: torch.Tensor, knee: torch.Tensor, ankle: torch.Tensor, target: torch.Tensor, forward: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """World rotations (N, 3, 3) about the hip and about the knee that bring the ankle to the target.

    hip, knee, ankle, target: (N, 3) world positions (any one length unit; ``REACH_EPSILON`` is read in
    it, metres here). forward: (N, 3) the direction a straight knee bends towards. The new pose is
    ``R_hip`` applied to the whole leg about the hip after ``R_knee`` applied to the shin about the knee:
    the knee's interior angle is set by the law of cosines, then the leg is swung onto the target and
    twisted about the hip-target line so the knee points where it pointed off the hip-ankle line (the
    pole); a straight leg's pole is ``forward``.
    """
    thigh, shin = knee - hip, ankle - knee
    l1, l2 = thigh.norm(dim=-1), shin.norm(dim=-1)
    to_target = target - hip
    lo = (l1 - l2).abs() + REACH_EPSILON
    d = torch.maximum(torch.minimum(to_target.norm(dim=-1), l1 + l2 - REACH_EPSILON), lo)

    back = -thigh  # knee -> hip
    normal = torch.cross(shin, back, dim=-1)
    sin0 = normal.norm(dim=-1)
    angle0 = torch.atan2(sin0, (shin * back).sum(-1))  # the knee's interior angle now
    cos1 = ((l1 * l1 + l2 * l2 - d * d) / (2 * l1 * l2).clamp_min(_TINY)).clamp(-1.0, 1.0)
    leg = _unit(ankle - hip)
    pole = _perpendicular(thigh, leg)  # where the knee points off the hip-ankle line
    straight = (sin0 <= 1e-6 * l1 * l2)[:, None]
    normal = torch.where(straight, torch.cross(forward, leg, dim=-1), normal)
    pole = torch.where(straight, _perpendicular(forward, leg), pole)
    R_knee = axis_angle_to_matrix(_unit(normal) * (angle0 - torch.acos(cos1))[:, None])

    reached = knee + (R_knee @ shin[..., None])[..., 0] - hip
    align = rotation_between(reached, to_target)
    axis = _unit(to_target)
    pole = _perpendicular(pole, axis)
    moved = _perpendicular((align @ thigh[..., None])[..., 0], axis)
    twist = torch.atan2((axis * torch.cross(moved, pole, dim=-1)).sum(-1), (moved * pole).sum(-1))
    usable = (pole.norm(dim=-1) > 1e-6 * l1) & (moved.norm(dim=-1) > 1e-6 * l1)
    twist = torch.where(usable, twist, torch.zeros_like(twist))
    return axis_angle_to_matrix(axis * twist[:, None]) @ align, R_knee


def rotation_between(u: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """The smallest rotations (N, 3, 3) turning directions u (N, 3) onto v (N, 3); identity for a zero
    vector, a half turn about an axis perpendicular to u for opposite directions."""
    cross = torch.cross(u, v, dim=-1)
    s, c = cross.norm(dim=-1), (u * v).sum(-1)
    angle = torch.atan2(s, c)
    scale = u.norm(dim=-1) * v.norm(dim=-1)
    degenerate = s <= 1e-12 * scale.clamp_min(_TINY)
    helper = torch.where(
        (u[:, :1].abs() < 0.9 * u.norm(dim=-1, keepdim=True)),
        u.new_tensor([1.0, 0.0, 0.0]).expand_as(u),
        u.new_tensor([0.0, 1.0, 0.0]).expand_as(u),
    )
    axis = torch.where(degenerate[:, None], torch.cross(u, helper, dim=-1), cross)
    axis = _unit(axis)
    opposite = degenerate & (c < 0)
    angle = torch.where(degenerate & ~opposite, torch.zeros_like(angle), angle)
    return axis_angle_to_matrix(axis * angle[:, None])


def _unit(x: torch.Tensor) -> torch.Tensor:
    """x (N, 3) scaled to unit length; zero vectors stay zero."""
    return x / x.norm(dim=-1, keepdim=True).clamp_min(_TINY)


def _perpendicular(x: torch.Tensor, axis: torch.Tensor) -> torch.Tensor:
    """The part (N, 3) of x (N, 3) perpendicular to unit vectors ``axis`` (N, 3)."""
    return x - (x * axis).sum(-1, keepdim=True) * axis


def _run_targets(ankle: torch.Tensor, planted: np.ndarray) -> torch.Tensor:
    """(T, 3): on each frame of a contiguous planted run, the mean of ``ankle`` (T, 3) over that run;
    zeros elsewhere."""
    targets = torch.zeros_like(ankle)
    for start, stop in runs(planted):
        targets[start:stop] = ankle[start:stop].mean(dim=0)
    return targets


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """The contiguous true stretches of a (T,) boolean mask as ``(start, stop)`` pairs, stop exclusive."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1).tolist(), np.flatnonzero(edges == -1).tolist()))


def _distance_to(mask: np.ndarray) -> np.ndarray:
    """(T,) frames from each frame to the nearest true frame of ``mask`` (T,); inf when there is none."""
    t = np.arange(len(mask), dtype=np.float64)
    before = np.maximum.accumulate(np.where(mask, t, -np.inf))
    after = np.minimum.accumulate(np.where(mask, t, np.inf)[::-1])[::-1]
    return np.minimum(t - before, after - t)


def _ramp(distance: np.ndarray, blend_frames: int, rising: bool) -> np.ndarray:
    """Smoothstep weights (T,) from frame distances: falling from 1 at distance 0 to 0 at
    ``blend_frames + 1`` (or, ``rising``, the reverse)."""
    u = np.clip(distance / (blend_frames + 1), 0.0, 1.0)
    return smoothstep(torch.as_tensor(u if rising else 1.0 - u)).numpy()
