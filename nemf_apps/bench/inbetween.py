"""In-betweening benchmarks (docs/benchmarks.md sections 1 and 2): NeMF against Interp and Zero-Vel on the
same windows of a split, computed by the same code.

LAFAN1 protocol: windows of 65 frames every 40 frames of each file, canonicalized once (mean horizontal
root position removed, facing a fixed axis at frame 9), cut to 10 context frames, n transition frames
and one target frame; only the transition is scored (L2Q, L2P, NPSS on global joints).

NeMF protocol: the split's 128-frame clips with a centred gap (clip mode) or keyframes every k frames
plus the last (keyframe mode); errors on the missing frames only.

Both protocols score on the model's skeleton at its rate; the LAFAN1 protocol can also score the same
windows on another rig at another rate (a :class:`Scoring`, ``nemf_apps.bench.rig_inbetween``).

Methods are given as specs (:func:`parse_method`): ``Interp``, ``Zero-Vel``, or a NeMF variant as
comma-separated ``key=value`` pairs (start, iterations, contact, lock, checkpoint, label), so that one run
compares many variants on the same windows.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from nemf_apps.bench.metrics import (
    continuous_quats,
    foot_indices,
    foot_skating,
    geodesic_deg,
    l2_per_frame,
    npss,
)
from nemf_core.data.dataset import DatasetFolder
from nemf_core.features.representation import pelvis_frame_kinematics
from nemf_core.model.checkpoint import DEFAULT_CHECKPOINT, NeMFModel
from nemf_core.motion.fill import brackets, fill_points, fill_quats
from nemf_core.motion.kinematics import forward_kinematics
from nemf_core.motion.ops import heading_angles, up_index, yaw_matrix
from nemf_core.motion.skeleton import Skeleton, unit_factor
from nemf_core.optimization import TTOConfig
from nemf_core.rotations import matrix_to_quat, quat_to_matrix
from nemf_core.tasks.inbetween import METHODS as INBETWEEN_METHODS
from nemf_core.tasks.inbetween import STARTS, default_config, inbetween_tensors

WINDOW, OFFSET, CONTEXT = 65, 40, 10
"""LAFAN1 protocol: window length and spacing (frames), and context frames."""

METHODS = ("Zero-Vel", "Interp", "NeMF")
"""The methods compared when none are given: the baselines and NeMF at the model's defaults."""
BASELINES = ("Zero-Vel", "Interp")
GROUND_TRUTH = "Ground truth"

Completion = Callable[
    [torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor], tuple[torch.Tensor, torch.Tensor]
]
"""(quats (B, T, J, 4), root (B, T, 3), rotation mask (B, T, J), root mask (B, T)) -> completed (quats, root)."""


@dataclass(frozen=True)
class Windows:
    """Clips of one length on the model's skeleton, metres: local wxyz quats (N, T, J, 4), root (N, T, 3)."""

    quats: torch.Tensor
    root: torch.Tensor

    def __len__(self) -> int:
        return self.quats.shape[0]

    def subset(self, limit: int | None) -> Windows:
        """At most ``limit`` windows, evenly spaced over the whole set (so every part of the split counts)."""
        if not limit or limit >= len(self):
            return self
        idx = torch.from_numpy(np.linspace(0, len(self) - 1, limit).round().astype(np.int64))
        return Windows(self.quats[idx], self.root[idx])


def lafan_windows(model: NeMFModel, motions: Iterable, length: int = WINDOW, offset: int = OFFSET) -> Windows:
    """Every ``length``-frame window every ``offset`` frames of each motion (shorter motions give none),
    canonicalized: the mean horizontal root position over the window removed, and turned about the up
    axis so that the root faces the reference axis at the last context frame."""
    quats, roots = [], []
    for motion in motions:
        q, p = motion.rotations, motion.root_positions
        for s in range(0, motion.num_frames - length + 1, offset):
            quats.append(q[s : s + length])
            roots.append(p[s : s + length])
    if not quats:
        raise ValueError(f"no motion is {length} frames long")
    q = torch.from_numpy(np.stack(quats)).double()
    p = torch.from_numpy(np.stack(roots)).double()
    up = up_index(model.skeleton.up_axis)
    centre = p.mean(dim=1, keepdim=True)
    centre[..., up] = 0.0
    R_root = quat_to_matrix(q[:, :, 0])
    yaw = heading_angles(
        R_root[:, CONTEXT - 1],
        torch.as_tensor(model.profile.root_forward, dtype=torch.float64),
        model.skeleton.up_axis,
    )
    R = yaw_matrix(-yaw, model.skeleton.up_axis)  # (N, 3, 3)
    q = q.clone()
    q[:, :, 0] = matrix_to_quat(R[:, None] @ R_root)
    p = (p - centre) @ R.transpose(-1, -2)
    return Windows(q, p)


