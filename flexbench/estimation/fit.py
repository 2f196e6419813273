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
line 4 (point 2, direction 2), circle 6 (centre 3, normal 2, radius 1), both + s and eps, so with
BIC = k ln T - 2 ln L the circle wins iff ln L_circle - ln L_line > ln T. The radius is bounded by `max_radius`
(rho), so a nearly straight path cannot be explained by a huge circle either.

Uncertainty. The robust (sandwich) covariance H^-1 M H^-1 of the path parameters from the per-point scores
(M) and the Hessian of -ln L (H), reported as the axis direction's angular standard deviation (the root of the
two tilt variances) and the standard deviation of the axis line's position at the origin, across the axis.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexbench.objects.model import FlexJointType, axis_angle_matrix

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
    """The estimated joint. `axis` is a unit vector signed so that the trajectory's first motion is positive along
    it (prismatic) or about it by the right-hand rule (revolute). `origin` is the circle centre (a point on the
    axis) for a revolute joint, the first inlier point projected on the line for a prismatic one. `radius` is NaN for a
    prismatic joint. `log_likelihood_ratio` = ln L_circle - ln L_line; `bic_margin` = BIC_line - BIC_circle
    (positive: revolute). Standard deviations: axis direction (deg), axis position at the origin (m), radius (m)."""

    joint_type: FlexJointType
    axis: np.ndarray
    origin: np.ndarray
    radius: float
    log_likelihood_ratio: float
    bic_margin: float
    axis_std_deg: float
    origin_std: float
    radius_std: float
    sigma: float
    num_points: int
    line: LineFit
    circle: CircleFit


def estimate_joint(points: np.ndarray, config: FitConfig | None = None) -> JointEstimate:
    """Fit a line and a circle to a (T, 3) trajectory and return the maximum-likelihood (BIC) joint estimate."""
    config = config or FitConfig()
    p = check_trajectory(points, config)
    line = fit_line(p, config)
    circle = fit_circle(p, config, line.inlier_probability)
    n = len(p)
    llr = circle.log_likelihood - line.log_likelihood
    bic_margin = 2.0 * llr - (6 - 4) * np.log(n)
    if bic_margin > 0:
        inlier = circle.inlier_probability >= 0.5
        axis = _first_motion_sign(_angles(p, circle.centre, circle.normal), inlier) * circle.normal
        return JointEstimate(
            "revolute", axis, circle.centre, circle.radius, llr, bic_margin, float(np.degrees(circle.normal_std_rad)),
            circle.centre_std, circle.radius_std, circle.sigma, n, line, circle,
        )
    u = line.direction
    along = (p - line.point) @ u
    inlier = line.inlier_probability >= 0.5
    origin = line.point + along[inlier][0] * u
    return JointEstimate(
        "prismatic", _first_motion_sign(along, inlier) * u, origin, float("nan"), llr, bic_margin,
        float(np.degrees(line.direction_std_rad)), line.point_std, float("nan"), line.sigma, n, line, circle,
    )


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
    """Line by maximum likelihood: trimmed PCA start, then `_maximise` on the point-to-line offsets."""
    config = config or FitConfig()
    p = np.asarray(points, dtype=np.float64)
    w = _trim_weights(p)
    start = ((w @ p) / w.sum(), np.linalg.svd(_centred(p, w), full_matrices=False)[2][0])
    fit = _maximise(lambda st: _line_residuals(st, p), _line_retract, start, _outlier_log_density(p), config)
    point, direction = fit.state
    cov = fit.covariance
    return LineFit(
        point=point,
        direction=direction,
        sigma=fit.sigma,
        outlier_fraction=fit.outlier_fraction,
        log_likelihood=fit.log_likelihood,
        distances=np.linalg.norm(fit.residuals, axis=1),
        inlier_probability=fit.inlier_probability,
        direction_std_rad=float(np.sqrt(cov[2, 2] + cov[3, 3])),
        point_std=float(np.sqrt(cov[0, 0] + cov[1, 1])),
    )


def _line_residuals(state, p):
    """Residuals (T, 2): offsets from the line along e1, e2 of `_perpendicular_basis(direction)`, and their Jacobian
    (T, 2, 4) in the local parameters (point shift along e1, e2; direction tilt toward e1, e2)."""
    point, u = state
    e = np.array(_perpendicular_basis(u))
    x = p - point
    jac = np.zeros((len(p), 2, 4))
    jac[:, 0, 0] = jac[:, 1, 1] = -1.0
    jac[:, 0, 2] = jac[:, 1, 3] = -(x @ u)
    return x @ e.T, jac


