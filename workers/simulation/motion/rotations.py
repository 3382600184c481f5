"""Unit quaternions (w, x, y, z) in rows, for the tracking task's per-step arithmetic."""

from __future__ import annotations

import numpy as np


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


def heading(q: np.ndarray) -> float:
    """The yaw (about +z) of the body's forward axis +x."""
    w, x, y, z = q
    return float(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))
