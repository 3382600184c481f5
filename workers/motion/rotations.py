"""Unit quaternions (w, x, y, z), vectorized over leading axes."""

from __future__ import annotations

import numpy as np


def mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def conj(q: np.ndarray) -> np.ndarray:
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def angle(q: np.ndarray) -> np.ndarray:
    """The rotation angle in [0, pi] of each quaternion."""
    return 2.0 * np.arctan2(np.linalg.norm(q[..., 1:], axis=-1), np.abs(q[..., 0]))


def angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The angle in [0, pi] of the rotation from each of a to each of b (rows of unit quaternions)."""
    return 2.0 * np.arccos(np.minimum(np.abs(np.einsum("ij,ij->i", a, b)), 1.0))


def rotvec(q: np.ndarray) -> np.ndarray:
    """Axis times angle, the angle in [0, pi] (the quaternion taken with w >= 0)."""
    q = np.where(q[..., :1] < 0, -q, q)
    sin_half = np.linalg.norm(q[..., 1:], axis=-1, keepdims=True)
    theta = 2.0 * np.arctan2(sin_half, q[..., :1])
    scale = np.divide(theta, sin_half, out=np.full_like(theta, 2.0), where=sin_half > 1e-12)
    return q[..., 1:] * scale


def slerp(a: np.ndarray, b: np.ndarray, t: float) -> np.ndarray:
    """Along the shorter arc from a (t = 0) to b (t = 1)."""
    dot = np.sum(a * b, axis=-1, keepdims=True)
    b = np.where(dot < 0, -b, b)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin = np.sin(theta)
    near = sin < 1e-9  # nearly equal: linear interpolation is exact to rounding
    wa = np.where(near, 1.0 - t, np.sin((1.0 - t) * theta) / np.where(near, 1.0, sin))
    wb = np.where(near, t, np.sin(t * theta) / np.where(near, 1.0, sin))
    out = wa * a + wb * b
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """v rotated by q."""
    qv = np.concatenate([np.zeros((*v.shape[:-1], 1)), v], axis=-1)
    return mul(mul(q, qv), conj(q))[..., 1:]


def heading(q: np.ndarray) -> float:
    """The yaw (about +z) of the body's forward axis +x."""
    w, x, y, z = q
    return float(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))
