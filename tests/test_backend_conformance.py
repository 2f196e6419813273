"""The backend contract (flexbench.backends.base), checked the same way on every registered simulator backend.

One scene per backend per module: a generated object of each FLEX category plus the real PartNet-Mobility oven
7179 twice (a door and a tray as targets), at distinct turned base poses. Every test starts by writing the joint
state it needs, so the tests do not depend on each other's order. A backend that fails to import fails here.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from flexbench.backends import BackendError, available_backends, load_backend, make_backend
from flexbench.backends.base import Backend
from flexbench.backends.consistency import handle_point, joint_axes, opening_directions, profile_force
from flexbench.geometry import quat_to_matrix, transform_points, yaw_matrix
from flexbench.objects.generate import CATEGORIES, generate_object
from flexbench.objects.loader import load_object
from flexbench.objects.model import ArticulatedObject

EXPECTED_BACKENDS = ["mujoco", "pybullet", "sapien"]
from _samples import OVEN_7179
OVEN_TARGETS = {"link_3": "revolute", "link_0": "prismatic"}  # a door and a tray
POSES = np.array(
    [
        [0.0, 0.0, 0.0, 0.0],
        [2.5, 0.4, 0.1, 0.7],
        [5.0, -0.3, 0.0, -1.2],
        [7.5, 0.2, 0.3, 2.5],
        [10.0, 0.0, 0.2, -2.9],
        [12.5, -0.5, 0.0, 1.6],
    ]
)
LIMIT_TOLERANCE = {"prismatic": 0.002, "revolute": 0.01}  # m, rad: allowed overshoot past a joint limit
MAX_FORCE = 20.0  # N


@dataclasses.dataclass
class Scene:
    backend: Backend
    objects: list[ArticulatedObject]
    q_after_build: np.ndarray

    @property
    def n(self) -> int:
        return len(self.objects)

    @property
    def lower(self) -> np.ndarray:
        return np.array([obj.joint_range[0] for obj in self.objects])

    @property
    def upper(self) -> np.ndarray:
        return np.array([obj.joint_range[1] for obj in self.objects])

    @property
    def span(self) -> np.ndarray:
        return self.upper - self.lower

    def reset(self, fraction: float) -> np.ndarray:
        """Put every target joint at `fraction` of its range, at rest; returns those positions."""
        q = self.lower + fraction * self.span
        self.backend.set_joint_state(np.arange(self.n), q)
        return q

    def push(self, magnitudes: np.ndarray | float, steps: int) -> np.ndarray:
        """Push each instance at its handle point along its opening direction with `magnitudes` (N, negative =
        closing) for `steps` steps; returns the joint positions after each step, (steps, N)."""
        magnitudes = np.broadcast_to(np.asarray(magnitudes, dtype=np.float64), (self.n,))
        local = np.array([handle_point(obj) for obj in self.objects])
        axes, revolute = joint_axes(self.objects)
        trajectory = np.empty((steps, self.n))
        for t in range(steps):
            poses = self.backend.link_poses()
            points = transform_points(poses, local)
            directions = opening_directions(axes, revolute, poses, points)
            self.backend.apply_force(magnitudes[:, None] * directions, points)
            self.backend.step()
            trajectory[t] = self.backend.joint_positions()
        return trajectory


def scene_objects(folder: Path) -> list[ArticulatedObject]:
    """One generated object per category, then the oven 7179 with a door and with a tray as target."""
    objects = [load_object(generate_object(category, seed=0, index=0, out=folder)) for category in CATEGORIES]
    objects += [load_object(OVEN_7179, target_link=link) for link in OVEN_TARGETS]
    assert [obj.joint_type for obj in objects[-2:]] == list(OVEN_TARGETS.values())
    return objects


@pytest.fixture(scope="module")
def objects(tmp_path_factory: pytest.TempPathFactory) -> list[ArticulatedObject]:
    return scene_objects(tmp_path_factory.mktemp("generated"))


@pytest.fixture(scope="module", params=EXPECTED_BACKENDS)
def scene(request: pytest.FixtureRequest, objects: list[ArticulatedObject]) -> Iterator[Scene]:
    backend = make_backend(request.param)
    backend.build(objects, POSES)
    yield Scene(backend, objects, backend.joint_positions().copy())
    backend.close()


def expected_link_frames(objects: list[ArticulatedObject], base_poses: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(N, 4, 4) world frames of the target links: base pose composed with ArticulatedObject.link_transform(q)."""
    frames = []
    for obj, pose, qi in zip(objects, base_poses, q):
        base = np.eye(4)
        base[:3, :3], base[:3, 3] = yaw_matrix(pose[3]), pose[:3]
        frames.append(base @ obj.link_transform(obj.target_link, qi))
    return np.array(frames)


