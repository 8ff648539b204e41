"""What the data can give on the axis: the Cramer-Rao bound of the axis direction for the visible
object pixels under the simulator's correlated range noise, against the same bound under the
white-noise assumption the fit makes (issue 6, paper conditions 4 and 6).

The noise model is `ev.sim.apply_range_noise` with its defaults: per pixel z + sigma(z) n, where
n is white noise box-filtered over w x w px (RangeNoise.window_px = 7) and scaled to unit
variance, then rounded to the 1 mm gradation. So the covariance of two object pixels i, j is
    C_ij = sigma_i sigma_j rho(i - j) + q^2 / 12 [i = j],
with rho(dx, dy) = (w - |dx|)(w - |dy|) / w^2 (|dx|, |dy| < w; the autocorrelation of a box is a
2-D triangle) and the rounding taken as white noise of variance q^2 / 12 (q = 1 mm). With
--check-noise the script measures rho from apply_range_noise draws on a flat plane first.

Per scene (true pose, one catalog type known): the Jacobian J of the exact z-depth of the object
pixels with respect to the 5 observable pose parameters (2 tilts of the axis, 3 translations;
central differences of the renderer; pixels whose label changes under a step are left out), then
  - white:     (J' W J)^-1, W = diag(1 / (sigma^2 + q^2/12)) -- the bound if the noise were white;
  - reported:  49 x white -- what the fit's covariance does (match.correlation_px = 49: one
               independent residual per 7 x 7 px);
  - OLS true:  (J' W J)^-1 J' W C W J (J' W J)^-1 -- the true covariance of a fit that weights the
               pixels as if independent (any white-noise least squares at its optimum);
  - GLS / CRB: (J' C^-1 J)^-1 -- the bound of any unbiased estimator on these pixels under the
               correlated noise (C^-1 J by preconditioned conjugate gradients, C applied as box
               filters: C = D K K' D / w^2 + q^2/12 I, K the w x w box sum);
  - GLS floor: the same with an extra white floor of --floor x sigma^2 in C: how much of the GLS
               gain survives when the whitening cannot trust the noise spectrum's zeros (the box
               filter's transfer function vanishes at multiples of 1/w cycles per px, where only
               the rounding is left; a real matcher's error has no exact zeros);
  - wiener:    the true covariance of the estimator that whitens with that floored C (a regularised
               GLS) on the noise as it is.
The axis block is the 2 x 2 tilt block; printed as RMS angle sqrt(trace) in degrees (the RMS of
the axis error an efficient estimator of that covariance would make), per scene and overall.
--mc N applies both linearised estimators (OLS and GLS, one Gauss-Newton step from the truth) to
N apply_range_noise draws per scene (no dropouts) and prints their empirical axis RMS: a check of
the covariance model against the simulator itself.
--erode N leaves out the N px next to the object's silhouette (the simulator drops half of the
2 px band there).

    .venv/bin/python bench/axis_crb.py [--conditions 6 4] [--scenes 6] [--floor 0.05] [--check-noise]
"""
from __future__ import annotations

import argparse

import numpy as np
from scipy import ndimage
from scipy.sparse.linalg import LinearOperator, cg

import excavision as ev
from excavision import _core
from excavision.sim.noise import RangeNoise, range_sigma_mm

F_PX = 513.5  # the paper rig's focal length (the simulator's range noise model)
STEP_RAD = np.radians(0.05)
STEP_MM = 0.1


def rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    k = axis / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def perturbed(pose: ev.Pose, pivot: np.ndarray, e1: np.ndarray, e2: np.ndarray, p: np.ndarray) -> ev.Pose:
    """The pose tilted by p[0] about e1 and p[1] about e2 (through `pivot`), then moved by p[2:]."""
    R = rotation(e1, p[0]) @ rotation(e2, p[1]) if p[0] or p[1] else np.eye(3)
    Rm, t = np.asarray(pose.R), np.asarray(pose.t)
    return ev.Pose(R @ Rm, pivot + R @ (t - pivot) + p[2:])


