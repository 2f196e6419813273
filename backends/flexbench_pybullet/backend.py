"""The PyBullet 3 backend: N instances as N multibodies in one DIRECT-mode client (PyBullet's fastest batched path).

Forces: `applyExternalForce(..., WORLD_FRAME)` is cleared by every `stepSimulation`, so the held world force is
re-applied at the held world point before every substep. Joint limits: PyBullet's own, made speculative
(no overshoot) by flexbench_pybullet.limits. Reads come from `getJointState` / `getLinkState`
(link frame, forward kinematics recomputed) into preallocated arrays after every step and state write;
PyBullet's (x, y, z, w) quaternions are stored as (w, x, y, z). PyBullet's C-level output (its build banner and
mesh warnings) is sent to /dev/null while it is imported, connects and builds.
"""

from __future__ import annotations

import tempfile
import weakref
from importlib.metadata import version
from pathlib import Path
from time import perf_counter
from typing import Sequence

import numpy as np

from flexbench.backends.base import Backend, BackendError, SimConfig
from flexbench.geometry import quat_rotate, transform_points
from flexbench.objects.model import ArticulatedObject, SimModel
from flexbench_pybullet.limits import JointLimits, braking_torque
from flexbench_pybullet.quiet import pybullet, quiet_c_output
from flexbench_pybullet.scene import TARGET_LINK, ShapeCache, create_instance, yaw_quat_xyzw



class PybulletBackend(Backend):
    """Batched articulated-object scenes in PyBullet; see flexbench.backends.base for the contract."""

    name = "pybullet"

    def __init__(self, config: SimConfig | None = None) -> None:
        super().__init__(config)
        with quiet_c_output():
            self._client = pybullet.connect(pybullet.DIRECT)
        if self._client < 0:
            raise BackendError("PyBullet could not start a DIRECT-mode physics client")
        self._disconnect = weakref.finalize(self, pybullet.disconnect, physicsClientId=self._client)
        self._bodies: list[int] = []
        self._allocate([])

    @staticmethod
    def simulator_version() -> str:
        return f"pybullet {version('pybullet')}"

    def _configure(self) -> None:
        pybullet.setPhysicsEngineParameter(
            fixedTimeStep=self.config.timestep, numSubSteps=0, deterministicOverlappingPairs=1,
            physicsClientId=self._client,
        )
        pybullet.setGravity(*self.config.gravity_vector, physicsClientId=self._client)

    def _allocate(self, models: list[SimModel]) -> None:
        """Per-instance constants and the preallocated read/force buffers of a scene of `models`."""
        n = len(models)
        self._axis = np.array([m.axis for m in models]).reshape(n, 3)
        self._revolute = np.array([m.joint_type == "revolute" for m in models], dtype=bool)
        self._limits = JointLimits.from_models(
            models, -self.config.gravity_vector[2], self.config.control_dt, self.config.substeps
        )
        self._dp_dq_linear, self._dp_dq_offset = np.zeros((n, 3, 3)), np.zeros((n, 3))
        self._q = np.zeros(n)
        self._qd = np.zeros(n)
        self._pose = np.zeros((n, 7))
        self._xyzw = np.zeros((n, 4))
        self._force = np.zeros((n, 3))
        self._point = np.zeros((n, 3))

    def _build(self, objects: list[ArticulatedObject], poses: np.ndarray) -> None:
        models = []
        for obj in objects:
            try:
                models.append(obj.sim_model())
            except ValueError as exc:
                raise BackendError(str(exc)) from None
        pybullet.resetSimulation(physicsClientId=self._client)
        self._configure()
        with quiet_c_output(), tempfile.TemporaryDirectory(prefix="flexbench_pybullet_") as scratch:
            shapes = ShapeCache(self._client, Path(scratch))
            self._bodies = [create_instance(self._client, shapes, m, pose) for m, pose in zip(models, poses)]
        self._allocate(models)
        self._refresh()
        self._refresh_axes()

    def _set_base_poses(self, ids: np.ndarray, poses: np.ndarray) -> None:
        for i, pose in zip(ids.tolist(), poses):
            pybullet.resetBasePositionAndOrientation(
                self._bodies[i], pose[:3].tolist(), yaw_quat_xyzw(pose[3]), physicsClientId=self._client
            )
        self._refresh(ids.tolist())
        self._refresh_axes()

    def _set_joint_state(self, ids: np.ndarray, q: np.ndarray, qd: np.ndarray) -> None:
        for i, qi, qdi in zip(ids.tolist(), q.tolist(), qd.tolist()):
            pybullet.resetJointState(self._bodies[i], TARGET_LINK, qi, qdi, physicsClientId=self._client)
        self._refresh(ids.tolist())

    def _apply_force(self, forces: np.ndarray, points: np.ndarray) -> None:
        self._force[:] = forces
        self._point[:] = points

    def step(self) -> None:
        """Advance one control step: the held forces are re-applied before each of the `substeps` substeps, and
        instances that could arrive at a joint limit get the speculative stop of flexbench_pybullet.limits."""
        tau = self._generalized_forces()
        lim, dt = self._limits, self.config.timestep
        guarded = [
            (self._bodies[i], *map(float, (tau[i], lim.inertia[i], lim.damping[i], lim.lower[i], lim.upper[i])))
            for i in lim.arriving(self._q, self._qd, tau)
        ]
        held = [(b, f, p) for b, f, p in zip(self._bodies, self._force.tolist(), self._point.tolist()) if any(f)]
        apply, world, client = pybullet.applyExternalForce, pybullet.WORLD_FRAME, self._client
        for _ in range(self.config.substeps):
            for body, force, point in held:
                apply(body, TARGET_LINK, force, point, world, physicsClientId=client)
            for body, t, inertia, damping, lower, upper in guarded:
                q, v = pybullet.getJointState(body, TARGET_LINK, physicsClientId=client)[:2]
                brake = braking_torque(q, v, t, inertia, damping, lower, upper, dt)
                if brake:
                    pybullet.setJointMotorControl2(
                        body, TARGET_LINK, pybullet.TORQUE_CONTROL, force=brake, physicsClientId=client
                    )
            pybullet.stepSimulation(physicsClientId=client)
        self._force[:] = 0.0
        self._refresh()

    def _generalized_forces(self) -> np.ndarray:
        """(N,) constant generalized force F . dp/dq of each held world force F at its world point p."""
        dp_dq = (self._dp_dq_linear @ self._point[:, :, None])[:, :, 0] + self._dp_dq_offset
        return np.einsum("ij,ij->i", dp_dq, self._force)

    def _refresh_axes(self) -> None:
        """dp/dq = L p + b of a world point p on each target link: the world axis a (prismatic: L = 0, b = a) or
        a x (p - o) about the axis through the link origin o (revolute: L = [a]x, b = -a x o). Constant for a
        welded base, so recomputed only when a base pose changes."""
        axis = quat_rotate(self._pose[:, 3:], self._axis)
        rev = self._revolute[:, None]
        skew = np.cross(axis[:, None, :], np.eye(3)).transpose(0, 2, 1)  # skew[n] @ p == axis[n] x p
        self._dp_dq_linear = np.where(rev[:, :, None], skew, 0.0)
        self._dp_dq_offset = np.where(rev, -np.cross(axis, self._pose[:, :3]), axis)

    def _refresh(self, ids: list[int] | None = None) -> None:
        """Read the joint state and target-link frame pose of instances `ids` (default all) into the preallocated
        buffers (quaternion xyzw -> wxyz)."""
        client, rows = self._client, slice(None) if ids is None else ids
        bodies = self._bodies if ids is None else [self._bodies[i] for i in ids]
        if not bodies:
            return
        joints = [pybullet.getJointState(b, TARGET_LINK, physicsClientId=client) for b in bodies]
        links = [pybullet.getLinkState(b, TARGET_LINK, computeForwardKinematics=1, physicsClientId=client) for b in bodies]
        self._q[rows] = [j[0] for j in joints]
        self._qd[rows] = [j[1] for j in joints]
        self._pose[rows, :3] = [link[4] for link in links]
        self._xyzw[rows] = [link[5] for link in links]
        self._pose[rows, 3] = self._xyzw[rows, 3]
        self._pose[rows, 4:] = self._xyzw[rows, :3]

    def joint_positions(self) -> np.ndarray:
        return self._q

    def joint_velocities(self) -> np.ndarray:
        return self._qd

    def link_poses(self) -> np.ndarray:
        return self._pose

    def close(self) -> None:
        self._disconnect()