def assert_link_poses_match(link_poses: np.ndarray, frames: np.ndarray) -> None:
    np.testing.assert_allclose(link_poses[:, :3], frames[:, :3, 3], atol=1e-5)
    np.testing.assert_allclose(quat_to_matrix(link_poses[:, 3:]), frames[:, :3, :3], atol=1e-5)


def test_expected_backends_are_registered() -> None:
    assert set(EXPECTED_BACKENDS) <= set(available_backends())


@pytest.mark.parametrize("name", EXPECTED_BACKENDS)
def test_backend_imports_and_names_its_simulator(name: str) -> None:
    cls = load_backend(name)
    assert cls.name == name
    version = cls.simulator_version()
    assert version.startswith(f"{name} ") and any(ch.isdigit() for ch in version)


def test_scene_builds_closed_with_well_formed_reads(scene: Scene) -> None:
    b = scene.backend
    assert b.num_instances == scene.n
    np.testing.assert_allclose(scene.q_after_build, scene.lower, atol=1e-9)
    for read, shape in ((b.joint_positions(), (scene.n,)), (b.joint_velocities(), (scene.n,)), (b.link_poses(), (scene.n, 7))):
        assert read.shape == shape and read.dtype == np.float64 and np.isfinite(read).all()
    np.testing.assert_allclose(np.linalg.norm(b.link_poses()[:, 3:], axis=1), 1.0, atol=1e-6)


def test_reads_are_preallocated_buffers_refreshed_in_place(scene: Scene) -> None:
    b = scene.backend
    scene.reset(0.5)
    before = (b.joint_positions(), b.joint_velocities(), b.link_poses())
    scene.push(MAX_FORCE / 4, steps=1)
    after = (b.joint_positions(), b.joint_velocities(), b.link_poses())
    assert all(np.shares_memory(x, y) for x, y in zip(before, after))
    assert (before[0] > scene.lower + 0.5 * scene.span).all(), "the held read should show the new positions"


def test_forces_are_cleared_after_each_step(scene: Scene) -> None:
    b = scene.backend
    local = np.array([handle_point(obj) for obj in scene.objects])
    finals = []
    for second in ("none", "zero", "again"):
        scene.reset(0.5)
        points = transform_points(b.link_poses(), local)
        forces = 2.0 * opening_directions(*joint_axes(scene.objects), b.link_poses(), points)
        b.apply_force(forces, points)
        b.step()
        if second == "zero":
            b.apply_force(np.zeros((scene.n, 3)), transform_points(b.link_poses(), local))
        elif second == "again":
            b.apply_force(forces, transform_points(b.link_poses(), local))
        b.step()
        finals.append(b.joint_positions().copy())
    np.testing.assert_allclose(finals[0], finals[1], atol=1e-9)
    assert (finals[2] > finals[0] + 1e-6).all(), "a force applied again should push further than none"