def skeleton_joints(
    skeleton: Skeleton, quats: torch.Tensor, root: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """World rotations (B, T, J, 3, 3) and positions (B, T, J, 3) of local quats and root positions on
    ``skeleton``, positions in metres (``root`` in metres)."""
    offsets = torch.as_tensor(skeleton.offsets * unit_factor(skeleton.units, "m"), dtype=quats.dtype)
    return forward_kinematics(quat_to_matrix(quats), root, offsets, skeleton.parents)


def global_joints(
    model: NeMFModel, quats: torch.Tensor, root: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """World rotations (B, T, J, 3, 3) and positions (B, T, J, 3) of local quats and root positions."""
    return skeleton_joints(model.skeleton, quats, root)


@dataclass(frozen=True)
class Scoring:
    """Where the LAFAN1 protocol scores its windows: the model's skeleton at the model's rate
    (:func:`model_scoring`), or another rig at another rate (``rig_inbetween.rig_scoring``).

    skeleton: the rig the metrics' forward kinematics runs on (any units; positions come in metres).
    fps: its frame rate; ``steps``: its frames per model frame (``fps / model.fps``).
    prepare: model windows (the model's skeleton and rate, metres) -> the same windows on ``skeleton``
        at ``fps`` (root in metres); ``chunk``: windows prepared at once for the L2P normalization.
    nemf: the NeMF completion on these windows, with :func:`nemf_completion`'s arguments.
    skating: foot skating (cm/frame) of positions (B, T, J, 3) over ``missing`` (T,) frames, and of the
        ground truth in its own rows; None: not scored (no ground-truth rows).
    rig: the rig's name in rows and tables (None: the model's skeleton, rows as they always were).
    """

    skeleton: Skeleton
    fps: float
    steps: float = 1.0
    prepare: Callable[[Windows], Windows] = lambda w: w
    chunk: int = 512
    nemf: Callable[..., Completion] | None = None
    skating: Callable[[torch.Tensor, torch.Tensor], float] | None = None
    rig: str | None = None

    @property
    def context(self) -> int:
        """The context frames at ``fps``: as many seconds as :data:`CONTEXT` model frames."""
        return self.frames(CONTEXT)

    def frames(self, n: int) -> int:
        """Frames at ``fps`` lasting as long as ``n`` model frames (rounded to whole frames)."""
        return round(n * self.steps)

    def joints(self, quats: torch.Tensor, root: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """World rotations and positions (metres) on the scoring skeleton."""
        return skeleton_joints(self.skeleton, quats, root)

    def row(self, n: int, J: int) -> dict:
        """What a row of a rig's scores says about where it was scored (nothing for the model's)."""
        if self.rig is None:
            return {}
        return {"rig": self.rig, "rig_fps": self.fps, "rig_joints": J, "gap_frames": self.frames(n)}


def model_scoring(model: NeMFModel) -> Scoring:
    """The LAFAN1 protocol as it always was: the model's skeleton at its rate, with foot skating."""
    return Scoring(
        model.skeleton,
        model.fps,
        nemf=nemf_completion,
        skating=lambda positions, missing: skating(model, positions, missing),
    )


def position_std(model: NeMFModel, windows: Windows, scoring: Scoring | None = None) -> torch.Tensor:
    """(J, 3) standard deviation of each global joint coordinate (metres) over every frame of the
    windows, on the scoring's rig and rate (None: the model's)."""
    scoring = scoring or model_scoring(model)
    # chunks bound the memory of forward kinematics over thousands of windows
    sums = torch.zeros(scoring.skeleton.num_joints, 3, dtype=torch.float64)
    squares = torch.zeros_like(sums)
    count = 0
    n = scoring.chunk
    for i in range(0, len(windows), n):
        w = scoring.prepare(Windows(windows.quats[i : i + n], windows.root[i : i + n]))
        _, P = scoring.joints(w.quats, w.root)
        sums += P.sum(dim=(0, 1))
        squares += P.square().sum(dim=(0, 1))
        count += P.shape[0] * P.shape[1]
    mean = sums / count
    return (squares / count - mean.square()).clamp_min(1e-12).sqrt()


# ---------------------------------------------------------------- completions


def zero_velocity(quats, root, rotation_mask, root_mask):
    """Every missing frame repeats the last observed frame before it (the first if none is before)."""
    lo, _, _ = brackets(root_mask)
    q = quats.gather(1, lo[..., None, None].expand(-1, -1, *quats.shape[2:]))
    p = root.gather(1, lo[..., None].expand(-1, -1, 3))
    return q, p


def interpolation(quats, root, rotation_mask, root_mask):
    """Shortest-path SLERP of every local quaternion and LERP of the root position between observed frames."""
    return fill_quats(quats, rotation_mask), fill_points(root, root_mask)


def nemf_completion(
    model: NeMFModel,
    config: TTOConfig,
    batch_size: int = 64,
    progress: Callable[[int], None] | None = None,
    start: str = "auto",
    foot_lock: bool = False,
    method: str = "nemf",
) -> Completion:
    """NeMF in-betweening (test-time optimization of ``config.iterations`` from ``start``, one of STARTS,
    then a foot lock where ``foot_lock``) in batches of ``batch_size``; ``method`` (``tasks.inbetween.
    METHODS``): or the transition model alone, or refined by the optimization."""
    extra = {"foot_lock": True} if foot_lock else {}  # passed only when asked for
    if method != "nemf":
        extra["method"] = method

    def complete(quats, root, rotation_mask, root_mask):
        outs = []
        for i in range(0, quats.shape[0], batch_size):
            s = slice(i, i + batch_size)
            outs.append(
                inbetween_tensors(
                    model, quats[s], root[s], rotation_mask[s], root_mask[s], config, start=start, **extra
                )
            )
            if progress is not None:
                progress(min(i + batch_size, quats.shape[0]))
        return torch.cat([o[0] for o in outs]), torch.cat([o[1] for o in outs])

    return complete


# ---------------------------------------------------------------- method specs

SPEC_KEYS = ("method", "start", "iterations", "lr", "contact", "lock", "checkpoint", "label")
"""The keys of a NeMF variant's spec."""


class MethodSpecError(ValueError):
    """A method spec that cannot be read or used; the message names the spec and the key."""


@dataclass(frozen=True)
class MethodSpec:
    """One method as given: a baseline (``kind`` "Zero-Vel" or "Interp") or a NeMF variant. None: not
    given (the command's default)."""

    text: str
    kind: str = "NeMF"
    method: str | None = None
    start: str | None = None
    iterations: int | None = None
    lr: float | None = None
    contact: float | None = None
    lock: bool = False
    checkpoint: Path | None = None
    label: str | None = None


def parse_method(text: str) -> MethodSpec:
    """A method spec: ``Interp``, ``Zero-Vel``, ``NeMF`` (the defaults), or comma-separated ``key=value``
    pairs of a NeMF variant, keys :data:`SPEC_KEYS`: ``method=nemf|transition|transition+nemf``
    (``tasks.inbetween.METHODS``), ``start=auto|encoder|slerp``, ``iterations=N``,
    ``lr=X`` (TTOConfig.lr), ``contact=W`` (TTOConfig.lambda_contact; unset keys take the model's
    in-betweening defaults, ``tasks.inbetween.default_config``), ``lock=0|1`` (foot lock afterwards),
    ``checkpoint=PATH``, ``label=TEXT``. MethodSpecError names the spec and the bad key."""
    spec = text.strip()
    for name in (*BASELINES, "NeMF"):
        if spec.lower() == name.lower():
            return MethodSpec(text, kind=name)
    if not spec:
        raise MethodSpecError("empty method spec: give Interp, Zero-Vel, NeMF or key=value pairs")
    values: dict = {}
    for item in spec.split(","):
        key, sep, value = (part.strip() for part in item.partition("="))
        if not sep:
            raise MethodSpecError(
                f"method {text!r}: {item.strip()!r} is not key=value (keys: {', '.join(SPEC_KEYS)}; "
                "or the whole spec Interp, Zero-Vel or NeMF)"
            )
        if key not in SPEC_KEYS:
            raise MethodSpecError(f"method {text!r}: unknown key {key!r} (keys: {', '.join(SPEC_KEYS)})")
        if key in values:
            raise MethodSpecError(f"method {text!r}: key {key!r} is given twice")
        values[key] = _spec_value(text, key, value)
    return MethodSpec(text, **values)


def _spec_value(text: str, key: str, value: str):
    def bad(expected: str) -> MethodSpecError:
        return MethodSpecError(f"method {text!r}: {key}={value!r}, expected {expected}")

    if key == "start":
        if value not in STARTS:
            raise bad(" or ".join(STARTS))
        return value
    if key == "method":
        if value not in INBETWEEN_METHODS:
            raise bad(" or ".join(INBETWEEN_METHODS))
        return value
    if key == "iterations":
        try:
            n = int(value)
        except ValueError:
            raise bad("a whole number >= 0") from None
        if n < 0:
            raise bad("a whole number >= 0")
        return n
    if key in ("contact", "lr"):
        try:
            w = float(value)
        except ValueError:
            raise bad("a number >= 0") from None
        if not (math.isfinite(w) and w >= 0):
            raise bad("a number >= 0")
        return w
    if key == "lock":
        if value not in ("0", "1"):
            raise bad("0 or 1")
        return value == "1"
    if not value:
        raise bad("a non-empty value")
    return Path(value) if key == "checkpoint" else value


@dataclass(frozen=True)
class Variant:
    """A method ready to run: its label, and for NeMF the model, TTO settings, start and foot lock."""

    label: str
    spec: MethodSpec
    model: NeMFModel | None = None
    config: TTOConfig | None = None
    start: str = "auto"
    lock: bool = False
    checkpoint: Path | None = None
    """The checkpoint file where not the command's default (None: the default)."""
    method: str = "nemf"

    @property
    def is_nemf(self) -> bool:
        return self.model is not None

    def describe(self) -> str:
        """The variant's settings as a spec (``start=...,iterations=...`` and what differs from the defaults)."""
        if not self.is_nemf:
            return self.label
        assert self.config is not None
        parts = [f"start={self.start}", f"iterations={self.config.iterations}", f"lr={self.config.lr:g}"]
        if self.method != "nemf":
            parts.insert(0, f"method={self.method}")
        if self.config.lambda_contact:
            parts.append(f"contact={self.config.lambda_contact:g}")
        if self.lock:
            parts.append("lock=1")
        if self.checkpoint is not None:
            parts.append(f"checkpoint={self.checkpoint}")
        return ",".join(parts)


def checkpoint_key(path: Path | None) -> Path:
    """The file a checkpoint option names (None: the bundled model), resolved: the cache key of a model."""
    return Path(path if path is not None else DEFAULT_CHECKPOINT).expanduser().resolve()


def resolve_methods(
    specs: Sequence[MethodSpec],
    load: Callable[[Path | None], NeMFModel],
    checkpoint: Path | None = None,
    iterations: int | None = None,
    bf16: bool = False,
) -> list[Variant]:
    """The variants of ``specs``: each NeMF variant's model is ``load(path)`` of its checkpoint (else the
    command's ``checkpoint``, None: the bundled model), once per file; its iterations the spec's, else
    ``iterations``, else the model's :func:`default_iterations`; its label the spec's, else one built from
    the keys given (``NeMF slerp+600``, ``+contact``, ``+lock``, the checkpoint's stem where not the
    default). MethodSpecError for a start the checkpoint cannot give, or two methods with one label."""
    models: dict[Path, NeMFModel] = {}
    default_key = checkpoint_key(checkpoint)

    def model_of(path: Path | None) -> NeMFModel:
        key = checkpoint_key(path)
        if key not in models:
            models[key] = load(path)
        return models[key]

    out: list[Variant] = []
    for spec in specs:
        if spec.kind != "NeMF":
            out.append(Variant(spec.label or spec.kind, spec))
            continue
        own = spec.checkpoint is not None and checkpoint_key(spec.checkpoint) != default_key
        model = model_of(spec.checkpoint if own else checkpoint)
        start = spec.start or "auto"
        method = spec.method or "nemf"
        if method != "nemf" and getattr(model, "transition", None) is None:
            name = checkpoint_key(spec.checkpoint if own else checkpoint).name
            raise MethodSpecError(
                f"method {spec.text!r}: method={method}, but {name} has no transition model"
            )
        if start == "encoder" and model.keyframe_encoder is None:
            name = checkpoint_key(spec.checkpoint if own else checkpoint).name
            raise MethodSpecError(f"method {spec.text!r}: start=encoder, but {name} has no keyframe encoder")
        n = spec.iterations if spec.iterations is not None else iterations
        base = default_config(model)
        n = base.iterations if n is None else n
        cfg = replace(base, iterations=n, bf16=bf16)
        if spec.contact is not None:
            cfg = replace(cfg, lambda_contact=spec.contact)
        if spec.lr is not None:
            cfg = replace(cfg, lr=spec.lr)
        label = spec.label
        if label is None:
            label = {"transition": "Transition", "transition+nemf": f"Transition+NeMF {n}"}.get(
                method, "NeMF"
            )
            if method == "nemf" and (spec.start is not None or spec.iterations is not None):
                label += f" {start}+{n}"
            if spec.lr is not None:
                label += f" lr{spec.lr:g}"
            if spec.contact is not None:
                label += "+contact" if spec.contact == 1 else f"+contact{spec.contact:g}"
            if spec.lock:
                label += "+lock"
            if own:
                label += f" ({spec.checkpoint.stem})"
        out.append(
            Variant(label, spec, model, cfg, start, spec.lock, spec.checkpoint if own else None, method)
        )
    seen: dict[str, str] = {GROUND_TRUTH: "the ground-truth rows"}
    for v in out:
        if v.label in seen:
            raise MethodSpecError(
                f"method {v.spec.text!r}: its label {v.label!r} is taken by {seen[v.label]}; give label=..."
            )
        seen[v.label] = f"method {v.spec.text!r}"
    return out


def completions(
    variants: Sequence[Variant],
    batch_size: int = 64,
    progress: Callable[[str, int], None] | None = None,
    scoring: Scoring | None = None,
) -> dict[str, Completion]:
    """label -> completion of each variant; ``progress(label, windows done)`` after each NeMF batch.
    NeMF runs as ``scoring.nemf`` (None: :func:`nemf_completion`, on the model's skeleton)."""
    make = nemf_completion if scoring is None or scoring.nemf is None else scoring.nemf
    out: dict[str, Completion] = {}
    for v in variants:
        if not v.is_nemf:
            out[v.label] = zero_velocity if v.spec.kind == "Zero-Vel" else interpolation
            continue
        assert v.model is not None and v.config is not None
        report = None if progress is None else (lambda k, label=v.label: progress(label, k))
        extra = {} if v.method == "nemf" else {"method": v.method}
        out[v.label] = make(v.model, v.config, batch_size, report, v.start, v.lock, **extra)
    return out


def _timed(complete: Completion, *args) -> tuple[tuple[torch.Tensor, torch.Tensor], float]:
    """The completion's output and its wall-clock seconds."""
    t0 = time.perf_counter()
    out = complete(*args)
    return out, time.perf_counter() - t0


# ---------------------------------------------------------------- LAFAN1 protocol


class TransitionError(ValueError):
    """A LAFAN1 transition length that the windows cannot hold."""


def lafan_masks(T: int, J: int, n: int, B: int, context: int = CONTEXT) -> tuple[torch.Tensor, torch.Tensor]:
    """Masks (B, T, J) and (B, T) observing the ``context`` frames and the target frame ``context + n``."""
    observed = torch.zeros(T, dtype=torch.bool)
    observed[:context] = True
    observed[context + n] = True
    return observed[None, :, None].expand(B, T, J).clone(), observed[None].expand(B, T).clone()


def transition_frames(T: int, n: int, context: int = CONTEXT) -> torch.Tensor:
    """(T,) the n transition frames of a LAFAN1 window (after the context, before the target)."""
    missing = torch.zeros(T, dtype=torch.bool)
    missing[context : context + n] = True
    return missing


def transition_scores(
    scoring: Scoring,
    pred: tuple[torch.Tensor, torch.Tensor],
    true: tuple[torch.Tensor, torch.Tensor],
    n: int,
    std: torch.Tensor,
) -> dict[str, float]:
    """L2Q, L2P and NPSS of the n transition frames after the scoring's context, on its skeleton's global
    joints (quaternion signs made continuous over the whole clip first, separately for prediction and
    truth; positions in metres over ``std``), and the prediction's foot skating (cm/frame) over the
    transition where the scoring has one, as in :func:`nemf_scores`."""
    Gp, Pp = scoring.joints(*pred)
    Gt, Pt = scoring.joints(*true)
    qp, qt = continuous_quats(Gp), continuous_quats(Gt)
    c = scoring.context
    s = slice(c, c + n)
    out = {
        "L2Q": float(l2_per_frame(qp[:, s], qt[:, s]).mean()),
        "L2P": float(l2_per_frame(Pp[:, s] / std, Pt[:, s] / std).mean()),
        "NPSS": float(npss(qp[:, s].flatten(2), qt[:, s].flatten(2))),
    }
    if scoring.skating is not None:
        out["foot_skating_cm"] = scoring.skating(Pp, transition_frames(Pp.shape[1], n, c))
    return out


def lafan_scores(
    model: NeMFModel,
    pred: tuple[torch.Tensor, torch.Tensor],
    true: tuple[torch.Tensor, torch.Tensor],
    n: int,
    std: torch.Tensor,
) -> dict[str, float]:
    """:func:`transition_scores` on the model's skeleton (with foot skating)."""
    return transition_scores(model_scoring(model), pred, true, n, std)


def benchmark_lafan(
    model: NeMFModel,
    windows: Windows,
    std: torch.Tensor,
    methods: dict[str, Completion],
    transitions: Sequence[int] = (5, 15, 30, 45),
    scoring: Scoring | None = None,
) -> list[dict]:
    """Rows {protocol, transition, method, windows, L2Q, L2P, NPSS, foot_skating_cm, seconds} for every
    transition length and method (``seconds``: the method's wall-clock seconds over all the windows
    divided by their number), and a "Ground truth" row per transition with only its foot skating.

    ``windows`` on the model's skeleton at its rate; with a ``scoring`` (None: the model's), they are
    prepared for it first (its rig and rate: context and transition as many seconds as ``CONTEXT`` and n
    model frames), ``methods`` complete them there (``completions(..., scoring=scoring)``) and ``std`` is
    its :func:`position_std`; its rows say where they were scored (:meth:`Scoring.row`)."""
    scoring = scoring or model_scoring(model)
    windows = scoring.prepare(windows)
    rows = []
    B, length, J = windows.quats.shape[:3]
    c = scoring.context
    for n in transitions:
        if n < 1 or c + scoring.frames(n) + 1 > length:
            raise TransitionError(
                f"a transition of {n} frames needs 1 to {length - c - 1} frames at {scoring.fps:g} fps "
                f"(windows of {length}, {c} context frames), not {scoring.frames(n)}"
            )
    for n in transitions:
        gap = scoring.frames(n)
        T = c + gap + 1
        true = (windows.quats[:, :T], windows.root[:, :T])
        rot_mask, root_mask = lafan_masks(T, J, gap, B, c)
        base = {"protocol": "lafan1", "transition": n, **scoring.row(n, J)}
        for name, complete in methods.items():
            pred, seconds = _timed(complete, true[0], true[1], rot_mask, root_mask)
            rows.append(
                {
                    **base,
                    "method": name,
                    "windows": B,
                    **transition_scores(scoring, pred, true, gap, std),
                    "seconds": seconds / B,
                }
            )
        if scoring.skating is not None:
            truth = scoring.skating(scoring.joints(*true)[1], transition_frames(T, gap, c))
            rows.append({**base, "method": GROUND_TRUTH, "windows": B, "foot_skating_cm": truth})
    return rows


# ---------------------------------------------------------------- NeMF protocol


def nemf_mask(mode: str, size: int, T: int) -> torch.Tensor:
    """(T,) observed frames: ``gap`` a centred gap of ``size`` frames; ``keyframes`` every ``size`` frames plus the last."""
    observed = torch.zeros(T, dtype=torch.bool)
    if mode == "gap":
        start = (T - size) // 2
        observed[:] = True
        observed[start : start + size] = False
    elif mode == "keyframes":
        observed[::size] = True
        observed[-1] = True
    else:
        raise ValueError(f"unknown mode {mode!r}")
    return observed


def nemf_scores(model: NeMFModel, pred, true, missing: torch.Tensor) -> dict[str, float]:
    """Errors over the ``missing`` (T,) frames: local rotation of non-root joints (deg), root-relative
    position (cm), root orientation (deg), translation (cm), foot skating (cm/frame) of the prediction."""
    sk = model.skeleton
    offsets = torch.as_tensor(sk.offsets, dtype=pred[0].dtype)
    Rp, Rt = quat_to_matrix(pred[0]), quat_to_matrix(true[0])
    _, Pp = pelvis_frame_kinematics(Rp, offsets, sk.parents)
    _, Pt = pelvis_frame_kinematics(Rt, offsets, sk.parents)
    m = missing
    _, Wp = forward_kinematics(Rp, pred[1], offsets, sk.parents)
    return {
        "rotation_deg": float(geodesic_deg(Rp[:, m, 1:], Rt[:, m, 1:]).mean()),
        "position_cm": float(100 * (Pp[:, m] - Pt[:, m]).norm(dim=-1).mean()),
        "orientation_deg": float(geodesic_deg(Rp[:, m, 0], Rt[:, m, 0]).mean()),
        "translation_cm": float(100 * (pred[1][:, m] - true[1][:, m]).norm(dim=-1).mean()),
        "foot_skating_cm": skating(model, Wp, m),
    }


def skating(model: NeMFModel, positions: torch.Tensor, missing: torch.Tensor) -> float:
    """Mean foot skating (cm/frame) of world joint positions (B, T, J, 3) over the frame steps into,
    within and out of the ``missing`` (T,) frames."""
    sk = model.skeleton
    steps = missing[1:] | missing[:-1]
    return float(
        foot_skating(
            positions,
            foot_indices(sk, model.profile),
            model.profile.contact_heights,
            sk.up_axis,
            steps.expand(positions.shape[0], -1),
        ).mean()
    )


def truth_skating(model: NeMFModel, true, missing: torch.Tensor) -> float:
    """Foot skating (cm/frame) of the ground truth over the same frames, for reference."""
    return skating(model, global_joints(model, *true)[1], missing)


def benchmark_nemf_protocol(
    model: NeMFModel,
    clips: Windows,
    methods: dict[str, Completion],
    gaps: Sequence[int] = (10, 20, 30),
    keyframe_steps: Sequence[int] = (5, 10, 15, 20),
) -> list[dict]:
    """Rows {protocol, mode, size, method, errors..., seconds, clips} for every gap, keyframe spacing and
    method (``seconds`` per clip, as in :func:`benchmark_lafan`; and a "Ground truth" row with only its
    foot skating)."""
    rows = []
    B, T, J = clips.quats.shape[:3]
    true = (clips.quats, clips.root)
    for mode, sizes in (("gap", gaps), ("keyframes", keyframe_steps)):
        for size in sizes:
            observed = nemf_mask(mode, size, T)
            missing = ~observed
            rot_mask = observed[None, :, None].expand(B, T, J).clone()
            root_mask = observed[None].expand(B, T).clone()
            base = {"protocol": "nemf", "mode": mode, "size": size, "clips": B}
            for name, complete in methods.items():
                pred, seconds = _timed(complete, true[0], true[1], rot_mask, root_mask)
                rows.append(
                    {
                        **base,
                        "method": name,
                        **nemf_scores(model, pred, true, missing),
                        "seconds": seconds / B,
                    }
                )
            rows.append(
                {**base, "method": GROUND_TRUTH, "foot_skating_cm": truth_skating(model, true, missing)}
            )
    return rows


def split_clips(dataset: DatasetFolder, split: str) -> Windows:
    """The split's full clips (canonical at their first frame) as local quats and root positions."""
    c = dataset.clips(split)
    return Windows(
        torch.from_numpy(np.array(c["rotations"])).double(),
        torch.from_numpy(np.array(c["root_positions"])).double(),
    )


def methods_for(
    model: NeMFModel, iterations: int | None = None, batch_size: int = 64, bf16: bool = False, progress=None
) -> dict[str, Completion]:
    """The default methods (:data:`METHODS`): Zero-Vel, Interp, and NeMF with ``iterations`` of TTO
    (None: the model's :func:`default_iterations`)."""
    variants = resolve_methods(
        [parse_method(m) for m in METHODS], lambda _: model, iterations=iterations, bf16=bf16
    )
    report = None if progress is None else (lambda _, k: progress(k))
    return completions(variants, batch_size, report)


# ---------------------------------------------------------------- output


def write_csv(rows: list[dict], path) -> None:
    """Every row, one column per key that any row has."""
    import csv

    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)


def _seconds(s: float) -> str:
    return f"{s:.3g}"


def _labels(rows: list[dict]) -> list[str]:
    """The methods of ``rows`` in the order they first appear, the ground truth last."""
    names = list(dict.fromkeys(r["method"] for r in rows if r["method"] != GROUND_TRUTH))
    return names + ([GROUND_TRUTH] if any(r["method"] == GROUND_TRUTH for r in rows) else [])


def format_tables(rows: list[dict], split: str, setup: str) -> list[str]:
    """Markdown tables: LAFAN1 metrics, foot skating and seconds by transition, one row per method, then
    each NeMF variant's L2Q and L2P over Interp's (a pair of tables per rig and rate the rows were
    scored on, in the rows' order); NeMF-protocol errors and seconds by mode and method."""
    out: list[str] = []
    lafan = [r for r in rows if r["protocol"] == "lafan1"]
    for where in dict.fromkeys((r.get("rig"), r.get("rig_fps")) for r in lafan):
        out += _lafan_tables([r for r in lafan if (r.get("rig"), r.get("rig_fps")) == where], split, setup)
    nemf = [r for r in rows if r["protocol"] == "nemf"]
    if nemf:
        out += [f"NeMF protocol, {nemf[0]['clips']} {split} clips, errors on the missing frames, {setup}", ""]
        out += [
            "| mode | method | rotation (deg) | position (cm) | root orientation (deg) | translation (cm) | foot skating (cm/frame) | s per in-betweening |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for r in nemf:
            mode = f"gap {r['size']}" if r["mode"] == "gap" else f"keyframes every {r['size']}"
            if r["method"] == GROUND_TRUTH:
                out.append(f"| {mode} | ground truth | | | | | {r['foot_skating_cm']:.3f} | |")
            else:
                out.append(
                    f"| {mode} | {r['method']} | {r['rotation_deg']:.2f} | {r['position_cm']:.2f} | {r['orientation_deg']:.2f} "
                    f"| {r['translation_cm']:.2f} | {r['foot_skating_cm']:.3f} | {_seconds(r['seconds'])} |"
                )
    return out


def interp_ratios(lafan: list[dict]) -> dict[tuple[str, int, str], float]:
    """(method, transition, "L2Q" or "L2P") -> the method's error over Interp's, of LAFAN1 rows scored in
    one place (Interp's own: 1)."""
    interp = {r["transition"]: r for r in lafan if r["method"] == "Interp"}
    out = {}
    for r in lafan:
        base = interp.get(r["transition"], {})
        for m in ("L2Q", "L2P"):
            if r.get(m) is not None and base.get(m):
                out[r["method"], r["transition"], m] = r[m] / base[m]
    return out


def _lafan_tables(lafan: list[dict], split: str, setup: str) -> list[str]:
    """The LAFAN1 tables of rows scored in one place (the model's skeleton, or one rig at one rate)."""
    out: list[str] = []
    first = lafan[0]
    ns = sorted({r["transition"] for r in lafan})
    by = {(r["method"], r["transition"]): r for r in lafan}
    names = _labels(lafan)
    columns = [("L2Q", "L2Q", ".3f"), ("L2P", "L2P", ".3f"), ("NPSS", "NPSS", ".4f")]
    columns += [("foot_skating_cm", "skating", ".3f"), ("seconds", "s", "")]
    columns = [c for c in columns if any(c[0] in r for r in lafan)]
    rig = first.get("rig")
    if rig is None:
        where = ""
        out += [f"LAFAN1 protocol, {first['windows']} {split} windows of {WINDOW} frames, {setup}", ""]
    else:
        fps, joints = first["rig_fps"], first["rig_joints"]
        where = f" ({rig} rig, {fps:g} fps)"
        gap_frames = {r["transition"]: r["gap_frames"] for r in lafan}
        gaps = ", ".join(f"{n}: {gap_frames[n]}" for n in ns)
        out += [
            f"LAFAN1 protocol on the {rig} rig ({joints} joints) at {fps:g} fps, {first['windows']} {split} "
            f"windows of {WINDOW} model frames retargeted to it, {setup}",
            "",
            f"transition n: as long as n model frames; gap frames at {fps:g} fps: {gaps}",
            "",
        ]
    head = " | ".join(f"{title} {n}" for _, title, _ in columns for n in ns)
    out += [f"| method | {head} |", "|---" * (1 + len(columns) * len(ns)) + "|"]
    for name in names:
        cells = []
        for key, _, fmt in columns:
            for n in ns:
                v = by.get((name, n), {}).get(key)
                cells.append("" if v is None else _seconds(v) if key == "seconds" else format(v, fmt))
        out.append(f"| {name} | " + " | ".join(cells) + " |")
    if rig is None:
        out += [
            "",
            "L2Q, L2P, NPSS and skating (foot skating, cm/frame) over the transition frames; "
            "s: wall-clock seconds per in-betweening",
            "",
        ]
    else:
        out += [
            "",
            f"over the gap frames at {fps:g} fps, on the rig's {joints} joints: L2Q of their global rotations, "
            "L2P of their global positions (metres, each coordinate over its standard deviation in the train "
            f"windows retargeted likewise), NPSS of their global rotations at {fps:g} fps (a spectrum up to "
            f"{fps / 2:g} Hz: not comparable with NPSS at the model's rate); no foot skating on the rig; "
            "s: wall-clock seconds per in-betweening (NeMF: on the rig, mapped to the model and back)",
            "",
        ]
    variants = [n for n in names if n not in (*BASELINES, GROUND_TRUTH)]
    if variants and "Interp" in names:
        out += [f"LAFAN1 protocol{where}, each NeMF variant's error over Interp's (below x1.00: better)", ""]
        head = " | ".join(f"{m} {n}" for m in ("L2Q", "L2P") for n in ns)
        out += [f"| method / Interp | {head} |", "|---" * (1 + 2 * len(ns)) + "|"]
        ratio = interp_ratios(lafan)
        for name in variants:
            cells = [
                "" if (r := ratio.get((name, n, m))) is None else f"x{r:.2f}"
                for m in ("L2Q", "L2P")
                for n in ns
            ]
            out.append(f"| {name} | " + " | ".join(cells) + " |")
        out.append("")
    return out