def _line_retract(state, step):
    point, u = state
    e1, e2 = _perpendicular_basis(u)
    v = u + step[2] * e1 + step[3] * e2
    return point + step[0] * e1 + step[1] * e2, v / np.linalg.norm(v)


# ---- circle --------------------------------------------------------------------------------------------------
def fit_circle(points: np.ndarray, config: FitConfig | None = None, weights: np.ndarray | None = None) -> CircleFit:
    """Circle by maximum likelihood: weighted PCA plane, algebraic (Kasa) circle, then `_maximise` on the
    point-to-circle residuals (in-plane distance - radius, height above the plane).

    The circle is parametrised by a point m on it, an orthonormal frame (tangent t, b toward the centre, normal
    n = t x b) and the signed curvature k (centre m + b / k): smooth through k = 0 (a line), so short, nearly
    straight arcs are well conditioned. The radius bound is |k| >= 1 / max_radius: a fit that ends flatter is refit
    with |k| held at the bound. The start plane is the weighted PCA plane; when it is ill-defined (a nearly straight
    path: middle spread under 3x the least) the plane through the least principal direction is tried too, and the
    more likely fit is kept. `weights` (T,) weight the start
    (default: the line fit's inlier probabilities, which discount outliers that would tilt a short arc's plane)."""
    config = config or FitConfig()
    p = np.asarray(points, dtype=np.float64)
    w = fit_line(p, config).inlier_probability if weights is None else np.asarray(weights, dtype=np.float64)
    _, spread, basis = np.linalg.svd(_centred(p, w), full_matrices=False)
    planes = [basis[[0, 1]]] if spread[1] > 3.0 * spread[2] else [basis[[0, 1]], basis[[0, 2]]]
    log_u = _outlier_log_density(p)
    k_min = 1.0 / config.max_radius
    best = None
    for plane in planes:
        fit = _maximise(lambda st: _circle_residuals(st, p, False), _circle_retract, _kasa_start(p, w, plane), log_u, config)
        m, t, b, k = fit.state
        if abs(k) < k_min:
            bounded = (m, t, b, k_min if k >= 0 else -k_min)
            fit = _maximise(lambda st: _circle_residuals(st, p, True), _circle_retract, bounded, log_u, config)
        if best is None or fit.log_likelihood > best.log_likelihood:
            best = fit
    m, t, b, k = best.state
    cov = best.covariance
    # centre = m + b / k moves, across the axis, by -w_n / k along t and by (shift_b - dk / k^2) along b
    across = np.zeros((2, 6))
    across[0, 2], across[1, 0], across[1, 5] = -1.0 / k, 1.0, -1.0 / k**2
    return CircleFit(
        centre=m + b / k,
        normal=_cross(t, b),
        radius=float(1.0 / abs(k)),
        sigma=best.sigma,
        outlier_fraction=best.outlier_fraction,
        log_likelihood=best.log_likelihood,
        distances=np.linalg.norm(best.residuals, axis=1),
        inlier_probability=best.inlier_probability,
        normal_std_rad=float(np.sqrt(cov[3, 3] + cov[4, 4])),
        centre_std=float(np.sqrt(np.trace(across @ cov @ across.T))),
        radius_std=float(np.sqrt(cov[5, 5]) / k**2),
    )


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
    normal = _cross(plane[0], plane[1])
    dist = np.linalg.norm(centre)
    if not (np.isfinite(radius) and 0.0 < radius < 1e6 and dist > 0.0):
        return c0, plane[0], plane[1], 0.0
    b = (centre / dist) @ plane
    return c0 + b * (dist - radius), _cross(b, normal), b, 1.0 / radius


