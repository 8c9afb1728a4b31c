"""Test-time optimization speed: seconds per iteration at batch 1 and one clip (docs/benchmarks.md section 6).

``make_step`` / ``step_seconds`` / ``step_flops``: one Adam step at any batch size, in the two cases of the
released code's step timer (``dec``: the field, rotations and kinematics with the rotation, position and
orientation terms; ``full``: the whole TTO energy, with the global motion predictor and the translation
term), for ``release_speed``'s side-by-side comparison and, at batch 1, ``seconds_per_iteration``
("decoder" and "with GMP" of ``nemf bench speed``). Paper-sized networks are timed with random weights
(speed does not depend on training).
"""

from __future__ import annotations

import statistics
import time
from contextlib import contextmanager, nullcontext
from dataclasses import replace

import torch
from torch.utils._python_dispatch import TorchDispatchMode

from nemf_core.model import fused
from nemf_core.model.checkpoint import NeMFModel, build_networks
from nemf_core.model.config import ModelConfig
from nemf_core.model.decoding import decode_tensors
from nemf_core.optimization import Targets, TTOConfig
from nemf_core.optimization.engine import energy
from nemf_core.tasks.sample import sample_latents


def model_with_config(base: NeMFModel, config: ModelConfig) -> NeMFModel:
    """Networks of ``config`` on ``base``'s skeleton and statistics (random weights), frozen."""
    stats = {k: v.numpy() for k, v in base.normalizer.state_dict().items()}
    normalizer, prior, gmp = build_networks(config, base.skeleton, base.profile, stats)
    for m in (prior, gmp):
        m.eval().requires_grad_(False)
    return NeMFModel(config, base.skeleton, base.profile, normalizer, prior, gmp, base.metadata)


STEP_CASES = ("dec", "full")
"""``dec``: the field, 6D to rotation matrices and kinematics, with the rotation, position and
orientation terms; ``full``: the whole TTO energy (``optimization.engine.energy``: the GMP, its root
integration and the translation term too)."""


def make_step(model: NeMFModel, case: str, batch: int, seed: int = 0, bf16: bool = False):
    """One Adam step of a test-time optimization of ``batch`` clips of the model's clip length, as a
    function of no arguments returning the energy (detached): zero_grad, energy, backward, (fused) Adam
    step and StepLR (200 iterations, factor 0.7), as the released code's loop body. Targets: the decoding of random latents (the root lifted 0.9 m), the
    start from other random latents (B, Zl), (B, Zg). ``bf16``: TTO's bfloat16 setting (the fused
    paths' bfloat16 products, ``fused.bf16_products``)."""
    from nemf_core.model.decoding import _field_outputs
    from nemf_core.model.field import clip_times
    from nemf_core.model.fused.terms import energy_terms, term_weights
    from nemf_core.motion.kinematics import positions_from_global_rotations

    if case not in STEP_CASES:
        raise ValueError(f"unknown case {case!r}; known: {STEP_CASES}")
    cfg = model.config
    g = torch.Generator().manual_seed(seed)
    zl_t, zg_t = torch.randn(batch, cfg.z_local, generator=g), torch.randn(batch, cfg.z_global, generator=g)
    with torch.no_grad():
        R, root = decode_tensors(model, zl_t, zg_t)
    root = root.clone()
    root[..., ["x", "y", "z"].index(model.skeleton.up_axis)] += 0.9
    targets = Targets.full(R, root)
    zl = torch.randn(batch, cfg.z_local, generator=g).requires_grad_(True)
    zg = torch.randn(batch, cfg.z_global, generator=g).requires_grad_(True)
    # the batch is one measurement here (decoded together, as the release decodes its batch), not B
    # clips each as it would be alone (TTOConfig.batch_exact: the service's batches run in lockstep)
    tto = TTOConfig(lambda_trans=1.0 if case == "full" else 0.0, bf16=bf16, batch_exact=False)
    opt = torch.optim.Adam([zl, zg], lr=tto.lr, fused=True)  # as ``optimize_latents``
    sched = torch.optim.lr_scheduler.StepLR(opt, 200, tto.decay)  # the release's schedule
    offsets = torch.as_tensor(model.skeleton.offsets, dtype=torch.float32)
    parents = model.skeleton.parents
    G_t, P_t = targets.pelvis_frame(offsets, parents)
    weights = term_weights(targets, tto)
    t = clip_times(model.clip_length, model.clip_length)

    def step() -> torch.Tensor:
        opt.zero_grad()
        if case == "full":
            loss = energy(model, zl, zg, targets, tto, (G_t, P_t), weights)
        else:
            local_R, G, _ = _field_outputs(model, zl, zg, t, bf16)
            P = positions_from_global_rotations(G, offsets, parents)
            loss = energy_terms(
                G,
                local_R,
                P,
                targets.root_positions,
                G_t,
                targets.local_rotmats,
                P_t,
                targets.root_positions,
                weights,
            )
        loss.backward()
        opt.step()
        sched.step()
        return loss.detach()

    return step


