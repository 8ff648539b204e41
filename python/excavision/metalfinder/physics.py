"""Induced-dipole forward model of a frequency-domain metal finder (issue 8).

A shell is a set of induced dipoles along its axis; each has the polarizability tensor
alpha = alpha_tr I + (alpha_ax - alpha_tr) u u^T (divided among the dipoles). The coil is a finite
circular loop (radius a, horizontal, centre at the reading position) used for transmit and receive:
the reading is V = g * sum_k h_rx(r_k)^T alpha_k h_tx(r_k) with the loop's field per unit current
h(r) from the Biot-Savart law (summed over straight segments), an unknown gain g, a soil offset
and drift. Reciprocity makes h_rx = h_tx for the same coil. Units: positions in mm at the API,
metres inside, alpha in m^3, h in 1/m per ampere.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import ellipe, ellipk

from ..errors import InvalidInputError

__all__ = ["Detector", "TargetModel", "loop_field", "dipole_count", "dipoles_for_shell", "polarizability",
           "volume_weights"]


def loop_field(coil_centres_m: np.ndarray, points_m: np.ndarray, radius_m: float, segments: int = 0) -> np.ndarray:
    """Magnetic field per unit current (1/m) of horizontal circular loops centred at
    `coil_centres_m` (M, 3) at `points_m` (P, 3): shape (M, P, 3).

    segments = 0: the exact field of a circular loop through complete elliptic integrals
    (Smythe; H = B / mu0):
        H_z   = 1 / (2 pi Q) [K(m) + (a^2 - rho^2 - z^2) / D E(m)]
        H_rho = z / (2 pi rho Q) [-K(m) + (a^2 + rho^2 + z^2) / D E(m)]
    with Q = sqrt((a + rho)^2 + z^2), D = (a - rho)^2 + z^2, m = 4 a rho / Q^2.
    segments > 0: Biot-Savart summed over that many straight segments (the independent oracle
    the tests compare with)."""
    c = np.asarray(coil_centres_m, float).reshape(-1, 3)
    p = np.asarray(points_m, float).reshape(-1, 3)
    rel = p[None, :, :] - c[:, None, :]  # M,P,3
    a = float(radius_m)
    if segments > 0:
        phi = np.linspace(0.0, 2 * np.pi, segments + 1)
        ring = np.stack([np.cos(phi), np.sin(phi), np.zeros_like(phi)], axis=-1) * a
        mid, dl = 0.5 * (ring[1:] + ring[:-1]), ring[1:] - ring[:-1]
        rvec = rel[:, :, None, :] - mid[None, None]
        h = np.cross(dl[None, None], rvec) / np.linalg.norm(rvec, axis=-1, keepdims=True) ** 3
        return h.sum(axis=2) / (4 * np.pi)
    x, y, z = rel[..., 0], rel[..., 1], rel[..., 2]
    rho = np.hypot(x, y)
    Q2 = (a + rho) ** 2 + z**2
    Q = np.sqrt(Q2)
    D = (a - rho) ** 2 + z**2
    m = np.clip(4 * a * rho / Q2, 0.0, 1.0 - 1e-15)
    K, E = ellipk(m), ellipe(m)
    hz = (K + (a * a - rho * rho - z * z) / D * E) / (2 * np.pi * Q)
    # H_rho / rho is finite on the axis; use the series limit there (H_rho ~ rho).
    safe = rho > 1e-9 * a
    rho_s = np.where(safe, rho, 1.0)
    hr_over_rho = np.where(safe, z / (2 * np.pi * rho_s * Q) * (-K + (a * a + rho * rho + z * z) / D * E) / rho_s,
                           3.0 * a * a * z / (4.0 * (a * a + z * z) ** 2.5))
    return np.stack([hr_over_rho * x, hr_over_rho * y, hz], axis=-1)


def polarizability(axis: np.ndarray, alpha_axial: float, alpha_transverse: float) -> np.ndarray:
    u = np.asarray(axis, float)
    u = u / np.linalg.norm(u)
    return alpha_transverse * np.eye(3) + (alpha_axial - alpha_transverse) * np.outer(u, u)


def dipoles_for_shell(centre_mm: np.ndarray, axis: np.ndarray, length_mm: float, n: int) -> np.ndarray:
    """n dipole positions (mm) evenly spread along the shell axis, centred on the model centre
    (the middle of each of n equal sections)."""
    u = np.asarray(axis, float)
    u = u / np.linalg.norm(u)
    s = (np.arange(n) + 0.5) / n - 0.5
    return np.asarray(centre_mm, float)[None, :] + (s * length_mm)[:, None] * u[None, :]


def dipole_count(length_mm: float) -> int:
    """Dipoles of a shell model: one per 40 mm of length, 5 to 9 (the simulator's rule)."""
    return int(np.clip(round(float(length_mm) / 40.0), 5, 9))


def volume_weights(profile: np.ndarray, n: int) -> np.ndarray:
    """Share of the steel volume (integral of r^2) in each of n equal axial slices of a body of
    revolution, base to nose; `profile` is the catalog's [[z, r], ...] (z from the base). The
    induced moment follows the metal, so a shell's cylinder carries more of it than its nose: the
    weight centre lies 10-20 mm base-wards of the length centre (the simulator's truth rule,
    sim.geometry.dipoles)."""
    prof = np.asarray(profile, float)
    if prof.ndim != 2 or prof.shape[1] != 2 or len(prof) < 2 or not np.all(np.isfinite(prof)):
        raise InvalidInputError("profile must be a finite [[z, r], ...] list of at least two points")
    z0, z1 = prof[0, 0], prof[-1, 0]
    if not z1 > z0:
        raise InvalidInputError("profile must have a positive length")
    edges = np.linspace(z0, z1, n + 1)
    w = np.empty(n)
    for i in range(n):
        zz = np.linspace(edges[i], edges[i + 1], 41)
        f = np.interp(zz, prof[:, 0], prof[:, 1]) ** 2
        w[i] = float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(zz)))
    if not w.sum() > 0:
        raise InvalidInputError("profile has no volume")
    return w / w.sum()


