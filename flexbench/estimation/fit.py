"""Joint type and parameters from the trajectory of one material point (a grasped handle), by maximum likelihood.

A prismatic joint moves the point on a line, a revolute joint on a circle about the axis. Both paths are fitted
by maximum likelihood on point-to-path residuals; the joint type is the model with the better BIC.

Noise model (explicit, the same for both models). An observed point is a point of the path plus noise. Write the
noise as its 2-D component normal to the path, r_t, the offset of p_t from its closest point on the path (the
along-path component is absorbed by the unknown foot point, a nuisance parameter of both models, so it cancels
in the comparison). The r_t are i.i.d. from a mixture of an isotropic Gaussian (inliers, standard deviation s
per axis) and a uniform density u (outliers, fraction eps; as in MLESAC, Torr & Zisserman 2000):

    p(r) = (1 - eps) exp(-|r|^2 / (2 s^2)) / (2 pi s^2) + eps u,     u = 1 / (pi D^2),

with D twice the largest distance of a point from the median point, the same for both models. An outlier costs
a constant, wherever it lies, so no path bends toward one. s^2 = sigma_floor^2 + exp(2 tau) keeps the likelihood
finite on noise-free data (sigma_floor is a measurement resolution); eps lies in [1e-4, 0.5]. The path, tau and
eps are found together by a damped Newton ascent (`_maximise`).

Selection. ln L of each model at its maximum; the log-likelihood ratio is ln L_circle - ln L_line. Parameters:
line 4 (point 2, direction 2), circle 6 (centre 3, normal 2, radius 1), both + s and eps. BIC = k ln n - 2 ln L
with n = 2T, the number of scalar residuals the likelihood scores (two per point), so the circle wins iff
ln L_circle - ln L_line > ln 2T. On a straight path 2 (ln L_circle - ln L_line) is about chi-square(2) (exactly
2T ln(1 + 2F / (2T - 6)), F ~ F(2, 2T - 6), for Gaussian noise), so a line is called revolute with probability
about 1 / 2T, the chi-square(2) tail beyond 2 ln 2T (half the rate of ln T). The radius is bounded by
`max_radius` (rho), so a nearly straight path cannot be explained by a huge circle either.

Identifiability. An arc of radius r over a path deviates from its best line by (x^2 - its line fit) / 2r at
position x along it, so over the observed positions and at the fitted noise s it reaches a curvature SNR
(sum of squared deviations / s^2) of IDENTIFIABLE_SNR exactly at `resolvable_radius`: hinges up to that radius
are told from a slide, larger ones are not, whatever the estimator (`benchmarks/estimation.py` shows the BIC
choice getting >= 99 % of arcs right from that SNR on, and no better than chance far below it). A revolute call
is identifiable when its radius is within it; a prismatic one when it reaches `max_radius` (no allowed hinge could
hide in the line). A call that is not identifiable asks for a longer probe.

Uncertainty. The robust (sandwich) covariance H^-1 M H^-1 of the path parameters from the per-point scores
(M) and the Hessian of -ln L (H), reported as the axis direction's angular standard deviation (the root of the
two tilt variances) and the standard deviation of the axis line's position at the origin, across the axis.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexbench.geometry import cross
from flexbench.objects.model import FlexJointType, axis_angle_matrix

IDENTIFIABLE_SNR = 50.0  # curvature SNR from which a type call is reliable (see the module docstring)
MIN_POINTS = 4  # a circle passes through any 3 points, so a type comparison needs at least 4
ETA_RANGE = (np.log(1e-4 / (1 - 1e-4)), 0.0)  # logit of the outlier fraction: eps in [1e-4, 0.5]


class EstimationError(ValueError):
    """The trajectory cannot identify a joint (bad shape, non-finite values, too few points, no motion)."""


@dataclass(frozen=True)
class FitConfig:
    """Estimator settings: radius bound rho (m), noise-scale floor (m), smallest motion accepted (m), Newton budget."""

    max_radius: float = 3.0
    sigma_floor: float = 1e-5
    min_motion: float = 1e-4
    max_iterations: int = 100


@dataclass(frozen=True)
class LineFit:
    """Line: a point on it, unit direction, inlier noise s, outlier fraction, ln L at the maximum, per-point
    distances and inlier probabilities, standard deviations of the direction (rad) and of the line's position (m)."""

    point: np.ndarray
    direction: np.ndarray
    sigma: float
    outlier_fraction: float
    log_likelihood: float
    distances: np.ndarray
    inlier_probability: np.ndarray
    direction_std_rad: float
    point_std: float


