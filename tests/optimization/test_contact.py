import pytest
import torch

from nemf_core.model.checkpoint import load_checkpoint
from nemf_core.model.decoding import decode_kinematics, decode_tensors
from nemf_core.optimization import Targets, TTOConfig, optimize_latents
from nemf_core.optimization.contact import contact_clip_terms
from nemf_core.optimization.engine import energy
from nemf_core.tasks.sample import sample_latents
from tests.optimization.test_engine import _clip


def _still_and_sliding(T=10):
    """Two clips of one joint chain: a root that stands, and one that slides 1 cm per frame along x."""
    local_R = torch.eye(3).expand(2, T, 2, 3, 3).clone()
    P = torch.zeros(2, T, 2, 3)
    P[:, :, 1, 1] = -0.9  # the foot below the root
    root = torch.zeros(2, T, 3)
    root[1, :, 0] = 0.01 * torch.arange(T)
    return local_R, root, P


def test_the_contact_term_is_the_weighted_horizontal_foot_speed_and_leaves_the_predictions_alone():
    local_R, root, P = _still_and_sliding()
    logits = torch.full((2, 10, 1), 20.0, requires_grad=True)  # contact everywhere
    root.requires_grad_(True)
    c = contact_clip_terms(local_R, root, P, logits, [1], "y", 30.0, 2.0)
    assert float(c[0].detach()) == pytest.approx(0.0, abs=1e-3)
    assert float(c[1].detach()) == pytest.approx(2.0 * 0.3, rel=1e-3)  # 1 cm per frame at 30 fps = 0.3 m/s
    c.sum().backward()
    assert logits.grad is None or not logits.grad.any()
    assert root.grad[1].abs().sum() > 0
    no_contact = contact_clip_terms(local_R, root, P, torch.full((2, 10, 1), -20.0), [1], "y", 30.0, 2.0)
    assert no_contact.abs().max() < 1e-6
    vertical = root.detach().clone()
    vertical[1] = 0
    vertical[1, :, 1] = 0.01 * torch.arange(10)  # moving up is not sliding
    assert contact_clip_terms(local_R, vertical, P, logits, [1], "y", 30.0, 2.0)[1] < 1e-3


def test_the_energy_adds_the_contact_term_and_a_batch_still_ends_as_each_clip_alone(tiny_checkpoint):
    model = load_checkpoint(tiny_checkpoint)
    torch.set_num_threads(1)
    z_l, z_g = sample_latents(model, 2, seed=1)
    with torch.no_grad():
        R, root = decode_tensors(model, z_l, z_g, frames=20)
    targets = Targets.full(R, root)
    targets.joint_mask[:, 5:15] = 0
    targets.root_mask[:, 5:15] = 0
    zl0, zg0 = sample_latents(model, 2, seed=2)
    plain, with_contact = TTOConfig(iterations=6), TTOConfig(iterations=6, lambda_contact=1.0)
    with torch.no_grad():
        e0 = energy(model, zl0, zg0, targets, plain)
        e1 = energy(model, zl0, zg0, targets, with_contact)
        local_R, path, G, P, logits = decode_kinematics(
            model, zl0, zg0, targets.root_positions[:, 0], 20, contacts=True
        )
        sk = model.skeleton
        feet = [sk.index(n) for n in model.profile.contact_joints]
        expected = contact_clip_terms(local_R, path, P, logits, feet, sk.up_axis, model.fps, 1.0).mean()
    assert float(e1 - e0) == pytest.approx(float(expected), rel=1e-4, abs=1e-7)
    together = optimize_latents(model, targets, zl0, zg0, with_contact)
    for b in range(2):
        alone = optimize_latents(model, _clip(targets, b), zl0[b, None], zg0[b, None], with_contact)
        assert torch.equal(together.z_local[b, None], alone.z_local)
    assert not torch.equal(together.z_local, optimize_latents(model, targets, zl0, zg0, plain).z_local)
