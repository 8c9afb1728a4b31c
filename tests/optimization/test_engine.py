from contextlib import contextmanager, nullcontext

import pytest
import torch

from nemf_core.model.checkpoint import load_checkpoint
from nemf_core.model.decoding import decode_tensors
from nemf_core.optimization import Targets, TTOConfig, optimize_latents
from nemf_core.tasks.sample import sample_latents


def fixture_problem(tiny_checkpoint):
    """Targets decoded from known latents, and a different starting point."""
    model = load_checkpoint(tiny_checkpoint)
    z_l, z_g = sample_latents(model, 1, seed=1)
    with torch.no_grad():
        R, root = decode_tensors(model, z_l, z_g)
    start = sample_latents(model, 1, seed=2)
    return model, Targets.full(R, root), start


def test_optimization_lowers_the_energy_and_reports_progress(tiny_checkpoint):
    model, targets, (zl0, zg0) = fixture_problem(tiny_checkpoint)
    seen = []
    res = optimize_latents(
        model, targets, zl0, zg0, TTOConfig(iterations=30), callback=lambda i, n, loss: seen.append((i, n))
    )
    assert res.iterations == 30 and not res.cancelled
    assert res.losses[-1] < 0.7 * res.losses[0]
    assert seen[0] == (1, 30) and seen[-1] == (30, 30)


def test_optimization_stops_cooperatively(tiny_checkpoint):
    model, targets, (zl0, zg0) = fixture_problem(tiny_checkpoint)
    calls = []
    res = optimize_latents(
        model,
        targets,
        zl0,
        zg0,
        TTOConfig(iterations=50),
        should_stop=lambda: len(calls) >= 3,
        callback=lambda *a: calls.append(a),
    )
    assert res.cancelled and res.iterations == 3 and len(res.losses) == 3


def test_optimization_is_seeded_and_leaves_the_model_frozen(tiny_checkpoint):
    model, targets, (zl0, zg0) = fixture_problem(tiny_checkpoint)
    before = [p.clone() for p in model.prior.parameters()]
    a = optimize_latents(model, targets, zl0, zg0, TTOConfig(iterations=5))
    b = optimize_latents(model, targets, zl0, zg0, TTOConfig(iterations=5))
    # equal up to the order of parallel float reductions (oneDNN may split them differently per call)
    assert torch.allclose(a.z_local, b.z_local, rtol=1e-5, atol=1e-6)
    assert a.losses == pytest.approx(b.losses, rel=1e-5)
    assert all(torch.equal(p, q) for p, q in zip(before, model.prior.parameters()))


def test_the_learning_rate_decays_at_one_and_two_thirds():
    """0.1 -> 0.07 -> 0.049 over 600 iterations, as the paper's schedule."""
    z = torch.zeros(1, requires_grad=True)
    opt = torch.optim.Adam([z], lr=0.1)
    sched = torch.optim.lr_scheduler.MultiStepLR(opt, milestones=[200, 400], gamma=0.7)
    lrs = []
    for _ in range(600):
        lrs.append(opt.param_groups[0]["lr"])
        opt.step()
        sched.step()
    assert abs(lrs[199] - 0.1) < 1e-12 and abs(lrs[200] - 0.07) < 1e-12 and abs(lrs[400] - 0.049) < 1e-12


def _reference_energy(model, zl, zg, targets, cfg):
    """The energy spelled out the long way: decode, FK of the decoded and of the target local rotations."""
    from nemf_core.features.representation import pelvis_frame_kinematics
    from nemf_core.rotations import geodesic_distance

    offsets = torch.as_tensor(model.skeleton.offsets, dtype=torch.float32)
    R, root = decode_tensors(
        model, zl, zg, start=targets.root_positions[:, 0], frames=targets.root_positions.shape[1]
    )
    G, P = pelvis_frame_kinematics(R, offsets, model.skeleton.parents)
    G_t, P_t = pelvis_frame_kinematics(targets.local_rotmats, offsets, model.skeleton.parents)
    jm, rm = targets.joint_mask, targets.root_mask
    rot = (geodesic_distance(G[..., 1:, :, :], G_t[..., 1:, :, :]) * jm[..., 1:]).sum() / jm[..., 1:].sum()
    ori = (geodesic_distance(R[..., 0, :, :], targets.local_rotmats[..., 0, :, :]) * jm[..., 0]).sum() / jm[
        ..., 0
    ].sum()
    pos = ((P - P_t).abs() * jm[..., None]).sum() / (3 * jm.sum())
    trans = ((root - targets.root_positions).abs() * rm[..., None]).sum() / (3 * rm.sum())
    return cfg.lambda_rot * rot + cfg.lambda_ori * ori + cfg.lambda_pos * pos + cfg.lambda_trans * trans


