"""SAPIEN backend: analytic 1-DoF motion, force equivalence, frames, reads, collisions, friction, gravity, limits."""

from __future__ import annotations

import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from flexbench.backends import BackendError, SimConfig, make_backend
from flexbench.backends.scene import RobotPlacement, SceneSpec
from flexbench.backends.testing import contact_object
from flexbench.backends.testing import box_part
from flexbench.geometry import quat_to_matrix, transform_points, yaw_matrix
from flexbench.objects.generate import generate_object
from flexbench.objects.loader import load_object
from _samples import OVEN_7179
from flexbench.objects.model import ArticulatedObject, Joint, Link, PhysicsSpec, axis_angle_matrix

from flexbench_sapien import SapienBackend
from _full_mode import BUNDLED, check_probe_rests_on_closed_part, full_and_native_reports, scene
from flexbench_sapien.scene import ROBOT_BIT, physx, sapien


def make_object(joint_type: str, physics: PhysicsSpec = PhysicsSpec(), tilt: float = 0.0) -> ArticulatedObject:
    """A 0.4 m cabinet with a drawer (prismatic along the joint x) or a door (revolute about the joint z).

    The moving part overlaps the cabinet body, so any collision between the two would show in the motion.
    `tilt` rotates the joint frame about the base y axis to exercise arbitrary joint frames."""
    origin = np.eye(4)
    origin[:3, :3] = axis_angle_matrix(np.array([0.0, 1.0, 0.0]), tilt)
    if joint_type == "prismatic":
        origin[:3, 3] = [0.05, 0.0, 0.0]
        moving, axis, limits = box_part([-0.15, -0.15, -0.05], [0.2, 0.15, 0.05], "drawer"), [1.0, 0.0, 0.0], (0.0, 0.3)
        handle = [0.2, 0.0, 0.0]
    else:
        origin[:3, 3] = [0.2, -0.2, 0.0]
        moving, axis, limits = box_part([0.0, 0.0, -0.2], [0.02, 0.4, 0.2], "door"), [0.0, 0.0, 1.0], (0.0, 1.5)
        handle = [0.02, 0.35, 0.0]
    body = box_part([-0.2] * 3, [0.2] * 3, "body")
    links = {"base": Link("base", collisions=[body]), "part": Link("part", collisions=[moving])}
    joint = Joint("joint_0", joint_type, "base", "part", origin, np.array(axis), *limits)
    return ArticulatedObject(
        name=f"box_{joint_type}", folder=Path(f"/nonexistent/box_{joint_type}"), category="cabinet", anno_id="0",
        links=links, joints=[joint], base_link="base", target_joint="joint_0", scale=1.0, physics=physics,
        handle_points=np.array([handle]), handle_normal=np.array([1.0, 0.0, 0.0]),
        bbox_min=np.full(3, -0.2), bbox_max=np.full(3, 0.2),
    )


def analytic_q(q0: float, tau: float, inertia: float, damping: float, t: np.ndarray) -> np.ndarray:
    """q(t) of M q'' = tau - c q' from rest."""
    return q0 + tau / damping * (t - inertia / damping * (1.0 - np.exp(-damping * t / inertia)))


def push(backend: SapienBackend, obj: ArticulatedObject, force_local: np.ndarray) -> None:
    """Hold a force fixed in the target link frame at its handle point (a constant generalized force)."""
    poses = backend.link_poses()
    points = transform_points(poses, obj.handle_points[0])
    forces = np.einsum("nij,j->ni", quat_to_matrix(poses[:, 3:]), force_local)
    backend.apply_force(forces, points)


def generalized_force(obj: ArticulatedObject, force_local: np.ndarray) -> float:
    j = obj.target
    if obj.joint_type == "prismatic":
        return float(force_local @ j.axis)
    return float(np.cross(obj.handle_points[0], force_local) @ j.axis)  # the axis passes through the link origin


def pushed_trajectory(backend: SapienBackend, obj: ArticulatedObject, force_local: np.ndarray,
                      steps: int) -> np.ndarray:
    """Joint positions (steps, N) while `push` holds `force_local` for `steps` control steps."""
    q = np.zeros((steps, backend.num_instances))
    for k in range(steps):
        push(backend, obj, force_local)
        backend.step()
        q[k] = backend.joint_positions()
    return q


