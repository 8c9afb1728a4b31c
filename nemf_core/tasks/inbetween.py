"""In-betweening: fill the frames between keyframes with motion from the prior, keeping the keyframes.

1. Fill every frame by SLERP of each joint's given rotations and LERP of the given root positions
   (held before the first and after the last; joints never given take the training data's mean pose).
2. Start from latents: the keyframe encoder's, from the fill and the masks of what is given, where the
   checkpoint has one (``start="auto"``), else the prior's encoding of the fill (the paper's start,
   ``start="slerp"``); optimize them against the keyframes only.
3. Decode, then restore every given keyframe value exactly: the residual at each keyframe is spread
   over the frames to the neighbouring keyframes with smoothstep weights, so nothing pops.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import torch

from nemf_core.errors import TaskInputError
from nemf_core.io.keyframes import Keyframes
from nemf_core.model.checkpoint import NeMFModel
from nemf_core.model.decoding import decode_tensors
from nemf_core.model.fill import slerp_fill_tensors
from nemf_core.model.keyframe_encoder import keyframe_latents
from nemf_core.motion.fill import restore_points, restore_quats
from nemf_core.motion.motion import Motion
from nemf_core.motion.ops import face_forward_tensors, resampled_frames
from nemf_core.motion.skeleton import unit_factor
from nemf_core.optimization import Targets, TTOConfig, optimize_latents
from nemf_core.optimization.engine import ClipProgressCallback, ProgressCallback, task_config
from nemf_core.optimization.stopping import ShouldStop, checked, stepper, stop_if_cancelled, stop_point
from nemf_core.rotations import matrix_to_quat, quat_to_matrix
from nemf_core.tasks.common import encode, pad_to_clip
from nemf_core.tasks.keyframe_rate import keyframes_at_rate
from nemf_core.tasks.lengths import check_keyframe_lengths
from nemf_core.tasks.reconstruct import blend_windows, window_starts
from nemf_core.tasks.rigs import Rig, binding

STARTS = ("auto", "encoder", "slerp")
"""Where the optimization starts: ``encoder`` (the keyframe encoder's latents), ``slerp`` (the prior's
encoding of the SLERP/LERP fill) or ``auto`` (the encoder where the checkpoint has one)."""


METHODS = ("auto", "nemf", "transition", "transition+nemf")
"""How the frames between keys are made: ``nemf`` (the NeMF field's latents optimized against the keys,
from the start ``start`` names), ``transition`` (the checkpoint's transition model alone: a correction of
SLERP/LERP in pose space, ``model.transition``), ``transition+nemf`` (the transition model's result as the
optimization's start: the prior's encoding of it, then optimized against the keys), or ``auto`` (the
default: :func:`auto_method`)."""


def check_method(model: NeMFModel, method: str) -> None:
    """TaskInputError unless ``method`` is one of METHODS that this checkpoint can run."""
    if method not in METHODS:
        raise TaskInputError(f"method must be one of {list(METHODS)}, got {method!r}")
    if method not in ("auto", "nemf") and getattr(model, "transition", None) is None:
        raise TaskInputError(f"method={method!r}: this checkpoint has no transition model")


def auto_method(model: NeMFModel, frames: int, fps: float) -> str:
    """What ``method='auto'`` runs for keys of ``frames`` frames at ``fps``: the method the checkpoint's
    ``inbetween`` metadata names (``method``, chosen with ``nemf bench inbetween``) where the checkpoint
    has a transition model and the keys are at the model's rate and at most a clip long (where the
    transition methods run), else ``nemf`` (any rate and length)."""
    chosen = model.metadata.get("inbetween", {}).get("method", "nemf")
    if chosen == "auto" or chosen not in METHODS or getattr(model, "transition", None) is None:
        return "nemf"
    if chosen != "nemf" and (fps != model.fps or frames > model.clip_length):
        return "nemf"
    return chosen


INBETWEEN_SETTINGS = {"iterations": "iterations", "lr": "lr", "contact": "lambda_contact"}
"""The checkpoint's ``inbetween`` metadata keys (chosen with ``nemf bench inbetween`` for its keyframe
encoder) and the TTOConfig fields they set."""


def default_config(model: NeMFModel) -> TTOConfig:
    """The in-betweening settings of a model: ``TTOConfig()`` with, where the model has a keyframe
    encoder, the iteration count, learning rate and contact weight chosen for it (the checkpoint's
    ``inbetween`` metadata, ``INBETWEEN_SETTINGS``)."""
    if model.keyframe_encoder is None:
        return TTOConfig()
    chosen = model.metadata.get("inbetween", {})
    return replace(TTOConfig(), **{f: chosen[k] for k, f in INBETWEEN_SETTINGS.items() if k in chosen})


def default_iterations(model: NeMFModel) -> int:
    """The in-betweening iteration count of a model (:func:`default_config`): the one chosen for its
    keyframe encoder where it has one, else ``DEFAULT_ITERATIONS``."""
    return default_config(model).iterations


def uses_encoder(model: NeMFModel, start: str) -> bool:
    """Whether in-betweening with ``start`` (one of STARTS) begins at the keyframe encoder's latents."""
    if start not in STARTS:
        raise TaskInputError(f"start must be one of {list(STARTS)}, got {start!r}")
    if start == "encoder" and model.keyframe_encoder is None:
        raise TaskInputError("start='encoder': this checkpoint has no keyframe encoder")
    return start == "encoder" or (start == "auto" and model.keyframe_encoder is not None)


