"""Type identification and covariance calibration (issue 6) over random simulator scenes:
true segmentation, stereo-like range noise; objects with >= 20 % exposure. Prints the type
accuracy and the NEES of the world position (3 dof) and of position+axis (5 dof) with the
fraction inside the 95 % ellipsoid.   python bench/calibration.py [N_SCENES] [SECTION.FIELD=VALUE ...]
(the config changes as _config_set.apply_sets, e.g. match.gls_max_px=4000)."""
import sys

import numpy as np
from scipy.stats import chi2

from _calib import records

n_scenes = int(sys.argv[1]) if len(sys.argv) > 1 else 60
type_ok, nees3, nees5 = [], [], []
for rec in records(0, n_scenes, sets=sys.argv[2:]):
    if rec.det is None:
        type_ok.append(False)
        continue
    type_ok.append(rec.det.obj_id == rec.truth["obj_id"])
    C = np.asarray(rec.det.covariance)
    nees3.append(float(rec.e_pos @ np.linalg.solve(C[:3, :3], rec.e_pos)))
    nees5.append(rec.nees5)
n3, n5 = np.array(nees3), np.array(nees5)
print(f"objects {len(type_ok)}, type accuracy {np.mean(type_ok):.3f}")
print(f"NEES position: mean {n3.mean():.2f} (3 ideal), median {np.median(n3):.2f}, inside 95 %: {np.mean(n3 <= chi2.ppf(0.95, 3)):.3f}")
print(f"NEES pos+axis: mean {n5.mean():.2f} (5 ideal), median {np.median(n5):.2f}, inside 95 %: {np.mean(n5 <= chi2.ppf(0.95, 5)):.3f}")
