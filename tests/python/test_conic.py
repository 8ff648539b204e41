"""Conic fitting (issue 5): exact recovery, Monte-Carlo against the KCR bound, OpenCV as oracle,
degenerate input. Ground truth is closed-form ellipse geometry written here, independently of
the library; the KCR bound is checked against the Monte-Carlo scatter as well."""
from __future__ import annotations

import numpy as np
import pytest

import excavision as ev
from excavision import conic

cv2 = pytest.importorskip("cv2")  # opencv-python-headless is in the test extra

METHODS = ["ls", "taubin", "renormalization", "hyper", "fns", "geometric"]
CHI2_5_999 = 20.52  # 0.999 quantile of chi-square with 5 dof: Hotelling T² of a zero-bias estimator


def ellipse_points(cx, cy, a, b, phi, t):
    c, s = np.cos(phi), np.sin(phi)
    x, y = a * np.cos(t), b * np.sin(t)
    return np.c_[cx + c * x - s * y, cy + s * x + c * y]


def ellipse_coeffs(cx, cy, a, b, phi):
    """A..F of the ellipse, unit norm, A + C > 0 (the library's convention)."""
    c, s = np.cos(phi), np.sin(phi)
    A = c * c / a**2 + s * s / b**2
    B = 2 * c * s * (1 / a**2 - 1 / b**2)
    C = s * s / a**2 + c * c / b**2
    D, E = -2 * A * cx - B * cy, -B * cx - 2 * C * cy
    F = A * cx * cx + B * cx * cy + C * cy * cy - 1
    v = np.array([A, B, C, D, E, F])
    v /= np.linalg.norm(v)
    return v if v[0] + v[2] > 0 else -v


def to_frame(cx, cy, s):
    """Map from Kanatani coefficients of x' = (x - c)/s (a x'² + 2b x'y' + c y'² + 2d x' + 2e y' + f)
    to A..F of x: the fixed, well-scaled frame in which bias is measured."""
    T = np.zeros((6, 6))
    T[0, 0], T[1, 1], T[2, 2] = 1, 2, 1
    T[3, [0, 1, 3]] = -2 * cx, -2 * cy, 2 * s
    T[4, [1, 2, 4]] = -2 * cx, -2 * cy, 2 * s
    T[5] = [cx * cx, 2 * cx * cy, cy * cy, -2 * s * cx, -2 * s * cy, s * s]
    return T


# ------------------------------------------------------------------ exact recovery

def _random_cases(n_cases=120, seed=5):
    rng = np.random.default_rng(seed)
    for k in range(n_cases):
        scale = 10 ** rng.uniform(-3, 4)
        a = scale * rng.uniform(0.3, 1)
        b = a if k % 4 == 0 else a * rng.uniform(0.1, 1)  # every 4th a circle
        cx, cy = rng.uniform(-1, 1, 2) * scale * rng.choice([0.1, 1, 10])
        phi = rng.uniform(-np.pi, np.pi)
        span = [np.pi / 6, np.pi / 4, np.pi / 2, None][k % 4 if k % 4 else 3]
        n = int(rng.integers(5, 200))
        t0 = rng.uniform(0, 2 * np.pi)
        t = t0 + (np.linspace(0, 2 * np.pi, n, endpoint=False) if span is None else np.linspace(-span, span, n))
        yield (cx, cy, a, b, phi), ellipse_points(cx, cy, a, b, phi, t)
    # explicit: a circle on a ±30° arc, a 37.5 mm shell slice far from the origin
    t = np.linspace(-np.pi / 6, np.pi / 6, 40)
    yield (0.0, 0.0, 37.5, 37.5, 0.0), ellipse_points(0, 0, 37.5, 37.5, 0, t)
    yield (1e4, -3e3, 37.5, 37.5, 0.0), ellipse_points(1e4, -3e3, 37.5, 37.5, 0, t + 1.0)


