"""Fit every hypothesis to the readings separately, score by a Laplace-approximation evidence,
check fit quality, and decide: accept | scan_again | escalate (issue 8).

Each shell hypothesis has 5 pose parameters (position 3, axis 2 in its tangent plane) with the
vision prior N(0, covariance), plus parameters that enter linearly and are solved in closed form
for every pose (variable projection): the gain g ~ N(g0, (rel g0)^2) and one offset per scan line
b_l ~ N(0, offset_sigma^2) (soil response + drift). The other/clutter hypothesis is one induced
dipole anywhere near the detection with a free symmetric polarizability (6 linear terms).
Evidence: log Z = -S/2 - log det(J^T J)/2 + log det(L), with S the whitened residual sum of
squares at the optimum, J its Jacobian over all parameters and L the prior's whitening matrix;
the data normalisation is the same for all hypotheses (sigma from the observed values).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from ..errors import InvalidInputError
from .hypotheses import Hypothesis, tangent_basis
from .physics import Detector, TargetModel, loop_field
from .readings import Readings

__all__ = ["Fit", "FusionResult", "fit_hypothesis", "fit_other", "fuse"]

R2_MIN = 0.8          # fit-quality test of UXO practice
ACCEPT = 0.95
FAR_MM = 1000.0
MIN_NOISE_SCALE = 0.3       # readings farther than this from every candidate are not about them
OTHER_POS_SIGMA_MM = np.array([300.0, 300.0, 200.0])


@dataclass
class Evidence:
    """Laplace approximation kept in parts so that the noise scale can be revised:
    log Z(s) = -(S_d / s^2 + S_p) / 2 - log det(J_d^T J_d / s^2 + J_p^T J_p) / 2
               + log det(L_prior) - sum log(s sigma)."""

    S_data: float
    S_prior: float
    JtJ_data: np.ndarray
    JtJ_prior: np.ndarray
    logdet_prior_half: float
    sum_log_sigma: float
    n: int

    def log_z(self, s: float = 1.0) -> float:
        s2 = s * s
        logdet = np.linalg.slogdet(self.JtJ_data / s2 + self.JtJ_prior)[1]
        return float(-0.5 * (self.S_data / s2 + self.S_prior) - 0.5 * logdet + self.logdet_prior_half
                     - self.sum_log_sigma - self.n * np.log(s))


def _evidence(J: np.ndarray, n_data: int, r_data: np.ndarray, r_prior: np.ndarray, sigma: np.ndarray) -> Evidence:
    Jd, Jp = J[:n_data], J[n_data:]
    # The prior rows are the whitening of every parameter's prior (upper triangular per block).
    JtJ_p = Jp.T @ Jp
    return Evidence(float(r_data @ r_data), float(r_prior @ r_prior), Jd.T @ Jd, JtJ_p,
                    0.5 * np.linalg.slogdet(JtJ_p)[1], float(np.sum(np.log(sigma))), n_data)


@dataclass
class Fit:
    label: str
    log_evidence: float
    chi2: float
    dof: int
    r2: float
    centre_mm: np.ndarray
    axis: np.ndarray
    gain: float
    predicted: np.ndarray
    misfit: bool
    n_eval: int = 0
    evidence: Evidence | None = None

    def summary(self) -> dict:
        return {"label": self.label, "log_evidence": float(self.log_evidence), "chi2": float(self.chi2),
                "dof": int(self.dof), "r2": float(self.r2), "misfit": bool(self.misfit),
                "position_mm": [float(x) for x in self.centre_mm], "axis": [float(x) for x in self.axis],
                "gain": float(self.gain) if np.isfinite(self.gain) else None}


@dataclass
class FusionResult:
    posterior: dict[str, float]
    best: str
    decision: str
    flags: list[str]
    reasons: list[str]
    pose: dict
    fits: list[Fit]
    audit: list[dict] = field(default_factory=list)

    def to_json(self) -> dict:
        return {"posterior": self.posterior, "best": self.best, "decision": self.decision, "flags": self.flags,
                "reasons": self.reasons, "pose": self.pose, "fits": [f.summary() for f in self.fits],
                "audit": self.audit}


def _sigma_for(target: TargetModel, readings: Readings, detector: Detector) -> np.ndarray:
    """Noise of each reading under a hypothesis: floor + percentage of the observed value, plus
    the robot's position error through the gradient of the hypothesis' own predicted response
    (all three axes), scaled to the observed amplitude. Hypothesis-dependent, so the evidence
    carries its normalisation (-sum log sigma)."""
    V, coil = readings.value, readings.coil_mm
    u0 = detector.unit_response(coil, target)
    # The spread of the response under the position error: sigma points at +-sqrt(3) sigma_pos
    # on each axis (exact for a quadratic response, so the curvature counts as well as the
    # gradient: 18 % change per 5 mm at 170 mm from a dipole is not linear). As a squared
    # gradient per mm^2, so that the scale below applies unchanged.
    sp = np.sqrt(3.0) * max(detector.position_sigma_mm, 1e-3)
    pts = []
    for k in range(3):
        d = np.zeros(3)
        d[k] = sp
        pts += [detector.unit_response(coil + d, target), detector.unit_response(coil - d, target)]
    pts = np.array(pts)
    grad2 = np.mean((pts - pts.mean(axis=0)) ** 2, axis=0) / max(detector.position_sigma_mm, 1e-3) ** 2
    # Gain and offset of this hypothesis by plain least squares, to scale the gradient term.
    A = np.column_stack([u0, np.ones_like(u0)])
    scale = np.linalg.lstsq(A, V, rcond=None)[0][0] if np.ptp(u0) > 0 else detector.gain
    scale = abs(scale) if np.isfinite(scale) and scale != 0 else detector.gain
    base = detector.noise_floor + detector.noise_rel * np.abs(V)
    return np.sqrt(base**2 + grad2 * (scale * detector.position_sigma_mm) ** 2)


def _sigma_observed(readings: Readings, detector: Detector) -> np.ndarray:
    return detector.sigma(readings.value, readings.slope_per_mm())


def _linear_solve(F: np.ndarray, V: np.ndarray, sigma: np.ndarray, lines: np.ndarray, n_lines: int,
                  prior_mean: np.ndarray, prior_sigma: np.ndarray, offset_sigma: float):
    """Weighted least squares for V ~ F @ beta + b[line] with Gaussian priors on beta and b.
    Returns (x = [beta, b], whitened residual vector, design matrix A of the whole system)."""
    nb = F.shape[1]
    onehot = np.zeros((len(V), n_lines))
    onehot[np.arange(len(V)), lines] = 1.0
    A_data = np.hstack([F, onehot]) / sigma[:, None]
    A_prior = np.diag(np.concatenate([1.0 / prior_sigma, np.full(n_lines, 1.0 / offset_sigma)]))
    A = np.vstack([A_data, A_prior])
    y = np.concatenate([V / sigma, prior_mean / prior_sigma, np.zeros(n_lines)])
    x, *_ = np.linalg.lstsq(A, y, rcond=None)
    return x, A @ x - y, A, nb


def _quality(label, V, pred, sigma, n_par, ev: Evidence, centre, axis, gain, n_eval) -> Fit:
    chi2 = float(np.sum(((V - pred) / sigma) ** 2))
    dof = max(1, len(V) - n_par)
    ss_tot = float(np.sum((V - V.mean()) ** 2)) or 1e-300
    r2 = 1.0 - float(np.sum((V - pred) ** 2)) / ss_tot
    chi2_crit = dof + 4.0 * np.sqrt(2.0 * dof)
    return Fit(label, ev.log_z(1.0), chi2, dof, r2, centre, axis, gain, pred, bool(r2 < R2_MIN or chi2 > chi2_crit),
               n_eval, ev)


def fit_hypothesis(h: Hypothesis, readings: Readings, detector: Detector, n_dipoles: int | None = None,
                   known: TargetModel | None = None) -> Fit:
    """Fit one shell hypothesis (pose within its vision prior, gain, offsets) and its evidence.
    `known`: metal already identified elsewhere in the scan (other detections), added to the
    hypothesis with the same gain."""
    V, coil, lines, L = readings.value, readings.coil_mm, readings.line, readings.n_lines
    u_known = detector.unit_response(coil, known) if known is not None else 0.0
    sigma = _sigma_for(h.target(n_dipoles=n_dipoles) if known is None else h.target(n_dipoles=n_dipoles) + known,
                       readings, detector)
    E = tangent_basis(h.axis)
    Lp = np.linalg.cholesky(np.linalg.inv(h.covariance)).T  # prior whitening: |Lp theta|^2
    g0, sg = detector.gain, detector.gain * max(detector.gain_rel_sigma, 1e-6)

    def pose(theta):
        axis = h.axis + theta[3] * E[0] + theta[4] * E[1]
        return h.centre_mm + theta[:3], axis / np.linalg.norm(axis)

    def unit(theta):
        c, a = pose(theta)
        return detector.unit_response(coil, h.target(c, a, n_dipoles)) + u_known

    def residual(theta):
        U = unit(theta)
        _, r, _, _ = _linear_solve(U[:, None], V, sigma, lines, L, np.array([g0]), np.array([sg]),
                                   detector.offset_sigma)
        return np.concatenate([r, Lp @ theta])

    sol = least_squares(residual, np.zeros(5), method="lm", x_scale=np.array([5, 5, 5, 0.02, 0.02]),
                        diff_step=1e-4)
    theta = sol.x
    U = unit(theta)
    x, r, A, _ = _linear_solve(U[:, None], V, sigma, lines, L, np.array([g0]), np.array([sg]), detector.offset_sigma)
    gain = float(x[0])
    # Jacobian over all parameters at the optimum: pose columns by central differences.
    steps = np.array([0.5, 0.5, 0.5, 1e-3, 1e-3])
    J_pose = np.zeros((len(V), 5))
    for k in range(5):
        d = np.zeros(5)
        d[k] = steps[k]
        J_pose[:, k] = gain * (unit(theta + d) - unit(theta - d)) / (2 * steps[k]) / sigma
    n_lin = A.shape[1]
    J = np.zeros((A.shape[0] + 5, 5 + n_lin))
    J[: len(V), :5] = J_pose
    J[:, 5:] = np.vstack([A, np.zeros((5, n_lin))])
    J[A.shape[0]:, :5] = Lp
    ev = _evidence(J, len(V), r[: len(V)], np.concatenate([r[len(V):], Lp @ theta]), sigma)
    pred = A[: len(V)] @ x * sigma
    c, a = pose(theta)
    return _quality(h.label, V, pred, sigma, 5 + 1 + L, ev, c, a, gain, sol.nfev)


def _dipole_features(coil: np.ndarray, p_mm: np.ndarray, detector: Detector) -> np.ndarray:
    h = loop_field(coil * 1e-3, p_mm.reshape(1, 3) * 1e-3, detector.coil_radius_mm * 1e-3, detector.segments)[:, 0]
    hx, hy, hz = h.T
    return np.stack([hx * hx, hy * hy, hz * hz, 2 * hx * hy, 2 * hx * hz, 2 * hy * hz], axis=1)


def fit_other(centre_mm: np.ndarray, alpha_scale_m3: float, readings: Readings, detector: Detector,
              known: TargetModel | None = None) -> Fit:
    """Other/clutter: one dipole of any symmetric polarizability anywhere near the detection
    (plus the known metal, with a gain of its own around the nominal one)."""
    V, coil, lines, L = readings.value, readings.coil_mm, readings.line, readings.n_lines
    sigma = _sigma_observed(readings, detector)
    extra = detector.unit_response(coil, known)[:, None] if known is not None else np.zeros((len(V), 0))
    c0 = np.asarray(centre_mm, float)
    Lp = np.diag(1.0 / OTHER_POS_SIGMA_MM)
    beta_sigma = np.full(6, detector.gain * alpha_scale_m3)
    n_extra = extra.shape[1]
    prior_mean = np.concatenate([np.zeros(6), np.full(n_extra, detector.gain)])
    prior_sigma = np.concatenate([beta_sigma, np.full(n_extra, detector.gain * max(detector.gain_rel_sigma, 1e-6))])

    def features(q):
        return np.hstack([_dipole_features(coil, c0 + q, detector), extra])

    def residual(q):
        _, r, _, _ = _linear_solve(features(q), V, sigma, lines, L, prior_mean, prior_sigma, detector.offset_sigma)
        return np.concatenate([r, Lp @ q])

    # Starts: the detection centre and below the strongest reading.
    peak = coil[np.argmax(np.abs(V - np.median(V)))]
    starts = [np.zeros(3), np.array([peak[0] - c0[0], peak[1] - c0[1], -detector.height_mm - 80.0 - c0[2]])]
    best = None
    for q0 in starts:
        sol = least_squares(residual, q0, method="lm", x_scale=np.full(3, 20.0), diff_step=1e-4)
        if best is None or sol.cost < best.cost:
            best = sol
    q = best.x
    x, r, A, _ = _linear_solve(features(q), V, sigma, lines, L, prior_mean, prior_sigma, detector.offset_sigma)
    steps = np.full(3, 0.5)
    J_pos = np.zeros((len(V), 3))
    for k in range(3):
        d = np.zeros(3)
        d[k] = steps[k]
        J_pos[:, k] = ((_dipole_features(coil, c0 + q + d, detector) - _dipole_features(coil, c0 + q - d, detector))
                       @ x[:6]) / (2 * steps[k]) / sigma
    n_lin = A.shape[1]
    J = np.zeros((A.shape[0] + 3, 3 + n_lin))
    J[: len(V), :3] = J_pos
    J[:, 3:] = np.vstack([A, np.zeros((3, n_lin))])
    J[A.shape[0]:, :3] = Lp
    ev = _evidence(J, len(V), r[: len(V)], np.concatenate([r[len(V):], Lp @ q]), sigma)
    pred = A[: len(V)] @ x * sigma
    return _quality("other", V, pred, sigma, 3 + 6 + L, ev, c0 + q, np.array([0.0, 0.0, 1.0]), float("nan"),
                    best.nfev)


def _indistinguishable(fits: list[Fit], sigma: np.ndarray) -> list[tuple[str, str]]:
    pairs = []
    shells = [f for f in fits if f.label != "other"]
    for i in range(len(shells)):
        for j in range(i + 1, len(shells)):
            if np.sum(((shells[i].predicted - shells[j].predicted) / sigma) ** 2) < 4.0:
                pairs.append((shells[i].label, shells[j].label))
    return pairs


def fuse(hypotheses: list[Hypothesis], readings: Readings, detector: Detector, p_other: float = 0.1,
         lines_left: int = 1, accept: float = ACCEPT, previous_audit: list[dict] | None = None,
         known: TargetModel | None = None) -> FusionResult:
    """Posterior over the candidates and `other`, refined pose, flags and a decision.

    `lines_left`: how many more scan lines the plan allows (0 = decide now: no scan_again).
    `known`: metal identified elsewhere (the other detections of the image), part of every
    hypothesis' prediction, so that a known neighbour in the scan is not a misfit.
    """
    if not hypotheses:
        raise InvalidInputError("fuse needs at least one hypothesis")
    if not 0 < p_other < 1:
        raise InvalidInputError("p_other must be in (0, 1)")
    readings.validate(detector.sample_spacing_mm)
    t0 = time.perf_counter()
    centres = np.array([h.centre_mm for h in hypotheses])
    d = np.linalg.norm(readings.coil_mm[:, None, :2] - centres[None, :, :2], axis=2).min(axis=1)
    flags: list[str] = []
    reasons: list[str] = []
    if np.all(d > FAR_MM):
        reasons.append(f"every reading is more than {FAR_MM:.0f} mm from every candidate")
        post = {h.label: 0.0 for h in hypotheses}
        post["other"] = 1.0
        return FusionResult(post, "other", "escalate", ["far"], reasons,
                            {"hypothesis": "other", "position_mm": None, "axis": None}, [],
                            (previous_audit or []) + [{"n_readings": len(readings.value), "decision": "escalate",
                                                       "reasons": reasons}])
    fits = [fit_hypothesis(h, readings, detector, known=known) for h in hypotheses]
    alpha_scale = max(h.alpha_axial_m3 for h in hypotheses)
    fits.append(fit_other(centres.mean(axis=0), alpha_scale, readings, detector, known=known))
    priors = np.array([h.prior for h in hypotheses] + [p_other])
    priors = priors / priors.sum()
    # The noise model holds the robot's position error at its specified bound; the readings
    # tell how large it was today. Estimate the common noise scale from the best fit (never
    # above 1: larger residuals are a misfit, not noise) and revise every evidence with it.
    first = fits[int(np.argmax(np.log(priors) + np.array([f.log_evidence for f in fits])))]
    noise_scale = float(np.sqrt(np.clip(first.chi2 / first.dof, MIN_NOISE_SCALE**2, 1.0)))
    for f in fits:
        f.log_evidence = f.evidence.log_z(noise_scale)
    logp = np.log(priors) + np.array([f.log_evidence for f in fits])
    p = np.exp(logp - logp.max())
    p /= p.sum()
    labels = [f.label for f in fits]
    post = {lab: float(v) for lab, v in zip(labels, p)}
    ib = int(np.argmax(p))
    best = fits[ib]
    sigma = _sigma_observed(readings, detector)
    pairs = _indistinguishable(fits, sigma)
    if pairs:
        flags.append("indistinguishable")
        reasons.append("candidates predict the same readings: " + ", ".join(f"{a}~{b}" for a, b in pairs))
    if best.misfit:
        flags.append("misfit")
        reasons.append(f"best hypothesis {best.label} fits poorly (R2 {best.r2:.2f}, chi2 {best.chi2:.0f} "
                       f"for {best.dof} dof)")
    if p[ib] < accept:
        flags.append("ambiguous")
    tied = {best.label} | {b for a, b in pairs if a == best.label} | {a for a, b in pairs if b == best.label}
    if "misfit" in flags:
        decision = "escalate"
    elif best.label == "other" and p[ib] >= accept:
        decision = "escalate"
        reasons.append("the readings are explained by another object, not by any candidate")
    elif p[ib] >= accept:
        decision = "accept"
    elif len(tied) > 1 and sum(post[t] for t in tied) >= accept:
        decision = "escalate"
        reasons.append("the remaining candidates cannot be told apart by the metal finder")
    elif lines_left > 0:
        decision = "scan_again"
    else:
        decision = "escalate"
        reasons.append("no scan line left and no hypothesis reached the acceptance level")
    # The pose of the best hypothesis; "other" is a compact clutter source: a position, no axis.
    pose = {"hypothesis": best.label, "position_mm": [float(x) for x in best.centre_mm],
            "axis": None if best.label == "other" else [float(x) for x in best.axis],
            "obj_id": None if best.label == "other" else int(hypotheses[ib].obj_id)}
    audit = list(previous_audit or [])
    audit.append({"n_readings": int(len(readings.value)), "n_lines": readings.n_lines, "noise_scale": noise_scale,
                  "posterior": post, "decision": decision, "flags": list(flags),
                  "fits": [f.summary() for f in fits], "ms": 1e3 * (time.perf_counter() - t0)})
    return FusionResult(post, best.label, decision, flags, reasons, pose, fits, audit)
