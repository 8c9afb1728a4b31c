"""Retargeting between a user's rig and the model's skeleton, through world rotations relative to rest.

Both rigs' rest poses are their identity local rotations (the offsets give the pose), so a joint's
world rotation says how far it has turned from rest. With ``C`` the up-axis change from the user's
coordinates to the model's (``axes.axis_change``) and, for each model joint ``m`` standing for user
joint ``u``, an alignment ``A_m`` (model coordinates) that turns the model's rest bones at ``m`` onto the
user's rest bones at ``u``, the world rotations correspond as

    G_m(t) = C G_u(t) C^T A_m        and back        G_u(t) = C^T G_m(t) A_m^T C,

so a user rig at rest puts the model's bones along the user's rest bones, and every bone turns by the
same world rotation on both rigs. Local rotations follow from the world ones, parent by parent.

Alignments. ``A_m`` takes the model's rest directions from ``m`` to its children (one per child branch:
Hips -> Spine, UpperLeg_L, UpperLeg_R) onto the user's rest directions (turned by ``C``) from ``u`` to
the children's user joints: the shortest-arc rotation for one direction, the proper rotation of best
fit (Kabsch, equal weights) for two or more that are not parallel. A leaf (Head, Hand, Toes) uses its
End Site directions where both rigs have a non-zero one, else its parent's ``A``.

One direction leaves the twist about the bone free, and the shortest arc from the model's rest pose
picks one that need not be the training data's: the Bandai rig's rest bones lie along local +-x, and
in the data its right leg's and right arm's frames are half a turn about the bone from that arc's, its
spine's a quarter turn (a user's right knee bend would reach the model as a bend the wrong way about
the knee's hinge axis). Round trips are exact either way, but motions made on the user's rig reach the
model as it was trained only when ``bind`` gets a ``reference`` pose (the data's mean pelvis-frame
rotations ``Gbar``): then a joint with one direction starts from the reference's local rotation on its
parent's alignment, ``B_m = A_p Gbar_p^T Gbar_m``, and turns by the shortest arc from ``B_m d_m`` to
``e_m``. A rig whose rest pose is the model's (all rest-pose alignments within ``SAME_REST_DEGREES`` of
identity: the model's own rig, the raw files with their static root) shares the model's frames and
keeps the rest-pose alignments.

Root translation. The model's hips are at ``s C p_u``, ``p_u`` the user's mapped hips in metres and
``s`` the ratio of the model's leg length to the user's (thigh plus shin: straight-line distances
between the mapped hip, knee and ankle joints at rest, both legs averaged, in metres). Leg length is
used rather than the rest hip height because the model's rest pose does not stand: its spine, arms and
legs all lie along local +-x, so its rest hips are 6.5 cm above its lowest rest joint.

Unmapped user joints, going from the model to the user rig:

- Path joints, between a mapped joint's user joint and its model parent's (extra spine and neck joints,
  Mixamo's Spine1, Unreal's spine_02, CMU's Neck1), share the mapped relative rotation equally: the
  rotation ``R = G_a^T G_u`` between the mapped ancestor ``a`` and the mapped joint ``u`` is split into
  ``n`` equal rotations about its axis (axis-angle / n), one local rotation for each of the ``n``
  sharing joints, the mapped joint included, so the mapped joint's world rotation stays exact. Two kinds
  of path joint stay at rest instead: one at its parent's place (a zero-length bone, such as CMU's
  ``LHipJoint`` and ``LowerBack`` at the hips; turning it would swing the pelvis the model holds rigid)
  and one shared by several paths (a joint above several mapped branches, which belongs to the parent's
  rigid body as in the model).
- Joints above the mapped hips (Unreal's ``root``, the raw dataset's ``joint_Root``) and joints off every
  path (fingers, twist bones, end joints, extra leaves) keep ``source``'s local rotations where a user
  motion ``source`` is given (a reconstruction), else rest. The user root's position is then solved so
  that the mapped hips land where they should.

Going to the model, every user joint counts: world rotations are products along each chain.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from nemf_core.errors import TaskInputError
from nemf_core.io.keyframes import Keyframes
from nemf_core.motion.axes import axis_change, conjugate_quats, to_up_axis
from nemf_core.motion.kinematics import forward_kinematics
from nemf_core.motion.motion import Motion
from nemf_core.motion.skeleton import Skeleton, unit_factor
from nemf_core.rig.rigmap import RigMap
from nemf_core.rotations import (
    axis_angle_to_matrix,
    matrix_to_axis_angle,
    matrix_to_quat,
    quat_conjugate,
    quat_multiply,
    quat_slerp,
    quat_to_matrix,
)

LEGS = (("UpperLeg_L", "LowerLeg_L", "Foot_L"), ("UpperLeg_R", "LowerLeg_R", "Foot_R"))
"""The model joints whose rest distances (hip to knee to ankle) give the leg length for the root scale."""

ZERO_LENGTH = 1e-6
"""Metres under which a bone or End Site counts as zero length (no direction)."""

SAME_REST_DEGREES = 2.0
"""A user rig whose rest-pose alignments all stay this close to identity shares the model's rest pose
(the model's own rig, perhaps with a static root or other units): ``bind`` ignores ``reference`` for it."""

FADE_SECONDS = 0.2
"""How long ``restore_keys`` takes to fade a key's correction out beyond the first and last key."""


Step = Callable[[], None]
"""Called between the joints of a long retargeting loop (``RigBinding.from_model``, ``restore_keys``): a
task's stop point (``optimization.stopping``), which raises to end the loop; None: nothing is called."""


def _rest_positions(skeleton: Skeleton) -> np.ndarray:
    """(J, 3) world joint positions of the rest pose (identity rotations) in metres, root at its offset."""
    pos = np.zeros((skeleton.num_joints, 3))
    for j, p in enumerate(skeleton.parents):
        pos[j] = skeleton.offsets[j] + (pos[p] if p >= 0 else 0.0)
    return pos * unit_factor(skeleton.units, "m")


def shortest_arc(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(3, 3) the smallest rotation taking direction ``a`` (3,) onto direction ``b`` (3,)."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    v, c = np.cross(a, b), float(a @ b)
    if c < -1.0 + 1e-12:  # opposite: half a turn about any axis across a
        axis = np.cross(a, np.eye(3)[int(np.argmin(np.abs(a)))])
        axis /= np.linalg.norm(axis)
        return 2.0 * np.outer(axis, axis) - np.eye(3)
    K = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + K + K @ K / (1.0 + c)


def fit_rotation(d: np.ndarray, e: np.ndarray) -> np.ndarray | None:
    """(3, 3) the proper rotation that best turns directions d (N, 3) onto e (N, 3), each normalized and
    weighted equally (Kabsch), or ``None`` when they do not fix one: fewer than two directions, or
    parallel ones on either side."""
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    e = e / np.linalg.norm(e, axis=-1, keepdims=True)
    if len(d) < 2 or min(np.linalg.svd(d, compute_uv=False)[1], np.linalg.svd(e, compute_uv=False)[1]) < 1e-6:
        return None
    U, _, Vt = np.linalg.svd(d.T @ e)
    flip = np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0
    return Vt.T @ np.diag([1.0, 1.0, flip]) @ U.T


def _fraction(R: torch.Tensor, n: int) -> torch.Tensor:
    """R (..., 3, 3) to the power 1/n: the same axis, 1/n of the angle."""
    if n == 1:
        return R
    return axis_angle_to_matrix(matrix_to_axis_angle(R) / n)


def _check_skeleton(motion_skeleton: Skeleton, skeleton: Skeleton, what: str) -> None:
    if not motion_skeleton.same_topology(skeleton):
        raise TaskInputError(
            f"{what} is on a skeleton with joints {list(motion_skeleton.names)[:5]}...; "
            f"this binding needs {skeleton.num_joints} joints named {list(skeleton.names)[:5]}..."
        )


@dataclass(frozen=True, eq=False)
class RigBinding:
    """A user rig bound to the model's skeleton; made by :func:`bind`.

    axes: (3, 3) ``C``, user coordinates to model coordinates.
    alignments: (Jm, 3, 3) ``A_m`` per model joint, in model coordinates (module docstring).
    scale: ``s``, model leg length over user leg length (both in metres).
    identity: the user rig is the model's (same names, parents and bone directions): conversions only
        change units and up axis.
    user_index: (Jm,) the user joint standing for each model joint.
    carriers: per model joint, the user joints that share its rotation relative to its model parent's
        user joint, the mapped joint last (``()`` for the root).
    rest_joints: user path joints held at rest going to the user rig.
    free_joints: user joints above the mapped hips or off every path (``source``'s rotation or rest).
    """

    user: Skeleton
    model: Skeleton
    rig_map: RigMap
    axes: np.ndarray
    alignments: np.ndarray
    scale: float
    identity: bool
    user_index: tuple[int, ...]
    carriers: tuple[tuple[int, ...], ...]
    rest_joints: tuple[int, ...]
    free_joints: tuple[int, ...]

    @property
    def _turns(self) -> bool:
        """Whether the rigs' up axes differ."""
        return self.user.up_axis != self.model.up_axis

    # ----- user rig -> model -----

    def _to_model_arrays(
        self, rotations: np.ndarray, root_positions: np.ndarray, offsets: np.ndarray, units: str
    ) -> tuple[np.ndarray, np.ndarray]:
        """Model local rotations (T, Jm, 4) and root positions (T, 3) in model units, from user local
        rotations (T, Ju, 4) and root positions (T, 3), offsets (Ju, 3) or (T, Ju, 3) in ``units``."""
        C = torch.from_numpy(self.axes)
        to_model_units = unit_factor("m", self.model.units)
        if self.identity:
            quats = conjugate_quats(rotations, self.axes) if self._turns else rotations.copy()
            root = self.scale * unit_factor(units, "m") * root_positions @ self.axes.T
            return quats, root * to_model_units
        R = quat_to_matrix(torch.from_numpy(rotations))
        G, P = forward_kinematics(
            R, torch.from_numpy(root_positions), torch.from_numpy(np.asarray(offsets)), self.user.parents
        )
        idx = list(self.user_index)
        Gm = C @ G[:, idx] @ C.T @ torch.from_numpy(self.alignments)
        parents = [max(p, 0) for p in self.model.parents]
        local = Gm[:, parents].transpose(-1, -2) @ Gm
        local[:, 0] = Gm[:, 0]
        hips = P[:, idx[0]].numpy() * unit_factor(units, "m")
        root = self.scale * hips @ self.axes.T * to_model_units
        return matrix_to_quat(local).numpy(), root

    def to_model(self, motion: Motion) -> Motion:
        """A motion on the user rig (any units, Y or Z up) -> the model's skeleton, in the model's units
        and up axis, at the same frame rate."""
        _check_skeleton(motion.skeleton, self.user, "the motion")
        motion = to_up_axis(motion, self.user.up_axis)
        quats, root = self._to_model_arrays(
            motion.rotations, motion.root_positions, motion.local_offsets(), motion.skeleton.units
        )
        return Motion(self.model, quats, root, motion.fps)

    def keyframes_to_model(self, kf: Keyframes) -> Keyframes:
        """Keyframes on the user rig -> keyframes on the model's skeleton (model units and up axis, the
        same fps, frames and length). A model joint's rotation is given at a key when every user joint
        its rotation depends on is: the user path from its model parent's user joint (exclusive) to its
        own (inclusive); for the hips, the mapped hips (ungiven joints above it count as rest). The root
        position is given when the key gives the user root's and the rotations of every user joint from
        the user root to the mapped hips' parent (none when the mapped hips is the user root)."""
        _check_skeleton(kf.skeleton, self.user, "the keyframes")
        sk = kf.skeleton
        if sk.up_axis != self.user.up_axis:
            C = axis_change(sk.up_axis, self.user.up_axis)
            rotations = conjugate_quats(kf.rotations, C)
            roots = kf.root_positions @ C.T
            offsets = sk.offsets @ C.T
        else:
            rotations, roots, offsets = kf.rotations, kf.root_positions, sk.offsets
        rotations = np.where(kf.rotation_mask[..., None], rotations, np.array([1.0, 0.0, 0.0, 0.0]))
        quats, root = self._to_model_arrays(rotations, roots, offsets, sk.units)
        mask = np.zeros((len(kf.frames), self.model.num_joints), dtype=bool)
        for m, path in enumerate(self._dependencies()):
            mask[:, m] = kf.rotation_mask[:, list(path)].all(axis=1)
        root_mask = kf.root_mask & kf.rotation_mask[:, list(self._above_hips())].all(axis=1)
        quats = np.where(mask[..., None], quats, np.array([1.0, 0.0, 0.0, 0.0]))
        root = np.where(root_mask[:, None], root, 0.0)
        return Keyframes(
            self.model, kf.fps, kf.length, kf.frames.copy(), quats, mask, root, root_mask, kf.units
        )

    def _dependencies(self) -> list[tuple[int, ...]]:
        """Per model joint, the user joints whose local rotations its model local rotation depends on."""
        deps = [(self.user_index[0],)]
        for m, p in enumerate(self.model.parents[1:], start=1):
            path, k = [], self.user_index[m]
            while k != self.user_index[p]:
                path.append(k)
                k = self.user.parents[k]
            deps.append(tuple(reversed(path)))
        return deps

    def _above_hips(self) -> tuple[int, ...]:
        """The user joints from the user root down to the mapped hips' parent (empty when the hips is the
        root), root first."""
        chain, k = [], self.user.parents[self.user_index[0]]
        while k >= 0:
            chain.append(k)
            k = self.user.parents[k]
        return tuple(reversed(chain))

    # ----- model -> user rig -----

    def from_model(self, motion: Motion, source: Motion | None = None, step: Step | None = None) -> Motion:
        """A motion on the model's skeleton -> the user rig, in the user's units, up axis, Euler orders
        and names. ``source``, a motion on the user rig with as many frames, gives the rotations of the
        joints the model does not drive (module docstring); without it they stay at rest. ``step`` is
        called before each user joint (:data:`Step`)."""
        _check_skeleton(motion.skeleton, self.model, "the motion")
        motion = to_up_axis(motion, self.model.up_axis)
        T = motion.num_frames
        if source is not None:
            _check_skeleton(source.skeleton, self.user, "the source motion")
            if source.num_frames != T:
                raise TaskInputError(f"the source motion has {source.num_frames} frames, the motion {T}")
            source = to_up_axis(source, self.user.up_axis)
        hips = motion.root_positions * unit_factor(motion.skeleton.units, "m") @ self.axes  # C^T p
        hips = hips / self.scale
        to_user = unit_factor("m", self.user.units)
        if self.identity:
            quats = conjugate_quats(motion.rotations, self.axes.T) if self._turns else motion.rotations.copy()
            return Motion(self.user, quats, hips * to_user, motion.fps)
        C = torch.from_numpy(self.axes)
        Rm = quat_to_matrix(torch.from_numpy(motion.rotations))
        no_offsets = torch.zeros(self.model.num_joints, 3, dtype=Rm.dtype)
        Gm, _ = forward_kinematics(Rm, torch.zeros(T, 3, dtype=Rm.dtype), no_offsets, self.model.parents)
        targets = C.T @ Gm @ torch.from_numpy(self.alignments).transpose(-1, -2) @ C  # (T, Jm, 3, 3)
        Ju = self.user.num_joints
        eye = torch.eye(3, dtype=Rm.dtype).expand(T, 3, 3)
        held = (
            quat_to_matrix(torch.from_numpy(source.rotations))
            if source is not None
            else torch.eye(3, dtype=Rm.dtype).expand(T, Ju, 3, 3)
        )
        model_of = {u: m for m, u in enumerate(self.user_index)}
        carried = {k: m for m, path in enumerate(self.carriers) for k in path[:-1]}
        free = set(self.free_joints)
        shares: dict[int, torch.Tensor] = {}
        G = [eye] * Ju
        L = [eye] * Ju
        for j, p in enumerate(self.user.parents):
            if step is not None:
                step()
            Gp = G[p] if p >= 0 else eye
            if j in model_of:  # the model's rotation, exactly (its share when it shares one)
                G[j] = targets[:, model_of[j]]
                L[j] = Gp.transpose(-1, -2) @ G[j]
            elif j in carried:
                m = carried[j]
                if m not in shares:  # the first sharing joint: split the relative rotation
                    a = self.user_index[self.model.parents[m]]
                    R = G[a].transpose(-1, -2) @ targets[:, m]
                    shares[m] = _fraction(R, len(self.carriers[m]))
                L[j] = shares[m]
                G[j] = Gp @ L[j]
            else:
                L[j] = held[:, j] if j in free else eye
                G[j] = Gp @ L[j]
        local = torch.stack(L, dim=1)
        u_hips = self.user_index[0]
        if u_hips == 0:
            root = hips
        else:
            offsets = torch.from_numpy(self.user.offsets * unit_factor(self.user.units, "m"))
            _, P = forward_kinematics(local, torch.zeros(T, 3, dtype=local.dtype), offsets, self.user.parents)
            root = hips - P[:, u_hips].numpy()
        return Motion(self.user, matrix_to_quat(local).numpy(), root * to_user, motion.fps)

    def restore_keys(
        self, result: Motion, kf: Keyframes, fade: float = FADE_SECONDS, step: Step | None = None
    ) -> Motion:
        """``result`` (a motion on the user rig, ``kf.length`` frames at ``kf.fps``) with every value ``kf``
        gives restored exactly: local rotations where ``kf.rotation_mask``, the root position where
        ``kf.root_mask`` (in the user's units). The differences are faded into the neighbouring frames
        by an offset layer, so no key pops: per joint, the residual ``key * result^-1`` at each keyed
        frame, SLERPed between consecutive keys of that joint and eased out to identity over ``fade``
        seconds before the first and after the last; root positions likewise, linearly. ``step`` is
        called before each joint (:data:`Step`)."""
        _check_skeleton(result.skeleton, kf.skeleton, "the result")
        if result.num_frames != kf.length or abs(result.fps - kf.fps) > 1e-6 * kf.fps:
            raise TaskInputError(
                f"the result has {result.num_frames} frames at {result.fps:g} fps; the keyframes describe "
                f"{kf.length} at {kf.fps:g} fps"
            )
        if result.skeleton.up_axis != kf.skeleton.up_axis:
            result = to_up_axis(result, kf.skeleton.up_axis)
        frames = np.asarray(kf.frames, dtype=np.int64)
        width = max(1, round(fade * kf.fps))
        rotations = result.rotations.copy()
        for j in range(result.skeleton.num_joints):
            if step is not None:
                step()
            given = kf.rotation_mask[:, j]
            if not given.any():
                continue
            keys = frames[given]
            q_key = torch.from_numpy(kf.rotations[given, j])
            q_res = torch.from_numpy(result.rotations[keys, j])
            residual = quat_multiply(q_key, quat_conjugate(q_res))
            residual = torch.where(residual[:, :1] < 0, -residual, residual)
            layer = _spread_layer(residual, keys, result.num_frames, width, slerp=True)
            rotations[:, j] = quat_multiply(layer, torch.from_numpy(result.rotations[:, j])).numpy()
            rotations[keys, j] = kf.rotations[given, j]
        roots = result.root_positions.copy()
        if kf.root_mask.any():
            keys = frames[kf.root_mask]
            k = unit_factor(kf.skeleton.units, result.skeleton.units)
            given = kf.root_positions[kf.root_mask] * k
            residual = torch.from_numpy(given - result.root_positions[keys])
            roots = roots + _spread_layer(residual, keys, result.num_frames, width, slerp=False).numpy()
            roots[keys] = given
        return result.replace(rotations=rotations, root_positions=roots)


def _spread_layer(values: torch.Tensor, keys: np.ndarray, T: int, width: int, slerp: bool) -> torch.Tensor:
    """(T, D) a layer through ``values`` (K, D) at frames ``keys`` (K,): interpolated between keys (SLERP
    of quaternions when ``slerp``, else linear), eased to the neutral value (identity, zero) over
    ``width`` frames outside the first and last key with a smoothstep."""
    t = np.arange(T)
    i = np.clip(np.searchsorted(keys, t, side="right") - 1, 0, len(keys) - 1)
    i1 = np.minimum(i + 1, len(keys) - 1)
    span = np.maximum(keys[i1] - keys[i], 1)
    w = np.clip((t - keys[i]) / span, 0.0, 1.0)
    w[i1 == i] = 0.0
    a, b = values[i], values[i1]
    wt = torch.from_numpy(w)[:, None].to(values)
    inner = quat_slerp(a, b, wt[:, 0]) if slerp else a + (b - a) * wt
    outside = np.where(t < keys[0], keys[0] - t, np.where(t > keys[-1], t - keys[-1], 0))
    x = np.clip(outside / width, 0.0, 1.0)
    ease = torch.from_numpy(1.0 - x * x * (3.0 - 2.0 * x))[:, None].to(values)
    neutral = torch.zeros_like(inner)
    if slerp:
        neutral[:, 0] = 1.0
        return quat_slerp(neutral, inner, ease[:, 0])
    return inner * ease


def bind(user: Skeleton, model: Skeleton, rig_map: RigMap, reference: np.ndarray | None = None) -> RigBinding:
    """Bind ``user``'s rig to ``model``'s skeleton through ``rig_map`` (from ``resolve_rig``): the axis
    change, alignments, root scale and the part each unmapped user joint plays (module docstring).

    reference: optional (Jm, 3, 3) pelvis-frame world rotations of a typical pose of the model (the
        training data's mean, ``sixd_to_matrix(stats["local_mean"][:, ROTATION])``). It settles what
        the rest directions leave free, the twist about the bone of joints with one child, as the data
        has it (module docstring, Alignments); pass it for any rig whose rest pose is not the model's.
        ``nemf_core.tasks.rigs.binding(model, user, rig)`` passes the checkpoint's, as the tasks and the
        service do: use it to bind a rig to a model.
    """
    if reference is not None:
        reference = np.asarray(reference, dtype=np.float64)
        if reference.shape != (model.num_joints, 3, 3):
            raise ValueError(f"reference must have shape ({model.num_joints}, 3, 3), got {reference.shape}")
    C = axis_change(user.up_axis, model.up_axis)
    ui = tuple(user.index(rig_map.joints[m]) for m in model.names)
    Pu = _rest_positions(user) @ C.T
    Pm = _rest_positions(model)
    k_user = unit_factor(user.units, "m")
    pairs = [_rest_directions(model, user, m, ui, Pm, Pu, C) for m in range(model.num_joints)]
    A = _alignments(model, pairs, None)
    angles = np.degrees(np.arccos(np.clip((np.trace(A, axis1=1, axis2=2) - 1) / 2, -1.0, 1.0)))
    if reference is not None and angles.max() > SAME_REST_DEGREES:
        A = _alignments(model, pairs, reference)
    scale = _leg_scale(Pm, Pu, model, ui)
    identity = user.same_topology(model) and ui == tuple(range(model.num_joints))
    if identity:
        for j in range(1, model.num_joints):
            a, b = Pm[j] - Pm[model.parents[j]], Pu[j] - Pu[user.parents[j]]
            na, nb = np.linalg.norm(a), np.linalg.norm(b)
            if (na > ZERO_LENGTH) != (nb > ZERO_LENGTH) or (
                na > ZERO_LENGTH and a @ b < na * nb * (1 - 1e-10)
            ):
                identity = False
                break
    if identity:
        A = np.broadcast_to(np.eye(3), A.shape).copy()
    carriers, rest_joints = _paths(user, model, ui, k_user)
    mapped = set(ui)
    used = mapped | set(rest_joints) | {k for path in carriers for k in path}
    free = tuple(j for j in range(user.num_joints) if j not in used)
    return RigBinding(user, model, rig_map, C, A, scale, identity, ui, carriers, rest_joints, free)


def _rest_directions(
    model: Skeleton,
    user: Skeleton,
    m: int,
    ui: tuple[int, ...],
    Pm: np.ndarray,
    Pu: np.ndarray,
    C: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """(model directions (N, 3), user directions (N, 3)) at model joint ``m``, rest pose, model
    coordinates: to each child's joint, or for a leaf its End Sites where both rigs have them; pairs with
    a zero-length side left out."""
    kids = model.children(m)
    if kids:
        d = np.stack([Pm[c] - Pm[m] for c in kids])
        e = np.stack([Pu[ui[c]] - Pu[ui[m]] for c in kids])
    else:
        d = model.end_sites[[i for i, q in enumerate(model.end_site_parents) if q == m]]
        e = user.end_sites[[i for i, q in enumerate(user.end_site_parents) if q == ui[m]]] @ C.T
        d, e = d * unit_factor(model.units, "m"), e * unit_factor(user.units, "m")
        n = min(len(d), len(e))
        d, e = d[:n], e[:n]
    usable = (np.linalg.norm(d, axis=-1) > ZERO_LENGTH) & (np.linalg.norm(e, axis=-1) > ZERO_LENGTH)
    return d[usable], e[usable]


def _alignments(
    model: Skeleton, pairs: list[tuple[np.ndarray, np.ndarray]], reference: np.ndarray | None
) -> np.ndarray:
    """(Jm, 3, 3) ``A_m`` from each joint's rest directions (module docstring, Alignments)."""
    A = np.zeros((model.num_joints, 3, 3))
    for m, p in enumerate(model.parents):
        d, e = pairs[m]
        fitted = fit_rotation(d, e)
        if fitted is not None:
            A[m] = fitted
        elif not len(d):  # a leaf without End Sites follows its parent
            A[m] = A[p] if p >= 0 else np.eye(3)
        else:  # one direction: the shortest arc from the rest pose, or from the reference on the parent
            base = A[p] @ reference[p].T @ reference[m] if reference is not None and p >= 0 else np.eye(3)
            A[m] = shortest_arc(base @ d[0], e[0]) @ base
    return A


def _leg_scale(Pm: np.ndarray, Pu: np.ndarray, model: Skeleton, ui: tuple[int, ...]) -> float:
    """``s``: the model's leg length over the user's (module docstring), 1 when they agree to 1e-9. Falls
    back to all mapped bones when the model lacks the leg joints of ``LEGS``."""
    chains = [[model.index_of[n] for n in leg] for leg in LEGS if all(n in model.index_of for n in leg)]
    if not chains:
        chains = [[p, m] for m, p in enumerate(model.parents) if p >= 0]
    pairs = [(a, b) for chain in chains for a, b in zip(chain, chain[1:])]
    model_len = sum(np.linalg.norm(Pm[b] - Pm[a]) for a, b in pairs)
    user_len = sum(np.linalg.norm(Pu[ui[b]] - Pu[ui[a]]) for a, b in pairs)
    if user_len < ZERO_LENGTH:
        raise TaskInputError("the user rig's legs have no length at rest; cannot scale the root motion")
    s = float(model_len / user_len)
    return 1.0 if abs(s - 1.0) < 1e-9 else s


def _paths(
    user: Skeleton, model: Skeleton, ui: tuple[int, ...], k_user: float
) -> tuple[tuple[tuple[int, ...], ...], tuple[int, ...]]:
    """(carriers per model joint, path joints held at rest): the unmapped user joints between each model
    joint's user joint and its model parent's, split into those that share the rotation and those at rest
    (at their parent's place, or on several paths)."""
    inner: list[list[int]] = []
    count: dict[int, int] = {}
    for m, p in enumerate(model.parents):
        path: list[int] = []
        if p >= 0:
            k = user.parents[ui[m]]
            while k != ui[p]:
                path.append(k)
                count[k] = count.get(k, 0) + 1
                k = user.parents[k]
        inner.append(path[::-1])
    carriers, rest = [], set()
    for m, path in enumerate(inner):
        share = []
        for k in path:
            if count[k] == 1 and np.linalg.norm(user.offsets[k]) * k_user > ZERO_LENGTH:
                share.append(k)
            else:
                rest.add(k)
        carriers.append(tuple(share) + (ui[m],) if m > 0 else ())
    return tuple(carriers), tuple(sorted(rest))


__all__ = ["RigBinding", "bind", "fit_rotation", "shortest_arc"]