@pytest.mark.parametrize("method", METHODS)
def test_exact_recovery_any_size_position_orientation(method):
    for (cx, cy, a, b, phi), pts in _random_cases():
        c = ev.fit_conic(pts, method)
        u = ellipse_coeffs(cx, cy, a, b, phi)
        assert np.linalg.norm(c.coeffs - u) < 1e-9, (method, cx, cy, a, b, phi, len(pts))
        assert c.is_ellipse and c.type == "ellipse"
        assert np.allclose(c.center, [cx, cy], rtol=0, atol=1e-9 * max(a, abs(cx), abs(cy)))
        assert np.allclose(c.axes, [a, b], rtol=1e-9, atol=0)
        if b < a * (1 - 1e-6):
            dphi = (c.angle - phi + np.pi / 2) % np.pi - np.pi / 2  # an axis has no direction
            assert abs(dphi) < 1e-8
        assert c.converged


def test_exact_recovery_circle_methods():
    t = np.linspace(-np.pi / 6, np.pi / 6, 25)
    pts = ellipse_points(12.0, -7.0, 37.5, 37.5, 0.0, t)
    for kw in ({}, {"radius": 37.5}):
        c = ev.fit_conic(pts, "circle", **kw)
        assert np.allclose(c.center, [12.0, -7.0], atol=1e-9 * 37.5)
        assert np.allclose(c.axes, [37.5, 37.5], rtol=1e-9)
        assert np.linalg.norm(c.coeffs - ellipse_coeffs(12.0, -7.0, 37.5, 37.5, 0.0)) < 1e-9


# ------------------------------------------------------------------ Monte-Carlo vs KCR

TRIALS = 4000  # >= 500; 4000 keeps the RMS estimate within ~1.5 % (the 1.05 margin is 5 %)
N_POINTS = 100
GEOMETRIES = {
    # a slice of a 75 mm calibre shell: circle of radius 37.5 mm, upper half visible
    "circle": (0.0, 0.0, 37.5, 37.5, 0.0),
    # the same shell inclined by ~41°: ellipse 50 x 37.5 mm, rotated, off-centre
    "ellipse": (5.0, -3.0, 50.0, 37.5, 0.4),
    # a 2:1 slice: the slicing plane 60° off the axis of a 75 mm shell (the paper's steepest case)
    "ellipse-2:1": (5.0, -3.0, 75.0, 37.5, 0.4),
}
# Outside the catalog (minor semi-axis 25 mm < the 37.5 mm smallest calibre) the first-order
# bound is loose at σ = 1 mm: on a 50 x 25 mm half-arc hyper is 1.06x, renormalization 1.07x and
# even the ML (geometric) fit 1.04x of KCR (2000 trials); see the issue 5 note.


def _monte_carlo(geom, sigma, methods, seed=123):
    """Errors of each method in a fixed Kanatani frame (true centroid, RMS radius): there θ is
    well scaled, and bias means the same thing as in [K12]. The bound is mapped covariantly."""
    t = np.linspace(0, np.pi, N_POINTS)
    pts = ellipse_points(*geom, t)
    u = ellipse_coeffs(*geom)
    c0 = pts.mean(0)
    s0 = np.sqrt(((pts - c0) ** 2).sum(1).mean())
    Ti = np.linalg.inv(to_frame(c0[0], c0[1], s0))
    uk = Ti @ u
    nk = np.linalg.norm(uk)
    uk /= nk
    P = np.eye(6) - np.outer(uk, uk)
    J = P @ Ti / nk
    kcr = J @ conic.kcr_bound(u, pts, sigma) @ J.T
    rng = np.random.default_rng(seed)
    noise = rng.normal(0.0, sigma, (TRIALS, N_POINTS, 2))
    errs = {m: np.empty((TRIALS, 6)) for m in methods}
    cov_tr = {m: 0.0 for m in methods}
    unconverged = {m: 0 for m in methods}
    for k in range(TRIALS):
        q = pts + noise[k]
        for m in methods:
            c = ev.fit_conic(q, m)
            th = Ti @ c.coeffs
            th /= np.linalg.norm(th)
            th *= np.sign(th @ uk)
            errs[m][k] = P @ (th - uk)
            cov_tr[m] += np.trace(J @ c.covariance @ J.T)
            unconverged[m] += not c.converged
    out = {}
    for m in methods:
        E = errs[m]
        rms = np.sqrt((E**2).sum(1).mean())
        b = E.mean(0)
        T2 = TRIALS * b @ np.linalg.pinv(np.cov(E.T), rcond=1e-10) @ b
        out[m] = dict(ratio=rms / np.sqrt(np.trace(kcr)), T2=T2, cov_ratio=cov_tr[m] / TRIALS / np.trace(kcr),
                      unconverged=unconverged[m])
    return out


