"""How many type errors must any method make on the calibration set (issue 6, type >= 99 %)?
The objects of bench/calibration.py (random scenes, true labels, >= 20 % exposure, >= 500 px).
Per object, the other catalog type's own fit on the noise-free image (identify with a one-type
catalog) is rendered into the scene in the object's place (same soil, same other objects) and
compared with the noise-free render pixel by pixel over the segment's box plus 40 px (the
segment's points, and the soil around it: the soil line, free space); dz / sigma(z) with the
range noise of ev.sim.apply_range_noise. Then:

- lambda = sum min((dz / sigma)^2, 9) / 49: the two types' separation in chi-square units under
  the convention of the type posterior (one independent unit per 7 x 7 correlation window,
  match.correlation_px; differences smooth on that scale, a pixel worth at most 3 sigma);
- p_ideal = Phi(-sqrt(lambda) / 2): the error rate of the likelihood-ratio test between the
  two types at their best poses, under Gaussian noise. The wrong type's best pose can only lower
  lambda below that of its fit here, so the sum of p_ideal is a LOWER bound of the errors any
  method makes in expectation at that convention. "Segment only" counts the segment's pixels.
- without the cap: a pixel worth its full (dz / sigma)^2. Where the other type's occluding contour
  passes a pixel away from the truth's, the render jumps between the body and the soil behind
  it (tens of mm): the simulator renders silhouettes exactly, and its depth-only noise keeps
  half of the pixels beside a jump. A stereo matcher blurs a contour over its window, and the
  pipeline's costs cap every residual at 3 noise units (their truncated quadratic);
- p_ss: the same test by plain sums of squares under the simulator's exact noise structure
  (the 7 x 7 box filter's correlation, no cap): differences that vary within a window (a ring
  at the segment's boundary) then count for more than the convention credits, because the
  simulator smooths its noise but not the rendered signal. Neither extra is in a stereo
  sensor's data.

Also the pipeline's answer on the noisy image (the calibration's) and the reliability of its
confidences. Measured (0-199, 475 objects): pipeline 7 wrong or missed (0.985); the ideal
test >= 6.49 expected errors (<= 0.9863), segment only >= 8.61, without the cap >= 5.29, by sums
of squares under the exact noise structure >= 2.25. With --search SEED:K ..., the other type's pose is then searched (Nelder-Mead on
its 5 pose parameters) by the render cost itself, on the segment only and on the window: the
separation of its best pose, not only of its fit. Asserts nothing.

    .venv/bin/python bench/type_observability.py [FIRST] [LAST]
    .venv/bin/python bench/type_observability.py --search 103:0 1:0
"""
from __future__ import annotations

import sys

import cv2
import numpy as np
from scipy.optimize import minimize
from scipy.stats import norm

import excavision as ev
from excavision import _core

from _calib import records

MARGIN_PX = 40
CAT = ev.Catalog.builtin()
MODELS = {m.id: m for m in CAT.models}


def m2w(det, cam) -> ev.Pose:
    R, t = np.asarray(det.pose_m2c.R), np.asarray(det.pose_m2c.t).ravel()
    Rw2c, tw2c = np.asarray(cam.R_w2c), np.asarray(cam.t_w2c).ravel()
    return ev.Pose(Rw2c.T @ R, Rw2c.T @ (t - tw2c))