def test_link_pose_follows_joint_position(scene: Scene) -> None:
    for fraction in (0.0, 0.37, 1.0):
        q = scene.reset(fraction)
        np.testing.assert_allclose(scene.backend.joint_positions(), q, atol=1e-9)
        assert_link_poses_match(scene.backend.link_poses(), expected_link_frames(scene.objects, POSES, q))
    q = scene.reset(0.2)
    some = np.array([1, 4])
    q[some] = scene.lower[some] + 0.8 * scene.span[some]
    scene.backend.set_joint_state(some, q[some])  # a write to some instances leaves the others' reads right
    np.testing.assert_allclose(scene.backend.joint_positions(), q, atol=1e-9)
    assert_link_poses_match(scene.backend.link_poses(), expected_link_frames(scene.objects, POSES, q))
    scene.reset(0.3)
    scene.push(MAX_FORCE / 4, steps=3)  # reads must be current after a step too
    q = scene.backend.joint_positions()
    assert_link_poses_match(scene.backend.link_poses(), expected_link_frames(scene.objects, POSES, q))


def test_part_stays_put_without_force(scene: Scene) -> None:
    q0 = scene.reset(0.5)
    scene.backend.apply_force(np.zeros((scene.n, 3)), scene.backend.link_poses()[:, :3].copy())
    for _ in range(20):
        scene.backend.step()
    np.testing.assert_allclose(scene.backend.joint_positions(), q0, atol=1e-6)
    np.testing.assert_allclose(scene.backend.joint_velocities(), 0.0, atol=1e-6)


def test_force_along_opening_direction_opens_and_against_closes(scene: Scene) -> None:
    magnitude = np.array([profile_force(obj, 200, scene.backend.config) for obj in scene.objects])
    q0 = scene.reset(0.5)
    opened = scene.push(magnitude, steps=10)[-1]
    assert (opened > q0 + 0.01 * scene.span).all(), opened - q0
    assert (scene.backend.joint_velocities() > 0).all()
    closed = scene.push(-magnitude, steps=20)[-1]
    assert (closed < q0 - 0.01 * scene.span).all(), closed - q0
    assert (scene.backend.joint_velocities() < 0).all()


def test_limits_hold_under_the_maximum_force(scene: Scene) -> None:
    tolerance = np.array([LIMIT_TOLERANCE[obj.joint_type] for obj in scene.objects])
    scene.reset(0.9)
    opening = scene.push(MAX_FORCE, steps=40)
    assert (opening.max(axis=0) <= scene.upper + tolerance).all(), opening.max(axis=0) - scene.upper
    assert (opening[-1] >= scene.upper - tolerance).all(), "the part should reach its upper limit"
    scene.reset(0.1)
    closing = scene.push(-MAX_FORCE, steps=40)
    assert (closing.min(axis=0) >= scene.lower - tolerance).all(), scene.lower - closing.min(axis=0)
    assert (closing[-1] <= scene.lower + tolerance).all(), "the part should reach its lower limit"


def test_reset_and_replay_reproduces_the_trajectory(scene: Scene) -> None:
    forces = np.random.default_rng(7).normal(scale=3.0, size=(15, scene.n, 3))
    local = np.array([handle_point(obj) for obj in scene.objects])
    runs = []
    for _ in range(2):
        scene.reset(0.4)
        record = []
        for f in forces:
            scene.backend.apply_force(f, transform_points(scene.backend.link_poses(), local))
            scene.backend.step()
            record.append(np.concatenate([scene.backend.joint_positions(), scene.backend.link_poses().ravel()]))
        runs.append(np.array(record))
    assert np.abs(runs[0][:, : scene.n] - runs[0][0, : scene.n]).max() > 1e-3, "the forces should move the parts"
    np.testing.assert_allclose(runs[1], runs[0], atol=1e-6)


def test_instances_are_independent(scene: Scene) -> None:
    for k in (0, scene.n - 1):
        q0 = scene.reset(0.5)
        magnitude = np.zeros(scene.n)
        magnitude[k] = profile_force(scene.objects[k], 200, scene.backend.config)
        moved = scene.push(magnitude, steps=5)[-1] - q0
        assert moved[k] > 1e-3 * scene.span[k]
        np.testing.assert_allclose(np.delete(moved, k), 0.0, atol=1e-9)