def built(objects, poses, config: SimConfig = SimConfig()) -> SapienBackend:
    backend = SapienBackend(config)
    backend.build(objects, np.asarray(poses, float))
    return backend


def test_registered_and_versioned():
    backend = make_backend("sapien")
    assert isinstance(backend, SapienBackend) and backend.name == "sapien"
    assert SapienBackend.simulator_version() == "sapien 3.0.3"


@pytest.mark.parametrize("joint_type", ["prismatic", "revolute"])
@pytest.mark.parametrize(
    "physics", [PhysicsSpec(), PhysicsSpec(movable_link_mass=2.5, prismatic_damping=3.0, revolute_damping=0.2)]
)
def test_constant_force_matches_analytic_solution(joint_type, physics):
    obj = make_object(joint_type, physics, tilt=0.4)
    model = obj.sim_model()
    inertia, damping = model.effective_inertia, model.damping
    lo, hi = obj.joint_range
    steps, dt = 200, SimConfig().control_dt
    # a force that opens the joint to about 70 % of its range in 200 steps
    tau = 0.7 * (hi - lo) * damping / (steps * dt - inertia / damping)
    lever = np.array([1.0, 0.0, 0.0]) if joint_type == "prismatic" else np.array([-1.0, 0.0, 0.0])
    force_local = lever * tau / generalized_force(obj, lever)
    backend = built([obj, obj], [[0.0, 0.0, 0.0, 0.0], [1.0, -2.0, 0.5, 2.1]])
    q = pushed_trajectory(backend, obj, force_local, steps)
    expected = analytic_q(lo, tau, inertia, damping, dt * np.arange(1, steps + 1))
    error = np.abs(q - expected[:, None]) / (hi - lo)
    assert error.max() < 0.001, error.max()
    assert np.sqrt((error**2).mean()) < 0.0005
    assert 0.6 < (q[-1, 0] - lo) / (hi - lo) < 0.8
    backend.close()


@pytest.mark.parametrize("source", ["7179:prismatic", "7179:revolute", "cabinet", "microwave"])
def test_real_and_generated_objects_match_analytic_solution(source, tmp_path):
    """The same analytic check on PartNet-Mobility sample 7179 (tray, door) and on generated objects,
    pushing along the handle normal so that the joint opens to about 70 % of its range in 200 steps."""
    if source.startswith("7179"):
        obj = load_object(OVEN_7179, joint_type=source.split(":")[1])
    else:
        obj = load_object(generate_object(source, seed=0, index=1, out=tmp_path))
    model = obj.sim_model()
    inertia, damping = model.effective_inertia, model.damping
    lo, hi = obj.joint_range
    steps, dt = 200, SimConfig().control_dt
    tau = 0.7 * (hi - lo) * damping / (steps * dt - inertia / damping)
    force_local = obj.handle_normal * tau / generalized_force(obj, obj.handle_normal)
    backend = built([obj, obj], [[0.0, 0.0, 0.0, 0.0], [2.0, 1.0, 0.0, -1.2]])
    q = pushed_trajectory(backend, obj, force_local, steps)
    expected = analytic_q(lo, tau, inertia, damping, dt * np.arange(1, steps + 1))
    assert np.abs(q - expected[:, None]).max() / (hi - lo) < 0.001


def test_effective_inertia_of_the_door_uses_the_parallel_axis():
    model = make_object("revolute", PhysicsSpec(movable_link_mass=2.0)).sim_model()
    size = np.array([0.02, 0.4, 0.4])
    expected = 2.0 / 12.0 * (size[0] ** 2 + size[1] ** 2) + 2.0 * (0.01**2 + 0.2**2)
    assert model.effective_inertia == pytest.approx(expected)


