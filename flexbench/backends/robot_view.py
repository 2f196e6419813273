"""The simulator-free robot interface: N arms (one robot model) batched over a leading arm axis.

A backend that builds robots exposes `backend.robots`, a `RobotView`. Conventions, the same on every backend:
- Arm joints are the description's `arm_joints` in that order (mapped by name: simulators reorder them);
  gripper joints are `gripper.joints` in that order.
- The end-effector frame is the `ee_link` (robosuite's `eef` body: the TCP). Poses are x, y, z, qw, qx, qy, qz
  in the world; twists and Jacobian rows are [v; w] of that frame's origin in the world.
- `mass_matrices()` and `bias_forces()` are the arm block (gripper joints held where they are) of the joint-space
  inertia and of the Coriolis + centrifugal + gravity forces, so that M qdd + bias = tau on the arm.
- Reads are views into preallocated buffers refreshed by `sync()`; writes hold until overwritten.
- Passive joint terms (armature, damping, friction) are zero on every backend (robosuite's injected values
  cannot all be expressed in URDF and PyBullet; see the MuJoCo exporter).
- The gripper is driven by one PD law computed here (the same on every backend): each driven joint is pulled to
  open + closure x (closed - open) with the description's kp and kd, its effort clipped to the force limit.
- `attach(arms)` welds each arm's TCP frame to the target link of its instance's object at their current relative
  pose (a backend constraint, stiff to well under 1 mm and 1 deg), `detach(arms)` removes it; only a scene with
  objects (`weldable`) can weld.

Stepping: the backend calls `sync()` before each substep's controller callback (the reads are then current)
and `actuate()` after it, which writes the held arm torques and the gripper drive into the simulator.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import Callable

import numpy as np

from flexbench.backends.base import SimConfig
from flexbench.backends.errors import BackendError
from flexbench.robots import RobotDescription, RobotError, robot

# |joint velocity| (rad/s or m/s) above which an arm counts as unstable: no real arm joint comes near it.
VELOCITY_BOUND = 50.0


def robot_placements(robots: tuple) -> tuple[RobotDescription, np.ndarray, np.ndarray] | None:
    """The robot of a SceneSpec's `robots` (one model per scene), the instances that carry an arm and their
    base poses (N, 4); None when the scene has no robot. Raises BackendError naming the bad entry."""
    placed = [(i, p) for i, p in enumerate(robots) if p is not None]
    if not placed:
        return None
    descriptions = []
    for i, placement in placed:
        try:
            descriptions.append(robot(placement.robot))
        except RobotError as exc:
            raise BackendError(f"SceneSpec.robots[{i}].robot: {exc}") from exc
    names = sorted({d.name for d in descriptions})
    if len(names) > 1:
        raise BackendError(f"SceneSpec.robots: one robot model per scene (batched views), got {', '.join(names)}")
    return (descriptions[0], np.array([i for i, _ in placed], dtype=np.int64),
            np.array([p.pose for _, p in placed], dtype=np.float64).reshape(-1, 4))


class RobotView(ABC):
    """Batched reads and writes of N identical arms; subclasses implement `_sync`, `_actuate`, `_set_state`."""

    def __init__(self, description: RobotDescription, instances: np.ndarray) -> None:
        self.description = description
        self.instances = np.asarray(instances, dtype=np.int64)  # the scene instance each arm belongs to
        n, dof, g = len(self.instances), description.dof, len(description.gripper.joints)
        self._q, self._qd = np.zeros((n, dof)), np.zeros((n, dof))
        self._gq, self._gqd = np.zeros((n, g)), np.zeros((n, g))
        self._ee_pose, self._ee_twist = np.zeros((n, 7)), np.zeros((n, 6))
        self._jac, self._mass, self._bias = np.zeros((n, 6, dof)), np.zeros((n, dof, dof)), np.zeros((n, dof))
        self._tau = np.zeros((n, dof))
        self._torque_limit = description.torque_limits  # built once: the description builds it on every access
        self._torque_floor = -self._torque_limit
        gripper = description.gripper
        self._driven = np.array([gripper.joint_names.index(j) for j in gripper.driven])
        self._open, self._closed = np.array(gripper.open_q), np.array(gripper.closed_q)
        self._closure = np.zeros((n, 1))
        self._gripper_target = np.tile(self._open, (n, 1))  # open + closure x (closed - open), set by set_gripper
        self._gripper_damping = np.zeros((n, len(self._driven)))
        self._force_limit = np.full((n, 1), gripper.force_limit)
        self._force_floor = -self._force_limit
        self._gripper_tau = np.zeros((n, len(self._driven)))
        self._welded = np.zeros(n, dtype=bool)  # arms welded to their object's target link (attach)
        self.weldable = False  # set by a backend whose scene has a target link per arm

    @property
    def num_arms(self) -> int:
        return len(self.instances)

    # ---- reads ------------------------------------------------------------------------------------------------
    def arm_positions(self) -> np.ndarray:
        """Arm joint positions (N, dof), rad."""
        return self._q

    def arm_velocities(self) -> np.ndarray:
        """Arm joint velocities (N, dof), rad/s."""
        return self._qd

    def gripper_positions(self) -> np.ndarray:
        """Gripper joint positions (N, g), m or rad, in `gripper.joints` order."""
        return self._gq

    def gripper_velocities(self) -> np.ndarray:
        return self._gqd

    def ee_poses(self) -> np.ndarray:
        """End-effector (TCP) poses (N, 7): x, y, z, qw, qx, qy, qz, world frame."""
        return self._ee_pose

    def ee_twists(self) -> np.ndarray:
        """End-effector twists (N, 6): linear then angular velocity, world frame."""
        return self._ee_twist

    def jacobians(self) -> np.ndarray:
        """End-effector Jacobians (N, 6, dof) over the arm joints, rows [v; w] in the world frame."""
        return self._jac

    def mass_matrices(self) -> np.ndarray:
        """Arm block of the joint-space inertia matrix (N, dof, dof)."""
        return self._mass

    def bias_forces(self) -> np.ndarray:
        """Arm block of Coriolis + centrifugal + gravity generalized forces (N, dof)."""
        return self._bias

    def arm_torques(self) -> np.ndarray:
        """The arm torques (N, dof) held for the next substeps, after clipping to the torque limits."""
        return self._tau

    @abstractmethod
    def finger_contact_forces(self) -> np.ndarray:
        """Total contact force (N, 3), world frame, that everything outside the robot exerts on each arm's
        gripper links (computed on demand, not on the step path)."""

    @abstractmethod
    def object_penetration(self) -> np.ndarray:
        """Deepest penetration (N, 2, 2) m of each arm into its instance's object at the state last set, by the
        simulator's own collision detection and geometry, leaving the scene's state as it was: [arm, part, body],
        part 0 the arm's links above the gripper, 1 the gripper's; body 0 the target link, 1 the object's other
        links (a grasp's reach check: IK alone lets a forearm pass through a door). Zeros without objects."""

    def unstable(self, bound: float = VELOCITY_BOUND) -> np.ndarray:
        """Scene instance ids whose arm or gripper state is non-finite or moves faster than `bound`."""
        state = np.concatenate([self._q, self._qd, self._gq, self._gqd], axis=1)
        speed = np.concatenate([np.abs(self._qd), np.abs(self._gqd)], axis=1)
        bad = ~np.isfinite(state).all(axis=1) | (np.nan_to_num(speed, nan=np.inf) > bound).any(axis=1)
        return self.instances[bad]

    # ---- writes -----------------------------------------------------------------------------------------------
    def set_arm_torques(self, tau: np.ndarray) -> None:
        """Hold arm joint torques `tau` (N, dof) from the next substep on, clipped to the torque limits."""
        tau = np.asarray(tau, dtype=np.float64)
        if tau.shape != self._tau.shape:
            raise BackendError(f"arm torques must have shape {self._tau.shape}, got {tau.shape}")
        if not math.isfinite(tau.sum()) and not np.isfinite(tau).all():  # one reduction when all is well
            bad = self.instances[~np.isfinite(tau).all(axis=1)]
            raise BackendError(f"non-finite arm torques for instance(s) {bad.tolist()}")
        np.minimum(tau, self._torque_limit, out=self._tau)
        np.maximum(self._tau, self._torque_floor, out=self._tau)

    def set_gripper(self, closure: np.ndarray, force_limit: np.ndarray | float | None = None) -> None:
        """Drive each gripper to `closure` (N,) in [0 open, 1 closed] with effort bounded by `force_limit`
        (N or N m per driven joint; the description's default when None)."""
        closure = np.asarray(closure, dtype=np.float64).reshape(-1)
        if closure.shape != (self.num_arms,) or not np.isfinite(closure).all():
            raise BackendError(f"gripper closure must be {self.num_arms} finite numbers in [0, 1], got {closure}")
        self._closure[:, 0] = np.clip(closure, 0.0, 1.0)
        self._gripper_target[:] = self._open + self._closure * (self._closed - self._open)
        if force_limit is not None:
            limit = np.broadcast_to(np.asarray(force_limit, dtype=np.float64), (self.num_arms,))
            if not (np.isfinite(limit).all() and (limit >= 0).all()):
                raise BackendError(f"gripper force limits must be finite and >= 0, got {limit}")
            self._force_limit[:, 0] = limit
            np.negative(self._force_limit, out=self._force_floor)

    def set_joint_state(self, arms: np.ndarray, q: np.ndarray, qd: np.ndarray | None = None,
                        gripper_q: np.ndarray | None = None) -> None:
        """Reset arms `arms` (indices into the view) to arm joint positions q (len, dof), velocities qd (default
        0) and gripper joint positions (default: unchanged; gripper velocities are zeroed); reads are refreshed."""
        arms = self._arm_indices(arms)
        dof, g = self.description.dof, len(self.description.gripper.joints)
        q = np.asarray(q, dtype=np.float64).reshape(len(arms), dof)
        qd = np.zeros_like(q) if qd is None else np.asarray(qd, dtype=np.float64).reshape(len(arms), dof)
        if gripper_q is None:
            gq = self._gq[arms].copy()
        else:
            gq = np.asarray(gripper_q, dtype=np.float64).reshape(len(arms), g)
        if not (np.isfinite(q).all() and np.isfinite(qd).all() and np.isfinite(gq).all()):
            raise BackendError("robot joint state contains NaN or infinite values")
        self._set_state(arms, q, qd, gq)
        self.sync()

    def attach(self, arms: np.ndarray) -> None:
        """Weld each of arms `arms` (indices into the view) TCP-rigidly to the target link of its instance's object
        at their current relative pose (the executor's `--grasp attach`: control without grasping), until
        `detach`; arms already welded keep their weld. Raises BackendError in a scene without objects."""
        arms = np.unique(self._arm_indices(arms))
        if not self.weldable:
            raise BackendError("attach: this scene has no object link to weld an arm to (arms only)")
        self._attach(arms[~self._welded[arms]])
        self._welded[arms] = True

    def detach(self, arms: np.ndarray) -> None:
        """Release the welds of arms `arms` (indices into the view); an arm without one is left as it is."""
        arms = np.unique(self._arm_indices(arms))
        self._detach(arms[self._welded[arms]])
        self._welded[arms] = False

    def attached(self) -> np.ndarray:
        """Which arms (N,) are welded to their object's target link."""
        return self._welded.copy()

    def _arm_indices(self, arms: np.ndarray) -> np.ndarray:
        """`arms` as int64 indices into the view; BackendError naming them when out of range."""
        arms = np.atleast_1d(np.asarray(arms, dtype=np.int64))
        if arms.size and (arms.min() < 0 or arms.max() >= self.num_arms):
            raise BackendError(f"arm indices {arms.tolist()} out of range for {self.num_arms} arms")
        return arms

    def reset_home(self) -> None:
        """Every arm at rest in the description's home configuration with its gripper open."""
        n, desc = self.num_arms, self.description
        opened = np.tile(desc.gripper.positions(0.0), (n, 1))
        self.set_joint_state(np.arange(n), np.tile(desc.home, (n, 1)), gripper_q=opened)

    # ---- the substep hooks ------------------------------------------------------------------------------------
    def sync(self) -> None:
        """Refresh every read from the simulator's current state."""
        self._sync()

    def actuate(self) -> None:
        """Write the held arm torques and this substep's gripper drive into the simulator."""
        gripper, drive, damping = self.description.gripper, self._gripper_tau, self._gripper_damping
        self._gq.take(self._driven, axis=1, out=drive, mode="clip")  # the driven joints, gathered in place
        np.subtract(self._gripper_target, drive, out=drive)
        drive *= gripper.kp
        self._gqd.take(self._driven, axis=1, out=damping, mode="clip")
        damping *= gripper.kd
        drive -= damping
        np.minimum(drive, self._force_limit, out=drive)
        np.maximum(drive, self._force_floor, out=drive)
        self._actuate(self._tau, self._gripper_tau)

    @abstractmethod
    def _sync(self) -> None: ...

    @abstractmethod
    def _actuate(self, arm_tau: np.ndarray, gripper_tau: np.ndarray) -> None:
        """Apply arm torques (N, dof) and driven-gripper-joint efforts (N, len(gripper.driven))."""

    @abstractmethod
    def _set_state(self, arms: np.ndarray, q: np.ndarray, qd: np.ndarray, gripper_q: np.ndarray) -> None: ...

    @abstractmethod
    def _attach(self, arms: np.ndarray) -> None:
        """Weld arms `arms` (not welded yet) to their instances' target links at the current relative pose."""

    @abstractmethod
    def _detach(self, arms: np.ndarray) -> None:
        """Remove the welds of arms `arms` (all welded)."""


class RobotScene(ABC):
    """A scene of N arms and nothing else (checks, benchmarks): `step` runs the substep hooks around the
    simulator's own substep, as a backend's step does for a scene with objects."""

    robots: RobotView

    def __init__(self, config: SimConfig) -> None:
        self.config = config

    def step(self, on_substep: Callable[[int], None] | None = None) -> None:
        """One control step of `config.substeps` substeps; `on_substep(k)` sees current reads before substep k."""
        for k in range(self.config.substeps):
            self._begin_substep()
            self.robots.sync()
            if on_substep is not None:
                on_substep(k)
            self.robots.actuate()
            self._end_substep()
        self._after_step()
        self.robots.sync()

    def _begin_substep(self) -> None:
        """Bring the simulator's derived quantities (Jacobians, inertia, bias) up to date for the substep."""

    @abstractmethod
    def _end_substep(self) -> None:
        """Advance the simulator by one substep."""

    def _after_step(self) -> None:
        """Make the reads current after the last substep."""

    def close(self) -> None:
        """Release the simulator; the scene is unusable afterwards."""
