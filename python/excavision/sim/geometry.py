"""Placement geometry of the simulator: exposed ratio (paper definition) and its inverse, burial by
bisection on the vertical offset, body-body intersection, extreme heights, metal-finder dipoles."""
from __future__ import annotations

import numpy as np

from .. import _core
from ..errors import InvalidInputError
from ..types import BodyOfRevolution, Pose

__all__ = [
    "axis_world", "pose_from_centre", "vertical_extent", "footprint_grid", "exposed_ratio",
    "solve_centre_height", "bodies_intersect", "z_range", "dipoles",
]


def axis_world(theta: float, phi: float) -> np.ndarray:
    """Unit base-to-nose axis of inclination theta above the horizontal, heading phi from +x to +y."""
    return np.array([np.cos(theta) * np.cos(phi), np.cos(theta) * np.sin(phi), np.sin(theta)])


def pose_from_centre(model: BodyOfRevolution, centre: np.ndarray, axis: np.ndarray) -> Pose:
    """Model-to-world pose with the model centre (half-way along the axis) at `centre`."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return Pose.from_axis(np.asarray(centre, float) - 0.5 * model.length_mm * axis, axis)


def _bbox_xy(model: BodyOfRevolution, pose: Pose) -> tuple[float, float, float, float]:
    R, t = np.asarray(pose.R), np.asarray(pose.t)
    a = R[:, 2]
    prof = np.asarray(model.profile)
    centres = t[None, :] + prof[:, :1] * a[None, :]
    ex = prof[:, 1] * np.sqrt(max(0.0, 1 - a[0] ** 2))
    ey = prof[:, 1] * np.sqrt(max(0.0, 1 - a[1] ** 2))
    return (float((centres[:, 0] - ex).min()), float((centres[:, 0] + ex).max()),
            float((centres[:, 1] - ey).min()), float((centres[:, 1] + ey).max()))


def footprint_grid(model: BodyOfRevolution, pose: Pose, n_target: int = 40000) -> tuple[np.ndarray, np.ndarray]:
    """x, y (flattened) of a regular grid over the x-y bounding box of the placed body, about
    n_target samples (fine enough that the area ratio is good to a fraction of a percent)."""
    x0, x1, y0, y1 = _bbox_xy(model, pose)
    x0, x1, y0, y1 = x0 - 1.0, x1 + 1.0, y0 - 1.0, y1 + 1.0
    step = max(0.2, float(np.sqrt((x1 - x0) * (y1 - y0) / n_target)))
    xs = np.arange(x0 + 0.5 * step, x1, step)
    ys = np.arange(y0 + 0.5 * step, y1, step)
    X, Y = np.meshgrid(xs, ys)
    return X.ravel(), Y.ravel()


def vertical_extent(model: BodyOfRevolution, pose: Pose, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(z_top, z_bottom) of the body along the vertical lines through (x, y): the exact surface
    heights seen from straight above and below; NaN where a line misses the body."""
    t = np.asarray(pose.t)
    reach = model.length_mm + model.max_radius_mm + 10.0
    z_hi, z_lo = t[2] + reach, t[2] - reach
    n = len(x)
    down = np.tile([0.0, 0.0, -1.0], (n, 1))
    o_hi = np.column_stack([x, y, np.full(n, z_hi)])
    o_lo = np.column_stack([x, y, np.full(n, z_lo)])
    t_top, _ = _core.sim.cast_rays(o_hi, down, None, [model], [pose])
    t_bot, _ = _core.sim.cast_rays(o_lo, -down, None, [model], [pose])
    return z_hi - t_top, z_lo + t_bot


def _gap(model: BodyOfRevolution, pose: Pose, soil) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    x, y = footprint_grid(model, pose)
    z_top, z_bot = vertical_extent(model, pose, x, y)
    inside = np.isfinite(z_top)
    if not inside.any():
        raise InvalidInputError(f"model '{model.name}': empty x-y footprint")
    x, y = x[inside], y[inside]
    h = soil.height_at(x, y) if soil is not None else np.zeros_like(x)
    return z_top[inside] - h, z_bot[inside] - h, h


def exposed_ratio(model: BodyOfRevolution, pose: Pose, soil) -> float:
    """The paper's exposed ratio: the fraction of the body's x-y projected area where its top
    surface lies above the soil (1 for a body lying on the surface, 0 for a buried one)."""
    g_top, _, _ = _gap(model, pose, soil)
    return float(np.mean(g_top > 0.0))