def bare_step_rate(
    objects: Sequence[ArticulatedObject],
    poses: np.ndarray,
    n_steps: int,
    force: np.ndarray,
    config: SimConfig | None = None,
) -> float:
    """Control steps/s of the leanest loop on a backend's own client: each substep applyExternalForce of the world
    `force` ((3,) or (N, 3), N) at each instance's first handle point, then stepSimulation; after each control
    step read every joint state and the moving link's pose (what the flexbench step path returns). No flexbench
    code runs inside the timed loop."""
    with PybulletBackend(config) as backend:
        backend.build(objects, poses)
        points = transform_points(backend.link_poses(), np.array([obj.handle_points[0] for obj in objects]))
        forces = np.broadcast_to(np.asarray(force, dtype=np.float64), (len(objects), 3))
        held = list(zip(backend._bodies, forces.tolist(), points.tolist()))
        apply, world, client = pybullet.applyExternalForce, pybullet.WORLD_FRAME, backend._client
        start = perf_counter()
        for _ in range(n_steps):
            for _ in range(backend.config.substeps):
                for body, f, p in held:
                    apply(body, TARGET_LINK, f, p, world, physicsClientId=client)
                pybullet.stepSimulation(physicsClientId=client)
            for body in backend._bodies:
                pybullet.getJointState(body, TARGET_LINK, physicsClientId=client)
                pybullet.getLinkState(body, TARGET_LINK, computeForwardKinematics=1, physicsClientId=client)
        return n_steps / (perf_counter() - start)
