"""Operational-space control (robosuite's OSC_POSE / OSC_POSITION law), numpy, batched over N arms.

tau = J^T Lambda (kp e - kd v) + bias + N^T M (kp_null (q_posture - q) - kd_null qd), with
Lambda = (J M^-1 J^T)^-1 (robosuite's pseudo-inverse where singular), kd = 2 sqrt(kp) x damping_ratio
(critical damping by default), the dynamically consistent null space N = I - M^-1 J^T Lambda J, and the result clipped to the torque limits.
Gains are robosuite's OSC_POSE defaults: kp 150, damping ratio 1, null-space kp 10 towards the home posture.

One deliberate difference: robosuite decouples position from orientation (one Lambda for each), which its
injected joint armature makes harmless. With armature zero (as on every flexbench backend) the decoupled law
still settles the Panda but leaves the UR5e and the Kinova3 18-62 mm off random 10-30 cm targets after 2 s,
where the full Lambda settles within 0.3 mm (measured on MuJoCo, tests/test_osc.py); `decoupled=True`
restores robosuite's form. The controller is meant to be recomputed every substep (`substep_callback`), from
the backend's J, M and bias only: one batched saddle-point solve into preallocated buffers, no per-arm Python loop.

Bad input never becomes a NaN torque: targets must be finite (one clear error), and an arm whose state is
non-finite gets zero torque and is listed in `invalid` (the scene's `unstable` names it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Literal

import numpy as np

from flexbench.backends.errors import BackendError
from flexbench.backends.robot_view import RobotView
from flexbench.geometry import cross

Mode = Literal["pose", "position"]


@dataclass(frozen=True)
class OSCConfig:
    """Gains: kp in N/m (position) and N m/rad (orientation) per unit of task-space inertia, like robosuite."""

    mode: Mode = "pose"
    kp_position: float = 150.0
    kp_orientation: float = 150.0
    damping_ratio: float = 1.0
    null_kp: float = 10.0
    decoupled: bool = False  # robosuite's separate position / orientation Lambda (see the module docstring)

    def check(self) -> None:
        if self.mode not in ("pose", "position"):
            raise BackendError(f"OSCConfig.mode: expected 'pose' or 'position', got {self.mode!r}")
        for field in ("kp_position", "kp_orientation", "damping_ratio", "null_kp"):
            value = getattr(self, field)
            if not (np.isfinite(value) and value >= 0):
                raise BackendError(f"OSCConfig.{field}: expected a finite number >= 0, got {value}")


def relative_quat(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a * conj(b) for unit quaternions (..., 4) w, x, y, z: the rotation from b to a, in the world frame."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    w1, v1, w2, v2 = a[..., :1], a[..., 1:], b[..., :1], b[..., 1:]
    return np.concatenate([w1 * w2 + (v1 * v2).sum(axis=-1, keepdims=True), w2 * v1 - w1 * v2 - cross(v1, v2)], axis=-1)


def orientation_error(desired: np.ndarray, current: np.ndarray) -> np.ndarray:
    """robosuite's orientation error (..., 3) between unit quaternions (..., 4): half the sum of the rotation
    matrices' column cross products, current x desired, which equals sin(angle) x axis of the rotation from
    current to desired, i.e. 2 w v of desired * conj(current) (sign-free in the quaternions)."""
    r = relative_quat(desired, current)
    return 2.0 * r[..., :1] * r[..., 1:]


def rotation_angle(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Angle (rad, ...) of the rotation between unit quaternions (..., 4) w, x, y, z; exact near zero."""
    r = relative_quat(q1, q2)
    return 2.0 * np.arctan2(np.linalg.norm(r[..., 1:], axis=-1), np.abs(r[..., 0]))


# Eigenvalues below this fraction of a matrix's largest are dropped by the pseudo-inverse (numpy's pinv default).
PINV_RCOND = 1e-15


def _pinv(a: np.ndarray) -> np.ndarray:
    """Pseudo-inverses of a stack of symmetric positive semi-definite matrices (one batched eigh)."""
    w, v = np.linalg.eigh(a)
    keep = w > PINV_RCOND * w[..., -1:]
    inv_w = np.divide(1.0, w, out=np.zeros_like(w), where=keep)
    return (v * inv_w[..., None, :]) @ np.swapaxes(v, -1, -2)


def _task_inverse(a: np.ndarray) -> np.ndarray:
    """The task-space inertia Lambda = a^-1 of the stack a = J M^-1 J^T. Where a is invertible this equals
    robosuite's pseudo-inverse (its cut-off, 1e-15 of the largest eigenvalue, only drops exact singularities) at a
    tenth of the cost (LU instead of eigh); a stack with an exactly singular matrix takes the pseudo-inverse."""
    try:
        return np.linalg.inv(a)
    except np.linalg.LinAlgError:
        return _pinv(a)


