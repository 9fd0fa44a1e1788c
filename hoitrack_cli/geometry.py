"""Rotations and rigid transforms, batched over leading dimensions.

Conventions
-----------
- Rotation matrices act on column vectors: ``x' = R @ x``; right-handed frames.
- Euler angles are *intrinsic* and composed left to right in the order named: for order ``"zyx"``
  and angles ``(a, b, c)``, ``R = Rz(a) @ Ry(b) @ Rx(c)``. An order is 1 to 3 axis letters from
  ``xyz``; converting a matrix back to angles needs three distinct axes (Tait-Bryan orders).
- Axis-angle vectors (Rodrigues vectors, as in ``cv2.Rodrigues``) are ``theta * unit_axis``.
- Rigid transforms are ``(..., 4, 4)`` homogeneous matrices ``[[R, t], [0, 1]]``.

All functions are pure numpy, float64 by default, and accept any leading batch shape ``...``.
"""

from __future__ import annotations

import numpy as np

_AXIS_INDEX = {"x": 0, "y": 1, "z": 2}

# Below this angle the Taylor series of sin(t)/t and (1 - cos t)/t^2 are used (round-off).
_SMALL_ANGLE = 1e-6


def _check_order(order: str, *, distinct: bool = False) -> list[int]:
    if not isinstance(order, str) or not 1 <= len(order) <= 3 or any(c not in _AXIS_INDEX for c in order):
        raise ValueError(f"Invalid Euler order {order!r}: expected 1 to 3 letters from 'xyz'.")
    if distinct and (len(order) != 3 or len(set(order)) != 3):
        raise ValueError(f"Euler order {order!r} must name three distinct axes to be inverted.")
    return [_AXIS_INDEX[c] for c in order]


def axis_rotation_matrix(axis: str, angle: np.ndarray) -> np.ndarray:
    """Rotation about one coordinate axis.

    Parameters
    ----------
    axis : {'x', 'y', 'z'}
    angle : ndarray of shape (...)
        Radians, counter-clockwise looking down the axis towards the origin.

    Returns
    -------
    ndarray of shape (..., 3, 3)
    """
    if axis not in _AXIS_INDEX:
        raise ValueError(f"Invalid axis {axis!r}: expected 'x', 'y' or 'z'.")
    i = _AXIS_INDEX[axis]
    angle = np.asarray(angle, dtype=np.float64)
    c, s = np.cos(angle), np.sin(angle)
    j, k = (i + 1) % 3, (i + 2) % 3
    out = np.zeros(angle.shape + (3, 3))
    out[..., i, i] = 1.0
    out[..., j, j] = c
    out[..., k, k] = c
    out[..., j, k] = -s
    out[..., k, j] = s
    return out


def euler_to_matrix(angles: np.ndarray, order: str) -> np.ndarray:
    """Compose intrinsic Euler angles into a rotation matrix.

    Parameters
    ----------
    angles : ndarray of shape (..., len(order))
    order : str
        Axis letters, e.g. ``"zyx"``: ``R = Rz(angles[..., 0]) @ Ry(angles[..., 1]) @ Rx(angles[..., 2])``.

    Returns
    -------
    ndarray of shape (..., 3, 3)
    """
    _check_order(order)
    angles = np.asarray(angles, dtype=np.float64)
    if angles.shape[-1:] != (len(order),):
        raise ValueError(f"Invalid angles shape {angles.shape} for Euler order {order!r}.")
    out = axis_rotation_matrix(order[0], angles[..., 0])
    for n, axis in enumerate(order[1:], start=1):
        out = out @ axis_rotation_matrix(axis, angles[..., n])
    return out


