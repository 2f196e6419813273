"""The robot part of the conformance suite (flexbench.backends.testing runs it): a full-mode drawer with a Panda beside
each instance, built through `build_scene`; the backend's RobotView reads, the OSC holding a pose, a push of the
hand into the drawer felt as opposite contact forces by the object and by the gripper, the arm's penetration into
an object measured without stepping, instability named by instance, and FK / inertia / bias agreement with MuJoCo.
Simulator-free like the rest of the suite."""

from __future__ import annotations

import math

import numpy as np

from flexbench.backends import make_scene
from flexbench.backends.base import Backend, SimConfig
from flexbench.backends.scene import ObjectPlacement, RobotPlacement, SceneSpec
from flexbench.backends.conformance import Suite, check, contact_object
from flexbench.control import OSC, OSCConfig
from flexbench.control.osc import rotation_angle
from flexbench.geometry import pose_in_frame
from flexbench.robots.check import REFERENCE_BACKEND, agreement

# A Panda facing the drawer's front face (local x = 0.65 m, z 0.55-0.65 m) with its home TCP 5 cm in front of it.
ROBOT_BASE = (1.16, 0.0, 0.5, math.pi)
INSTANCE_SPACING = 3.0  # m between instances along y


def robot_scene(name: str, n: int = 2, robot: str = "panda") -> Backend:
    """n drawers (full mode, contact on, gravity on), each with an arm (a Panda by default) beside it."""
    obj = contact_object("drawer")
    shift = [(0.0, INSTANCE_SPACING * i, 0.0, 0.0) for i in range(n)]
    objects = tuple(ObjectPlacement(obj, s) for s in shift)
    robots = tuple(RobotPlacement(robot, tuple(np.add(ROBOT_BASE, s))) for s in shift)
    return make_scene(name, SceneSpec(objects, mode="full", robots=robots), SimConfig(gravity=True))


@check
def check_robot_reads_are_batched_and_the_osc_holds_a_pose(suite: Suite) -> str | None:
    """backend.robots over 2 arms: read shapes, a symmetric positive-definite mass matrix, the OSC holding the
    home TCP within 1 mm for 0.5 s (torques recomputed every substep)."""
    backend = robot_scene(suite.name)
    try:
        v = backend.robots
        dof = v.description.dof
        assert v is not None and v.num_arms == 2 and v.instances.tolist() == [0, 1]
        shapes = {"q": v.arm_positions().shape, "J": v.jacobians().shape, "M": v.mass_matrices().shape,
                  "bias": v.bias_forces().shape, "ee": v.ee_poses().shape, "twist": v.ee_twists().shape}
        assert shapes == {"q": (2, dof), "J": (2, 6, dof), "M": (2, dof, dof), "bias": (2, dof), "ee": (2, 7),
                          "twist": (2, 6)}, shapes
        M = v.mass_matrices()
        assert np.allclose(M, np.swapaxes(M, 1, 2), atol=1e-6) and (np.linalg.eigvalsh(M) > 0).all()
        osc = OSC(v)
        start = v.ee_poses()[:, :3].copy()
        for _ in range(10):
            backend.step(osc.substep_callback())
        drift = float(np.linalg.norm(v.ee_poses()[:, :3] - start, axis=1).max())
        assert drift < 1e-3, f"the OSC let the TCP drift {drift * 1000:.2f} mm in 0.5 s"
        return f"TCP drift under the OSC {drift * 1000:.4f} mm in 0.5 s"
    finally:
        backend.close()


@check
def check_robot_push_is_felt_by_object_and_fingers(suite: Suite) -> str | None:
    """The hand driven 10 cm into the closed drawer's face (position OSC, 1 s): the drawer's contact force points
    into the cabinet (-x) and the gripper feels the opposite force (friction included); the other instance feels
    nothing."""
    backend = robot_scene(suite.name)
    try:
        v = backend.robots
        osc = OSC(v, OSCConfig(mode="position"))
        target = v.ee_poses()[:, :3].copy()
        target[0, 0] = 0.55
        osc.set_targets(target)
        for _ in range(20):
            backend.step(osc.substep_callback())
        on_object, on_fingers = backend.contact_forces()[0], v.finger_contact_forces()[0]
        assert on_object[0] < -1.0, f"the drawer feels {on_object.tolist()} N, expected a push along -x"
        assert np.linalg.norm(on_fingers + on_object) <= 0.05 * np.linalg.norm(on_object), (
            f"fingers {on_fingers.tolist()} N vs object {on_object.tolist()} N: the forces should be opposite")
        assert not backend.contact_forces()[1].any() and not v.finger_contact_forces()[1].any()
        return f"push {on_object[0]:.1f} N on the drawer, {on_fingers[0]:.1f} N on the gripper"
    finally:
        backend.close()


