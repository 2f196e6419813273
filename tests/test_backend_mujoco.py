"""MuJoCo-specific checks: the built MjModel carries the object's physics, the force semantics are exact, limits
hold, reads are current, instances are independent. Cross-backend conformance lives in test_backend_conformance."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import mujoco
import numpy as np
import pytest

from flexbench.backends import BackendError, ObjectPlacement, ProbeBody, SceneSpec, SimConfig, make_backend
from flexbench.backends.consistency import joint_axes, opening_directions
from flexbench.backends.conformance import nested_drawer
from flexbench.backends.testing import box_part, build, check_object_views, contact_object
from flexbench.geometry import quat_to_matrix, transform_points, yaw_matrix
from flexbench.objects.generate import generate_object
from flexbench.objects.loader import load_object
from flexbench.objects.model import ArticulatedObject, Joint, Link, MeshPart, PhysicsSpec
from flexbench.robots import ROBOTS
from flexbench.robots.check import make_robot_scene
from flexbench_mujoco import MujocoBackend
from flexbench_mujoco.scene import OBJECT_CONAFFINITY

from _samples import OVEN_7179
from conftest import box_obj

POSE = np.array([[0.5, 0.2, 0.1, 0.4]])


def cabinet(kind: str, upper: float, physics: PhysicsSpec = PhysicsSpec()) -> ArticulatedObject:
    """A box cabinet with a drawer sliding along +x, or a door hinged about z at its left edge."""
    origin = np.eye(4)
    if kind == "prismatic":
        origin[:3, 3] = (0.3, 0.0, 0.4)
        child, axis, handle = box_part((-0.25, -0.25, -0.1), (0.02, 0.25, 0.1)), (1.0, 0.0, 0.0), (0.02, 0.0, 0.0)
    else:
        origin[:3, 3] = (0.3, -0.3, 0.4)
        child, axis, handle = box_part((0.0, 0.0, -0.3), (0.02, 0.5, 0.3)), (0.0, 0.0, 1.0), (0.02, 0.45, 0.0)
    return ArticulatedObject(
        name=f"box_{kind}", folder=Path(f"box_{kind}"), category="cabinet", anno_id="0",
        links={"base": Link("base", collisions=[box_part((-0.3, -0.3, 0.0), (0.3, 0.3, 0.8))]),
               "door": Link("door", collisions=[child])},
        joints=[Joint("hinge", kind, "base", "door", origin, np.array(axis), 0.0, upper)],
        base_link="base", target_joint="hinge", scale=1.0, physics=physics,
        handle_points=np.array([handle]), handle_normal=np.array([1.0, 0.0, 0.0]),
        bbox_min=np.array([-0.3, -0.3, 0.0]), bbox_max=np.array([0.6, 0.3, 0.8]),
    )


def built(objects: list[ArticulatedObject], poses: np.ndarray, config: SimConfig | None = None) -> MujocoBackend:
    backend = make_backend("mujoco", config)
    backend.build(objects, poses)
    return backend


def test_registered_and_versioned() -> None:
    backend = make_backend("mujoco")
    assert isinstance(backend, MujocoBackend) and backend.name == "mujoco"
    assert backend.simulator_version() == "mujoco 3.9.0"


@pytest.mark.parametrize("kind", ["prismatic", "revolute"])
def test_model_carries_the_physics_spec(kind: str) -> None:
    physics = PhysicsSpec(movable_link_mass=2.5, prismatic_damping=3.0, revolute_damping=0.7, joint_friction=0.2)
    obj = cabinet(kind, 1.0, physics)
    b = built([obj], POSE)
    m, dof = b.model, b.index.dof_adr[0]
    assert m.body_mass[b.index.moving_body[0]] == pytest.approx(2.5)
    assert m.dof_damping[dof] == pytest.approx(3.0 if kind == "prismatic" else 0.7)
    assert m.dof_frictionloss[dof] == pytest.approx(0.2)
    assert m.dof_armature[dof] == 0.0
    # Mass matrix from the explicit inertia alone: the mesh geoms add nothing.
    assert m.dof_M0[dof] == pytest.approx(obj.sim_model().effective_inertia, rel=1e-9)
    assert m.jnt_range[b.index.joint[0]].tolist() == pytest.approx([0.0, 1.0])


@pytest.mark.parametrize("kind", ["prismatic", "revolute"])
def test_constant_force_matches_the_damped_solution(kind: str) -> None:
    """Gravity off, a world force held at a world point: q(t) = tau/c (t - M/c (1 - exp(-c t / M)))."""
    obj = cabinet(kind, 100.0)
    b = built([obj], POSE)
    force = np.array([[-3.0, 2.0, 1.0]]) if kind == "revolute" else np.array([[3.0, -2.0, 1.0]])
    R = yaw_matrix(POSE[0, 3])
    axis = R @ obj.target.axis
    point = transform_points(b.link_poses(), obj.handle_points[:1])
    origin = b.link_poses()[0, :3]
    tau = force[0] @ axis if kind == "prismatic" else np.cross(point[0] - origin, force[0]) @ axis
    assert tau > 0.5
    M, c = obj.sim_model().effective_inertia, obj.physics.prismatic_damping if kind == "prismatic" else obj.physics.revolute_damping
    q = []
    for _ in range(40):
        if kind == "prismatic":  # keep the point on the drawer; a prismatic joint's tau does not depend on it
            point = transform_points(b.link_poses(), obj.handle_points[:1])
        b.apply_force(force, point)
        b.step()
        q.append(b.joint_positions()[0])
    t = 0.05 * np.arange(1, 41)
    expected = tau / c * (t - M / c * (1 - np.exp(-c * t / M)))
    np.testing.assert_allclose(q, expected, atol=1e-3 * expected.max())


def test_generalized_force_equals_mj_applyFT() -> None:
    objs = [cabinet("prismatic", 0.3), cabinet("revolute", 1.5), cabinet("revolute", 1.5)]
    poses = np.array([[0.0, 0.0, 0.0, 0.3], [2.0, 1.0, 0.2, -2.0], [-2.0, 0.5, 0.0, 3.0]])
    b = built(objs, poses)
    b.set_joint_state(np.arange(3), np.array([0.1, 0.7, 1.2]))
    rng = np.random.default_rng(0)
    forces = rng.normal(size=(3, 3)) * 5
    points = transform_points(b.link_poses(), np.array([o.handle_points[0] for o in objs])) + rng.normal(size=(3, 3)) * 0.02
    b.apply_force(forces, points)
    d = mujoco.MjData(b.model)
    d.qpos[:] = b.data.qpos
    mujoco.mj_forward(b.model, d)
    expected = np.zeros(b.model.nv)
    for body, f, p in zip(b.index.moving_body, forces, points):
        mujoco.mj_applyFT(b.model, d, f, np.zeros(3), p, int(body), expected)
    np.testing.assert_allclose(b.data.qfrc_applied, expected, atol=1e-12)
    b.step()
    assert not b.data.qfrc_applied.any(), "held forces must be cleared after the step"


@pytest.fixture(scope="module")
def generated(tmp_path_factory: pytest.TempPathFactory) -> dict[str, ArticulatedObject]:
    out = tmp_path_factory.mktemp("objects")
    return {c: load_object(generate_object(c, 0, 0, out)) for c in ("cabinet", "microwave")}


@pytest.mark.parametrize("category,held_limit", [("cabinet", 0.002), ("microwave", 0.01)])
def test_limits_hold_a_20_newton_push(generated: dict[str, ArticulatedObject], category: str, held_limit: float) -> None:
    """Read every 2 ms substep while pushing open, then closed, with 20 N along the opening direction at the
    handle. Held against a limit the joint stays within 2 mm / 0.01 rad of it; at impact it passes the limit by
    less than one substep of travel at its top speed (a soft limit reacts one substep after contact)."""
    obj = generated[category]
    b = built([obj], POSE, SimConfig(control_dt=0.002, substeps=1))
    axes, revolute = joint_axes([obj])
    q, qd = np.zeros(1000), np.zeros(1000)
    for step in range(1000):
        poses = b.link_poses()
        point = transform_points(poses, obj.handle_points[:1])
        sign = 1.0 if step < 500 else -1.0
        b.apply_force(sign * 20.0 * opening_directions(axes, revolute, poses, point), point)
        b.step()
        q[step], qd[step] = b.joint_positions()[0], b.joint_velocities()[0]
    lower, upper = obj.joint_range
    h = b.config.timestep
    assert abs(q[499] - upper) <= held_limit and abs(q[-1] - lower) <= held_limit
    assert q[:500].max() - upper <= np.abs(qd[:500]).max() * h
    assert lower - q[500:].min() <= np.abs(qd[500:]).max() * h


def test_reads_are_current_after_writes_and_steps() -> None:
    """Link poses equal the base pose composed with the object's own forward kinematics at the read q."""
    objs = [cabinet("prismatic", 0.3), cabinet("revolute", 1.5)]
    poses = np.array([[0.5, 0.2, 0.1, 0.4], [-1.0, 2.0, 0.0, -2.5]])
    b = built(objs, poses)

    def expected_poses() -> np.ndarray:
        out = []
        for obj, pose, q in zip(objs, poses, b.joint_positions()):
            T = obj.link_transform(obj.target_link, q)
            out.append((yaw_matrix(pose[3]) @ T[:3, 3] + pose[:3], yaw_matrix(pose[3]) @ T[:3, :3]))
        return out

    def check() -> None:
        for (p, R), got in zip(expected_poses(), b.link_poses()):
            np.testing.assert_allclose(got[:3], p, atol=1e-9)
            np.testing.assert_allclose(quat_to_matrix(got[3:]), R, atol=1e-9)

    check()
    b.set_joint_state(np.array([0, 1]), np.array([0.2, 1.0]), np.array([0.1, -0.5]))
    np.testing.assert_allclose(b.joint_positions(), [0.2, 1.0])
    np.testing.assert_allclose(b.joint_velocities(), [0.1, -0.5])
    check()
    b.step()
    assert b.joint_positions()[0] != pytest.approx(0.2)
    check()
    poses[1] = [3.0, -1.0, 0.3, 1.0]
    b.set_base_poses(np.array([1]), poses[1:])
    check()