@dataclass(frozen=True)
class CircleFit:
    """Circle in 3-D: centre, unit normal (the axis), radius, inlier noise s, outlier fraction, ln L at the maximum,
    per-point distances and inlier probabilities, standard deviations of normal (rad), centre across it and radius (m)."""

    centre: np.ndarray
    normal: np.ndarray
    radius: float
    sigma: float
    outlier_fraction: float
    log_likelihood: float
    distances: np.ndarray
    inlier_probability: np.ndarray
    normal_std_rad: float
    centre_std: float
    radius_std: float


@dataclass(frozen=True)
class JointEstimate:
    """The estimated joint. `axis` is a unit vector signed so that the joint's positive motion (see `estimate_joint`)
    is along it (prismatic) or about it by the right-hand rule (revolute). `origin` is the circle centre (a point on the
    axis) for a revolute joint, the first inlier point projected on the line for a prismatic one. `radius` is NaN
    for a prismatic joint. `log_likelihood_ratio` = ln L_circle - ln L_line; `bic_margin` = BIC_line - BIC_circle
    (positive: revolute). `resolvable_radius` (m): the largest hinge radius this trajectory tells from a slide;
    `identifiable`: the call is one the data can make (module docstring). Standard deviations: axis direction
    (deg), axis position at the origin (m), radius (m)."""

    joint_type: FlexJointType
    axis: np.ndarray
    origin: np.ndarray
    radius: float
    log_likelihood_ratio: float
    bic_margin: float
    resolvable_radius: float
    identifiable: bool
    axis_std_deg: float
    origin_std: float
    radius_std: float
    sigma: float
    num_points: int
    line: LineFit
    circle: CircleFit


def estimate_joint(
    points: np.ndarray, config: FitConfig | None = None, positive_direction: np.ndarray | None = None
) -> JointEstimate:
    """Fit a line and a circle to a (T, 3) trajectory and return the maximum-likelihood (BIC) joint estimate.

    The axis sign: with `positive_direction` (3,), a direction the point is known to move along when the joint moves
    positively (the probe's first push, the handle's outward normal: pulling opens), the path's tangent at the start
    points along it; otherwise, or when that direction is nearly across the path (|cos| < 0.1), the trajectory's
    first clear motion is positive."""
    config = config or FitConfig()
    p = check_trajectory(points, config)
    line = fit_line(p, config)
    circle = fit_circle(p, config, line)
    n = len(p)
    llr = circle.log_likelihood - line.log_likelihood
    bic_margin = 2.0 * llr - (6 - 4) * np.log(2 * n)
    u = line.direction
    along = (p - line.point) @ u
    inlier = line.inlier_probability >= 0.5
    if bic_margin > 0:
        inlier = circle.inlier_probability >= 0.5
        start = p[inlier][0] - circle.centre
        tangent = cross(circle.normal, start - (start @ circle.normal) * circle.normal)
        sign = _sign(tangent, positive_direction, _angles(p, circle.centre, circle.normal), inlier)
        resolvable = resolvable_radius(along[inlier], circle.sigma)
        return JointEstimate(
            "revolute", sign * circle.normal, circle.centre, circle.radius, llr, bic_margin, resolvable,
            bool(circle.radius <= resolvable),
            float(np.degrees(circle.normal_std_rad)), circle.centre_std, circle.radius_std, circle.sigma, n, line, circle,
        )
    origin = line.point + along[inlier][0] * u
    resolvable = resolvable_radius(along[inlier], line.sigma)
    return JointEstimate(
        "prismatic", _sign(u, positive_direction, along, inlier) * u, origin, float("nan"), llr, bic_margin,
        resolvable, bool(resolvable >= config.max_radius),
        float(np.degrees(line.direction_std_rad)), line.point_std, float("nan"), line.sigma, n, line, circle,
    )


def resolvable_radius(along: np.ndarray, sigma: float) -> float:
    """The largest arc radius (m) whose deviation from a line, over points at positions `along` (m) on it, reaches
    IDENTIFIABLE_SNR at per-axis noise `sigma` (m)."""
    x = along - along.mean()
    bulge = x * x
    bulge -= bulge.mean() + x * (bulge @ x) / max(x @ x, 1e-300)  # what a line through the points cannot absorb
    return float(np.sqrt(bulge @ bulge / (4.0 * IDENTIFIABLE_SNR)) / sigma)