def solve_centre_height(model: BodyOfRevolution, x_mm: float, y_mm: float, axis: np.ndarray, soil,
                        exposed: float) -> float:
    """World z of the model centre such that the body at (x, y) with `axis` has the requested
    exposed ratio against the soil. exposed = 1 rests the body on the soil (lowest point of its
    underside touching); exposed = 0 buries it 1 mm below the surface; otherwise bisection on
    the vertical offset, measuring the ratio on a fine x-y grid of the projection."""
    if not (np.isfinite(exposed) and 0.0 <= exposed <= 1.0):
        raise InvalidInputError(f"exposed ratio must be in [0, 1], got {exposed}")
    pose0 = pose_from_centre(model, np.array([x_mm, y_mm, 0.0]), axis)
    g_top, g_bot, _ = _gap(model, pose0, soil)
    # The footprint does not change with the vertical offset d: ratio(d) = mean(g_top + d > 0).
    if exposed == 1.0:
        return float(-g_bot.min())
    if exposed == 0.0:
        return float(-g_top.max() - 1.0)
    lo, hi = float(-g_top.max()), float(-g_top.min())  # ratio(lo) = 0, ratio(hi + 0) = 1
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if np.mean(g_top + mid > 0.0) >= exposed:
            hi = mid
        else:
            lo = mid
    return hi


def _surface_samples(model: BodyOfRevolution, pose: Pose, step_mm: float = 2.5, n_around: int = 48) -> np.ndarray:
    prof = np.asarray(model.profile)
    L = model.length_mm
    z = np.unique(np.concatenate([prof[:, 0], np.linspace(0.0, L, max(2, int(L / step_mm) + 1))]))
    r = np.asarray(model.radius_at(z))
    ang = np.linspace(0, 2 * np.pi, n_around, endpoint=False)
    pts = [np.column_stack([np.outer(r, np.cos(ang)).ravel(), np.outer(r, np.sin(ang)).ravel(), np.repeat(z, n_around)])]
    for zc, rc in ((0.0, prof[0, 1]), (L, prof[-1, 1])):  # flat caps
        if rc > 0:
            rr = np.linspace(0, rc, max(2, int(rc / step_mm) + 1))
            pts.append(np.column_stack([np.outer(rr, np.cos(ang)).ravel(), np.outer(rr, np.sin(ang)).ravel(),
                                        np.full(rr.size * n_around, zc)]))
    P = np.vstack(pts)
    return P @ np.asarray(pose.R).T + np.asarray(pose.t)


def _inside(model: BodyOfRevolution, pose: Pose, P: np.ndarray, tol: float) -> np.ndarray:
    q = (P - np.asarray(pose.t)) @ np.asarray(pose.R)
    rho = np.hypot(q[:, 0], q[:, 1])
    L = model.length_mm
    ok = (q[:, 2] > tol) & (q[:, 2] < L - tol)
    out = np.zeros(len(P), bool)
    if ok.any():
        out[ok] = rho[ok] < np.asarray(model.radius_at(q[ok, 2])) - tol
    return out


def bodies_intersect(ma: BodyOfRevolution, pa: Pose, mb: BodyOfRevolution, pb: Pose, tol_mm: float = 0.5) -> bool:
    """True when the two placed bodies overlap by more than tol_mm (surface samples of each one
    inside the other)."""
    ca = np.asarray(pa.t) + 0.5 * ma.length_mm * np.asarray(pa.R)[:, 2]
    cb = np.asarray(pb.t) + 0.5 * mb.length_mm * np.asarray(pb.R)[:, 2]
    ra = np.hypot(0.5 * ma.length_mm, ma.max_radius_mm)
    rb = np.hypot(0.5 * mb.length_mm, mb.max_radius_mm)
    if np.linalg.norm(ca - cb) > ra + rb:
        return False
    return bool(_inside(mb, pb, _surface_samples(ma, pa), tol_mm).any()
                or _inside(ma, pa, _surface_samples(mb, pb), tol_mm).any())


def z_range(model: BodyOfRevolution, pose: Pose) -> tuple[float, float]:
    """World z of the lowest and highest point of the placed body (exact: the extremes lie on the
    rings of the profile vertices)."""
    R, t = np.asarray(pose.R), np.asarray(pose.t)
    a = R[:, 2]
    prof = np.asarray(model.profile)
    zc = t[2] + prof[:, 0] * a[2]
    spread = prof[:, 1] * np.sqrt(max(0.0, 1.0 - a[2] ** 2))
    return float((zc - spread).min()), float((zc + spread).max())


def dipoles(model: BodyOfRevolution, pose: Pose) -> tuple[np.ndarray, np.ndarray]:
    """Induced-dipole positions of the metal-finder model (issue 8): n = clamp(round(L / 40 mm),
    5, 9) points at the centres of n equal axial slices, weighted by their share of the steel
    volume (integral of r^2 over the slice). World mm, weights sum to 1."""
    L = model.length_mm
    n = int(np.clip(round(L / 40.0), 5, 9))
    edges = np.linspace(0.0, L, n + 1)
    centres = 0.5 * (edges[:-1] + edges[1:])
    w = np.empty(n)
    for i in range(n):
        zz = np.linspace(edges[i], edges[i + 1], 41)
        f = np.asarray(model.radius_at(zz)) ** 2
        w[i] = float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(zz)))
    w = w / w.sum()
    P = np.asarray(pose.t)[None, :] + centres[:, None] * np.asarray(pose.R)[:, 2][None, :]
    return P, w