def _inverse_task_force(M: np.ndarray, J: np.ndarray, wrench: np.ndarray, posture_torque: np.ndarray,
                        decoupled: bool) -> np.ndarray:
    """Lambda (w - J M^-1 p) (N, task) through mj = M^-1 J^T and Lambda = (J mj)^-1 formed explicitly; with
    `decoupled`, robosuite's separate position / orientation Lambda for the wrench."""
    mj = np.linalg.solve(M, np.swapaxes(J, 1, 2))
    through_task = np.einsum("nji,nj->ni", mj, posture_torque)
    lam = _task_inverse(J @ mj)
    if not decoupled:
        return np.einsum("nij,nj->ni", lam, wrench - through_task)
    blocks = [np.einsum("nij,nj->ni", _task_inverse(J[:, rows] @ mj[:, :, rows]), wrench[:, rows])
              for rows in (slice(0, 3), slice(3, 6))]
    return np.concatenate(blocks, axis=1) - np.einsum("nij,nj->ni", lam, through_task)


def conjugate_product_matrices(a: np.ndarray) -> np.ndarray:
    """Matrices L (..., 4, 4) with L @ b = a * conj(b) for quaternions (..., 4) w, x, y, z: `relative_quat` as one
    matrix product per substep when a (a target) is fixed."""
    w, x, y, z = np.moveaxis(np.asarray(a, dtype=np.float64), -1, 0)
    rows = [[w, x, y, z], [x, -w, z, -y], [y, -z, -w, x], [z, y, -x, -w]]
    return np.stack([np.stack(row, axis=-1) for row in rows], axis=-2)


