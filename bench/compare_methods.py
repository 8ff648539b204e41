"""Robust vs paper method on the paper preset (issue 6): world position error of the model
centre (max |x|, |y|, |z| in mm) and axis angle error (deg) per condition, both types, seeds 0-1,
true segmentation (the segmentation stage is measured on its own), with and without the
stereo-like range noise.   python bench/compare_methods.py"""
import math

import numpy as np

import excavision as ev

rows = {}
for cond in range(1, 10):
    for model in ("shell-75", "shell-90"):
        for seed in (0, 1):
            scene = ev.sim.paper_scene(cond, model, seed=seed)
            r = scene.render_depth()
            noisy = ev.sim.apply_range_noise(r.depth_mm, 513.5, np.random.default_rng(seed))
            truth = scene.ground_truth(r)
            for label, depth, method in (("robust/noisy", noisy, "robust"), ("paper/noisy", noisy, "paper"),
                                         ("paper/exact", r.depth_mm, "paper")):
                cfg = ev.Config()
                cfg.axis.method = method
                cfg.match.min_protrusion_mm = 5.0
                res = ev.identify(depth, scene.camera, config=cfg, labels=r.labels)
                for k, g in enumerate(truth):
                    info = g["info"]
                    d = [x for x in res.detections if x.segment_label == k + 1]
                    key = (cond, label)
                    rows.setdefault(key, {"pos": [], "ang": [], "none": 0, "type": []})
                    if not d:
                        rows[key]["none"] += 1
                        continue
                    d = d[0]
                    rows[key]["pos"].append(np.abs(np.asarray(d.position_mm) - info["position_mm"]).max())
                    rows[key]["ang"].append(math.degrees(math.acos(min(1.0, abs(float(np.dot(d.axis, info["axis"])))))))
                    rows[key]["type"].append(d.obj_id == g["obj_id"])
print("cond | method       | n  | no result | median/max pos err (mm) | median/max angle (deg) | type ok")
for (cond, label), v in sorted(rows.items()):
    n = len(v["pos"]) + v["none"]
    if v["pos"]:
        print(f"{cond:4d} | {label:12s} | {n:2d} | {v['none']:9d} | {np.median(v['pos']):7.1f} / {np.max(v['pos']):7.1f}"
              f"       | {np.median(v['ang']):6.2f} / {np.max(v['ang']):6.2f}      | {np.mean(v['type']):.2f}")
    else:
        print(f"{cond:4d} | {label:12s} | {n:2d} | {v['none']:9d} |   -                     |   -")
