"""Probing: push a grasped point of each instance in a few directions and record where it goes (the paper's joint
estimation input), through the backend interface only.

Directions are named in a handle frame fixed to the target link: forward = the handle's outward normal
(`ArticulatedObject.handle_normal`: a pull along it opens the part), backward = -forward, left = up x forward and
right = -left, with up the world +z seen from the link at the start (for a vertical normal, the link axis least
aligned with it). The paper pushes forward, backward, left and right for 40 steps each. A part that starts
partly open (the authors' code starts at 40 %, see `set_open_fraction`) moves under the backward push too; left
and right mostly press against the joint and add little motion. Forces stay small so the part does not open far:
the default 0.2 N moved the bundled default objects' drawers 7 cm and their door handles 6-13 cm per 40-step push
(PhysicsSpec defaults, 40 % open, measured on all three backends).

The returned trajectory is the only thing the fitting sees (`flexbench.estimation.estimate_joint`, with the world
forward direction from `world_directions` as its `positive_direction` so the axis points the opening way), so a
robot's end-effector trajectory can be fitted the same way.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexbench.backends.base import Backend
from flexbench.geometry import cross, quat_rotate, transform_points

DIRECTION_NAMES = ("forward", "backward", "left", "right", "up", "down")


@dataclass(frozen=True)
class ProbeConfig:
    """The probe: direction names in the handle frame, force magnitude (N), control steps per direction."""

    directions: tuple[str, ...] = ("forward", "backward", "left", "right")
    force: float = 0.2
    steps_per_direction: int = 40

    def check(self) -> None:
        """Raise ValueError naming the first bad field."""
        bad = [d for d in self.directions if d not in DIRECTION_NAMES]
        if not self.directions or bad:
            raise ValueError(f"directions: expected names from {', '.join(DIRECTION_NAMES)}, got {list(self.directions)}")
        if not (np.isfinite(self.force) and self.force > 0):
            raise ValueError(f"force: expected a positive number of newtons, got {self.force}")
        if self.steps_per_direction < 1:
            raise ValueError(f"steps_per_direction: expected >= 1, got {self.steps_per_direction}")


def probe(backend: Backend, handle_points_local: np.ndarray, config: ProbeConfig | None = None) -> np.ndarray:
    """Push every instance's point `handle_points_local[i]` (target-link frame) for `steps_per_direction` control
    steps per direction and return its world trajectory, shape (N, 1 + len(directions) * steps, 3): the start
    and the position after every step. The force follows the link (it is fixed in the handle frame)."""
    config = config or ProbeConfig()
    config.check()
    local = np.asarray(handle_points_local, dtype=np.float64)
    n = backend.num_instances
    if local.shape != (n, 3):
        raise ValueError(f"handle_points_local: expected shape ({n}, 3), got {local.shape}")
    pushes = config.force * handle_frame_directions(backend, config.directions)  # (K, N, 3), link frame
    trajectory = np.empty((n, 1 + len(config.directions) * config.steps_per_direction, 3))
    poses = backend.link_poses()
    trajectory[:, 0] = transform_points(poses, local)
    t = 1
    for push in pushes:
        for _ in range(config.steps_per_direction):
            backend.apply_force(quat_rotate(poses[:, 3:7], push), trajectory[:, t - 1])
            backend.step()
            poses = backend.link_poses()
            trajectory[:, t] = transform_points(poses, local)
            t += 1
    return trajectory


def handle_frame_directions(backend: Backend, names: tuple[str, ...]) -> np.ndarray:
    """Unit vectors (K, N, 3) in each instance's target-link frame for the direction names, at the current pose."""
    forward = np.array([o.handle_normal for o in backend.objects], dtype=np.float64)
    forward /= np.linalg.norm(forward, axis=1, keepdims=True)
    rotation_inverse = backend.link_poses()[:, 3:7] * np.array([1.0, -1.0, -1.0, -1.0])
    up = quat_rotate(rotation_inverse, np.tile([0.0, 0.0, 1.0], (len(forward), 1)))
    vertical = np.linalg.norm(cross(up, forward), axis=1) < 1e-6
    up[vertical] = np.eye(3)[np.argmin(np.abs(forward[vertical]), axis=1)]
    left = cross(up, forward)
    left /= np.linalg.norm(left, axis=1, keepdims=True)
    up = cross(forward, left)
    frame = {"forward": forward, "backward": -forward, "left": left, "right": -left, "up": up, "down": -up}
    return np.stack([frame[name] for name in names])


def world_directions(backend: Backend, names: tuple[str, ...]) -> np.ndarray:
    """The named handle-frame directions (K, N, 3) in the world at the current link poses. The first push's is the
    `positive_direction` of `estimate_joint`: a pull along the handle's outward normal opens the part."""
    return quat_rotate(backend.link_poses()[:, 3:7], handle_frame_directions(backend, names))


def set_open_fraction(backend: Backend, fraction: float) -> None:
    """Set every instance's target joint to `fraction` of its range (0 = lower limit, 1 = upper), at rest."""
    if not 0.0 <= fraction <= 1.0:
        raise ValueError(f"open fraction: expected a number in [0, 1], got {fraction}")
    lo, hi = np.array([o.joint_range for o in backend.objects]).T
    backend.set_joint_state(np.arange(backend.num_instances), lo + fraction * (hi - lo))