def _pad_mask(mask: torch.Tensor, length: int) -> torch.Tensor:
    """(B, T, ...) masks padded with False to (B, length, ...)."""
    pad = mask.new_zeros((mask.shape[0], length - mask.shape[1], *mask.shape[2:]))
    return torch.cat([mask, pad], dim=1)


@dataclass(frozen=True)
class Rendering:
    """Where an in-betweening's result is rendered when not at the model's rate: ``fps``, and the keys
    to restore there (the caller's own, at that rate): quats (B, n, J, 4), root (B, n, 3) in metres,
    rotation_mask (B, n, J), root_mask (B, n). ``n`` frames are rendered, from the clip's first frame."""

    fps: float
    quats: torch.Tensor
    root: torch.Tensor
    rotation_mask: torch.Tensor
    root_mask: torch.Tensor

    @property
    def num_frames(self) -> int:
        return self.quats.shape[1]


def inbetween_tensors(
    model: NeMFModel,
    quats: torch.Tensor,
    root: torch.Tensor,
    rotation_mask: torch.Tensor,
    root_mask: torch.Tensor,
    config: TTOConfig = TTOConfig(),
    callback: ProgressCallback | None = None,
    should_stop=None,
    clip_callback: ClipProgressCallback | None = None,
    start: str = "auto",
    fill: tuple[torch.Tensor, torch.Tensor] | None = None,
    foot_lock: bool = False,
    rendering: Rendering | None = None,
    method: str = "nemf",
) -> tuple[torch.Tensor, torch.Tensor]:
    """In-between B clips of the same length T <= the model's clip at the model's frame rate, on its
    skeleton, in metres, in any world frame: (quats (B, T, J, 4), root (B, T, 3)) as in
    :func:`slerp_fill_tensors`. Returns the completed clips, equal to the input where observed.

    Each clip is turned to face forward at its first frame (the frame the model was trained in),
    filled by SLERP/LERP, encoded (``start``: see STARTS), optimized against the observed values only for
    ``config.iterations`` (rendering only its T frames), decoded, turned back and corrected; each clip
    comes out as it does alone. ``callback`` gets the mean of the clips' losses, ``clip_callback`` each
    clip's own (``optimize_latents``). ``fill``: the (quats, root) fill to start from, if computed
    already (a window of a longer fill, :func:`inbetween_long_tensors`). ``foot_lock`` pins the feet
    the GMP predicts planted afterwards (:func:`lock_feet`), keeping every given value. ``method``
    (METHODS): with ``transition`` the transition model's result is returned (no optimization, at the
    model's rate only); with ``transition+nemf`` it is the fill the optimization starts from.
    """
    B, T, J = quats.shape[:3]
    if T > model.clip_length:
        raise TaskInputError(f"length {T} is more than the model's clip of {model.clip_length} frames")
    check_method(model, method)
    if method == "auto":
        method = auto_method(model, T, model.fps if rendering is None else rendering.fps)
    keys = [_own(x) for x in (quats, root, rotation_mask, root_mask)]
    if method == "transition":
        if rendering is not None:
            raise TaskInputError("method='transition' runs at the model's frame rate only")
        from nemf_core.model.transition import transition_fill

        outs = []
        for clip in checked(zip(*keys), should_stop, "the transition model"):
            q, p, contacts = transition_fill(model, *clip)
            outs.append((lock_feet(model, q, p, clip[2], contacts=contacts) if foot_lock else q, p))
        return torch.cat([o[0] for o in outs]), torch.cat([o[1] for o in outs])
    if method == "transition+nemf":
        from nemf_core.model.transition import transition_fill

        if fill is not None:
            raise TaskInputError("method='transition+nemf' makes its own fill")
        clips = checked(zip(*keys), should_stop, "the transition model")
        fills = [transition_fill(model, *clip)[:2] for clip in clips]
        start = "slerp"  # the prior's encoding of the fill: here the transition model's result
    else:
        fills = [None] * B if fill is None else list(zip(*(x.split(1) for x in fill)))
    clips = checked(enumerate(zip(*keys)), should_stop, "encoding the keys")
    starts = [_prepare_clip(model, *clip, start, fills[b]) for b, clip in clips]
    local_R, canon_p, z_l, z_g = (torch.cat(part) for part in zip(*(s[:4] for s in starts)))
    if config.iterations > 0:
        targets = Targets(local_R, canon_p, rotation_mask.float(), root_mask.float())
        res = optimize_latents(model, targets, z_l, z_g, config, callback, should_stop, clip_callback)
        stop_if_cancelled(res.cancelled)
        z_l, z_g = res.z_local, res.z_global
    outs = []
    for b, clip in checked(enumerate(zip(*keys)), should_stop, "rendering"):
        own_render = None if rendering is None else _rendering_clip(rendering, b)
        frame = starts[b][4]
        outs.append(
            _finish_clip(
                model,
                z_l[b : b + 1],
                z_g[b : b + 1],
                canon_p[b : b + 1],
                frame,
                *clip,
                T,
                foot_lock,
                own_render,
                should_stop,
            )
        )
    return torch.cat([o[0] for o in outs]), torch.cat([o[1] for o in outs])


