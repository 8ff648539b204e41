"""Paper axis method (paper Section 4.4, issue 6 deliverable 2) on simulator scenes.

The method is faithful to the paper, so the test checks the paper's qualitative behaviour against
ground truth: accurate when the object lies horizontally and is well exposed (conditions 1, 2, 7,
8), clearly worse when inclined (3-5: the inertial axis of a one-sided surface is biased, DESIGN.md
"What the research found"), and "no axis" for the upright, 20 % exposed object (6).

Two range inputs:
- the exact simulator range (z-depth of the renderer): here the paper's behaviour reproduces;
- the stereo-like range noise model (`ev.sim.apply_range_noise`, sigma(z) ~ 2 mm at 650 mm,
  correlated over 7 px, 1 mm gradation): a free 5-parameter conic on the +-60 deg arc that the
  paper's selection circle keeps cannot cope, some slices give wild ellipses whose centres
  dominate the PCA, and the method fails even on lying objects. That is measured and asserted
  as a degradation, and the table is printed (pytest -s).
"""
from __future__ import annotations

import numpy as np
import pytest

import excavision as ev

SEEDS_EXACT = (0, 1, 2, 3)
SEEDS_NOISY = (0, 1)
TYPES = ("shell-75", "shell-90")
HORIZONTAL = (1, 2, 7, 8)
INCLINED = (3, 4, 5)


def _world_points(scene, labels, depth, k):
    """Back-project the valid pixels of object k (label k + 1) to world points, vectorised."""
    cam = scene.camera
    v, u = np.nonzero((labels == k + 1) & np.isfinite(depth))
    z = depth[v, u].astype(np.float64)
    K = np.asarray(cam.K)
    pc = np.stack([(u - K[0, 2]) * z / K[0, 0], (v - K[1, 2]) * z / K[1, 1], z], axis=1)
    R, t = np.asarray(cam.R_w2c), np.asarray(cam.t_w2c)
    return (pc - t) @ R  # R^T (x_cam - t)


def _angle_deg(a, b):
    return float(np.degrees(np.arccos(min(1.0, abs(float(np.dot(a, b)) / np.linalg.norm(a) / np.linalg.norm(b))))))


def _run(noisy: bool, seeds):
    """{condition: {"err": [...], "inertial": [...], "none": n, "count": n}} over both types."""
    table = {}
    for cond in range(1, 10):
        row = {"err": [], "inertial": [], "none": 0, "count": 0}
        for typ in TYPES:
            for seed in seeds:
                scene = ev.sim.paper_scene(cond, typ, seed)
                r = scene.render_depth()
                depth = r.depth_mm
                if noisy:
                    depth = ev.sim.apply_range_noise(r.depth_mm, 513.5, np.random.default_rng([seed, cond]))
                gt = scene.ground_truth(r)
                # Condition 9: only the upper, inclined object is the one under test.
                objects = (0,) if cond == 9 else range(len(gt))
                for k in objects:
                    pts = _world_points(scene, r.labels, depth, k)
                    radius = scene.objects[k].model.calibre_mm / 2.0
                    res = ev.paper_axis(pts, np.asarray(scene.camera.center_world), radius)
                    truth = np.asarray(gt[k]["info"]["axis"])
                    row["count"] += 1
                    row["inertial"].append(_angle_deg(res.inertial_direction, truth))
                    if res.found:
                        assert np.isfinite(res.direction).all() and abs(np.linalg.norm(res.direction) - 1) < 1e-9
                        row["err"].append(_angle_deg(res.direction, truth))
                    else:
                        assert res.reason.startswith("no axis"), res.reason
                        assert res.num_slices_used < 2
                        row["none"] += 1
        table[cond] = row
    return table


def _print(table, title):
    print(f"\n{title}")
    print("cond  n  no-axis  paper median/mean/max (deg)   inertial mean (deg)")
    for cond, row in table.items():
        e = np.asarray(row["err"])
        stats = f"{np.median(e):6.2f} {e.mean():6.2f} {e.max():6.2f}" if e.size else "     -      -      -"
        print(f"{cond:4d} {row['count']:2d} {row['none']:8d}  {stats}            {np.mean(row['inertial']):6.2f}")


def _pooled(table, conds):
    return np.concatenate([np.asarray(table[c]["err"], dtype=float) for c in conds])


@pytest.fixture(scope="module")
def exact_table():
    t = _run(noisy=False, seeds=SEEDS_EXACT)
    _print(t, "paper axis vs truth, exact simulator range (both types, seeds 0-3)")
    return t


