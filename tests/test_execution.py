"""The robot executor: grasp proposals, placement, IK through a backend's RobotView, and whole trials (grasp,
probe, estimate, policy through the OSC) on every backend, with a failure reason on every failed trial."""

from __future__ import annotations

import math

import numpy as np
import pytest
from typer.testing import CliRunner

from flexbench.cli.main import app
from flexbench.evaluation.results import FAILURE_REASONS, read_results
from flexbench.execution import ExecConfig, execute_object, propose_grasps
from flexbench.execution.evaluate import evaluate_with_robot, failure_counts
from flexbench.estimation import set_open_fraction
from flexbench.execution.executor import HANDLE_HEIGHT, PRE_GRASP, Execution, build_robot_scene, placement
from flexbench.execution.grasp import (FACE_CLEARANCE, GRIPPER_STROKE, GRIPPER_TIP, IKConfig, _handle_triangles,
                                      rotation_vector, solve_ik, world_pose)
from flexbench.execution.path import PATH_MARGIN, PATH_STEPS, path_reachable
from flexbench.geometry import quat_to_matrix
from flexbench.learn.policy import AnalyticPolicy
from flexbench.objects.loader import load_object
from flexbench.objects.splits import load_split
from flexbench.robots import robot


def bundled(object_id: str):
    entry = next(e for e in load_split("default", "test") if e.id == object_id)
    return load_object(entry.path, target_link=entry.link, joint_type=entry.joint_type, scale=entry.scale,
                       category=entry.category)


@pytest.fixture(scope="module")
def cabinet():
    return bundled("cabinet_s2_000")


@pytest.fixture(scope="module")
def microwave():
    return bundled("microwave_s2_000")


def test_grasp_proposals_are_antipodal_pairs_across_the_approach(cabinet, microwave):
    for obj in (cabinet, microwave):
        grasps = propose_grasps(obj, GRIPPER_STROKE["PandaGripper"])
        assert grasps, obj.anno_id
        normal = obj.handle_normal / np.linalg.norm(obj.handle_normal)
        for g in grasps:
            assert abs(np.degrees(np.arccos(np.clip(-g.approach @ normal, -1, 1))) - g.tilt) < 1e-6
            assert abs(g.closing @ g.approach) < 1e-9 and g.tilt <= 60.0
            assert 0.004 <= g.width <= GRIPPER_STROKE["PandaGripper"] - 0.02 and 0.7 <= g.quality <= 1.0
        assert grasps[0].tilt == 0.0 and {g.tilt for g in grasps} == {0.0, 30.0, 60.0}
        ranks = [(g.tilt, -round(g.quality, 2)) for g in grasps]  # straight approaches first, best quality first
        assert ranks == sorted(ranks)
        R = quat_to_matrix(grasps[0].pose()[3:])
        assert np.allclose(R[:, 2], grasps[0].approach) and np.allclose(R[:, 0], grasps[0].closing)
    # the Robotiq's fingertips reach 18 mm past its TCP: a straight grasp keeps them off the face behind the knob
    tip = GRIPPER_TIP["Robotiq85Gripper"]
    face = max(p @ -cabinet.handle_normal for p in _handle_triangles(cabinet)[0])
    for g in propose_grasps(cabinet, GRIPPER_STROKE["Robotiq85Gripper"], tip):
        if g.tilt == 0.0:
            assert face - g.position @ g.approach >= tip + FACE_CLEARANCE - 1e-9


def test_placement_turns_the_handle_towards_the_arm(cabinet, microwave):
    for obj, distance in ((cabinet, 0.9), (microwave, 0.7)):
        poses = placement(obj, np.array([0.0]), np.zeros((1, 3)))
        yaw = poses[0, 3]
        T = obj.link_transform(obj.target_link)
        c, s = math.cos(yaw), math.sin(yaw)
        Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        normal = Rz @ T[:3, :3] @ obj.handle_normal
        assert normal[0] < -0.95 * np.linalg.norm(normal), normal  # facing the arm at the origin (along -x)
        handle = Rz @ (T[:3, :3] @ obj.handle_points.mean(axis=0) + T[:3, 3]) + poses[0, :3]
        assert abs(handle[2] - HANDLE_HEIGHT) < 1e-9 and poses[0, 0] == distance


