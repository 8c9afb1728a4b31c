"""Training the transition model (``model.transition``): in-betweening as a correction of interpolation.

Each step takes B random training clips (drawn with replacement; with ``mirror``, their left/right
mirror images are clips too) and one window pattern for the batch (:data:`PATTERNS`): a window of T
frames at a random start in each clip, with what a user would give in it. The window is filled and
turned to face forward at its first frame exactly as :func:`model.transition.transition_fill` does
(``canonical_fill``; the captured window takes the same turn), the network corrects the fill, and the
result is compared with the captured window over the frames that are not wholly given (at a frame with
every rotation and the root given, the keys are restored whatever the network says, so scoring it
would only dilute the loss with frames that the fill already has right): L1 of the local rotations' 6D, of
the global rotations' 6D, of the global (FK) joint positions (m) and their velocities (m/s), of the
root position (m), and the BCE of the contact logits against the dataset's contacts
(:class:`TransitionTrainConfig` weights them).

Validation uses fixed windows of the val split (seeded by ``seed + 1``; every val clip once with every
pattern), the same at every evaluation; ``val_pose`` is the validation loss without the contact term,
``val_pose_<pattern>`` the same over one pattern's windows (``val_pose_lafan1`` follows the LAFAN1
benchmark), and the ``val_fill_*`` columns of the log score the interpolation itself (what an untrained
model gives) on the same windows: ``val_fill_pose`` is the figure to beat (``val_fill_total`` counts the
interpolation's contact term as an even guess, 0.1 x log 2).

Files in the run folder (re-running the same command resumes):
    state.pt          weights, optimizer, RNG states, step and log after the latest evaluation
                      (tensors only, loaded with ``weights_only=True``)
    best.safetensors  the base checkpoint with the transition model of the lowest validation loss
                      (``model.checkpoint.add_transition``)
    log.csv           one row per evaluation (each epoch, and where the run stops): step, losses, minutes
    curves.png        training and validation loss per epoch
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import torch
import torch.nn.functional as F

from nemf_core.cpu import use_bf16
from nemf_core.data.dataset import DatasetFolder
from nemf_core.model.checkpoint import NeMFModel, add_transition, load_checkpoint
from nemf_core.model.transition import TransitionConfig, TransitionModel, apply_transition, canonical_fill
from nemf_core.motion.kinematics import forward_kinematics
from nemf_core.rotations import matrix_to_quat, matrix_to_sixd
from nemf_core.training.data import load_clips
from nemf_core.training.keyframes import clip_rotations
from nemf_core.training.trainer import plot_curves, write_log

PATTERNS = {"lafan1": 0.75, "every": 0.15, "partial": 0.05, "root_only": 0.05}
"""The window patterns and how often a batch draws each:

- ``lafan1``: 10 context frames, a gap of 5-60 frames and one target frame (T = 16-71), whole poses;
- ``every``: whole-pose keys every 5-30 frames and at the last frame, over the whole clip (128 frames)
  or, half the time, a window of 24-128 frames (the NeMF protocol's sparse keyframes);
- ``partial``: as ``every``, but each key gives each joint's rotation with probability 1/2 and the
  root position with probability 0.7;
- ``root_only``: as ``every``, keys that give only the root's position and orientation.

The first frame always gives the root's position and orientation (the frame the window is turned to).
The weights favour LAFAN1 windows: they are short (cheap) and what the in-betweening benchmark scores; a
run on the AMD EPYC AVX2 machine with the old mix (0.55 / 0.2 / 0.15 / 0.1, and 0.4 / 0.3 / 0.15 / 0.15
before it) was still no better than interpolation on LAFAN1 windows after 1,200 steps, while LAFAN1
windows alone beat it by x0.81 after 600 steps of a smaller model.
"""


@dataclass(frozen=True)
class TransitionTrainConfig:
    """Optimization settings of the transition model."""

    epochs: int = 60
    steps_per_epoch: int | None = None
    """Steps between evaluations (None: training clips // batch_size, one pass's worth)."""
    steps: int | None = None
    """Stop after this many steps in all (None: epochs x steps_per_epoch)."""
    batch_size: int = 32
    lr: float = 1e-3
    """Peak learning rate (AdamW): linear warm-up over ``warmup_steps``, then cosine decay to a tenth
    of it at the planned last step."""
    warmup_steps: int = 200
    weight_decay: float = 0.01
    grad_clip: float = 1.0
    lambda_rot: float = 1.0
    lambda_global_rot: float = 1.0
    lambda_pos: float = 1.0
    lambda_vel: float = 0.1
    lambda_root: float = 1.0
    lambda_contact: float = 0.1
    mirror: bool = True
    bf16: bool | None = None
    """bfloat16 autocast through ``nemf_core.cpu.use_bf16``: None where the CPU has bfloat16 hardware."""
    seed: int = 0
    patterns: dict[str, float] = field(default_factory=lambda: dict(PATTERNS))
    """How often a batch draws each window pattern (:data:`PATTERNS`' names, weights >= 0, not all 0)."""

    def __post_init__(self) -> None:
        unknown = set(self.patterns) - set(PATTERNS)
        if unknown:
            raise ValueError(f"unknown window patterns {sorted(unknown)}; known: {list(PATTERNS)}")
        weights = list(self.patterns.values())
        if any(not math.isfinite(w) or w < 0 for w in weights) or not sum(weights) > 0:
            raise ValueError(f"pattern weights must be finite, at least 0 and not all 0: {self.patterns}")

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class TransitionRun:
    """A training run: dataset folder ``data``, run folder ``out``, the ``base`` checkpoint whose
    skeleton, fill (mean pose) and frame rate the model is for, sizes ``model`` and settings ``train``.
    ``max_minutes`` stops the run (resumable) after an evaluation past that time; ``log`` gets one line
    per evaluation."""

    data: Path
    out: Path
    base: Path
    model: TransitionConfig = TransitionConfig()
    train: TransitionTrainConfig = TransitionTrainConfig()
    max_minutes: float | None = None
    log: Callable[[str], None] | None = None


def _int(gen: torch.Generator, lo: int, hi: int) -> int:
    """A uniform integer in [lo, hi]."""
    return int(torch.randint(lo, hi + 1, (1,), generator=gen))


def window_length(kind: str, clip_length: int, gen: torch.Generator) -> int:
    """The window length T of a batch of pattern ``kind`` (:data:`PATTERNS`) on clips of ``clip_length``."""
    if kind == "lafan1":
        return min(clip_length, 10 + _int(gen, 5, 60) + 1)
    if kind in ("every", "partial", "root_only"):
        return clip_length if bool(torch.rand(1, generator=gen) < 0.5) else _int(gen, 24, clip_length)
    raise ValueError(f"unknown pattern {kind!r}; known: {list(PATTERNS)}")


def window_masks(kind: str, T: int, J: int, gen: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """One window's keys: rotation mask (T, J) and root mask (T,), booleans, of pattern ``kind``."""
    jm = torch.zeros(T, J, dtype=torch.bool)
    rm = torch.zeros(T, dtype=torch.bool)
    if kind == "lafan1":
        keys = [*range(min(10, T - 1)), T - 1]
        jm[keys], rm[keys] = True, True
        return jm, rm
    k = _int(gen, 5, 30)
    for f in sorted({*range(0, T, k), T - 1}):
        if kind == "every":
            jm[f], rm[f] = True, True
        elif kind == "partial":
            jm[f] = torch.rand(J, generator=gen) < 0.5
            rm[f] = bool(torch.rand(1, generator=gen) < 0.7)
        elif kind == "root_only":
            jm[f, 0], rm[f] = True, True
        else:
            raise ValueError(f"unknown pattern {kind!r}; known: {list(PATTERNS)}")
    jm[0, 0], rm[0] = True, True
    return jm, rm


@dataclass
class Windows:
    """A batch's windows: clip indices (B,), starts (B,), masks (B, T, J) and (B, T), and its pattern."""

    clips: torch.Tensor
    starts: torch.Tensor
    rotation_mask: torch.Tensor
    root_mask: torch.Tensor
    kind: str


def sample_windows(clips: torch.Tensor, clip_length: int, J: int, gen: torch.Generator, kind: str) -> Windows:
    """Windows of one pattern, one per clip index of ``clips`` (B,), each at its own random start."""
    T = window_length(kind, clip_length, gen)
    starts = torch.randint(0, clip_length - T + 1, (len(clips),), generator=gen)
    jm, rm = zip(*(window_masks(kind, T, J, gen) for _ in range(len(clips))))
    return Windows(clips, starts, torch.stack(jm), torch.stack(rm), kind)


def draw_kind(patterns: dict[str, float], gen: torch.Generator) -> str:
    names = list(patterns)
    weights = torch.tensor([float(patterns[n]) for n in names])
    return names[int(torch.multinomial(weights, 1, generator=gen))]


def validation_windows(n: int, batch: int, clip_length: int, J: int, seed: int) -> list[Windows]:
    """Fixed windows over ``n`` val clips: every clip once with every pattern, in batches of ``batch``."""
    gen = torch.Generator().manual_seed(seed)
    kinds = list(PATTERNS)
    out = []
    for r in range(len(kinds)):
        for i, s in enumerate(range(0, n, batch)):
            idx = torch.arange(s, min(n, s + batch))
            out.append(sample_windows(idx, clip_length, J, gen, kinds[(i + r) % len(kinds)]))
    return out


class TransitionStep:
    """Loss terms of the transition model on windows of clips (``training.data.load_clips`` tensors)."""

    def __init__(self, base: NeMFModel, net: TransitionModel, cfg: TransitionTrainConfig, bf16: bool):
        self.base, self.net, self.cfg, self.bf16 = base, net, cfg, bf16
        sk = base.skeleton
        self.parents = sk.parents
        self.offsets = torch.as_tensor(sk.offsets, dtype=torch.float32)

    def windows(self, clips: dict[str, torch.Tensor], w: Windows) -> tuple[torch.Tensor, ...]:
        """Captured windows: local rotations (B, T, J, 3, 3), root (B, T, 3) m, contacts (B, T, C)."""
        T = w.rotation_mask.shape[1]
        frames = w.starts[:, None] + torch.arange(T)  # (B, T)
        rows = w.clips[:, None].expand_as(frames)
        part = {
            k: clips[k][rows, frames] for k in ("local", "root_orientation", "root_positions", "contacts")
        }
        return clip_rotations(part, self.parents), part["root_positions"], part["contacts"]

    def terms(self, clips: dict[str, torch.Tensor], w: Windows, fill_only: bool = False) -> dict:
        """Loss terms (scalars) of the windows over their frames not wholly given (:func:`scored_frames`);
        ``fill_only`` scores the interpolation itself."""
        R_true, p_true, contacts = self.windows(clips, w)
        jm, rm = w.rotation_mask, w.root_mask
        with torch.no_grad():
            fill_R, fill_p, C, shift = canonical_fill(self.base, matrix_to_quat(R_true), p_true, jm, rm)
            root_true = C[:, None] @ R_true[:, :, 0]  # the fill's turn, for the captured window
            R_true = torch.cat([root_true[:, :, None], R_true[:, :, 1:]], dim=2)
            p_true = (p_true + shift[:, None]) @ C.transpose(-1, -2)
        if fill_only:
            R, p, logits = fill_R, fill_p, torch.zeros_like(contacts)
        else:
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=self.bf16):
                R, p, logits = apply_transition(self.net, fill_R, fill_p, jm, rm, self.base.fps)
        return self.losses(R, p, logits, R_true, p_true, contacts, scored_frames(jm, rm))

    def losses(self, R, p, logits, R_true, p_true, contacts, weight=None) -> dict[str, torch.Tensor]:
        """L1 terms (local 6D, global 6D, FK positions m, their velocities m/s, root m) and contact BCE,
        averaged over the frames where ``weight`` (B, T) is 1 (default: every frame; a velocity counts
        where either of its frames does)."""
        G, P = forward_kinematics(R, p, self.offsets, self.parents)
        G_t, P_t = forward_kinematics(R_true, p_true, self.offsets, self.parents)
        fps = self.base.fps
        w = torch.ones(p.shape[:2]) if weight is None else weight.float()
        w_vel = torch.maximum(w[:, 1:], w[:, :-1])

        def mean(x: torch.Tensor, frames: torch.Tensor) -> torch.Tensor:
            per_frame = x.flatten(2).mean(-1) if x.dim() > 2 else x
            return (per_frame * frames).sum() / frames.sum().clamp(min=1.0)

        return {
            "rot": mean((matrix_to_sixd(R) - matrix_to_sixd(R_true)).abs(), w),
            "global_rot": mean((matrix_to_sixd(G) - matrix_to_sixd(G_t)).abs(), w),
            "pos": mean((P - P_t).abs(), w),
            "vel": mean(((P.diff(dim=1) - P_t.diff(dim=1)) * fps).abs(), w_vel),
            "root": mean((p - p_true).abs(), w),
            "contact": mean(F.binary_cross_entropy_with_logits(logits, contacts, reduction="none"), w),
        }

    def total(self, terms: dict[str, torch.Tensor], contact: bool = True) -> torch.Tensor:
        """The weighted sum of the terms (without the contact term unless ``contact``)."""
        c = self.cfg
        weights = dict(
            rot=c.lambda_rot,
            global_rot=c.lambda_global_rot,
            pos=c.lambda_pos,
            vel=c.lambda_vel,
            root=c.lambda_root,
            contact=c.lambda_contact if contact else 0.0,
        )
        return sum(weights[k] * terms[k] for k in weights)


def scored_frames(rotation_mask: torch.Tensor, root_mask: torch.Tensor) -> torch.Tensor:
    """(B, T) float: 1 at the frames the losses score (not every rotation and the root given), else 0."""
    return (~(rotation_mask.all(-1) & root_mask)).float()


def evaluate(step: TransitionStep, clips: dict, windows: list[Windows], fill_only: bool = False) -> dict:
    """Mean loss terms, ``total`` and ``pose`` (the total without contacts) over fixed windows, weighted
    by their scored frames, and ``pose_<pattern>`` over each pattern's windows."""
    sums: dict[str, float] = {}
    counts: dict[str, float] = {}
    was = step.net.training
    step.net.eval()
    with torch.no_grad():
        for w in windows:
            terms = step.terms(clips, w, fill_only)
            terms["total"], terms["pose"] = step.total(terms), step.total(terms, contact=False)
            size = float(scored_frames(w.rotation_mask, w.root_mask).sum())
            for k, v in {**terms, f"pose_{w.kind}": terms["pose"]}.items():
                sums[k] = sums.get(k, 0.0) + float(v) * size
                counts[k] = counts.get(k, 0.0) + size
    step.net.train(was)
    return {k: v / max(counts[k], 1.0) for k, v in sums.items()}


def learning_rate(step: int, total: int, cfg: TransitionTrainConfig) -> float:
    """Linear warm-up to ``cfg.lr`` over ``warmup_steps``, then cosine decay to ``lr / 10`` at ``total``."""
    if step < cfg.warmup_steps:
        return cfg.lr * (step + 1) / cfg.warmup_steps
    done = min(1.0, (step - cfg.warmup_steps) / max(1, total - cfg.warmup_steps))
    return cfg.lr * (0.1 + 0.9 * 0.5 * (1.0 + math.cos(math.pi * done)))


def _base(run: TransitionRun, dataset: DatasetFolder) -> NeMFModel:
    """The base checkpoint, checked against the dataset and the model's window length."""
    base = load_checkpoint(run.base, parts=())
    base.check_skeleton(dataset.skeleton)
    if dataset.fps != base.fps:
        raise ValueError(f"the dataset is at {dataset.fps} fps, {run.base} at {base.fps}")
    if run.model.max_frames != base.clip_length or dataset.clip_length < run.model.max_frames:
        raise ValueError(
            f"max_frames {run.model.max_frames}: the base model's clip is {base.clip_length} frames, "
            f"the dataset's {dataset.clip_length}"
        )
    return base


class _State:
    """What state.pt holds, as tensors and JSON strings."""

    def __init__(self, run: TransitionRun, net: TransitionModel, opt: torch.optim.Optimizer):
        self.run, self.net, self.opt = run, net, opt
        self.gen = torch.Generator().manual_seed(run.train.seed)
        self.step, self.best, self.rows = 0, float("inf"), []
        self.path = run.out / "state.pt"

    def load(self) -> None:
        state = torch.load(self.path, weights_only=True)
        if state["model_config"] != json.dumps(self.run.model.to_dict()):
            raise ValueError(f"{self.run.out} holds a run with another transition config; use a new --out")
        self.net.load_state_dict(state["model"])
        self.opt.load_state_dict(state["optimizer"])
        self.gen.set_state(state["generator"])
        torch.set_rng_state(state["torch_rng"])
        self.step, self.best = int(state["step"]), float(state["best"])
        self.rows = [dict(zip(state["log_keys"], r)) for r in state["log_rows"].tolist()]
        for r in self.rows:
            r["epoch"], r["step"] = int(r["epoch"]), int(r["step"])

    def save(self) -> None:
        keys = list(dict.fromkeys(k for r in self.rows for k in r))
        state = {
            "model": self.net.state_dict(),
            "model_config": json.dumps(self.run.model.to_dict()),
            "optimizer": self.opt.state_dict(),
            "generator": self.gen.get_state(),
            "torch_rng": torch.get_rng_state(),
            "step": self.step,
            "best": self.best,
            "log_keys": keys,
            "log_rows": torch.tensor(
                [[float(r.get(k, float("nan"))) for k in keys] for r in self.rows], dtype=torch.float64
            ),
        }
        torch.save(state, self.path.with_suffix(".tmp"))
        self.path.with_suffix(".tmp").replace(self.path)


def train_transition(run: TransitionRun) -> dict:
    """Train (or resume) a transition model; returns a summary: steps, best validation loss, the
    interpolation's validation losses (``val_fill``: its terms, ``total`` and ``pose``), the last log row."""
    cfg = run.train
    bf16 = use_bf16(cfg.bf16, "transition training")
    torch.manual_seed(cfg.seed)
    dataset = DatasetFolder(run.data)
    base = _base(run, dataset)
    train_clips, val_clips = load_clips(dataset, "train", mirror=cfg.mirror), load_clips(dataset, "val")
    N, L = train_clips["local"].shape[:2]
    J, C = base.skeleton.num_joints, len(base.profile.contact_joints)
    net = TransitionModel(run.model, J, C)
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay, fused=True)
    run.out.mkdir(parents=True, exist_ok=True)
    state = _State(run, net, opt)
    if state.path.exists():
        state.load()
    resumed_from = state.step
    per_epoch = cfg.steps_per_epoch or max(1, N // cfg.batch_size)
    total = cfg.steps if cfg.steps is not None else cfg.epochs * per_epoch
    step = TransitionStep(base, net, cfg, bf16)
    val_windows = validation_windows(val_clips["local"].shape[0], cfg.batch_size, L, J, cfg.seed + 1)
    fill = evaluate(step, val_clips, val_windows, fill_only=True)
    began = time.monotonic()
    net.train()
    while state.step < total:
        t0, sums, n = time.monotonic(), {}, 0
        end = min(total, (state.step // per_epoch + 1) * per_epoch)
        out_of_time = False
        while state.step < end and not out_of_time:
            for g in opt.param_groups:
                g["lr"] = learning_rate(state.step, total, cfg)
            idx = torch.randint(0, N, (cfg.batch_size,), generator=state.gen)
            windows = sample_windows(idx, L, J, state.gen, draw_kind(cfg.patterns, state.gen))
            terms = step.terms(train_clips, windows)
            loss = step.total(terms)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), cfg.grad_clip)
            opt.step()
            state.step += 1
            terms["total"] = loss
            for k, v in terms.items():
                sums[k] = sums.get(k, 0.0) + float(v.detach())
            n += 1
            out_of_time = run.max_minutes is not None and (time.monotonic() - began) / 60 >= run.max_minutes
        _evaluate_and_save(run, state, step, val_clips, val_windows, per_epoch, sums, n, fill, t0)
        if out_of_time:
            break
    last = state.rows[-1] if state.rows else None
    return {
        "resumed_from": resumed_from,
        "steps_done": state.step,
        "best_val": state.best,
        "val_fill": fill,
        "parameters": sum(p.numel() for p in net.parameters()),
        "last": last,
    }


def _evaluate_and_save(run, state, step, val_clips, val_windows, per_epoch, sums, n, fill, t0) -> None:
    """Validate, log a row, keep the best checkpoint and save the state."""
    val = evaluate(step, val_clips, val_windows)
    seconds = time.monotonic() - t0
    before = state.rows[-1]["minutes"] if state.rows else 0.0
    row = {
        "epoch": math.ceil(state.step / per_epoch),
        "step": state.step,
        **{f"train_{k}": v / max(n, 1) for k, v in sums.items()},
        **{f"val_{k}": v for k, v in val.items()},
        **{f"val_fill_{k}": v for k, v in fill.items()},
        "lr": state.opt.param_groups[0]["lr"],
        "seconds": seconds,
        "minutes": before + seconds / 60,
    }
    state.rows.append(row)
    if val["total"] < state.best:
        state.best = val["total"]
        metrics = {
            "step": state.step,
            **{f"val_{k}": v for k, v in val.items()},
            **{f"val_fill_{k}": v for k, v in fill.items()},
        }
        add_transition(
            run.base,
            state.net,
            run.out / "best.safetensors",
            train_config={**run.train.to_dict(), "dataset": str(Path(run.data).resolve())},
            metrics=metrics,
        )
    state.save()
    write_log(run.out / "log.csv", state.rows)
    plot_curves(state.rows, run.out / "curves.png", f"transition: {run.model.width}x{run.model.layers}")
    if run.log is not None:
        run.log(
            f"transition step {state.step} (epoch {row['epoch']}): train {row['train_total']:.4f} "
            f"val {val['total']:.4f} (best {state.best:.4f}); without contacts {val['pose']:.4f}, "
            f"interpolation {fill['pose']:.4f}; LAFAN1 windows {val.get('pose_lafan1', 0.0):.4f}, "
            f"interpolation {fill.get('pose_lafan1', 0.0):.4f}; {seconds:.0f}s"
        )


__all__ = [
    "PATTERNS",
    "TransitionRun",
    "TransitionStep",
    "TransitionTrainConfig",
    "Windows",
    "evaluate",
    "learning_rate",
    "sample_windows",
    "scored_frames",
    "train_transition",
    "validation_windows",
    "window_masks",
]