@pytest.fixture(scope="module")
def monte_carlo():
    return {
        (g, s): _monte_carlo(GEOMETRIES[g], s, ["ls", "renormalization", "hyper"])
        for g in GEOMETRIES
        for s in (0.1, 0.3, 1.0)
    }


@pytest.mark.parametrize("geom", list(GEOMETRIES))
@pytest.mark.parametrize("sigma", [0.1, 0.3, 1.0])
def test_hyper_and_renormalization_reach_kcr_bound(monte_carlo, geom, sigma):
    r = monte_carlo[(geom, sigma)]
    for m in ("hyper", "renormalization"):
        # Within 1.05 of the bound; and not below it by more than the sampling error (~2 %):
        # a bound that the scatter undercuts would be a wrong bound.
        assert 0.96 < r[m]["ratio"] < 1.05, (m, r[m])
        assert r[m]["unconverged"] == 0, (m, r[m])


@pytest.mark.parametrize("geom", list(GEOMETRIES))
@pytest.mark.parametrize("sigma", [0.1, 0.3, 1.0])
def test_hyper_unbiased_ls_biased(monte_carlo, geom, sigma):
    r = monte_carlo[(geom, sigma)]
    assert r["hyper"]["T2"] < CHI2_5_999, r["hyper"]  # indistinguishable from zero bias
    assert r["ls"]["T2"] > r["hyper"]["T2"]
    if sigma >= 0.3:
        assert r["ls"]["T2"] > 10 * CHI2_5_999, r["ls"]  # visibly biased: the paper's motivation


@pytest.mark.parametrize("geom", list(GEOMETRIES))
def test_reported_covariance_matches_scatter(monte_carlo, geom):
    # Kanatani's reliability evaluation: the mean reported covariance is the KCR bound to
    # first order, so for hyper it matches the observed scatter.
    for sigma in (0.1, 0.3):
        assert 0.9 < monte_carlo[(geom, sigma)]["hyper"]["cov_ratio"] < 1.1


def test_ls_visibly_worse_than_hyper_at_high_noise(monte_carlo):
    r = monte_carlo[("ellipse", 1.0)]
    assert r["ls"]["ratio"] > 1.5 * r["hyper"]["ratio"]


def test_known_radius_circle_is_far_more_precise_on_half_arc():
    # DESIGN.md: a general conic on a half-arc is much less precise than a circle of known
    # radius. The centre scatter of each method vs its own reported covariance.
    rng = np.random.default_rng(7)
    t = np.linspace(0, np.pi, N_POINTS)
    pts = ellipse_points(0, 0, 37.5, 37.5, 0, t)
    centres = {"hyper": [], "circle": [], "known": []}
    sig = []
    for _ in range(600):
        q = pts + rng.normal(0, 0.5, pts.shape)
        centres["hyper"].append(ev.fit_conic(q, "hyper").center)
        centres["circle"].append(ev.fit_conic(q, "circle").center)
        c = ev.fit_conic(q, "circle", radius=37.5)
        centres["known"].append(c.center)
        sig.append(c.sigma)
    rms = {k: np.sqrt((np.array(v) ** 2).sum(1).mean()) for k, v in centres.items()}
    assert rms["known"] < rms["circle"] < rms["hyper"]
    assert rms["hyper"] > 3 * rms["known"]
    assert abs(np.mean(sig) / 0.5 - 1) < 0.02  # noise level estimate


