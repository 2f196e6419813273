"""The SAPIEN 3.0.3 backend: N fixed-root object articulations in one CPU PhysX scene, driven by point forces.

A world force F held at a world point p on a welded-base body is the constant generalized force tau = F . J(p) on
the target joint (prismatic: J = a; revolute: J = a x (p - o), axis a through o). The backend writes tau as the
target joint's entry of the articulation's joint force (`set_qf`, which PhysX keeps until overwritten), once per
control step, which is exact and equals re-applying `add_force_at_point` every substep (tested); after the step
it is set back to zero. In a full or native scene where a free joint lies above a target link, that joint feels
the force too: there the held force is re-added at the held point every substep (`add_force_at_point`, which
PhysX clears after each step), as the bare loop of rate.py does.

Coulomb joint friction (PhysX has only a coefficient on the transmitted joint force, see scene.py) is applied
by the backend every substep as a velocity-level projection, the way constraint solvers treat friction: the
friction torque is the one that would stop the joint within the substep, clipped to +-friction.

Scenes: "reduced" (scene.py), "full" (full.py) and "native" (native.py: SAPIEN's own URDF loader and defaults).
Contact forces are those of the last substep of each step (PhysX impulses / substep), summed over every contact
of each target link, in the world frame.
"""

from __future__ import annotations

from functools import partial
from typing import Sequence

import numpy as np

from flexbench.backends.articulation import articulation_links, free_joint_above_target
from flexbench.objects.decomposition import convex_pieces
from flexbench.backends.base import (Backend, BackendError, BareRun, SimConfig, SubstepCallback, arm_pair_values,
                                     point_velocity_map)
from flexbench.backends.scene import PhysicsReport, SceneSpec
from flexbench.geometry import rotate_yaw, skew
from flexbench.objects.model import ArticulatedObject, SimModel

from flexbench_sapien.full import build_full_instance
from flexbench_sapien.native import build_native_instance
from flexbench_sapien.robot import scene_robot_view
from flexbench_sapien.scene import (
    Instance, Probe, build_instance, build_probe, contact_material, make_scene, object_collision_groups, physics_report, physx,
    sapien,
)


