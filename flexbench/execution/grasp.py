"""Grasp proposals from an object's handle geometry (no learned model) and their reach check by inverse kinematics.

Proposals (`propose_grasps`, simulator-free, in the target link's frame): the gripper approaches the handle along
-`handle_normal` (into the part's front face), or along it turned by APPROACH_TILTS_DEG either way about the
vertical or the handle's length axis (handles turned away from the arm). For each closing direction c in the plane
across the approach (GRASP_ANGLES of them) and a few centres along the handle, the two jaw contacts are the handle
faces extremal along c; the pair is antipodal when both faces' normals lie inside the friction cone about the
closing line (their mean |n . c| is the quality). A pair wider than the gripper's stroke, or narrower than
MIN_WIDTH, is dropped. Ranking: tilt, quality, then closeness of the centre to the handle's middle. The TCP sits at
the handle's mid-depth along the approach, or further out where the closing fingertips (GRIPPER_TIP past the TCP)
would come within FACE_CLEARANCE of the face, on the closing line. Every gripper's end-effector frame (robosuite's
`eef`) has z along the approach (out of the hand) and x along the jaws' closing line (measured on all three arms),
so a grasp is one TCP pose.

Reach (`solve_ik`, `first_reachable`): batched damped least squares through the backend's own kinematics (the
RobotView's pose and Jacobian after a joint-state write), for the pre-grasp and the grasp pose, within the joint
limits; position only with `IKConfig(orient=False)`. A pose reaches only where no link above the gripper is inside
the object there (`RobotView.object_penetration`, the backend's own collision detection).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flexbench.backends.robot_view import RobotView
from flexbench.control.osc import relative_quat, rotation_angle
from flexbench.geometry import cross, matrix_to_quat, quat_rotate, transform_points
from flexbench.objects.loader import handle_parts
from flexbench.objects.model import ArticulatedObject

STALLED_STEP = 1e-7  # rad: an IK iteration that moves no joint further has reached where it stays
GRASP_ANGLES = 12  # closing directions tried about the approach axis
FRICTION_CONE_COS = 0.7  # |n . c| of a jaw contact face: inside a cone of 45 deg (friction >= 1) about the closing line
MIN_WIDTH = 0.004  # m: a narrower handle is a fin the pads cannot hold
CLEARANCE = 0.01  # m of the gripper's stroke kept free on each side when it opens over the handle
CENTRE_OFFSETS = (0.0, -0.25, 0.25)
# deg the approach turns from -normal (both ways, about the vertical and the handle's length axis) for handles
# turned away from the arm
APPROACH_TILTS_DEG = (30.0, 60.0)  # centres along the handle, as fractions of its length across the closing line
# Gripper strokes (m between the open pads), measured on robosuite's models: Panda 2 x 0.04, Robotiq 2F-85 0.085.
GRIPPER_STROKE = {"PandaGripper": 0.08, "Robotiq85Gripper": 0.085}
# How far the closing fingers reach past the TCP along the approach (m; the furthest gripper collision geometry at
# closures 0.5-0.9, MuJoCo kinematics of robosuite's models): the Robotiq 2F-85's pads sweep forward as it closes
GRIPPER_TIP = {"PandaGripper": 0.0092, "Robotiq85Gripper": 0.0182}
FACE_CLEARANCE = 0.003  # m kept between the fingertips and the face the handle stands on
# m a link above the gripper may overlap the object at a reach-checked pose (contact softness): IK alone passed a
# Panda forearm 22-25 mm into a side-on microwave door at the grasp pose (MuJoCo, SAPIEN; PyBullet 24-27), which then
# stopped the hand short of the handle
PENETRATION_TOLERANCE = 0.002


class GraspError(ValueError):
    """An object that offers nothing to grasp (no handle mesh and no front face points)."""


@dataclass(frozen=True)
class GraspCandidate:
    """One parallel-jaw grasp in the target link frame: TCP position, approach and closing unit vectors, jaw width
    (m), antipodal quality (mean |n . c| of the two contact faces) and distance of the centre from the handle's."""

    position: np.ndarray
    approach: np.ndarray
    closing: np.ndarray
    width: float
    quality: float
    offset: float
    tilt: float = 0.0  # deg of the approach from -handle_normal

    def pose(self) -> np.ndarray:
        """TCP pose (7,) in the target link frame: z along the approach, x along the closing line."""
        z, x = self.approach, self.closing
        return np.concatenate([self.position, matrix_to_quat(np.stack([x, cross(z, x), z], axis=1))])


