"""Left/right mirroring of motions: joint pairs found by name, and the mirrored rotations and positions.

A mirrored motion is the reflection of the original through the vertical plane that holds the up and
forward axes, with every left joint playing its right partner's part and back. Reflecting a rotation
makes it improper; each joint's frame is therefore also reflected in its own coordinates, by the
improper matrix ``S_j`` that takes the joint's bone offsets onto its partner's. With ``M`` the world
reflection and ``sigma`` the pairing, the mirrored global rotation of joint j is ``M G_sigma(j) S_j`` (a
proper rotation), so every mirrored bone points where the reflected partner bone points, whatever
frame conventions a rig uses for its left and right chains (the Bandai rig's left arm bones lie along
+x of their frames, the right ones along -x). Root positions are reflected by ``M``.

``S_j`` is fitted by orthogonal Procrustes with the determinant fixed to -1, pulled towards the
parent's ``S`` (which decides the twist of joints with one child, and leaves take their parent's).
"""

from __future__ import annotations

import re

import numpy as np
import torch

from nemf_core.motion.ops import up_index
from nemf_core.motion.skeleton import Skeleton

_SIDE_WORDS = (("Left", "Right"), ("left", "right"), ("LEFT", "RIGHT"))
_SEP = r"[_.\-: ]"


def _affix_patterns(a: str, b: str) -> list[tuple[str, str]]:
    """Regular expressions turning side letter ``a`` into ``b`` where it stands as a marker: after a
    separator at the end (``Foot_L``), before one at the start (``L_foot``), between two (``arm.l.001``)
    and, for capitals, before a capital at the start or after ``:``/``_`` (``LHipJoint``)."""
    pats = [
        (rf"({_SEP}){a}$", rf"\g<1>{b}"),
        (rf"^{a}({_SEP})", rf"{b}\g<1>"),
        (rf"({_SEP}){a}({_SEP})", rf"\g<1>{b}\g<2>"),
    ]
    if a.isupper():
        pats.append((rf"(^|[:_]){a}(?=[A-Z])", rf"\g<1>{b}"))
    return pats


_SIDE_AFFIXES = [
    p for a, b in (("L", "R"), ("R", "L"), ("l", "r"), ("r", "l")) for p in _affix_patterns(a, b)
]


def _swap_candidates(name: str) -> list[str]:
    """Names the partner of ``name`` could have: one side marker swapped for the other."""
    out = []
    for a, b in _SIDE_WORDS:
        for x, y in ((a, b), (b, a)):
            if x in name:
                out.append(name.replace(x, y))
    for pattern, repl in _SIDE_AFFIXES:
        swapped = re.sub(pattern, repl, name, count=1)
        if swapped != name:
            out.append(swapped)
    return out


def mirror_pairs(skeleton: Skeleton) -> tuple[int, ...]:
    """For every joint, the index of its mirror partner (itself for a centre joint), found by name:
    ``Left``/``Right`` anywhere (``LeftUpLeg``, ``mixamorig:LeftArm``), suffixes ``_L``/``_R``, ``.l``,
    prefixes ``L_``, ``l_`` and a capital ``L`` before a capital (``LHipJoint``).

    Raises ValueError when pairs are not one-to-one or do not sit at mirrored places of the hierarchy
    (the parent of a joint's partner must be the partner of its parent).
    """
    names = list(skeleton.names)
    index = {n: i for i, n in enumerate(names)}
    partner = list(range(len(names)))
    for i, name in enumerate(names):
        for cand in _swap_candidates(name):
            j = index.get(cand)
            if j is not None and j != i:
                partner[i] = j
                break
    for i, j in enumerate(partner):
        if partner[j] != i:
            raise ValueError(
                f"joint {names[i]!r} pairs with {names[j]!r}, which pairs with {names[partner[j]]!r}"
            )
    parents = skeleton.parents
    for i, j in enumerate(partner):
        pi, pj = parents[i], parents[j]
        if (pi < 0) != (pj < 0) or (pi >= 0 and partner[pi] != pj):
            raise ValueError(
                f"joints {names[i]!r} and {names[j]!r} pair by name but their parents do not mirror each other"
            )
    if partner == list(range(len(names))):
        raise ValueError("no left/right joint pairs found by name; the skeleton cannot be mirrored")
    return tuple(partner)


