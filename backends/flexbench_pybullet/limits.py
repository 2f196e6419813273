"""Speculative joint limits on top of PyBullet's own.

PyBullet's multibody joint limit only creates its constraint row once the joint is already past the limit and
then pushes it back with Baumgarte correction (ERP 0.2 a substep), so a joint reaching the limit at speed v
overshoots by up to v * dt (measured under 20 N: 0.0104 rad for a generated dishwasher door at a control-step
read, 5.1 mm for a drawer read every substep). Here, for the few instances that could reach a limit during a control step, each substep predicts the
free semi-implicit Euler step (the held generalized force and the viscous damping) and, if it would cross a
limit, adds the joint torque that makes it land on the limit (LANDING_DEPTH past it): an inelastic stop, after
which PyBullet's own limit row, active from there on, holds the joint. Gravity and Coulomb friction are left
out of the prediction (they change the landing point by dt^2 * torque / inertia, about 1e-4 m or rad).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexbench.objects.model import SimModel

# How far past a limit a braked joint aims to land (m or rad): enough that, with the prediction's rounding
# (measured up to 2e-9), PyBullet's own limit row, which exists only at or past the limit, takes over.
LANDING_DEPTH = 1e-7


@dataclass(frozen=True)
class JointLimits:
    """Per-instance numbers of the target joints, (N,) each: limits, effective inertia about/along the joint
    (kg or kg m^2), viscous damping, and the terms of the reach bound over one control step of `duration` s
    in `substeps` substeps."""

    lower: np.ndarray
    upper: np.ndarray
    inertia: np.ndarray
    damping: np.ndarray
    duration: float
    reach_per_torque: np.ndarray  # duration^2 (1 + 1 / substeps) / (2 M)
    gravity_reach: np.ndarray  # the same for the largest gravity torque (0 with gravity off)
    middle: np.ndarray
    half_range: np.ndarray  # inf for an unlimited joint: never guarded

    @classmethod
    def from_models(cls, models: list[SimModel], gravity: float, duration: float, substeps: int) -> JointLimits:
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
        lower = np.array([m.lower for m in models], dtype=np.float64)
        upper = np.array([m.upper for m in models], dtype=np.float64)
        limited = np.isfinite(lower) & np.isfinite(upper)
        # Semi-implicit Euler over K substeps moves a * T^2 (K + 1) / (2 K) under constant acceleration a.
        reach_per_torque = duration**2 * (1.0 + 1.0 / substeps) / (2.0 * np.array(inertia, dtype=np.float64))
        masses = np.array([m.moving_inertial.mass for m in models], dtype=np.float64)
        return cls(
            lower=lower,
            upper=upper,
            inertia=np.array(inertia, dtype=np.float64),
            damping=np.array([m.damping for m in models], dtype=np.float64),
            duration=duration,
            reach_per_torque=reach_per_torque,
            gravity_reach=gravity * masses * np.array(lever, dtype=np.float64) * reach_per_torque,
            middle=np.where(limited, (lower + upper) / 2.0, 0.0),
            half_range=np.where(limited, (upper - lower) / 2.0, np.inf),
        )

    def arriving(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> list[int]:
        """Instances whose joint could arrive at a limit within one control step under generalized force `tau`:
        |dq| <= |qd| T + (|tau| + gravity) T^2 (1 + 1/K) / (2 M), since damping and friction only slow it. A joint
        at or past a limit is left out: PyBullet's own limit row is active there and lets it go no further."""
        reach = np.abs(qd) * self.duration + np.abs(tau) * self.reach_per_torque + self.gravity_reach
        close = np.abs(q - self.middle) + reach >= self.half_range
        if not close.any():
            return []
        near = np.flatnonzero(close)
        out = []
        rows = zip(near.tolist(), q[near].tolist(), reach[near].tolist(), self.lower[near].tolist(), self.upper[near].tolist())
        for i, qi, ri, lower, upper in rows:
            if (qi < upper and qi + ri >= upper) or (qi > lower and qi - ri <= lower):
                out.append(i)
        return out


def braking_torque(q: float, v: float, tau: float, inertia: float, damping: float, lower: float, upper: float, dt: float) -> float:
    """Extra joint torque for the next substep that stops the joint on the limit its free step would cross,
    LANDING_DEPTH past it (0.0 when it would not cross one). A joint already further past is only stopped."""
    v_free = v + dt * (tau - damping * v) / inertia
    q_free = q + dt * v_free
    if q_free > upper:
        target = max(upper + LANDING_DEPTH - q, 0.0) / dt
    elif q_free < lower:
        target = min(lower - LANDING_DEPTH - q, 0.0) / dt
    else:
        return 0.0
    return inertia * (target - v_free) / dt
