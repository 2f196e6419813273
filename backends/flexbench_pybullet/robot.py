"""Arms in a PyBullet client: the exporter's URDF (robosuite's compiled model) loaded once per arm.

Choices (each differs from a PyBullet default):
- `URDF_USE_INERTIA_FROM_FILE`: PyBullet otherwise recomputes inertia from the collision shapes.
- Every joint's default velocity motor is switched off (`VELOCITY_CONTROL`, force 0) and torques are applied
  with `TORQUE_CONTROL`; joint damping and the multibody's linear/angular damping (0.04 by default) are 0.
- Collisions: robot links are in group `ROBOT_GROUP` with mask `OBJECT_GROUP`: they touch objects, never
  themselves or another arm.
- The Robotiq 2F-85's coupled linkage (URDF `<mimic>`, which PyBullet ignores) is one `JOINT_GEAR` constraint
  per coupled joint, relating its velocity to the driven joint's and correcting its position (GEAR_ERP); a client
  with such a gripper runs SOLVER_ITERATIONS solver iterations.
- Every gripper link's contacts carry a friction anchor (FINGER_FRICTION_ANCHOR): a contact point that stays inside
  its friction cone keeps its anchor on both bodies and its friction rows correct the tangential drift, so a held
  handle sticks between the pads (static friction) instead of creeping; the pair coefficient is unchanged.
- attach is a `JOINT_FIXED` constraint from the TCP link to the instance's target link (frames in each link's COM
  frame), maxForce WELD_MAX_FORCE; detach removes it.
- Reads per arm: `getJointStates`, `getLinkState` (URDF link frame: entries 4 and 5), `calculateJacobian` (its
  local position is in the link's inertial frame, its answer in the base frame), `calculateMassMatrix`, and
  `calculateInverseDynamics(q, qd, 0)` as the bias forces; q runs over every movable joint, fingers included.
"""

from __future__ import annotations

import time

import numpy as np

from flexbench.backends.base import SimConfig
from flexbench.backends.errors import BackendError
from flexbench.backends.robot_view import RobotScene, RobotView, robot_placements
from flexbench.robots import RobotDescription
from flexbench_mujoco.robot_export import export_urdf
from flexbench_pybullet.quiet import pybullet, quiet_c_output
from flexbench_pybullet.scene import OBJECT_GROUP, ROBOT_GROUP, set_contact_friction, yaw_quat_xyzw

GEAR_MAX_FORCE = 1.0e4  # N m: the gear constraints hold the linkage whatever the drive does
# A gear's ERP is 0 by default (velocity coupling only: the squeezed inner fingers drifted 0.22-0.25 rad onto their
# limits and stayed); with ERP 0.3, 50 solver iterations left 0.02-0.1 rad and the handle 3-4 mm out, 200 iterations
# 0.003 rad and 1.5 mm (tests/test_robotiq_hold.py)
GEAR_ERP = 0.3
SOLVER_ITERATIONS = 200  # the client's (PyBullet's default 50): the pads' 16 g links against the arm converge slowly
WELD_MAX_FORCE = 1.0e5  # N: an attach weld holds whatever the arm's motors (at most a few hundred N) pull
# changeDynamics(frictionAnchor=1) on every gripper link. Bullet's friction rows are velocity-only by default: a contact
# point's position is re-detected every step and drift already done is never corrected. The Robotiq's squeeze (~15 N a
# pad) lands on one or two of a pad's manifold points, at offset corners on the two pads, and the solver balances that
# couple with friction at the cone (|friction| / normal 0.79-0.80 at mu 0.8) while merely holding, so the probe's pull
# made the handle creep relative to the TCP: 1.2-2.1 mm and up to 3.8 deg (cabinet_s2_000, s2_002), 33 mm along the
# bar (cabinet_s2_001 at yaw -1.13), bending the drawer's line into an arc (UR5e analytic 3 trials: 7 of 39
# `wrong_joint_type`; MuJoCo <= 0.13 mm, 0.05 deg). With anchors: <= 0.56 mm, 0.66 deg (besides one transient swing
# where the UR5e's elbow straightens), no `wrong_joint_type`, 8/39 -> 15/39; the Panda stayed at 22/39. Measured
# instead: spinning friction for a 20 x 19 mm pad patch (6.7 mm) stopped the pivot, not the slide along the bar;
# contact stiffness 3e4-1e5 N/m halved the drift; enableSAT changed nothing.
FINGER_FRICTION_ANCHOR = 1