def test_base_pose_change_turns_the_force_axes() -> None:
    """After a base turns by 90 degrees, a push along the old drawer axis does nothing, one along the new moves it."""
    obj = cabinet("prismatic", 0.3)
    b = built([obj], np.zeros((1, 4)))
    b.set_base_poses(np.array([0]), np.array([[1.0, 0.0, 0.0, np.pi / 2]]))
    for force, moves in (([5.0, 0.0, 0.0], False), ([0.0, 5.0, 0.0], True)):
        b.set_joint_state(np.array([0]), np.array([0.1]))
        b.apply_force(np.array([force]), b.link_poses()[:, :3].copy())
        b.step()
        assert (abs(b.joint_positions()[0] - 0.1) > 1e-3) == moves


def test_instances_never_collide_and_bit_0_stays_free() -> None:
    """Two instances in the same place: pushing one leaves the other at rest; with contact detection switched
    back on the overlapping geoms still produce no contact; no geom uses bit 0."""
    obj = cabinet("prismatic", 0.3)
    b = built([obj, obj], np.zeros((2, 4)))
    for _ in range(10):
        b.apply_force(np.array([[5.0, 0.0, 0.0], [0.0, 0.0, 0.0]]), b.link_poses()[:, :3].copy())
        b.step()
    assert b.joint_positions()[0] > 0.1 and b.joint_positions()[1] == 0.0
    b.model.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    mujoco.mj_forward(b.model, b.data)
    assert b.data.ncon == 0
    contype, conaffinity = b.model.geom_contype, b.model.geom_conaffinity
    assert not ((contype | conaffinity) & 1).any() and (conaffinity == OBJECT_CONAFFINITY).all()


