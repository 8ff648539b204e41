"""`ev.fit_cylinder`: robust cylinder fit to 3-D points (native core), with the input checked
here so that a wrong shape or dtype is an `InvalidInputError` that says what was wrong."""
from __future__ import annotations

import numpy as np

from . import _core
from .errors import InvalidInputError

Cylinder = _core.Cylinder

__all__ = ["Cylinder", "fit_cylinder"]


def fit_cylinder(points_xyz, radius: float | None = None, inlier_mm: float | None = None, seed: int = 1) -> Cylinder:
    """Robust cylinder fit to (N, 3) points in mm (tolerates >= 50 % outliers): `.point`, `.axis`,
    `.radius`, `.inliers`, `.rms`. `radius` given = known-radius fit; `inlier_mm` the inlier band
    (default from the data); `seed` makes the random starts reproducible."""
    return _core.fit_cylinder(points_xyz_array(points_xyz), radius, inlier_mm, int(seed))


def points_xyz_array(points_xyz, what: str = "points_xyz") -> np.ndarray:
    """(N, 3) C-contiguous float64 points, or InvalidInputError saying what is wrong."""
    p = np.asarray(points_xyz)
    if p.ndim != 2 or p.shape[1] != 3:
        raise InvalidInputError(f"{what} must be an (N, 3) array of (x, y, z), got shape {p.shape}")
    if p.dtype.kind not in "biuf":
        raise InvalidInputError(f"{what} must be real numbers, got dtype {p.dtype}")
    return np.ascontiguousarray(p, dtype=np.float64)
