"""Arms in a MuJoCo scene: robosuite's robot MJCF attached N times into one MjSpec, read and driven in a batch.

Each arm i is `robot_spec` (robosuite's model, actuators removed, passive joint terms zero) attached under the
prefix `arm{i}/` at its base pose. Robot collision geoms get the scene's robot bits (flexbench_mujoco.scene:
contype = the object bit, conaffinity = the robot bit), so they touch objects but never the robot itself or
another arm. The Robotiq 2F-85's linkage is the exporter's joint coupling (flexbench_mujoco.robot_export).
In a scene with objects each arm has an inactive weld equality `arm{i}/weld` (TCP body to its instance's target
link, compiled by flexbench_mujoco.scene); attach writes the current relative pose into its eq_data and activates it.

Step path (per substep): `mj_step1` (kinematics, inertia, bias), `sync` reads, for all N arms at once, J (from
the hinge axes and anchors `mj_kinematics` left in `xaxis` / `xanchor`: column j is [a_j x (p - anchor_j); a_j],
what `mj_jacBody` returns at the TCP body, without a call per arm), the arm block of the inertia (one gather from
the sparse `qM`, which includes armature, zero here, instead of expanding the nv x nv matrix with `mj_fullM`) and
`qfrc_bias`; the controller runs; torques go into `qfrc_applied`; `mj_step2` integrates.
"""

from __future__ import annotations

import time
from typing import Sequence

import mujoco
import numpy as np

from flexbench.backends.base import Backend, SimConfig
from flexbench.backends.errors import BackendError
from flexbench.backends.robot_view import RobotScene, RobotView, robot_placements
from flexbench.geometry import pose_in_frame, yaw_quat
from flexbench.robots import RobotDescription
from flexbench_mujoco.robot_export import mjcf_name, robot_spec

# The scene's declared collision bits (flexbench_mujoco.scene derives its object / probe bits the same way).
OBJECT_BIT = 1 << Backend.OBJECT_COLLISION_GROUP
ROBOT_BIT = 1 << Backend.ROBOT_COLLISION_GROUP


def arm_prefix(i: int) -> str:
    return f"arm{i}/"


def attach_robots(spec: mujoco.MjSpec, desc: RobotDescription, poses: np.ndarray) -> list[str]:
    """Attach one arm per base pose (x, y, z, yaw) to the world of `spec`; returns the arms' name prefixes."""
    child = robot_spec(desc)
    for geom in child.geoms:
        if geom.contype or geom.conaffinity:
            geom.contype, geom.conaffinity = OBJECT_BIT, ROBOT_BIT
    prefixes = []
    for i, pose in enumerate(np.asarray(poses, dtype=np.float64).reshape(-1, 4)):
        frame = spec.worldbody.add_frame(pos=pose[:3].tolist(), quat=yaw_quat(pose[3]).tolist())
        spec.attach(child.copy(), prefix=arm_prefix(i), frame=frame)
        prefixes.append(arm_prefix(i))
    return prefixes


def weld_name(k: int) -> str:
    """The equality that welds arm k's TCP to its instance's target link (off until `attach`)."""
    return f"{arm_prefix(k)}weld"


def attach_scene_robots(spec: mujoco.MjSpec, robots: tuple) -> None:
    """Attach the arms of a SceneSpec's `robots` (arm k under prefix arm{k}/) into a scene's MjSpec."""
    placed = robot_placements(robots)
    if placed is not None:
        attach_robots(spec, placed[0], placed[2])


def scene_robot_view(model: mujoco.MjModel, data: mujoco.MjData, robots: tuple) -> MujocoRobotView | None:
    """The RobotView of the arms `attach_scene_robots` added, at their home configuration; None without robots."""
    placed = robot_placements(robots)
    if placed is None:
        return None
    desc, instances, _ = placed
    view = MujocoRobotView(model, data, desc, [arm_prefix(k) for k in range(len(instances))], instances)
    view.reset_home()
    return view