# ------------------------------------------------------------------ OpenCV as oracle

def _cv_box(pts, fn):
    (x, y), (w, h), ang = fn(pts.astype(np.float32))
    return np.array([x, y]), np.array(sorted([w / 2, h / 2], reverse=True))


def test_ls_agrees_with_opencv_direct_on_well_conditioned_data():
    rng = np.random.default_rng(11)
    for _ in range(20):
        a = rng.uniform(20, 60)
        b = a * rng.uniform(0.4, 0.8)
        cx, cy = rng.uniform(100, 400, 2)
        t = np.linspace(0, 2 * np.pi, 60, endpoint=False)
        pts = ellipse_points(cx, cy, a, b, rng.uniform(0, np.pi), t) + rng.normal(0, 0.02, (60, 2))
        ctr, ax = _cv_box(pts, cv2.fitEllipseDirect)
        c = ev.fit_conic(pts, "ls")
        # Both are algebraic fits of the same data; they differ by a fraction of the noise.
        assert np.allclose(c.center, ctr, atol=0.01)
        assert np.allclose(c.axes, ax, atol=0.01)


def test_near_circular_many_points_where_opencv_ams_fails():
    # OpenCV issue 28627 (reproduced with opencv-python-headless 5.1.0): on noise-free
    # near-circular data with many points fitEllipseAMS returns a perturbed ellipse
    # (fitEllipseDirect is correct in this version). Ours is exact to the float32 input.
    for n in (1000, 3000):
        t = 2 * np.pi * np.arange(n) / n
        pts = ellipse_points(27, 27, 17, 16.5, 0, t).astype(np.float32).astype(np.float64)
        ctr_ams, ax_ams = _cv_box(pts, cv2.fitEllipseAMS)
        ams_err = max(np.abs(ctr_ams - 27).max(), np.abs(ax_ams - [17, 16.5]).max())
        if ams_err <= 1e-3:  # an OpenCV upgrade fixed issue 28627: nothing of ours to test on AMS
            print(f"OpenCV {cv2.__version__}: fitEllipseAMS now correct on {n} near-circular points")
        ctr_dir, ax_dir = _cv_box(pts, cv2.fitEllipseDirect)
        assert np.allclose(ctr_dir, 27, atol=1e-4) and np.allclose(ax_dir, [17, 16.5], atol=1e-4)
        for m in ("ls", "hyper", "geometric"):
            c = ev.fit_conic(pts, m)
            assert np.allclose(c.center, 27, atol=1e-6) and np.allclose(c.axes, [17, 16.5], atol=1e-6), m


# ------------------------------------------------------------------ non-ellipses, degenerate input

def test_hyperbola_is_reported_not_replaced():
    t = np.linspace(-1.5, 1.5, 30)
    pts = np.c_[3 * np.cosh(t) + 2, 2 * np.sinh(t) - 1]  # x²/9 - y²/4 = 1 branch, shifted
    for m in METHODS:
        c = ev.fit_conic(pts, m)
        assert c.type == "hyperbola" and not c.is_ellipse
        assert np.allclose(c.center, [2, -1], atol=1e-9)
        assert np.isnan(c.axes).all() and np.isnan(c.angle)


def test_parabola_and_line_pair_are_reported():
    x = np.linspace(-2, 3, 20)
    c = ev.fit_conic(np.c_[x, 0.5 * x**2 - x], "hyper")
    assert c.type == "parabola" and not c.is_ellipse and np.isnan(c.center).all()
    pair = np.r_[np.c_[x, 2 * x + 1], np.c_[x, -x + 4]]  # two crossing lines
    c = ev.fit_conic(pair, "ls")
    assert c.type == "degenerate" and not c.is_ellipse


