"""6D rotations: the first two matrix ROWS, and Gram-Schmidt back to a rotation."""

import pytest
import torch

from nemf_core.rotations import matrix_to_sixd, sixd_to_matrix

DTYPES = [torch.float32, torch.float64]
TOL = {torch.float32: 1e-5, torch.float64: 1e-12}


def random_rotmats(shape, dtype, seed=0):
    torch.manual_seed(seed)
    Q, Rr = torch.linalg.qr(torch.randn(*shape, 3, 3, dtype=torch.float64))
    Q = Q * torch.sign(torch.diagonal(Rr, dim1=-2, dim2=-1))[..., None, :]
    Q[torch.linalg.det(Q) < 0] *= -1.0
    return Q.to(dtype)


def test_identity_is_100_010():
    """The identity's 6D is [1, 0, 0, 0, 1, 0]."""
    assert torch.equal(matrix_to_sixd(torch.eye(3)), torch.tensor([1.0, 0, 0, 0, 1, 0]))


def test_sixd_pins_rows_not_columns_with_90_degrees_about_z():
    """Rz(90) = [[0,-1,0],[1,0,0],[0,0,1]]: its 6D is the first two rows [0,-1,0, 1,0,0]
    (columns would give [0,1,0, -1,0,0])."""
    Rz90 = torch.tensor([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    assert torch.equal(matrix_to_sixd(Rz90), torch.tensor([0.0, -1.0, 0.0, 1.0, 0.0, 0.0]))
    assert torch.equal(sixd_to_matrix(torch.tensor([0.0, -1.0, 0.0, 1.0, 0.0, 0.0])), Rz90)


@pytest.mark.parametrize("dtype", DTYPES)
def test_matrix_to_sixd_to_matrix_round_trip(dtype):
    """Random rotations survive matrix -> 6D -> matrix, keeping dtype and batch shape."""
    R = random_rotmats((40, 3), dtype)
    d6 = matrix_to_sixd(R)
    assert d6.shape == (40, 3, 6) and d6.dtype == dtype
    back = sixd_to_matrix(d6)
    assert back.dtype == dtype
    assert (back - R).abs().max() < TOL[dtype] * 10


@pytest.mark.parametrize("dtype", DTYPES)
def test_sixd_to_matrix_to_sixd_round_trip(dtype):
    """6D taken from a rotation comes back unchanged."""
    d6 = matrix_to_sixd(random_rotmats((25,), dtype, seed=1))
    assert (matrix_to_sixd(sixd_to_matrix(d6)) - d6).abs().max() < TOL[dtype] * 10


def test_arbitrary_sixd_gives_a_proper_rotation_whose_first_row_is_the_normalized_first_half():
    """Gram-Schmidt: any non-degenerate 6D maps to an orthonormal matrix with det +1; row 0 is a/|a|,
    row 1 lies in the plane of a and b on b's side."""
    torch.manual_seed(2)
    d6 = torch.randn(100, 6, dtype=torch.float64) * 3
    R = sixd_to_matrix(d6)
    assert (R @ R.transpose(-1, -2) - torch.eye(3, dtype=torch.float64)).abs().max() < 1e-12
    assert (torch.linalg.det(R) - 1).abs().max() < 1e-12
    a, b = d6[:, :3], d6[:, 3:]
    assert torch.allclose(R[:, 0], a / a.norm(dim=-1, keepdim=True), atol=1e-12)
    assert ((R[:, 1] * b).sum(-1) > 0).all()
    assert (torch.linalg.cross(a, b, dim=-1) * R[:, 2]).sum(-1).gt(0).all()


def test_sixd_to_matrix_ignores_scale_of_each_half():
    """Scaling either half by a positive factor gives the same rotation."""
    torch.manual_seed(3)
    d6 = torch.randn(10, 6, dtype=torch.float64)
    scaled = torch.cat([d6[:, :3] * 5.0, d6[:, 3:] * 0.2], dim=-1)
    assert torch.allclose(sixd_to_matrix(d6), sixd_to_matrix(scaled), atol=1e-12)


def test_sixd_to_matrix_is_differentiable():
    """Gradients of a loss on the matrix reach the 6D input and are finite."""
    torch.manual_seed(4)
    d6 = torch.randn(8, 6, dtype=torch.float64, requires_grad=True)
    sixd_to_matrix(d6).sum().backward()
    assert d6.grad is not None and torch.isfinite(d6.grad).all() and d6.grad.abs().sum() > 0


def test_sixd_wrong_shapes_raise_valueerror_naming_the_shape():
    """6D needs (..., 6) and matrices (..., 3, 3); the message shows the shape given."""
    with pytest.raises(ValueError, match=r"\(\.\.\., 6\).*\(2, 5\)"):
        sixd_to_matrix(torch.zeros(2, 5))
    with pytest.raises(ValueError, match=r"\(\.\.\., 3, 3\).*\(2, 2, 3\)"):
        matrix_to_sixd(torch.zeros(2, 2, 3))