def _handle_triangles(obj: ArticulatedObject) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertices, face centroids and unit face normals of the handle meshes in the target link frame; the moving
    part's front-face points (as vertices, with no faces) when the object names no handle."""
    parts = handle_parts(obj)
    if not parts:
        if len(obj.handle_points) == 0:
            raise GraspError(f"{obj.folder}: no handle mesh and no handle points to grasp")
        return obj.handle_points, np.zeros((0, 3)), np.zeros((0, 3))
    transforms = obj.link_transforms()
    to_target = np.linalg.inv(transforms[obj.target_link])
    verts, centroids, normals = [], [], []
    for link, part in parts:
        T = to_target @ transforms[link]
        v = part.vertices @ T[:3, :3].T + T[:3, 3]
        tri = v[part.faces]
        n = cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        norm = np.linalg.norm(n, axis=1)
        keep = norm > 1e-12
        verts.append(v)
        centroids.append(tri[keep].mean(axis=1))
        normals.append(n[keep] / norm[keep, None])
    return np.concatenate(verts), np.concatenate(centroids), np.concatenate(normals)


def _approaches(obj: ArticulatedObject, verts: np.ndarray) -> list[tuple[np.ndarray, float]]:
    """Approach directions (link frame) with their tilt (deg) from -normal: -normal, then turned by each of
    APPROACH_TILTS_DEG both ways about the vertical and about the handle's length axis (both across the normal)."""
    approach = -np.asarray(obj.handle_normal, dtype=np.float64)
    approach /= np.linalg.norm(approach)
    vertical = obj.link_transform(obj.target_link)[:3, :3].T @ np.array([0.0, 0.0, 1.0])
    flat = verts - verts.mean(axis=0)
    flat -= np.outer(flat @ approach, approach)
    length_axis = np.linalg.svd(flat, full_matrices=False)[2][0]  # the handle's longest extent across the normal
    axes = []
    for k in (vertical, length_axis):
        k = k - (k @ approach) * approach
        if np.linalg.norm(k) > 1e-6 and all(abs(k @ a) < 0.99 * np.linalg.norm(k) for a in axes):
            axes.append(k / np.linalg.norm(k))
    out = [(approach, 0.0)]
    for tilt in APPROACH_TILTS_DEG:
        for k in axes:
            for sign in (1.0, -1.0):
                t = math.radians(sign * tilt)
                out.append((math.cos(t) * approach + math.sin(t) * np.cross(k, approach), tilt))
    return out


def propose_grasps(obj: ArticulatedObject, stroke: float, tip: float = 0.0) -> list[GraspCandidate]:
    """Antipodal parallel-jaw grasps on the handle of `obj` for a gripper opening `stroke` m whose fingers reach
    `tip` m past the TCP, the least tilted approach first, then best quality, then closest to the handle's middle."""
    verts, centroids, normals = _handle_triangles(obj)
    out = []
    for approach, tilt in _approaches(obj, verts):
        out.extend(_grasps_along(verts, centroids, normals, approach, tilt, stroke, tip))
    out.sort(key=lambda g: (g.tilt, -round(g.quality, 2), g.offset))
    return out


