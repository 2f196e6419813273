"""Speculative joint limits on top of PyBullet's own.

PyBullet's multibody joint limit only creates its constraint row once the joint is already past the limit and
then pushes it back with Baumgarte correction (ERP 0.2 a substep), so a joint reaching the limit at speed v
overshoots by up to v * dt (measured under 20 N: 0.0104 rad for a generated dishwasher door at a control-step
read, 5.1 mm for a drawer read every substep). Here, for the few instances that could reach a limit during a
control step, each substep predicts the free semi-implicit Euler step (the held generalized force and the
viscous damping) and, if it would cross a limit, adds the joint torque that makes it land on the limit
(LANDING_DEPTH past it): an inelastic stop, after which PyBullet's own limit row, active from there on, holds
the joint. Gravity and Coulomb friction are left out of the prediction (they change the landing point by
dt^2 * torque / inertia, about 1e-4 m or rad). The numbers are plain Python floats: the backend checks them in
the per-body loop that drives PyBullet's per-body API, where numpy's per-call overhead would cost more than
the arithmetic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flexbench.objects.model import SimModel

# How far past a limit a braked joint aims to land (m or rad): enough that, with the prediction's rounding
# (measured up to 2e-9), PyBullet's own limit row, which exists only at or past the limit, takes over.
LANDING_DEPTH = 1e-7


@dataclass(frozen=True, slots=True)
class JointLimit:
    """One limited target joint: its limits, effective inertia about/along the joint (kg or kg m^2), viscous
    damping, and the terms of the reach bound over one control step of `duration` s."""

    lower: float
    upper: float
    inertia: float
    damping: float
    duration: float
    reach_per_torque: float  # duration^2 (1 + 1 / substeps) / (2 M)
    gravity_reach: float  # the same for the largest gravity torque (0 with gravity off)

    @classmethod
    def from_model(cls, m: SimModel, gravity: float, duration: float, substeps: int) -> JointLimit | None:
        """The limit of `m`'s target joint; None unless both limits are finite (PyBullet then has no limit row)."""
        if not (math.isfinite(m.lower) and math.isfinite(m.upper)):
            return None
        a, com, mass = m.axis, m.moving_inertial.com, m.moving_inertial.mass
        radial = float(np.linalg.norm(com - (com @ a) * a))  # the joint axis passes through the link origin
        inertia, lever = m.effective_inertia, (1.0 if m.joint_type == "prismatic" else radial)
        # Semi-implicit Euler over K substeps moves a * T^2 (K + 1) / (2 K) under constant acceleration a.
        reach_per_torque = duration**2 * (1.0 + 1.0 / substeps) / (2.0 * inertia)
        return cls(
            lower=float(m.lower),
            upper=float(m.upper),
            inertia=inertia,
            damping=float(m.damping),
            duration=duration,
            reach_per_torque=reach_per_torque,
            gravity_reach=gravity * float(mass) * lever * reach_per_torque,
        )

    def arriving(self, q: float, qd: float, tau: float) -> bool:
        """Whether the joint could arrive at a limit within one control step under generalized force `tau`:
        |dq| <= |qd| T + (|tau| + gravity) T^2 (1 + 1/K) / (2 M), since damping and friction only slow it. A joint
        at or past a limit is left out: PyBullet's own limit row is active there and lets it go no further."""
        reach = abs(qd) * self.duration + abs(tau) * self.reach_per_torque + self.gravity_reach
        return (q < self.upper and q + reach >= self.upper) or (q > self.lower and q - reach <= self.lower)

    def braking_torque(self, q: float, v: float, tau: float, dt: float) -> float:
        """Extra joint torque for the next substep of `dt` s that stops the joint on the limit its free step would
        cross, LANDING_DEPTH past it (0.0 when it would not cross one). A joint already further past is only stopped."""
        v_free = v + dt * (tau - self.damping * v) / self.inertia
        q_free = q + dt * v_free
        if q_free > self.upper:
            target = max(self.upper + LANDING_DEPTH - q, 0.0) / dt
        elif q_free < self.lower:
            target = min(self.lower - LANDING_DEPTH - q, 0.0) / dt
        else:
            return 0.0
        return self.inertia * (target - v_free) / dt