@pytest.mark.parametrize("joint_type", ["prismatic", "revolute"])
def test_joint_force_equals_add_force_at_point_every_substep(joint_type):
    """The held world force becomes a joint force once per step; PhysX's own point force, re-added each
    substep at the same world point, must give the same motion."""
    obj = make_object(joint_type, tilt=-0.3)
    pose = [[0.3, 0.2, 0.1, 0.7]]
    ours, reference = built([obj], pose), built([obj], pose)
    local = np.array([0.4, 0.3, 0.2]) if joint_type == "prismatic" else np.array([-0.05, 0.02, 0.03])
    link, scene = reference.instances[0].link, reference.scene
    for _ in range(30):
        point = transform_points(ours.link_poses(), obj.handle_points[0])
        force = quat_to_matrix(ours.link_poses()[:, 3:]) @ local
        ours.apply_force(force, point)
        ours.step()
        for _ in range(reference.config.substeps):
            link.add_force_at_point(force[0].astype(np.float32), point[0].astype(np.float32))
            scene.step()
    q_ref = reference.instances[0].articulation.get_qpos()[0]
    assert abs(ours.joint_positions()[0]) > 1e-3
    assert ours.joint_positions()[0] == pytest.approx(q_ref, rel=1e-4, abs=1e-6)


@pytest.mark.parametrize("joint_type", ["prismatic", "revolute"])
def test_reads_are_current_after_writes_and_steps(joint_type):
    obj = make_object(joint_type, tilt=0.6)
    backend = built([obj, obj, obj], [[0, 0, 0, 0], [1, 1, 0, 1.0], [-1, 2, 0.3, -2.5]])

    def assert_poses_match(base_poses, q):
        for i, (pose, qi) in enumerate(zip(base_poses, q)):
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = yaw_matrix(pose[3]), pose[:3]
            T = T @ obj.link_transform(obj.target_link, qi)
            read = backend.link_poses()[i]
            assert np.allclose(read[:3], T[:3, 3], atol=1e-5)
            assert np.allclose(quat_to_matrix(read[3:]), T[:3, :3], atol=1e-5)

    base = np.array([[0, 0, 0, 0], [1, 1, 0, 1.0], [-1, 2, 0.3, -2.5]], float)
    assert np.allclose(backend.joint_positions(), obj.joint_range[0])
    assert_poses_match(base, backend.joint_positions())
    backend.set_joint_state(np.array([1, 2]), np.array([0.1, 0.2]), np.array([0.5, -0.5]))
    assert backend.joint_positions().tolist() == [0.0, 0.1, 0.2]  # exactly what was written, not float32-rounded
    assert np.allclose(backend.joint_velocities(), [0.0, 0.5, -0.5], atol=1e-6)
    assert_poses_match(base, backend.joint_positions())
    base[0] = [3.0, -1.0, 0.2, 0.4]
    backend.set_base_poses(np.array([0]), base[:1])
    assert_poses_match(base, backend.joint_positions())
    backend.step()
    assert backend.joint_positions()[1] > 0.1 and backend.joint_positions()[2] < 0.2
    assert_poses_match(base, backend.joint_positions())


def test_a_joint_at_rest_reads_exactly_still():
    obj = make_object("revolute")
    backend = built([obj], [[0, 0, 0, 0.4]])
    backend.set_joint_state(np.array([0]), np.array([0.123456789]))
    for _ in range(3):
        backend.step()
    assert backend.joint_positions()[0] == 0.123456789 and backend.joint_velocities()[0] == 0.0


def test_force_is_cleared_after_the_step():
    obj = make_object("prismatic")
    backend = built([obj], [[0, 0, 0, 0]])
    backend.set_joint_state(np.array([0]), np.array([0.1]), np.array([0.0]))
    backend.apply_force(np.array([[2.0, 0.0, 0.0]]), transform_points(backend.link_poses(), obj.handle_points[0]))
    backend.step()
    v0 = backend.joint_velocities()[0]
    backend.step()  # no force: the drawer coasts, slowed only by its damping
    m, c = obj.physics.movable_link_mass, obj.physics.prismatic_damping
    assert v0 > 0.05
    assert backend.joint_velocities()[0] == pytest.approx(v0 * np.exp(-c / m * SimConfig().control_dt), rel=0.01)


def test_overlapping_instances_do_not_collide():
    obj = make_object("revolute")
    lone, stacked = built([obj], [[0, 0, 0, 0]]), built([obj] * 4, [[0, 0, 0, 0]] * 4)
    force = np.array([-0.3, 0.0, 0.0])
    for _ in range(40):
        push(lone, obj, force)
        push(stacked, obj, force)
        lone.step()
        stacked.step()
    assert lone.joint_positions()[0] > 0.3
    assert np.allclose(stacked.joint_positions(), lone.joint_positions()[0], atol=1e-6)


