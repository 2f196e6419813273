"""Arms in a SAPIEN 3 scene: the exporter's URDF (robosuite's compiled model) loaded once per arm, CPU PhysX.

Choices (each differs from a SAPIEN / PhysX default):
- Link damping, joint friction and drives are zero, velocity caps lifted and sleeping off (the object
  backend's `override_link_defaults` / `configure_articulation`): PhysX's defaults (0.05 joint friction, 0.05 link
  damping, a sleep threshold) would add passive forces the other simulators do not have.
- Collisions: robot shapes carry the scene's robot collision groups (flexbench_sapien.scene): an arm touches
  objects but never itself or another arm.
- The Robotiq 2F-85's four-bar is closed per side by a PhysX D6 joint (`FOUR_BARS`: the inner knuckle's far end
  pinned to the inner finger; the parallelogram of the other backends' couplings), not by the fixed tendons
  SAPIEN's loader makes of `<mimic>` (undamped 1e5 N m/rad springs), which contact tore apart (3.2 rad on a fixed
  2 cm box, fingers at 2900 rad/s, pads through the box). Masses and the gripper drive are unchanged. Such an arm
  runs FOUR_BAR_SOLVER_ITERATIONS where it touches objects: at the scene's 16 its pads creep along a held handle.
- attach is a PhysX D6 joint (`scene.create_drive`) from the TCP link to the instance's target link: linear axes
  locked, rotation held by a stiff slerp drive (WELD_SLERP); detach removes the component.
- Joints are mapped by name: SAPIEN orders the Robotiq arms' active joints differently from MuJoCo.
- Reads per arm: `get_qpos`/`get_qvel`, the TCP link's pose; from the articulation's Pinocchio model the local
  Jacobian `compute_single_link_local_jacobian` (body frame [v; w], rotated into the world here) and the mass
  matrix; `compute_passive_force(gravity, Coriolis)` is the bias. Torques go in with `set_qf`.
"""

from __future__ import annotations

import time

import numpy as np

from flexbench.backends.base import SimConfig
from flexbench.backends.robot_view import RobotScene, RobotView, robot_placements
from flexbench.geometry import quat_to_matrix
from flexbench.robots import RobotDescription
from flexbench_mujoco.robot_export import export_urdf
from flexbench_sapien.scene import (
    base_pose,
    configure_articulation,
    contact_material,
    make_scene,
    override_link_defaults,
    physx,
    robot_collision_groups,
    sapien,
)

# N m/rad and N m s/rad of the attach weld's rotation drive: SAPIEN 3.0.3 locks a PhysX D6 joint's linear axes
# (a (0, 0) limit) but not its angular ones (its twist and cone limits left 0.64 deg under a 42 N pull); this
# implicit drive held 1e-4 deg (1e6: 8e-3 deg).
WELD_SLERP = (1.0e8, 1.0e4)


# The four-bar of each finger of a gripper whose linkage closes a loop, as (bar joint, coupler joint): the bar's
# child link (the Robotiq's inner knuckle) and the coupler's child link (the inner finger, pivoting on the driven
# outer knuckle) meet at the parallelogram's fourth corner, the bar's pivot plus the driven link's vector from its
# own pivot to the coupler's pivot.
FOUR_BARS = {
    "Robotiq85Gripper": (("left_inner_knuckle_joint", "left_inner_finger_joint"),
                         ("right_inner_knuckle_joint", "right_inner_finger_joint")),
}


# (position, velocity) TGS iterations of an arm whose gripper is in FOUR_BARS, in a scene where it touches objects
# (CONTACT_SOLVER_ITERATIONS otherwise). At 16/4 the UR5e's Robotiq pads creep along a held handle
# (tests/test_robotiq_hold.py: the TCP pushed 12.9 mm back, the handle 16.6 mm out in 3 s; coupling 0.001 rad;
# frictionless pads 1.1 mm), whatever the friction coefficient, pad contact/rest offsets, patch radius or PCM.
# From 32 position iterations the creep is gone (40: the handle 1.85 mm from its grasp point, the offset the grasp
# left, +0.03 mm in 3 s; the Kinova3 does not creep either). test_backend_sapien's free box moves 3.5 mm relative
# to the TCP in the first control step and <= 0.04 mm after at every count, but its world shift is mostly the
# TCP's sag under the box (10.2 mm static: J M^-1 J^T at the OSC's gains), offset by the OSC's damping of PhysX's
# joint velocity reads, which in contact are not the motion (still fingers read 4-5 rad/s): 6.0 mm at 16, 23.6 at
# 24, 11.4 at 32, 10.2 at 36, 8.1 at 38, 7.9 at 40, 8.7 at 42, 11.0 at 44, 12.7 at 64. Cost: the hold test's
# 3 s of 3 arms 1.1 -> 2.0 s.
FOUR_BAR_SOLVER_ITERATIONS = (40, 4)