def _circle_residuals(state, p: np.ndarray, hold_curvature: bool):
    """Residuals (T, 2) = (signed in-plane distance - radius, height above the plane) and their Jacobian (T, 2, 6) in
    the local parameters (shift of m along b, n; rotation about n, t, b; curvature, its column zero when held).

    With x, y, h the coordinates of p - m in (t, b, n), the radial residual is written without cancellation as
    (k (x^2 + y^2) - 2 y) / (1 + S), S = sqrt(1 - 2 k y + k^2 (x^2 + y^2)): -y (the line) at k = 0, and
    sign(k) (distance from the centre - radius) otherwise."""
    m, t, b, k = state
    v = p - m
    x, y, h = v @ t, v @ b, v @ _cross(t, b)
    rr = x * x + y * y
    s = np.sqrt(np.maximum(1.0 - 2.0 * k * y + k * k * rr, 1e-24))
    den = 1.0 + s
    e = (k * rr - 2.0 * y) / den
    e_x = (2.0 * k * x - e * k * k * x / s) / den
    e_y = (2.0 * k * y - 2.0 - e * k * (k * y - 1.0) / s) / den
    e_k = (rr - e * (k * rr - y) / s) / den
    jac = np.zeros((len(p), 2, 6))
    jac[:, 0, 0] = -e_y  # m along b: y -> y - 1
    jac[:, 1, 1] = -1.0  # m along n: h -> h - 1
    jac[:, 0, 2] = e_x * y - e_y * x  # rotation about n: x -> x + y w, y -> y - x w
    jac[:, 0, 3] = e_y * h  # rotation about t: y -> y + h w, h -> h - y w
    jac[:, 1, 3] = -y
    jac[:, 0, 4] = -e_x * h  # rotation about b: x -> x - h w, h -> h + x w
    jac[:, 1, 4] = x
    if not hold_curvature:
        jac[:, 0, 5] = e_k
    r = np.empty((len(p), 2))
    r[:, 0], r[:, 1] = e, h
    return r, jac


def _circle_retract(state, step):
    """Apply a local step: shift m along b, n; rotate the frame by the rotation vector (w_n, w_t, w_b); add dk."""
    m, t, b, k = state
    n = _cross(t, b)
    omega = step[2] * n + step[3] * t + step[4] * b
    angle = np.linalg.norm(omega)
    rotation = axis_angle_matrix(omega / angle, angle) if angle > 0 else np.eye(3)
    return m + step[0] * b + step[1] * n, rotation @ t, rotation @ b, k + step[5]


# ---- maximum likelihood --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Optimum:
    state: tuple
    sigma: float
    outlier_fraction: float
    residuals: np.ndarray
    log_likelihood: float
    inlier_probability: np.ndarray
    covariance: np.ndarray  # of the path parameters, in the local chart at `state`


def _maximise(residuals, retract, state, log_u: float, config: FitConfig) -> _Optimum:
    """Damped Newton (Levenberg-Marquardt) ascent of the mixture log-likelihood, jointly in the path (a local chart
    at `state`, re-centred every step by `retract`), tau (s^2 = sigma_floor^2 + exp(2 tau)) and eta = logit(eps).

    The gradient is analytic; the Hessian is its forward difference, because a Gauss-Newton approximation is far
    off where a parameter mostly rotates the residual vectors (the plane's tilt about a short arc's tangent)."""
    floor2 = config.sigma_floor**2
    tau_range = (np.log(config.sigma_floor) - 5.0, np.log(config.sigma_floor) + 35.0)  # below: exp(2 tau) << floor

    def gradient(step, r, jac):
        """Gradient at the current state and nuisance moved by `step` (residuals recomputed only if the path moves)."""
        if step[:-2].any():
            r, jac = residuals(retract(state, step[:-2]))
        return _scores(r, jac, nuisance + step[-2:], log_u, floor2).sum(axis=0)

    r, jac = residuals(state)
    tau0 = 0.5 * np.log(max(np.median((r**2).sum(axis=1)) / (2 * np.log(2)), floor2))  # 2-D Gaussian: 2 ln2 s^2
    nuisance = np.array([np.clip(tau0, *tau_range), np.log(0.05 / 0.95)])
    log_l = _log_likelihood(r, nuisance, log_u, floor2).sum()
    damping = 1e-3
    for _ in range(config.max_iterations):
        grad = _scores(r, jac, nuisance, log_u, floor2).sum(axis=0)
        hess = _hessian(gradient, grad, r, jac, nuisance[0], floor2)
        for _ in range(30):
            step = -np.linalg.solve(hess + damping * np.diag(np.abs(np.diag(hess)) + 1e-12), grad)
            cand = retract(state, step[:-2])
            cand_nuisance = np.array([np.clip(nuisance[0] + step[-2], *tau_range), np.clip(nuisance[1] + step[-1], *ETA_RANGE)])
            cand_r, cand_jac = residuals(cand)
            cand_log_l = _log_likelihood(cand_r, cand_nuisance, log_u, floor2).sum()
            if cand_log_l >= log_l:
                break
            damping *= 10.0
        else:
            break  # no step gains: converged to the precision of the arithmetic
        gain = cand_log_l - log_l
        state, nuisance, r, jac, log_l = cand, cand_nuisance, cand_r, cand_jac, cand_log_l
        damping = max(damping / 10.0, 1e-12)
        if gain <= 1e-10 * (1.0 + abs(log_l)):
            break
    # sandwich covariance with eps held (it may sit on its bound): path and tau
    scores = _scores(r, jac, nuisance, log_u, floor2)
    hess = _hessian(gradient, scores.sum(axis=0), r, jac, nuisance[0], floor2, hold_eps=True)
    h_inv = np.linalg.pinv(hess[:-1, :-1])
    cov = h_inv @ (scores[:, :-1].T @ scores[:, :-1]) @ h_inv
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
    """Per-point gradients (T, k + 2) of -ln L in (path parameters, tau, eta), with gamma the inlier probability:
    path gamma J^T r / v, tau gamma (1/v - |r|^2 / 2v^2) dv/dtau, eta gamma + eps - 1."""
    tau, eta = nuisance
    a = 2.0 * np.exp(2 * tau)  # dv / dtau
    v = floor2 + a / 2
    log_in, log_p = _log_terms(r, nuisance, log_u, floor2)
    gamma = np.exp(log_in - log_p)
    out = np.empty((len(r), jac.shape[2] + 2))
    out[:, :-2] = (gamma / v)[:, None] * np.einsum("tik,ti->tk", jac, r)
    out[:, -2] = gamma * (1.0 / v - (r**2).sum(axis=1) / (2 * v * v)) * a
    out[:, -1] = gamma + 1.0 / (1.0 + np.exp(-eta)) - 1.0
    return out