def separation(scene, render, k, model, pose) -> tuple[float, float, float, float]:
    """(lambda over the window, over the segment only, the sum-of-squares test's equivalent,
    lambda over the window without the cap)."""
    mask = render.labels == k + 1
    vv, uu = np.nonzero(mask)
    H, W = mask.shape
    x0, y0 = max(0, uu.min() - MARGIN_PX), max(0, vv.min() - MARGIN_PX)
    x1, y1 = min(W, uu.max() + MARGIN_PX + 1), min(H, vv.max() + MARGIN_PX + 1)
    K = np.array(scene.camera.K, float)
    K[0, 2] -= x0
    K[1, 2] -= y0
    cam = ev.Camera(K, x1 - x0, y1 - y0, np.asarray(scene.camera.R_w2c), np.asarray(scene.camera.t_w2c))
    models, poses = [o.model for o in scene.objects], [o.pose_m2w for o in scene.objects]
    models[k], poses[k] = model, pose
    d = _core.sim.render(cam, scene.soil, models, poses, False)["depth_mm"].astype(float)
    d0 = render.depth_mm[y0:y1, x0:x1].astype(float)
    sigma = ev.sim.range_sigma_mm(np.nan_to_num(d0, nan=np.nanmedian(d0)), 513.5, ev.sim.RangeNoise())
    s = (d - d0) / sigma
    s = np.where(np.isfinite(s), s, 3.0)  # valid in one render only: worth the cap
    c = np.minimum(s * s, 9.0)
    seg = mask[y0:y1, x0:x1]
    Bs = cv2.blur(s, (7, 7), borderType=cv2.BORDER_CONSTANT) * 7.0  # B's, B = the 7x7 box / 7
    ss, sCs = float((s * s).sum()), float((Bs * Bs).sum())
    return c.sum() / 49.0, c[seg].sum() / 49.0, (ss * ss / sCs if sCs > 0 else np.inf), ss / 49.0