def test_meshes_are_shared_between_instances_of_one_object() -> None:
    obj = cabinet("revolute", 1.5)
    b = built([obj] * 5, np.array([[i, 0.0, 0.0, 0.1 * i] for i in range(5)]))
    assert b.model.nmesh == 2 and b.model.ngeom == 10


def test_uncompilable_hull_gets_a_one_line_error_naming_the_object() -> None:
    obj = cabinet("prismatic", 0.3)
    line = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    obj.links["base"].collisions.append(MeshPart(Path("line.obj"), "line", line, np.zeros((0, 3), int), line, False))
    with pytest.raises(BackendError, match="box_prismatic") as info:
        built([obj], np.zeros((1, 4)))
    assert "\n" not in str(info.value)


def test_bare_loop_steps_the_same_model() -> None:
    """The bare loop and the step path, the same world force held at the same world point: the same trajectory."""
    objs, poses = [cabinet("prismatic", 0.3), cabinet("revolute", 1.5)], np.array([[0.0, 0.0, 0.0, 0.0], [2.0, 0.0, 0.0, 1.0]])
    b = built(objs, poses)
    points = transform_points(b.link_poses(), np.array([obj.handle_points[0] for obj in objs]))
    force = 2.0 * opening_directions(*joint_axes(objs), b.link_poses(), points)
    bare = MujocoBackend.bare_run(objs, poses, 8, force)
    q = []
    for _ in range(8):
        b.apply_force(force, points)
        b.step()
        q.append(b.joint_positions().copy())
    assert bare.steps_per_s > 0 and np.abs(bare.q[-1]).min() > 1e-3, "the force should move both joints"
    np.testing.assert_allclose(bare.q, np.array(q), rtol=0, atol=1e-12)