@pytest.fixture(scope="module")
def noisy_table():
    t = _run(noisy=True, seeds=SEEDS_NOISY)
    _print(t, "paper axis vs truth, stereo-like range noise (both types, seeds 0-1)")
    return t


def test_paper_axis_accurate_when_lying_and_exposed(exact_table):
    for cond in (1, 7, 8):
        e = np.asarray(exact_table[cond]["err"])
        assert exact_table[cond]["none"] == 0
        assert np.median(e) <= 2.0, (cond, e)
    horizontal = _pooled(exact_table, HORIZONTAL)
    assert horizontal.size == sum(exact_table[c]["count"] for c in HORIZONTAL)  # always an axis
    assert np.median(horizontal) <= 2.0


def test_paper_axis_degrades_when_inclined(exact_table):
    horizontal = _pooled(exact_table, HORIZONTAL)
    inclined = _pooled(exact_table, INCLINED)
    # The paper's failure on inclined objects: mean error at least 3x the horizontal one.
    assert inclined.mean() >= 3.0 * horizontal.mean(), (inclined.mean(), horizontal.mean())
    assert inclined.max() >= 10.0
    # Its cause, the inertial axis of the one-sided surface: biased 7-17 deg when inclined.
    inertial_inclined = np.concatenate([exact_table[c]["inertial"] for c in INCLINED])
    assert inertial_inclined.mean() >= 7.0
    inertial_horizontal = np.concatenate([exact_table[c]["inertial"] for c in HORIZONTAL])
    assert inertial_horizontal.mean() < 0.5 * inertial_inclined.mean()


def test_paper_axis_no_axis_when_upright(exact_table):
    # Condition 6 (upright, 20 % exposed): the slices across the short stub are not ellipses or
    # too few: the paper's "no axis".
    row = exact_table[6]
    assert row["none"] >= row["count"] // 2, row


def test_paper_axis_collapses_under_stereo_noise(exact_table, noisy_table):
    # Range noise of a stereo-like sensor: the free conic on the selected arc is far less precise
    # than a known-radius circle (DESIGN.md), so even lying objects lose their axis accuracy.
    exact_h = _pooled(exact_table, HORIZONTAL)
    noisy_h = _pooled(noisy_table, HORIZONTAL)
    assert np.median(noisy_h) >= 2.0 * max(np.median(exact_h), 0.5), (np.median(noisy_h), np.median(exact_h))


def test_paper_axis_python_api_and_errors():
    scene = ev.sim.paper_scene(1, "shell-90", 5)
    r = scene.render_depth()
    pts = _world_points(scene, r.labels, r.depth_mm, 0)
    centre = np.asarray(scene.camera.center_world)
    cfg = ev.Config()
    cfg.axis.slice_step_mm = 12.0
    res = ev.paper_axis(pts, centre, 45.0, config=cfg)
    assert isinstance(res, ev.PaperAxisResult) and res.found
    steps = np.diff([s.position_mm for s in res.slices])
    assert np.allclose(steps, 12.0)
    res_section = ev.paper_axis(pts, centre, 45.0, config=cfg.axis)
    assert np.allclose(res_section.direction, res.direction)
    used = [s for s in res.slices if s.status == "ellipse"]
    assert len(used) == res.num_slices_used and all(s.is_ellipse and s.conic_type == "ellipse" for s in used)
    assert all(np.isfinite(s.center_world).all() and np.isfinite(s.semi_axes).all() for s in used)
    truth = np.asarray(scene.ground_truth(r)[0]["info"]["axis"])
    assert _angle_deg(res.direction, truth) <= 2.0
    with pytest.raises(ev.InvalidInputError):
        ev.paper_axis(np.zeros((0, 3)), centre, 45.0)
    with pytest.raises(ev.InvalidInputError):
        ev.paper_axis(pts[:, :2], centre, 45.0)
    with pytest.raises(ev.InvalidInputError):
        ev.paper_axis(pts, centre[:2], 45.0)
    with pytest.raises(ev.InvalidInputError):
        ev.paper_axis(pts, centre, -1.0)
    bad = pts.copy()
    bad[0, 0] = np.nan
    with pytest.raises(ev.InvalidInputError):
        ev.paper_axis(bad, centre, 45.0)
    with pytest.raises(ev.InvalidInputError):
        ev.paper_axis(pts, centre, 45.0, config={"slice_step_mm": 8.0})
    flat = np.stack(np.meshgrid(np.arange(-100.0, 100.0), np.arange(-10.0, 10.0)), -1).reshape(-1, 2)
    none = ev.paper_axis(np.column_stack([flat, np.zeros(len(flat))]), centre, 45.0)
    assert not none.found and none.reason.startswith("no axis") and not np.isfinite(none.direction).any()