def load_arm(client: int, desc: RobotDescription, pose: np.ndarray, pair_friction: float | None = None) -> int:
    """One arm at base pose (x, y, z, yaw) in `client`, motors off, damping zero, collision filter, linkage and the
    gripper links' friction anchors set; with `pair_friction`, every link carries the side friction that gives that
    pair value against an object."""
    with quiet_c_output():
        body = pybullet.loadURDF(str(export_urdf(desc)), basePosition=pose[:3].tolist(),
                                 baseOrientation=yaw_quat_xyzw(float(pose[3])), useFixedBase=True,
                                 flags=pybullet.URDF_USE_INERTIA_FROM_FILE, physicsClientId=client)
    if body < 0:
        raise BackendError(f"PyBullet could not load the {desc.name} URDF")
    index = joint_index(client, body)
    movable = [j for j in range(pybullet.getNumJoints(body, physicsClientId=client))
               if pybullet.getJointInfo(body, j, physicsClientId=client)[2] != pybullet.JOINT_FIXED]
    pybullet.setJointMotorControlArray(body, movable, pybullet.VELOCITY_CONTROL, forces=[0.0] * len(movable),
                                       physicsClientId=client)
    for link in range(-1, pybullet.getNumJoints(body, physicsClientId=client)):
        pybullet.changeDynamics(body, link, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0,
                                physicsClientId=client)
        pybullet.setCollisionFilterGroupMask(body, link, ROBOT_GROUP, OBJECT_GROUP, physicsClientId=client)
    if pair_friction is not None:
        set_contact_friction(client, body, pair_friction)
    for name in gripper_link_names(client, body, index[desc.gripper.root_link]):
        # a call of its own, like lateralFriction (scene._object_defaults)
        pybullet.changeDynamics(body, index[name], frictionAnchor=FINGER_FRICTION_ANCHOR, physicsClientId=client)
    for joint, driven, multiplier in desc.gripper.mimic:
        gear = pybullet.createConstraint(body, index[driven], body, index[joint], pybullet.JOINT_GEAR, [1, 0, 0],
                                         [0, 0, 0], [0, 0, 0], physicsClientId=client)
        pybullet.changeConstraint(gear, gearRatio=-multiplier, maxForce=GEAR_MAX_FORCE, erp=GEAR_ERP,
                                  physicsClientId=client)
    if desc.gripper.mimic:
        pybullet.setPhysicsEngineParameter(numSolverIterations=SOLVER_ITERATIONS, physicsClientId=client)
    return body


def joint_index(client: int, body: int) -> dict[str, int]:
    """Joint name -> PyBullet joint (= child link) index; link names map to their joint's index too."""
    index = {}
    for j in range(pybullet.getNumJoints(body, physicsClientId=client)):
        info = pybullet.getJointInfo(body, j, physicsClientId=client)
        index[info[1].decode()] = j
        index[info[12].decode()] = j
    return index


def scene_robot_view(client: int, robots: tuple, pair_friction: list[float],
                     weld_targets: list[tuple[int, int]]) -> PybulletRobotView | None:
    """The arms of a SceneSpec's `robots` loaded into `client` at home (arm k carries the side friction of its
    instance's pair coefficient `pair_friction[instance]`, and welds on attach to the (body, link) target link
    `weld_targets[instance]`); None without robots."""
    placed = robot_placements(robots)
    if placed is None:
        return None
    desc, instances, poses = placed
    bodies = [load_arm(client, desc, pose, pair_friction[i]) for i, pose in zip(instances, poses)]
    view = PybulletRobotView(client, bodies, desc, instances, [weld_targets[i] for i in instances])
    view.reset_home()
    return view


