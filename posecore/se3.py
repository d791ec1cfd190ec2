"""Rigid transforms (4x4, `dst_from_src`) and rotation parameterisations, in numpy.

All functions accept a leading batch shape `*` where noted. Rotations are 3x3 column-vector
matrices; axis-angle vectors are (3,) with the angle in radians as their norm; quaternions are
(w, x, y, z). Conversions go through scipy's Rotation (which stores (x, y, z, w)).
"""

from __future__ import annotations

import numpy as np

from posecore.checks import as_array, check_rotation


def _rotation():
    """scipy's Rotation class, imported on first use rather than with this module: posecore.pascal3d
    imports this module, so every `c2f` process and Blender worker (through posecore.records and
    synth.config) would pay scipy.spatial's 0.2 s start, most of them without converting a
    rotation."""
    from scipy.spatial.transform import Rotation

    return Rotation


def make_transform(R, t) -> np.ndarray:
    """Build `dst_from_src` (*, 4, 4) from a rotation (*, 3, 3) and a translation (*, 3)."""
    R = as_array(R, "R", ("...", 3, 3))
    t = as_array(t, "t", ("...", 3))
    batch = np.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    out = np.zeros(batch + (4, 4))
    out[..., :3, :3] = R
    out[..., :3, 3] = t
    out[..., 3, 3] = 1.0
    return out


def split_transform(T) -> tuple[np.ndarray, np.ndarray]:
    """Return (R (*, 3, 3), t (*, 3)) of a transform (*, 4, 4)."""
    T = as_array(T, "T", ("...", 4, 4))
    return T[..., :3, :3].copy(), T[..., :3, 3].copy()


def compose(*transforms) -> np.ndarray:
    """Compose transforms right to left: compose(c_from_b, b_from_a) = c_from_a."""
    if not transforms:
        raise ValueError("transforms: expected at least one (4, 4) transform, got none")
    out = as_array(transforms[0], "transforms[0]", ("...", 4, 4))
    for i, T in enumerate(transforms[1:], start=1):
        out = out @ as_array(T, f"transforms[{i}]", ("...", 4, 4))
    return out


def invert(T) -> np.ndarray:
    """Invert a rigid transform (*, 4, 4): b_from_a -> a_from_b, exactly (R^T, -R^T t)."""
    R, t = split_transform(T)
    Rt = np.swapaxes(R, -1, -2)
    return make_transform(Rt, -np.einsum("...ij,...j->...i", Rt, t))


def transform_points(T, points) -> np.ndarray:
    """Apply `dst_from_src` (4, 4) to points (N, 3) given in src; returns (N, 3) in dst."""
    T = as_array(T, "T", (4, 4))
    points = as_array(points, "points", (None, 3))
    return points @ T[:3, :3].T + T[:3, 3]


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """World pose of an OpenCV camera at `eye` looking at `target`: world_from_cam (4, 4).

    The camera's z axis points from eye to target, its y axis (image down) is the projection of
    -up onto the image plane, so `up` appears upward in the image.

    Raises:
        ValueError: when eye == target or the viewing direction is parallel to `up`.
    """
    eye = as_array(eye, "eye", (3,))
    target = as_array(target, "target", (3,))
    up = as_array(up, "up", (3,))
    z = target - eye
    nz = np.linalg.norm(z)
    if nz < 1e-12:
        raise ValueError("eye, target: expected distinct points, got the same point")
    z /= nz
    x = np.cross(z, up)  # image right = view direction x up
    nx = np.linalg.norm(x)
    if nx < 1e-9:
        raise ValueError("up: expected a direction not parallel to the viewing direction")
    x /= nx
    y = np.cross(z, x)
    return make_transform(np.stack([x, y, z], axis=1), eye)


def axis_angle_to_matrix(axis_angle) -> np.ndarray:
    """(*, 3) axis-angle (radians) -> (*, 3, 3) rotation matrices."""
    aa = as_array(axis_angle, "axis_angle", ("...", 3))
    return _rotation().from_rotvec(aa.reshape(-1, 3)).as_matrix().reshape(aa.shape[:-1] + (3, 3))


def matrix_to_axis_angle(R) -> np.ndarray:
    """(*, 3, 3) rotation matrices -> (*, 3) axis-angle with angle in [0, pi]."""
    R = check_rotation(R, "R")
    return _rotation().from_matrix(R.reshape(-1, 3, 3)).as_rotvec().reshape(R.shape[:-2] + (3,))


def quaternion_to_matrix(quat_wxyz) -> np.ndarray:
    """(*, 4) quaternions (w, x, y, z), any non-zero norm -> (*, 3, 3) rotation matrices."""
    q = as_array(quat_wxyz, "quat_wxyz", ("...", 4))
    norms = np.linalg.norm(q, axis=-1)
    if np.any(norms < 1e-12):
        raise ValueError("quat_wxyz: expected non-zero quaternions, got a zero quaternion")
    xyzw = np.roll(q.reshape(-1, 4), -1, axis=-1)
    return _rotation().from_quat(xyzw).as_matrix().reshape(q.shape[:-1] + (3, 3))


def matrix_to_quaternion(R) -> np.ndarray:
    """(*, 3, 3) rotation matrices -> (*, 4) unit quaternions (w, x, y, z) with w >= 0."""
    R = check_rotation(R, "R")
    xyzw = _rotation().from_matrix(R.reshape(-1, 3, 3)).as_quat(canonical=True)
    return np.roll(xyzw, 1, axis=-1).reshape(R.shape[:-2] + (4,))


def rotation_about(axis: str, angle: float) -> np.ndarray:
    """Rotation (3, 3) by `angle` radians about the coordinate axis 'x', 'y' or 'z'."""
    if axis not in ("x", "y", "z"):
        raise ValueError(f"axis: expected 'x', 'y' or 'z', got {axis!r}")
    return _rotation().from_euler(axis, float(angle)).as_matrix()


def random_rotation(rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    """Uniformly distributed rotations: (3, 3), or (n, 3, 3) when n is given."""
    R = _rotation().random(1 if n is None else n, random_state=rng).as_matrix()
    return R[0] if n is None else R


def rotation_between(a, b) -> np.ndarray:
    """The minimal rotation (3, 3) taking direction a (3,) onto direction b (3,).

    Rotates about a x b by the angle between them; the identity when they coincide. For
    opposite directions any axis perpendicular to a is used (the rotation is then not unique).
    """
    a = as_array(a, "a", (3,))
    b = as_array(b, "b", (3,))
    na, nb = np.linalg.norm(a), np.linalg.norm(b)
    if na < 1e-12 or nb < 1e-12:
        raise ValueError("a, b: expected non-zero directions")
    a, b = a / na, b / nb
    axis = np.cross(a, b)
    s, c = np.linalg.norm(axis), float(np.dot(a, b))
    if s < 1e-15:
        if c > 0:
            return np.eye(3)
        perp = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(perp) < 1e-6:
            perp = np.cross(a, [0.0, 1.0, 0.0])
        return _rotation().from_rotvec(np.pi * perp / np.linalg.norm(perp)).as_matrix()
    # Rodrigues with sin and cos taken directly from the vectors (exact, no arccos round off).
    k = axis / s
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + s * Kx + (1.0 - c) * (Kx @ Kx)