def check_trajectory(points: np.ndarray, config: FitConfig | None = None) -> np.ndarray:
    """The trajectory as a float (T, 3) array, or an EstimationError saying what is wrong with it."""
    config = config or FitConfig()
    try:
        p = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise EstimationError(f"trajectory: expected a (T, 3) array of numbers, got {type(points).__name__}") from exc
    if p.ndim != 2 or p.shape[1] != 3:
        raise EstimationError(f"trajectory: expected shape (T, 3), got {p.shape}")
    if len(p) < MIN_POINTS:
        raise EstimationError(f"trajectory: expected at least {MIN_POINTS} points, got {len(p)}")
    bad = ~np.isfinite(p).all(axis=1)
    if bad.any():
        raise EstimationError(f"trajectory: point {int(np.flatnonzero(bad)[0])} is not finite ({int(bad.sum())} bad)")
    motion = np.linalg.norm(p - np.median(p, axis=0), axis=1).max()
    if motion < config.min_motion:
        raise EstimationError(
            f"trajectory: no motion (every point within {motion:.2e} m of the median; need {config.min_motion} m)"
        )
    spread = np.linalg.svd(_centred(p, _trim_weights(p)), compute_uv=False)
    if spread[0] < 2.0 * spread[2]:
        raise EstimationError(
            f"trajectory: no significant motion (an isotropic cloud: largest/smallest spread "
            f"{spread[0] / max(spread[2], 1e-300):.2f} < 2)"
        )
    return p


# ---- line ----------------------------------------------------------------------------------------------------
def fit_line(points: np.ndarray, config: FitConfig | None = None) -> LineFit:
    """Line by maximum likelihood: trimmed PCA start, then `_maximise` on the path model with k held at 0 (and
    the rotation about the line, which changes nothing, held too)."""
    config = config or FitConfig()
    p = np.asarray(points, dtype=np.float64)
    w = _trim_weights(p)
    basis = np.linalg.svd(_centred(p, w), full_matrices=False)[2]
    start = ((w @ p) / w.sum(), basis[0], basis[1], 0.0)
    fit = _maximise(p, start, (ROTATE_T, CURVATURE), _outlier_log_density(p), config)
    point, direction, _, _ = fit.state
    cov = fit.covariance
    return LineFit(
        point=point,
        direction=direction,
        sigma=fit.sigma,
        outlier_fraction=fit.outlier_fraction,
        log_likelihood=fit.log_likelihood,
        distances=np.linalg.norm(fit.residuals, axis=1),
        inlier_probability=fit.inlier_probability,
        direction_std_rad=_std(cov, ROTATE_N, ROTATE_B),
        point_std=_std(cov, SHIFT_B, SHIFT_N),
    )


# ---- circle --------------------------------------------------------------------------------------------------
def fit_circle(points: np.ndarray, config: FitConfig | None = None, line: LineFit | None = None) -> CircleFit:
    """Circle by maximum likelihood: `_maximise` on the path model from two starts, keeping the more likely fit.

    Starts: the algebraic (Kasa) circle in the PCA plane of the points less gross outliers (good when the path is
    clearly curved), and the parabola that best follows the line fit's residuals, weighted by its inlier
    probabilities (good when the path is nearly straight and the plane is ill-defined); `line` defaults to
    `fit_line(points)`. The radius bound is |k| >= 1 / max_radius: a fit that ends flatter is refit with |k| held
    at the bound."""
    config = config or FitConfig()
    p = np.asarray(points, dtype=np.float64)
    line = line or fit_line(p, config)
    trim = _trim_weights(p)
    log_u = _outlier_log_density(p)
    k_min = 1.0 / config.max_radius
    plane = np.linalg.svd(_centred(p, trim), full_matrices=False)[2][:2]
    starts = [_kasa_start(p, trim, plane), _parabola_start(p, line)]
    d0, d1 = (np.linalg.norm(_path_residuals(st, p), axis=1) for st in starts)
    if np.abs(d1 - d0).max() <= 0.1 * np.median(d0) + config.sigma_floor:
        starts = starts[:1]  # the same circle
    best = None
    for start in starts:
        fit = _maximise(p, start, (), log_u, config)
        m, t, b, k = fit.state
        if abs(k) < k_min:
            fit = _maximise(p, (m, t, b, k_min if k >= 0 else -k_min), (CURVATURE,), log_u, config)
        if best is None or fit.log_likelihood > best.log_likelihood:
            best = fit
    m, t, b, k = best.state
    cov = best.covariance
    # centre = m + b / k moves, across the axis, by -w_n / k along t and by (shift_b - dk / k^2) along b
    across = np.zeros((2, 6))
    across[0, ROTATE_N], across[1, SHIFT_B], across[1, CURVATURE] = -1.0 / k, 1.0, -1.0 / k**2
    return CircleFit(
        centre=m + b / k,
        normal=cross(t, b),
        radius=float(1.0 / abs(k)),
        sigma=best.sigma,
        outlier_fraction=best.outlier_fraction,
        log_likelihood=best.log_likelihood,
        distances=np.linalg.norm(best.residuals, axis=1),
        inlier_probability=best.inlier_probability,
        normal_std_rad=_std(cov, ROTATE_T, ROTATE_B),
        centre_std=_std(across @ cov @ across.T, 0, 1),
        radius_std=_std(cov, CURVATURE) / k**2,
    )


