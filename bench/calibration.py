"""Type identification and covariance calibration (issue 6) over random simulator scenes:
true segmentation, stereo-like range noise; objects with >= 20 % exposure. Prints the type
accuracy and the NEES of the world position (3 dof) and of position+axis (5 dof) with the
fraction inside the 95 % ellipsoid.   python bench/calibration.py [N_SCENES]"""
import sys

import numpy as np
from scipy.stats import chi2

import excavision as ev

n_scenes = int(sys.argv[1]) if len(sys.argv) > 1 else 60
type_ok, nees3, nees5 = [], [], []
for seed in range(n_scenes):
    try:
        scene = ev.sim.random_scene(seed)
    except ev.InvalidInputError:
        continue
    r = scene.render_depth()
    depth = ev.sim.apply_range_noise(r.depth_mm, 513.5, np.random.default_rng(seed))
    cfg = ev.Config()
    cfg.match.min_protrusion_mm = 5.0
    res = ev.identify(depth, scene.camera, config=cfg, labels=r.labels)
    for k, g in enumerate(scene.ground_truth(r)):
        info = g["info"]
        if info["exposed_ratio"] < 0.2 or info["px_count_visib"] < 500:
            continue
        d = [x for x in res.detections if x.segment_label == k + 1]
        if not d:
            type_ok.append(False)
            continue
        d = d[0]
        type_ok.append(d.obj_id == g["obj_id"])
        C = np.asarray(d.covariance)
        e = np.asarray(d.position_mm) - info["position_mm"]
        if not d.observable.axial:  # the slide is reported as an interval, not a Gaussian
            a = np.asarray(d.axis)
            e = e - a * np.clip(e @ a, d.axial_min_mm, d.axial_max_mm)
        nees3.append(float(e @ np.linalg.solve(C[:3, :3], e)))
        e1, e2 = ev._core.axis_tangent_basis(np.asarray(d.axis))
        t = np.asarray(info["axis"]) * np.sign(np.dot(info["axis"], d.axis))
        ea = np.array([t @ e1, t @ e2])
        v = np.concatenate([e, ea])
        nees5.append(float(v @ np.linalg.solve(C, v)))
n3, n5 = np.array(nees3), np.array(nees5)
print(f"objects {len(type_ok)}, type accuracy {np.mean(type_ok):.3f}")
print(f"NEES position: mean {n3.mean():.2f} (3 ideal), median {np.median(n3):.2f}, inside 95 %: {np.mean(n3 <= chi2.ppf(0.95, 3)):.3f}")
print(f"NEES pos+axis: mean {n5.mean():.2f} (5 ideal), median {np.median(n5):.2f}, inside 95 %: {np.mean(n5 <= chi2.ppf(0.95, 5)):.3f}")
