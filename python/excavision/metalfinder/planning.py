"""Plan scan lines that best separate the hypotheses, the scan band width, keep-out zones,
and simulated readings for rehearsal (issue 8)."""
from __future__ import annotations

import numpy as np

from ..errors import InvalidInputError
from .hypotheses import Hypothesis, tangent_basis
from .physics import Detector, TargetModel
from .readings import Readings

__all__ = ["band_width_mm", "candidate_lines", "keep_out", "line_score", "next_line", "plan", "simulate_readings",
           "shell_target"]


def shell_target(h: Hypothesis, centre=None, axis=None, n_dipoles: int | None = None) -> TargetModel:
    return h.target(centre, axis, n_dipoles)


def band_width_mm(hypotheses: list[Hypothesis], detector: Detector, confidence_k: float = 2.0) -> float:
    """Width of the search band around a candidate's hidden part: 2 (k sigma_perp + footprint),
    with sigma_perp the horizontal uncertainty perpendicular to the axis at the hidden end
    (position plus heading times half the length) and the footprint at the body's depth."""
    widths = []
    for h in hypotheses:
        e1 = tangent_basis(h.axis)[0]
        var_pos = float(e1 @ h.covariance[:3, :3] @ e1)
        var_perp = var_pos + (0.5 * h.length_mm) ** 2 * h.covariance[3, 3]
        depth = detector.height_mm + max(0.0, -h.centre_mm[2])
        widths.append(2.0 * (confidence_k * np.sqrt(var_perp) + detector.footprint_mm(depth)))
    return float(max(widths))


def keep_out(hypotheses: list[Hypothesis], detector: Detector, soil_z_mm: float = 0.0,
             margin_mm: float = 30.0) -> list[dict]:
    """Capsules (world xy) the coil must not enter: every part of a candidate body whose top is
    above the coil's lowest point, grown by the coil radius and a margin."""
    zones = []
    for h in hypotheses:
        s = np.linspace(-0.5, 0.5, 41) * h.length_mm
        pts = h.centre_mm[None] + s[:, None] * h.axis[None]
        high = pts[:, 2] + h.radius_mm > soil_z_mm + detector.height_mm - margin_mm
        if high.any():
            zones.append({"from_mm": [float(x) for x in pts[high][0, :2]], "to_mm": [float(x) for x in pts[high][-1, :2]],
                          "radius_mm": float(h.radius_mm + detector.coil_radius_mm + margin_mm)})
    return zones


def _outside(points_xy: np.ndarray, zones: list[dict]) -> np.ndarray:
    ok = np.ones(len(points_xy), bool)
    for z in zones:
        a, b = np.array(z["from_mm"]), np.array(z["to_mm"])
        ab = b - a
        t = np.clip(((points_xy - a) @ ab) / max(ab @ ab, 1e-9), 0, 1)
        d = np.linalg.norm(points_xy - (a + t[:, None] * ab), axis=1)
        ok &= d > z["radius_mm"]
    return ok


def candidate_lines(hypotheses: list[Hypothesis], detector: Detector, soil_z_mm: float = 0.0,
                    angles_deg=(0, 45, 90, 135), zones: list[dict] | None = None,
                    known: list[Hypothesis] = ()) -> list[np.ndarray]:
    """Straight lines at the coil height over the region the candidates span: four headings
    relative to the mean axis, offsets a footprint apart, samples inside keep-out zones dropped.
    When no line leaves the keep-out zones (a near-vertical shell: its hidden body lies under its
    own exposed part), the region grows until the lines reach past the zones."""
    zones = keep_out(list(hypotheses) + list(known), detector, soil_z_mm) if zones is None else zones
    ends = np.concatenate([[h.centre_mm - 0.5 * h.length_mm * h.axis, h.centre_mm + 0.5 * h.length_mm * h.axis]
                           for h in hypotheses])[:, :2]
    centre = ends.mean(axis=0)
    half = np.linalg.norm(ends - centre, axis=1).max() + 0.5 * band_width_mm(hypotheses, detector)
    mean_axis = np.mean([h.axis[:2] * np.sign(h.axis[:2] @ hypotheses[0].axis[:2] or 1) for h in hypotheses], axis=0)
    heading = np.arctan2(mean_axis[1], mean_axis[0]) if np.linalg.norm(mean_axis) > 1e-6 else 0.0
    step = max(detector.footprint_mm(detector.height_mm + 50.0), 2 * detector.sample_spacing_mm)

    def lines_over(half: float) -> list[np.ndarray]:
        n = max(2, int(np.ceil(2 * half / detector.sample_spacing_mm)))
        s = np.linspace(-half, half, n)
        out = []
        for ang in angles_deg:
            a = heading + np.radians(ang)
            d, nrm = np.array([np.cos(a), np.sin(a)]), np.array([-np.sin(a), np.cos(a)])
            for off in np.arange(-half, half + 1e-9, step):
                xy = centre[None] + off * nrm[None] + s[:, None] * d[None]
                xy = xy[_outside(xy, zones)]
                if len(xy) >= 8:
                    out.append(np.column_stack([xy, np.full(len(xy), soil_z_mm + detector.height_mm)]))
        return out

    out = lines_over(half)
    if not out and zones:
        reach = max(max(np.linalg.norm(np.array(z[k]) - centre) for k in ("from_mm", "to_mm")) + z["radius_mm"]
                    for z in zones)
        out = lines_over(max(half, reach + 2.0 * step))
    if not out:
        raise InvalidInputError("no scan line fits outside the keep-out zones")
    return out