def test_rotation_vector_does_not_vanish_at_half_turns():
    half_turn = np.array([0.0, 0.0, 0.0, 1.0])  # 180 deg about z
    assert np.allclose(rotation_vector(half_turn, np.array([1.0, 0.0, 0.0, 0.0])), [0.0, 0.0, math.pi])


def test_ik_through_the_view_reaches_a_pose_the_arm_can_take(cabinet):
    """A pose read from the arm at a known configuration is found again from home, on MuJoCo's kinematics."""
    backend = build_robot_scene(cabinet, ExecConfig(robot="ur5e"), np.zeros(1))
    try:
        view, desc = backend.robots, robot("ur5e")
        q_known = np.asarray(desc.home) + np.array([0.3, -0.2, 0.2, 0.1, -0.2, 0.3])
        view.set_joint_state([0], q_known[None])
        target = view.ee_poses().copy()
        q, ok = solve_ik(view, np.array([0]), target, np.array([desc.home]))
        assert ok.tolist() == [True]
        assert np.linalg.norm(view.ee_poses()[0, :3] - target[0, :3]) < 0.005
        assert np.allclose(world_pose(np.array([[0, 0, 0, 1.0, 0, 0, 0]]), target)[0], target[0])
        turned = target.copy()
        turned[0, 3:] = [0.0, 1.0, 0.0, 0.0]  # the hand upside down there: position-only IK ignores it
        assert solve_ik(view, np.array([0]), turned, np.array([desc.home]), IKConfig(orient=False))[1].tolist() == [True]
        assert np.linalg.norm(view.ee_poses()[0, :3] - target[0, :3]) < 0.005
    finally:
        backend.close()


@pytest.mark.parametrize("backend", ["mujoco", "pybullet", "sapien"])
def test_a_grasped_drawer_opens_through_the_arm(backend, cabinet):
    """Two Panda trials on a drawer facing the arm (yaw in [-0.4, 0.2]): every trial ends in success or in a
    failure whose reason the results schema counts, and at least one trial opens the drawer to 80 %."""
    config = ExecConfig(robot="panda", backend=backend, trials=2, probe_steps=20, episode_steps=60,
                        yaw_range=(-0.4, 0.2))
    batch = execute_object(AnalyticPolicy(), cabinet, config)
    prefixes = {f.partition(":")[0] for f in batch.failures if f}
    assert prefixes <= set(FAILURE_REASONS), batch.failures
    assert all(bool(ok) == (f == "") for ok, f in zip(batch.metrics.success, batch.failures))
    assert batch.metrics.success.any(), batch.failures
    assert (batch.metrics.open_fraction[batch.metrics.success] >= 0.8).all()


def test_a_scene_that_cannot_be_built_is_a_failed_trial_with_its_reason(cabinet):
    batch = execute_object(AnalyticPolicy(), cabinet, ExecConfig(backend="no_such_backend", trials=3))
    assert batch.failures == [batch.failures[0]] * 3 and batch.failures[0].startswith("sim_error: ")
    assert not batch.metrics.success.any()


def test_robot_rows_carry_robot_grasp_mode_and_every_failure(cabinet):
    config = ExecConfig(backend="no_such_backend", trials=2, start_open=0.4)
    run = evaluate_with_robot(AnalyticPolicy(), [cabinet], config, seeds=2)
    assert run.robot == "panda" and run.grasp_mode == "grasp+open0.4"
    assert sum(failure_counts(run).values()) == 4


def test_cli_refuses_an_unknown_robot_in_one_line():
    result = CliRunner().invoke(app, ["eval", "--policy", "analytic", "--robot", "nao", "--split", "train",
                                      "--trials", "1", "--seeds", "1"])
    assert result.exit_code == 2
    assert "unknown robot 'nao'" in result.output and "Traceback" not in result.output


def test_an_arm_beyond_the_velocity_bound_fails_its_trial_only(cabinet):
    backend = build_robot_scene(cabinet, ExecConfig(), np.zeros(2))
    try:
        run = Execution(backend, AnalyticPolicy(), ExecConfig(trials=2))
        desc = backend.robots.description
        backend.robots.set_joint_state([1], np.array([desc.home]), qd=np.full((1, desc.dof), 80.0))
        run.step()
        assert run.failure[0] == "" and run.failure[1].startswith("sim_error: unstable")
        assert run.active.tolist() == [True, False]
    finally:
        backend.close()