def full_scene(obj: ArticulatedObject, **options: object) -> MujocoBackend:
    backend = make_backend("mujoco")
    backend.build_scene(SceneSpec((ObjectPlacement(obj, tuple(POSE[0])),), mode="full", **options))
    return backend


@pytest.mark.parametrize("other_joints,joints", [("locked", ["i0/door_hinge"]),
                                                 ("free", ["i0/door_hinge", "i0/drawer_slide", "i0/spare_slide"])])
def test_full_scene_has_a_body_per_link_and_the_joints_it_should(other_joints: str, joints: list[str]) -> None:
    obj = contact_object("door")
    b = full_scene(obj, other_joints=other_joints)
    m = b.model
    assert [m.body(k).name for k in range(m.nbody)] == ["world", "i0/root", "i0/door", "i0/drawer", "i0/spare"]
    assert [m.joint(k).name for k in range(m.njnt)] == joints
    moving = b.index.moving_bodies[0]
    assert m.body_mass[moving].sum() == pytest.approx(obj.physics.movable_link_mass)
    assert m.body_mass.sum() == pytest.approx(obj.physics.movable_link_mass + obj.physics.static_link_mass)
    assert (m.geom_contype == 0).all() and (m.geom_conaffinity == OBJECT_CONAFFINITY).all()
    assert (m.geom_priority == 1).all() and (m.geom_friction[:, 0] == obj.physics.contact_friction).all()
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT, "nothing can touch: no collision pass"
    probe = ProbeBody("sphere", (0.05, 0.05, 0.05), 1.0, (3.0, 0.0, 0.0))
    assert not full_scene(obj, probes=(probe,)).model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    assert m.dof_M0[b.index.dof_adr[0]] == pytest.approx(obj.sim_model().effective_inertia, rel=1e-9)


def test_native_scene_keeps_mujoco_defaults(minimal_object: Path) -> None:
    """MuJoCo's URDF compiler: masses from the mesh volume at density 1000, no damping or friction, default soft
    limits and contact bits; the physics report reads them back."""
    obj = load_object(minimal_object)
    b = make_backend("mujoco")
    b.build_scene(SceneSpec((ObjectPlacement(obj, tuple(POSE[0])),), mode="native"))
    m, dof = b.model, b.index.dof_adr[0]
    (report,) = b.physics_report()
    drawer_volume = 0.8 * 0.4 * 0.9 * obj.scale**3  # the minimal object's drawer box, scaled
    assert m.body_mass[b.index.moving_body[0]] == pytest.approx(1000.0 * drawer_volume, rel=1e-6)
    assert report.effective_inertia == pytest.approx(1000.0 * drawer_volume, rel=1e-6)
    assert report.damping == 0.0 and report.joint_friction == 0.0 and report.contact_friction == 1.0
    assert report.limit == "soft constraint: solref timeconst 0.02 s, dampratio 1; solimp 0.9..0.95"
    assert (m.geom_contype == 1).all()


def test_native_scene_names_the_file_of_a_refused_mesh() -> None:
    obj = load_object(OVEN_7179, target_link="link_3")
    with pytest.raises(BackendError, match=r"7179/mobility.urdf: MuJoCo's URDF compiler refused the file: .*coplanar") as info:
        make_backend("mujoco").build_scene(SceneSpec((ObjectPlacement(obj, (0.0, 0.0, 0.0, 0.0)),), mode="native"))
    assert "\n" not in str(info.value)