class SapienBackend(Backend):
    """Object instances as fixed-root PhysX articulations in one scene (CPU, no render device)."""

    name = "sapien"
    renderer = "flexbench_sapien.render:SapienRenderer"
    robot_scene = "flexbench_sapien.robot:SapienRobotScene"  # arms only: flexbench.robots.check
    MODES = ("reduced", "full", "native")

    @staticmethod
    def simulator_version() -> str:
        return f"sapien {sapien.__version__}"

    @classmethod
    def bare_run(cls, objects: Sequence[ArticulatedObject], poses: np.ndarray, n_steps: int,
                 force: np.ndarray, config: SimConfig | None = None) -> BareRun:
        from flexbench_sapien.rate import bare_run  # rate.py builds its scene with this class

        return bare_run(objects, poses, n_steps, force, config)

    # ---- construction -------------------------------------------------------------------------------------
    def _build_scene(self, spec: SceneSpec) -> None:
        self.close()
        objects, poses, n = self.objects, spec.poses(), len(self.objects)
        models: dict[int, SimModel] = {}  # one reduction per distinct object, shared by its copies
        for obj in objects:
            if id(obj) not in models:
                try:
                    models[id(obj)] = obj.sim_model()
                except (ValueError, KeyError) as exc:
                    raise BackendError(str(exc)) from exc
        per_instance = [models[id(obj)] for obj in objects]
        contact, groups = spec.contact_enabled, object_collision_groups(spec.contact_enabled)
        touched = contact and bool(spec.robots or spec.probes)  # the contact solver settings only where bodies touch
        free = spec.other_joints == "free"
        self.scene = make_scene(self.config)
        links = {}  # one full articulation per distinct object
        self.instances: list[Instance] = []
        for i, (obj, pose) in enumerate(zip(objects, poses)):
            name = f"{i}:{obj.name}"
            if spec.mode == "reduced":
                inst = build_instance(self.scene, models[id(obj)], pose, name, touched, groups)
            elif spec.mode == "full":
                if id(obj) not in links:
                    links[id(obj)] = articulation_links(obj, partial(convex_pieces, collision=spec.collision))
                inst = build_full_instance(self.scene, obj, links[id(obj)], pose, name, free, groups, touched)
            else:
                inst = build_native_instance(self.scene, obj, pose, name, free, groups)
            self.instances.append(inst)
        self._probes: list[Probe] = [build_probe(self.scene, probe, contact, objects[0].physics.contact_friction)
                                     for probe in spec.probes]
        self._articulations = [inst.articulation for inst in self.instances]
        self._links = [inst.link for inst in self.instances]
        self._contact_on = contact
        self._whole_objects = spec.mode != "reduced"
        self._point_forces = self._whole_objects and any(  # see the module docstring
            free_joint_above_target(obj, spec.other_joints) for obj in objects)
        self._pushes: list[tuple[physx.PhysxArticulationLinkComponent, np.ndarray, np.ndarray]] = []
        self.robots = scene_robot_view(self.scene, spec.robots, contact, [m.contact_friction for m in per_instance],
                                       self._links)

        # Joint geometry in each base frame, for the generalized force of a world force at a world point.
        self._revolute = np.array([m.joint_type == "revolute" for m in per_instance])
        self._axis_base = np.array([m.joint_frame[:3, :3] @ m.axis / np.linalg.norm(m.axis) for m in per_instance])
        self._origin_base = np.array([m.joint_frame[:3, 3] for m in per_instance])
        self._jac0 = np.zeros((n, 3))  # J(p) = jac0 + jac_p @ p, in the world frame
        self._jac_p = np.zeros((n, 3, 3))
        self._jac = np.zeros((n, 3))
        self._update_jacobians(np.arange(n), poses)

        # Step-path buffers: generalized forces (float64, and the float32 rows PhysX reads: every dof of every
        # instance, the target joint's entry of instance i at _tau_index[i]) and the reads.
        dofs = np.array([art.dof for art in self._articulations])
        starts = np.concatenate([[0], np.cumsum(dofs)[:-1]])
        self._target_dof = np.array([inst.target_dof for inst in self.instances])
        self._tau_index = starts + self._target_dof
        self._tau = np.zeros(n)
        self._qf = np.zeros(int(dofs.sum()), dtype=np.float32)
        self._qf_rows = [self._qf[s : s + d] for s, d in zip(starts, dofs)]
        self._q = np.zeros(n)
        self._q_rounding = np.zeros(n)
        self._qd = np.zeros(n)
        self._pose = np.zeros((n, 7))
        # Link poses come from one `scene.pack_poses()` call: every entity's pose as float32 (qw, qx, qy, qz,
        # x, y, z) in the order entities were added (SAPIEN 3's Scene::packEntityPoses); checked below.
        order = {e.per_scene_id: k for k, e in enumerate(self.scene.entities)}
        self._pose_rows = np.array([order[link.entity.per_scene_id] for link in self._links])
        self._probe_rows = np.array([order[p.body.entity.per_scene_id] for p in self._probes], dtype=np.int64)
        self._packed = np.zeros((n, 7), dtype=np.float32)
        self._target_of = {link.entity.per_scene_id: i for i, link in enumerate(self._links)}
        if self._whole_objects:
            self._index_object_views(order)

        # What set_physics changes: the moving mass (kg) and the effective inertia per kg of each instance (read
        # back from PhysX at the start pose), and the Coulomb joint friction that the backend applies itself
        # (indexed over the instances that have any; none in native mode, where SAPIEN's own joint friction acts).
        self._joint_friction = np.zeros(n)
        self._moving_mass = np.array([sum(p.link.mass for p in inst.moving) for inst in self.instances])
        self._inertia_per_kg = np.ones(n)
        self._index_friction()
        q0 = np.array([m.lower if np.isfinite(m.lower) else 0.0 for m in per_instance])
        self._set_joint_state(np.arange(n), q0, np.zeros(n))
        self._inertia_per_kg = np.array([inst.effective_inertia() for inst in self.instances]) / self._moving_mass
        if spec.mode != "native":
            self._joint_friction = np.array([m.joint_friction for m in per_instance])
        self._index_friction()
        for link, read in zip(self._links, self._pose):
            pose = link.entity_pose
            if not (np.allclose(read[:3], pose.p, atol=1e-6) and np.allclose(read[3:], pose.q, atol=1e-6)):
                raise BackendError(f"sapien {sapien.__version__}: scene.pack_poses() no longer matches entity poses")

    def _index_object_views(self, order: dict[int, int]) -> None:
        """Where each object's links sit in pack_poses and its non-fixed joints in its articulation's dofs (-1: a
        locked joint, which keeps the lower-limit value the base class wrote)."""
        n, links = self.num_instances, self._link_pose_all.shape[1]
        self._link_rows = np.zeros((n, links), dtype=np.int64)
        self._link_valid = np.zeros((n, links), dtype=bool)
        self._joint_dofs: list[tuple[np.ndarray, np.ndarray]] = []
        for i, (obj, inst) in enumerate(zip(self.objects, self.instances)):
            by_name = dict(zip(inst.link_names, inst.links))
            for k, name in enumerate(self.object_link_names(i)):
                self._link_rows[i, k] = order[by_name[name].entity.per_scene_id]
                self._link_valid[i, k] = True
            dof_of = {j.name: d for d, j in enumerate(inst.articulation.active_joints)}
            columns = [(c, dof_of[name]) for c, name in enumerate(self.object_joint_names(i)) if name in dof_of]
            self._joint_dofs.append((np.array([c for c, _ in columns], dtype=np.int64),
                                     np.array([d for _, d in columns], dtype=np.int64)))

    def _index_friction(self) -> None:
        """Index the instances with Coulomb joint friction and size the buffers of the per-substep friction."""
        self._friction_ids = np.flatnonzero(self._joint_friction > 0.0)
        self._friction = self._joint_friction[self._friction_ids]
        self._friction_inertia = (self._moving_mass * self._inertia_per_kg)[self._friction_ids]
        self._friction_tau = np.zeros(len(self._friction_ids))
        self._friction_qd = np.zeros(len(self._friction_ids))
        self._friction_gravity = np.zeros(len(self._friction_ids))

    def _set_physics(self, ids: np.ndarray, moving_mass: np.ndarray | None, damping: np.ndarray | None,
                     joint_friction: np.ndarray | None, contact_friction: np.ndarray | None) -> None:
        """PhysX reads masses, drive damping and materials at the next simulate: all four apply from the next step."""
        for k, i in enumerate(ids.tolist()):
            inst = self.instances[i]
            if moving_mass is not None:
                inst.set_moving_mass(float(moving_mass[k]))
            if damping is not None:
                inst.joint.set_drive_properties(0.0, float(damping[k]))
            if contact_friction is not None:
                inst.set_contact_friction(float(contact_friction[k]))
                if i == 0:  # probes carry instance 0's pair value (PhysX averages the two sides of a contact)
                    for probe in self._probes:
                        probe.set_contact_friction(float(contact_friction[k]))
        if contact_friction is not None and self.robots is not None:  # each arm carries its instance's pair value
            for arm, value in arm_pair_values(self.robots.instances, ids, contact_friction):
                for shape in (shape for link in self.robots.arts[arm].links for shape in link.collision_shapes):
                    shape.set_physical_material(contact_material(value))
        if moving_mass is not None:
            self._moving_mass[ids] = moving_mass
        if joint_friction is not None:
            self._joint_friction[ids] = joint_friction
        self._index_friction()

    def _physics_report(self) -> list[PhysicsReport]:
        return [
            physics_report(i, obj, inst, float(self._joint_friction[i]))
            for i, (obj, inst) in enumerate(zip(self.objects, self.instances))
        ]

    def _update_jacobians(self, ids: np.ndarray, poses: np.ndarray) -> None:
        """dp/dq = w x p + b of the instances `ids` at base poses (x, y, z, yaw): jac_p = skew(w), jac0 = b."""
        axis = rotate_yaw(poses[:, 3], self._axis_base[ids])
        origin = poses[:, :3] + rotate_yaw(poses[:, 3], self._origin_base[ids])
        w, b = point_velocity_map(axis, origin, self._revolute[ids])
        self._jac_p[ids], self._jac0[ids] = skew(w), b

    # ---- state writes ---------------------------------------------------------------------------------------
    def _set_base_poses(self, ids: np.ndarray, poses: np.ndarray) -> None:
        for i, pose in zip(ids, poses):
            self.instances[i].set_base_pose(pose)
        self._update_jacobians(ids, poses)
        self._read(ids)

    def _set_joint_state(self, ids: np.ndarray, q: np.ndarray, qd: np.ndarray) -> None:
        """PhysX holds joint positions in float32: the rounding of each written position (at most half a float32
        ulp, 3e-8 m at 0.5 m) is kept and added back to every read, so a written state reads back exactly and a
        joint that PhysX leaves still never shows a spurious displacement (e.g. a negative dq at rest)."""
        q32 = q.astype(np.float32)
        self._q_rounding[ids] = q - q32
        for i, qi, qdi in zip(ids, q32, qd.astype(np.float32)):
            art, dof = self._articulations[i], self._target_dof[i]
            qpos, qvel = art.get_qpos(), art.get_qvel()
            qpos[dof], qvel[dof] = qi, qdi
            art.set_qpos(qpos)
            art.set_qvel(qvel)
        self._read(ids)

    # ---- the step path --------------------------------------------------------------------------------------
    def _apply_force(self, forces: np.ndarray, points: np.ndarray) -> None:
        np.matmul(self._jac_p, points[:, :, None], out=self._jac[:, :, None])
        self._jac += self._jac0
        np.einsum("ij,ij->i", forces, self._jac, out=self._tau)
        if self._point_forces:
            self._pushes = [(self._links[i], forces[i].astype(np.float32), points[i].astype(np.float32))
                            for i in np.flatnonzero(forces.any(axis=1))]

    def step(self, on_substep: SubstepCallback | None = None) -> None:
        self._qf[self._tau_index] = 0.0 if self._point_forces else self._tau
        for art, row in zip(self._articulations, self._qf_rows):
            art.set_qf(row)
        dt = self.config.timestep
        robots = self.robots
        for k in range(self.config.substeps):
            self._control_substep(k, on_substep)
            if self._friction_ids.size:
                self._apply_joint_friction(dt)
            for link, force, point in self._pushes:
                link.add_force_at_point(force, point)
            for probe in self._probes:
                probe.push()
            self.scene.step()
        self._tau[:] = 0.0
        self._pushes = []
        self._read(range(self.num_instances))
        if robots is not None:
            robots.sync()
        if self._contact_on:
            self._read_contacts(dt)

    def _apply_joint_friction(self, dt: float) -> None:
        """Set qf = tau + the Coulomb friction torque, clipped to +-friction, that would stop the joint in `dt`.

        The drive's damping vanishes at zero velocity, so only inertia, the applied force and gravity enter."""
        ids = self._friction_ids
        for k, i in enumerate(ids):
            art, dof = self._articulations[i], self._target_dof[i]
            self._friction_qd[k] = art.get_qvel()[dof]
            if self.config.gravity:  # the passive force is the force that compensates gravity: its negative
                self._friction_gravity[k] = -art.compute_passive_force(True, False)[dof]
        np.take(self._tau, ids, out=self._friction_tau)
        hold = -(self._friction_inertia * self._friction_qd / dt + self._friction_tau + self._friction_gravity)
        applied = 0.0 if self._point_forces else self._friction_tau  # a point force acts through PhysX itself
        self._qf[self._tau_index[ids]] = applied + np.clip(hold, -self._friction, self._friction)
        for i in ids:
            self._articulations[i].set_qf(self._qf_rows[i])

    # ---- reads ----------------------------------------------------------------------------------------------
    def _read(self, ids) -> None:
        """Refresh the joint state of instances `ids` and every link and probe pose."""
        for i in ids:
            art, dof = self._articulations[i], self._target_dof[i]
            self._q[i] = art.get_qpos()[dof] + self._q_rounding[i]
            self._qd[i] = art.get_qvel()[dof]
        every_entity = np.frombuffer(self.scene.pack_poses(), dtype=np.float32).reshape(-1, 7)
        np.take(every_entity, self._pose_rows, axis=0, out=self._packed)
        self._pose[:, :3] = self._packed[:, 4:]
        self._pose[:, 3:] = self._packed[:, :4]  # SAPIEN quaternions are (w, x, y, z), the flexbench order
        if self._probes:
            probes = every_entity[self._probe_rows]
            self._probe_pose[:, :3], self._probe_pose[:, 3:] = probes[:, 4:], probes[:, :4]

    def _read_contacts(self, dt: float) -> None:
        """Total contact force on each target link over the last substep: PhysX reports the impulse on the first
        body of each contact, so a contact whose second body is the target link counts negated."""
        self._contact[:] = 0.0
        for contact in self.scene.get_contacts():
            first, second = contact.bodies
            for body, sign in ((first, 1.0), (second, -1.0)):
                i = self._target_of.get(body.entity.per_scene_id)
                if i is not None:
                    for point in contact.points:
                        self._contact[i] += sign * np.asarray(point.impulse) / dt

    def _refresh_object_views(self) -> None:
        if not self._whole_objects:
            super()._refresh_object_views()
            return
        for i, (art, (columns, dofs)) in enumerate(zip(self._articulations, self._joint_dofs)):
            self._joint_q_all[i, columns] = art.get_qpos()[dofs]
            self._joint_qd_all[i, columns] = art.get_qvel()[dofs]
        rows = np.arange(self.num_instances)  # the target columns as the target reads give them (float32-corrected)
        self._joint_q_all[rows, self._target_column] = self._q
        self._joint_qd_all[rows, self._target_column] = self._qd
        every_entity = np.frombuffer(self.scene.pack_poses(), dtype=np.float32).reshape(-1, 7)
        rows = every_entity[self._link_rows]
        self._link_pose_all[..., :3] = np.where(self._link_valid[..., None], rows[..., 4:], np.nan)
        self._link_pose_all[..., 3:] = np.where(self._link_valid[..., None], rows[..., :4], np.nan)

    def close(self) -> None:
        self.instances = []
        self._articulations = []
        self._links = []
        self._probes = []
        self.scene = None
