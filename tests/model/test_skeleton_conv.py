import torch

from nemf_core.model.skeleton_conv import SkeletonConv, SkeletonPool, SkeletonResidual
from nemf_core.model.topology import joint_distances

CHAIN = (-1, 0, 1, 2, 3, 4)


def test_output_of_a_joint_ignores_joints_beyond_the_neighbour_distance():
    torch.manual_seed(0)
    conv = SkeletonConv(CHAIN, c_in=3, c_out=2, kernel=3, distance=1)
    x = torch.randn(1, 6 * 3, 10)
    y = conv(x).reshape(1, 6, 2, 10)
    x2 = x.clone().reshape(1, 6, 3, 10)
    x2[:, 5] += 10.0  # perturb the last joint only
    y2 = conv(x2.reshape(1, 18, 10)).reshape(1, 6, 2, 10)
    changed = (y2 - y).abs().amax(dim=(0, 2, 3)) > 1e-6
    d = joint_distances(CHAIN)[5]
    assert changed.tolist() == (d <= 1).tolist()


def test_stride_two_halves_time_and_pool_averages_groups():
    block = SkeletonResidual(CHAIN, 3, 4, kernel=4, stride=2, distance=2, pool=True)
    y = block(torch.randn(2, 18, 16))
    assert y.shape == (2, len(block.parents_out) * 4, 8)
    pool = SkeletonPool((-1, 0), channels=1)
    out = pool(torch.tensor([[[1.0], [3.0]]]).reshape(1, 2, 1))
    assert out.flatten().tolist() == [2.0]


def test_any_joint_count_builds_a_normalized_block():
    """The released code's GroupNorm(8, C) broke on 27 joints x 15 channels; one group per joint does not."""
    parents = tuple([-1] + list(range(26)))
    block = SkeletonResidual(parents, 15, 30, kernel=4, stride=2, distance=2, pool=True)
    assert block(torch.randn(1, 27 * 15, 8)).isfinite().all()


def test_kernel_one_convolutions_as_matrix_products_equal_the_convolutions():
    """The shortcut's per-joint 1x1 convolution (stride 1 and 2) and an ungrouped 1x1 convolution run
    as matrix products; they must give what the Conv1d modules themselves compute."""
    from nemf_core.model.skeleton_conv import pointwise

    torch.manual_seed(1)
    x = torch.randn(2, 6 * 3, 11)
    for stride in (1, 2):
        conv = SkeletonConv(CHAIN, c_in=3, c_out=5, kernel=1, stride=stride, distance=0, padding=0)
        assert conv.own_joint_only
        assert torch.allclose(conv(x), conv.conv(x), atol=1e-6)
    dense = torch.nn.Conv1d(18, 7, 1)
    assert torch.allclose(pointwise(dense, x), dense(x), atol=1e-6)
