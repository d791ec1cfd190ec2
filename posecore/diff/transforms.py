"""Batched rotation parameterisations, rigid transforms and pinhole projection in torch.

Conventions as posecore.conventions: column-vector rotations, quaternions (w, x, y, z), OpenCV
camera. Everything follows the input's device and dtype and is differentiable. The numpy twins
live in posecore.se3 and posecore.camera; tests check that both give the same numbers.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from posecore.diff.checks import check_tensor


def _skew(v: torch.Tensor) -> torch.Tensor:
    """(*, 3) -> (*, 3, 3) cross-product matrices."""
    z = torch.zeros_like(v[..., 0])
    x, y, w = v.unbind(-1)
    return torch.stack([z, -w, y, w, z, -x, -y, x, z], dim=-1).reshape(v.shape[:-1] + (3, 3))


def axis_angle_to_matrix(axis_angle: torch.Tensor) -> torch.Tensor:
    """(*, 3) axis-angle (radians) -> (*, 3, 3), Rodrigues' formula.

    Near zero angle the coefficients sin(t)/t and (1 - cos t)/t^2 use their Taylor series, so
    the value and its gradient stay finite at exactly zero.
    """
    check_tensor(axis_angle, "axis_angle", ("...", 3))
    return _axis_angle_to_matrix(axis_angle)


def _axis_angle_to_matrix(axis_angle: torch.Tensor) -> torch.Tensor:
    """`axis_angle_to_matrix` without the input check (a refinement step's inner loop: the
    check's finiteness test is a host read)."""
    theta2 = (axis_angle * axis_angle).sum(-1, keepdim=True)[..., None]  # (*, 1, 1)
    small = theta2 < 1e-8
    safe2 = torch.where(small, torch.ones_like(theta2), theta2)
    theta = safe2.sqrt()
    a = torch.where(small, 1.0 - theta2 / 6.0, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta2 / 24.0, (1.0 - torch.cos(theta)) / safe2)
    Kx = _skew(axis_angle)
    eye = torch.eye(3, dtype=axis_angle.dtype, device=axis_angle.device)
    return eye + a * Kx + b * (Kx @ Kx)


def quaternion_to_matrix(quat: torch.Tensor) -> torch.Tensor:
    """(*, 4) quaternions (w, x, y, z), any non-zero norm -> (*, 3, 3)."""
    check_tensor(quat, "quat", ("...", 4))
    q = quat / quat.norm(dim=-1, keepdim=True)
    w, x, y, z = q.unbind(-1)
    m = [
        1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
        2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
        2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
    ]  # fmt: skip
    return torch.stack(m, dim=-1).reshape(q.shape[:-1] + (3, 3))


def matrix_to_quaternion(R: torch.Tensor) -> torch.Tensor:
    """(*, 3, 3) -> (*, 4) unit quaternions (w, x, y, z) with w >= 0.

    Uses the largest of the four candidate denominators per matrix (Shepperd's method), which
    is stable for every rotation, including angles near pi.
    """
    check_tensor(R, "R", ("...", 3, 3))
    m = R
    tr = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    cands = torch.stack(
        [
            torch.stack(
                [
                    1 + tr,
                    m[..., 2, 1] - m[..., 1, 2],
                    m[..., 0, 2] - m[..., 2, 0],
                    m[..., 1, 0] - m[..., 0, 1],
                ],
                -1,
            ),
            torch.stack(
                [
                    m[..., 2, 1] - m[..., 1, 2],
                    1 + 2 * m[..., 0, 0] - tr,
                    m[..., 0, 1] + m[..., 1, 0],
                    m[..., 0, 2] + m[..., 2, 0],
                ],
                -1,
            ),
            torch.stack(
                [
                    m[..., 0, 2] - m[..., 2, 0],
                    m[..., 0, 1] + m[..., 1, 0],
                    1 + 2 * m[..., 1, 1] - tr,
                    m[..., 1, 2] + m[..., 2, 1],
                ],
                -1,
            ),
            torch.stack(
                [
                    m[..., 1, 0] - m[..., 0, 1],
                    m[..., 0, 2] + m[..., 2, 0],
                    m[..., 1, 2] + m[..., 2, 1],
                    1 + 2 * m[..., 2, 2] - tr,
                ],
                -1,
            ),
        ],
        dim=-2,
    )  # (*, 4 candidates, 4); candidate i has 4 q_i^2 at position i (times 1)
    diag = torch.stack([1 + tr, 1 + 2 * m[..., 0, 0] - tr, 1 + 2 * m[..., 1, 1] - tr,
                        1 + 2 * m[..., 2, 2] - tr], -1)  # fmt: skip
    best = diag.argmax(-1)
    q = torch.gather(cands, -2, best[..., None, None].expand(best.shape + (1, 4)))[..., 0, :]
    q = q / q.norm(dim=-1, keepdim=True)
    return torch.where(q[..., :1] < 0, -q, q)


def matrix_to_axis_angle(R: torch.Tensor) -> torch.Tensor:
    """(*, 3, 3) -> (*, 3) axis-angle with angle in [0, pi] (through the quaternion)."""
    q = matrix_to_quaternion(R)
    vec = q[..., 1:]
    s = vec.norm(dim=-1, keepdim=True)
    angle = 2.0 * torch.atan2(s, q[..., :1])
    small = s < 1e-8
    scale = torch.where(small, 2.0 / q[..., :1].clamp(min=1e-12), angle / s.clamp(min=1e-12))
    return vec * scale


def rotation_6d_to_matrix(d6: torch.Tensor) -> torch.Tensor:
    """(*, 6) -> (*, 3, 3): Gram-Schmidt of two 3-vectors into the first two COLUMNS of R
    (Zhou et al., CVPR 2019); the third column is their cross product."""
    check_tensor(d6, "d6", ("...", 6))
    a1, a2 = d6[..., :3], d6[..., 3:]
    b1 = F.normalize(a1, dim=-1)
    b2 = F.normalize(a2 - (b1 * a2).sum(-1, keepdim=True) * b1, dim=-1)
    b3 = torch.cross(b1, b2, dim=-1)
    return torch.stack([b1, b2, b3], dim=-1)


def matrix_to_rotation_6d(R: torch.Tensor) -> torch.Tensor:
    """(*, 3, 3) -> (*, 6): the first two columns, the inverse of rotation_6d_to_matrix."""
    check_tensor(R, "R", ("...", 3, 3))
    return torch.cat([R[..., :, 0], R[..., :, 1]], dim=-1)


def transform_points(R: torch.Tensor, t: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """Apply dst_from_src = (R (B, 3, 3), t (B, 3)) to points (B, N, 3) or (N, 3) -> (B, N, 3)."""
    check_tensor(R, "R", (None, 3, 3))
    check_tensor(t, "t", (R.shape[0], 3))
    if points.ndim == 2:
        check_tensor(points, "points", (None, 3))
    else:
        check_tensor(points, "points", (R.shape[0], None, 3))
    return _transform_points(R, t, points)


def _transform_points(R: torch.Tensor, t: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """`transform_points` without the input checks (checked once by the caller)."""
    if points.ndim == 2:
        return torch.einsum("bij,nj->bni", R, points) + t[:, None, :]
    return torch.einsum("bij,bnj->bni", R, points) + t[:, None, :]


def project(points: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """Project camera-frame points (B, N, 3) with K (B, 3, 3) or (3, 3) to pixels (B, N, 2).

    u = fx x / z + s y / z + cx, v = fy y / z + cy (posecore.camera.project). Points with
    z <= 0 give meaningless values; callers mask them by depth.
    """
    check_tensor(points, "points", (None, None, 3), finite=False)
    if K.ndim == 2:
        K = K.expand(points.shape[0], 3, 3)
    check_tensor(K, "K", (points.shape[0], 3, 3))
    return _project(points, K)


def _project(points: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """`project` without the input checks, K (B, 3, 3)."""
    uvw = torch.einsum("bij,bnj->bni", K, points)
    return uvw[..., :2] / uvw[..., 2:3]