def test_set_physics_keeps_the_simulation_state_and_updates_derived_masses() -> None:
    obj = cabinet("revolute", 1.5)
    b = built([obj, obj], np.array([[0.0, 0.0, 0.0, 0.0], [2.0, 0.0, 0.0, 0.5]]))
    b.set_joint_state(np.arange(2), np.array([0.3, 0.4]), np.array([0.5, -0.2]))
    b.step()
    q, qd = b.joint_positions().copy(), b.joint_velocities().copy()
    b.set_physics(np.array([1]), moving_mass=np.array([4.0]), damping=np.array([2.0]))
    np.testing.assert_array_equal(b.joint_positions(), q)
    np.testing.assert_array_equal(b.joint_velocities(), qd)
    dof = b.index.dof_adr
    assert b.model.dof_M0[dof[1]] == pytest.approx(4.0 * b.model.dof_M0[dof[0]] / obj.physics.movable_link_mass)
    assert b.model.dof_damping[dof].tolist() == [obj.physics.revolute_damping, 2.0]


def test_on_substep_sees_the_state_of_each_substep() -> None:
    b = built([cabinet("prismatic", 0.3)], POSE)
    b.set_joint_state(np.array([0]), np.array([0.1]), np.array([0.2]))
    seen = []
    b.step(on_substep=lambda k: seen.append(float(b.data.qpos[b.index.qpos_adr[0]])))
    assert len(seen) == b.config.substeps and seen[0] == 0.1
    assert np.all(np.diff(seen) > 0) and b.joint_positions()[0] > seen[-1]


def test_free_joints_above_the_target_start_at_their_lower_limit(minimal_object: Path) -> None:
    """A button on the drawer as the target: with free other joints the drawer's joint (above the target link) is a
    joint of the full and native scenes, built at its lower limit (0.1 here), and every link follows the kinematics."""
    urdf = minimal_object / "mobility.urdf"
    text = urdf.read_text().replace('<limit lower="0" upper="0.4"/>', '<limit lower="0.1" upper="0.4"/>')
    urdf.write_text(text.replace("</robot>", """  <link name="link_2">
    <collision><origin xyz="0 0 0.5"/><geometry><mesh filename="textured_objs/button.obj"/></geometry></collision>
  </link>
  <joint name="joint_2" type="prismatic">
    <origin xyz="0 0 0"/><axis xyz="0 0 1"/><child link="link_2"/><parent link="link_0"/><limit lower="0" upper="0.02"/>
  </joint>
</robot>"""))
    (minimal_object / "semantics.txt").write_text("link_0 slider drawer\nlink_1 static cabinet_body\nlink_2 slider button\n")
    (minimal_object / "textured_objs" / "button.obj").write_text(box_obj((-0.05, -0.05, 0.0), (0.05, 0.05, 0.05)))
    obj = load_object(minimal_object, target_link="link_2")
    for mode in ("full", "native"):
        scene = build("mujoco", [obj], mode, other_joints="free")
        assert [scene.backend.model.joint(k).name for k in range(scene.backend.model.njnt)] == ["i0/joint_0", "i0/joint_2"]
        scene.reset(0.5)
        check_object_views(scene)
        assert scene.backend.object_joint_positions()[0, 0] == pytest.approx(0.1 * obj.scale)


def test_a_force_above_free_joints_is_mj_applyFT_every_substep_and_cleared() -> None:
    """The nested drawer with its carriage free: one step of the backend's wrench path moves every joint as
    mj_applyFT of the held force at the held point, recomputed every substep, does; afterwards no wrench remains."""
    obj = nested_drawer()
    scene = build("mujoco", [obj], "full", other_joints="free")
    b = scene.backend
    m, reference = b.model, mujoco.MjData(b.model)
    reference.qpos[:] = b.data.qpos
    force = np.array([1.5, 0.7, 0.3])
    point = transform_points(b.link_poses(), obj.handle_points[0][None])
    b.apply_force(force[None], point)
    b.step()
    body, qfrc = int(b.index.moving_body[0]), np.zeros(m.nv)
    for _ in range(b.config.substeps):
        mujoco.mj_step1(m, reference)
        qfrc[:] = 0.0
        mujoco.mj_applyFT(m, reference, force, np.zeros(3), point[0], body, qfrc)
        reference.qfrc_applied[:] = qfrc
        mujoco.mj_step2(m, reference)
    np.testing.assert_allclose(b.data.qpos, reference.qpos, atol=1e-12)
    assert (np.abs(b.data.qpos) > 1e-4).all()  # both joints moved
    assert not b.data.xfrc_applied.any() and not b.data.qfrc_applied.any()


