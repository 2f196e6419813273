"""Probing on every backend: one scene per simulator holds all bundled test objects (datasets/default, split test)
at random yaws, 40 % open; the probe's trajectories must give the right joint type and axis for every object."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from flexbench.backends import make_backend
from flexbench.cli.main import app
from flexbench.estimation import estimate_joint
from flexbench.estimation.probe import ProbeConfig, handle_frame_directions, probe, set_open_fraction, world_directions
from flexbench.estimation.truth import estimate_error
from flexbench.geometry import transform_points
from flexbench.objects.splits import datasets_dir, load_split_objects

BACKENDS = ("mujoco", "sapien", "pybullet")
OPEN = 0.4


@pytest.fixture(scope="module")
def objects():
    return load_split_objects("default", "test")


@pytest.fixture(scope="module", params=BACKENDS)
def probed(request, objects):
    """Probed scenes, 40 % and 90 % open: {open: (base poses, joint q before, start points, opening directions,
    trajectories)}. At 90 % the forward push soon meets the upper limit and the backward push moves farther."""
    rng = np.random.default_rng(7)
    n = len(objects)
    poses = np.c_[3.0 * np.arange(n), np.zeros(n), np.zeros(n), rng.uniform(-np.pi, np.pi, n)]
    handles = np.array([o.handle_points[rng.integers(len(o.handle_points))] for o in objects])
    scenes = {}
    for fraction in (OPEN, 0.9):
        with make_backend(request.param) as backend:
            backend.build(objects, poses)
            set_open_fraction(backend, fraction)
            q_start = backend.joint_positions().copy()
            start = transform_points(backend.link_poses(), handles)
            opening = world_directions(backend, ("forward",))[0]
            scenes[fraction] = (poses, q_start, start, opening, probe(backend, handles))
    return request.param, objects, scenes


@pytest.mark.parametrize("fraction", [OPEN, 0.9])
def test_every_test_object_gets_its_joint_type_and_axis(probed, fraction):
    name, objects, scenes = probed
    poses, _, _, opening, trajectory = scenes[fraction]
    for obj, pose, traj, forward in zip(objects, poses, trajectory, opening):
        est = estimate_joint(traj, positive_direction=forward)
        err = estimate_error(est, obj, pose, traj[0])
        assert err.type_correct, f"{name}: {obj.name} is {obj.joint_type}, estimated {est.joint_type}"
        assert err.axis_error_deg <= 5.0, f"{name}: {obj.name} axis off by {err.axis_error_deg:.2f} deg (signed)"
        if obj.joint_type == "revolute":
            assert err.origin_error_m < 0.005 and err.radius_error_m < 0.005, f"{name}: {obj.name} hinge {err}"


def test_probe_trajectory_layout(probed):
    """Shape (N, 1 + 4 x 40, 3); the first row is the grasped point where the probe started; the part moved."""
    name, objects, scenes = probed
    _, q_start, start, _, trajectory = scenes[OPEN]
    assert trajectory.shape == (len(objects), 1 + 4 * 40, 3)
    np.testing.assert_allclose(trajectory[:, 0], start, atol=1e-9)
    lo, hi = np.array([o.joint_range for o in objects]).T
    np.testing.assert_allclose(q_start, lo + OPEN * (hi - lo), atol=1e-6)
    forward_motion = np.linalg.norm(trajectory[:, 40] - trajectory[:, 0], axis=1)
    assert (forward_motion > 0.01).all(), f"{name}: forward push moved {forward_motion.round(4).tolist()} m"
    assert np.isfinite(trajectory).all()


def test_handle_frame_directions_and_probe_checks(objects):
    with make_backend("mujoco") as backend:
        n = len(objects)
        backend.build(objects, np.c_[3.0 * np.arange(n), np.zeros((n, 2)), np.linspace(-3, 3, n)])
        frame = handle_frame_directions(backend, ("forward", "left", "up", "backward", "right", "down"))
        forward, left, up = frame[:3]
        np.testing.assert_allclose(forward, np.array([o.handle_normal for o in objects]), atol=1e-9)
        for a, b in ((forward, left), (forward, up), (left, up)):
            np.testing.assert_allclose((a * b).sum(axis=1), 0.0, atol=1e-9)
        np.testing.assert_allclose(np.cross(forward, left), up, atol=1e-9)
        np.testing.assert_allclose(frame[3:], -frame[:3], atol=1e-12)
        with pytest.raises(ValueError, match="handle_points_local"):
            probe(backend, np.zeros((n - 1, 3)))
        with pytest.raises(ValueError, match="open fraction"):
            set_open_fraction(backend, 1.5)
    for bad, field in ((ProbeConfig(directions=("sideways",)), "directions"), (ProbeConfig(force=0.0), "force"),
                       (ProbeConfig(steps_per_direction=0), "steps_per_direction")):
        with pytest.raises(ValueError, match=field):
            bad.check()


def test_estimate_command():
    runner, bundled = CliRunner(), datasets_dir() / "default"
    result = runner.invoke(app, ["estimate", "--backend", "pybullet", "--object", str(bundled / "microwave_s2_001"), "--seed", "2", "--json"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.output)
    assert report["estimate"]["joint_type"] == "revolute" == report["true"]["joint_type"]
    assert report["errors"]["type_correct"] and report["errors"]["axis_error_deg"] < 5.0
    text = runner.invoke(app, ["estimate", "--object", str(bundled / "cabinet_s2_001")])
    assert text.exit_code == 0 and "prismatic" in text.output and "type right" in text.output
    assert runner.invoke(app, ["estimate", "--backend", "nope", "--object", str(bundled / "cabinet_s2_001")]).exit_code == 2
    assert runner.invoke(app, ["estimate", "--object", str(bundled / "no_such_object")]).exit_code == 2