class PybulletRobotView(RobotView):
    """The arms (one multibody each) of one PyBullet client, joints mapped by name."""

    def __init__(self, client: int, bodies: list[int], desc: RobotDescription, instances: np.ndarray,
                 weld_targets: list[tuple[int, int]] | None = None) -> None:
        super().__init__(desc, instances)
        self.client, self.bodies = client, bodies
        self._weld_targets = weld_targets or []  # per arm: the (body, link) its TCP welds to on attach
        self.weldable = bool(self._weld_targets)
        self._welds = [-1] * self.num_arms  # per arm: its weld constraint id while attached
        index = joint_index(client, bodies[0])
        self._arm = [index[n] for n in desc.arm_joint_names]
        self._grip = [index[n] for n in desc.gripper.joint_names]
        self._driven_joints = [self._grip[k] for k in self._driven]
        self._ee = index[desc.ee_link]
        movable = sorted(self._arm + self._grip)
        self._all_joints = movable
        pos = {j: k for k, j in enumerate(movable)}  # joint index -> column in PyBullet's q vectors
        self._arm_col = np.array([pos[j] for j in self._arm])
        self._grip_col = np.array([pos[j] for j in self._grip])
        self._zeros = [0.0] * len(movable)
        # The TCP link frame's origin in its inertial frame (calculateJacobian's local position).
        state = pybullet.getLinkState(bodies[0], self._ee, physicsClientId=client)
        inv_pos, _ = pybullet.invertTransform(state[2], state[3])
        self._ee_local = list(inv_pos)
        self._gripper_links = {index[n] for n in gripper_link_names(client, bodies[0], index[desc.gripper.root_link])}
        # calculateJacobian answers in the base frame: rotate into the world with each (welded) base's rotation.
        self._base_rotation = np.array([
            np.reshape(pybullet.getMatrixFromQuaternion(pybullet.getBasePositionAndOrientation(
                b, physicsClientId=client)[1]), (3, 3)) for b in bodies])
        self._actuated = self._arm + self._driven_joints
        self._effort = np.zeros(len(self._actuated))
        # Per-arm simulator reads land in rows of these (the only per-arm work); the rest is batched numpy.
        n, ndof = self.num_arms, len(movable)
        self._qpos_all, self._qvel_all = np.zeros((n, ndof)), np.zeros((n, ndof))
        self._base_jac, self._full_mass = np.zeros((n, 2, 3, ndof)), np.zeros((n, ndof, ndof))
        self._inverse_dynamics = np.zeros((n, ndof))
        self._mass_at = (np.arange(n)[:, None, None], self._arm_col[None, :, None], self._arm_col[None, None, :])
        self._contact_force = np.zeros((self.num_arms, 3))
        self._penetration = np.zeros((self.num_arms, 2, 2))

    def _sync(self) -> None:
        c, pose = self.client, self._ee_pose
        for i, body in enumerate(self.bodies):
            states = pybullet.getJointStates(body, self._all_joints, physicsClientId=c)
            q = [s[0] for s in states]
            qd = [s[1] for s in states]
            self._qpos_all[i], self._qvel_all[i] = q, qd
            link = pybullet.getLinkState(body, self._ee, computeForwardKinematics=True, physicsClientId=c)
            x, y, z, w = link[5]
            pose[i] = (*link[4], w, x, y, z)
            self._base_jac[i] = pybullet.calculateJacobian(body, self._ee, self._ee_local, q, self._zeros,
                                                           self._zeros, physicsClientId=c)
            self._full_mass[i] = pybullet.calculateMassMatrix(body, q, physicsClientId=c)
            self._inverse_dynamics[i] = pybullet.calculateInverseDynamics(body, q, qd, self._zeros, physicsClientId=c)
        np.take(self._qpos_all, self._arm_col, axis=1, out=self._q)
        np.take(self._qvel_all, self._arm_col, axis=1, out=self._qd)
        np.take(self._qpos_all, self._grip_col, axis=1, out=self._gq)
        np.take(self._qvel_all, self._grip_col, axis=1, out=self._gqd)
        # the base-frame Jacobian rotated into the world, [v; w] blocks at once
        world = self._base_rotation[:, None] @ self._base_jac[:, :, :, self._arm_col]
        self._jac[:] = world.reshape(self._jac.shape)
        self._mass[:] = self._full_mass[self._mass_at]
        np.take(self._inverse_dynamics, self._arm_col, axis=1, out=self._bias)
        np.einsum("nij,nj->ni", self._jac, self._qd, out=self._ee_twist)

    def _actuate(self, arm_tau: np.ndarray, gripper_tau: np.ndarray) -> None:
        efforts = np.concatenate([arm_tau, gripper_tau], axis=1).tolist()
        for body, effort in zip(self.bodies, efforts):
            pybullet.setJointMotorControlArray(body, self._actuated, pybullet.TORQUE_CONTROL, forces=effort,
                                               physicsClientId=self.client)

    def _set_state(self, arms: np.ndarray, q: np.ndarray, qd: np.ndarray, gripper_q: np.ndarray) -> None:
        for k, arm in enumerate(arms.tolist()):
            body = self.bodies[arm]
            for j, value, speed in zip(self._arm, q[k], qd[k]):
                pybullet.resetJointState(body, j, float(value), float(speed), physicsClientId=self.client)
            for j, value in zip(self._grip, gripper_q[k]):
                pybullet.resetJointState(body, j, float(value), 0.0, physicsClientId=self.client)

    def _attach(self, arms: np.ndarray) -> None:
        # a JOINT_FIXED constraint; its frames are relative to each link's centre-of-mass frame (getLinkState's
        # entries 0 and 1): the parent's is that frame itself, the child's the hand's COM frame seen from the link's
        c = self.client
        for arm in arms.tolist():
            body, link = self._weld_targets[arm]
            hand = pybullet.getLinkState(self.bodies[arm], self._ee, computeForwardKinematics=True, physicsClientId=c)
            part = pybullet.getLinkState(body, link, computeForwardKinematics=True, physicsClientId=c)
            position, orientation = pybullet.multiplyTransforms(*pybullet.invertTransform(*part[:2]), *hand[:2])
            weld = pybullet.createConstraint(self.bodies[arm], self._ee, body, link, pybullet.JOINT_FIXED, [0, 0, 0],
                                             [0, 0, 0], position, [0, 0, 0, 1], orientation, physicsClientId=c)
            pybullet.changeConstraint(weld, maxForce=WELD_MAX_FORCE, physicsClientId=c)
            self._welds[arm] = weld

    def _detach(self, arms: np.ndarray) -> None:
        for arm in arms.tolist():
            pybullet.removeConstraint(self._welds[arm], physicsClientId=self.client)
            self._welds[arm] = -1

    def finger_contact_forces(self) -> np.ndarray:
        self._contact_force.fill(0.0)
        robot_bodies = set(self.bodies)
        for i, body in enumerate(self.bodies):
            for point in pybullet.getContactPoints(bodyA=body, physicsClientId=self.client):
                if point[3] in self._gripper_links and point[2] not in robot_bodies:
                    # contactNormalOnB points from B to A, so the normal force on A is along it. The friction
                    # directions are not flipped when PyBullet swaps a pair to put the queried body first: they
                    # give the friction on the pair's first body, the one created first (lower id, measured).
                    sign = -1.0 if point[2] < body else 1.0
                    self._contact_force[i] += point[9] * np.asarray(point[7]) + sign * (
                        point[10] * np.asarray(point[11]) + point[12] * np.asarray(point[13]))
        return self._contact_force

    def object_penetration(self) -> np.ndarray:
        # getClosestPoints runs Bullet's narrow phase on the bodies' current transforms (resetJointState updates
        # them), no step; contactDistance < 0 is penetration. Each arm meets only its own instance's object.
        depth = self._penetration
        depth.fill(0.0)
        for i, body in enumerate(self.bodies if self._weld_targets else []):
            target, link = self._weld_targets[i]
            for point in pybullet.getClosestPoints(body, target, 0.0, physicsClientId=self.client):
                at = (i, int(point[3] in self._gripper_links), int(point[4] != link))
                depth[at] = max(depth[at], -point[8])
        return depth