def _hessian(gradient, grad, r, jac, tau, floor2, hold_eps=False):
    """Forward-difference Hessian (symmetrised) of -ln L in (path, tau, eta) from its analytic gradient, each step
    1e-4 of the parameter's Gauss-Newton standard deviation; parameters with an all-zero Jacobian column (held), and
    eta with `hold_eps`, are skipped (zero rows)."""
    v = floor2 + np.exp(2 * tau)
    curvature = np.r_[(jac**2).sum(axis=(0, 1)) / v, 4.0 * len(jac), 0.0 if hold_eps else 0.25 * len(jac)]
    hess = np.zeros((len(grad), len(grad)))
    for i in np.flatnonzero(curvature > 0):
        step = np.zeros(len(grad))
        step[i] = 1e-4 / np.sqrt(curvature[i])
        hess[:, i] = (gradient(step, r, jac) - grad) / step[i]
    return 0.5 * (hess + hess.T)


# ---- shared pieces -------------------------------------------------------------------------------------------
def _outlier_log_density(p: np.ndarray) -> float:
    """ln u of the uniform outlier density over a disc of radius D = twice the largest distance from the median."""
    reach = 2.0 * np.linalg.norm(p - np.median(p, axis=0), axis=1).max()
    return float(-np.log(np.pi * reach**2))


def _trim_weights(p: np.ndarray) -> np.ndarray:
    """Initial weights: 0 for gross outliers (farther than 3x the median distance from the median point), else 1."""
    d = np.linalg.norm(p - np.median(p, axis=0), axis=1)
    return (d <= 3.0 * np.median(d) + 1e-12).astype(np.float64)


def _centred(p: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Points about their weighted centroid, scaled by sqrt(w): their SVD is the weighted PCA."""
    return np.sqrt(w)[:, None] * (p - (w @ p) / w.sum())


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of two 3-vectors (np.cross costs ~30 us of axis handling per call in these inner loops)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _perpendicular_basis(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors completing u to a right-handed orthonormal basis (e1, e2, u)."""
    helper = np.eye(3)[np.argmin(np.abs(u))]
    e1 = _cross(helper, u)
    e1 /= np.linalg.norm(e1)
    return e1, _cross(u, e1)


def _angles(p: np.ndarray, centre: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Unwrapped angle (rad) of each point about the axis (centre, normal), right-hand rule."""
    e1, e2 = _perpendicular_basis(normal)
    v = p - centre
    return np.unwrap(np.arctan2(v @ e2, v @ e1))


def _first_motion_sign(coordinate: np.ndarray, inlier: np.ndarray) -> float:
    """+1 if the trajectory's first clear motion increases `coordinate`, else -1. Over the inliers: the sign of the
    median of the first 5 that lie farther from the start (median of the first 5) than half the extent (95th
    percentile)."""
    d = coordinate[inlier] - np.median(coordinate[inlier][:5])
    far = d[np.abs(d) > 0.5 * np.percentile(np.abs(d), 95)]
    return 1.0 if np.median(far[:5]) >= 0 else -1.0