def test_cli_robot_eval_writes_rows_with_robot_and_grasp_mode(tmp_path):
    result = CliRunner().invoke(app, ["eval", "--policy", "analytic:prismatic", "--robot", "panda", "--split", "train",
                                      "--trials", "1", "--seeds", "1", "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    (row,) = read_results(tmp_path / "results_raw.csv")
    assert (row.robot, row.grasp_mode, row.object_id, row.n_episodes) == ("panda", "grasp", "cabinet_s1_000", 1)
    assert row.n_success + sum(getattr(row, f"fail_{reason}") for reason in FAILURE_REASONS) == 1


@pytest.mark.parametrize("backend", ["mujoco", "pybullet", "sapien"])
def test_an_attached_drawer_opens_with_the_gripper_open(backend, cabinet):
    """--grasp attach: after the approach every reachable trial's TCP is welded to the drawer (the gripper left
    open, no closing test) and the drawer opens to 80 % through the weld."""
    config = ExecConfig(robot="panda", backend=backend, grasp="attach", trials=2, probe_steps=20, episode_steps=60,
                        yaw_range=(-0.4, 0.2))
    scene = build_robot_scene(cabinet, config, np.array([-0.3, -0.1]))
    try:
        run = Execution(scene, AnalyticPolicy(), config)
        run.grasp()
        view = scene.robots
        assert run.active.all() and view.attached().tolist() == [True, True], run.failure
        gripper = view.description.gripper
        np.testing.assert_allclose(view.gripper_positions(), np.tile(gripper.positions(0.0), (2, 1)), atol=2e-3)
        metrics = run.run_policy(*run.estimate())
        assert metrics.success.all(), run.failure
        assert (metrics.open_fraction >= 0.8).all()
    finally:
        scene.close()


def test_attach_rows_read_attach_and_a_bad_grasp_mode_is_refused_in_one_line(cabinet):
    run = evaluate_with_robot(AnalyticPolicy(), [cabinet], ExecConfig(backend="no_such_backend", grasp="attach",
                                                                      trials=1, start_open=0.4))
    assert run.grasp_mode == "attach+open0.4"
    result = CliRunner().invoke(app, ["eval", "--policy", "analytic", "--robot", "panda", "--grasp", "weld",
                                      "--split", "train", "--trials", "1", "--seeds", "1"])
    assert result.exit_code == 2, result.output
    assert "expected one of grasp, attach, got 'weld'" in result.output and "Traceback" not in result.output


def test_a_broken_weld_is_a_lost_grasp(cabinet):
    """In attach mode the drift test still runs: both hands pulled 10 cm back towards their arms, the trial whose
    weld is gone (detached here) is `grasp_lost`; the welded one, which pulls its drawer along, is not."""
    config = ExecConfig(grasp="attach", trials=2)
    scene = build_robot_scene(cabinet, config, np.array([-0.3, -0.1]))
    try:
        run = Execution(scene, AnalyticPolicy(), config)
        run.grasp()
        scene.robots.detach([1])
        ee = scene.robots.ee_poses()
        run.osc.set_targets(ee[:, :3] - [0.10, 0.0, 0.0], ee[:, 3:].copy())
        for _ in range(20):
            run.step()
        run.check_grasp()
        assert run.failure == ["", "grasp_lost: the handle slipped out of the gripper"], run.failure
    finally:
        scene.close()


@pytest.fixture(scope="module")
def dishwasher():
    return bundled("dishwasher_s2_000")


def test_a_grasp_path_holds_the_grasp_on_the_opening_link_clear_of_the_limits(dishwasher):
    """The path's configurations put the TCP on the chosen grasp, carried by the link, at each of its open
    fractions, every joint PATH_MARGIN clear of its limits; the follower's posture is the path's configuration at
    each path point and the mean of two neighbours midway between them."""
    config = ExecConfig(grasp="attach", trials=1)
    scene = build_robot_scene(dishwasher, config, np.array([-0.22]))
    try:
        view, desc = scene.robots, scene.robots.description
        candidates = propose_grasps(dishwasher, GRIPPER_STROKE["PandaGripper"], GRIPPER_TIP["PandaGripper"])
        path = path_reachable(scene, candidates, np.array([desc.home]), PRE_GRASP, 0.0, 0.8, np.array([True]))
        assert path.chosen[0] >= 0
        assert np.minimum(path.q - desc.lower, desc.upper - path.q).min() >= PATH_MARGIN
        local = candidates[path.chosen[0]].pose()[None]
        for fraction, q, tcp in zip(np.linspace(0.0, 0.8, PATH_STEPS), path.q[0], path.tcp[0]):
            set_open_fraction(scene, float(fraction))
            view.set_joint_state([0], q[None])
            target = world_pose(scene.link_poses(), local)
            np.testing.assert_allclose(view.ee_poses()[0, :3], target[0, :3], atol=5e-3)
            np.testing.assert_allclose(tcp, target[0, :3], atol=1e-9)
        run = Execution(scene, AnalyticPolicy(), config)
        run.path, run.on_path = path, np.array([True])
        for j in range(PATH_STEPS):
            run.follow_path(path.tcp[:, j])
            np.testing.assert_allclose(run.osc.posture, path.q[:, j], atol=1e-9)
        run.follow_path(path.tcp[:, :2].mean(axis=1))
        np.testing.assert_allclose(run.osc.posture, path.q[:, :2].mean(axis=1), atol=1e-9)
    finally:
        scene.close()


def test_an_attached_door_opens_where_the_first_reachable_grasp_stalls_the_arm(dishwasher):
    """dishwasher_s2_000 at yaw -0.22: the first proposal passing IK at the closed door left the Panda's joints 4 and 7
    at their limits at 0.40 open (timeout); the grasp chosen along its path and the posture following it open it."""
    config = ExecConfig(grasp="attach", trials=1, yaw_range=(-0.22, -0.22))
    batch = execute_object(AnalyticPolicy(), dishwasher, config)
    assert batch.metrics.success.all(), (batch.failures, batch.metrics.open_fraction)


def test_a_failed_trial_whose_grasp_no_ik_path_holds_to_the_success_fraction_says_so(microwave):
    """The microwave turned side-on (yaw -1.3) has a grasp at the closed door but none IK holds to 80 % open: its
    failure names that beside the reason; the same failure facing the arm (yaw -0.3, a path exists) does not."""
    config = ExecConfig(trials=2)
    scene = build_robot_scene(microwave, config, np.array([-0.3, -1.3]))
    try:
        run = Execution(scene, AnalyticPolicy(), config)
        run.grasp()
        assert run.path.chosen[0] >= 0 and run.path.chosen[1] < 0, run.path.chosen
        run.failure = ["", ""]
        run.active[:] = True
        run.fail(np.array([0, 1]), "timeout")
        assert run.reasons(np.array([False, False])) == ["timeout", "timeout: no grasp stays in IK to 80% open"]
        assert run.reasons(np.array([True, False]))[0] == ""
    finally:
        scene.close()


def test_the_hands_roll_about_the_held_bar_is_left_free():
    """free_about_bar drops the part of the orientation target's rotation about the hand's y axis (along the held
    bar) and keeps the rest: the target turned 0.4 rad about y and 0.2 about x from the hand becomes the hand turned
    about x alone; a target with no y part is left as it was."""
    from flexbench.control.osc import relative_quat
    from flexbench.execution.executor import free_about_bar
    from flexbench.execution.grasp import rotation_vector
    from flexbench.geometry import rotation_vector_quat

    current = rotation_vector_quat(np.array([[0.0, 0.0, 0.7], [-1.1 / np.sqrt(2), -1.1 / np.sqrt(2), 0.0]]))
    y = np.array([quat_to_matrix(q[None])[0][:, 1] for q in current])
    x = np.array([quat_to_matrix(q[None])[0][:, 0] for q in current])
    rotvec = 0.4 * y + 0.2 * x
    step = rotation_vector_quat(rotvec)
    target = relative_quat(step, current * np.array([1.0, -1.0, -1.0, -1.0]))  # step * current
    freed = free_about_bar(target, current)
    assert np.allclose(rotation_vector(freed, current), 0.2 * x, atol=1e-9)
    no_roll = relative_quat(rotation_vector_quat(0.2 * x), current * np.array([1.0, -1.0, -1.0, -1.0]))
    assert np.allclose(np.abs(np.sum(free_about_bar(no_roll, current) * no_roll, axis=1)), 1.0)