@dataclass
class TargetModel:
    """One metal object as the finder sees it: dipoles (mm, world) each with a 3x3 polarizability (m^3)."""

    positions_mm: np.ndarray  # (K, 3)
    alphas: np.ndarray  # (K, 3, 3)

    @classmethod
    def shell(cls, centre_mm, axis, length_mm: float, alpha_axial_m3: float, alpha_transverse_m3: float,
              n_dipoles: int = 7, weights: np.ndarray | None = None) -> "TargetModel":
        """A shell of the catalog: the tensor of the whole body split over n dipoles (5-9 for a
        0.3 m shell at near range) at the centres of n equal axial slices, base to nose along
        `axis`; evenly, or by `weights` (n, e.g. volume_weights of the catalog profile)."""
        if not 1 <= n_dipoles <= 50:
            raise InvalidInputError("n_dipoles must be in 1..50")
        if not (np.all(np.isfinite(centre_mm)) and np.all(np.isfinite(axis)) and np.linalg.norm(axis) > 0):
            raise InvalidInputError("shell centre and axis must be finite, axis non-zero")
        if not (alpha_axial_m3 >= 0 and alpha_transverse_m3 >= 0 and length_mm > 0):
            raise InvalidInputError("polarizabilities must be >= 0 and length > 0")
        pos = dipoles_for_shell(centre_mm, axis, length_mm, n_dipoles)
        a = polarizability(axis, alpha_axial_m3, alpha_transverse_m3)
        if weights is None:
            return cls(pos, np.repeat((a / n_dipoles)[None], n_dipoles, axis=0))
        w = np.asarray(weights, float).reshape(-1)
        if len(w) != n_dipoles or not np.all(np.isfinite(w)) or np.any(w < 0) or not w.sum() > 0:
            raise InvalidInputError(f"weights must be {n_dipoles} finite values >= 0, not all 0")
        return cls(pos, (w / w.sum())[:, None, None] * a[None])

    @classmethod
    def sphere(cls, centre_mm, alpha_m3: float) -> "TargetModel":
        return cls(np.asarray(centre_mm, float).reshape(1, 3), (alpha_m3 * np.eye(3))[None])

    def __add__(self, other: "TargetModel") -> "TargetModel":
        return TargetModel(np.vstack([self.positions_mm, other.positions_mm]),
                           np.concatenate([self.alphas, other.alphas]))