@check
def check_robot_object_penetration_is_measured_without_stepping(suite: Suite) -> str | None:
    """object_penetration at home is zero; with arm 0's TCP set (IK) 3 cm into the drawer, its gripper's depth into
    the target link exceeds 1 cm, arm 1 still reads zero, and the query leaves every joint where it was."""
    from flexbench.execution.grasp import solve_ik

    backend = robot_scene(suite.name)
    try:
        v = backend.robots
        home = v.object_penetration().copy()
        assert home.shape == (2, 2, 2) and not home.any(), f"at home: {home.tolist()} m, expected zeros"
        target = v.ee_poses()[:1].copy()
        target[0, 0] -= 0.08  # from 5 cm in front of the drawer's face to 3 cm behind it
        _, ok = solve_ik(v, np.array([0]), target, v.arm_positions()[:1].copy())
        assert ok.all(), "IK could not place the TCP 3 cm into the drawer"
        q, objects = v.arm_positions().copy(), backend.joint_positions().copy()
        depth = v.object_penetration()
        assert depth[0, 1, 0] > 0.01 and not depth[1].any(), f"penetration {depth.tolist()} m"
        v.sync()
        assert np.array_equal(v.arm_positions(), q) and np.array_equal(backend.joint_positions(), objects), (
            "the query moved the arms or the drawers")
        return f"gripper {depth[0, 1, 0] * 1000:.1f} mm into the drawer, arm above it {depth[0, 0].max() * 1000:.1f} mm"
    finally:
        backend.close()


def weld_load(v) -> np.ndarray:
    """|force| (N,) the arms' hands feel from outside, from the quasi-static arm balance: J^T F = bias - tau."""
    wrench = np.linalg.pinv(np.swapaxes(v.jacobians(), 1, 2)) @ (v.bias_forces() - v.arm_torques())[..., None]
    return np.linalg.norm(wrench[:, :3, 0], axis=1)


@check
def check_robot_attach_holds_the_link_and_detach_releases(suite: Suite) -> str | None:
    """Arm 0's TCP welded to its drawer (attach), both OSC targets 10 cm out along the drawer's slide and 2 cm
    sideways, where the drawer cannot follow (1 s): arm 0's TCP keeps its pose in the drawer frame within 1 mm and
    1 deg while the drawer opens with it and the weld carries the stalled sideways pull (> 10 N); arm 1, not
    welded, leaves its drawer closed. After detach, the hand sent back 5 cm leaves the drawer behind."""
    backend = robot_scene(suite.name)
    try:
        v = backend.robots
        v.attach([0])
        assert v.attached().tolist() == [True, False], v.attached()
        grip = pose_in_frame(backend.link_poses(), v.ee_poses())
        osc = OSC(v)
        target, quat = v.ee_poses()[:, :3] + [0.10, 0.02, 0.0], v.ee_poses()[:, 3:].copy()
        osc.set_targets(target, quat)
        drift, turn = 0.0, 0.0
        for _ in range(20):
            backend.step(osc.substep_callback())
            now = pose_in_frame(backend.link_poses(), v.ee_poses())
            drift = max(drift, float(np.linalg.norm(now[0, :3] - grip[0, :3])))
            turn = max(turn, math.degrees(float(rotation_angle(now[0, 3:], grip[0, 3:]))))
        opened, load = backend.joint_positions().copy(), float(weld_load(v)[0])
        assert drift < 1e-3 and turn < 1.0, f"the weld let the TCP move {drift * 1000:.2f} mm / {turn:.2f} deg"
        assert opened[0] > 0.05 and opened[1] < 1e-3, f"drawer openings {opened.tolist()} m: expected ~0.1 and 0"
        assert load > 10.0, f"the weld carried {load:.1f} N: the check needs a load of more than 10 N"
        v.detach([0])
        assert not v.attached().any()
        osc.set_targets(v.ee_poses()[:, :3] + [0.05, 0.0, 0.0], quat)
        for _ in range(20):
            backend.step(osc.substep_callback())
        apart = float(np.linalg.norm(pose_in_frame(backend.link_poses(), v.ee_poses())[0, :3] - grip[0, :3]))
        assert apart > 0.03, f"after detach the TCP moved only {apart * 1000:.1f} mm from its weld point"
        return (f"welded: drift {drift * 1000:.1e} mm, {turn:.1e} deg at {load:.1f} N, drawer opened "
                f"{opened[0] * 100:.1f} cm; detached: {apart * 100:.1f} cm apart")
    finally:
        backend.close()


@check
def check_robot_instability_names_the_instance(suite: Suite) -> str | None:
    """A joint velocity beyond the bound on instance 1's arm: `robots.unstable()` names instance 1 only."""
    backend = robot_scene(suite.name)
    try:
        v = backend.robots
        v.set_joint_state([1], np.array([v.description.home]), qd=np.full((1, v.description.dof), 80.0))
        assert v.unstable().tolist() == [1], v.unstable().tolist()
    finally:
        backend.close()


@check
def check_robot_kinematics_and_dynamics_agree_with_mujoco(suite: Suite) -> str | None:
    """FK, arm mass matrix and bias of every robot at 100 random configurations agree with MuJoCo's."""
    if suite.name == REFERENCE_BACKEND:
        return "the reference backend"
    figures = []
    for robot in ("panda", "ur5e", "kinova3"):
        (result,) = agreement(robot, [suite.name], configurations=100, seed=2)
        assert result.ok, result
        figures.append(f"{robot} {result.fk_position_m:.1e} m {result.mass_relative:.1e} M {result.bias_relative:.1e} bias")
    return "; ".join(figures)