@pytest.mark.parametrize("name", ROBOTS)
def test_mujoco_batched_reads_equal_mujocos_own_jacobian_and_inertia(name: str) -> None:
    """The view's J (hinge axes x lever arms, all arms at once) and arm inertia block (a gather from the sparse qM)
    equal mj_jacBody at the TCP and mj_fullM, for yawed arms at random q and qd."""
    scene = make_robot_scene("mujoco", name, np.array([[0, 0, 0, 0], [1, 0, 0, 1.0], [0, 2, 0.3, -2.0]]))
    v, m, d = scene.robots, scene.model, scene.data
    rng = np.random.default_rng(4)
    dof = v.description.dof
    v.set_joint_state(np.arange(3), v.description.home + rng.uniform(-1, 1, (3, dof)), rng.normal(size=(3, dof)))
    mujoco.mj_step1(m, d)
    v.sync()
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, full, d.qM)
    for arm in range(3):
        dofs = v._arm_dadr[arm]
        jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        mujoco.mj_jacBody(m, d, jacp, jacr, v._ee_body[arm])
        np.testing.assert_allclose(v.jacobians()[arm], np.vstack([jacp, jacr])[:, dofs], atol=1e-12)
        np.testing.assert_array_equal(v.mass_matrices()[arm], full[np.ix_(dofs, dofs)])
        np.testing.assert_allclose(v.ee_twists()[arm], np.vstack([jacp, jacr]) @ d.qvel, atol=1e-12)
    scene.close()


def test_robot_step_reuses_the_last_mj_step1_only_while_nothing_changed(monkeypatch: pytest.MonkeyPatch) -> None:
    """A robot step's first substep skips mj_step1 when the previous step's last mj_step1 ran on the same state and
    model: bit-identical to always running it, through joint-state, physics, base-pose and direct MjData writes."""
    from flexbench.backends.testing_robots import robot_scene
    from flexbench.control import OSC

    b, reference = robot_scene("mujoco"), robot_scene("mujoco")
    reference._step1_current = lambda: False
    calls = []
    step1 = mujoco.mj_step1
    monkeypatch.setattr(mujoco, "mj_step1", lambda m, d: (calls.append(d), step1(m, d)))
    first = {}  # per backend: what mj_step1 computes, as the first substep's callback sees it

    def callback(x: MujocoBackend) -> Callable[[int], None]:
        osc, d = OSC(x.robots).substep_callback(), x.data

        def on_substep(k: int) -> None:
            if k == 0:
                first[x] = np.concatenate([d.qM, d.qfrc_bias, d.qfrc_passive, d.subtree_com.ravel(), d.cinert.ravel()])
            osc(k)

        return on_substep

    callbacks = [callback(x) for x in (b, reference)]
    writes = [lambda x: None, lambda x: None,
              lambda x: x.set_joint_state(np.arange(2), np.array([0.05, 0.1]), np.array([0.3, -0.2])),
              lambda x: x.set_physics(np.array([0, 1]), damping=np.array([5.0, 0.5])),
              lambda x: x.set_base_poses(np.array([1]), np.array([[0.0, 3.0, 0.0, 0.02]])),
              lambda x: x.data.qvel.__setitem__(x.robots._arm_dadr[0, 2], 0.1),
              lambda x: x.robots.set_joint_state(np.array([1]), np.add(x.robots.description.home, 0.05))]
    for k, write in enumerate(writes):
        for x, on_substep in zip((b, reference), callbacks):
            write(x)
            calls.clear()
            x.step(on_substep)
            if x is b and k == 1:  # a step after a step: the first substep reuses the last step's mj_step1
                assert len(calls) == b.config.substeps
        np.testing.assert_array_equal(first[b], first[reference])
        np.testing.assert_array_equal(b.data.qpos, reference.data.qpos)
        np.testing.assert_array_equal(b.robots.bias_forces(), reference.robots.bias_forces())


def test_mujoco_warnings_go_to_the_logger_not_a_log_file(tmp_path, monkeypatch, caplog):
    """An unstable simulation's warning is logged under flexbench.mujoco; no MUJOCO_LOG.TXT appears in the cwd."""
    import logging

    import mujoco

    import flexbench_mujoco  # noqa: F401  (installs the handler)

    monkeypatch.chdir(tmp_path)
    model = mujoco.MjModel.from_xml_string("<mujoco><worldbody><body><freejoint/><geom size='0.1'/></body></worldbody></mujoco>")
    data = mujoco.MjData(model)
    data.qvel[:] = 1e300
    with caplog.at_level(logging.WARNING, logger="flexbench.mujoco"):
        mujoco.mj_step(model, data)
    assert any("unstable" in r.getMessage().lower() for r in caplog.records), caplog.text
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
