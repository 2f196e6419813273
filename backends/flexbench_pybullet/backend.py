"""The PyBullet 3 backend: N instances as N multibodies in one DIRECT-mode client (PyBullet's fastest batched path).

Forces: `applyExternalForce(..., WORLD_FRAME)` is cleared by every `stepSimulation`, so the held world force is
re-applied at the held world point before every substep. Joint limits: PyBullet's own, made speculative
(no overshoot) by flexbench_pybullet.limits. Reads come from `getJointState` / `getLinkState`
(link frame, forward kinematics recomputed) into preallocated arrays after every step and state write;
PyBullet's (x, y, z, w) quaternions are stored as (w, x, y, z). PyBullet's C-level output (its build banner and
mesh warnings) is sent to /dev/null while it is imported, connects and builds.
"""

from __future__ import annotations

import dataclasses
import tempfile
import weakref
from functools import partial
from importlib.metadata import version
from pathlib import Path
from time import perf_counter
from typing import Sequence

import numpy as np

from flexbench.backends.articulation import articulation_links
from flexbench.objects.decomposition import convex_pieces
from flexbench.backends.base import (Backend, BackendError, BareRun, SimConfig, SubstepCallback, arm_pair_values,
                                     point_velocity_map)
from flexbench.backends.scene import PhysicsReport, SceneSpec
from flexbench.geometry import matrix_to_quat, quat_rotate, quat_to_matrix, transform_points
from flexbench.objects.model import ArticulatedObject, Inertial, SimModel
from flexbench_pybullet.limits import JointLimit
from flexbench_pybullet.robot import scene_robot_view
from flexbench_pybullet.quiet import pybullet, quiet_c_output
from flexbench_pybullet.scene import (
    TARGET_LINK, Body, ShapeCache, create_full_instance, create_instance, create_probe, load_native_instance,
    object_collision_mask, set_contact_friction, set_joint_damping, set_joint_friction, set_moving_mass,
)