def matrix_to_euler(matrix: np.ndarray, order: str) -> np.ndarray:
    """Intrinsic Tait-Bryan angles of a rotation matrix (inverse of :func:`euler_to_matrix`).

    The middle angle is in ``[-pi/2, pi/2]``, the others in ``(-pi, pi]``. At gimbal lock (middle
    angle at +-pi/2) the last angle is set to zero and the first absorbs the remaining rotation.

    Parameters
    ----------
    matrix : ndarray of shape (..., 3, 3)
    order : str
        Three distinct axis letters.

    Returns
    -------
    ndarray of shape (..., 3)
    """
    i, j, k = _check_order(order, distinct=True)
    matrix = _check_matrix(matrix)
    # Parity: +1 when (i, j, k) is a cyclic permutation of (0, 1, 2).
    s = 1.0 if (j - i) % 3 == 1 else -1.0
    sin_b = np.clip(s * matrix[..., i, k], -1.0, 1.0)
    b = np.arcsin(sin_b)
    a = np.arctan2(-s * matrix[..., j, k], matrix[..., k, k])
    c = np.arctan2(-s * matrix[..., i, j], matrix[..., i, i])
    # Gimbal lock: cos(b) ~ 0 makes a and c ill-defined separately; set c = 0 and recover a
    # from M = R @ Rb(-b) = Ra(a), whose (k, j) entry is s * sin(a) and (j, j) entry cos(a).
    locked = np.abs(sin_b) > 1.0 - 1e-12
    if np.any(locked):
        m = matrix[locked] @ axis_rotation_matrix(order[1], -b[locked])
        a[locked] = np.arctan2(s * m[..., k, j], m[..., j, j])
        c[locked] = 0.0
    return np.stack([a, b, c], axis=-1)


def axis_angle_to_matrix(axis_angle: np.ndarray) -> np.ndarray:
    """Rodrigues' formula, the convention of ``cv2.Rodrigues``.

    Parameters
    ----------
    axis_angle : ndarray of shape (..., 3)
        Rotation axis times angle in radians.

    Returns
    -------
    ndarray of shape (..., 3, 3)
    """
    v = np.asarray(axis_angle, dtype=np.float64)
    if v.shape[-1:] != (3,):
        raise ValueError(f"Invalid axis-angle shape {v.shape}: expected (..., 3).")
    theta2 = np.sum(v * v, axis=-1)
    theta = np.sqrt(theta2)
    small = theta < _SMALL_ANGLE
    safe = np.where(small, 1.0, theta)
    # sin(t)/t and (1 - cos t)/t^2, with their Taylor series near zero.
    a = np.where(small, 1.0 - theta2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta2 / 24.0, (1.0 - np.cos(safe)) / (safe * safe))
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    zero = np.zeros_like(x)
    skew = np.stack([zero, -z, y, z, zero, -x, -y, x, zero], axis=-1).reshape(v.shape[:-1] + (3, 3))
    eye = np.broadcast_to(np.eye(3), skew.shape)
    return eye + a[..., None, None] * skew + b[..., None, None] * (skew @ skew)


