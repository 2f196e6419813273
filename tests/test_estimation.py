"""Joint estimation on synthetic trajectories generated here (seeded): type accuracy, axis accuracy, conventions,
the likelihood bookkeeping and the degenerate inputs.

The accuracy tests cover every cell of arc angle x radius x noise where the data can tell an arc from a line:
`curvature_snr` (sum of squared arc-to-best-line distances over the noise variance) >= 50. Below that no
estimator can reach 99 % (the line-vs-circle likelihood ratio is then a noncentral chi-square with a small
non-centrality against a BIC threshold of 2 ln 2T); benchmarks/estimation.py prints the whole grid. With 160
points that admits, at 2 mm noise, 10 deg arcs of 1 m radius and 45 deg arcs of 0.1 m (20 deg at 0.1 m is not).
"""

from __future__ import annotations

import numpy as np
import pytest

from flexbench.estimation import EstimationError, FitConfig, estimate_joint, fit_circle
from flexbench.estimation.fit import IDENTIFIABLE_SNR
from flexbench.estimation.synthetic import arc_trajectory, axis_bound_deg, curvature_snr, line_trajectory
from flexbench.estimation.truth import angle_deg
from flexbench.objects.model import axis_angle_matrix

ANGLES_DEG = (10, 20, 45, 90)
RADII = (0.1, 0.3, 1.0)
NOISES = (0.0, 0.5e-3, 1e-3, 2e-3)
TRIALS = 8
MIN_SNR = IDENTIFIABLE_SNR


def _identifiable_cells():
    cells = []
    for angle in ANGLES_DEG:
        for radius in RADII:
            for noise in NOISES:
                clean = arc_trajectory(np.random.default_rng(0), angle, radius, 0.0).clean
                if curvature_snr(clean, noise) >= MIN_SNR:
                    cells.append((angle, radius, noise))
    return cells


@pytest.fixture(scope="module")
def grid_results():
    """Estimates for TRIALS arcs and TRIALS lines (of the arc's length) per identifiable cell, 3 outliers each."""
    out = []
    for cell_index, (angle, radius, noise) in enumerate(_identifiable_cells()):
        rng = np.random.default_rng(1000 + cell_index)
        for _ in range(TRIALS):
            arc = arc_trajectory(rng, angle, radius, noise)
            line = line_trajectory(rng, np.radians(angle) * radius, noise)
            out.append(((angle, radius, noise), arc, estimate_joint(arc.points)))
            out.append(((angle, radius, noise), line, estimate_joint(line.points)))
    return out


def test_grid_covers_the_identifiable_region():
    cells = _identifiable_cells()
    assert len(cells) >= 35
    assert all((a, r, 0.0) in cells for a in ANGLES_DEG for r in RADII)  # noise-free: every arc of >= 10 deg
    assert (10, 1.0, 2e-3) in cells and (45, 0.1, 2e-3) in cells
    assert (10, 0.1, 2e-3) not in cells  # 1.7 cm of arc, 0.4 mm sagitta in 2 mm noise: not identifiable


def test_type_accuracy_on_arcs_and_lines(grid_results):
    for kind in ("revolute", "prismatic"):
        rows = [(cell, est.joint_type == kind) for cell, traj, est in grid_results if traj.joint_type == kind]
        accuracy = np.mean([ok for _, ok in rows])
        assert accuracy >= 0.99, f"{kind}: type accuracy {accuracy:.3f} over {len(rows)} trajectories"
        per_cell: dict = {}
        for cell, ok in rows:
            per_cell.setdefault(cell, []).append(ok)
        worst = min(per_cell, key=lambda c: np.mean(per_cell[c]))
        assert np.mean(per_cell[worst]) >= 0.75, f"{kind}: cell {worst} accuracy {np.mean(per_cell[worst]):.2f}"


def test_axis_error_at_1mm_noise_where_the_bound_allows(grid_results):
    """At 1 mm noise the axis is within 2 deg wherever the Cramer-Rao bound on its standard deviation is <= 0.6 deg."""
    errors = []
    for (_, _, noise), traj, est in grid_results:
        if noise == 1e-3 and est.joint_type == traj.joint_type and axis_bound_deg(traj, noise) <= 0.6:
            errors.append(angle_deg(est.axis, traj.axis))
    assert len(errors) >= 60
    assert np.mean(np.array(errors) <= 2.0) >= 0.99, f"axis errors above 2 deg: {sorted(errors)[-5:]}"