@pytest.mark.parametrize(
    "pts, match",
    [
        (np.zeros((4, 2)) + np.arange(4)[:, None] * [1, 3], "at least 5"),
        (np.c_[np.arange(10.0), 2 * np.arange(10.0) + 1], "collinear"),
        (np.tile([[0, 0], [1, 0], [0, 1], [1, 1.5]], (5, 1)), "distinct"),
        (np.r_[ellipse_points(0, 0, 3, 2, 0, np.linspace(0, 3, 9)), [[np.nan, 1]]], "not finite"),
        (np.r_[ellipse_points(0, 0, 3, 2, 0, np.linspace(0, 3, 9)), [[np.inf, 1]]], "not finite"),
        (ellipse_points(0, 0, 3, 2, 0, np.linspace(0, 3, 9)) * 1e200, "1e100"),
        (np.ones((8, 2)) * 5.0, "spread"),
    ],
)
def test_degenerate_input_raises(pts, match):
    with pytest.raises(ev.InvalidInputError, match=match):
        ev.fit_conic(pts)


def test_bad_arguments_raise():
    pts = ellipse_points(0, 0, 3, 2, 0.1, np.linspace(0, 3, 12))
    with pytest.raises(ev.InvalidInputError, match="method"):
        ev.fit_conic(pts, "direct")
    with pytest.raises(ev.InvalidInputError, match="shape"):
        ev.fit_conic(pts.T)
    with pytest.raises(ev.InvalidInputError, match="weights"):
        ev.fit_conic(pts, weights=np.ones(3))
    with pytest.raises(ev.InvalidInputError, match="negative"):
        ev.fit_conic(pts, weights=-np.ones(12))
    with pytest.raises(ev.InvalidInputError, match="radius"):
        ev.fit_conic(pts, "hyper", radius=3.0)
    with pytest.raises(ev.InvalidInputError, match="radius"):
        ev.fit_conic(pts, "circle", radius=-1.0)
    with pytest.raises(ev.InvalidInputError, match="sigma"):
        ev.fit_conic(pts, sigma=0.0)
    with pytest.raises(ValueError):  # InvalidInputError is a ValueError
        ev.fit_conic(pts[:4])


# ------------------------------------------------------------------ invariance, weights, API

def test_results_do_not_depend_on_units_or_position():
    rng = np.random.default_rng(3)
    pts = ellipse_points(1, 2, 40, 30, 0.3, np.linspace(0, np.pi, 80)) + rng.normal(0, 0.4, (80, 2))
    for m in METHODS + ["circle"]:
        c1 = ev.fit_conic(pts, m)
        c2 = ev.fit_conic(pts * 1000.0 + [5e4, -2e4], m)  # mm -> µm, shifted
        assert np.allclose(c2.center, c1.center * 1000 + [5e4, -2e4], rtol=0, atol=1e-6 * 4e4), m
        assert np.allclose(c2.axes, c1.axes * 1000, rtol=1e-8), m
        assert np.isclose(c2.sigma, c1.sigma * 1000, rtol=1e-6), m


def test_weights_equal_duplicated_points():
    rng = np.random.default_rng(4)
    pts = ellipse_points(0, 0, 40, 30, 0.3, np.linspace(0, np.pi, 30)) + rng.normal(0, 0.3, (30, 2))
    w = np.ones(30)
    w[:10] = 2
    dup = np.r_[pts, pts[:10]]
    for m in ("ls", "fns"):  # where a weight is exactly a repeated observation
        a, b = ev.fit_conic(pts, m, weights=w), ev.fit_conic(dup, m)
        assert np.allclose(a.coeffs, b.coeffs, atol=1e-9), m
    zero = ev.fit_conic(np.r_[pts, [[1e3, 1e3]]], "hyper", weights=np.r_[np.ones(30), 0.0])
    assert np.allclose(zero.coeffs, ev.fit_conic(pts, "hyper").coeffs, atol=1e-9)


def test_known_sigma_scales_covariance():
    rng = np.random.default_rng(5)
    pts = ellipse_points(0, 0, 40, 30, 0.3, np.linspace(0, np.pi, 50)) + rng.normal(0, 0.3, (50, 2))
    a, b = ev.fit_conic(pts, sigma=0.3), ev.fit_conic(pts, sigma=0.6)
    assert np.allclose(b.covariance, 4 * a.covariance, rtol=1e-9, atol=0)
    assert np.allclose(a.covariance @ a.coeffs, 0, atol=1e-12 * np.abs(a.covariance).max())


