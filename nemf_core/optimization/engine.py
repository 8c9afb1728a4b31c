"""The optimization loop: Adam on (z_l, z_g) of a frozen model against masked targets.

Energy (training weights): lambda_rot * geodesic(global joint rotations, pelvis frame) + lambda_ori *
geodesic(root orientation) + lambda_pos * L1(pelvis-frame FK positions) + lambda_trans * L1(root
translation), each averaged over a clip's observed entries; optionally (``lambda_local``, off by
default: not a training term) + lambda_local * geodesic(parent-relative rotations of the non-root
joints). Learning rate 0.1, multiplied by 0.7 at one and two thirds of the iterations (0.1 -> 0.07 ->
0.049 over ``DEFAULT_ITERATIONS``, as in the paper).

A batch of clips is fitted as if each clip were alone, to the bit, on any CPU (``TTOConfig.batch_exact``,
the default): the clips run in lockstep, each decoded, scored and differentiated by the very calls, on
tensors of the very shapes, it gets alone, and each is its own parameter of one Adam (whose fused kernel
updates each tensor by itself). No product mixes the rows of two clips, so no BLAS kernel chosen for
the row count can round a clip by its batch (MKL's AVX2 kernels do: a product of B * T rows gave a row
other bits than one of T rows). What a batch shares is the loop: one optimizer step and one Python
iteration for B clips. The reported loss is the mean of the clips' energies (for one clip, its energy).
``batch_exact=False`` decodes the batch together instead (one measurement, such as a benchmark's clips).

Tasks take the iteration count one way per call (:func:`task_config`): ``config.iterations``, or an
``iterations`` argument over a default config; both at once must agree.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import torch

from nemf_core.model.checkpoint import NeMFModel
from nemf_core.model.decoding import decode_kinematics
from nemf_core.model.fused.terms import TermWeights, clip_terms, energy_terms, term_weights
from nemf_core.optimization.contact import contact_clip_terms
from nemf_core.optimization.iterations import DEFAULT_ITERATIONS
from nemf_core.optimization.targets import Targets

ProgressCallback = Callable[[int, int, float], None]
"""Called as ``callback(iteration, total, loss)`` after every iteration (1-based)."""

ClipProgressCallback = Callable[[int, int, list[float]], None]
"""Called as ``clip_callback(iteration, total, clip_losses)`` after every iteration: B floats, each clip's
own energy (the energy it would have in a batch of its own; their mean is ``loss``)."""


@dataclass(frozen=True)
class TTOConfig:
    iterations: int = DEFAULT_ITERATIONS
    lr: float = 0.1
    decay: float = 0.7
    lambda_rot: float = 1.0
    lambda_ori: float = 1.0
    lambda_pos: float = 10.0
    lambda_trans: float = 1.0
    lambda_local: float = 0.0
    lambda_contact: float = 0.0
    """Weight of the foot-contact term (``optimization.contact``): horizontal foot speed (m/s) where the
    GMP predicts contact. 0 leaves it out (and the GMP's contact head unused)."""
    bf16: bool = False
    seed: int = 0
    # Each clip of a batch gets, bit for bit, the result it gets alone (the module docstring). False
    # decodes a batch together: faster, but each clip is then a float rounding away from its result
    # alone, which grows to centimetres over the iterations (for a batch that is one measurement, such
    # as a benchmark's clips).
    batch_exact: bool = True


def task_config(
    config: TTOConfig | None, iterations: int | None, default: TTOConfig | None = None
) -> TTOConfig:
    """The settings of one task call: ``config`` (None: ``default``, itself ``TTOConfig()`` if None), with
    ``iterations`` where given (None: the config's). A given ``iterations`` that differs from a given
    ``config.iterations`` is refused with ValueError rather than one silently winning."""
    if config is not None and iterations is not None and iterations != config.iterations:
        raise ValueError(
            f"iterations={iterations} conflicts with config.iterations={config.iterations}; "
            "give the count in one place"
        )
    cfg = config if config is not None else default if default is not None else TTOConfig()
    return cfg if iterations is None else replace(cfg, iterations=iterations)


@dataclass
class OptimizationResult:
    z_local: torch.Tensor
    z_global: torch.Tensor
    iterations: int
    cancelled: bool
    losses: list[float] = field(default_factory=list)


def energy(
    model: NeMFModel,
    z_local: torch.Tensor,
    z_global: torch.Tensor,
    targets: Targets,
    cfg: TTOConfig,
    target_kinematics: tuple[torch.Tensor, torch.Tensor] | None = None,
    weights: TermWeights | None = None,
) -> torch.Tensor:
    """The TTO energy (a scalar) of latents against targets of T <= clip length frames (the field is
    rendered for those T frames only): the mean of the clips' energies. ``target_kinematics``: the
    targets' pelvis-frame rotations and positions, and ``weights``: ``term_weights(targets, cfg)`` (or
    summing weights, for the sum), if already computed."""
    inputs = energy_inputs(model, z_local, z_global, targets, cfg, target_kinematics, weights)
    return _total(model, cfg, inputs, clip_mean=weights.clip_mean if weights is not None else True)


def energy_inputs(
    model: NeMFModel,
    z_local: torch.Tensor,
    z_global: torch.Tensor,
    targets: Targets,
    cfg: TTOConfig,
    target_kinematics: tuple[torch.Tensor, torch.Tensor] | None = None,
    weights: TermWeights | None = None,
) -> tuple:
    """The arguments of ``energy_terms`` (and ``clip_terms``) for :func:`energy`: the latents' decoded
    kinematics, the targets' and the weights, decoded once (clip by clip where :func:`decodes_clipwise`);
    with ``cfg.lambda_contact``, the GMP's contact logits (B, T, C) follow as a tenth item."""
    start, frames = targets.root_positions[:, 0], targets.root_positions.shape[1]
    contacts = bool(cfg.lambda_contact)
    if decodes_clipwise(model, z_local, z_global, frames, cfg):
        clips = [
            decode_kinematics(model, zl, zg, s, frames, cfg.bf16, contacts)
            for zl, zg, s in zip(z_local.split(1), z_global.split(1), start.split(1))
        ]
        decoded = [torch.cat(part) for part in zip(*clips)]
    else:
        decoded = list(decode_kinematics(model, z_local, z_global, start, frames, cfg.bf16, contacts))
    local_R, root, G, P = decoded[:4]
    if target_kinematics is None:
        offsets = torch.as_tensor(model.skeleton.offsets, dtype=torch.float32)
        target_kinematics = targets.pelvis_frame(offsets, model.skeleton.parents)
    G_t, P_t = target_kinematics
    if weights is None:
        weights = term_weights(targets, cfg)
    inputs = (G, local_R, P, root, G_t, targets.local_rotmats, P_t, targets.root_positions, weights)
    return (*inputs, decoded[4]) if contacts else inputs


def _contact_terms(model: NeMFModel, cfg: TTOConfig, inputs: tuple) -> torch.Tensor:
    """Each clip's contact term (B,) from :func:`energy_inputs`' output (zeros without the term)."""
    if len(inputs) < 10:
        return inputs[3].new_zeros(inputs[3].shape[0])
    G, local_R, P, root = inputs[:4]
    sk = model.skeleton
    feet = [sk.index(n) for n in model.profile.contact_joints]
    return contact_clip_terms(local_R, root, P, inputs[9], feet, sk.up_axis, model.fps, cfg.lambda_contact)


def _total(model: NeMFModel, cfg: TTOConfig, inputs: tuple, clip_mean: bool) -> torch.Tensor:
    """The energy of :func:`energy_inputs`' output: the fused terms plus the contact term, whose clip
    values are summed, or averaged where the weights average (``clip_mean``)."""
    total = energy_terms(*inputs[:9])
    if len(inputs) < 10:
        return total
    c = _contact_terms(model, cfg, inputs)
    return total + (c.mean() if clip_mean else c.sum())


def clip_energies(model: NeMFModel, cfg: TTOConfig, inputs: tuple) -> torch.Tensor:
    """Each clip's own energy (B,), without gradient (``clip_terms`` plus its contact term)."""
    with torch.no_grad():
        return clip_terms(*inputs[:9]) + _contact_terms(model, cfg, inputs)


def decodes_clipwise(
    model: NeMFModel, z_local: torch.Tensor, z_global: torch.Tensor, frames: int, cfg: TTOConfig
) -> bool:
    """Whether :func:`energy_inputs` decodes the B clips of latents (B, Z) one at a time, so that each
    gets the bits it gets alone: for B > 1 unless ``cfg.batch_exact=False``. (Whether a batched product
    happens to round each row as alone depends on the BLAS, the CPU and the row count: on AVX2 it does
    not, so no path relies on it.) ``model`` and ``frames`` are not read; they stay for the callers."""
    return z_local.shape[0] > 1 and cfg.batch_exact


def optimize_latents(
    model: NeMFModel,
    targets: Targets,
    z_local: torch.Tensor,
    z_global: torch.Tensor,
    cfg: TTOConfig = TTOConfig(),
    callback: ProgressCallback | None = None,
    should_stop: Callable[[], bool] | None = None,
    clip_callback: ClipProgressCallback | None = None,
) -> OptimizationResult:
    """Fit (z_l, z_g) of a frozen model to ``targets``, starting from the given latents (B, Z).

    Each clip's result is the one it gets alone (the sum of the clips' energies is minimized; see the
    module docstring); ``losses`` and ``callback`` get the mean of the clips' energies. Cancellation is
    cooperative: ``should_stop()`` is checked before every iteration (and, for B > 1, between its
    clips), and the latents reached so far are returned with ``cancelled=True``; a task then raises
    ``stopping.TaskStopped``. ``clip_callback`` gets each clip's own energy after every
    iteration (from the same decoding as the loss).
    """
    torch.manual_seed(cfg.seed)
    if z_local.shape[0] > 1 and cfg.batch_exact:
        return _optimize_lockstep(
            model, targets, z_local, z_global, cfg, callback, should_stop, clip_callback
        )
    zl = z_local.detach().clone().requires_grad_(True)
    zg = z_global.detach().clone().requires_grad_(True)
    opt, sched = _optimizer([zl, zg], cfg)
    losses: list[float] = []
    kin = _target_kinematics(model, targets)
    weights = term_weights(targets, cfg, clip_mean=False)  # the sum: each clip's gradient is its own
    B = zl.shape[0]
    for it in range(cfg.iterations):
        if should_stop is not None and should_stop():
            return OptimizationResult(zl.detach(), zg.detach(), it, True, losses)
        inputs = energy_inputs(model, zl, zg, targets, cfg, kin, weights)
        total = _total(model, cfg, inputs, clip_mean=False)
        opt.zero_grad(set_to_none=True)
        total.backward()
        opt.step()
        sched.step()
        losses.append(float(total.detach()) / B)
        if callback is not None:
            callback(it + 1, cfg.iterations, losses[-1])
        if clip_callback is not None:
            clip_callback(it + 1, cfg.iterations, clip_energies(model, cfg, inputs).tolist())
    return OptimizationResult(zl.detach(), zg.detach(), cfg.iterations, False, losses)


def _optimizer(params: list[torch.Tensor], cfg: TTOConfig):
    """Adam at ``cfg.lr`` (one fused kernel per step, each tensor updated by itself) and its schedule:
    times ``cfg.decay`` at one and two thirds of the iterations."""
    opt = torch.optim.Adam(params, lr=cfg.lr, fused=True)
    milestones = sorted({max(1, round(cfg.iterations * k / 3)) for k in (1, 2)})
    return opt, torch.optim.lr_scheduler.MultiStepLR(opt, milestones=milestones, gamma=cfg.decay)


def _target_kinematics(model: NeMFModel, targets: Targets) -> tuple[torch.Tensor, torch.Tensor]:
    offsets = torch.as_tensor(model.skeleton.offsets, dtype=torch.float32)
    return targets.pelvis_frame(offsets, model.skeleton.parents)


def clip_targets(targets: Targets, b: int) -> Targets:
    """Clip b's observations, as a batch of one (views)."""
    t = targets
    return Targets(*(x[b : b + 1] for x in (t.local_rotmats, t.root_positions, t.joint_mask, t.root_mask)))


def _optimize_lockstep(
    model: NeMFModel,
    targets: Targets,
    z_local: torch.Tensor,
    z_global: torch.Tensor,
    cfg: TTOConfig,
    callback: ProgressCallback | None,
    should_stop: Callable[[], bool] | None,
    clip_callback: ClipProgressCallback | None,
) -> OptimizationResult:
    """:func:`optimize_latents` of B > 1 clips, each exactly as alone (the module docstring): every
    iteration decodes, scores and back-propagates clip after clip as a batch of one (from its own
    contiguous targets, kinematics and weights, made as alone), then one Adam step updates the 2B
    latent tensors, each by itself. ``should_stop`` is also checked between clips (a batch of many
    windows makes one iteration long): stopped there, the latents are those before the iteration."""
    B = z_local.shape[0]
    zls = [z.detach().clone().requires_grad_(True) for z in z_local.split(1)]
    zgs = [z.detach().clone().requires_grad_(True) for z in z_global.split(1)]
    opt, sched = _optimizer([p for pair in zip(zls, zgs) for p in pair], cfg)
    clips = []
    for b in range(B):
        one = clip_targets(targets, b)
        one = Targets(
            *(
                x.contiguous().clone()
                for x in (one.local_rotmats, one.root_positions, one.joint_mask, one.root_mask)
            )
        )
        clips.append((one, _target_kinematics(model, one), term_weights(one, cfg, clip_mean=False)))
    losses: list[float] = []

    def result(done: int, cancelled: bool) -> OptimizationResult:
        return OptimizationResult(
            torch.cat([z.detach() for z in zls]),
            torch.cat([z.detach() for z in zgs]),
            done,
            cancelled,
            losses,
        )

    for it in range(cfg.iterations):
        if should_stop is not None and should_stop():
            return result(it, True)
        opt.zero_grad(set_to_none=True)
        energies: list[float] = []
        own: list[float] = []
        for b, ((one, kin, weights), zl, zg) in enumerate(zip(clips, zls, zgs)):
            if b > 0 and should_stop is not None and should_stop():  # no step taken yet this iteration
                return result(it, True)
            inputs = energy_inputs(model, zl, zg, one, cfg, kin, weights)
            total = _total(model, cfg, inputs, clip_mean=False)
            total.backward()
            energies.append(float(total.detach()))
            if clip_callback is not None:
                own += clip_energies(model, cfg, inputs).tolist()
        opt.step()
        sched.step()
        losses.append(sum(energies) / B)
        if callback is not None:
            callback(it + 1, cfg.iterations, losses[-1])
        if clip_callback is not None:
            clip_callback(it + 1, cfg.iterations, own)
    return result(cfg.iterations, False)