def _bhattacharyya(mu1, mu2, U1, U2, sigma, detector: Detector) -> float:
    n = len(mu1)
    sg2 = (detector.gain * detector.gain_rel_sigma) ** 2
    base = np.diag(sigma**2) + detector.offset_sigma**2 * np.ones((n, n))
    S1 = base + sg2 * np.outer(U1, U1)
    S2 = base + sg2 * np.outer(U2, U2)
    S = 0.5 * (S1 + S2)
    dm = mu1 - mu2
    L = np.linalg.cholesky(S)
    z = np.linalg.solve(L, dm)
    ld = lambda M: 2 * np.sum(np.log(np.diag(np.linalg.cholesky(M))))  # noqa: E731
    return float(0.125 * z @ z + 0.5 * (ld(S) - 0.5 * (ld(S1) + ld(S2))))


def line_score(line_mm: np.ndarray, hypotheses: list[Hypothesis], weights: np.ndarray, detector: Detector,
               p_other: float = 0.1) -> float:
    """Bhattacharyya bound on the probability of confusing two hypotheses from this line,
    summed over pairs weighted by their probabilities (lower is better). A no-target alternative
    (weight p_other) is always included, so that a lone candidate is still scanned where its
    hidden body gives signal."""
    U = [detector.unit_response(line_mm, shell_target(h)) for h in hypotheses] + [np.zeros(len(line_mm))]
    weights = np.concatenate([np.asarray(weights, float) * (1 - p_other), [p_other]])
    mu = [detector.gain * u for u in U]
    sigma = detector.sigma(np.maximum.reduce([np.abs(m) for m in mu]))
    bound = 0.0
    for i in range(len(U)):
        for j in range(i + 1, len(U)):
            bound += np.sqrt(weights[i] * weights[j]) * np.exp(-_bhattacharyya(mu[i], mu[j], U[i], U[j], sigma, detector))
    return float(bound)


def next_line(hypotheses: list[Hypothesis], posterior: dict[str, float] | None, detector: Detector,
              used: list[np.ndarray] = (), soil_z_mm: float = 0.0, known: list[Hypothesis] = ()) -> np.ndarray:
    """The candidate line with the lowest confusion bound under the current posterior; lines
    stay out of the exposed parts of the candidates and of `known` bodies (other detections)."""
    w = np.array([(posterior or {}).get(h.label, h.prior) for h in hypotheses], float)
    w = np.maximum(w, 1e-6)
    lines = candidate_lines(hypotheses, detector, soil_z_mm, known=known)
    used_keys = {(round(float(l[0, 0]), 3), round(float(l[0, 1]), 3)) for l in used}
    scores = [line_score(l, hypotheses, w, detector) if (round(float(l[0, 0]), 3), round(float(l[0, 1]), 3))
              not in used_keys else np.inf for l in lines]
    return lines[int(np.argmin(scores))]


def plan(hypotheses: list[Hypothesis], detector: Detector, n_lines: int = 2, soil_z_mm: float = 0.0,
         confidence_k: float = 2.0, known: list[Hypothesis] = ()) -> dict:
    """Scan plan (CONTRACT §6): lines (world mm, coil centre), band width, keep-out zones."""
    if not hypotheses:
        raise InvalidInputError("plan needs at least one hypothesis")
    if n_lines < 1:
        raise InvalidInputError("n_lines must be >= 1")
    lines: list[np.ndarray] = []
    for _ in range(n_lines):
        lines.append(next_line(hypotheses, None, detector, lines, soil_z_mm, known))
    w = np.array([h.prior for h in hypotheses])
    return {
        "lines": [[[float(v) for v in p] for p in l] for l in lines],
        "band_width_mm": band_width_mm(hypotheses, detector, confidence_k),
        "keep_out": keep_out(list(hypotheses) + list(known), detector, soil_z_mm),
        "coil_height_mm": detector.height_mm,
        "confusion_bound": [line_score(l, hypotheses, w, detector) for l in lines],
        "hypotheses": [{"label": h.label, "position_mm": [float(x) for x in h.centre_mm],
                        "axis": [float(x) for x in h.axis], "prior": h.prior} for h in hypotheses],
    }


def simulate_readings(lines_mm: list[np.ndarray], target: TargetModel, detector: Detector,
                      rng: np.random.Generator, gain_error: float | None = None, offset: float | None = None,
                      drift_per_line: float | None = None, position_error_mm: float | None = None) -> Readings:
    """Readings a real sensor would log along `lines_mm` over `target` (truth + clutter + neighbours
    combined with `+`): unknown gain, soil offset, per-line drift, robot position error, noise.
    Unset nuisances are drawn from the detector's priors."""
    g = detector.gain * (1.0 + (rng.uniform(-1, 1) * detector.gain_rel_sigma if gain_error is None else gain_error))
    b0 = rng.normal(0, detector.offset_sigma) if offset is None else offset
    pos_err = detector.position_sigma_mm if position_error_mm is None else position_error_mm
    coil, value, line = [], [], []
    for k, l in enumerate(lines_mm):
        l = np.asarray(l, float)
        drift = rng.normal(0, 0.5 * detector.offset_sigma) if drift_per_line is None else drift_per_line * k
        true_pos = l + rng.normal(0, pos_err, size=l.shape)  # commanded l, actually at true_pos
        v = g * detector.unit_response(true_pos, target) + b0 + drift
        v = v + rng.normal(0, 1, len(v)) * (detector.noise_floor + detector.noise_rel * np.abs(v))
        coil.append(l)
        value.append(v)
        line.append(np.full(len(l), k))
    return Readings(np.vstack(coil), np.concatenate(value), np.concatenate(line))
