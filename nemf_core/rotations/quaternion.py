"""Unit quaternions in wxyz order (scalar first)."""

import roma
import torch

_XYZW_FROM_WXYZ = [1, 2, 3, 0]
_WXYZ_FROM_XYZW = [3, 0, 1, 2]


def _check_last(x: torch.Tensor, size: int, name: str) -> None:
    if x.shape[-1] != size:
        raise ValueError(f"{name} must have shape (..., {size}), got {tuple(x.shape)}")


def quat_normalize(q: torch.Tensor, eps: float = 1e-12) -> torch.Tensor:
    """Scale quaternions (..., 4) to unit length."""
    _check_last(q, 4, "quaternion")
    return q / q.norm(dim=-1, keepdim=True).clamp_min(eps)


def quat_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """Unit quaternions (..., 4) wxyz -> rotation matrices (..., 3, 3)."""
    _check_last(q, 4, "quaternion")
    return roma.unitquat_to_rotmat(q[..., _XYZW_FROM_WXYZ])


def matrix_to_quat(R: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (..., 3, 3) -> unit quaternions (..., 4) wxyz with w >= 0."""
    if R.shape[-2:] != (3, 3):
        raise ValueError(f"rotation matrix must have shape (..., 3, 3), got {tuple(R.shape)}")
    q = roma.rotmat_to_unitquat(R)[..., _WXYZ_FROM_XYZW]
    return torch.where(q[..., :1] < 0, -q, q)


def quat_conjugate(q: torch.Tensor) -> torch.Tensor:
    """Conjugate (the inverse for unit quaternions) of (..., 4) wxyz."""
    _check_last(q, 4, "quaternion")
    return q * q.new_tensor([1.0, -1.0, -1.0, -1.0])


def quat_multiply(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Hamilton product a * b of (..., 4) wxyz quaternions; rotates by b first, then a."""
    _check_last(a, 4, "quaternion")
    _check_last(b, 4, "quaternion")
    aw, ax, ay, az = a.unbind(-1)
    bw, bx, by, bz = b.unbind(-1)
    return torch.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        dim=-1,
    )


def quat_slerp(a: torch.Tensor, b: torch.Tensor, w: torch.Tensor | float) -> torch.Tensor:
    """Shortest-path spherical interpolation from a (w=0) to b (w=1).

    a, b: (..., 4) unit wxyz quaternions; w: weights broadcastable to (...,). Returns (..., 4).
    """
    w = torch.as_tensor(w, dtype=a.dtype, device=a.device)
    dot = (a * b).sum(-1)
    b = torch.where((dot < 0)[..., None], -b, b)
    dot = dot.abs().clamp(max=1.0)
    theta = torch.acos(dot)
    sin_theta = torch.sin(theta)
    near = sin_theta < 1e-6
    safe = torch.where(near, torch.ones_like(sin_theta), sin_theta)
    wa = torch.where(near, 1.0 - w, torch.sin((1.0 - w) * theta) / safe)
    wb = torch.where(near, w * torch.ones_like(theta), torch.sin(w * theta) / safe)
    return quat_normalize(wa[..., None] * a + wb[..., None] * b)


def quat_make_continuous(q: torch.Tensor, dim: int = 0) -> torch.Tensor:
    """Flip signs along ``dim`` (time) so that consecutive quaternions have a non-negative dot product.

    q: (..., 4) wxyz, with ``dim`` indexing frames. Returns the same rotations, sign-continuous.
    """
    _check_last(q, 4, "quaternion")
    q = q.movedim(dim, 0)
    dots = (q[1:] * q[:-1]).sum(-1)
    flips = torch.cumprod(torch.where(dots < 0, -1.0, 1.0).to(q.dtype), dim=0)
    signs = torch.cat([torch.ones_like(q[:1, ..., 0]), flips], dim=0)
    return (q * signs[..., None]).movedim(0, dim)