def test_set_base_poses_moves_the_instance(scene: Scene) -> None:
    k = 2
    q = scene.reset(0.3)
    others = np.delete(scene.backend.link_poses(), k, axis=0).copy()
    moved = POSES.copy()
    moved[k] += [0.5, -0.4, 0.2, 0.9]
    try:
        scene.backend.set_base_poses(np.array([k]), moved[k : k + 1])
        np.testing.assert_allclose(scene.backend.joint_positions(), q, atol=1e-9)
        assert_link_poses_match(scene.backend.link_poses(), expected_link_frames(scene.objects, moved, q))
        np.testing.assert_allclose(np.delete(scene.backend.link_poses(), k, axis=0), others, atol=1e-9)
        opened = scene.push(profile_force(scene.objects[k], 200, scene.backend.config), steps=5)[-1]
        assert opened[k] > q[k] + 1e-3 * scene.span[k], "the moved instance should open along its moved axis"
    finally:
        scene.backend.set_base_poses(np.array([k]), POSES[k : k + 1])


def test_bad_input_gets_a_clear_error(scene: Scene) -> None:
    b, n = scene.backend, scene.n
    scene.reset(0.5)
    points = b.link_poses()[:, :3].copy()
    forces = np.zeros((n, 3))
    bad = forces.copy()
    bad[1, 0] = np.nan
    with pytest.raises(BackendError, match="non-finite"):
        b.apply_force(bad, points)
    bad[1, 0] = np.inf
    with pytest.raises(BackendError, match="non-finite"):
        b.apply_force(bad, points)
    far = points.copy()
    far[3] += [5.0, 0.0, 0.0]
    with pytest.raises(BackendError, match="instance 3"):
        b.apply_force(forces, far)
    with pytest.raises(BackendError, match="shape"):
        b.apply_force(np.zeros((n + 1, 3)), np.zeros((n + 1, 3)))
    with pytest.raises(BackendError, match="out of range"):
        b.set_joint_state(np.array([n]), np.array([0.0]))
    with pytest.raises(BackendError, match="out of range"):
        b.set_base_poses(np.array([-1]), POSES[:1])
    with pytest.raises(BackendError, match="NaN"):
        b.set_joint_state(np.array([0]), np.array([np.nan]))


@pytest.mark.parametrize("name", EXPECTED_BACKENDS)
def test_missing_target_link_is_rejected(name: str, objects: list[ArticulatedObject]) -> None:
    obj = objects[0]
    broken = dataclasses.replace(obj, links={k: v for k, v in obj.links.items() if k != obj.target_link})
    with make_backend(name) as backend, pytest.raises(BackendError, match="target link"):
        backend.build([broken], POSES[:1])


def test_constant_force_matches_the_analytic_damped_motion(scene: Scene) -> None:
    """Gravity off, constant generalized force tau on a viscous joint from rest:
    q(t) = q0 + tau/c (t - M/c (1 - exp(-c t / M))), M the mass (prismatic) or the inertia about the axis."""
    steps, dt = 20, scene.backend.config.control_dt
    t = dt * np.arange(1, steps + 1)[:, None]
    models = [obj.sim_model() for obj in scene.objects]
    c = np.array([m.damping for m in models])
    inertia_about_axis = []
    for m in models:
        a, com = m.axis, m.moving_inertial.com
        radial = com - (com @ a) * a
        inertia_about_axis.append(a @ (m.moving_inertial.inertia * a) + m.moving_inertial.mass * radial @ radial)
    mass = np.where([m.joint_type == "prismatic" for m in models], [m.moving_inertial.mass for m in models], inertia_about_axis)
    lever = np.ones(scene.n)
    for i, obj in enumerate(scene.objects):
        if obj.joint_type == "revolute":
            h, a = handle_point(obj), obj.target.axis
            lever[i] = np.linalg.norm(h - (h @ a) * a)
    tau = 0.5 * scene.span * c / t[-1, 0]  # about half the range by the end: the limits stay out of reach
    q0 = scene.reset(0.1)
    trajectory = scene.push(tau / lever, steps)
    analytic = q0 + tau / c * (t - mass / c * (1.0 - np.exp(-c * t / mass)))
    error = np.abs(trajectory - analytic).max(axis=0) / scene.span
    assert (error < 0.01).all(), error