def _grasps_along(verts: np.ndarray, centroids: np.ndarray, normals: np.ndarray, approach: np.ndarray, tilt: float,
                  stroke: float, tip: float) -> list[GraspCandidate]:
    """The antipodal grasps of one approach direction (unit, link frame) over GRASP_ANGLES closing lines; the TCP
    at the handle's mid-depth, or further out where the fingertips would otherwise touch the face behind it."""
    u = np.cross(approach, np.eye(3)[np.argmin(np.abs(approach))])
    u /= np.linalg.norm(u)
    v = np.cross(approach, u)
    depth = verts @ approach
    mid_depth = min(0.5 * (depth.min() + depth.max()), depth.max() - tip - FACE_CLEARANCE)
    centre = verts.mean(axis=0)
    centre -= (centre @ approach - mid_depth) * approach
    band = max(0.002, 0.05 * float(np.ptp(verts @ u) + np.ptp(verts @ v)))  # faces this close to an extreme count
    out = []
    for angle in np.arange(GRASP_ANGLES) * 2.0 * np.pi / GRASP_ANGLES:
        c = np.cos(angle) * u + np.sin(angle) * v
        along = cross(approach, c)
        extent = verts @ c
        width = float(extent.max() - extent.min())
        if not MIN_WIDTH <= width <= stroke - 2 * CLEARANCE:
            continue
        if len(normals):
            s = centroids @ c
            low, high = s <= extent.min() + band, s >= extent.max() - band
            if not (low.any() and high.any()):
                continue
            quality = 0.5 * float(np.max(-normals[low] @ c) + np.max(normals[high] @ c))
            if quality < FRICTION_CONE_COS:
                continue
        else:
            quality = FRICTION_CONE_COS  # front-face points only: a flat plate, the weakest acceptable pair
        middle = 0.5 * (extent.max() + extent.min())
        length = float(np.ptp(verts @ along))
        for fraction in CENTRE_OFFSETS:
            position = centre + (middle - centre @ c) * c + fraction * length * along
            out.append(GraspCandidate(position, approach, c, width, quality, abs(fraction) * length, tilt))
    return out


@dataclass(frozen=True)
class IKConfig:
    """Damped least squares: iterations, damping (m), step bound (rad), acceptance (m, deg)."""

    iterations: int = 60
    restarts: int = 4  # extra random seeds (within the joint limits) tried for arms the first seed left short
    damping: float = 0.05
    max_step: float = 0.3
    position_tolerance: float = 0.005
    angle_tolerance_deg: float = 3.0
    orient: bool = True  # False: position only (is a point within the arm's reach at all)