def gripper_link_names(client: int, body: int, root: int) -> list[str]:
    """Names of link `root` and every link below it."""
    links, names = {root}, []
    for j in range(pybullet.getNumJoints(body, physicsClientId=client)):
        info = pybullet.getJointInfo(body, j, physicsClientId=client)
        if j == root or info[16] in links:
            links.add(j)
            names.append(info[12].decode())
    return names


class PybulletRobotScene(RobotScene):
    """N arms of one robot in one DIRECT client (the SimConfig's timestep and gravity), nothing else."""

    def __init__(self, desc: RobotDescription, poses: np.ndarray, config: SimConfig) -> None:
        super().__init__(config)
        with quiet_c_output():
            self.client = pybullet.connect(pybullet.DIRECT)
        if self.client < 0:
            raise BackendError("PyBullet could not start a DIRECT-mode physics client")
        pybullet.setPhysicsEngineParameter(fixedTimeStep=config.timestep, numSubSteps=0, physicsClientId=self.client)
        pybullet.setGravity(*config.gravity_vector, physicsClientId=self.client)
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4)
        bodies = [load_arm(self.client, desc, pose) for pose in poses]
        self.robots = PybulletRobotView(self.client, bodies, desc, np.arange(len(bodies)))
        self.robots.reset_home()

    def _end_substep(self) -> None:
        pybullet.stepSimulation(physicsClientId=self.client)

    def close(self) -> None:
        if self.client >= 0:
            pybullet.disconnect(physicsClientId=self.client)
            self.client = -1


def bare_control_rate(view: PybulletRobotView, steps: int, substeps: int) -> float:
    """Control steps/s of PyBullet alone on the same client: the arms' current bias forces re-applied as fixed
    torques before every stepSimulation (Bullet clears them), joint states read once per control step."""
    c, joints = view.client, view._arm
    torques = view.bias_forces().tolist()
    start = time.perf_counter()
    for _ in range(steps):
        for _k in range(substeps):
            for body, tau in zip(view.bodies, torques):
                pybullet.setJointMotorControlArray(body, joints, pybullet.TORQUE_CONTROL, forces=tau, physicsClientId=c)
            pybullet.stepSimulation(physicsClientId=c)
        for body in view.bodies:
            pybullet.getJointStates(body, joints, physicsClientId=c)
    return steps / (time.perf_counter() - start)