def matrix_to_axis_angle(matrix: np.ndarray) -> np.ndarray:
    """Inverse of :func:`axis_angle_to_matrix`; the angle is in ``[0, pi]``.

    Near zero the axis comes from the antisymmetric part; near pi (where the antisymmetric part
    vanishes) it comes from the symmetric part ``(R + R^T) / 2 - cos(theta) I = (1 - cos theta) u u^T``,
    whose largest column is
    used, with its sign fixed by the antisymmetric part where that is still informative.

    Parameters
    ----------
    matrix : ndarray of shape (..., 3, 3)

    Returns
    -------
    ndarray of shape (..., 3)
    """
    matrix = _check_matrix(matrix)
    trace = matrix[..., 0, 0] + matrix[..., 1, 1] + matrix[..., 2, 2]
    cos_t = np.clip((trace - 1.0) / 2.0, -1.0, 1.0)
    anti = np.stack(
        [
            matrix[..., 2, 1] - matrix[..., 1, 2],
            matrix[..., 0, 2] - matrix[..., 2, 0],
            matrix[..., 1, 0] - matrix[..., 0, 1],
        ],
        axis=-1,
    )  # = 2 sin(theta) u
    sin_t = np.linalg.norm(anti, axis=-1) / 2.0
    # atan2 keeps full precision near 0 and pi, where arccos of the trace would lose half the digits.
    theta = np.arctan2(sin_t, cos_t)
    small = theta < _SMALL_ANGLE
    # theta / (2 sin theta), Taylor near zero.
    scale = np.where(small, 0.5 + theta**2 / 12.0, theta / (2.0 * np.where(small, 1.0, sin_t)))
    out = scale[..., None] * anti
    near_pi = cos_t < -1.0 + 1e-6
    if np.any(near_pi):
        m = matrix[near_pi]
        # The symmetric part minus cos(theta) I is exactly (1 - cos theta) u u^T.
        sym = (m + np.swapaxes(m, -1, -2)) / 2.0 - cos_t[near_pi][:, None, None] * np.eye(3)
        col = np.argmax(np.diagonal(sym, axis1=-2, axis2=-1), axis=-1)
        u = np.take_along_axis(sym, col[:, None, None], axis=-1)[..., 0]
        u /= np.linalg.norm(u, axis=-1, keepdims=True)
        # Sign from the small antisymmetric part that remains just below pi.
        flip = np.sum(u * anti[near_pi], axis=-1) < 0
        u[flip] *= -1.0
        out[near_pi] = u * theta[near_pi][..., None]
    return out


def make_transform(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """Homogeneous rigid transform from a rotation and a translation.

    Parameters
    ----------
    rotation : ndarray of shape (..., 3, 3)
    translation : ndarray of shape (..., 3)

    Returns
    -------
    ndarray of shape (..., 4, 4)
    """
    rotation = np.asarray(rotation, dtype=np.float64)
    translation = np.asarray(translation, dtype=np.float64)
    batch = np.broadcast_shapes(rotation.shape[:-2], translation.shape[:-1])
    out = np.zeros(batch + (4, 4))
    out[..., :3, :3] = rotation
    out[..., :3, 3] = translation
    out[..., 3, 3] = 1.0
    return out


def invert_transform(transform: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform, ``[[R^T, -R^T t], [0, 1]]``.

    Parameters
    ----------
    transform : ndarray of shape (..., 4, 4)

    Returns
    -------
    ndarray of shape (..., 4, 4)
    """
    transform = np.asarray(transform, dtype=np.float64)
    rot_t = np.swapaxes(transform[..., :3, :3], -1, -2)
    return make_transform(rot_t, -np.einsum("...ij,...j->...i", rot_t, transform[..., :3, 3]))


def transform_points(transform: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply rigid transforms to points; batch dimensions broadcast.

    Parameters
    ----------
    transform : ndarray of shape (..., 4, 4)
    points : ndarray of shape (..., 3)

    Returns
    -------
    ndarray of shape (..., 3)
    """
    transform = np.asarray(transform, dtype=np.float64)
    points = np.asarray(points, dtype=np.float64)
    return np.einsum("...ij,...j->...i", transform[..., :3, :3], points) + transform[..., :3, 3]


def is_rotation_matrix(matrix: np.ndarray, tol: float = 1e-6) -> np.ndarray:
    """Whether each matrix is orthonormal with determinant +1, to ``tol``.

    Parameters
    ----------
    matrix : ndarray of shape (..., 3, 3)

    Returns
    -------
    ndarray of bool, shape (...)
    """
    matrix = np.asarray(matrix, dtype=np.float64)
    gram = np.swapaxes(matrix, -1, -2) @ matrix
    ortho = np.all(np.abs(gram - np.eye(3)) <= tol, axis=(-1, -2))
    return ortho & (np.abs(np.linalg.det(matrix) - 1.0) <= tol)


def _check_matrix(matrix: np.ndarray) -> np.ndarray:
    matrix = np.asarray(matrix, dtype=np.float64)
    if matrix.shape[-2:] != (3, 3):
        raise ValueError(f"Invalid rotation matrix shape {matrix.shape}: expected (..., 3, 3).")
    return matrix