def _improper_procrustes(a: np.ndarray, b: np.ndarray, prior: np.ndarray, weight: float) -> np.ndarray:
    """The orthogonal 3x3 ``S`` with det -1 that best maps vectors a (N, 3) onto b (N, 3), pulled
    towards ``prior`` (3, 3) with ``weight``: maximizes sum_i b_i . S a_i + weight * tr(S^T prior)."""
    N = a.T @ b + weight * prior.T  # maximize tr(S N)
    U, _, Vt = np.linalg.svd(N)
    V = Vt.T
    d = -np.linalg.det(V) * np.linalg.det(U)
    return V @ np.diag([1.0, 1.0, d]) @ U.T


def world_reflection(skeleton: Skeleton, forward: tuple[float, float, float]) -> np.ndarray:
    """(3, 3) reflection through the plane of the up axis and the horizontal ``forward`` axis."""
    up = np.zeros(3)
    up[up_index(skeleton.up_axis)] = 1.0
    f = np.asarray(forward, dtype=np.float64)
    f = f - (f @ up) * up
    if np.linalg.norm(f) < 1e-6:
        raise ValueError("the forward axis must not be the up axis")
    lateral = np.cross(up, f / np.linalg.norm(f))
    return np.eye(3) - 2.0 * np.outer(lateral, lateral)


def frame_reflections(
    skeleton: Skeleton, partner: tuple[int, ...], M: np.ndarray, mean_global: np.ndarray | None = None
) -> np.ndarray:
    """(J, 3, 3) improper ``S_j`` taking each joint's child offsets onto its partner's (module docstring).

    The fit is pulled towards a prior that decides what the offsets leave free (the twist of a joint
    with one child, all of a leaf): with ``mean_global`` (J, 3, 3), the joints' mean pelvis-frame global
    rotations in the data, the ``S_j`` under which the mirrored mean rotation equals the joint's own
    (``Gbar_partner^T S_root Gbar_j``), else the parent's ``S``."""
    offsets = np.asarray(skeleton.offsets, dtype=np.float64)
    children: list[list[int]] = [[] for _ in skeleton.names]
    for j, p in enumerate(skeleton.parents):
        if p >= 0:
            children[p].append(j)
    S = np.zeros((skeleton.num_joints, 3, 3))
    for j, p in enumerate(skeleton.parents):  # parents come before children
        if p < 0:
            prior = M
        elif mean_global is not None:
            root = next(r for r, q in enumerate(skeleton.parents) if q < 0)
            prior = mean_global[partner[j]].T @ S[root] @ mean_global[j]
        else:
            prior = S[p]
        kids = children[j]
        if not kids:
            S[j] = prior
            continue
        a = offsets[kids]
        b = offsets[[partner[c] for c in kids]]
        scale = float(np.mean(np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1))) or 1.0
        S[j] = _improper_procrustes(a, b, prior, 1e-3 * scale)
    return S


class Mirror:
    """Mirrors motions of one skeleton: ``Mirror(skeleton, forward)(local_rotmats, root_positions)``.

    ``forward`` is the world axis a canonical clip faces (the profile's ``root_forward``);
    ``mean_global`` (J, 3, 3): the data's mean pelvis-frame global rotations (see
    :func:`frame_reflections`), e.g. from the normalization statistics.
    """

    def __init__(
        self,
        skeleton: Skeleton,
        forward: tuple[float, float, float] = (0.0, 0.0, 1.0),
        mean_global: np.ndarray | None = None,
    ):
        self.skeleton = skeleton
        self.partner = mirror_pairs(skeleton)
        self.M = world_reflection(skeleton, forward)
        self.S = frame_reflections(skeleton, self.partner, self.M, mean_global)

    def __call__(
        self, local_rotmats: torch.Tensor, root_positions: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Mirrored (local rotations (..., J, 3, 3), root positions (..., 3)) of the same shapes.

        Local rotations: ``S_parent^T R_partner S_j`` (the root: ``M R_0 S_0``), the exact local form of
        ``M G_partner S_j``."""
        dt = local_rotmats.dtype
        M = torch.as_tensor(self.M, dtype=dt, device=local_rotmats.device)
        S = torch.as_tensor(self.S, dtype=dt, device=local_rotmats.device)
        R = local_rotmats[..., list(self.partner), :, :]
        parents = [p if p >= 0 else j for j, p in enumerate(self.skeleton.parents)]
        left = S[parents].transpose(-1, -2).clone()
        root = [j for j, p in enumerate(self.skeleton.parents) if p < 0]
        left[root] = M
        return left @ R @ S, root_positions @ M.T


__all__ = ["Mirror", "frame_reflections", "mirror_pairs", "world_reflection"]
