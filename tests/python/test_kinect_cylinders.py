"""Real range data (issue 6): the mOSD Kinect clouds of cylindrical objects on a table
(`../shared/data/pcl/learn33.pcd`, `learn40.pcd`). Free-radius cylinder fits of the labelled
objects; the cans stand on the table, so their axes must be parallel to the table's normal,
an independent oracle (a plane fitted to the table's labelled points)."""
from __future__ import annotations

import numpy as np
import pytest

import excavision as ev


def _table_normal(points: np.ndarray) -> np.ndarray:
    c = points - points.mean(axis=0)
    return np.linalg.svd(c, full_matrices=False)[2][-1]


# The cans of each cloud (mOSD object j = label // 10), identified by looking at the clouds; every
# one must be found as an upright can-sized cylinder. The other objects are boxes or partial views.
CANS = {"learn33": (5, 6), "learn40": (3,)}


@pytest.mark.parametrize("name", ["learn33", "learn40"])
def test_cans_stand_upright_on_the_table(shared_data, name):
    cloud = ev.io.read_cloud(shared_data / "pcl" / f"{name}.pcd")
    labels = cloud.labels
    table = cloud.points_mm[(labels >= 1) & (labels <= 9)]
    normal = _table_normal(table[:: max(1, len(table) // 20000)])
    report = []
    cans = 0
    for obj in np.unique(labels[labels >= 20] // 10):
        pts = cloud.points_mm[(labels >= 20) & (labels // 10 == obj)]
        if len(pts) < 500:
            continue
        cyl = ev.fit_cylinder(pts, inlier_mm=3.0)
        frac = len(cyl.inliers) / len(pts)
        tilt = np.degrees(np.arccos(min(1.0, abs(float(cyl.axis @ normal)))))
        report.append((int(obj), len(pts), round(cyl.radius, 1), round(cyl.rms, 2), round(frac, 2), round(tilt, 1)))
        if int(obj) in CANS[name]:
            cans += 1
            assert 30 < cyl.radius < 45 and frac >= 0.65, report[-1]  # a can-sized cylinder the fit explains
            assert tilt < 3.0, report[-1]           # upright: axis along the table normal
            assert cyl.rms < 2.0, report[-1]        # Kinect noise at ~1 m
    print(name, "(object, points, radius mm, rms mm, inlier fraction, tilt to table normal deg):", report)
    assert cans == len(CANS[name]), report