def test_reported_axis_std_is_calibrated(grid_results):
    """err / axis_std of a 2-D angular error is Rayleigh with scale 1/sqrt(2): median 0.83, 99th percentile 2.15."""
    ratios = [
        angle_deg(est.axis, traj.axis) / est.axis_std_deg
        for (_, _, noise), traj, est in grid_results
        if noise > 0 and est.joint_type == traj.joint_type
    ]
    assert 0.55 <= np.median(ratios) <= 1.2
    assert np.percentile(ratios, 99) <= 4.0


def test_revolute_origin_and_radius(grid_results):
    for (_, _, noise), traj, est in grid_results:
        if traj.joint_type == "revolute" and est.joint_type == "revolute" and axis_bound_deg(traj, max(noise, 1e-4)) < 0.3:
            v = est.origin - traj.origin
            assert np.linalg.norm(v - (v @ traj.axis) * traj.axis) < 0.02 * traj.radius + 1e-6
            assert abs(est.radius - traj.radius) < 0.02 * traj.radius + 1e-6


def test_noise_free_estimates_are_exact():
    rng = np.random.default_rng(3)
    arc = arc_trajectory(rng, 30, 0.4, 0.0)
    est = estimate_joint(arc.points)
    assert est.joint_type == "revolute"
    assert angle_deg(est.axis, arc.axis) < 1e-3
    assert np.linalg.norm(est.origin - arc.origin) < 1e-5 and abs(est.radius - 0.4) < 1e-5
    line = line_trajectory(rng, 0.1, 0.0)
    est = estimate_joint(line.points)
    assert est.joint_type == "prismatic" and angle_deg(est.axis, line.axis) < 1e-3
    assert np.linalg.norm(est.origin - line.origin) < 1e-5  # start point (no outlier among the first points)


def test_many_far_outliers_do_not_break_the_fit():
    rng = np.random.default_rng(4)
    arc = arc_trajectory(rng, 45, 0.3, 1e-3, num_outliers=15, outlier_range=(0.05, 0.5))
    est = estimate_joint(arc.points)
    assert est.joint_type == "revolute" and angle_deg(est.axis, arc.axis) < 2.0
    assert abs(est.radius - 0.3) < 0.01
    assert (est.circle.inlier_probability < 0.5).sum() >= 15


def test_first_motion_sets_the_sign():
    """The trajectory goes forward 3 cm, then back 6 cm past its start: the axis points forward."""
    direction = np.array([0.6, 0.8, 0.0])
    s = np.r_[np.linspace(0.0, 0.03, 40), np.linspace(0.03, -0.03, 80)]
    est = estimate_joint(np.outer(s, direction) + np.array([1.0, 2.0, 0.5]))
    assert est.joint_type == "prismatic" and angle_deg(est.axis, direction) < 1e-3
    axis, spoke = np.array([0.0, 0.0, 1.0]), np.array([0.3, 0.0, 0.0])
    angles = np.r_[np.linspace(0.0, -0.2, 40), np.linspace(-0.2, 0.3, 80)]
    est = estimate_joint(np.stack([axis_angle_matrix(axis, a) @ spoke for a in angles]))
    assert est.joint_type == "revolute" and angle_deg(est.axis, -axis) < 1e-3  # first turned clockwise about +z


def test_positive_direction_sets_the_sign():
    """A known opening direction wins over the first motion; one across the path is ignored. The line goes 1 cm
    forward (a part pulled against its limit), then 5 cm back: its first clear motion is the backward leg."""
    direction = np.array([0.6, 0.8, 0.0])
    line = np.outer(np.r_[np.linspace(0.0, 0.01, 20), np.linspace(0.01, -0.05, 100)], direction)
    assert angle_deg(estimate_joint(line).axis, -direction) < 1e-3
    assert angle_deg(estimate_joint(line, positive_direction=direction + [0, 0, 0.3]).axis, direction) < 1e-3
    assert angle_deg(estimate_joint(line, positive_direction=np.array([-0.8, 0.6, 0.0])).axis, -direction) < 1e-3
    axis, spoke = np.array([0.0, 0.0, 1.0]), np.array([0.3, 0.0, 0.0])
    arc = np.stack([axis_angle_matrix(axis, a) @ spoke for a in np.linspace(0.0, 0.3, 60)])
    pull = np.array([0.0, -1.0, 0.2])  # at the start (0.3, 0, 0) this turns the point clockwise about +z
    assert angle_deg(estimate_joint(arc, positive_direction=pull).axis, -axis) < 1e-3


