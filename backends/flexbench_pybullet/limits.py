"""Speculative joint limits on top of PyBullet's own.

PyBullet's multibody joint limit only creates its constraint row once the joint is already past the limit and
then pushes it back with Baumgarte correction (ERP 0.2 a substep), so a joint reaching the limit at speed v
overshoots by up to v * dt (measured: 0.0104 rad for a dishwasher door under 20 N, 8 mm for a drawer at
4 m/s). Here, for the few instances that could reach a limit during a control step, each substep predicts the
free semi-implicit Euler step (the held generalized force and the viscous damping) and, if it would cross a
limit, adds the joint torque that makes it land exactly on the limit: an inelastic stop, after which PyBullet's
own limit row holds the joint there. Gravity and Coulomb friction are left out of the prediction (they change
the landing point by dt^2 * torque / inertia, about 1e-4 m or rad).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexbench.objects.model import SimModel


@dataclass(frozen=True)
class JointLimits:
    """Per-instance numbers of the target joints, (N,) each: limits, effective inertia about/along the joint
    (kg or kg m^2), viscous damping, and a bound on the gravity torque (0 with gravity off)."""

    lower: np.ndarray
    upper: np.ndarray
    inertia: np.ndarray
    damping: np.ndarray
    gravity_bound: np.ndarray

    @classmethod
    def from_models(cls, models: list[SimModel], gravity: float) -> JointLimits:
        inertia, lever = [], []
        for m in models:
            a, com, mass = m.axis, m.moving_inertial.com, m.moving_inertial.mass
            radial = np.linalg.norm(com - (com @ a) * a)  # the joint axis passes through the link origin
            if m.joint_type == "prismatic":
                inertia.append(mass)
                lever.append(1.0)
            else:
                inertia.append(a @ (m.moving_inertial.inertia * a) + mass * radial**2)
                lever.append(radial)
        masses = np.array([m.moving_inertial.mass for m in models])
        return cls(
            lower=np.array([m.lower for m in models], dtype=np.float64),
            upper=np.array([m.upper for m in models], dtype=np.float64),
            inertia=np.array(inertia),
            damping=np.array([m.damping for m in models]),
            gravity_bound=gravity * masses * np.array(lever),
        )

    def at_risk(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, duration: float) -> np.ndarray:
        """Indices of the instances whose joint could reach a limit within `duration` s under generalized
        force `tau`: |dq| <= |qd| t + (|tau| + gravity) t^2 / (2 M), since damping and friction only slow it."""
        reach = np.abs(qd) * duration + (np.abs(tau) + self.gravity_bound) * duration**2 / (2.0 * self.inertia)
        return np.flatnonzero((q + reach >= self.upper) | (q - reach <= self.lower))


def braking_torque(q: float, v: float, tau: float, inertia: float, damping: float, lower: float, upper: float, dt: float) -> float:
    """Extra joint torque for the next substep that stops the joint exactly on the limit its free step would
    cross (0.0 when it would not cross one). A joint already past a limit is only stopped."""
    v_free = v + dt * (tau - damping * v) / inertia
    q_free = q + dt * v_free
    if q_free > upper:
        target = max(upper - q, 0.0) / dt
    elif q_free < lower:
        target = min(lower - q, 0.0) / dt
    else:
        return 0.0
    return inertia * (target - v_free) / dt
