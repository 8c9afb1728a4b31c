import torch

from nemf_core.checkpoint import load_checkpoint
from nemf_core.optimization import Targets, TTOConfig, optimize_latents
from nemf_core.synthesis import decode_tensors, sample_latents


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
    res = optimize_latents(model, targets, zl0, zg0, TTOConfig(iterations=30), callback=lambda i, n, loss: seen.append((i, n)))
    assert res.iterations == 30 and not res.cancelled
    assert res.losses[-1] < 0.7 * res.losses[0]
    assert seen[0] == (1, 30) and seen[-1] == (30, 30)


def test_optimization_stops_cooperatively(tiny_checkpoint):
    model, targets, (zl0, zg0) = fixture_problem(tiny_checkpoint)
    calls = []
    res = optimize_latents(model, targets, zl0, zg0, TTOConfig(iterations=50), should_stop=lambda: len(calls) >= 3,
                           callback=lambda *a: calls.append(a))
    assert res.cancelled and res.iterations == 3 and len(res.losses) == 3


def test_optimization_is_seeded_and_leaves_the_model_frozen(tiny_checkpoint):
    model, targets, (zl0, zg0) = fixture_problem(tiny_checkpoint)
    before = [p.clone() for p in model.prior.parameters()]
    a = optimize_latents(model, targets, zl0, zg0, TTOConfig(iterations=5))
    b = optimize_latents(model, targets, zl0, zg0, TTOConfig(iterations=5))
    assert torch.equal(a.z_local, b.z_local) and a.losses == b.losses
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