def _parabola_start(p: np.ndarray, line: LineFit):
    """Start (m, t, b, k) from the parabola q(s) = q0 + q1 s + q2 s^2 fitted, weighted by the line's inlier
    probabilities, to the offsets q of the points from the line against their position s along it: the curvature
    vector is 2 q2, the tangent u + q1, m = point + q0."""
    u, w = line.direction, line.inlier_probability
    x = p - line.point
    along = x @ u
    offset = x - np.outer(along, u)
    design = np.c_[np.ones(len(p)), along, along**2]
    coef = np.linalg.lstsq(design * w[:, None], offset * w[:, None], rcond=None)[0]
    t = u + coef[1]
    t /= np.linalg.norm(t)
    curvature = 2.0 * (coef[2] - (coef[2] @ t) * t)
    k = np.linalg.norm(curvature)
    b = curvature / k if k > 1e-12 else _perpendicular_basis(t)[0]
    return line.point + coef[0], t, b, float(k)


def _kasa_start(p: np.ndarray, w: np.ndarray, plane: np.ndarray):
    """Start (m, t, b, k) from the algebraic circle in `plane` (rows: in-plane unit vectors): x^2 + y^2 + D x + E y
    + F = 0 by weighted linear least squares, reweighted twice by its geometric residuals; m is the circle point
    nearest the weighted centroid. A degenerate (straight) fit starts as the principal line, k = 0."""
    c0 = (w @ p) / w.sum()
    xy = (p - c0) @ plane.T
    a = np.c_[xy, np.ones(len(p))]
    rhs = -(xy**2).sum(axis=1)
    wk = w.copy()
    for _ in range(3):
        coef = np.linalg.lstsq(a * wk[:, None], rhs * wk, rcond=None)[0]
        centre = -0.5 * coef[:2]
        radius = np.sqrt(max(centre @ centre - coef[2], 0.0))
        d = np.abs(np.linalg.norm(xy - centre, axis=1) - radius)
        wk = w / (1.0 + (d / max(np.median(d[w >= np.median(w)]), 1e-12)) ** 2)
    normal = cross(plane[0], plane[1])
    dist = np.linalg.norm(centre)
    if not (np.isfinite(radius) and 0.0 < radius < 1e6 and dist > 0.0):
        return c0, plane[0], plane[1], 0.0
    b = (centre / dist) @ plane
    return c0 + b * (dist - radius), cross(b, normal), b, 1.0 / radius


# ---- the path model: a circle through m, or a line (k = 0) --------------------------------------------------
# State (m, t, b, k): a point m on the path, an orthonormal frame (tangent t, b toward the centre, n = t x b) and the
# signed curvature k (centre m + b / k). Smooth through k = 0, so short, nearly straight arcs are well conditioned.
# Local parameters of a step, in this order:
SHIFT_B, SHIFT_N, ROTATE_N, ROTATE_T, ROTATE_B, CURVATURE = range(6)
_SHIFT_AXIS = {SHIFT_B: 1, SHIFT_N: 2}  # frame axis (t = 0, b = 1, n = 2) of each shift and rotation
_ROTATION_AXIS = {ROTATE_N: 2, ROTATE_T: 0, ROTATE_B: 1}
_ROTATION_SELECT = np.zeros((3, 3))  # row j: the frame axis of rotation parameter ROTATE_N + j
for _j, _axis in enumerate(_ROTATION_AXIS.values()):
    _ROTATION_SELECT[_j, _axis] = 1.0