@pytest.mark.parametrize("contact", [True, False])
def test_a_robot_collision_group_touches_the_object_with_contact_on(contact):
    """Object shapes ignore each other but, with contact on, accept the robot group: a robot-group ball that itself
    accepts nothing (so only the object's groups can enable the contact) shuts the drawer it is thrown at; with
    contact off (the reduced default) it passes through."""
    obj = make_object("prismatic")
    backend = SapienBackend()
    backend.build_scene(replace(SceneSpec.reduced([obj], np.zeros((1, 4))), contact=contact))
    backend.set_joint_state(np.array([0]), np.array([0.15]))  # drawer front at x = 0.4
    ball = physx.PhysxRigidDynamicComponent()
    shape = physx.PhysxCollisionShapeSphere(radius=0.05, material=physx.PhysxMaterial(0.0, 0.0, 0.0))
    shape.set_collision_groups([ROBOT_BIT, 0, 0, 0])
    ball.attach(shape)
    ball.mass = 5.0
    entity = sapien.Entity()
    entity.add_component(ball)
    entity.pose = sapien.Pose([0.6, 0.0, 0.0])
    backend.scene.add_entity(entity)
    ball.linear_velocity = [-1.0, 0.0, 0.0]
    for _ in range(10):
        backend.step()
    assert (backend.joint_positions()[0] < 0.1) == contact


def test_physx_defaults_are_overridden_by_the_spec():
    physics = PhysicsSpec(movable_link_mass=1.7, static_link_mass=12.0, revolute_damping=0.3)
    backend = built([make_object("revolute", physics)], [[0, 0, 0, 0]])
    inst = backend.instances[0]
    base, link = inst.articulation.links
    assert link.mass == pytest.approx(1.7) and base.mass == pytest.approx(12.0)
    assert np.allclose(link.cmass_local_pose.p, [0.01, 0.2, 0.0], atol=1e-6)
    for body in (base, link):
        assert body.linear_damping == 0.0 and body.angular_damping == 0.0
    assert inst.joint.friction == 0.0 and inst.joint.stiffness == 0.0 and inst.joint.armature[0] == 0.0
    assert inst.joint.max_velocity >= 1e4 and link.max_linear_velocity >= 1e4 and link.max_angular_velocity >= 1e4
    assert inst.joint.damping == pytest.approx(0.3)
    assert np.allclose(inst.joint.limit, [[0.0, 1.5]])


@pytest.mark.parametrize("friction, moves", [(0.05, True), (0.5, False)])
def test_coulomb_joint_friction(friction, moves):
    """Coulomb friction f against a constant generalized force tau: slides as tau - f when tau > f, sticks otherwise."""
    obj = make_object("prismatic", PhysicsSpec(joint_friction=friction))
    tau, steps = 0.2, 60
    backend = built([obj], [[0, 0, 0, 0.3]])
    for _ in range(steps):
        push(backend, obj, np.array([tau, 0.0, 0.0]))
        backend.step()
    q = backend.joint_positions()[0]
    if moves:
        m, c = obj.physics.movable_link_mass, obj.physics.prismatic_damping
        expected = analytic_q(0.0, tau - friction, m, c, np.array(steps * SimConfig().control_dt))
        assert q == pytest.approx(float(expected), rel=0.01)
    else:
        assert abs(q) < 1e-5 and abs(backend.joint_velocities()[0]) < 1e-4


def test_gravity_follows_the_config():
    """A drawer sliding along world z: with gravity on it falls against its damping, with gravity off it stays."""
    obj = make_object("prismatic", tilt=np.pi / 2)  # joint x axis -> base -z: q grows downwards
    for gravity in (False, True):
        backend = built([obj], [[0, 0, 1, 0]], SimConfig(gravity=gravity))
        backend.set_joint_state(np.array([0]), np.array([0.0]))
        for _ in range(4):
            backend.step()
        m, c = obj.physics.movable_link_mass, obj.physics.prismatic_damping
        expected = analytic_q(0.0, m * 9.81, m, c, np.array(0.2)) if gravity else 0.0
        assert backend.joint_positions()[0] == pytest.approx(float(expected), rel=0.01, abs=1e-6)


