"""Robots on every backend: descriptions, the URDF exporter and its cache, FK / inertia / bias agreement with
MuJoCo, the gripper drive and linkage, and bad input (unknown robot, NaN state, instability)."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from flexbench.backends import make_backend
from flexbench.backends.errors import BackendError
from flexbench.backends.scene import ObjectPlacement, RobotPlacement, SceneSpec
from flexbench.backends.testing import contact_object
from flexbench.backends.testing_robots import robot_scene
from flexbench.cli.main import app
from flexbench.robots import ROBOTS, RobotError, robot
from flexbench.robots.check import DYNAMICS_TOLERANCE, FK_TOLERANCE_DEG, FK_TOLERANCE_M, agreement, make_robot_scene
from flexbench_mujoco.robot_export import cache_root, compiled_robot, export_urdf, robosuite_init_qpos

BACKENDS = ("mujoco", "pybullet", "sapien")


def test_unknown_robot_names_the_known_ones() -> None:
    with pytest.raises(RobotError, match="unknown robot 'franka'; known robots: panda, ur5e, kinova3"):
        robot("franka")
    with pytest.raises(RobotError, match="unknown robot"):
        make_robot_scene("mujoco", "franka", np.zeros((1, 4)))


@pytest.mark.parametrize("name", ROBOTS)
def test_description_matches_robosuite(name: str) -> None:
    desc = robot(name)
    np.testing.assert_allclose(desc.home, robosuite_init_qpos(desc))
    model = compiled_robot(desc)
    for joint in desc.arm_joints + desc.gripper.joints:
        prefix = "gripper0_" if joint in desc.gripper.joints else "robot0_"
        j = model.joint(prefix + joint.name)
        if np.isfinite(joint.lower):
            np.testing.assert_allclose(model.jnt_range[j.id], [joint.lower, joint.upper])
        else:
            assert not model.jnt_limited[j.id]
    # passive joint terms are zero on every backend (robosuite injects them; URDF / PyBullet cannot carry them)
    assert not model.dof_armature.any() and not model.dof_damping.any() and not model.dof_frictionloss.any()


def test_exporter_writes_once_into_the_user_cache(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    desc = robot("kinova3")
    path = export_urdf(desc)
    assert path.parent.parent == cache_root() == tmp_path / "flexbench" / "robots"
    assert path.parent.name.startswith("kinova3-robosuite1.5.2-")
    first = path.stat().st_mtime_ns
    assert export_urdf(desc) == path and path.stat().st_mtime_ns == first
    text = path.read_text()
    assert text.count('type="continuous"') == 4  # Kinova joints 1, 3, 5, 7 are unlimited
    assert '<link name="eef">\n    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0"/>' in text
    assert text.count("<mimic ") == len(desc.gripper.mimic)
    assert not any(p.name.startswith(".") for p in path.parent.parent.iterdir())  # no staging folder left


@pytest.mark.parametrize("name", ROBOTS)
def test_kinematics_and_dynamics_agree_with_mujoco(name: str) -> None:
    for result in agreement(name, ["pybullet", "sapien"], configurations=1000, seed=1):
        assert result.fk_position_m <= FK_TOLERANCE_M, result
        assert result.fk_angle_deg <= FK_TOLERANCE_DEG, result
        assert result.mass_relative <= DYNAMICS_TOLERANCE, result
        assert result.bias_relative <= DYNAMICS_TOLERANCE, result


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("name", ROBOTS)
def test_gripper_closes_and_its_linkage_follows(name: str, backend: str) -> None:
    desc = robot(name)
    scene = make_robot_scene(backend, name, np.zeros((2, 4)) + [[0, 0, 0, 0], [1, 0, 0, 0]])
    v = scene.robots
    v.set_gripper(np.array([1.0, 0.5]))

    def hold(_k: int) -> None:
        v.set_arm_torques(v.bias_forces())

    for _ in range(20):
        scene.step(hold)
    for arm, closure in enumerate((1.0, 0.5)):
        expected = desc.gripper.positions(closure)
        # within the drive's steady-state sag (gravity on the fingers against kp) of the commanded closure
        np.testing.assert_allclose(v.gripper_positions()[arm], expected, atol=0.01 * max(np.abs(expected).max(), 1.0))
    assert not len(v.unstable())
    scene.close()


def test_bad_robot_input_is_rejected_and_instability_names_the_instance() -> None:
    scene = make_robot_scene("mujoco", "panda", np.zeros((2, 4)) + [[0, 0, 0, 0], [1, 0, 0, 0]])
    v = scene.robots
    q = np.tile(robot("panda").home, (1, 1))
    with pytest.raises(BackendError, match="NaN or infinite"):
        v.set_joint_state([0], np.full_like(q, np.nan))
    with pytest.raises(BackendError, match="non-finite arm torques for instance"):
        v.set_arm_torques(np.full((2, 7), np.nan))
    with pytest.raises(BackendError, match="arm torques must have shape"):
        v.set_arm_torques(np.zeros((2, 6)))
    with pytest.raises(BackendError, match="gripper closure"):
        v.set_gripper(np.array([0.5]))
    v.set_joint_state([1], q, qd=np.full_like(q, 80.0))
    assert v.unstable().tolist() == [1]
    v.set_arm_torques(np.full((2, 7), 1e6))  # clipped to the motor limits
    np.testing.assert_array_equal(v.arm_torques(), np.tile(robot("panda").torque_limits, (2, 1)))
    scene.close()


def test_scene_spec_robot_errors_name_the_entry() -> None:
    obj = contact_object("drawer")
    objects = (ObjectPlacement(obj, (0, 0, 0, 0)), ObjectPlacement(obj, (0, 3, 0, 0)))
    for backend in BACKENDS:
        with make_backend(backend) as b:
            with pytest.raises(BackendError, match=r"SceneSpec.robots\[1\].robot: unknown robot 'franka'"):
                b.build_scene(SceneSpec(objects, mode="full", robots=(RobotPlacement("panda", (1, 0, 0, 0)),
                                                                      RobotPlacement("franka", (1, 3, 0, 0)))))
            with pytest.raises(BackendError, match="one robot model per scene"):
                b.build_scene(SceneSpec(objects, mode="full", robots=(RobotPlacement("panda", (1, 0, 0, 0)),
                                                                      RobotPlacement("ur5e", (1, 3, 0, 0)))))


def test_robots_cli_lists_checks_and_rejects_bad_input() -> None:
    runner = CliRunner()
    listed = runner.invoke(app, ["robots", "list"], terminal_width=200)
    assert listed.exit_code == 0 and all(name in listed.output for name in ROBOTS)
    bad = runner.invoke(app, ["robots", "check", "--robot", "franka"])
    assert bad.exit_code == 2 and "unknown robot 'franka'" in bad.output
    bad = runner.invoke(app, ["robots", "check", "--backend", "gazebo"])
    assert bad.exit_code == 2 and "unknown backend 'gazebo'" in bad.output
    checked = runner.invoke(app, ["robots", "check", "--robot", "ur5e", "--backend", "pybullet", "--configurations",
                                  "20", "--targets", "2"], terminal_width=200)
    assert checked.exit_code == 0, checked.output
    assert "agreement with mujoco" in checked.output and "OSC tracking" in checked.output and "gripper" in checked.output


@pytest.mark.parametrize("backend", BACKENDS)
def test_attach_needs_an_object_and_names_bad_arms(backend: str) -> None:
    arms_only = make_robot_scene(backend, "panda", np.zeros((1, 4)))
    with pytest.raises(BackendError, match="no object link to weld an arm to"):
        arms_only.robots.attach([0])
    arms_only.close()
    scene = robot_scene(backend)
    v = scene.robots
    with pytest.raises(BackendError, match=r"arm indices \[2\] out of range for 2 arms"):
        v.attach([2])
    v.attach([1, 1])
    v.attach([1])  # welded already: kept, not doubled
    assert v.attached().tolist() == [False, True]
    v.detach([0, 1])
    assert not v.attached().any()
    scene.close()


def test_gripper_coupling_error_is_the_worst_linkage_deviation():
    g = robot("ur5e").gripper
    q = np.stack([g.positions(c) for c in (0.0, 0.5, 1.0)])
    assert np.all(g.coupling_error(q) < 1e-12)
    q[1, g.joint_names.index("left_inner_finger_joint")] += 0.03
    np.testing.assert_allclose(g.coupling_error(q), [0.0, 0.03, 0.0], atol=1e-12)
    assert robot("panda").gripper.coupling_error(robot("panda").gripper.positions(0.5)) == 0.0