def test_likelihood_bookkeeping_and_bic_choice():
    rng = np.random.default_rng(5)
    for traj in (arc_trajectory(rng, 20, 0.3, 1e-3), line_trajectory(rng, 0.1, 1e-3)):
        est = estimate_joint(traj.points)
        assert est.log_likelihood_ratio == pytest.approx(est.circle.log_likelihood - est.line.log_likelihood)
        assert est.bic_margin == pytest.approx(2 * est.log_likelihood_ratio - 2 * np.log(2 * len(traj.points)))
        assert (est.joint_type == "revolute") == (est.bic_margin > 0)
        assert est.sigma == pytest.approx(1e-3, rel=0.2)


def test_radius_is_bounded_by_max_radius():
    """An exact line: the circle cannot flatten past rho, so the line wins; a 5 m arc needs a larger rho."""
    rng = np.random.default_rng(6)
    line = line_trajectory(rng, 0.3, 0.0)
    est = estimate_joint(line.points)
    assert est.joint_type == "prismatic" and est.circle.radius <= 3.0 + 1e-9
    arc = arc_trajectory(rng, 20, 5.0, 0.0, num_outliers=0)
    assert fit_circle(arc.points).radius <= 3.0 + 1e-9
    wide = fit_circle(arc.points, FitConfig(max_radius=10.0))
    assert wide.radius == pytest.approx(5.0, rel=1e-4)
    assert estimate_joint(arc.points, FitConfig(max_radius=10.0)).joint_type == "revolute"


@pytest.mark.parametrize(
    "points, message",
    [
        (np.zeros((2, 3)), "at least 4 points"),
        (np.zeros((10, 2)), "shape (T, 3)"),
        (np.zeros(3), "shape (T, 3)"),
        (np.zeros((10, 3, 1)), "shape (T, 3)"),
        (np.ones((50, 3)), "no motion"),
        (np.r_[np.linspace([0, 0, 0], [1, 0, 0], 20)[:10], [[np.nan, 0, 0]], np.linspace([0, 0, 0], [1, 0, 0], 20)[10:]], "point 10 is not finite"),
        (np.r_[np.linspace([0, 0, 0], [1, 0, 0], 20), [[np.inf, 0, 0]]], "point 20 is not finite"),
        ([["a", "b", "c"]] * 5, "array of numbers"),
        (np.random.default_rng(0).normal(size=(200, 3)), "no significant motion"),
    ],
)
def test_degenerate_inputs_raise_estimation_error(points, message):
    with pytest.raises(EstimationError, match=message.replace("(", r"\(").replace(")", r"\)")):
        estimate_joint(points)
    assert issubclass(EstimationError, ValueError)


def test_resolvable_radius_is_where_the_curvature_snr_reaches_the_threshold():
    from flexbench.estimation.fit import resolvable_radius

    for angle, radius, noise in ((10, 0.3, 1e-3), (45, 0.1, 2e-3), (90, 1.0, 0.5e-3)):
        clean = arc_trajectory(np.random.default_rng(3), angle, radius, 0.0).clean
        x = clean - clean.mean(axis=0)
        along = x @ np.linalg.svd(x, full_matrices=False)[2][0]
        # the arc's SNR scales as 1 / r^2: it reaches the threshold at radius * sqrt(snr / threshold)
        want = radius * np.sqrt(curvature_snr(clean, noise) / IDENTIFIABLE_SNR)
        assert resolvable_radius(along, noise) == pytest.approx(want, rel=0.15)


def test_calls_the_data_cannot_make_are_flagged_not_identifiable():
    """Where arcs and lines look alike (curvature SNR < 10) the type calls are coin flips; the estimator says so."""
    rng = np.random.default_rng(11)
    wrong, flagged = 0, 0
    for angle, radius, noise in ((5, 0.1, 1e-3), (10, 0.1, 2e-3), (10, 0.1, 1e-3), (20, 0.1, 2e-3), (5, 0.3, 2e-3)):
        for _ in range(12):
            arc = arc_trajectory(rng, angle, radius, noise)
            for traj in (arc, line_trajectory(rng, np.radians(angle) * radius, noise)):
                est = estimate_joint(traj.points)
                if est.joint_type != traj.joint_type:
                    wrong += 1
                    flagged += not est.identifiable
    assert wrong >= 20, "these cells should defeat any estimator"
    assert flagged / wrong >= 0.95, f"{wrong - flagged} of {wrong} wrong calls claimed to be identifiable"


def test_clear_arcs_are_identifiable(grid_results):
    rows = [est.joint_type == "revolute" and est.identifiable for (angle, radius, noise), traj, est in grid_results
            if traj.joint_type == "revolute" and noise > 0 and curvature_snr(traj.clean, noise) >= 2 * MIN_SNR]
    assert len(rows) >= 100 and np.mean(rows) >= 0.97, f"{np.mean(rows):.3f} of {len(rows)}"
