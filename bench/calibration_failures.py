"""Per-object view of bench/calibration.py (issue 6): the same random scenes, true
segmentation, stereo-like noise, objects with >= 20 % exposure; prints the summary and every
object that is missed, typed wrong or outside the 95 % ellipsoid (5 dof), with inclination,
exposure, errors, type confidence and flags.   python bench/calibration_failures.py [FIRST] [LAST]"""
import math
import sys

import numpy as np
from scipy.stats import chi2

from _calib import records

s0 = int(sys.argv[1]) if len(sys.argv) > 1 else 0
s1 = int(sys.argv[2]) if len(sys.argv) > 2 else 40
stats: dict = {}
rows = []
for rec in records(s0, s1, stats):
    info, d = rec.truth["info"], rec.det
    ax = np.asarray(info["axis"])
    row = dict(seed=rec.seed, k=rec.k, obj=rec.truth["obj_id"], exp=info["exposed_ratio"],
               theta=math.degrees(math.asin(min(1.0, abs(ax[2])))), det=None)
    if d is not None:
        row.update(det=d.obj_id, conf=d.type_confidence, pos=float(np.abs(rec.e_pos).max()),
                   ang=math.degrees(math.acos(min(1.0, abs(float(np.dot(d.axis, ax)))))),
                   nose_ok=bool(np.dot(d.axis, ax) > 0), axial=d.observable.axial,
                   nose_obs=d.observable.nose_sign, nees5=rec.nees5)
    rows.append(row)
ok = [r for r in rows if r["det"] is not None]
n_img = stats.get("images", 0)
print(f"scenes {n_img}, objects {len(rows)}, detected {len(ok)}, type accuracy "
      f"{np.mean([r['det'] == r['obj'] for r in rows]):.3f}, inside 95 % (5 dof) "
      f"{np.mean([r['nees5'] <= chi2.ppf(0.95, 5) for r in ok]):.3f}, "
      f"identify {1e3 * stats.get('seconds', 0.0) / max(1, n_img):.1f} ms/image")
for r in rows:
    if r["det"] is None or r["det"] != r["obj"] or r["nees5"] > chi2.ppf(0.95, 5):
        print({k: (round(v, 2) if isinstance(v, float) else v) for k, v in r.items()})