def search(seed: int, k: int) -> None:
    """The other type's pose by the render cost (window, then segment only), from its own fit."""
    scene = ev.sim.random_scene(seed)
    r = scene.render_depth()
    cfg = ev.Config()
    cfg.match.min_protrusion_mm = 5.0
    tid = scene.ground_truth(r)[k]["obj_id"]
    oid = next(i for i in MODELS if i != tid)
    m = MODELS[oid]
    res = ev.identify(r.depth_mm, scene.camera, ev.Catalog([m]), config=cfg, labels=r.labels)
    w = next(x for x in res.detections if x.segment_label == k + 1)
    p0 = m2w(w, scene.camera)
    a0 = np.asarray(p0.R)[:, 2]
    c0 = np.asarray(p0.t) + 0.5 * m.length_mm * a0
    e1, e2 = (np.asarray(e) for e in _core.axis_tangent_basis(a0))

    def pose(x):
        a = a0 + x[0] * e1 + x[1] * e2
        return ev.sim.geometry.pose_from_centre(m, c0 + x[2:5], a / np.linalg.norm(a))

    out = [f"{seed}:{k} {m.name} for {MODELS[tid].name}: own fit lambda {separation(scene, r, k, m, p0)[0]:.2f}"]
    for j, name in ((0, "window"), (1, "segment")):
        x = np.zeros(5)
        for scale in (1.0, 0.3):  # tilt (rad) and centre (mm) steps
            simplex = np.array([x] + [x + s for s in np.diag([0.03, 0.03, 3.0, 3.0, 3.0]) * scale])
            x = minimize(lambda v: separation(scene, r, k, m, pose(v))[j], x, method="Nelder-Mead",
                         options={"initial_simplex": simplex, "maxfev": 400, "xatol": 1e-3, "fatol": 1e-3}).x
        lam = separation(scene, r, k, m, pose(x))
        out.append(f"searched by the {name}: lambda window {lam[0]:.2f}, segment {lam[1]:.2f},"
                   f" p_ideal {norm.cdf(-np.sqrt(lam[j]) / 2):.3f}")
    print("; ".join(out), flush=True)


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--search":
        for item in sys.argv[2:]:
            search(*(int(v) for v in item.split(":")))
        return
    first = int(sys.argv[1]) if len(sys.argv) > 1 else 0
    last = int(sys.argv[2]) if len(sys.argv) > 2 else 60
    cfg = ev.Config()
    cfg.match.min_protrusion_mm = 5.0  # as _calib
    rows = []
    for seed in range(first, last):
        recs = list(records(seed, seed + 1))
        if not recs:
            continue
        scene = ev.sim.random_scene(seed)
        r = scene.render_depth()
        one = {mid: ev.identify(r.depth_mm, scene.camera, ev.Catalog([m]), config=cfg, labels=r.labels)
               for mid, m in MODELS.items()}
        for rec in recs:
            info, tid = rec.truth["info"], rec.truth["obj_id"]
            oid = next(i for i in MODELS if i != tid)
            w = next((x for x in one[oid].detections if x.segment_label == rec.k + 1), None)
            lam = (np.inf,) * 4 if w is None else separation(scene, r, rec.k, MODELS[oid], m2w(w, scene.camera))
            view = ("both" if info["base_visible"] else "nose-only") if info["nose_visible"] else \
                   ("base-only" if info["base_visible"] else "no end")
            rows.append(dict(seed=seed, k=rec.k, view=view, ok=rec.det is not None and rec.det.obj_id == tid,
                             conf=None if rec.det is None else rec.det.type_confidence, lam=lam))
    p = lambda x: float(norm.cdf(-np.sqrt(x) / 2)) if np.isfinite(x) else 0.0
    n = len(rows)
    wrong = sum(not r["ok"] for r in rows)
    pw, ps, pss, pnc = (sum(p(r["lam"][j]) for r in rows) for j in (0, 1, 2, 3))
    print(f"scenes {first}..{last - 1}: objects {n}; pipeline (noisy) wrong or missed {wrong}, accuracy {1 - wrong / n:.3f}")
    print(f"ideal test, expected errors >= {pw:.2f} (accuracy <= {1 - pw / n:.4f}); segment only >= {ps:.2f};"
          f" without the cap >= {pnc:.2f}; sum-of-squares under the simulator's exact noise >= {pss:.2f}")
    dist = np.zeros(n + 1)
    dist[0] = 1.0
    for r in rows:
        q = p(r["lam"][0])
        dist[1:] = dist[1:] * (1 - q) + dist[:-1] * q
        dist[0] *= 1 - q
    lim = int(np.floor(0.01 * n))
    print(f"ideal test: P(at most {lim} errors, i.e. >= 99 %) <= {dist[:lim + 1].sum():.3f}")
    for v in ("nose-only", "base-only", "both", "no end"):
        sel = [r for r in rows if r["view"] == v]
        if sel:
            print(f"  {v:9s}: {len(sel):3d} objects, pipeline wrong {sum(not r['ok'] for r in sel)},"
                  f" ideal >= {sum(p(r['lam'][0]) for r in sel):.2f}")
    print("reliability of the reported type confidence (noisy): bin | objects | wrong | expected (sum 1 - c)")
    det = [r for r in rows if r["conf"] is not None]
    for lo, hi in ((0.99, 1.01), (0.9, 0.99), (0.8, 0.9), (0.7, 0.8), (0.6, 0.7), (0.0, 0.6)):
        sel = [r for r in det if lo <= r["conf"] < hi]
        print(f"  {lo:.2f}-{min(hi, 1.0):.2f} | {len(sel)} | {sum(not r['ok'] for r in sel)} | {sum(1 - r['conf'] for r in sel):.1f}")
    print("wrong types and the largest p_ideal (seed:k view conf lambda window / segment (uncapped) p_ideal):")
    for r in sorted(rows, key=lambda r: (r["ok"], -p(r["lam"][0])))[:max(12, wrong)]:
        conf = "missed" if r["conf"] is None else f"{r['conf']:.2f}"
        print(f"  {r['seed']}:{r['k']} {r['view']} {'right' if r['ok'] else 'WRONG'} {conf}"
              f" lambda {r['lam'][0]:.2f} / {r['lam'][1]:.2f} (uncapped {r['lam'][3]:.2f}) p {p(r['lam'][0]):.3f}")


if __name__ == "__main__":
    main()
