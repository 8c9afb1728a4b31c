"""Axis-angle vectors, skew-symmetric matrices and the geodesic distance."""

import math

import pytest
import torch

from nemf_core.rotations import (
    axis_angle_to_matrix,
    geodesic_distance,
    matrix_to_axis_angle,
    skew_to_vector,
)

DTYPES = [torch.float32, torch.float64]


def random_rotvecs(n, dtype, seed=0):
    """Random axes with angles in (0, pi)."""
    torch.manual_seed(seed)
    axis = torch.randn(n, 3, dtype=torch.float64)
    axis = axis / axis.norm(dim=-1, keepdim=True)
    angle = torch.rand(n, 1, dtype=torch.float64) * (math.pi - 0.02) + 0.01
    return (axis * angle).to(dtype)


def skew(w):
    x, y, z = w.unbind(-1)
    o = torch.zeros_like(x)
    rows = [torch.stack([o, -z, y], -1), torch.stack([z, o, -x], -1), torch.stack([-y, x, o], -1)]
    return torch.stack(rows, -2)


def test_axis_angle_pin_quarter_turn_about_z():
    """(0, 0, pi/2) is 90 degrees about +z: x -> y."""
    R = axis_angle_to_matrix(torch.tensor([0.0, 0.0, math.pi / 2], dtype=torch.float64))
    expected = torch.tensor([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]], dtype=torch.float64)
    assert torch.allclose(R, expected, atol=1e-12)


@pytest.mark.parametrize("dtype", DTYPES)
def test_axis_angle_round_trip(dtype):
    """Rotation vectors with angles in (0, pi) survive vector -> matrix -> vector, keeping dtype."""
    v = random_rotvecs(50, dtype)
    R = axis_angle_to_matrix(v)
    assert R.dtype == dtype and R.shape == (50, 3, 3)
    back = matrix_to_axis_angle(R)
    assert back.dtype == dtype
    tol = 1e-4 if dtype == torch.float32 else 1e-9
    assert (back - v).abs().max() < tol


def test_matrix_to_axis_angle_angle_is_at_most_pi():
    """A 270 degree turn about z reads back as 90 degrees about -z."""
    R = axis_angle_to_matrix(torch.tensor([0.0, 0.0, 1.5 * math.pi], dtype=torch.float64))
    expected = torch.tensor([0.0, 0.0, -math.pi / 2], dtype=torch.float64)
    assert torch.allclose(matrix_to_axis_angle(R), expected, atol=1e-9)


def test_skew_to_vector_inverts_the_cross_product_matrix():
    """skew_to_vector([w]x) == w, and the symmetric part is ignored."""
    torch.manual_seed(1)
    w = torch.randn(7, 3, dtype=torch.float64)
    S = torch.randn(7, 3, 3, dtype=torch.float64)
    S = S + S.transpose(-1, -2)
    assert torch.allclose(skew_to_vector(skew(w)), w, atol=1e-12)
    assert torch.allclose(skew_to_vector(skew(w) + S), w, atol=1e-12)


@pytest.mark.parametrize("degrees", [30.0, 90.0, 120.0, 170.0])
def test_geodesic_distance_of_known_angles(degrees):
    """R1 and R1 @ rot(axis, theta) are theta radians apart, whatever R1 and the axis."""
    R1 = axis_angle_to_matrix(random_rotvecs(10, torch.float64, seed=2))
    torch.manual_seed(3)
    axes = torch.randn(10, 3, dtype=torch.float64)
    axes = axes / axes.norm(dim=-1, keepdim=True)
    R2 = R1 @ axis_angle_to_matrix(axes * math.radians(degrees))
    d = geodesic_distance(R1, R2)
    assert d.shape == (10,)
    assert torch.allclose(d, torch.full((10,), math.radians(degrees), dtype=torch.float64), atol=1e-9)
    assert torch.allclose(geodesic_distance(R2, R1), d, atol=1e-12)


def test_geodesic_distance_floor_at_zero_and_finite_gradient():
    """Identical rotations read as the documented floor acos(1 - 1e-6) and still give finite gradients."""
    R = axis_angle_to_matrix(random_rotvecs(4, torch.float64, seed=4)).requires_grad_(True)
    d = geodesic_distance(R, R.detach())
    floor = math.acos(1 - 1e-6)
    assert torch.allclose(d, torch.full((4,), floor, dtype=torch.float64), atol=1e-12)
    assert floor < 2e-3
    d.sum().backward()
    assert torch.isfinite(R.grad).all()


def test_geodesic_distance_is_below_pi_at_half_turn():
    """A half turn reads just under pi (the clamp), never NaN."""
    R = axis_angle_to_matrix(torch.tensor([math.pi, 0.0, 0.0], dtype=torch.float64))
    d = geodesic_distance(R, torch.eye(3, dtype=torch.float64))
    assert torch.isfinite(d) and math.pi - 2e-3 < float(d) <= math.pi


def test_axis_angle_wrong_shapes_raise_valueerror_naming_the_shape():
    """Vectors need (..., 3), matrices (..., 3, 3)."""
    with pytest.raises(ValueError, match=r"\(\.\.\., 3\).*\(2, 4\)"):
        axis_angle_to_matrix(torch.zeros(2, 4))
    with pytest.raises(ValueError, match=r"\(\.\.\., 3, 3\).*\(3, 3, 2\)"):
        matrix_to_axis_angle(torch.zeros(3, 3, 2))
