import math

import numpy as np
import pytest
import torch

from nemf_core.motion.fill import brackets, fill_points, fill_quats, restore_points, restore_quats
from nemf_core.rotations import quat_conjugate, quat_multiply


def mask_of(T, frames):
    m = torch.zeros(1, T, dtype=torch.bool)
    m[0, frames] = True
    return m


def angle_between(a, b):
    d = quat_multiply(a, quat_conjugate(b))
    return 2 * torch.acos(d[..., 0].abs().clamp(max=1))


def test_brackets_find_the_observed_frames_around_each_frame():
    lo, hi, w = brackets(mask_of(10, [2, 6]))
    assert lo[0].tolist() == [2, 2, 2, 2, 2, 2, 6, 6, 6, 6]
    assert hi[0].tolist() == [2, 2, 2, 6, 6, 6, 6, 6, 6, 6]
    np.testing.assert_allclose(w[0, 2:7].numpy(), [0, 0.25, 0.5, 0.75, 0])


def test_points_are_lerped_between_and_held_outside():
    p = torch.zeros(1, 10, 3, dtype=torch.float64)
    p[0, 2] = torch.tensor([1.0, 0, 0])
    p[0, 6] = torch.tensor([5.0, 4, 0])
    out = fill_points(p, mask_of(10, [2, 6]))[0]
    np.testing.assert_allclose(out[4].numpy(), [3.0, 2.0, 0.0])
    np.testing.assert_allclose(out[0].numpy(), [1.0, 0, 0])
    np.testing.assert_allclose(out[9].numpy(), [5.0, 4, 0])


def test_quaternions_are_slerped_per_joint_with_their_own_keys():
    T = 9
    q = torch.zeros(1, T, 2, 4, dtype=torch.float64)
    q[..., 0] = 1.0
    q[0, 8, 0] = torch.tensor([math.cos(math.pi / 4), math.sin(math.pi / 4), 0, 0])  # 90 deg about x
    q[0, 4, 1] = torch.tensor([0.0, 0, 0, 1])  # joint 1: 180 deg about z at frame 4 only
    mask = torch.zeros(1, T, 2, dtype=torch.bool)
    mask[0, [0, 8], 0] = True
    mask[0, [0, 4], 1] = True
    out = fill_quats(q, mask)
    half = torch.tensor([math.cos(math.pi / 8), math.sin(math.pi / 8), 0, 0], dtype=torch.float64)
    assert float(angle_between(out[0, 4, 0], half)) < 1e-9
    assert (
        float(
            angle_between(
                out[0, 2, 1],
                torch.tensor([math.cos(math.pi / 4), 0, 0, math.sin(math.pi / 4)], dtype=torch.float64),
            )
        )
        < 1e-9
    )
    assert float(angle_between(out[0, 8, 1], q[0, 4, 1])) < 1e-9  # held after its last key


def test_a_joint_never_observed_takes_the_default():
    q = torch.zeros(1, 5, 1, 4)
    default = torch.tensor([[0.0, 1.0, 0.0, 0.0]])
    out = fill_quats(q, torch.zeros(1, 5, 1, dtype=torch.bool), default=default)
    assert torch.equal(out[0, :, 0], default.expand(5, 4))


@pytest.mark.parametrize("seed", [0, 1])
def test_restore_hits_every_key_and_moves_smoothly(seed):
    g = torch.Generator().manual_seed(seed)
    T, J = 30, 3
    pred = (
        torch.nn.functional.normalize(torch.randn(1, 1, J, 4, generator=g, dtype=torch.float64), dim=-1)
        .expand(1, T, J, 4)
        .clone()
    )
    keys = torch.nn.functional.normalize(torch.randn(1, T, J, 4, generator=g, dtype=torch.float64), dim=-1)
    mask = torch.zeros(1, T, J, dtype=torch.bool)
    mask[0, [0, 12, 29]] = True
    out = restore_quats(pred, keys, mask)
    assert float(angle_between(out[mask], keys[mask]).max()) < 1e-6  # acos resolution
    steps = angle_between(out[0, 1:], out[0, :-1])
    assert float(steps.max()) < math.pi / 4  # spread over the frames, no jump at a key

    p = torch.zeros(1, T, 3, dtype=torch.float64)
    kp = torch.randn(1, T, 3, generator=g, dtype=torch.float64)
    outp = restore_points(p, kp, mask[..., 0])
    np.testing.assert_allclose(outp[0, [0, 12, 29]].numpy(), kp[0, [0, 12, 29]].numpy(), atol=1e-12)
    jumps = (outp[0, 1:] - outp[0, :-1]).norm(dim=-1)
    assert float(jumps.max()) < float((kp[0, 12] - kp[0, 0]).norm() + (kp[0, 29] - kp[0, 12]).norm()) / 4