def four_bar_corners(art: physx.PhysxArticulation, desc: RobotDescription) -> list[tuple[
        physx.PhysxArticulationLinkComponent, sapien.Pose, physx.PhysxArticulationLinkComponent, sapien.Pose]]:
    """Per four-bar of the gripper (FOUR_BARS): (bar link, the corner in its frame, coupler link, the corner in its
    frame), from the link poses with the gripper open (every gripper joint at 0; the arm where it is)."""
    qpos = art.get_qpos()
    names = [j.name for j in art.active_joints]
    opened = qpos.copy()
    opened[[names.index(n) for n in desc.gripper.joint_names]] = 0.0
    art.set_qpos(opened)
    joints = {j.name: j for j in art.joints}
    corners = []
    for bar_name, coupler_name in FOUR_BARS.get(desc.gripper.name, ()):
        bar, coupler = joints[bar_name], joints[coupler_name]
        driven_pivot = np.asarray(coupler.parent_link.entity_pose.p)  # the driven link's frame is its joint's
        corner = np.asarray(bar.child_link.entity_pose.p) + np.asarray(coupler.child_link.entity_pose.p) - driven_pivot
        point = sapien.Pose(corner.astype(np.float32))
        corners.append((bar.child_link, bar.child_link.entity_pose.inv() * point,
                        coupler.child_link, coupler.child_link.entity_pose.inv() * point))
    art.set_qpos(qpos)
    return corners


def close_four_bars(scene: sapien.Scene, art: physx.PhysxArticulation, desc: RobotDescription) -> None:
    """Close each four-bar of the gripper (FOUR_BARS) with a PhysX D6 joint whose linear axes are locked: the
    corner stays one point of both links, the rotation about it free."""
    for bar, bar_corner, coupler, coupler_corner in four_bar_corners(art, desc):
        pin = scene.create_drive(bar, bar_corner, coupler, coupler_corner)
        for lock in (pin.set_limit_x, pin.set_limit_y, pin.set_limit_z):
            lock(0.0, 0.0)  # a (0, 0) limit locks the axis


def load_arm(scene: sapien.Scene, desc: RobotDescription, pose: np.ndarray, contact: bool = True,
             pair_friction: float | None = None) -> physx.PhysxArticulation:
    """One fixed-root arm at base pose (x, y, z, yaw), PhysX defaults overridden, the robot collision groups; with
    `pair_friction`, every shape carries that coefficient (PhysX averages the two sides: the pair value). A gripper
    in FOUR_BARS gets its closed chain instead of the URDF's mimic tendons."""
    loader = scene.create_urdf_loader()
    loader.fix_root_link = True
    builder = loader.load_file_as_articulation_builder(str(export_urdf(desc)))
    art = builder.build(fix_root_link=True, build_mimic_joints=desc.gripper.name not in FOUR_BARS)
    art.root_pose = base_pose(pose)
    close_four_bars(scene, art, desc)
    groups = robot_collision_groups(contact)
    material = None if pair_friction is None else contact_material(pair_friction)
    for link in art.links:
        override_link_defaults(link)
        for shape in link.collision_shapes:
            shape.set_collision_groups(groups)
            if material is not None:
                shape.set_physical_material(material)
    for joint in art.active_joints:
        joint.set_drive_properties(0.0, 0.0)
        joint.friction = 0.0
    configure_articulation(art, contact)
    if contact and desc.gripper.name in FOUR_BARS:
        art.solver_position_iterations, art.solver_velocity_iterations = FOUR_BAR_SOLVER_ITERATIONS
    return art