def jacobian(scene: ev.sim.Scene, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Depth (object pixels), their Jacobian (N x 5: tilt e1, tilt e2 [rad], x, y, z [mm]) and the
    pixel mask. The tilts are about the axis' tangent basis through the visible part's centre."""
    models = [o.model for o in scene.objects]
    poses = [o.pose_m2w for o in scene.objects]
    base = _core.sim.render(scene.camera, scene.soil, models, poses, True)
    lab = base["labels"] == k + 1
    pts = base["points_world"][lab]
    pivot = pts.mean(axis=0).astype(float)
    a = np.asarray(scene.objects[k].pose_m2w.R)[:, 2]
    e1, e2 = _core.axis_tangent_basis(a)
    e1, e2 = np.asarray(e1), np.asarray(e2)
    steps = [STEP_RAD, STEP_RAD, STEP_MM, STEP_MM, STEP_MM]
    mask = lab & np.isfinite(base["depth_mm"])
    cols = []
    for j, h in enumerate(steps):
        pair = []
        for s in (1.0, -1.0):
            p = np.zeros(5)
            p[j] = s * h
            ps = list(poses)
            ps[k] = perturbed(poses[k], pivot, e1, e2, p)
            r = _core.sim.render(scene.camera, scene.soil, models, ps, True)
            mask &= (r["labels"] == k + 1) & np.isfinite(r["depth_mm"])
            pair.append(r["depth_mm"].astype(np.float64))
        cols.append((pair[0] - pair[1]) / (2 * h))
    J = np.stack([c[mask] for c in cols], axis=1)
    return base["depth_mm"].astype(np.float64), J, mask


class NoiseCov:
    """C = D R D + white, over the pixels of `mask` (R: the w x w box's triangle autocorrelation)."""

    def __init__(self, mask: np.ndarray, sigma: np.ndarray, w: int, white: np.ndarray):
        ys, xs = np.nonzero(mask)
        pad = w
        self.y0, self.x0 = ys.min() - pad, xs.min() - pad
        self.shape = (ys.max() - self.y0 + pad + 1, xs.max() - self.x0 + pad + 1)
        self.iy, self.ix = ys - self.y0, xs - self.x0
        self.sigma, self.w, self.white = sigma, w, white

    def box(self, img: np.ndarray) -> np.ndarray:
        return ndimage.uniform_filter(img, self.w, mode="constant") * self.w  # sum / w

    def matvec(self, x: np.ndarray) -> np.ndarray:
        img = np.zeros(self.shape)
        img[self.iy, self.ix] = self.sigma * x
        y = self.box(self.box(img))  # K K' / w^2 (the box is symmetric)
        return self.sigma * y[self.iy, self.ix] + self.white * x

    def solve(self, B: np.ndarray) -> np.ndarray:
        n = B.shape[0]
        A = LinearOperator((n, n), matvec=self.matvec, dtype=float)
        M = LinearOperator((n, n), matvec=lambda v: v / (self.sigma ** 2 + self.white), dtype=float)
        out = np.empty_like(B)
        for j in range(B.shape[1]):
            x, info = cg(A, B[:, j], M=M, rtol=1e-10, maxiter=20000)
            if info != 0:
                raise RuntimeError(f"conjugate gradients did not converge ({info})")
            out[:, j] = x
        return out

    def dense(self) -> np.ndarray:
        dy = self.iy[:, None] - self.iy[None, :]
        dx = self.ix[:, None] - self.ix[None, :]
        rho = np.clip(self.w - np.abs(dy), 0, None) * np.clip(self.w - np.abs(dx), 0, None) / self.w ** 2
        return self.sigma[:, None] * rho * self.sigma[None, :] + np.diag(self.white)


def axis_rms_deg(cov5: np.ndarray) -> float:
    return float(np.degrees(np.sqrt(np.trace(cov5[:2, :2]))))


def bounds(J: np.ndarray, sigma: np.ndarray, model: RangeNoise, floor: float, check_dense: bool = False,
           mask: np.ndarray | None = None, depth: np.ndarray | None = None, mc: int = 0,
           seed: int = 0) -> dict[str, float]:
    q2 = model.quantum_mm ** 2 / 12.0
    W = 1.0 / (sigma ** 2 + q2)
    Fw = J.T @ (W[:, None] * J)
    white = np.linalg.inv(Fw)
    C = NoiseCov(mask, sigma, model.window_px, np.full(sigma.size, q2))
    WJ = W[:, None] * J
    CWJ = np.stack([C.matvec(WJ[:, j]) for j in range(J.shape[1])], axis=1)
    ols = white @ (WJ.T @ CWJ) @ white
    CiJ = C.solve(J)
    gls = np.linalg.inv(J.T @ CiJ)
    Cf = NoiseCov(mask, sigma, model.window_px, q2 + floor * sigma ** 2)
    CfiJ = Cf.solve(J)
    glsf = np.linalg.inv(J.T @ CfiJ)
    # The floored whitening used as an estimator on the true noise (a regularised, Wiener-like GLS).
    CCfiJ = np.stack([C.matvec(CfiJ[:, j]) for j in range(J.shape[1])], axis=1)
    wiener = glsf @ (CfiJ.T @ CCfiJ) @ glsf
    out = {"px": float(J.shape[0]), "white": axis_rms_deg(white), "reported": axis_rms_deg(white * 49.0),
           "ols": axis_rms_deg(ols), "gls": axis_rms_deg(gls), "gls_floor": axis_rms_deg(glsf),
           "wiener": axis_rms_deg(wiener)}
    if mc:
        # The linearised estimators on apply_range_noise draws (no dropouts): their empirical axis
        # RMS checks the covariance model above against the simulator itself.
        m = RangeNoise(silhouette_drop_prob=0.0)
        Gw, Gg = white @ WJ.T, gls @ CiJ.T
        ew, eg = [], []
        for d in range(mc):
            noisy = ev.sim.apply_range_noise(depth.astype(np.float32), F_PX, np.random.default_rng([seed, d]), m)
            e = noisy.astype(np.float64)[mask] - depth[mask]
            ew.append((Gw @ e)[:2])
            eg.append((Gg @ e)[:2])
        out["mc_ols"] = float(np.degrees(np.sqrt(np.mean(np.sum(np.square(ew), axis=1)))))
        out["mc_gls"] = float(np.degrees(np.sqrt(np.mean(np.sum(np.square(eg), axis=1)))))
    if check_dense:
        Cd = C.dense()
        gd = np.linalg.inv(J.T @ np.linalg.solve(Cd, J))
        out["gls_dense"] = axis_rms_deg(gd)
    return out


def check_noise(model: RangeNoise) -> None:
    """rho measured from apply_range_noise on a flat plane against the triangle."""
    z = np.full((480, 640), 600.0, np.float32)
    m = RangeNoise(quantum_mm=0.0, silhouette_drop_prob=0.0)
    s = float(range_sigma_mm(600.0, F_PX, m))
    acc = np.zeros((2 * model.window_px + 1, 2 * model.window_px + 1))
    draws = 8
    w = model.window_px
    for d in range(draws):
        n = (ev.sim.apply_range_noise(z, F_PX, np.random.default_rng(d), m).astype(np.float64) - 600.0) / s
        n = n[20:-20, 20:-20]
        for dy in range(-w, w + 1):
            for dx in range(-w, w + 1):
                a = n[max(dy, 0):n.shape[0] + min(dy, 0), max(dx, 0):n.shape[1] + min(dx, 0)]
                b = n[max(-dy, 0):n.shape[0] + min(-dy, 0), max(-dx, 0):n.shape[1] + min(-dx, 0)]
                acc[dy + w, dx + w] += np.mean(a * b) / draws
    lag = np.arange(-w, w + 1)
    tri = np.clip(w - np.abs(lag), 0, None)
    rho = tri[:, None] * tri[None, :] / w ** 2
    print(f"noise check ({draws} draws, 600 x 440 px, flat plane at 600 mm, sigma {s:.3f} mm): "
          f"rho(0,0) {acc[w, w]:.3f}, rho(0,3) {acc[w, w + 3]:.3f} (triangle {rho[w, w + 3]:.3f}), "
          f"rho(2,2) {acc[w + 2, w + 2]:.3f} ({rho[w + 2, w + 2]:.3f}), rho(0,7) {acc[w, 2 * w]:.3f} (0); "
          f"max |measured - triangle| {np.abs(acc - rho).max():.3f}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--conditions", type=int, nargs="+", default=[6, 4])
    ap.add_argument("--scenes", type=int, default=6, help="scenes per catalog type")
    ap.add_argument("--floor", type=float, default=0.05, help="white floor of the GLS floor bound, x sigma^2")
    ap.add_argument("--erode", type=int, default=0, help="px next to the silhouette left out")
    ap.add_argument("--check-noise", action="store_true")
    ap.add_argument("--check-dense", action="store_true", help="also the GLS bound by a dense solve (slow)")
    ap.add_argument("--per-scene", action="store_true")
    ap.add_argument("--mc", type=int, default=0, help="noise draws per scene for the linearised estimators")
    args = ap.parse_args()
    model = RangeNoise()
    if args.check_noise:
        check_noise(model)
    keys = ["white", "reported", "ols", "gls", "gls_floor", "wiener"] + (["mc_ols", "mc_gls"] if args.mc else [])
    for cond in args.conditions:
        rows = []
        for name in ("shell-75", "shell-90"):
            for seed in range(args.scenes):
                scene = ev.sim.paper_scene(cond, name, seed=seed)
                depth, J, mask = jacobian(scene, 0)
                if args.erode:
                    keep = ndimage.binary_erosion(mask, iterations=args.erode)
                    J = J[keep[mask]]
                    mask = keep
                sigma = range_sigma_mm(depth[mask], F_PX, model)
                b = bounds(J, sigma, model, args.floor, args.check_dense, mask, depth, args.mc, 1000 * cond + seed)
                rows.append(b)
                if args.per_scene:
                    extra = f", dense {b['gls_dense']:.3f}" if "gls_dense" in b else ""
                    print(f"  c{cond} {name} seed {seed}: {int(b['px'])} px, sigma {np.median(sigma):.2f} mm; "
                          + ", ".join(f"{k} {b[k]:.3f}" for k in keys) + extra)
        ms = {k: np.sqrt(np.mean([r[k] ** 2 for r in rows])) for k in keys}
        px = np.median([r["px"] for r in rows])
        print(f"condition {cond}: {len(rows)} scenes, median {px:.0f} object px; axis RMS angle (deg), "
              f"RMS over scenes: " + ", ".join(f"{k} {ms[k]:.2f}" for k in keys)
              + f"; max gls {max(r['gls'] for r in rows):.2f}, max ols {max(r['ols'] for r in rows):.2f}")


if __name__ == "__main__":
    main()