class PybulletBackend(Backend):
    """Batched articulated-object scenes in PyBullet; see flexbench.backends.base for the contract."""

    name = "pybullet"
    renderer = "flexbench_pybullet.render:PybulletRenderer"
    robot_scene = "flexbench_pybullet.robot:PybulletRobotScene"  # arms only: flexbench.robots.check
    MODES = ("reduced", "full", "native")

    def __init__(self, config: SimConfig | None = None) -> None:
        super().__init__(config)
        with quiet_c_output():
            self._client = pybullet.connect(pybullet.DIRECT)
        if self._client < 0:
            raise BackendError("PyBullet could not start a DIRECT-mode physics client")
        self._disconnect = weakref.finalize(self, pybullet.disconnect, physicsClientId=self._client)
        self._bodies: list[int] = []
        self._probes: list[tuple[int, list[float]]] = []  # (body, held world force) of the spec's probes
        self._allocate([], [])

    @staticmethod
    def simulator_version() -> str:
        return f"pybullet {version('pybullet')}"

    @classmethod
    def bare_run(cls, objects: Sequence[ArticulatedObject], poses: np.ndarray, n_steps: int,
                 force: np.ndarray, config: SimConfig | None = None) -> BareRun:
        return bare_run(objects, poses, n_steps, force, config)

    def _configure(self) -> None:
        pybullet.setPhysicsEngineParameter(
            fixedTimeStep=self.config.timestep, numSubSteps=0, deterministicOverlappingPairs=1,
            physicsClientId=self._client,
        )
        pybullet.setGravity(*self.config.gravity_vector, physicsClientId=self._client)

    def _allocate(self, models: list[SimModel], bodies: list[Body]) -> None:
        """Per-instance constants and the preallocated read buffers of a scene of `models`."""
        n = len(models)
        self._body_info = bodies
        self._bodies = [b.id for b in bodies]
        self._targets = [b.target for b in bodies]
        self._axis = np.array([m.axis for m in models]).reshape(n, 3)
        self._revolute = np.array([m.joint_type == "revolute" for m in models], dtype=bool)
        self._models = list(models)  # what each instance was built with, updated by set_physics
        self._joint_limits = [self._joint_limit(m) for m in models]
        self._dp_dq: list[list[float]] = [[0.0] * 6 for _ in models]
        self._no_forces: list[list[float]] = [[0.0] * 3 for _ in models]
        self._forces, self._points = self._no_forces, self._no_forces
        self._q = np.zeros(n)
        self._qd = np.zeros(n)
        self._pose = np.zeros((n, 7))

    def _joint_limit(self, model: SimModel) -> JointLimit | None:
        """The speculative limit of an instance built from `model` under this backend's config (none in native
        mode, where PyBullet's own limit acts)."""
        if self._native:
            return None
        gravity, duration, substeps = -self.config.gravity_vector[2], self.config.control_dt, self.config.substeps
        return JointLimit.from_model(model, gravity, duration, substeps)

    _native = False

    def _build_scene(self, spec: SceneSpec) -> None:
        models, poses = [], spec.poses()
        for obj in self.objects:
            try:
                models.append(obj.sim_model())
            except ValueError as exc:
                raise BackendError(str(exc)) from None
        pybullet.resetSimulation(physicsClientId=self._client)
        self._configure()
        client, mask, free = self._client, object_collision_mask(spec.contact_enabled), spec.other_joints == "free"
        self._native = spec.mode == "native"
        links: dict[int, list] = {}  # one full articulation per distinct object
        bodies = []
        with quiet_c_output(), tempfile.TemporaryDirectory(prefix="flexbench_pybullet_") as scratch:
            shapes = ShapeCache(client, Path(scratch))
            for i, (obj, model, pose) in enumerate(zip(self.objects, models, poses)):
                name = f"{i}:{obj.name}"
                if spec.mode == "reduced":
                    bodies.append(create_instance(client, shapes, model, pose, name, mask))
                elif spec.mode == "full":
                    if id(obj) not in links:
                        links[id(obj)] = articulation_links(obj, partial(convex_pieces, collision=spec.collision))
                    bodies.append(create_full_instance(client, shapes, obj, links[id(obj)], pose, name, free, mask))
                else:
                    bodies.append(load_native_instance(client, obj, pose, name, free, mask, Path(scratch)))
            friction = self.objects[0].physics.contact_friction
            self._probes = [(create_probe(client, probe, spec.contact_enabled, friction), list(probe.force))
                            for probe in spec.probes]
        self._contact_on = spec.contact_enabled
        with quiet_c_output():
            self.robots = scene_robot_view(client, spec.robots, [m.contact_friction for m in models],
                                           [(b.id, b.target) for b in bodies])
        self._whole_objects = spec.mode != "reduced"
        self._allocate(models, bodies)
        if self._whole_objects:
            self._index_object_views()
        self._refresh()
        self._refresh_axes()

    def _index_object_views(self) -> None:
        """PyBullet's joint index of each simulated non-fixed joint (locked ones keep the lower-limit value the base
        class wrote) and link index of each link, per instance, in the columns/rows of the whole-object views."""
        self._joint_columns, self._link_columns, self._static_columns = [], [], []
        for i, body in enumerate(self._body_info):
            names, link_names = self.object_joint_names(i), self.object_link_names(i)
            self._joint_columns.append([(c, body.joints[name]) for c, name in enumerate(names) if name in body.joints])
            self._link_columns.append([(r, body.links[name]) for r, name in enumerate(link_names) if name in body.links])
            self._static_columns.append([(r, body.static_frames[name]) for r, name in enumerate(link_names)
                                         if name in body.static_frames])

    def _set_physics(self, ids: np.ndarray, moving_mass: np.ndarray | None, damping: np.ndarray | None,
                     joint_friction: np.ndarray | None, contact_friction: np.ndarray | None) -> None:
        """changeDynamics and the joint motor take effect at the next stepSimulation; the speculative limit is
        rebuilt with the new inertia and damping."""
        client = self._client
        for k, i in enumerate(ids.tolist()):
            body, model = self._body_info[i], self._models[i]
            if moving_mass is not None:
                model = dataclasses.replace(model, moving_inertial=with_mass(model.moving_inertial, float(moving_mass[k])))
                set_moving_mass(client, body, float(moving_mass[k]))
            if damping is not None:
                model = dataclasses.replace(model, damping=float(damping[k]))
                set_joint_damping(client, body, model.damping)
            if joint_friction is not None:
                model = dataclasses.replace(model, joint_friction=float(joint_friction[k]))
                set_joint_friction(client, body.id, model.joint_friction, body.target)
            if contact_friction is not None:
                model = dataclasses.replace(model, contact_friction=float(contact_friction[k]))
                for part in body.bodies():
                    set_contact_friction(client, part, model.contact_friction)
                if i == 0:  # probes carry instance 0's side friction (Bullet multiplies the two sides)
                    for probe, _force in self._probes:
                        set_contact_friction(client, probe, model.contact_friction)
            self._models[i] = model
            self._joint_limits[i] = self._joint_limit(model)
        if contact_friction is not None and self.robots is not None:  # each arm carries its instance's side friction
            for arm, value in arm_pair_values(self.robots.instances, ids, contact_friction):
                set_contact_friction(client, self.robots.bodies[arm], value)

    def _physics_report(self) -> list[PhysicsReport]:
        return [physics_report(self._client, i, obj, body, model, self._native)
                for i, (obj, body, model) in enumerate(zip(self.objects, self._body_info, self._models))]

    def _set_base_poses(self, ids: np.ndarray, poses: np.ndarray) -> None:
        for i, pose in zip(ids.tolist(), poses):
            self._body_info[i].place(self._client, pose)
        self._refresh(ids.tolist())
        self._refresh_axes()

    def _set_joint_state(self, ids: np.ndarray, q: np.ndarray, qd: np.ndarray) -> None:
        for i, qi, qdi in zip(ids.tolist(), q.tolist(), qd.tolist()):
            pybullet.resetJointState(self._bodies[i], self._targets[i], qi, qdi, physicsClientId=self._client)
        self._refresh(ids.tolist())

    def _apply_force(self, forces: np.ndarray, points: np.ndarray) -> None:
        self._forces, self._points = forces.tolist(), points.tolist()

    def step(self, on_substep: SubstepCallback | None = None) -> None:
        """Advance one control step: the held forces are re-applied before each of the `substeps` substeps, and
        instances that could arrive at a joint limit get the speculative stop of flexbench_pybullet.limits.
        PyBullet's API is per body, so the per-instance bookkeeping runs in the same per-body loop on floats."""
        held, guarded = [], []
        state = zip(self._q.tolist(), self._qd.tolist(), self._dp_dq, self._joint_limits)
        rows = zip(self._bodies, self._targets, self._forces, self._points)
        for (body, link, force, point), (q, qd, dp_dq, limit) in zip(rows, state):
            tau = 0.0
            if any(force):
                held.append((body, link, force, point))
                tau = generalized_force(dp_dq, force, point)
            if limit is not None and limit.arriving(q, qd, tau):
                guarded.append((body, link, tau, limit))
        self._forces = self._no_forces
        apply, world, client = pybullet.applyExternalForce, pybullet.WORLD_FRAME, self._client
        robots = self.robots
        for k in range(self.config.substeps):
            self._control_substep(k, on_substep)
            for body, link, force, point in held:
                apply(body, link, force, point, world, physicsClientId=client)
            for probe, force in self._probes:
                centre = pybullet.getBasePositionAndOrientation(probe, physicsClientId=client)[0]
                apply(probe, -1, force, centre, world, physicsClientId=client)
            if guarded:
                self._brake(guarded)
            pybullet.stepSimulation(physicsClientId=client)
        self._refresh()
        if robots is not None:
            robots.sync()
        if self._contact_on:
            self._read_contacts()

    def _brake(self, guarded: list[tuple[int, int, float, JointLimit]]) -> None:
        """Before a substep: apply the braking torque of each guarded (body, link, generalized force, limit) whose
        free step would cross its limit (flexbench_pybullet.limits)."""
        client, dt = self._client, self.config.timestep
        for body, link, tau, limit in guarded:
            q, v = pybullet.getJointState(body, link, physicsClientId=client)[:2]
            brake = limit.braking_torque(q, v, tau, dt)
            if brake:
                pybullet.setJointMotorControl2(body, link, pybullet.TORQUE_CONTROL, force=brake, physicsClientId=client)

    def _refresh_axes(self) -> None:
        """dp/dq = a x p + b of a world point p on each target link: a = 0, b = the world axis (prismatic) or a =
        the world axis, b = -a x o about the axis through the link origin o (revolute). Constant for a welded base,
        so recomputed only when a base pose changes."""
        linear, offset = point_velocity_map(quat_rotate(self._pose[:, 3:], self._axis), self._pose[:, :3], self._revolute)
        self._dp_dq = np.hstack([linear, offset]).tolist()

    def _refresh(self, ids: list[int] | None = None) -> None:
        """Read the joint state and target-link frame pose of instances `ids` (default all), and every probe pose,
        into the preallocated buffers, element by element (quaternion xyzw -> wxyz)."""
        client, q, qd, pose = self._client, self._q, self._qd, self._pose
        for i in range(len(self._bodies)) if ids is None else ids:
            body, target = self._bodies[i], self._targets[i]
            q[i], qd[i] = pybullet.getJointState(body, target, physicsClientId=client)[:2]
            link = pybullet.getLinkState(body, target, computeForwardKinematics=1, physicsClientId=client)
            (pose[i, 0], pose[i, 1], pose[i, 2]), (pose[i, 4], pose[i, 5], pose[i, 6], pose[i, 3]) = link[4:6]
        for k, (probe, _force) in enumerate(self._probes):
            position, (x, y, z, w) = pybullet.getBasePositionAndOrientation(probe, physicsClientId=client)
            self._probe_pose[k] = (*position, w, x, y, z)

    def _read_contacts(self) -> None:
        """Total contact force on each target link at the last substep: per contact point, the normal force along
        the normal on the other body (which points at the target link) plus the two lateral friction forces."""
        self._contact[:] = 0.0
        for i, (body, target) in enumerate(zip(self._bodies, self._targets)):
            for point in pybullet.getContactPoints(bodyA=body, linkIndexA=target, physicsClientId=self._client):
                normal, lateral1, direction1, lateral2, direction2 = point[9], point[10], point[11], point[12], point[13]
                self._contact[i] += normal * np.asarray(point[7]) + lateral1 * np.asarray(direction1) + lateral2 * np.asarray(direction2)

    def _refresh_object_views(self) -> None:
        if not self._whole_objects:
            super()._refresh_object_views()
            return
        client = self._client
        for i, (body, joints, links, statics) in enumerate(
                zip(self._bodies, self._joint_columns, self._link_columns, self._static_columns)):
            if joints:
                states = pybullet.getJointStates(body, [j for _, j in joints], physicsClientId=client)
                for (column, _), state in zip(joints, states):
                    self._joint_q_all[i, column], self._joint_qd_all[i, column] = state[:2]
            for row, link in links:
                position, (x, y, z, w) = link_frame(client, body, link)
                self._link_pose_all[i, row] = (*position, w, x, y, z)
            for row, frame in statics:  # static links: the instance base (the static body's frame) times their frame
                position, (x, y, z, w) = pybullet.getBasePositionAndOrientation(self._body_info[i].statics,
                                                                               physicsClientId=client)
                T = np.eye(4)
                T[:3, :3], T[:3, 3] = quat_to_matrix(np.array([w, x, y, z])), position
                T = T @ frame
                self._link_pose_all[i, row, :3], self._link_pose_all[i, row, 3:] = T[:3, 3], matrix_to_quat(T[:3, :3])

    def close(self) -> None:
        self._disconnect()