# d^2 c / d shift d rotation = e_rotation x e_shift, constant
_SHIFT_ROTATION = np.zeros((3, 6, 6))
for _i, _si in _SHIFT_AXIS.items():
    for _j, _ri in _ROTATION_AXIS.items():
        _SHIFT_ROTATION[:, _i, _j] = _SHIFT_ROTATION[:, _j, _i] = cross(np.eye(3)[_ri], np.eye(3)[_si])


def _path_residuals(state, p: np.ndarray) -> np.ndarray:
    """Residuals (T, 2) = (signed in-plane distance - radius, height above the plane) of the points from the path.

    With (x, y, h) the coordinates of p - m in the frame (t, b, n), the radial residual is e = A / (1 + S),
    A = k (x^2 + y^2) - 2 y, S = sqrt(1 + k A): -y (the line) at k = 0, sign(k) (distance from the centre -
    radius) otherwise, without cancellation for small k."""
    m, t, b, k = state
    c = (p - m) @ np.array([t, b, cross(t, b)]).T
    a = k * (c[:, 0] ** 2 + c[:, 1] ** 2) - 2.0 * c[:, 1]
    r = np.empty((len(p), 2))
    r[:, 0] = a / (1.0 + np.sqrt(np.maximum(1.0 + k * a, 1e-24)))
    r[:, 1] = c[:, 2]
    return r


@dataclass(frozen=True)
class _PathDerivatives:
    """First and second derivatives of the residuals in the local parameters at a state (held ones zeroed).

    A step moves the frame coordinates c = (x, y, h) to exp(-[w]x)(c - s_b e_b - s_n e_n) for the rotation vector
    w; `dc` (T, 3, 6) is its first derivative, and its second derivative is a constant shift-rotation part plus
    1/2 (e_b c_a + e_a c_b) - delta_ab c between rotations a, b. e(x, y, k) has gradient `grad_xy`, Hessian
    `hess_xy` in (x, y), mixed derivatives `cross_k` (T, 6) with k, and second k-derivative `e_kk`."""

    jac: np.ndarray
    c: np.ndarray
    dc: np.ndarray
    grad_xy: np.ndarray
    hess_xy: np.ndarray
    cross_k: np.ndarray
    e_kk: np.ndarray
    held: tuple[int, ...]

    def curvature(self, rho: np.ndarray) -> np.ndarray:
        """sum_t sum_i rho[t, i] d^2 r[t, i] / d theta^2, (6, 6), for per-residual weights rho (T, 2)."""
        dxy = self.dc[:, :2]
        out = dxy.reshape(-1, 6).T @ ((rho[:, 0, None, None] * self.hess_xy) @ dxy).reshape(-1, 6)
        beta = np.empty((len(rho), 3))  # weight of each frame coordinate's second derivative
        beta[:, :2] = rho[:, :1] * self.grad_xy
        beta[:, 2] = rho[:, 1]
        out += np.einsum("u,uij->ij", beta.sum(axis=0), _SHIFT_ROTATION)
        along, weight = self.c @ _ROTATION_SELECT.T, beta @ _ROTATION_SELECT.T
        rot = slice(ROTATE_N, ROTATE_B + 1)
        out[rot, rot] += 0.5 * (along.T @ weight + weight.T @ along) - np.eye(3) * np.sum(beta * self.c)
        k_row = rho[:, 0] @ self.cross_k
        out[CURVATURE, :] += k_row
        out[:, CURVATURE] += k_row
        out[CURVATURE, CURVATURE] += rho[:, 0] @ self.e_kk
        if self.held:
            held = list(self.held)
            out[held, :] = 0.0
            out[:, held] = 0.0
        return out