def step_seconds(
    model: NeMFModel, case: str, batch: int, warm: int = 3, iters: int = 10, bf16: bool = False
) -> list[float]:
    """Wall seconds of each of ``iters`` steps of :func:`make_step` after ``warm`` untimed ones."""
    step = make_step(model, case, batch, bf16=bf16)
    times = []
    for i in range(warm + iters):
        t0 = time.perf_counter()
        step()
        if i >= warm:
            times.append(time.perf_counter() - t0)
    return times


def seconds_per_iteration(model: NeMFModel, with_gmp: bool, bf16: bool, iterations: int = 10) -> float:
    """Median seconds of one step of :func:`make_step` at batch 1 (case ``full`` with the GMP, else
    ``dec``) over ``iterations`` steps after one untimed; ``bf16``: TTO's bfloat16 setting."""
    case = "full" if with_gmp else "dec"
    return statistics.median(step_seconds(model, case, 1, warm=1, iters=iterations, bf16=bf16))


def step_flops(model: NeMFModel, case: str, batch: int) -> int:
    """Floating-point operations of one step of :func:`make_step` (``limits.flop_counter``: the matrix
    products and convolutions, forward and backward; elementwise work is not counted)."""
    from nemf_apps.bench.limits import flops_of

    return flops_of(make_step(model, case, batch))


@contextmanager
def autograd_paths(model: NeMFModel):
    """Within the block every part of the step runs as a plain autograd graph, not as its fused single
    node (``nemf_core.model.fused``): the reference for timing those."""
    with fused.disabled():
        yield model


def inbetween_seconds(
    model: NeMFModel,
    frames: int = 41,
    context: int = 10,
    iterations: int | None = None,
    bf16: bool = False,
    repeats: int = 3,
    seed: int = 0,
    batch: int = 1,
    autograd_reference: bool = False,
    precisions: tuple[str, ...] | None = None,
) -> dict[str, float]:
    """Wall seconds of whole in-betweening calls (``inbetween_tensors``) of ``batch`` windows of
    ``frames`` frames, sampled motions keyed LAFAN1-style: full poses on the first ``context`` frames
    and the last, optimized together, with the model's in-betweening settings
    (``tasks.inbetween.default_config``; ``iterations`` None: its count). Runs each of ``precisions``
    (``fp32``; ``bf16``: TTO's bfloat16 setting; None: fp32, and bf16 too with ``bf16``), and with
    ``autograd_reference`` fp32 through ``autograd_paths`` (fp32 must then be among them),
    alternating, ``repeats`` times each; returns the medians (``fp32_s``, ``bf16_s``, ``autograd_s``:
    those run), with fp32 and bf16 the mean root distance (m) of the bf16 result from the fp32 one, and
    with the autograd reference the largest root distance (m) of its result from the fp32 one."""
    from nemf_core.tasks.inbetween import default_config, inbetween_tensors

    if precisions is None:
        precisions = ("fp32", "bf16") if bf16 else ("fp32",)
    if not precisions or any(p not in ("fp32", "bf16") for p in precisions):
        raise ValueError(f"precisions are fp32 and/or bf16, got {precisions}")
    if autograd_reference and "fp32" not in precisions:
        raise ValueError("the autograd reference is compared with the fp32 run: add fp32 to the precisions")
    base = default_config(model)
    iterations = base.iterations if iterations is None else iterations
    quats, root, rot_mask, root_mask = _inbetween_problem(model, frames, context, batch, seed)
    modes = list(precisions) + (["autograd"] if autograd_reference else [])
    times: dict[str, list[float]] = {m: [] for m in modes}
    results = {}
    for _ in range(repeats):
        for m in modes:
            cfg = replace(base, iterations=iterations, bf16=m == "bf16")
            with autograd_paths(model) if m == "autograd" else nullcontext():
                t0 = time.perf_counter()
                results[m] = inbetween_tensors(model, quats, root, rot_mask, root_mask, cfg)
                times[m].append(time.perf_counter() - t0)
    out = {
        "frames": frames,
        "iterations": iterations,
        "batch": batch,
        **{f"{m}_s": statistics.median(times[m]) for m in modes},
    }
    if {"fp32", "bf16"} <= set(modes):
        out["bf16_vs_fp32_root_m"] = float((results["bf16"][1] - results["fp32"][1]).norm(dim=-1).mean())
    if autograd_reference:
        out["autograd_vs_fp32_root_m"] = float(
            (results["autograd"][1] - results["fp32"][1]).norm(dim=-1).max()
        )
    return out


def _inbetween_problem(model: NeMFModel, frames: int, context: int, batch: int, seed: int):
    """In-betweening inputs of ``batch`` sampled motions of ``frames`` frames keyed LAFAN1-style (full
    poses on the first ``context`` frames and the last): (quats (B, T, J, 4), root (B, T, 3), rotation
    mask (B, T, J), root mask (B, T)), float64 values."""
    from nemf_core.rotations import matrix_to_quat

    z_l, z_g = sample_latents(model, batch, seed=seed)
    with torch.no_grad():
        R, root = decode_tensors(model, z_l, z_g, frames=frames)
    observed = torch.zeros(batch, frames, dtype=torch.bool)
    observed[:, :context] = True
    observed[:, -1] = True
    rot_mask = observed[:, :, None].expand(batch, frames, model.skeleton.num_joints)
    return matrix_to_quat(R).double(), root.double(), rot_mask, observed