@pytest.mark.parametrize("friction", [5.0, 12.0])
def test_coulomb_friction_against_gravity(friction):
    """A 1 kg drawer on a vertical slide: gravity (9.81 N) beats 5 N of friction and loses to 12 N."""
    obj = make_object("prismatic", PhysicsSpec(joint_friction=friction), tilt=np.pi / 2)
    backend = built([obj], [[0, 0, 1, 0]], SimConfig(gravity=True))
    for _ in range(4):
        backend.step()
    m, c = obj.physics.movable_link_mass, obj.physics.prismatic_damping
    expected = max(float(analytic_q(0.0, m * 9.81 - friction, m, c, np.array(0.2))), 0.0)
    assert backend.joint_positions()[0] == pytest.approx(expected, rel=0.01, abs=1e-6)


def test_joint_limits_hold():
    obj = make_object("prismatic")
    backend = built([obj], [[0, 0, 0, 0]])
    for _ in range(40):
        push(backend, obj, np.array([50.0, 0.0, 0.0]))
        backend.step()
    assert backend.joint_positions()[0] == pytest.approx(obj.joint_range[1], abs=2e-3)
    for _ in range(40):
        push(backend, obj, np.array([-50.0, 0.0, 0.0]))
        backend.step()
    assert backend.joint_positions()[0] == pytest.approx(obj.joint_range[0], abs=2e-3)


def test_degenerate_hull_is_a_clear_error():
    obj = make_object("prismatic")
    flat = replace(obj.links["part"].collisions[0], hull_vertices=np.eye(3))
    obj.links["part"] = Link("part", collisions=[flat])
    with pytest.raises(BackendError, match="moving hull 0"):
        built([obj], [[0, 0, 0, 0]])




# ---- full and native scenes (test_backend_full_mode runs the shared ones on every backend) ---------------------
@pytest.mark.parametrize("mode, contact", [("reduced", True), ("full", None), ("full", False)])
def test_a_probe_pushed_into_a_closed_drawer_rests_on_it(mode, contact):
    """(drawer front at x = 0.25)"""
    check_probe_rests_on_closed_part("sapien", make_object("prismatic"), mode, contact, np.array([0.36, 0.0, 0.0]), 0.25)


def test_native_scene_reports_sapiens_own_defaults():
    """SAPIEN's loader on the oven's door: density-1000 masses, no damping, PhysX's joint friction coefficient and
    link damping of 0.05, its default material (0.3): the report reads them back."""
    obj = load_object(OVEN_7179, target_link="link_3")
    full, native = full_and_native_reports("sapien", obj)
    assert full.effective_inertia == pytest.approx(obj.sim_model().effective_inertia, rel=1e-5)
    assert abs(native.effective_inertia / full.effective_inertia - 1.0) > 0.05
    assert (native.damping, native.joint_friction) == (0.0, 0.0) and native.contact_friction == pytest.approx(0.3)
    assert "friction coefficient 0.05" in native.limit and "link damping 0.05" in native.limit


def test_a_mesh_sapien_drops_in_native_mode_is_a_clear_error(tmp_path):
    folder = tmp_path / "broken"
    shutil.copytree(BUNDLED / "cabinet_s1_000", folder)
    (folder / "textured_objs" / "original-20.obj").write_text("")  # no faces: the loader skips it, SAPIEN drops it
    obj = load_object(folder)
    assert obj.warnings
    with pytest.raises(BackendError, match=r"broken: SAPIEN's URDF loader dropped 1 of the 8 collision meshes of link 'link_2': \S*/original-20.obj$"):
        with make_backend("sapien") as backend:
            backend.build_scene(scene([obj], np.zeros((1, 4)), "native"))