def link_frame(client: int, body: int, link: int) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """World pose (position, xyzw quaternion) of a link's URDF frame; the base (-1) from its centre-of-mass frame
    and local inertial frame, since getBasePositionAndOrientation reports the centre of mass."""
    if link >= 0:
        return pybullet.getLinkState(body, link, computeForwardKinematics=1, physicsClientId=client)[4:6]
    com = pybullet.getBasePositionAndOrientation(body, physicsClientId=client)
    inertial = pybullet.getDynamicsInfo(body, -1, physicsClientId=client)[3:5]
    return pybullet.multiplyTransforms(*com, *pybullet.invertTransform(*inertial))


def physics_report(client: int, i: int, obj: ArticulatedObject, body: Body, model: SimModel, native: bool) -> PhysicsReport:
    """What PyBullet holds for instance i's target joint. The effective inertia is read back (masses, inertia
    diagonals and poses of the moving links); PyBullet reports no changeDynamics damping or limit back, so outside
    native mode those are the values the backend set. Contact friction: the pair coefficient with a partner of the
    same lateralFriction (Bullet multiplies the two sides)."""
    info = pybullet.getJointInfo(body.id, body.target, physicsClientId=client)
    frame = pybullet.getLinkState(body.id, body.target, computeForwardKinematics=1, physicsClientId=client)
    axis, origin = quat_to_matrix(xyzw_to_wxyz(frame[5])) @ np.asarray(info[13]), np.asarray(frame[4])
    inertia = 0.0
    for link, _share, _per_kg in body.moving:
        mass, _friction, diagonal = pybullet.getDynamicsInfo(body.id, link, physicsClientId=client)[:3]
        if info[2] == pybullet.JOINT_PRISMATIC:
            inertia += mass
            continue
        com, orientation = pybullet.getLinkState(body.id, link, computeForwardKinematics=1, physicsClientId=client)[:2]
        a = quat_to_matrix(xyzw_to_wxyz(orientation)).T @ axis
        r = np.asarray(com) - origin
        inertia += float(a @ (np.asarray(diagonal) * a)) + mass * float(r @ r - (r @ axis) ** 2)
    side = pybullet.getDynamicsInfo(body.id, body.target, physicsClientId=client)[1]
    if native:
        damping, friction, low, high = info[6], 0.0, info[8], info[9]
        limit = f"PyBullet's own hard limit [{low:g}, {high:g}] (its constraint row acts once past the limit)"
    else:
        damping, friction, low, high = model.damping, model.joint_friction, model.lower, model.upper
        limit = f"PyBullet hard limit [{low:g}, {high:g}], made speculative by flexbench (lands on the limit)"
    return PhysicsReport(
        instance=i, object=obj.name, joint_type="prismatic" if info[2] == pybullet.JOINT_PRISMATIC else "revolute",
        effective_inertia=inertia, damping=float(damping), joint_friction=float(friction),
        contact_friction=float(side) ** 2, limit=limit,
    )