@dataclass
class Detector:
    """A monostatic loop metal finder carried at `height_mm` above the soil by the robot.

    `gain` is the nominal calibration (readings = gain * h^T alpha h, in the sensor's unit); the
    true gain of a day is uncertain by `gain_rel_sigma` (±50 % by default). Noise per reading is
    `noise_floor + noise_rel * |value|`.
    """

    coil_radius_mm: float = 100.0
    height_mm: float = 50.0
    gain: float = 4.0e3
    gain_rel_sigma: float = 0.5
    noise_floor: float = 0.05
    noise_rel: float = 0.02
    offset_sigma: float = 2.0          # prior std of the soil offset / per-line drift, sensor units
    position_sigma_mm: float = 5.0     # robot positioning error of the coil centre (per axis; spec bound)
    segments: int = 0                  # 0 = exact loop field; > 0 = Biot-Savart segments
    sample_spacing_mm: float = 10.0

    def __post_init__(self) -> None:
        from dataclasses import fields

        for f in fields(self):
            v = getattr(self, f.name)
            ok = isinstance(v, int) if f.name == "segments" else isinstance(v, (int, float))
            if isinstance(v, bool) or not ok:
                raise InvalidInputError(f"Detector.{f.name} must be a number, got {v!r}")
        for name in ("coil_radius_mm", "gain", "noise_floor", "sample_spacing_mm", "offset_sigma"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise InvalidInputError(f"Detector.{name} must be finite and > 0, got {v}")
        if not (0 <= self.noise_rel < 1 and 0 <= self.gain_rel_sigma < 5 and 0 <= self.position_sigma_mm < 100):
            raise InvalidInputError("Detector: noise_rel must be in [0, 1), gain_rel_sigma in [0, 5), "
                                    "position_sigma_mm in [0, 100)")
        if self.segments < 0:
            raise InvalidInputError("Detector.segments must be >= 0")
        if not (np.isfinite(self.height_mm) and self.height_mm >= 0):
            raise InvalidInputError("Detector.height_mm must be finite and >= 0")

    def unit_response(self, coil_mm: np.ndarray, target: TargetModel) -> np.ndarray:
        """h^T alpha h summed over the target's dipoles at each coil centre (gain 1): shape (M,)."""
        coil = np.asarray(coil_mm, float).reshape(-1, 3) * 1e-3
        h = loop_field(coil, target.positions_mm * 1e-3, self.coil_radius_mm * 1e-3, self.segments)  # M,K,3
        return np.einsum("mki,kij,mkj->m", h, target.alphas, h)

    def bistatic_unit_response(self, tx_mm: np.ndarray, rx_mm: np.ndarray, target: TargetModel) -> np.ndarray:
        """h_rx^T alpha h_tx for separate transmit and receive loops (gain 1): shape (M,)."""
        r = self.coil_radius_mm * 1e-3
        pts = target.positions_mm * 1e-3
        ht = loop_field(np.asarray(tx_mm, float).reshape(-1, 3) * 1e-3, pts, r, self.segments)
        hr = loop_field(np.asarray(rx_mm, float).reshape(-1, 3) * 1e-3, pts, r, self.segments)
        return np.einsum("mki,kij,mkj->m", hr, target.alphas, ht)

    def response(self, coil_mm: np.ndarray, target: TargetModel, gain: float | None = None) -> np.ndarray:
        return (self.gain if gain is None else gain) * self.unit_response(coil_mm, target)

    def sigma(self, values: np.ndarray, slope_per_mm: np.ndarray | float = 0.0) -> np.ndarray:
        """Per-reading standard deviation: floor + percentage, plus the effect of the robot's
        position error through the local slope of the signal (in all three axes: sqrt(3))."""
        base = self.noise_floor + self.noise_rel * np.abs(values)
        return np.sqrt(base**2 + 3.0 * (np.asarray(slope_per_mm) * self.position_sigma_mm) ** 2)

    def footprint_mm(self, depth_mm: float) -> float:
        """Half-width at half maximum of the response to a compact target at depth_mm below the
        coil: about 0.45 * depth for depth >> coil radius, widened by the coil itself."""
        return float(np.hypot(0.45 * depth_mm, 0.5 * self.coil_radius_mm))
