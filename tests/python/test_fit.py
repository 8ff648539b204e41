"""ev.fit_cylinder: known and free radius, outliers, bad input; an independent scipy oracle."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import least_squares

import excavision as ev


def half_cylinder(rng, point, axis, r, length, n, noise, outlier_fraction=0.0):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    up = np.array([0, 0, 1.0]) - a[2] * a
    up /= np.linalg.norm(up)
    side = np.cross(a, up)
    t = rng.uniform(-length / 2, length / 2, n)
    phi = rng.uniform(-np.pi / 2, np.pi / 2, n)
    rr = r + rng.normal(0, noise, n)
    pts = point + t[:, None] * a + rr[:, None] * (np.cos(phi)[:, None] * up + np.sin(phi)[:, None] * side)
    n_out = int(round(n * outlier_fraction / (1 - outlier_fraction)))
    lo, hi = pts.min(0) - r, pts.max(0) + r
    return np.vstack([pts, rng.uniform(lo, hi, (n_out, 3))])


def angle_deg(a, b):
    return np.degrees(np.arccos(min(1.0, abs(np.dot(a, b) / np.linalg.norm(a) / np.linalg.norm(b)))))


def test_exact_recovery_and_scipy_oracle():
    rng = np.random.default_rng(0)
    axis = np.array([1.0, 0.4, -0.2])
    pts = half_cylinder(rng, np.array([20.0, -10, 640]), axis, 45.0, 300, 900, 0.4)
    cyl = ev.fit_cylinder(pts)
    assert angle_deg(cyl.axis, axis) < 0.5 and cyl.radius == pytest.approx(45.0, abs=0.3)

    # Oracle: scipy's least squares on the same points from the truth, free radius.
    def res(x):
        a = np.array([1.0, x[0], x[1]])
        a /= np.linalg.norm(a)
        p = np.array([20.0, x[2], x[3]])
        return np.linalg.norm(np.cross(pts - p, a), axis=1) - x[4]

    ref = least_squares(res, [0.4, -0.2, -10, 640, 45.0]).x
    a_ref = np.array([1.0, ref[0], ref[1]])
    assert angle_deg(cyl.axis, a_ref) < 0.02
    assert cyl.radius == pytest.approx(ref[4], abs=0.02)


def test_known_radius_with_half_outliers():
    rng = np.random.default_rng(1)
    axis = np.array([0.3, 1.0, 0.1])
    pts = half_cylinder(rng, np.zeros(3), axis, 37.5, 250, 800, 0.5, outlier_fraction=0.5)
    cyl = ev.fit_cylinder(pts, radius=37.5)
    assert cyl.radius == 37.5
    assert angle_deg(cyl.axis, axis) < 1.0
    assert np.linalg.norm(np.cross(-cyl.point, cyl.axis)) < 1.5  # true axis passes the origin
    assert 700 < len(cyl.inliers) < 950
    assert cyl.extent_max_mm - cyl.extent_min_mm == pytest.approx(250, abs=15)


def test_bad_input():
    with pytest.raises(ev.InvalidInputError, match="at least 6"):
        ev.fit_cylinder(np.zeros((3, 3)))
    pts = np.random.default_rng(2).normal(size=(50, 3))
    pts[4, 0] = np.nan
    with pytest.raises(ev.InvalidInputError, match="NaN"):
        ev.fit_cylinder(pts)
    with pytest.raises(ev.InvalidInputError, match="collinear"):
        ev.fit_cylinder(np.outer(np.arange(20.0), [1, 2, 3]))
    with pytest.raises(ev.InvalidInputError, match="radius"):
        ev.fit_cylinder(np.random.default_rng(3).normal(size=(50, 3)), radius=-2.0)
    with pytest.raises(ev.InvalidInputError, match=r"\(N, 3\).*\(10, 2\)"):
        ev.fit_cylinder(np.zeros((10, 2)))
    with pytest.raises(ev.InvalidInputError, match="real numbers"):
        ev.fit_cylinder(np.array([["a", "b", "c"]] * 10))
    assert ev.fit_cylinder(np.random.default_rng(4).normal(size=(60, 3)).astype(np.float32)) is not None