def _own(x: torch.Tensor) -> list[torch.Tensor]:
    """x (B, ...) as B fresh (1, ...) tensors: a batch's clips are computed one at a time, each on a
    tensor of its own exactly as when alone (no kernel sees another clip's rows, a row count or an
    offset that alone it would not)."""
    return [c.clone() for c in x.split(1)]


def _rendering_clip(rendering: Rendering, b: int) -> Rendering:
    """Clip b's part of a :class:`Rendering`."""
    r = rendering
    parts = (r.quats, r.root, r.rotation_mask, r.root_mask)
    return Rendering(r.fps, *(x[b : b + 1].clone() for x in parts))


def _prepare_clip(model: NeMFModel, quats, root, rotation_mask, root_mask, start: str, fill=None):
    """One clip's (batch of one) start of :func:`inbetween_tensors`: (canonical local rotations (1, T,
    J, 3, 3), canonical root (1, T, 3), z_l, z_g, (R, shift) its turn to the canonical frame)."""
    T, L = quats.shape[1], model.clip_length
    fill_q, fill_p = (
        slerp_fill_tensors(model, quats, root, rotation_mask, root_mask)
        if fill is None
        else (fill[0].clone(), fill[1].clone())
    )
    local_R = quat_to_matrix(fill_q).float()
    fwd = torch.as_tensor(model.profile.root_forward, dtype=torch.float32)
    root_R, canon_p, R, shift = face_forward_tensors(
        local_R[:, :, 0], fill_p.float(), fwd, model.skeleton.up_axis
    )
    local_R = torch.cat([root_R[:, :, None], local_R[:, :, 1:]], dim=2)
    if uses_encoder(model, start):
        valid = _pad_mask(torch.ones(1, T, dtype=torch.bool), L)
        with torch.no_grad():
            z_l, z_g = keyframe_latents(
                model,
                pad_to_clip(local_R, L),
                pad_to_clip(canon_p, L),
                _pad_mask(rotation_mask, L),
                _pad_mask(root_mask, L),
                valid,
            )
    else:
        z_l, z_g = encode(model, pad_to_clip(local_R, L), pad_to_clip(canon_p, L))
    return local_R, canon_p, z_l, z_g, (R, shift)


