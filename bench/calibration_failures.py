"""Per-object view of bench/calibration.py (issue 6): the same random scenes, true
segmentation, stereo-like noise, objects with >= 20 % exposure; prints the summary and every
object that is missed, typed wrong or outside the 95 % ellipsoid (5 dof), with inclination,
exposure, errors, type confidence and flags.   python bench/calibration_failures.py [FIRST] [LAST]"""
import math
import sys
import time

import numpy as np
from scipy.stats import chi2

import excavision as ev

s0 = int(sys.argv[1]) if len(sys.argv) > 1 else 0
s1 = int(sys.argv[2]) if len(sys.argv) > 2 else 40
rows, t_all, n_img = [], 0.0, 0
for seed in range(s0, s1):
    try:
        scene = ev.sim.random_scene(seed)
    except ev.InvalidInputError:
        continue
    r = scene.render_depth()
    depth = ev.sim.apply_range_noise(r.depth_mm, 513.5, np.random.default_rng(seed))
    cfg = ev.Config()
    cfg.match.min_protrusion_mm = 5.0
    t0 = time.perf_counter()
    res = ev.identify(depth, scene.camera, config=cfg, labels=r.labels)
    t_all += time.perf_counter() - t0
    n_img += 1
    for k, g in enumerate(scene.ground_truth(r)):
        info = g["info"]
        if info["exposed_ratio"] < 0.2 or info["px_count_visib"] < 500:
            continue
        ax = np.asarray(info["axis"])
        row = dict(seed=seed, k=k, obj=g["obj_id"], exp=info["exposed_ratio"],
                   theta=math.degrees(math.asin(min(1.0, abs(ax[2])))), det=None)
        d = [x for x in res.detections if x.segment_label == k + 1]
        if d:
            d = d[0]
            C = np.asarray(d.covariance)
            e = np.asarray(d.position_mm) - info["position_mm"]
            if not d.observable.axial:
                a = np.asarray(d.axis)
                e = e - a * np.clip(e @ a, d.axial_min_mm, d.axial_max_mm)
            e1, e2 = ev._core.axis_tangent_basis(np.asarray(d.axis))
            t = ax * np.sign(np.dot(ax, d.axis))
            v = np.concatenate([e, [t @ e1, t @ e2]])
            row.update(det=d.obj_id, conf=d.type_confidence, pos=float(np.abs(e).max()),
                       ang=math.degrees(math.acos(min(1.0, abs(float(np.dot(d.axis, ax)))))),
                       nose_ok=bool(np.dot(d.axis, ax) > 0), axial=d.observable.axial,
                       nose_obs=d.observable.nose_sign, nees5=float(v @ np.linalg.solve(C, v)))
        rows.append(row)
ok = [r for r in rows if r["det"] is not None]
print(f"scenes {n_img}, objects {len(rows)}, detected {len(ok)}, type accuracy "
      f"{np.mean([r['det'] == r['obj'] for r in rows]):.3f}, inside 95 % (5 dof) "
      f"{np.mean([r['nees5'] <= chi2.ppf(0.95, 5) for r in ok]):.3f}, identify {1e3 * t_all / max(1, n_img):.1f} ms/image")
for r in rows:
    if r["det"] is None or r["det"] != r["obj"] or r["nees5"] > chi2.ppf(0.95, 5):
        print({k: (round(v, 2) if isinstance(v, float) else v) for k, v in r.items()})