def test_set_physics_contact_friction_reaches_the_arm_of_that_instance():
    """PhysX averages the two sides of a contact: the Panda of instance 1 carries that instance's new pair value."""
    obj = contact_object("drawer")
    arms = (RobotPlacement("panda", (-1.0, 0.0, 0.0, 0.0)), RobotPlacement("panda", (2.0, 0.0, 0.0, 0.0)))
    with make_backend("sapien") as backend:
        backend.build_scene(scene([obj, obj], np.array([[0.0, 0, 0, 0], [3.0, 0, 0, 0]]), "full", robots=arms))
        backend.set_physics(np.array([1]), contact_friction=np.array([0.36]))
        frictions = [{round(float(s.physical_material.static_friction), 6) for link in art.links
                      for s in link.collision_shapes} for art in backend.robots.arts]
    assert frictions == [{0.8}, {0.36}]


def robotiq_around_box(robot_name: str, width: float | None, free: bool = False):
    """An arm with the Robotiq 2F-85 alone in a SAPIEN scene (gravity on), its TCP held by the OSC, and a box
    `width` m across the jaws (eef x; 2 x 3 cm otherwise) centred at the TCP: static, or a free 0.2 kg one; pads
    and box at friction 1. None: no box. Returns the scene, the box entity and the OSC's substep callback."""
    from flexbench.control import OSC
    from flexbench.robots.check import make_robot_scene
    from flexbench_sapien.scene import contact_material, object_collision_groups

    scene = make_robot_scene("sapien", robot_name, np.zeros((1, 4)))
    v, material = scene.robots, contact_material(1.0)
    tcp = v.ee_poses()[0].copy()
    entity = None
    if width is not None:
        shape = physx.PhysxCollisionShapeBox(half_size=np.array([width / 2, 0.01, 0.015], dtype=np.float32),
                                             material=material)
        shape.set_collision_groups(object_collision_groups(True))
        body = physx.PhysxRigidDynamicComponent() if free else physx.PhysxRigidStaticComponent()
        body.attach(shape)
        if free:
            body.mass, body.linear_damping, body.angular_damping, body.sleep_threshold = 0.2, 0.0, 0.0, 0.0
        entity = sapien.Entity()
        entity.add_component(body)
        entity.pose = sapien.Pose(tcp[:3].tolist(), tcp[3:].tolist())
        scene.scene.add_entity(entity)
    for link in v.arts[0].links:
        for s in link.collision_shapes:
            s.set_physical_material(material)
    osc = OSC(v)
    osc.set_targets(tcp[None, :3], tcp[None, 3:])
    return scene, entity, osc.substep_callback()


def pad_gap(v) -> float:
    """m between the two Robotiq finger pads' inner faces along the jaws' closing line (eef x)."""
    centres = []
    for name in ("left_inner_finger", "right_inner_finger"):
        link = next(link for link in v.arts[0].links if link.name == name)
        pad = next(s for s in link.collision_shapes if isinstance(s, physx.PhysxCollisionShapeBox)
                   and np.isclose(s.half_size[1], 0.001))  # robosuite's fingerpad_collision: 1 mm thick
        centres.append(np.asarray((link.entity_pose * pad.local_pose).p, dtype=np.float64))
    closing = quat_to_matrix(v.ee_poses()[:1, 3:])[0][:, 0]
    return abs(float((centres[0] - centres[1]) @ closing)) - 2 * 0.001


def close_and_watch(scene, on_substep, steps: int = 20) -> dict[str, float]:
    """Close the gripper fully for `steps` control steps; the fastest gripper joint at a control step's end (what
    the executor's velocity bound sees) and within any substep, and the worst linkage coupling error."""
    v = scene.robots
    g = v.description.gripper
    worst = {"step": 0.0, "substep": 0.0, "coupling": 0.0}

    def watch(k: int) -> None:
        on_substep(k)
        worst["substep"] = max(worst["substep"], float(np.abs(v.gripper_velocities()).max()))
        worst["coupling"] = max(worst["coupling"], float(g.coupling_error(v.gripper_positions()[0])))

    v.set_gripper(np.ones(1))
    for _ in range(steps):
        scene.step(watch)
        worst["step"] = max(worst["step"], float(np.abs(v.gripper_velocities()).max()))
    return worst


