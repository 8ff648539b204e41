"""Conic fitting (paper Section 4.4): Kanatani's optimal fit and its family, in the native core.

`fit_conic` returns a read-only `Conic` (`_core.Conic`): coefficients (A..F of
A x² + B xy + C y² + D x + E y + F = 0, unit norm, A + C > 0), type, centre, semi-axes, angle,
estimated noise level, 6 x 6 covariance (Kanatani's reliability evaluation), iterations and a
convergence flag. `kcr_bound` is the KCR lower bound on that covariance, in the same
parametrisation. See cpp/include/excavision/conic_fit.hpp for the methods and references.
"""
from __future__ import annotations

from typing import Union

import numpy as np

from . import _core
from .errors import InvalidInputError

Conic = _core.Conic

METHODS = ("ls", "taubin", "renormalization", "hyper", "fns", "geometric", "circle")

__all__ = ["Conic", "METHODS", "describe_conic", "fit_conic", "kcr_bound"]


def _points(points_xy, what: str) -> np.ndarray:
    # Cheap checks only (dtype.kind, flags): this wrapper sits on the per-slice hot path.
    p = np.asarray(points_xy)
    if p.ndim != 2 or p.shape[1] != 2:
        raise InvalidInputError(f"{what} must be an (N, 2) array of (x, y), got shape {p.shape}")
    if p.dtype.kind not in "biuf":
        raise InvalidInputError(f"{what} must be real numbers, got dtype {p.dtype}")
    if p.dtype != np.float64 or not p.flags.c_contiguous:
        p = np.ascontiguousarray(p, dtype=np.float64)
    return p


def fit_conic(
    points_xy,
    method: str = "hyper",
    weights=None,
    sigma: float | None = None,
    *,
    radius: float | None = None,
    max_iterations: int = 100,
    tolerance: float = 1e-6,
) -> Conic:
    """Fit a conic to (N, 2) points.

    method: one of METHODS; "hyper" (hyper-renormalization) is the default and the one that
    reaches the KCR bound without bias. "circle" fits a circle; pass `radius` when it is known
    (the catalog calibre): then only the centre is fitted.
    weights: optional (N,) non-negative per-point information weights.
    sigma: known noise level (input units); otherwise it is estimated from the residuals.
    """
    if method not in METHODS:
        raise InvalidInputError(f"unknown conic method {method!r}; expected one of {', '.join(METHODS)}")
    p = _points(points_xy, "points_xy")
    w = None
    if weights is not None:
        w = np.ascontiguousarray(weights, dtype=np.float64)
        if w.shape != (p.shape[0],):
            raise InvalidInputError(f"weights must have shape ({p.shape[0]},), got {w.shape}")
    return _core.fit_conic(p, method, w, sigma, radius, max_iterations, tolerance)


def kcr_bound(true_conic: Union[Conic, np.ndarray], points, sigma: float) -> np.ndarray:
    """KCR lower bound (6 x 6, rank 5) on the covariance of Conic.coeffs for the noise-free
    points `points` of the conic `true_conic` (a Conic or its 6 coefficients) under isotropic
    Gaussian noise of standard deviation `sigma`."""
    coeffs = true_conic.coeffs if isinstance(true_conic, Conic) else np.asarray(true_conic, dtype=np.float64)
    if coeffs.shape != (6,):
        raise InvalidInputError(f"true_conic must hold 6 coefficients, got shape {coeffs.shape}")
    return _core.kcr_bound(coeffs, _points(points, "points"), float(sigma))


def describe_conic(coeffs) -> Conic:
    """Type, centre, semi-axes and angle of the conic with coefficients A..F."""
    c = np.asarray(coeffs, dtype=np.float64)
    if c.shape != (6,):
        raise InvalidInputError(f"coeffs must hold 6 coefficients, got shape {c.shape}")
    return _core.describe_conic(c)