def test_energy_equals_the_long_way_round_in_value_and_gradient():
    """The energy reuses the decoder's global rotations for FK and the GMP's features; that shortcut
    must give the same value and gradients as decoding local rotations and running FK on them, here on
    the bundled model with a partial mask (the first 6 and last 2 of 20 frames, half the joints)."""
    from nemf_core.optimization.engine import energy

    model = load_checkpoint()
    z_l, z_g = sample_latents(model, 3, seed=4)
    with torch.no_grad():
        R, root = decode_tensors(model, z_l[:2], z_g[:2], frames=20)
    targets = Targets.full(R, root)
    keep = torch.zeros(2, 20, dtype=torch.bool)
    keep[:, :6] = keep[:, -2:] = True
    targets.joint_mask = targets.joint_mask * keep[..., None]
    targets.joint_mask[:, :, 1::2] = 0
    targets.root_mask = targets.root_mask * keep
    cfg = TTOConfig()
    zl = z_l[1:].clone().requires_grad_(True)
    zg = z_g[1:].clone().requires_grad_(True)
    fast = energy(model, zl, zg, targets, cfg)
    slow = _reference_energy(model, zl, zg, targets, cfg)
    assert abs(float(fast.detach()) - float(slow.detach())) < 1e-5 * float(slow.detach())
    g_fast = torch.autograd.grad(fast, (zl, zg))
    g_slow = torch.autograd.grad(slow, (zl, zg))
    for a, b in zip(g_fast, g_slow):
        assert torch.allclose(a, b, rtol=1e-3, atol=1e-6 * float(b.abs().max()))


def test_the_local_rotation_term_adds_its_weighted_geodesic(tiny_checkpoint):
    """lambda_local adds lambda_local x the mean geodesic of the non-root local rotations, nothing else."""
    from dataclasses import replace

    from nemf_core.optimization.engine import energy
    from nemf_core.rotations import geodesic_distance

    model, targets, (zl0, zg0) = fixture_problem(tiny_checkpoint)
    base = energy(model, zl0, zg0, targets, TTOConfig())
    with_local = energy(model, zl0, zg0, targets, replace(TTOConfig(), lambda_local=2.0))
    R, _ = decode_tensors(model, zl0, zg0, start=targets.root_positions[:, 0])
    local = geodesic_distance(R[..., 1:, :, :], targets.local_rotmats[..., 1:, :, :]).mean()
    assert float(local) > 1e-3
    assert abs(float(with_local - base) - 2.0 * float(local)) < 1e-5


def test_the_config_default_is_the_one_iteration_constant():
    from nemf_core.optimization import DEFAULT_ITERATIONS
    from nemf_core.tasks.reconstruct import FIT_TTO

    assert TTOConfig().iterations == FIT_TTO.iterations == DEFAULT_ITERATIONS == 600


def test_a_task_takes_its_iteration_count_from_the_config_or_the_argument():
    from nemf_core.optimization.engine import task_config
    from nemf_core.tasks.reconstruct import FIT_TTO

    assert task_config(TTOConfig(iterations=50), None).iterations == 50
    assert task_config(None, 50, FIT_TTO) == TTOConfig(iterations=50, lambda_local=1.0)
    assert task_config(None, None, FIT_TTO) is FIT_TTO
    assert task_config(TTOConfig(iterations=50), 50).iterations == 50  # both, agreeing


def test_a_count_that_conflicts_with_the_config_is_refused():
    from nemf_core.optimization.engine import task_config

    with pytest.raises(ValueError, match="iterations=60 conflicts with config.iterations=50"):
        task_config(TTOConfig(iterations=50), 60)