def test_kcr_bound_properties():
    t = np.linspace(0, np.pi, 50)
    pts = ellipse_points(3, 4, 40, 30, 0.2, t)
    fit = ev.fit_conic(pts)
    K = conic.kcr_bound(fit, pts, 0.5)
    assert K.shape == (6, 6) and np.allclose(K, K.T)
    w = np.linalg.eigvalsh(K)
    assert w[0] > -1e-12 * w[-1] and w[1] > 1e-12 * w[-1]  # PSD, rank 5
    assert np.allclose(K @ fit.coeffs, 0, atol=1e-12 * w[-1])
    assert np.allclose(conic.kcr_bound(-3 * fit.coeffs, pts, 1.0), 4 * K)  # any scale/sign, σ²
    with pytest.raises(ev.InvalidInputError):
        conic.kcr_bound(np.zeros(6), pts, 0.5)


def test_conic_is_read_only_with_repr():
    c = ev.fit_conic(ellipse_points(0, 0, 3, 2, 0.1, np.linspace(0, 3, 12)))
    assert isinstance(c, ev.Conic)
    with pytest.raises(AttributeError):
        c.is_ellipse = False
    r = repr(c)
    assert r.startswith("Conic(ellipse") and "axes=(3, 2)" in r
    d = conic.describe_conic(c.coeffs)
    assert np.allclose(d.axes, [3, 2]) and d.type == "ellipse"


def _orthogonal_sse(conic_fit, pts):
    """Sum of squared orthogonal distances of pts to an ellipse, by dense sampling of the
    ellipse (independent of the library's foot-point iteration)."""
    a, b = conic_fit.axes
    phi = conic_fit.angle
    t = np.linspace(0, 2 * np.pi, 200_000, endpoint=False)
    curve = ellipse_points(conic_fit.center[0], conic_fit.center[1], a, b, phi, t)
    from scipy.spatial import cKDTree

    d, _ = cKDTree(curve).query(pts)
    return float((d**2).sum())


def test_geometric_minimises_orthogonal_distances():
    rng = np.random.default_rng(9)
    for _ in range(5):
        pts = ellipse_points(2, 1, 45, 30, 0.3, np.linspace(0.2, np.pi + 0.2, 40)) + rng.normal(0, 1.0, (40, 2))
        sse = {m: _orthogonal_sse(ev.fit_conic(pts, m), pts) for m in ("geometric", "hyper", "fns", "ls")}
        # sampling error of the distance: spacing ~1.2e-3 mm -> < 1e-6 mm² per point
        assert sse["geometric"] <= min(sse["hyper"], sse["fns"], sse["ls"]) + 1e-4, sse
        c = ev.fit_conic(pts, "geometric")
        assert c.converged
        assert np.isclose(c.sigma, np.sqrt(sse["geometric"] / (40 - 5)), rtol=1e-3)


@pytest.mark.parametrize("radius", [None, 37.5])
def test_circle_covariance_matches_scatter(radius):
    rng = np.random.default_rng(8)
    pts = ellipse_points(0, 0, 37.5, 37.5, 0, np.linspace(0, np.pi, N_POINTS))
    fits = [ev.fit_conic(pts + rng.normal(0, 0.5, pts.shape), "circle", radius=radius) for _ in range(1500)]
    scatter = np.cov(np.array([c.coeffs for c in fits]).T)
    reported = np.mean([c.covariance for c in fits], axis=0)
    assert 0.9 < np.trace(reported) / np.trace(scatter) < 1.1
    # far below the general conic's KCR bound on the same half-arc (DESIGN.md: use the calibre)
    kcr = conic.kcr_bound(ellipse_coeffs(0, 0, 37.5, 37.5, 0), pts, 0.5)
    assert np.trace(reported) < (0.1 if radius is None else 0.03) * np.trace(kcr)