class _OperatorCount(TorchDispatchMode):
    """Counts the ATen operators that reach their kernels while active (``calls``): those called from
    Python, from autograd nodes and from composite operators' decompositions, views included."""

    def __init__(self) -> None:
        super().__init__()
        self.calls = 0

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        self.calls += 1
        return func(*args, **(kwargs or {}))


def iteration_anatomy(model: NeMFModel, frames: int = 41, context: int = 10, iterations: int = 20) -> dict:
    """What one float32 iteration of a batch-1 in-betweening (``inbetween_seconds``' problem, the
    model's in-betweening settings) is made of: ``mflop`` (matrix products and convolutions, forward and
    backward, ``limits.flop_counter``), ``operator_calls`` (ATen operators that reach their kernels, views
    included, forward and backward: :class:`_OperatorCount`), ``ms`` (the median wall time of an
    iteration: energy, backward, Adam), and ``fp32_limit_gflops`` (``limits.product_limit`` in this
    run) with ``products_ms_at_limit``, the time the products would take at that limit."""
    from nemf_apps.bench.limits import flops_of, median_seconds, product_limit
    from nemf_core.model.fused.terms import term_weights
    from nemf_core.rotations import quat_to_matrix
    from nemf_core.tasks.inbetween import default_config

    cfg = default_config(model)
    quats, root, rot_mask, root_mask = _inbetween_problem(model, frames, context, 1, seed=0)
    targets = Targets(quat_to_matrix(quats).float(), root.float(), rot_mask.float(), root_mask.float())
    kin = targets.pelvis_frame(
        torch.as_tensor(model.skeleton.offsets, dtype=torch.float32), model.skeleton.parents
    )
    weights = term_weights(targets, cfg, clip_mean=False)
    z_l, z_g = (z.clone().requires_grad_(True) for z in sample_latents(model, 1, seed=1))
    opt = torch.optim.Adam([z_l, z_g], lr=cfg.lr, fused=True)

    def step() -> None:
        total = energy(model, z_l, z_g, targets, cfg, kin, weights)
        opt.zero_grad(set_to_none=True)
        total.backward()
        opt.step()

    flops = flops_of(step)
    with _OperatorCount() as count:
        step()
    limit = product_limit(torch.float32)
    return {
        "frames": frames,
        "mflop": flops / 1e6,
        "operator_calls": count.calls,
        "ms": 1000 * median_seconds(step, iterations),
        "fp32_limit_gflops": limit,
        "products_ms_at_limit": flops / limit / 1e6,
    }


def part_seconds(model: NeMFModel, frames: int = 41, iterations: int = 20) -> dict[str, float]:
    """Median milliseconds of the forward and backward pass of each part of one TTO iteration at batch
    1 and ``frames`` frames, as ``decode_kinematics`` runs them: ``field`` (the motion field's 6D
    outputs), ``rotations`` (field, then 6D to global and local rotation matrices), ``kinematics``
    (pelvis-frame joint positions from the global rotations), ``features`` (the GMP's input features
    from those) and ``gmp`` (the global motion predictor on fixed features)."""
    from nemf_core.features.representation import features_from_kinematics
    from nemf_core.model.decoding import _rotations
    from nemf_core.model.field import clip_times
    from nemf_core.motion.kinematics import positions_from_global_rotations

    z_l, z_g = (z.requires_grad_(True) for z in sample_latents(model, 1, seed=0))
    t = clip_times(frames, model.clip_length)
    offsets = torch.as_tensor(model.skeleton.offsets, dtype=torch.float32)
    parents = model.skeleton.parents
    with torch.no_grad():
        R, G = _rotations(model, z_l, z_g, t)
        P = positions_from_global_rotations(G, offsets, parents)
        feats = features_from_kinematics(R, G, P, model.fps)
    R, G, P, feats = (x.requires_grad_(True) for x in (R, G, P, feats))

    def field():
        rot6, root6 = model.prior.decode(z_l, z_g, t)
        return rot6.sum() + root6.sum()

    parts = {
        "field": field,
        "rotations": lambda: sum(x.sum() for x in _rotations(model, z_l, z_g, t)),
        "kinematics": lambda: positions_from_global_rotations(G, offsets, parents).sum(),
        "features": lambda: features_from_kinematics(R, G, P, model.fps).sum(),
        "gmp": lambda: model.gmp(feats)["velocity"].sum(),
    }
    out = {}
    for name, part in parts.items():
        times = []
        for i in range(iterations + 2):
            t0 = time.perf_counter()
            part().backward()
            if i >= 2:
                times.append(time.perf_counter() - t0)
        out[name] = 1000 * statistics.median(times)
    return out


__all__ = [
    "autograd_paths",
    "inbetween_seconds",
    "iteration_anatomy",
    "model_with_config",
    "part_seconds",
    "make_step",
    "seconds_per_iteration",
    "step_flops",
    "step_seconds",
]
