"""The Robotiq 2F-85 holding a drawer handle: with the TCP held still after the grasp, its four-bar stays on the
kinematic coupling (inner finger = -q of the outer knuckle) under the squeeze, so the pads stay parallel and the
handle stays where it was grasped. A yielding linkage tilts the pads open toward the tips and the squeeze itself
pushes the handle out (MuJoCo at the default equality impedance: 0.056 rad, the handle 5.9 mm out in 3 s)."""

from __future__ import annotations

import numpy as np
import pytest

from flexbench.backends.base import Backend
from flexbench.execution.executor import ExecConfig, Execution, build_robot_scene, draw_yaws
from flexbench.geometry import quat_to_matrix, transform_points
from flexbench.learn.policy import AnalyticPolicy
from flexbench.objects.splits import load_split_objects

HOLD_STEPS = 60  # 3 s at 20 Hz


def grasped_trashcan(backend_name: str) -> tuple[Backend, Execution]:
    """trashcan_s2_000's handle grasped by a UR5e in 3 trials at the executor's yaws: the scene and its Execution."""
    objects = load_split_objects("default", "test")
    index = [o.anno_id for o in objects].index("trashcan_s2_000")
    config = ExecConfig(robot="ur5e", backend=backend_name, trials=3, seed=0)
    backend = build_robot_scene(objects[index], config, draw_yaws("prismatic", config, index))
    try:
        run = Execution(backend, AnalyticPolicy("prismatic"), config)
        run.grasp()
        assert run.active.all(), run.failure
    except BaseException:
        backend.close()
        raise
    return backend, run


def held_handle(backend_name: str) -> tuple[np.ndarray, np.ndarray]:
    """Grasp trashcan_s2_000's handle with a UR5e (3 trials at the executor's yaws), hold the TCP still for 3 s;
    the worst inner-finger coupling error (rad) and the handle's drift from its grasp point along the approach
    (m, the TCP's z), per trial."""
    backend, run = grasped_trashcan(backend_name)
    try:
        view, gripper = run.view, run.view.description.gripper
        hold = view.ee_poses().copy()
        for _ in range(HOLD_STEPS):
            run.osc.set_targets(hold[:, :3], hold[:, 3:])
            run.step()
        coupling = gripper.coupling_error(view.gripper_positions())
        ee = view.ee_poses()
        offset = ee[:, :3] - transform_points(backend.link_poses(), run.grasp_local[:, :3])
        approach = np.einsum("nij,ni->nj", quat_to_matrix(ee[:, 3:]), offset)[:, 2]
        return coupling, np.abs(approach)
    finally:
        backend.close()


@pytest.mark.parametrize("backend_name", ["mujoco", "pybullet", "sapien"])
def test_the_robotiq_holds_a_handle_where_it_grasped_it(backend_name):
    coupling, drift = held_handle(backend_name)
    assert coupling.max() < 0.01, f"{backend_name}: linkage {coupling.round(4)} rad off its coupling"
    assert drift.max() < 0.002, f"{backend_name}: handle {np.round(drift * 1000, 2)} mm from its grasp point"


def probed_slide(backend_name: str) -> tuple[list[str], np.ndarray]:
    """Grasp trashcan_s2_000's handle with a UR5e (3 trials at the executor's yaws) and run the executor's probe; each
    trial's failure ("" if none) and the worst drift (m) of the TCP on the handle, across the handle's length, from
    where the probe began (what bends the drawer's line the fit sees)."""
    backend, run = grasped_trashcan(backend_name)
    try:

        def tcp_in_link() -> np.ndarray:
            poses = backend.link_poses()
            return np.einsum("nji,nj->ni", quat_to_matrix(poses[:, 3:]), run.view.ee_poses()[:, :3] - poses[:, :3])

        start, drift = tcp_in_link(), np.zeros(run.n)
        step = run.step

        def tracked_step() -> None:
            step()
            d = tcp_in_link() - start
            across = d - np.sum(d * run.grasp_along, axis=1, keepdims=True) * run.grasp_along
            np.maximum(drift, np.linalg.norm(across, axis=1), out=drift)

        run.step = tracked_step
        run.estimate()
        return run.failure, drift
    finally:
        backend.close()


@pytest.mark.parametrize("backend_name", ["mujoco", "pybullet", "sapien"])
def test_the_robotiq_probe_draws_a_drawers_line(backend_name):
    """The probe's pull must not make the handle creep between the pads. Measured: MuJoCo <= 0.39 mm, PyBullet 0.73 mm,
    SAPIEN 0.25 mm; PyBullet without friction anchors on the fingers 2.09 mm, that trial's line bent into an arc the
    fit called a hinge."""
    failures, drift = probed_slide(backend_name)
    assert failures == ["", "", ""], failures
    assert drift.max() < 0.001, f"{backend_name}: TCP {np.round(drift * 1000, 2)} mm off where the probe began"