def rotation_vector(desired: np.ndarray, current: np.ndarray) -> np.ndarray:
    """Axis x angle (..., 3) of the rotation from `current` to `desired` (unit quaternions): unlike the OSC's
    sin-based error it does not vanish near 180 degrees, so IK from a far orientation does not stall."""
    r = relative_quat(desired, current)
    r = np.where(r[..., :1] < 0, -r, r)
    norm = np.linalg.norm(r[..., 1:], axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(norm, r[..., :1])
    return r[..., 1:] * np.divide(angle, norm, out=np.full_like(norm, 2.0), where=norm > 1e-12)


def solve_ik(view: RobotView, arms: np.ndarray, targets: np.ndarray, seeds: np.ndarray,
             config: IKConfig | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Joint positions (len(arms), dof) reaching world TCP poses `targets` (len, 7) from `seeds` (then from
    `restarts` seeded random perturbations of them), and which arms reached them within tolerance and the joint
    limits. The arms are left at the returned configurations (gripper unchanged)."""
    config = config or IKConfig()
    arms = np.asarray(arms, dtype=np.int64)
    seeds = np.asarray(seeds, dtype=np.float64)
    q, ok = _damped_least_squares(view, arms, targets, seeds.copy(), config)
    rng = np.random.default_rng(0x1C)
    for _ in range(config.restarts):
        retry = np.flatnonzero(~ok)
        if not len(retry):
            break
        start = seeds[retry] + rng.uniform(-1.0, 1.0, seeds[retry].shape)
        q[retry], ok[retry] = _damped_least_squares(view, arms[retry], targets[retry], start, config)
    view.set_joint_state(arms, q)
    return q, ok


def _damped_least_squares(view: RobotView, arms: np.ndarray, targets: np.ndarray, q: np.ndarray,
                          config: IKConfig) -> tuple[np.ndarray, np.ndarray]:
    desc = view.description
    lower, upper = np.nan_to_num(desc.lower, neginf=-1e9), np.nan_to_num(desc.upper, posinf=1e9)
    q = np.clip(q, lower, upper)
    rows = 6 if config.orient else 3
    eye = np.eye(rows) * config.damping ** 2
    for _ in range(config.iterations):
        view.set_joint_state(arms, q)
        ee, J = view.ee_poses()[arms], view.jacobians()[arms, :rows]
        err = np.concatenate([targets[:, :3] - ee[:, :3], rotation_vector(targets[:, 3:], ee[:, 3:])], axis=1)
        err = err[:, :rows]
        within = (np.linalg.norm(err[:, :3], axis=1) <= config.position_tolerance) & (
            (np.degrees(np.linalg.norm(err[:, 3:], axis=1)) <= config.angle_tolerance_deg) | (not config.orient))
        if within.all():  # every arm already passes: more iterations would only polish it
            break
        dq = np.einsum("nji,nj->ni", J, np.linalg.solve(J @ np.swapaxes(J, 1, 2) + eye, err))
        scale = np.minimum(1.0, config.max_step / np.maximum(np.abs(dq).max(axis=1, keepdims=True), 1e-12))
        moved = np.clip(q + scale * dq, lower, upper)
        stalled = np.abs(moved - q).max() < STALLED_STEP  # a stationary point (or pinned at limits): q stays
        q = moved
        if stalled:
            break
    view.set_joint_state(arms, q)
    ee = view.ee_poses()[arms]
    position_error = np.linalg.norm(targets[:, :3] - ee[:, :3], axis=1)
    angle = np.degrees(rotation_angle(targets[:, 3:], ee[:, 3:]))
    oriented = (angle <= config.angle_tolerance_deg) | (not config.orient)
    return q, (position_error <= config.position_tolerance) & oriented


def first_reachable(view: RobotView, links: np.ndarray, candidates: list[GraspCandidate], seeds: np.ndarray,
                    pre_grasp: float, config: IKConfig | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per arm (target links at world `links`, (N, 7)): the index of the first of `candidates` (-1: none) whose
    pre-grasp (`pre_grasp` m back) and grasp poses both pass IK from `seeds`, its pre-grasp configuration (the seed
    where none did) and its world grasp pose."""
    n = len(links)
    chosen = np.full(n, -1)
    q_pre, goal = np.array(seeds, dtype=np.float64), np.zeros((n, 7))
    for k, candidate in enumerate(candidates):
        todo = np.flatnonzero(chosen < 0)
        if not len(todo):
            break
        target = world_pose(links[todo], np.tile(candidate.pose(), (len(todo), 1)))
        q1, ok1 = solve_ik(view, todo, retreat(target, pre_grasp), seeds[todo], config)
        ok1 &= clear_of_objects(view, todo)
        todo, q1, target = todo[ok1], q1[ok1], target[ok1]  # the grasp pose only where the pre-grasp passed
        if not len(todo):
            continue
        _, ok2 = solve_ik(view, todo, target, q1, config)
        ok2 &= clear_of_objects(view, todo)
        ok = todo[ok2]
        chosen[ok], q_pre[ok], goal[ok] = k, q1[ok2], target[ok2]
    return chosen, q_pre, goal


def clear_of_objects(view: RobotView, arms: np.ndarray) -> np.ndarray:
    """Which of `arms`, as last set, keep the links above the gripper out of the object (to PENETRATION_TOLERANCE):
    a forearm cannot pass through a door, while a hand touching the part only stops on it (whether its pads still
    closed on the handle is the grasp check's to say)."""
    return view.object_penetration()[arms, 0].max(axis=1) <= PENETRATION_TOLERANCE


def world_pose(link_pose: np.ndarray, local_pose: np.ndarray) -> np.ndarray:
    """World poses (N, 7) of link-frame poses `local_pose` (N, 7) on links at world `link_pose` (N, 7)."""
    conj = local_pose[:, 3:] * np.array([1.0, -1.0, -1.0, -1.0])
    quat = relative_quat(link_pose[:, 3:], conj)  # link * local
    return np.concatenate([transform_points(link_pose, local_pose[:, :3]), quat], axis=1)


def retreat(pose: np.ndarray, distance: float) -> np.ndarray:
    """Poses (N, 7) moved back `distance` m against their approach axis (TCP z): the pre-grasp."""
    out = pose.copy()
    out[:, :3] -= distance * quat_rotate(pose[:, 3:], np.tile([0.0, 0.0, 1.0], (len(pose), 1)))
    return out