def _finish_clip(
    model: NeMFModel,
    z_l,
    z_g,
    canon_p,
    frame,
    quats,
    root,
    rotation_mask,
    root_mask,
    T: int,
    foot_lock: bool,
    rendering: Rendering | None,
    should_stop: ShouldStop | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """One clip's (batch of one) end of :func:`inbetween_tensors`: decode its optimized latents, turn
    them back to the caller's frame (``frame``: (R, shift) from :func:`_prepare_clip`), restore its keys
    and lock its feet; ``should_stop`` is checked between these steps (``optimization.stopping``)."""
    R, shift = frame
    dtype = quats.dtype
    fps = rendering.fps if rendering is not None else model.fps
    n = rendering.num_frames if rendering is not None else T
    with torch.no_grad():
        out_R, out_p = decode_tensors(model, z_l, z_g, fps=fps, start=canon_p[:, 0], frames=T)
    stop_point(should_stop, "rendering")
    out_R, out_p = out_R[:, :n], out_p[:, :n]
    if out_R.shape[1] < n:
        raise TaskInputError(f"{n} frames at {fps:g} fps run past the {T} frames at the model's rate")
    # back to the caller's frame: world = R^T canonical - shift
    out_R = out_R.to(dtype)
    Rd = R.to(dtype)
    out_R = torch.cat([(Rd.transpose(-1, -2)[:, None] @ out_R[:, :, 0])[:, :, None], out_R[:, :, 1:]], dim=2)
    out_p = out_p.to(dtype) @ Rd - shift.to(dtype)[:, None]
    if rendering is not None:
        quats, root = rendering.quats, rendering.root
        rotation_mask, root_mask = rendering.rotation_mask, rendering.root_mask
    out_q = matrix_to_quat(out_R)
    stop_point(should_stop, "restoring keys")
    out_q = restore_quats(out_q, quats, rotation_mask)
    out_p = restore_points(out_p, root, root_mask)
    if foot_lock:
        stop_point(should_stop, "foot lock")
        out_q = lock_feet(model, out_q, out_p, rotation_mask, fps)
    return out_q, out_p


def lock_feet(
    model: NeMFModel,
    quats: torch.Tensor,
    root: torch.Tensor,
    keep: torch.Tensor,
    fps: float | None = None,
    contacts: torch.Tensor | None = None,
) -> torch.Tensor:
    """``tasks.foot_lock`` of B clips (quats (B, T, J, 4), root (B, T, 3) metres, at ``fps``, default the
    model's rate) where the model's GMP, run on each finished clip, predicts contact, or where
    ``contacts`` (B, T, C) probabilities of the profile's contact joints (the transition model's) say so;
    ``keep`` (B, T, J) marks the given rotations, which come back unchanged. Returns the locked quats.

    The GMP is a convolution trained at the model's rate: at another rate it reads each clip resampled
    to the model's rate, and its contact probabilities are interpolated back (the fades scale too)."""
    from nemf_core.tasks.contacts import contact_probabilities
    from nemf_core.tasks.foot_lock import foot_lock

    sk = model.skeleton
    fps = fps or model.fps
    out = []
    for b in range(quats.shape[0]):
        motion = Motion(sk, quats[b].numpy(), root[b].numpy(), fps)
        on = contact_probabilities(model, motion) if contacts is None else contacts[b].double().numpy()
        blend = max(1, round(4 * fps / model.fps))
        locked = foot_lock(motion, model.profile, contacts=on, keep=keep[b].numpy(), blend_frames=blend)
        out.append(torch.from_numpy(locked.rotations).to(quats.dtype))
    return torch.stack(out)


def inbetween_long_tensors(
    model: NeMFModel,
    quats: torch.Tensor,
    root: torch.Tensor,
    rotation_mask: torch.Tensor,
    root_mask: torch.Tensor,
    config: TTOConfig = TTOConfig(),
    callback: ProgressCallback | None = None,
    should_stop=None,
    clip_callback: ClipProgressCallback | None = None,
    start: str = "auto",
    foot_lock: bool = False,
    hop: int | None = None,
    rendering: Rendering | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`inbetween_tensors` of B clips (B, T, ...) longer than the model's clip: windows of the
    clip length every ``hop`` frames (default half a clip; the last ends at the last frame), each
    starting from its part of its whole clip's SLERP/LERP fill (so a window that begins between two
    keys starts from the interpolation between them), all optimized together against the keys inside
    each, blended across their overlaps (the later window takes over with smoothstep weights: SLERP of
    rotations, LERP of root positions) and corrected so that every key is exact again.
    ``clip_callback`` gets each clip's loss as the mean of its windows'; ``foot_lock`` locks the
    whole blended clip (:func:`lock_feet`). ``rendering``: each window is rendered at its rate, the
    windows blend there and its keys are restored (:class:`Rendering`)."""
    B, T, L = quats.shape[0], quats.shape[1], model.clip_length
    clips = list(zip(*(_own(x) for x in (quats, root, rotation_mask, root_mask))))
    fill_q, fill_p = (torch.cat(part) for part in zip(*(slerp_fill_tensors(model, *c) for c in clips)))
    starts = window_starts(T, L, hop or L // 2)
    K = len(starts)

    def windows(x: torch.Tensor) -> torch.Tensor:  # (B, T, ...) -> (B * K, L, ...), clip-major
        return torch.stack([x[:, s : s + L] for s in starts], dim=1).flatten(0, 1)

    per_clip = None
    if clip_callback is not None:

        def per_clip(it: int, total: int, losses: list[float]) -> None:
            clip_callback(it, total, [sum(losses[b * K : (b + 1) * K]) / K for b in range(B)])

    parts = [windows(x) for x in (quats, root, rotation_mask, root_mask)]
    fps, total, out_starts, window_rendering = model.fps, T, starts, None
    if rendering is not None:  # windows rendered at the output rate, with no keys of their own there
        fps, total, r = rendering.fps, rendering.num_frames, rendering.fps / model.fps
        n = resampled_frames(L, model.fps, fps)  # a window's span, no frame past its last
        J = quats.shape[2]
        no_keys = torch.zeros(B * K, n, dtype=torch.bool)
        identity = torch.zeros(B * K, n, J, 4, dtype=quats.dtype)
        identity[..., 0] = 1.0
        window_rendering = Rendering(
            fps,
            identity,
            torch.zeros(B * K, n, 3, dtype=root.dtype),
            no_keys[..., None].expand(-1, -1, J),
            no_keys,
        )
        out_starts = [min(int(round(s * r)), total - n) for s in starts]
    out_q, out_p = inbetween_tensors(
        model,
        *parts,
        config,
        callback,
        should_stop,
        per_clip,
        start,
        fill=(windows(fill_q), windows(fill_p)),
        rendering=window_rendering,
    )
    out_q, out_p = out_q.unflatten(0, (B, K)), out_p.unflatten(0, (B, K))
    sk = model.skeleton
    blended = [  # reconstruction's cross-fade of overlapping windows
        blend_windows(
            [Motion(sk, out_q[b, k].numpy(), out_p[b, k].numpy(), fps) for k in range(K)], out_starts, total
        )
        for b in checked(range(B), should_stop, "blending windows")
    ]
    q = torch.stack([torch.from_numpy(m.rotations) for m in blended]).to(quats.dtype)
    p = torch.stack([torch.from_numpy(m.root_positions) for m in blended]).to(root.dtype)
    if rendering is not None:
        quats, root = rendering.quats, rendering.root
        rotation_mask, root_mask = rendering.rotation_mask, rendering.root_mask
    done = []
    for b in checked(range(B), should_stop, "restoring keys"):  # each clip's own, as alone
        keys = [x[b : b + 1].clone() for x in (quats, root, rotation_mask, root_mask)]
        qb, pb = (
            restore_quats(q[b : b + 1].clone(), keys[0], keys[2]),
            restore_points(p[b : b + 1].clone(), keys[1], keys[3]),
        )
        stop_point(should_stop, "foot lock")
        done.append(((lock_feet(model, qb, pb, keys[2], fps) if foot_lock else qb), pb))
    return torch.cat([d[0] for d in done]), torch.cat([d[1] for d in done])


def keyframe_tensors(kf: Keyframes) -> tuple[torch.Tensor, ...]:
    """Dense (1, T, ...) float64 tensors and masks of keyframes (units as given): quats, root, masks."""
    T, J = kf.length, kf.skeleton.num_joints
    quats = torch.zeros(1, T, J, 4, dtype=torch.float64)
    quats[..., 0] = 1.0
    root = torch.zeros(1, T, 3, dtype=torch.float64)
    rot_mask = torch.zeros(1, T, J, dtype=torch.bool)
    root_mask = torch.zeros(1, T, dtype=torch.bool)
    f = torch.from_numpy(kf.frames)
    quats[0, f] = torch.from_numpy(kf.rotations).double()
    root[0, f] = torch.from_numpy(kf.root_positions).double()
    rot_mask[0, f] = torch.from_numpy(kf.rotation_mask)
    root_mask[0, f] = torch.from_numpy(kf.root_mask)
    return quats, root, rot_mask, root_mask


def slerp_fill(model: NeMFModel, kf: Keyframes) -> Motion:
    """The initialization of :func:`inbetween` as a motion, in metres."""
    quats, root, rot_mask, root_mask = keyframe_tensors(kf)
    keys = Motion(kf.skeleton, quats[0].numpy(), root[0].numpy(), kf.fps).to_units("m")
    q, p = slerp_fill_tensors(model, quats, torch.from_numpy(keys.root_positions)[None], rot_mask, root_mask)
    return keys.replace(rotations=q[0].numpy(), root_positions=p[0].numpy())


def inbetween(
    model: NeMFModel,
    keyframes: Keyframes,
    iterations: int | None = None,
    config: TTOConfig | None = None,
    callback: ProgressCallback | None = None,
    should_stop=None,
    start: str = "auto",
    foot_lock: bool = False,
    contact_weight: float | None = None,
    rig: Rig = "auto",
    method: str = "auto",
) -> Motion:
    """The full motion of ``keyframes.length`` frames through the keyframes, in the keyframes' units,
    after ``iterations`` TTO steps (None: ``config.iterations``, else the model's
    :func:`default_iterations`; both given must agree, see ``engine.task_config``), starting as
    ``start`` says (STARTS); ``foot_lock`` pins planted feet afterwards (:func:`lock_feet`). Keyframes
    longer than the model's clip are in-betweened in overlapping windows (:func:`inbetween_long_tensors`);
    keyframes at another frame rate are aimed at on the model's grid and the result rendered at theirs
    (``tasks.keyframe_rate``); keyframes on another rig come back on it (``rig``, :func:`inbetween_batch`).
    ``method`` (METHODS): the NeMF optimization, the transition model alone, or the transition model
    refined by the NeMF optimization (those two need a checkpoint with a transition model, and run on
    keyframes at the model's rate of at most its clip length), or ``auto`` (:func:`auto_method`: the
    checkpoint's chosen method where it can run, else the NeMF optimization). ``should_stop`` is checked between the
    steps of every stage (encoding the keys, each iteration, rendering each window, blending, restoring
    keys, retargeting); once it says stop, TaskStopped is raised (``optimization.stopping``)."""
    return inbetween_batch(
        model,
        [keyframes],
        iterations,
        config,
        callback,
        should_stop,
        start=start,
        foot_lock=foot_lock,
        contact_weight=contact_weight,
        rig=rig,
        method=method,
    )[0]


def inbetween_batch(
    model: NeMFModel,
    keyframe_sets: list[Keyframes],
    iterations: int | None = None,
    config: TTOConfig | None = None,
    callback: ProgressCallback | None = None,
    should_stop=None,
    clip_callback: ClipProgressCallback | None = None,
    start: str = "auto",
    foot_lock: bool = False,
    contact_weight: float | None = None,
    rig: Rig = "auto",
    method: str = "auto",
) -> list[Motion]:
    """:func:`inbetween` of several keyframe sets of one length in one batched optimization (the
    throughput of B windows together is well above B windows one after another). Each result is, bit for
    bit, what :func:`inbetween` gives for its set alone: each set is encoded and decoded as alone and its
    gradient is its own (``optimization.engine``); the callback sees the mean of the sets' losses,
    ``clip_callback`` each set's own loss (in the order of ``keyframe_sets``), and ``should_stop`` stops
    the whole batch.

    Sets may be on any rig that ``rig`` maps onto the model's skeleton (``tasks.rigs``), each its own:
    its keys go to the model's skeleton (``RigBinding.keyframes_to_model``), its result comes back on
    its rig with every value it gives restored exactly (``RigBinding.restore_keys``)."""
    if not keyframe_sets:
        return []
    lengths = {kf.length for kf in keyframe_sets}
    if len(lengths) > 1:
        raise TaskInputError(f"a batch needs keyframes of one length, got lengths {sorted(lengths)}")
    rates = sorted({kf.fps for kf in keyframe_sets})
    if len(rates) > 1:
        raise TaskInputError(f"a batch needs keyframes at one frame rate, got {rates} fps")
    for kf in keyframe_sets:
        check_keyframe_lengths(kf)
    bindings = [
        None if kf.skeleton.same_rig(model.skeleton) else binding(model, kf.skeleton, rig)
        for kf in keyframe_sets
    ]
    on_model = [kf if b is None else b.keyframes_to_model(kf) for kf, b in zip(keyframe_sets, bindings)]
    results = _inbetween_on_model(
        model,
        on_model,
        iterations,
        config,
        callback,
        should_stop,
        clip_callback,
        start,
        foot_lock,
        contact_weight,
        method,
    )
    step = stepper(should_stop, "retargeting")  # between the joints of the user rig
    return [
        out if b is None else b.restore_keys(b.from_model(out, step=step), kf, step=step).to_units(kf.units)
        for out, kf, b in checked(zip(results, keyframe_sets, bindings), should_stop, "retargeting")
    ]


def _inbetween_on_model(
    model: NeMFModel,
    keyframe_sets: list[Keyframes],
    iterations: int | None,
    config: TTOConfig | None,
    callback: ProgressCallback | None,
    should_stop,
    clip_callback: ClipProgressCallback | None,
    start: str,
    foot_lock: bool,
    contact_weight: float | None,
    method: str = "auto",
) -> list[Motion]:
    """:func:`inbetween_batch` of sets on the model's skeleton, of one length and rate."""
    for kf in keyframe_sets:
        model.check_skeleton(kf.skeleton)
    check_method(model, method)
    cfg = task_config(config, iterations, default_config(model))
    if contact_weight is not None:  # the foot-contact term's weight (None: the config's)
        cfg = replace(cfg, lambda_contact=contact_weight)
    fps = keyframe_sets[0].fps
    given = _dense_keys(keyframe_sets)  # at the keyframes' own rate
    rendering = None
    if fps != model.fps:  # aim at the keys on the model's grid, render and restore at their rate
        rendering = Rendering(fps, *given)
        given = _dense_keys([keyframes_at_rate(kf, model.fps) for kf in keyframe_sets])
    long = given[0].shape[1] > model.clip_length  # in overlapping windows
    if method == "auto":
        method = auto_method(model, given[0].shape[1], fps)
    if method != "nemf" and (long or rendering is not None):
        raise TaskInputError(
            f"method={method!r} takes keyframes at the model's {model.fps:g} fps of at most "
            f"{model.clip_length} frames; method='nemf' takes any rate and length"
        )
    complete = inbetween_long_tensors if long else inbetween_tensors
    extra = {} if method == "nemf" else {"method": method}
    out_q, out_p = complete(
        model,
        *given,
        cfg,
        callback,
        should_stop,
        clip_callback,
        start,
        foot_lock=foot_lock,
        rendering=rendering,
        **extra,
    )
    results = []
    for b, kf in enumerate(keyframe_sets):
        metres = kf.skeleton.scaled(unit_factor(kf.skeleton.units, "m"), "m")
        results.append(Motion(metres, out_q[b].numpy(), out_p[b].numpy(), fps).to_units(kf.units))
    return results


def _dense_keys(keyframe_sets: list[Keyframes]) -> tuple[torch.Tensor, ...]:
    """(quats (B, T, J, 4), root (B, T, 3) in metres, rotation_mask (B, T, J), root_mask (B, T)) of
    keyframe sets of one length and skeleton, in float64."""
    parts = [keyframe_tensors(kf) for kf in keyframe_sets]
    metres = [unit_factor(kf.skeleton.units, "m") for kf in keyframe_sets]
    quats = torch.cat([p[0] for p in parts])
    root = torch.cat([p[1] * k for p, k in zip(parts, metres)])
    return quats, root, torch.cat([p[2] for p in parts]), torch.cat([p[3] for p in parts])