@pytest.mark.parametrize("robot_name", ["ur5e", "kinova3"])
def test_the_robotiq_four_bar_is_the_parallelogram_of_the_mimic_couplings(robot_name):
    """The PhysX loop closures pin each inner knuckle's far end to its inner finger; at every closure of the other
    backends' joint couplings (GripperDescription.positions) both links put that corner at the same point."""
    from flexbench.robots import robot
    from flexbench.robots.check import make_robot_scene
    from flexbench_sapien.robot import FOUR_BARS, four_bar_corners

    desc = robot(robot_name)
    scene = make_robot_scene("sapien", robot_name, np.zeros((1, 4)))
    try:
        v = scene.robots
        art = v.arts[0]
        corners = four_bar_corners(art, desc)
        assert len(corners) == len(FOUR_BARS[desc.gripper.name]) == 2
        path = []
        for closure in np.linspace(0.0, 1.0, 9):
            v.set_joint_state([0], np.array([desc.home]), gripper_q=desc.gripper.positions(closure)[None])
            for bar, on_bar, coupler, on_coupler in corners:
                gap = np.linalg.norm(np.subtract((bar.entity_pose * on_bar).p, (coupler.entity_pose * on_coupler).p))
                assert gap < 1e-5, f"{bar.name} / {coupler.name} corner {gap * 1000:.3f} mm apart at closure {closure}"
            path.append(np.asarray((corners[0][0].entity_pose * corners[0][1]).p))
        assert np.linalg.norm(path[-1] - path[0]) > 0.03  # the corner swings with the stroke (the poses are current)
    finally:
        scene.close()


@pytest.mark.parametrize("robot_name", ["ur5e", "kinova3"])
def test_the_robotiq_closes_on_nothing_and_on_a_fixed_box_within_the_velocity_bound(robot_name):
    """Closing on nothing reaches the closed stroke; closing on a static box stops the pads at its faces with the
    linkage coupled and every gripper joint well inside the executor's velocity bound. With the URDF loader's mimic
    tendons (PhysX springs of 1e5 N m/rad, undamped) a 2 cm box broke the coupling by 3.2 rad, the fingers reached
    2900 rad/s within a substep and 205 rad/s at a step's end, and the pads closed through the box."""
    from flexbench.backends.robot_view import VELOCITY_BOUND

    for width in (None, 0.02, 0.04):
        scene, _box, hold = robotiq_around_box(robot_name, width)
        try:
            v = scene.robots
            g = v.description.gripper
            worst = close_and_watch(scene, hold)
            driven = v.gripper_positions()[0, [g.joint_names.index(j) for j in g.driven]]
            where = f"{robot_name}, box {width} m: {worst}, driven joints at {driven.round(3).tolist()}"
            assert worst["step"] < VELOCITY_BOUND and worst["substep"] < 2 * VELOCITY_BOUND, where
            assert worst["coupling"] < 0.05, where
            if width is None:
                np.testing.assert_allclose(driven, g.closed_q, atol=0.01, err_msg=where)
            else:
                assert abs(pad_gap(v) - width) < 0.0015, f"{where}: pads {pad_gap(v) * 1000:.1f} mm apart"
        finally:
            scene.close()


def test_the_robotiq_holds_a_free_box_against_gravity():
    """A free 0.2 kg box 3 cm across, closed on at the TCP, stays between the pads (within 1 cm of the TCP) and does
    not slip in a 1 s hold after (within 1 mm in the TCP's frame); with the loader's mimic tendons it was thrown out
    (4-7 m away after 1 s). The world shift is no test: the OSC's TCP sags about 1 cm under the unmodelled load."""
    scene, box, hold = robotiq_around_box("ur5e", 0.03, free=True)
    try:
        v = scene.robots

        def box_in_tcp() -> np.ndarray:
            tcp = v.ee_poses()[0]
            return quat_to_matrix(tcp[None, 3:])[0].T @ (np.asarray(box.pose.p, dtype=np.float64) - tcp[:3])

        worst = close_and_watch(scene, hold, steps=5)
        closed = box_in_tcp()
        for _ in range(20):
            scene.step(hold)
        slip = float(np.linalg.norm(box_in_tcp() - closed))
        assert np.linalg.norm(closed) < 0.01, f"the box is {np.linalg.norm(closed) * 1000:.1f} mm from the TCP ({worst})"
        assert slip < 0.001, f"the box slipped {slip * 1000:.2f} mm between the pads in 1 s"
        assert 0.025 < pad_gap(scene.robots) < 0.031, pad_gap(scene.robots)
    finally:
        scene.close()
