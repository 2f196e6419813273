"""The MuJoCo backend: N articulated-object instances in one MjModel, driven by generalized joint forces.

A world force F held at a world point p for a control step is, for a welded base, the constant generalized force
tau = F . dp/dq on the target joint: F . a (prismatic) or ((p - o) x F) . a (revolute), with a the joint axis and
o a point on it, both in the world (what mj_applyFT would compute). It is written into qfrc_applied once per
control step and cleared after it. The axes and anchors are constant for a welded base: they are read from
MuJoCo (xaxis, xanchor) once after build and after every base-pose change. A full or native scene whose free
other joints include one above a target link (its axis then moves, and that joint feels the force too) applies
the force as a body wrench instead: xfrc_applied of the target body holds F and (p - c) x F about its centre of
mass c, recomputed every substep between mj_step1 and mj_step2 (the point stays where it was held, the body
moves), which is what mj_applyFT would give; its rows are cleared after the step. Poses in MjData are stale after mj_step (they lag one substep), so each step ends
with mj_kinematics, cheap next to the substeps. With `on_substep`, each substep is mj_step1 (kinematics, inertia,
bias of the current state), the callback, mj_step2 (forces and integration). With robots, a step ends with
mj_step1 (the robot reads current; it runs the kinematics too), and the next step's first substep reuses it
while the joint state, the active equalities and the model are unchanged.

Contact forces on the target links are MuJoCo's cfrc_ext (mj_rnePostConstraint), computed when first read after
a step. set_physics scales the moving subtree's masses and inertias, writes dof damping/frictionloss and the
object geoms' friction, re-derives the limit's solref from the new inertia, and re-runs mj_setConst (the
constraint regularisation depends on the masses), keeping the simulation state.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Sequence

import mujoco
import numpy as np

from flexbench.backends.articulation import free_joint_above_target
from flexbench.backends.base import Backend, BackendError, BareRun, SimConfig, SubstepCallback, point_velocity_map
from flexbench.backends.scene import PhysicsReport, SceneSpec
from flexbench.geometry import skew, transform_points, yaw_quat
from flexbench.objects.model import ArticulatedObject
from flexbench_mujoco.robot import scene_robot_view
from flexbench_mujoco.scene import SceneIndex, build_model, limit_solref


class MujocoBackend(Backend):
    """flexbench on MuJoCo 3.9 (see flexbench_mujoco.scene for the model's construction choices)."""

    name = "mujoco"
    renderer = "flexbench_mujoco.render:MujocoRenderer"
    robot_scene = "flexbench_mujoco.robot:MujocoRobotScene"  # arms only: flexbench.robots.check
    MODES = ("reduced", "full", "native")

    def __init__(self, config: SimConfig | None = None) -> None:
        super().__init__(config)
        self.model: mujoco.MjModel | None = None
        self.data: mujoco.MjData | None = None
        self.index: SceneIndex | None = None

    @staticmethod
    def simulator_version() -> str:
        return f"mujoco {mujoco.__version__}"

    @classmethod
    def bare_run(cls, objects: Sequence[ArticulatedObject], poses: np.ndarray, n_steps: int, force: np.ndarray,
                 config: SimConfig | None = None) -> BareRun:
        """The leanest loop on the same MjModel: copy a generalized force into qfrc_applied, mj_step `substeps`
        times, read every target joint position and velocity and the moving bodies' poses (after mj_kinematics:
        they are stale after mj_step), what the flexbench step path returns. The generalized force is the world
        `force` held at each instance's first handle point, converted once by mj_applyFT before the timed loop."""
        config = config or SimConfig()
        model, index = build_model(SceneSpec.reduced(objects, poses), config)
        data = mujoco.MjData(model)
        data.qpos[index.qpos_adr] = [sm.lower for sm in index.sim_models]
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)  # mj_applyFT's Jacobian needs subtree COMs
        link_poses = np.concatenate([data.xpos[index.moving_body], data.xquat[index.moving_body]], axis=1)
        points = transform_points(link_poses, np.array([obj.handle_points[0] for obj in objects]))
        forces = np.broadcast_to(np.asarray(force, dtype=np.float64), (len(objects), 3))
        qfrc = np.zeros(model.nv)
        for body, f, p in zip(index.moving_body, forces, points):
            mujoco.mj_applyFT(model, data, f, np.zeros(3), p, int(body), qfrc)
        q, qd = np.empty((n_steps, len(objects))), np.empty(len(objects))
        xpos, xquat = np.empty((len(objects), 3)), np.empty((len(objects), 4))
        start = time.perf_counter()
        for t in range(n_steps):
            data.qfrc_applied[:] = qfrc
            mujoco.mj_step(model, data, nstep=config.substeps)
            mujoco.mj_kinematics(model, data)
            np.take(data.qpos, index.qpos_adr, out=q[t])
            np.take(data.qvel, index.dof_adr, out=qd)
            np.take(data.xpos, index.moving_body, axis=0, out=xpos)
            np.take(data.xquat, index.moving_body, axis=0, out=xquat)
        return BareRun(n_steps / (time.perf_counter() - start), q)

    def _build_scene(self, spec: SceneSpec) -> None:
        self.model, self.index = build_model(spec, self.config)
        self.data = mujoco.MjData(self.model)
        self.robots = scene_robot_view(self.model, self.data, spec.robots)
        n, idx, d = self.num_instances, self.index, self.data
        self._revolute = np.array([sm.joint_type == "revolute" for sm in idx.sim_models])
        # The step path: views into MjData where the layout is regular (reduced scenes), index arrays otherwise.
        self._qpos_at, self._dof_at = idx.slice("qpos_adr"), idx.slice("dof_adr")
        self._body_at = idx.slice("moving_body")
        self._regular = all(isinstance(at, slice) for at in (self._qpos_at, self._dof_at, self._body_at))
        if self._regular:
            self._qpos, self._qvel = d.qpos[self._qpos_at], d.qvel[self._dof_at]
            self._qfrc = d.qfrc_applied[self._dof_at]
            self._xpos, self._xquat = d.xpos[self._body_at], d.xquat[self._body_at]
        else:
            self._qfrc = np.zeros(n)
        self._q, self._qd, self._pose = np.zeros(n), np.zeros(n), np.zeros((n, 7))
        self._pose_pos, self._pose_quat = self._pose[:, :3], self._pose[:, 3:]
        self._points = np.ones((n, 4))
        self._wrench = spec.mode != "reduced" and any(free_joint_above_target(obj, spec.other_joints)
                                                      for obj in spec.object_list)
        self._pushing = False  # a wrench scene holds a nonzero force this step
        self._arm_cross, self._moment = np.zeros((n, 3, 3)), np.zeros((n, 3))  # [F]x and p x F of the held force
        self._com, self._torque = np.zeros((n, 3)), np.zeros((n, 3))
        self._contact_stale = True
        # What the last mj_step1 ran on (joint state, active equalities; model edits clear _step1_valid): a step
        # whose state is still that one skips its first substep's mj_step1, the previous step's last call.
        self._step1_qpos, self._step1_qvel = np.zeros(self.model.nq), np.zeros(self.model.nv)
        self._step1_eq, self._step1_valid = np.zeros(self.model.neq, dtype=d.eq_active.dtype), False
        for body, probe in zip(idx.probe_body, spec.probes):
            d.xfrc_applied[body, :3] = probe.force
        d.qpos[idx.qpos_adr] = [sm.lower for sm in idx.sim_models]
        free = idx.joint_qpos >= 0  # the other joints left free start at their lower limits, as the views expect
        d.qpos[idx.joint_qpos[free]] = idx.joint_lock[free]
        self._refresh_axes()

    def _refresh_axes(self) -> None:
        """Recompute the world axes/anchors (constant while the bases stay put) and every read."""
        mujoco.mj_kinematics(self.model, self.data)
        axis = self.data.xaxis[self.index.joint]
        anchor = self.data.xanchor[self.index.joint]
        # tau = F . (J @ [p, 1]) with J = [skew(w) | b]: J [p, 1] = w x p + b = dp/dq.
        w, b = point_velocity_map(axis, anchor, self._revolute)
        self._jac = np.zeros((self.num_instances, 3, 4))
        self._jac[:, :, :3] = skew(w)
        self._jac[:, :, 3] = b
        self._read()

    def _read(self) -> None:
        """Copy joint state and target-link poses of the current MjData into the read buffers."""
        d, idx = self.data, self.index
        if self._regular:
            np.copyto(self._q, self._qpos)
            np.copyto(self._qd, self._qvel)
            np.copyto(self._pose_pos, self._xpos)
            np.copyto(self._pose_quat, self._xquat)
        else:
            np.take(d.qpos, idx.qpos_adr, out=self._q)
            np.take(d.qvel, idx.dof_adr, out=self._qd)
            np.take(d.xpos, idx.moving_body, axis=0, out=self._pose_pos, mode="clip")  # clip: no buffered copy
            np.take(d.xquat, idx.moving_body, axis=0, out=self._pose_quat, mode="clip")
        if len(idx.probe_body):
            self._probe_pose[:, :3] = d.xpos[idx.probe_body]
            self._probe_pose[:, 3:] = d.xquat[idx.probe_body]
        self._contact_stale = True

    def _set_base_poses(self, ids: np.ndarray, poses: np.ndarray) -> None:
        bodies = self.index.root_body[ids]
        self._step1_valid = False
        self.model.body_pos[bodies] = poses[:, :3]
        self.model.body_quat[bodies] = yaw_quat(poses[:, 3])
        self._refresh_axes()

    def _set_joint_state(self, ids: np.ndarray, q: np.ndarray, qd: np.ndarray) -> None:
        self.data.qpos[self.index.qpos_adr[ids]] = q
        self.data.qvel[self.index.dof_adr[ids]] = qd
        self.data.qacc_warmstart[:] = 0.0
        mujoco.mj_kinematics(self.model, self.data)
        self._read()

    def _apply_force(self, forces: np.ndarray, points: np.ndarray) -> None:
        if self._wrench:
            self._hold_wrench(forces, points)
            return
        self._points[:, :3] = points
        np.einsum("ni,nij,nj->n", forces, self._jac, self._points, out=self._qfrc)
        if not self._regular:
            self.data.qfrc_applied[self.index.dof_adr] = self._qfrc

    def _hold_wrench(self, forces: np.ndarray, points: np.ndarray) -> None:
        """Hold F at p as the target bodies' xfrc_applied: the force now, the torque (p - c) x F = [F]x c + p x F
        about each body's centre of mass c every substep (_set_wrench_torque)."""
        self._pushing = bool(forces.any())
        if self._pushing:
            self.data.xfrc_applied[self.index.moving_body, :3] = forces
            self._arm_cross[:] = skew(forces)
            np.einsum("nij,nj->ni", self._arm_cross, points, out=self._moment)
            np.negative(self._moment, out=self._moment)

    def _set_wrench_torque(self) -> None:
        """The held force's torque about each target body's current centre of mass (xipos, after mj_step1)."""
        np.take(self.data.xipos, self.index.moving_body, axis=0, out=self._com)
        np.einsum("nij,nj->ni", self._arm_cross, self._com, out=self._torque)
        self._torque += self._moment
        self.data.xfrc_applied[self.index.moving_body, 3:] = self._torque

    def step(self, on_substep: SubstepCallback | None = None) -> None:
        if self.data is None:
            raise BackendError("step() called before build()")
        m, d = self.model, self.data
        if on_substep is None and self.robots is None and not self._pushing:
            mujoco.mj_step(m, d, nstep=self.config.substeps)
        else:
            for k in range(self.config.substeps):
                if k or not self._step1_current():
                    mujoco.mj_step1(m, d)
                self._control_substep(k, on_substep)
                if self._pushing:
                    self._set_wrench_torque()
                mujoco.mj_step2(m, d)
            if self.robots is not None:
                self._update_contact_forces()  # before mj_step1 rebuilds the constraints the solver's forces are for
                mujoco.mj_step1(m, d)  # the robot reads (J, M, bias) current after the step
                self._mark_step1()
                self.robots.sync()
        if self._pushing:
            d.xfrc_applied[self.index.moving_body] = 0.0
            self._pushing = False
        elif self._regular:
            self._qfrc.fill(0.0)
        else:
            d.qfrc_applied[self.index.dof_adr] = 0.0
        if self.robots is None:  # with robots, the last mj_step1 ran the kinematics of the current state
            mujoco.mj_kinematics(m, d)
        self._read()
        self._contact_stale = self.robots is None

    def _mark_step1(self) -> None:
        """Remember the state mj_step1 has just run on."""
        d = self.data
        np.copyto(self._step1_qpos, d.qpos)
        np.copyto(self._step1_qvel, d.qvel)
        np.copyto(self._step1_eq, d.eq_active)
        self._step1_valid = True

    def _step1_current(self) -> bool:
        """Whether the last mj_step1 ran on the current state and model (nothing has changed them since)."""
        d = self.data
        return (self._step1_valid and np.array_equal(d.qpos, self._step1_qpos)
                and np.array_equal(d.qvel, self._step1_qvel) and np.array_equal(d.eq_active, self._step1_eq))

    # ---- whole-object reads ---------------------------------------------------------------------------------
    def contact_forces(self) -> np.ndarray:
        if self._contact_stale:
            self._update_contact_forces()
        return self._contact

    def _update_contact_forces(self) -> None:
        """The constraint forces of the last substep on the target links (cfrc_ext), when contact is on."""
        if self.spec.contact_enabled:
            mujoco.mj_rnePostConstraint(self.model, self.data)
            self._contact[:] = self.data.cfrc_ext[self.index.moving_body, 3:]
        self._contact_stale = False

    def _refresh_object_views(self) -> None:
        if self.spec.mode == "reduced":
            super()._refresh_object_views()
            return
        d, idx = self.data, self.index
        locked = idx.joint_qpos < 0
        self._joint_q_all[:] = np.where(locked, idx.joint_lock, d.qpos[np.maximum(idx.joint_qpos, 0)])
        self._joint_qd_all[:] = np.where(locked, np.where(np.isnan(idx.joint_lock), np.nan, 0.0),
                                         d.qvel[np.maximum(idx.joint_dof, 0)])
        bodies = np.maximum(idx.link_body, 0)
        self._link_pose_all[..., :3] = d.xpos[bodies]
        self._link_pose_all[..., 3:] = d.xquat[bodies]
        self._link_pose_all[idx.link_body < 0] = np.nan

    # ---- physics between episodes ---------------------------------------------------------------------------
    def _set_physics(self, ids: np.ndarray, moving_mass: np.ndarray | None, damping: np.ndarray | None,
                     joint_friction: np.ndarray | None, contact_friction: np.ndarray | None) -> None:
        m, idx = self.model, self.index
        self._step1_valid = False
        for k, i in enumerate(ids.tolist()):
            sm, dof = idx.sim_models[i], idx.dof_adr[i]
            if moving_mass is not None:
                bodies = idx.moving_bodies[i]
                scale = float(moving_mass[k]) / float(m.body_mass[bodies].sum())
                m.body_mass[bodies] *= scale
                m.body_inertia[bodies] *= scale
                inertial = sm.moving_inertial
                sm = dataclasses.replace(sm, moving_inertial=dataclasses.replace(
                    inertial, mass=inertial.mass * scale, inertia=inertial.inertia * scale))
            if damping is not None:
                m.dof_damping[dof] = float(damping[k])
                sm = dataclasses.replace(sm, damping=float(damping[k]))
            if joint_friction is not None:
                m.dof_frictionloss[dof] = float(joint_friction[k])
                sm = dataclasses.replace(sm, joint_friction=float(joint_friction[k]))
            if contact_friction is not None:
                m.geom_friction[idx.object_geoms[i], 0] = float(contact_friction[k])
                sm = dataclasses.replace(sm, contact_friction=float(contact_friction[k]))
            if self.spec.mode != "native":
                m.jnt_solref[idx.joint[i]] = limit_solref(sm, self.config.timestep)
            idx.sim_models[i] = sm
        if moving_mass is not None:
            self._set_const()

    def _set_const(self) -> None:
        """mj_setConst (derived mass quantities) without losing the simulation state it overwrites."""
        m, d = self.model, self.data
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        state = np.empty(mujoco.mj_stateSize(m, spec))
        mujoco.mj_getState(m, d, state, spec)
        mujoco.mj_setConst(m, d)
        mujoco.mj_setState(m, d, state, spec)
        mujoco.mj_kinematics(m, d)
        self._read()

    def _physics_report(self) -> list[PhysicsReport]:
        m, d, idx = self.model, self.data, self.index
        mujoco.mj_forward(m, d)
        inertia = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, inertia, d.qM)
        reports = []
        for i, obj in enumerate(self.objects):
            joint, dof = int(idx.joint[i]), int(idx.dof_adr[i])
            if m.jnt_limited[joint]:
                (timeconst, dampratio), solimp = m.jnt_solref[joint], m.jnt_solimp[joint]
                limit = (f"soft constraint: solref timeconst {timeconst:.4g} s, dampratio {dampratio:.3g}; "
                         f"solimp {solimp[0]:.3g}..{solimp[1]:.3g}")
            else:
                limit = "none (unlimited joint)"
            target_geoms = np.flatnonzero(m.geom_bodyid == idx.moving_body[i])
            reports.append(PhysicsReport(
                instance=i, object=obj.name, joint_type=obj.joint_type,
                effective_inertia=float(inertia[dof, dof]), damping=float(m.dof_damping[dof]),
                joint_friction=float(m.dof_frictionloss[dof]),
                contact_friction=float(m.geom_friction[target_geoms, 0].max()) if target_geoms.size else float("nan"),
                limit=limit,
            ))
        return reports

    def close(self) -> None:
        self.model = self.data = None