def _path_derivatives(state, p: np.ndarray, held: tuple[int, ...]) -> _PathDerivatives:
    """Derivatives of `_path_residuals` in the local parameters (see `_PathDerivatives`); `held` ones are zero."""
    m, t, b, k = state
    c = (p - m) @ np.array([t, b, cross(t, b)]).T
    n = len(p)
    dc = np.zeros((n, 3, 6))
    for i, axis in _SHIFT_AXIS.items():
        dc[:, axis, i] = -1.0
    x, y, h = c[:, 0], c[:, 1], c[:, 2]  # d c / d rotation about axis e is -e x c:
    dc[:, 0, ROTATE_N], dc[:, 1, ROTATE_N] = y, -x
    dc[:, 1, ROTATE_T], dc[:, 2, ROTATE_T] = h, -y
    dc[:, 0, ROTATE_B], dc[:, 2, ROTATE_B] = -h, x
    a = k * (x * x + y * y) - 2.0 * y
    s = np.sqrt(np.maximum(1.0 + k * a, 1e-24))
    e = a / (1.0 + s)
    # e(A, k): e_A = 1 / 2S, e_k = -e^2 / 2S, and their derivatives; A_x = 2 k x, A_y = 2 k y - 2, A_k = x^2 + y^2
    e_a, e_k = 0.5 / s, -0.5 * e * e / s
    e_aa, e_ak = -0.25 * k / s**3, -0.25 * a / s**3
    a_x, a_y, a_k = 2.0 * k * x, 2.0 * k * y - 2.0, x * x + y * y
    grad_xy = np.stack([e_a * a_x, e_a * a_y], axis=1)
    hess_xy = np.empty((n, 2, 2))
    hess_xy[:, 0, 0] = e_aa * a_x * a_x + 2.0 * k * e_a
    hess_xy[:, 0, 1] = hess_xy[:, 1, 0] = e_aa * a_x * a_y
    hess_xy[:, 1, 1] = e_aa * a_y * a_y + 2.0 * k * e_a
    mixed = e_aa * a_k + e_ak
    cross_k = (mixed * a_x + 2.0 * x * e_a)[:, None] * dc[:, 0] + (mixed * a_y + 2.0 * y * e_a)[:, None] * dc[:, 1]
    e_kk = e_aa * a_k * a_k + 2.0 * e_ak * a_k + 0.5 * e**3 / s**2 + 0.25 * e * e * a / s**3
    jac = np.empty((n, 2, 6))
    jac[:, 0] = grad_xy[:, :1] * dc[:, 0] + grad_xy[:, 1:] * dc[:, 1]
    jac[:, 0, CURVATURE] += e_a * a_k + e_k
    jac[:, 1] = dc[:, 2]
    if held:
        jac[:, :, list(held)] = 0.0
    return _PathDerivatives(jac, c, dc, grad_xy, hess_xy, cross_k, e_kk, tuple(held))


def _retract(state, step):
    """Apply a local step: shift m along b, n; rotate the frame by the rotation vector w_n n + w_t t + w_b b; add dk."""
    m, t, b, k = state
    n = cross(t, b)
    omega = step[ROTATE_N] * n + step[ROTATE_T] * t + step[ROTATE_B] * b
    angle = np.linalg.norm(omega)
    rotation = axis_angle_matrix(omega / angle, angle) if angle > 0 else np.eye(3)
    return m + step[SHIFT_B] * b + step[SHIFT_N] * n, rotation @ t, rotation @ b, k + step[CURVATURE]


# ---- maximum likelihood --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Optimum:
    state: tuple
    sigma: float
    outlier_fraction: float
    residuals: np.ndarray
    log_likelihood: float
    inlier_probability: np.ndarray
    covariance: np.ndarray  # of the 6 local path parameters at `state` (zero rows for held ones)


