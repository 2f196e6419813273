"""Batched pose helpers shared by the core: quaternions are (w, x, y, z), poses are (x, y, z, qw, qx, qy, qz).

Every function takes arrays with any leading batch shape and never imports a simulator.
"""

from __future__ import annotations

import numpy as np


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4) in w, x, y, z order (normalised here)."""
    q = np.asarray(q, dtype=np.float64)
    w, x, y, z = np.moveaxis(q / np.linalg.norm(q, axis=-1, keepdims=True), -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=-1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1),
        ],
        axis=-2,
    )


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b over the last axis (..., 3), broadcasting; about 3x faster than np.cross on small batches."""
    a, b = np.broadcast_arrays(np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64))
    c = np.empty(a.shape)
    c[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    c[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    c[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return c


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors v (..., 3) by unit quaternions q (..., 4), w, x, y, z order (no matrices built)."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, u = q[..., :1], q[..., 1:]
    t = 2.0 * cross(u, v)
    return v + w * t + cross(u, t)


def rotation_vector_quat(rv: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4), w, x, y, z, of rotation vectors rv (..., 3) (axis x angle, rad)."""
    angle = np.linalg.norm(rv, axis=-1, keepdims=True)
    scale = np.divide(np.sin(angle / 2), angle, out=np.full_like(angle, 0.5), where=angle > 1e-12)
    return np.concatenate([np.cos(angle / 2), scale * rv], axis=-1)


def transform_points(poses: np.ndarray, points: np.ndarray) -> np.ndarray:
    """World positions (..., 3) of frame-local points (..., 3) under poses (..., 7) = x, y, z, qw, qx, qy, qz."""
    poses = np.asarray(poses, dtype=np.float64)
    return poses[..., :3] + quat_rotate(poses[..., 3:7], points)


def skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrices (..., 3, 3) of vectors v (..., 3): skew(v) @ p == cross(v, p)."""
    v = np.asarray(v, dtype=np.float64)
    s = np.zeros(v.shape + (3,))
    s[..., 0, 1], s[..., 0, 2], s[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    s[..., 1, 0], s[..., 2, 0], s[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return s


def yaw_quat(yaw: np.ndarray | float) -> np.ndarray:
    """Quaternions (..., 4) in w, x, y, z order of rotations by `yaw` rad about the world z axis."""
    yaw = np.asarray(yaw, dtype=np.float64)
    zero = np.zeros_like(yaw)
    return np.stack([np.cos(yaw / 2.0), zero, zero, np.sin(yaw / 2.0)], axis=-1)


def rotate_yaw(yaw: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Vectors v (N, 3) rotated by `yaw` (N,) about world z (the base-pose convention of flexbench scenes)."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1], v[:, 2]], axis=1)


def yaw_matrix(yaw: float) -> np.ndarray:
    """Rotation (3, 3) by `yaw` rad about the world z axis (the base-pose convention of flexbench scenes)."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4), w, x, y, z order with w >= 0, of rotation matrices (..., 3, 3) (Shepperd's
    method: the largest of the four candidate denominators, stable for every rotation)."""
    R = np.asarray(R, dtype=np.float64)
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    candidates = np.stack([
        np.stack([1 + m00 + m11 + m22, R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1),
        np.stack([R[..., 2, 1] - R[..., 1, 2], 1 + m00 - m11 - m22, R[..., 0, 1] + R[..., 1, 0], R[..., 0, 2] + R[..., 2, 0]], -1),
        np.stack([R[..., 0, 2] - R[..., 2, 0], R[..., 0, 1] + R[..., 1, 0], 1 - m00 + m11 - m22, R[..., 1, 2] + R[..., 2, 1]], -1),
        np.stack([R[..., 1, 0] - R[..., 0, 1], R[..., 0, 2] + R[..., 2, 0], R[..., 1, 2] + R[..., 2, 1], 1 - m00 - m11 + m22], -1),
    ], -2)
    best = np.argmax(np.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1), -1)
    q = np.take_along_axis(candidates, best[..., None, None], axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)


def pose_in_frame(frames: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Poses (..., 7) expressed in the frames (..., 7) (both world poses): inverse(frame) * pose."""
    frames, poses = np.asarray(frames, dtype=np.float64), np.asarray(poses, dtype=np.float64)
    conj = frames[..., 3:7] * np.array([1.0, -1.0, -1.0, -1.0])
    w1, v1, w2, v2 = conj[..., :1], conj[..., 1:], poses[..., 3:4], poses[..., 4:7]
    quat = np.concatenate([w1 * w2 - (v1 * v2).sum(axis=-1, keepdims=True), w1 * v2 + w2 * v1 + cross(v1, v2)], axis=-1)
    return np.concatenate([quat_rotate(conj, poses[..., :3] - frames[..., :3]), quat], axis=-1)