def xyzw_to_wxyz(q: Sequence[float]) -> np.ndarray:
    """A PyBullet (x, y, z, w) quaternion in flexbench's (w, x, y, z) order."""
    x, y, z, w = q
    return np.array([w, x, y, z])


def with_mass(inertial: Inertial, mass: float) -> Inertial:
    """The same body with `mass` kg: same centre of mass, inertia scaled with the mass (same shape, same density
    distribution)."""
    return dataclasses.replace(inertial, mass=mass, inertia=inertial.inertia * (mass / inertial.mass))


def generalized_force(dp_dq: list[float], force: list[float], point: list[float]) -> float:
    """The generalized force F . dp/dq of world force F held at world point p, dp/dq = a x p + b with
    dp_dq = (a, b) (see PybulletBackend._refresh_axes)."""
    ax, ay, az, bx, by, bz = dp_dq
    (fx, fy, fz), (px, py, pz) = force, point
    return fx * (ay * pz - az * py + bx) + fy * (az * px - ax * pz + by) + fz * (ax * py - ay * px + bz)


def bare_run(
    objects: Sequence[ArticulatedObject],
    poses: np.ndarray,
    n_steps: int,
    force: np.ndarray,
    config: SimConfig | None = None,
) -> BareRun:
    """The leanest loop on a backend's own client, from the lower limits at rest: each substep applyExternalForce of
    the world `force` ((3,) or (N, 3), N) at each instance's first handle point (where it is at the start), then
    stepSimulation; after each control step read every joint state and the moving link's pose (what the flexbench
    step path returns). No flexbench code runs inside the timed loop."""
    with PybulletBackend(config) as backend:
        backend.build(objects, poses)
        points = transform_points(backend.link_poses(), np.array([obj.handle_points[0] for obj in objects]))
        forces = np.broadcast_to(np.asarray(force, dtype=np.float64), (len(objects), 3))
        held = list(zip(backend._bodies, forces.tolist(), points.tolist()))
        apply, world, client = pybullet.applyExternalForce, pybullet.WORLD_FRAME, backend._client
        q = np.empty((n_steps, len(objects)))
        start = perf_counter()
        for t in range(n_steps):
            for _ in range(backend.config.substeps):
                for body, f, p in held:
                    apply(body, TARGET_LINK, f, p, world, physicsClientId=client)
                pybullet.stepSimulation(physicsClientId=client)
            for k, body in enumerate(backend._bodies):
                q[t, k] = pybullet.getJointState(body, TARGET_LINK, physicsClientId=client)[0]
                pybullet.getLinkState(body, TARGET_LINK, computeForwardKinematics=1, physicsClientId=client)
        return BareRun(n_steps / (perf_counter() - start), q)
