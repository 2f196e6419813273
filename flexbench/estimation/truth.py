"""Ground truth of a scene instance's joint in the world, and how far a JointEstimate is from it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexbench.estimation.fit import JointEstimate
from flexbench.geometry import yaw_matrix
from flexbench.objects.model import ArticulatedObject


@dataclass(frozen=True)
class EstimateError:
    """`axis_error_deg`: angle between the estimated and the true axis (0..180; near 180 is a flipped sign, the true
    axis being signed so the joint opens along/about it). For a revolute estimate of a revolute joint, the
    estimated origin's distance from the true axis line and the radius error (m); NaN otherwise."""

    type_correct: bool
    axis_error_deg: float
    origin_error_m: float
    radius_error_m: float


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle in degrees between unit vectors a and b (signed axes: a reversed axis is 180 degrees off)."""
    return float(np.degrees(np.arccos(np.clip(a @ b, -1.0, 1.0))))


def world_axis(obj: ArticulatedObject, base_pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The target joint's unit axis and a point on it in the world, for an instance welded at (x, y, z, yaw)."""
    axis, point = obj.axis_in_base()
    rotation = yaw_matrix(float(base_pose[3]))
    axis = rotation @ axis
    return axis / np.linalg.norm(axis), rotation @ point + np.asarray(base_pose[:3], dtype=np.float64)


def estimate_error(
    estimate: JointEstimate, obj: ArticulatedObject, base_pose: np.ndarray, start_point: np.ndarray
) -> EstimateError:
    """Compare an estimate with the instance's true joint; `start_point` is the probed point's first position."""
    axis, point = world_axis(obj, base_pose)
    angle = angle_deg(estimate.axis, axis)
    both_revolute = estimate.joint_type == "revolute" == obj.joint_type
    origin_error = radius_error = float("nan")
    if both_revolute:
        origin_error = _distance_to_line(estimate.origin, point, axis)
        radius_error = abs(estimate.radius - _distance_to_line(np.asarray(start_point), point, axis))
    return EstimateError(estimate.joint_type == obj.joint_type, angle, origin_error, radius_error)


def _distance_to_line(x: np.ndarray, point: np.ndarray, direction: np.ndarray) -> float:
    v = x - point
    return float(np.linalg.norm(v - (v @ direction) * direction))
