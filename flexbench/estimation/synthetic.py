"""Synthetic probing trajectories with known joints (for the estimator's tests and benchmark), and the limits that
the noise puts on any estimator: the curvature signal-to-noise ratio and the Cramer-Rao bound on the axis.

Noise is isotropic Gaussian with standard deviation `noise` (m) per axis; outliers are points displaced by a
random direction times a length drawn uniformly from `outlier_range` (m). Points are evenly spaced along the
path: 160 by default, the paper's probe (4 directions x 40 steps).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexbench.estimation.fit import _path_derivatives
from flexbench.geometry import cross
from flexbench.objects.model import FlexJointType, axis_angle_matrix


@dataclass(frozen=True)
class SyntheticTrajectory:
    """Noisy `points` (T, 3) of a known joint; `clean` are the same points without noise or outliers. `axis` is signed
    so the motion is positive along/about it; `origin` is the circle centre (revolute) or the start (prismatic)."""

    points: np.ndarray
    clean: np.ndarray
    joint_type: FlexJointType
    axis: np.ndarray
    origin: np.ndarray
    radius: float


def arc_trajectory(
    rng: np.random.Generator,
    angle_deg: float,
    radius: float,
    noise: float,
    num_points: int = 160,
    num_outliers: int = 3,
    outlier_range: tuple[float, float] = (0.01, 0.05),
) -> SyntheticTrajectory:
    """A point turning `angle_deg` about a random axis through a random centre at `radius`, plus noise and outliers."""
    axis = _random_unit(rng)
    spoke = cross(axis, _random_unit(rng))
    spoke *= radius / np.linalg.norm(spoke)
    centre = rng.uniform(-1.0, 1.0, 3)
    angles = np.radians(angle_deg) * np.linspace(0.0, 1.0, num_points)
    clean = np.stack([centre + axis_angle_matrix(axis, a) @ spoke for a in angles])
    return SyntheticTrajectory(
        _corrupt(rng, clean, noise, num_outliers, outlier_range), clean, "revolute", axis, centre, float(radius)
    )


def line_trajectory(
    rng: np.random.Generator,
    length: float,
    noise: float,
    num_points: int = 160,
    num_outliers: int = 3,
    outlier_range: tuple[float, float] = (0.01, 0.05),
) -> SyntheticTrajectory:
    """A point sliding `length` m along a random direction from a random start, plus noise and outliers."""
    direction = _random_unit(rng)
    start = rng.uniform(-1.0, 1.0, 3)
    clean = start + np.outer(np.linspace(0.0, length, num_points), direction)
    return SyntheticTrajectory(
        _corrupt(rng, clean, noise, num_outliers, outlier_range), clean, "prismatic", direction, start, float("nan")
    )


def curvature_snr(clean: np.ndarray, noise: float) -> float:
    """sum(d^2) / noise^2, d the distances of the noise-free points from their best-fitting line: the
    non-centrality of the line-versus-circle likelihood-ratio test. Below about IDENTIFIABLE_SNR (50, in
    flexbench.estimation.fit) no estimator tells an arc from a line reliably (2 ln L ratio ~ noncentral
    chi-square(2, snr) against a BIC threshold of 2 ln 2T)."""
    x = clean - clean.mean(axis=0)
    u = np.linalg.svd(x, full_matrices=False)[2][0]
    d2 = ((x - np.outer(x @ u, u)) ** 2).sum()
    return float(d2 / noise**2) if noise > 0 else float("inf")


def axis_bound_deg(trajectory: SyntheticTrajectory, noise: float) -> float:
    """Cramer-Rao bound (deg) on the standard deviation of the estimated axis direction under isotropic Gaussian
    noise `noise`: the inverted Fisher information of the true model (circle or line) at the true path."""
    if trajectory.joint_type == "prismatic":
        along = (trajectory.clean - trajectory.clean.mean(axis=0)) @ trajectory.axis
        return float(np.degrees(noise * np.sqrt(2.0 / (along @ along))))
    c, r = trajectory.origin, trajectory.radius
    m = trajectory.clean[len(trajectory.clean) // 2]
    b = (c - m) / r
    t = cross(b, trajectory.axis)
    jac = _path_derivatives((m, t, b, 1.0 / r), trajectory.clean, ()).jac
    cov = np.linalg.inv(np.einsum("tik,til->kl", jac, jac)) * noise**2
    return float(np.degrees(np.sqrt(cov[3, 3] + cov[4, 4])))


def _random_unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def _corrupt(rng, clean, noise, num_outliers, outlier_range):
    points = clean + rng.normal(scale=noise, size=clean.shape)
    idx = rng.choice(len(clean), num_outliers, replace=False)
    directions = rng.normal(size=(num_outliers, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    points[idx] += directions * rng.uniform(*outlier_range, size=(num_outliers, 1))
    return points