def _maximise(p: np.ndarray, state, held: tuple[int, ...], log_u: float, config: FitConfig) -> _Optimum:
    """Damped Newton (Levenberg-Marquardt) ascent of the mixture log-likelihood, jointly in the path (a local chart
    at `state`, re-centred every step), tau (s^2 = sigma_floor^2 + exp(2 tau)) and eta = logit(eps), with the exact
    Hessian (a Gauss-Newton one is far off where a step mostly rotates the residual vectors, as the plane's tilt
    about a short arc's tangent does)."""
    floor2 = config.sigma_floor**2
    tau_range = (np.log(config.sigma_floor) - 5.0, np.log(config.sigma_floor) + 35.0)  # below: exp(2 tau) << floor
    r, deriv = _path_residuals(state, p), _path_derivatives(state, p, held)
    tau0 = 0.5 * np.log(max(np.median((r**2).sum(axis=1)) / (2 * np.log(2)), floor2))  # 2-D Gaussian: 2 ln2 s^2
    nuisance = np.array([np.clip(tau0, *tau_range), np.log(0.05 / 0.95)])
    log_l = _log_likelihood(r, nuisance, log_u, floor2).sum()
    damping = 1e-3
    for _ in range(config.max_iterations):
        grad, hess = _derivatives(r, deriv, nuisance, log_u, floor2)
        for _ in range(30):
            step = -np.linalg.solve(hess + damping * np.diag(np.abs(np.diag(hess)) + 1e-12), grad)
            cand = _retract(state, step[:-2])
            cand_nuisance = np.array(
                [np.clip(nuisance[0] + step[-2], *tau_range), np.clip(nuisance[1] + step[-1], *ETA_RANGE)]
            )
            cand_r = _path_residuals(cand, p)
            cand_log_l = _log_likelihood(cand_r, cand_nuisance, log_u, floor2).sum()
            if cand_log_l >= log_l:
                break
            damping *= 10.0
        else:
            break  # no step gains: converged to the precision of the arithmetic
        gain = cand_log_l - log_l
        state, nuisance, r, log_l = cand, cand_nuisance, cand_r, cand_log_l
        deriv = _path_derivatives(state, p, held)
        damping = max(damping / 10.0, 1e-12)
        if gain <= 1e-10 * (1.0 + abs(log_l)):
            break
    # sandwich covariance of path and tau, eps held (it may sit on its bound)
    scores = _scores(r, deriv.jac, nuisance, log_u, floor2)[:, :-1]
    h_inv = np.linalg.pinv(_derivatives(r, deriv, nuisance, log_u, floor2)[1][:-1, :-1])
    cov = h_inv @ (scores.T @ scores) @ h_inv
    log_in, log_p = _log_terms(r, nuisance, log_u, floor2)
    return _Optimum(
        state=state,
        sigma=float(np.sqrt(floor2 + np.exp(2 * nuisance[0]))),
        outlier_fraction=float(1.0 / (1.0 + np.exp(-nuisance[1]))),
        residuals=r,
        log_likelihood=float(log_l),
        inlier_probability=np.exp(log_in - log_p),
        covariance=cov[:-1, :-1],
    )


def _log_terms(r, nuisance, log_u, floor2):
    """Per point: ln of the inlier term (1 - eps) N(r; 0, s^2 I) and ln of the mixture density."""
    tau, eta = nuisance
    v = floor2 + np.exp(2 * tau)
    log_eps, log_keep = -np.logaddexp(0.0, -eta), -np.logaddexp(0.0, eta)
    log_in = log_keep - (r**2).sum(axis=1) / (2 * v) - np.log(2 * np.pi * v)
    return log_in, np.logaddexp(log_in, log_eps + log_u)


def _log_likelihood(r, nuisance, log_u, floor2) -> np.ndarray:
    return _log_terms(r, nuisance, log_u, floor2)[1]


def _scores(r, jac, nuisance, log_u, floor2):
    """Per-point gradients (T, 8) of -ln L in (path parameters, tau, eta), with gamma the inlier probability and
    v = s^2: path gamma J^T r / v, tau gamma (1/v - |r|^2 / 2v^2) dv/dtau, eta gamma + eps - 1."""
    tau, eta = nuisance
    dv = 2.0 * np.exp(2 * tau)
    v = floor2 + dv / 2
    log_in, log_p = _log_terms(r, nuisance, log_u, floor2)
    gamma = np.exp(log_in - log_p)
    out = np.empty((len(r), jac.shape[2] + 2))
    out[:, :-2] = (gamma / v)[:, None] * np.einsum("tik,ti->tk", jac, r)
    out[:, -2] = gamma * (1.0 / v - (r**2).sum(axis=1) / (2 * v * v)) * dv
    out[:, -1] = gamma + 1.0 / (1.0 + np.exp(-eta)) - 1.0
    return out