def test_the_iteration_limit_refuses_counts_over_it_naming_both():
    from nemf_core.optimization.iterations import MAX_ITERATIONS, check_iterations

    assert check_iterations(MAX_ITERATIONS) == MAX_ITERATIONS
    with pytest.raises(ValueError, match=f"iterations: 100000000 is more than the limit of {MAX_ITERATIONS}"):
        check_iterations(100_000_000)
    with pytest.raises(ValueError, match="negative"):
        check_iterations(-1)


def test_the_iteration_constants_import_without_torch():
    import subprocess
    import sys

    code = "import sys, nemf_core.optimization.iterations; sys.exit('torch' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


def _clip(targets: Targets, b: int) -> Targets:
    """Clip b's observations, as a batch of one."""
    t = targets
    return Targets(*(x[b : b + 1] for x in (t.local_rotmats, t.root_positions, t.joint_mask, t.root_mask)))


@contextmanager
def _threads(n: int):
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


@pytest.mark.parametrize(
    "fused_paths, frames, threads", [(True, 20, 1), (True, 1, 1), (False, 20, 1), (True, 20, 2)]
)
def test_each_clip_of_a_batch_ends_where_it_ends_alone_to_the_bit(
    tiny_checkpoint, fused_paths, frames, threads
):
    """Three clips with different masks optimized together reach, each, the very latents they reach
    alone: the sum of the clips' energies is minimized (a mean scales each gradient by 1/B, which Adam
    undoes only up to its eps) and each clip decodes to the bits it gets alone, on the fused paths and
    (clip by clip) on the autograd paths, at one frame and on two threads; the loss is the clips' mean
    energy."""
    from nemf_core.model import fused

    model = load_checkpoint(tiny_checkpoint)
    z_l, z_g = sample_latents(model, 3, seed=1)
    with torch.no_grad():
        R, root = decode_tensors(model, z_l, z_g, frames=frames)
    targets = Targets.full(R, root)
    targets.joint_mask = (torch.rand(R.shape[:3], generator=torch.Generator().manual_seed(0)) < 0.5).float()
    targets.root_mask[1] = 0
    zl0, zg0 = sample_latents(model, 3, seed=2)
    cfg = TTOConfig(iterations=12 if threads == 1 else 4)  # two threads collapse on a busy machine
    with _threads(threads), nullcontext() if fused_paths else fused.disabled():
        together = optimize_latents(model, targets, zl0, zg0, cfg)
        alone = [
            optimize_latents(model, _clip(targets, b), zl0[b, None], zg0[b, None], cfg) for b in range(3)
        ]
    for b, one in enumerate(alone):
        assert torch.equal(together.z_local[b, None], one.z_local), b
        assert torch.equal(together.z_global[b, None], one.z_global), b
    mean = [sum(one.losses[i] for one in alone) / 3 for i in range(cfg.iterations)]
    assert together.losses == pytest.approx(mean, rel=1e-5)


def test_a_batch_decodes_clip_by_clip_unless_it_is_one_measurement(tiny_checkpoint):
    """Clip by clip for any batch of two or more, on any path, precision and thread count (no kernel's
    rounding is trusted to be the same at every row count); one clip is decoded as it is; a batch that
    is one measurement (``batch_exact=False``) together."""
    from dataclasses import replace

    from nemf_core.model import fused
    from nemf_core.optimization.engine import decodes_clipwise

    model = load_checkpoint(tiny_checkpoint)
    z_l, z_g = sample_latents(model, 2, seed=0)
    cfg = TTOConfig()
    for threads in (1, 2):
        with _threads(threads):
            assert decodes_clipwise(model, z_l, z_g, 20, cfg)
            assert decodes_clipwise(model, z_l, z_g, 1, cfg)
            assert decodes_clipwise(model, z_l, z_g, 20, replace(cfg, bf16=True))
            with fused.disabled():
                assert decodes_clipwise(model, z_l, z_g, 20, cfg)
            assert not decodes_clipwise(model, z_l[:1], z_g[:1], 20, cfg)
            assert not decodes_clipwise(model, z_l[:1], z_g[:1], 1, replace(cfg, bf16=True))
            assert not decodes_clipwise(model, z_l, z_g, 20, replace(cfg, batch_exact=False))
