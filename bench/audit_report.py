"""Confident-wrong audit (issue 6) of an `excavision identify` report against a simulated BOP dataset:
every detection is matched to the nearest true object, and listed when it claims what is false:
a wrong type at confidence > 0.9, a flipped nose with observable.nose_sign, a true centre more
than 10 mm outside the reported slide interval, or more than 15 mm off the axis line.
Each listed detection also gets the squared Mahalanobis distance of its position error under its
own reported covariance (3 dof, the slide within the interval removed); "beyond its covariance"
counts those above 14.2 (chi2(3) 99.7 %): a listed error inside it was reported as possible.

    .venv/bin/python bench/audit_report.py DATASET REPORT.json
"""
import json, sys, numpy as np
ds, rep = sys.argv[1], sys.argv[2]
r = json.load(open(rep))
bad = []; n = 0
for im in r['images']:
    sd = f"{ds}/test/{im['scene_id']:06d}"
    info = json.load(open(sd + '/scene_gt_info.json'))[str(im['im_id'])]
    gt = json.load(open(sd + '/scene_gt.json'))[str(im['im_id'])]
    for d in im['detections']:
        n += 1
        p = np.array(d['position_mm']); a = np.array(d['axis'])
        j = int(np.argmin([np.linalg.norm(np.array(g['position_mm']) - p) for g in info]))
        g = info[j]; tp = np.array(g['position_mm']); ta = np.array(g['axis'])
        e = tp - p; along = e @ a; across = np.linalg.norm(e - along * a)
        why = []
        if gt[j]['obj_id'] != d['obj_id'] and d['type_confidence'] > 0.9: why.append(f"type {d['obj_id']}!={gt[j]['obj_id']} @ {d['type_confidence']:.2f}")
        if d['observable']['nose_sign'] and ta @ a < 0: why.append("nose flipped, claimed observable")
        lo, hi = d['axial_interval_mm']
        if not (lo - 10 <= along <= hi + 10): why.append(f"slide {along:.0f} mm outside [{lo:.0f}, {hi:.0f}]")
        if across > 15: why.append(f"across {across:.0f} mm")
        if why:
            ep = -e  # reported minus true
            if not d['observable']['axial']:
                ep = ep - a * np.clip(ep @ a, lo, hi)
            C = np.array(d['covariance'])[:3, :3]
            m2 = float(ep @ np.linalg.solve(C, ep))
            bad.append((im['scene_id'], im['im_id'], d['obj_id'], why, f"d2 {m2:.1f}"))
beyond = sum(float(b[-1].split()[1]) > 14.2 for b in bad)
print(f"{rep}: {n} detections, {len(bad)} confident-wrong, {beyond} of them beyond their covariance")
for b in bad: print("  ", b)