def scene_robot_view(scene: sapien.Scene, robots: tuple, contact: bool, pair_friction: list[float],
                     weld_targets: list[physx.PhysxArticulationLinkComponent]) -> SapienRobotView | None:
    """The arms of a SceneSpec's `robots` loaded into `scene` at home (arm k's shapes carry its instance's pair
    friction `pair_friction[instance]`, and its TCP welds on attach to the target link `weld_targets[instance]`);
    None without robots."""
    placed = robot_placements(robots)
    if placed is None:
        return None
    desc, instances, poses = placed
    arts = [load_arm(scene, desc, pose, contact, pair_friction[i]) for i, pose in zip(instances, poses)]
    view = SapienRobotView(scene, arts, desc, instances, [weld_targets[i] for i in instances])
    view.reset_home()
    return view


class SapienRobotView(RobotView):
    """The arms (one articulation each) of one SAPIEN scene, joints mapped by name."""

    def __init__(self, scene: sapien.Scene, arts: list[physx.PhysxArticulation], desc: RobotDescription,
                 instances: np.ndarray, weld_targets: list[physx.PhysxArticulationLinkComponent] | None = None) -> None:
        super().__init__(desc, instances)
        self.scene, self.arts = scene, arts
        self._weld_targets = weld_targets or []  # per arm: the link its TCP welds to on attach
        self.weldable = bool(self._weld_targets)
        self._welds: list[physx.PhysxDriveComponent | None] = [None] * self.num_arms  # per arm, while attached
        names = [j.name for j in arts[0].active_joints]
        self._arm_col = np.array([names.index(n) for n in desc.arm_joint_names])
        self._grip_col = np.array([names.index(n) for n in desc.gripper.joint_names])
        self._driven_col = self._grip_col[self._driven]
        self._ndof = len(names)
        links = {link.name: k for k, link in enumerate(arts[0].links)}
        self._ee_index = links[desc.ee_link]
        self._ee_links = [art.links[self._ee_index] for art in arts]
        self._models = [art.create_pinocchio_model() for art in arts]
        self._qf = np.zeros((self.num_arms, self._ndof))
        # Per-arm simulator reads land in rows of these (the only per-arm work); the rest is batched numpy.
        n, ndof = self.num_arms, self._ndof
        self._qpos_all, self._qvel_all = np.zeros((n, ndof)), np.zeros((n, ndof))
        self._local_jac, self._full_mass = np.zeros((n, 6, ndof)), np.zeros((n, ndof, ndof))
        self._passive = np.zeros((n, ndof))
        self._mass_at = (np.arange(n)[:, None, None], self._arm_col[None, :, None], self._arm_col[None, None, :])
        self._rotation = np.zeros((3, 3))
        gripper = set(desc.gripper.links)
        self._gripper_arm = {link.entity.per_scene_id: i for i, art in enumerate(arts) for link in art.links
                             if link.name in gripper}
        self._arm_of_entity = {link.entity.per_scene_id: i for i, art in enumerate(arts) for link in art.links}
        self._robot_entities = set(self._arm_of_entity)
        self._contact_force = np.zeros((self.num_arms, 3))
        self._penetration = np.zeros((self.num_arms, 2, 2))
        self._target_entities = {link.entity.per_scene_id for link in self._weld_targets}

    def _sync(self) -> None:
        qpos, qvel, pose = self._qpos_all, self._qvel_all, self._ee_pose
        for i, (art, model, ee) in enumerate(zip(self.arts, self._models, self._ee_links)):
            qpos[i], qvel[i] = art.get_qpos(), art.get_qvel()
            link_pose = ee.entity_pose
            pose[i, :3], pose[i, 3:] = link_pose.p, link_pose.q
            self._local_jac[i] = model.compute_single_link_local_jacobian(qpos[i], self._ee_index)
            self._full_mass[i] = model.compute_generalized_mass_matrix(qpos[i])
            self._passive[i] = art.compute_passive_force(gravity=True, coriolis_and_centrifugal=True)
        np.take(qpos, self._arm_col, axis=1, out=self._q)
        np.take(qvel, self._arm_col, axis=1, out=self._qd)
        np.take(qpos, self._grip_col, axis=1, out=self._gq)
        np.take(qvel, self._grip_col, axis=1, out=self._gqd)
        # the link-frame Jacobian rotated into the world, [v; w] blocks at once
        rotation = quat_to_matrix(pose[:, 3:])
        local = self._local_jac[:, :, self._arm_col].reshape(self.num_arms, 2, 3, -1)
        self._jac[:] = (rotation[:, None] @ local).reshape(self._jac.shape)
        self._mass[:] = self._full_mass[self._mass_at]
        np.take(self._passive, self._arm_col, axis=1, out=self._bias)
        np.einsum("nij,nj->ni", self._jac, self._qd, out=self._ee_twist)

    def _actuate(self, arm_tau: np.ndarray, gripper_tau: np.ndarray) -> None:
        self._qf[:, self._arm_col] = arm_tau
        self._qf[:, self._driven_col] = gripper_tau
        for art, qf in zip(self.arts, self._qf):
            art.set_qf(qf)

    def _set_state(self, arms: np.ndarray, q: np.ndarray, qd: np.ndarray, gripper_q: np.ndarray) -> None:
        for k, arm in enumerate(arms.tolist()):
            art = self.arts[arm]
            qpos, qvel = art.get_qpos(), np.zeros(self._ndof, dtype=np.float32)
            qpos[self._arm_col], qpos[self._grip_col] = q[k], gripper_q[k]
            qvel[self._arm_col] = qd[k]
            art.set_qpos(qpos)
            art.set_qvel(qvel)

    def _attach(self, arms: np.ndarray) -> None:
        for arm in arms.tolist():
            hand, link = self._ee_links[arm], self._weld_targets[arm]
            weld = self.scene.create_drive(hand, sapien.Pose(), link, link.entity_pose.inv() * hand.entity_pose)
            for lock in (weld.set_limit_x, weld.set_limit_y, weld.set_limit_z):
                lock(0.0, 0.0)  # a (0, 0) limit locks the axis
            weld.set_drive_property_slerp(*WELD_SLERP)
            self._welds[arm] = weld

    def _detach(self, arms: np.ndarray) -> None:
        for arm in arms.tolist():
            weld, self._welds[arm] = self._welds[arm], None
            weld.entity.remove_component(weld)

    def finger_contact_forces(self) -> np.ndarray:
        self._contact_force.fill(0.0)
        dt = self.scene.timestep
        for contact in self.scene.get_contacts():
            a, b = (body.entity.per_scene_id for body in contact.bodies)
            for body, other, sign in ((a, b, 1.0), (b, a, -1.0)):
                arm = self._gripper_arm.get(body)
                if arm is not None and other not in self._robot_entities:
                    # point.impulse acts on bodies[0] over the last step
                    impulse = sum((np.asarray(p.impulse, dtype=np.float64) for p in contact.points), np.zeros(3))
                    self._contact_force[arm] += sign * impulse / dt
        return self._contact_force

    def object_penetration(self) -> np.ndarray:
        # PhysX finds contacts only in a step: the system's state is packed, stepped once, its contacts read
        # (separation < 0: penetration) and the state unpacked again
        depth, system = self._penetration, self.scene.physx_system
        depth.fill(0.0)
        state = system.pack()
        self.scene.step()
        for contact in self.scene.get_contacts():
            a, b = (body.entity.per_scene_id for body in contact.bodies)
            for body, other in ((a, b), (b, a)):
                arm = self._arm_of_entity.get(body)
                if arm is not None and other not in self._robot_entities:
                    at = (arm, int(body in self._gripper_arm), int(other not in self._target_entities))
                    depth[at] = max([depth[at]] + [-float(p.separation) for p in contact.points])
        system.unpack(state)
        return depth