def _derivatives(r, deriv: _PathDerivatives, nuisance, log_u, floor2):
    """Gradient (8,) and exact Hessian (8, 8) of -ln L in (path parameters, tau, eta). With z = |r|^2, gamma the
    inlier probability, dgamma/dv = gamma (1 - gamma)(z / 2v^2 - 1/v) and dgamma/deta = -gamma (1 - gamma)."""
    jac = deriv.jac
    tau, eta = nuisance
    dv = 2.0 * np.exp(2 * tau)
    v = floor2 + dv / 2
    eps = 1.0 / (1.0 + np.exp(-eta))
    z = (r**2).sum(axis=1)
    log_in, log_p = _log_terms(r, nuisance, log_u, floor2)
    gamma = np.exp(log_in - log_p)
    mix = gamma * (1.0 - gamma)
    jr = np.einsum("tik,ti->tk", jac, r)
    k = jac.shape[2]
    grad = _scores(r, jac, nuisance, log_u, floor2).sum(axis=0)
    hess = np.empty((k + 2, k + 2))
    weighted = (gamma / v)[:, None, None] * jac
    hess[:k, :k] = (
        weighted.reshape(-1, k).T @ jac.reshape(-1, k)
        + deriv.curvature((gamma / v)[:, None] * r)
        - (mix / v**2 * jr.T) @ jr
    )
    dgamma_dv = mix * (z / (2 * v * v) - 1.0 / v)
    hess[:k, k] = hess[k, :k] = ((dgamma_dv / v - gamma / v**2) * dv) @ jr
    hess[:k, k + 1] = hess[k + 1, :k] = -(mix / v) @ jr
    radial = 1.0 / v - z / (2 * v * v)
    hess[k, k] = np.sum(
        (dgamma_dv * radial + gamma * (z / v**3 - 1.0 / v**2)) * dv * dv + gamma * radial * 2 * dv
    )
    hess[k, k + 1] = hess[k + 1, k] = -np.sum(mix * radial) * dv
    hess[k + 1, k + 1] = np.sum(eps * (1.0 - eps) - mix)
    return grad, hess


# ---- shared pieces -------------------------------------------------------------------------------------------
def _std(cov: np.ndarray, *indices: int) -> float:
    """Root of the summed variances (clipped at 0: an ill-conditioned fit can round one slightly negative)."""
    return float(np.sqrt(max(sum(cov[i, i] for i in indices), 0.0)))


def _outlier_log_density(p: np.ndarray) -> float:
    """ln u of the uniform outlier density over a disc of radius D = twice the largest distance from the median."""
    reach = 2.0 * np.linalg.norm(p - np.median(p, axis=0), axis=1).max()
    return float(-np.log(np.pi * reach**2))


def _trim_weights(p: np.ndarray) -> np.ndarray:
    """Initial weights: 0 for gross outliers, farther from the median point than 2.5x the 90th percentile of that
    distance (a percentile, not the median, because a probe dwells: half its points may sit in one place), else 1."""
    d = np.linalg.norm(p - np.median(p, axis=0), axis=1)
    return (d <= 2.5 * np.percentile(d, 90) + 1e-12).astype(np.float64)


def _centred(p: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Points about their weighted centroid, scaled by sqrt(w): their SVD is the weighted PCA."""
    return np.sqrt(w)[:, None] * (p - (w @ p) / w.sum())


def _perpendicular_basis(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors completing u to a right-handed orthonormal basis (e1, e2, u)."""
    helper = np.eye(3)[np.argmin(np.abs(u))]
    e1 = cross(helper, u)
    e1 /= np.linalg.norm(e1)
    return e1, cross(u, e1)


def _angles(p: np.ndarray, centre: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Unwrapped angle (rad) of each point about the axis (centre, normal), right-hand rule."""
    e1, e2 = _perpendicular_basis(normal)
    v = p - centre
    return np.unwrap(np.arctan2(v @ e2, v @ e1))


def _sign(tangent: np.ndarray, positive_direction: np.ndarray | None, coordinate: np.ndarray, inlier: np.ndarray) -> float:
    """+1 or -1: the sign that makes `tangent` (the path's direction of increasing `coordinate` at the start) point
    along `positive_direction`, or, without a usable one, that makes the first clear motion increase `coordinate`."""
    if positive_direction is not None:
        cos = tangent @ positive_direction / (np.linalg.norm(tangent) * np.linalg.norm(positive_direction) + 1e-300)
        if abs(cos) >= 0.1:
            return 1.0 if cos > 0 else -1.0
    return _first_motion_sign(coordinate, inlier)


def _first_motion_sign(coordinate: np.ndarray, inlier: np.ndarray) -> float:
    """+1 if the trajectory's first clear motion increases `coordinate`, else -1. Over the inliers: the sign of the
    median of the first 5 that lie farther from the start (median of the first 5) than half the extent (95th
    percentile)."""
    d = coordinate[inlier] - np.median(coordinate[inlier][:5])
    far = d[np.abs(d) > 0.5 * np.percentile(np.abs(d), 95)]
    return 1.0 if np.median(far[:5]) >= 0 else -1.0