class OSC:
    """One operational-space controller for the N arms of a RobotView.

    The default (coupled) law comes from one batched linear solve per substep: with the saddle-point matrix
    K = [[M, J^T], [J, 0]], K [y; z] = [p; w] gives z = -Lambda (w - J M^-1 p) for the posture torque p and the
    task wrench w, so tau = J^T Lambda (w - J M^-1 p) + p + bias = p - J^T z + bias: Lambda, M^-1 and the null-space
    projector are never formed. An exactly singular J (K singular) and robosuite's decoupled form go through
    M^-1 J^T and Lambda explicitly (robosuite's pseudo-inverse)."""

    def __init__(self, view: RobotView, config: OSCConfig | None = None) -> None:
        self.config = config or OSCConfig()
        self.config.check()
        self.view = view
        n, dof = view.num_arms, view.description.dof
        c = self.config
        task = 6 if c.mode == "pose" else 3
        self.posture = np.tile(np.asarray(view.description.home, dtype=np.float64), (n, 1))
        self.target_position = view.ee_poses()[:, :3].copy()
        self.target_quat = view.ee_poses()[:, 3:].copy()
        self.invalid = np.zeros(n, dtype=bool)
        # Preallocated per-substep buffers: the saddle-point system and its right-hand side [p; w] side by side
        # in one buffer (one sum tests both for finiteness), and the pieces.
        self._system = np.zeros((n, dof + task, dof + task + 1))
        self._kkt, self._rhs = self._system[..., :-1], self._system[..., -1:]
        self._kkt_blocks = (self._kkt[:, :dof, :dof], self._kkt[:, dof:, :dof], self._kkt[:, :dof, dof:])
        self._posture_torque, self._wrench = self._rhs[:, :dof], self._rhs[:, dof:, 0]
        self._posture_error, self._damping = np.zeros((n, dof, 1)), np.zeros((n, dof))
        self._posture_error_rows = self._posture_error[..., 0]
        self._error, self._velocity_term = np.zeros((n, task)), np.zeros((n, task))
        self._relative = np.zeros((n, 4, 1))
        self._relative_w, self._relative_v = self._relative[:, :1, 0], self._relative[:, 1:, 0]
        self._tau = np.zeros((n, dof))
        self._task_torque = np.zeros((n, dof, 1))
        self._kkt_fallback = np.eye(dof + task)  # the system given to arms whose reads are not finite
        # orientation gains doubled: the error buffer holds w v of the relative quaternion, half robosuite's error
        kp = [c.kp_position] * 3 + [2.0 * c.kp_orientation] * 3
        kd = [2.0 * np.sqrt(c.kp_position)] * 3 + [2.0 * np.sqrt(c.kp_orientation)] * 3
        self._kp, self._kd = np.array(kp[:task]), np.array(kd[:task]) * c.damping_ratio
        self._null_kd = 2.0 * np.sqrt(c.null_kp)
        self._limit = np.asarray(view.description.torque_limits, dtype=np.float64)
        self._floor = -self._limit

    def set_targets(self, position: np.ndarray, quat: np.ndarray | None = None) -> None:
        """End-effector targets: world positions (N, 3) and, in pose mode, orientations (N, 4) w, x, y, z
        (None keeps the current target orientation)."""
        n = self.view.num_arms
        position = np.asarray(position, dtype=np.float64)
        if position.shape != (n, 3) or not np.isfinite(position).all():
            raise BackendError(f"OSC target positions must be {n} x 3 finite numbers, got shape {position.shape}")
        if quat is not None:
            quat = np.asarray(quat, dtype=np.float64)
            norm = np.linalg.norm(quat, axis=-1) if quat.shape == (n, 4) else np.zeros(0)
            if quat.shape != (n, 4) or not (np.isfinite(norm).all() and (norm > 1e-9).all()):
                raise BackendError(f"OSC target quaternions must be {n} x 4 finite non-zero (w, x, y, z), "
                                   f"got {quat.shape}")
            self.target_quat = quat / np.linalg.norm(quat, axis=-1, keepdims=True)
        self.target_position = position.copy()

    @property
    def target_quat(self) -> np.ndarray:
        """Target orientations (N, 4) w, x, y, z (set through `set_targets`; assigning also works)."""
        return self._target_quat

    @target_quat.setter
    def target_quat(self, quat: np.ndarray) -> None:
        self._target_quat = np.asarray(quat, dtype=np.float64)
        self._target_rotation = conjugate_product_matrices(self._target_quat)  # L with L @ q = target * conj(q)

    def torques(self) -> np.ndarray:
        """Joint torques (N, dof) for the view's current reads (a view into a buffer, clipped to the limits)."""
        v, c = self.view, self.config
        ee, twist, J, M, bias = v.ee_poses(), v.ee_twists(), v.jacobians(), v.mass_matrices(), v.bias_forces()
        task = self._wrench.shape[1]
        J = J[:, :task]
        # p = M (kp_null (q_posture - q) - kd_null qd) into the right-hand side
        posture_error = self._posture_error_rows
        np.subtract(self.posture, v.arm_positions(), out=posture_error)
        posture_error *= c.null_kp
        np.multiply(v.arm_velocities(), self._null_kd, out=self._damping)
        posture_error -= self._damping
        np.matmul(M, self._posture_error, out=self._posture_torque)
        # w = kp e - kd v: position error, then (pose mode) w v of target * conj(current), gains doubled
        np.subtract(self.target_position, ee[:, :3], out=self._error[:, :3])
        if task == 6:
            np.matmul(self._target_rotation, ee[:, 3:, None], out=self._relative)
            np.multiply(self._relative_v, self._relative_w, out=self._error[:, 3:])
        np.multiply(self._error, self._kp, out=self._wrench)
        np.multiply(twist[:, :task], self._kd, out=self._velocity_term)
        self._wrench -= self._velocity_term
        mass_block, task_block, task_transpose = self._kkt_blocks
        np.copyto(mass_block, M)
        np.copyto(task_block, J)
        np.copyto(task_transpose, J.transpose(0, 2, 1))
        # Every read that enters tau is in K, [p; w] or bias (NaN or inf there makes a sum non-finite): one test
        # for the batch, then one per arm only when it fails; invalid arms solve an identity system, get zero torque.
        all_finite = math.isfinite(self._system.sum() + bias.sum())
        if all_finite:
            self.invalid[:] = False
        else:
            self.invalid = ~np.isfinite(self._kkt.sum((1, 2)) + self._rhs.sum((1, 2)) + bias.sum(1))
            self._kkt[self.invalid] = self._kkt_fallback
            self._rhs[self.invalid] = 0.0
        explicit = (mass_block, task_block, self._wrench, self._posture_torque[..., 0])  # sanitised reads
        if c.decoupled and task == 6:
            z = -_inverse_task_force(*explicit, decoupled=True)[..., None]
        else:
            try:
                z = np.linalg.solve(self._kkt, self._rhs)[:, -task:]
            except np.linalg.LinAlgError:  # an exactly singular Jacobian: robosuite's pseudo-inverse
                z = -_inverse_task_force(*explicit, decoupled=False)[..., None]
        np.matmul(task_transpose, z, out=self._task_torque)  # tau = p - J^T z + bias
        tau = self._tau
        np.subtract(self._posture_torque[..., 0], self._task_torque[..., 0], out=tau)
        tau += bias
        if not all_finite:
            tau[self.invalid] = 0.0
        np.minimum(tau, self._limit, out=tau)
        np.maximum(tau, self._floor, out=tau)
        return tau

    def substep_callback(self) -> Callable[[int], None]:
        """`on_substep` for a step: recompute and hold the torques before every substep."""
        view = self.view

        def on_substep(_k: int) -> None:
            view.set_arm_torques(self.torques())

        return on_substep