class SapienRobotScene(RobotScene):
    """N arms of one robot in one CPU PhysX scene (the SimConfig's timestep and gravity), nothing else."""

    def __init__(self, desc: RobotDescription, poses: np.ndarray, config: SimConfig) -> None:
        super().__init__(config)
        self.scene = make_scene(config)
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4)
        arts = [load_arm(self.scene, desc, pose) for pose in poses]
        self.robots = SapienRobotView(self.scene, arts, desc, np.arange(len(arts)))
        self.robots.reset_home()

    def _end_substep(self) -> None:
        self.scene.step()

    def close(self) -> None:
        self.scene = None


def bare_control_rate(view: SapienRobotView, steps: int, substeps: int) -> float:
    """Control steps/s of SAPIEN alone on the same scene: the arms' current bias forces as fixed joint forces
    (set_qf holds them), scene.step x substeps and a joint-state read per control step."""
    for art, bias in zip(view.arts, view.bias_forces()):
        qf = np.zeros(view._ndof, dtype=np.float32)
        qf[view._arm_col] = bias
        art.set_qf(qf)
    start = time.perf_counter()
    for _ in range(steps):
        for _k in range(substeps):
            view.scene.step()
        for art in view.arts:
            art.get_qpos()
    return steps / (time.perf_counter() - start)