def sparse_mass_addresses(model: mujoco.MjModel, dofs: np.ndarray) -> np.ndarray:
    """Indices into `qM` of the inertia entries (i, j) for i, j in each row of `dofs` (N, k) -> (N, k, k).
    MuJoCo stores row i's entries for i and its ancestor dofs from `dof_Madr[i]` on, nearest first, so (i, j),
    j an ancestor of i, sits at dof_Madr[i] + the number of parent steps from i to j (symmetric)."""

    def address(i: int, j: int) -> int:
        row, ancestor = max(i, j), min(i, j)
        adr, dof = int(model.dof_Madr[row]), row
        while dof != ancestor:
            dof = int(model.dof_parentid[dof])
            adr += 1
            if dof < 0:
                raise BackendError(f"dofs {i} and {j} are not on one kinematic chain: no entry in qM")
        return adr

    return np.array([[[address(i, j) for j in row] for i in row] for row in np.asarray(dofs).tolist()], dtype=np.int64)


class MujocoRobotView(RobotView):
    """The arms of one MjModel, by name: `prefix + robosuite name` for every joint and the TCP body."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, desc: RobotDescription, prefixes: Sequence[str],
                 instances: np.ndarray) -> None:
        super().__init__(desc, instances)
        self.model, self.data = model, data

        def joints(names: Sequence[str]) -> list[list]:
            return [[model.joint(p + mjcf_name(desc, n)) for n in names] for p in prefixes]

        arm, grip = joints(desc.arm_joint_names), joints(desc.gripper.joint_names)
        self._arm_qadr = np.array([[int(j.qposadr[0]) for j in row] for row in arm])
        self._arm_dadr = np.array([[int(j.dofadr[0]) for j in row] for row in arm])
        self._grip_qadr = np.array([[int(j.qposadr[0]) for j in row] for row in grip])
        self._grip_dadr = np.array([[int(j.dofadr[0]) for j in row] for row in grip])
        self._driven_dadr = self._grip_dadr[:, self._driven]
        # Arm and gripper joints side by side in one buffer per quantity (the reads are views of it), so that each
        # substep gathers positions and velocities with one take each.
        self._joint_qadr = np.concatenate([self._arm_qadr, self._grip_qadr], axis=1)
        self._joint_dadr = np.concatenate([self._arm_dadr, self._grip_dadr], axis=1)
        dof = desc.dof
        self._joint_q, self._joint_qd = np.zeros(self._joint_qadr.shape), np.zeros(self._joint_dadr.shape)
        self._q, self._gq = self._joint_q[:, :dof], self._joint_q[:, dof:]
        self._qd, self._gqd = self._joint_qd[:, :dof], self._joint_qd[:, dof:]
        self._ee_body = np.array([model.body(p + mjcf_name(desc, desc.ee_link)).id for p in prefixes])
        self._mass_adr = sparse_mass_addresses(model, self._arm_dadr)
        arm_joint_ids = np.array([[j.id for j in row] for row in arm])
        not_hinge = [j.name for row in arm for j in row if model.jnt_type[j.id] != mujoco.mjtJoint.mjJNT_HINGE]
        if not_hinge:
            raise BackendError(f"{desc.name}: arm joints {not_hinge} are not hinges; the batched Jacobian "
                               "(axis x lever arm) covers revolute arm joints only")
        # Flat indices into xaxis / xanchor / xpos, laid out (arm, pair, component k, joint): the two products of
        # (a x r)_k = a_{k+1} r_{k+2} - a_{k+2} r_{k+1}, r = TCP - anchor, gathered in place, one subtraction apart.
        cyclic = np.array([[1, 2, 0], [2, 0, 1]])[None, :, :, None]
        joints = 3 * arm_joint_ids[:, None, None, :]
        self._axis_pairs_at, self._anchor_pairs_at = joints + cyclic, joints + cyclic[:, ::-1]
        tcp_pairs_at = 3 * self._ee_body[:, None, None, None] + cyclic[:, ::-1]
        self._tcp_pairs_at = np.broadcast_to(tcp_pairs_at, self._axis_pairs_at.shape).copy()  # no broadcast per substep
        self._axis_at = 3 * arm_joint_ids[:, None, :] + np.arange(3)[None, :, None]
        self._axis_pairs, self._lever_pairs = np.zeros(self._axis_pairs_at.shape), np.zeros(self._axis_pairs_at.shape)
        self._tcp_pairs = np.zeros(self._tcp_pairs_at.shape)
        self._ee_position_at = 3 * self._ee_body[:, None] + np.arange(3)
        self._ee_quat_at = 4 * self._ee_body[:, None] + np.arange(4)
        # MjData's arrays viewed once (MjData owns their memory for its lifetime), flat where gathered by flat index.
        self._qpos, self._qvel, self._qM, self._qfrc_bias = data.qpos, data.qvel, data.qM, data.qfrc_bias
        self._qfrc_applied = data.qfrc_applied
        self._xpos, self._xquat, self._xaxis, self._xanchor = (
            a.reshape(-1) for a in (data.xpos, data.xquat, data.xaxis, data.xanchor))
        self._twist_column = self._ee_twist.reshape(self.num_arms, 6, 1)
        self._qd_column = self._qd.reshape(self.num_arms, -1, 1)
        # The bodies of each arm's gripper (for finger contact forces) and of every arm (to tell robot from world).
        from flexbench_mujoco.scene import subtrees  # here: flexbench_mujoco.scene imports this module

        gripper_roots = [model.body(p + mjcf_name(desc, desc.gripper.root_link)).id for p in prefixes]
        arm_roots = [model.body(p + mjcf_name(desc, desc.root_link)).id for p in prefixes]
        self._gripper_arm = {int(b): i for i, bodies in enumerate(subtrees(model, np.array(gripper_roots))) for b in bodies}
        arms = subtrees(model, np.array(arm_roots))
        self._arm_of_body = {int(b): i for i, bodies in enumerate(arms) for b in bodies}
        self._robot_bodies = set(self._arm_of_body)
        self._penetration = np.zeros((self.num_arms, 2, 2))
        self._contact_force = np.zeros((self.num_arms, 3))
        self._wrench = np.zeros(6)
        # The welds flexbench_mujoco.scene compiled into a scene with objects (inactive until attach).
        self._weld = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_EQUALITY, weld_name(k))
                               for k in range(self.num_arms)], dtype=np.int64)
        self.weldable = bool(len(self._weld)) and bool((self._weld >= 0).all())
        self._target_body = {int(model.eq_obj2id[w]) for w in self._weld} if self.weldable else set()

    def _sync(self) -> None:
        # mode="clip": the indices are valid by construction (no bounds check, no buffered copy into a contiguous out)
        qpos, qvel, axis = self._qpos, self._qvel, self._xaxis
        qpos.take(self._joint_qadr, out=self._joint_q, mode="clip")
        qvel.take(self._joint_dadr, out=self._joint_qd, mode="clip")
        self._xpos.take(self._ee_position_at, out=self._ee_pose[:, :3], mode="clip")
        self._xquat.take(self._ee_quat_at, out=self._ee_pose[:, 3:], mode="clip")
        axis.take(self._axis_pairs_at, out=self._axis_pairs, mode="clip")
        self._xpos.take(self._tcp_pairs_at, out=self._tcp_pairs, mode="clip")
        self._xanchor.take(self._anchor_pairs_at, out=self._lever_pairs, mode="clip")
        np.subtract(self._tcp_pairs, self._lever_pairs, out=self._lever_pairs)
        np.multiply(self._axis_pairs, self._lever_pairs, out=self._lever_pairs)
        np.subtract(self._lever_pairs[:, 0], self._lever_pairs[:, 1], out=self._jac[:, :3])
        axis.take(self._axis_at, out=self._jac[:, 3:], mode="clip")
        self._qM.take(self._mass_adr, out=self._mass, mode="clip")
        self._qfrc_bias.take(self._arm_dadr, out=self._bias, mode="clip")
        np.matmul(self._jac, self._qd_column, out=self._twist_column)

    def _actuate(self, arm_tau: np.ndarray, gripper_tau: np.ndarray) -> None:
        self._qfrc_applied.put(self._arm_dadr, arm_tau, mode="clip")
        self._qfrc_applied.put(self._driven_dadr, gripper_tau, mode="clip")

    def _set_state(self, arms: np.ndarray, q: np.ndarray, qd: np.ndarray, gripper_q: np.ndarray) -> None:
        d = self.data
        d.qpos[self._arm_qadr[arms]] = q
        d.qvel[self._arm_dadr[arms]] = qd
        d.qpos[self._grip_qadr[arms]] = gripper_q
        d.qvel[self._grip_dadr[arms]] = 0.0
        d.qacc_warmstart[:] = 0.0
        mujoco.mj_forward(self.model, d)

    def _attach(self, arms: np.ndarray) -> None:
        # weld eq_data: anchor (3, on body2, zero: its origin), body2's pose in body1's frame (pos, quat), torquescale
        m, d, eq = self.model, self.data, self._weld[arms]
        hand, link = m.eq_obj1id[eq], m.eq_obj2id[eq]
        frames = np.concatenate([d.xpos[hand], d.xquat[hand]], axis=1)
        m.eq_data[eq, :3] = 0.0
        m.eq_data[eq, 3:10] = pose_in_frame(frames, np.concatenate([d.xpos[link], d.xquat[link]], axis=1))
        m.eq_data[eq, 10] = 1.0
        d.eq_active[eq] = 1

    def _detach(self, arms: np.ndarray) -> None:
        self.data.eq_active[self._weld[arms]] = 0

    def finger_contact_forces(self) -> np.ndarray:
        m, d = self.model, self.data
        self._contact_force.fill(0.0)
        for c in range(d.ncon):
            contact = d.contact[c]
            b1, b2 = int(m.geom_bodyid[contact.geom[0]]), int(m.geom_bodyid[contact.geom[1]])
            for body, other, sign in ((b1, b2, -1.0), (b2, b1, 1.0)):
                arm = self._gripper_arm.get(body)
                if arm is not None and other not in self._robot_bodies:
                    # mj_contactForce is in the contact frame and acts on geom[1] from geom[0].
                    mujoco.mj_contactForce(m, d, c, self._wrench)
                    self._contact_force[arm] += sign * (contact.frame.reshape(3, 3).T @ self._wrench[:3])
        return self._contact_force

    def object_penetration(self) -> np.ndarray:
        # mj_fwdPosition's collision pass lists every contact of the state as it is (dist < 0: penetration; geom
        # margins are 0, so nothing farther is listed); qpos and qvel are untouched
        m, d, depth = self.model, self.data, self._penetration
        mujoco.mj_fwdPosition(m, d)
        depth.fill(0.0)
        for c in range(d.ncon):
            contact = d.contact[c]
            b1, b2 = int(m.geom_bodyid[contact.geom[0]]), int(m.geom_bodyid[contact.geom[1]])
            for body, other in ((b1, b2), (b2, b1)):
                arm = self._arm_of_body.get(body)
                if arm is not None and other not in self._robot_bodies:
                    at = (arm, int(body in self._gripper_arm), int(other not in self._target_body))
                    depth[at] = max(depth[at], -float(contact.dist))
        return depth


class MujocoRobotScene(RobotScene):
    """N arms of one robot in one MjModel (implicitfast, the SimConfig's timestep and gravity), nothing else."""

    def __init__(self, desc: RobotDescription, poses: np.ndarray, config: SimConfig) -> None:
        super().__init__(config)
        spec = mujoco.MjSpec()
        spec.option.timestep = config.timestep
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
        spec.option.gravity = list(config.gravity_vector)
        prefixes = attach_robots(spec, desc, poses)
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self.robots = MujocoRobotView(self.model, self.data, desc, prefixes, np.arange(len(prefixes)))
        self.robots.reset_home()
        self._current = True  # mj_step1 has run for the current state

    def _begin_substep(self) -> None:
        if not self._current:
            mujoco.mj_step1(self.model, self.data)
        self._current = False

    def _end_substep(self) -> None:
        mujoco.mj_step2(self.model, self.data)

    def _after_step(self) -> None:
        mujoco.mj_step1(self.model, self.data)
        self._current = True

    def close(self) -> None:
        self.model = self.data = None


def bare_control_rate(view: MujocoRobotView, steps: int, substeps: int) -> float:
    """Control steps/s of MuJoCo alone on the same model: the arms' current bias forces held as fixed torques,
    mj_step x substeps and a joint-state read per control step (the physical limit of the robot step path)."""
    m, d = view.model, view.data
    d.qfrc_applied[view._arm_dadr] = view.bias_forces()
    q = np.empty(view._arm_qadr.shape)
    start = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(m, d, nstep=substeps)
        np.take(d.qpos, view._arm_qadr, out=q)
    return steps / (time.perf_counter() - start)
