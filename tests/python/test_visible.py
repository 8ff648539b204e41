"""Visible pixels of the fitted bodies (`Result.object_labels`, `_core.visible_labels`): the body
rendered back, cut by the soil around its segment and by nearer surfaces (issues 4 and 6).

Oracles: the simulator's exact ray caster for the rendered depth, and the simulator's true
visible mask for the labels."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

import excavision as ev
from excavision import _core
from excavision.types import Pose

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_segment_sim import _scene  # noqa: E402

CAT = ev.Catalog.builtin()


def _model(obj_id):
    return next(m for m in CAT.models if m.id == obj_id)


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max(1, (a | b).sum()))


def _best_iou(truth_mask: np.ndarray, labels: np.ndarray) -> float:
    ks = [k for k in np.unique(labels[truth_mask]) if k > 0]
    return max([_iou(truth_mask, labels == k) for k in ks] or [0.0])


def test_model_depth_matches_the_simulator_renderer():
    scene, render, depth = _scene(3, "shell-90", 0)
    cam = scene.camera
    res = ev.identify(depth, cam, CAT, ev.Config())
    assert len(res.detections) == 1
    d = res.detections[0]
    labels, zm = _core.visible_labels(depth, cam, res.labels, res.detections, CAT.models)
    Rw, tw = np.asarray(cam.R_w2c), np.asarray(cam.t_w2c).reshape(3)
    R = Rw.T @ np.asarray(d.pose_m2c.R)
    t = Rw.T @ (np.asarray(d.pose_m2c.t).reshape(3) - tw)
    oracle = _core.sim.render(cam, None, [_model(d.obj_id)], [Pose(R, t)], False)["depth_mm"]
    hit = np.isfinite(zm)
    assert hit.sum() > 3000
    assert np.isfinite(oracle[hit]).all()
    np.testing.assert_allclose(zm[hit], oracle[hit], atol=1e-3)
    # Where our renderer reports nothing near the segment the oracle sees no body either, except
    # beyond the 20 px band that is never cast.
    assert (labels > 0).sum() <= hit.sum()


def test_exact_depth_gives_the_true_visible_mask():
    """Noise-free depth, true segmentation: the labels are the simulator's visible mask."""
    for cond, model in ((1, "shell-75"), (2, "shell-90"), (4, "shell-75")):
        scene = ev.sim.paper_scene(cond, model, 0)
        render = scene.render_depth()
        res = ev.identify(render.depth_mm, scene.camera, CAT, ev.Config(), labels=render.labels)
        assert len(res.detections) == 1, (cond, res.notes)
        truth = render.labels == 1
        iou = _best_iou(truth, res.object_labels)
        assert iou > 0.97, (cond, model, iou)
        # Height alone misses the soil-line band of a partly buried shell; the model does not.
        assert (res.object_labels > 0).sum() > 0.97 * truth.sum()


@pytest.mark.parametrize("cond", [1, 2, 3, 4, 5, 7, 8])
def test_object_labels_reach_iou_09_on_noisy_paper_scenes(cond):
    """Issue 4's IoU >= 0.9 against the true visible mask, for every object with >= 20 %
    exposure, with the simulator's stereo-like range noise and our own segmentation. The
    segmentation alone gives 0.83-0.89 on conditions 2-4 (tests/python/test_segment_sim.py)."""
    for model in ("shell-75", "shell-90"):
        scene, render, depth = _scene(cond, model, 0)
        res = ev.identify(depth, scene.camera, CAT, ev.Config())
        gt = scene.ground_truth(render)
        for k, g in enumerate(gt, start=1):
            if g["info"]["exposed_ratio"] < 0.2:
                continue
            iou = _best_iou(render.labels == k, res.object_labels)
            assert iou >= 0.9, (cond, model, k, iou)
        # one label per detection, and labels only where a detection is
        assert res.object_labels.max() == len(res.detections)


def test_neighbours_keep_their_own_pixels():
    scene, render, depth = _scene(8, "shell-75", 1)
    res = ev.identify(depth, scene.camera, CAT, ev.Config())
    assert len(res.detections) == 2
    for k in (1, 2):
        truth = render.labels == k
        ks, counts = np.unique(res.object_labels[truth], return_counts=True)
        counts = dict(zip(ks.tolist(), counts.tolist()))
        best = max((c, lab) for lab, c in counts.items() if lab > 0)[1]
        others = sum(c for lab, c in counts.items() if lab not in (0, best))
        assert others < 0.01 * truth.sum()


def test_bad_input():
    scene, render, depth = _scene(1, "shell-75", 0)
    res = ev.identify(depth, scene.camera, CAT, ev.Config())
    d = res.detections[0]
    with pytest.raises(ev.InvalidInputError, match="not in the catalog"):
        _core.visible_labels(depth, scene.camera, res.labels, res.detections, [_model(2)] if d.obj_id == 1 else [_model(1)])
    with pytest.raises(ev.InvalidInputError, match="shape"):
        _core.visible_labels(depth, scene.camera, res.labels[:10], res.detections, CAT.models)
    with pytest.raises(ev.InvalidInputError, match="integer"):
        _core.visible_labels(depth, scene.camera, res.labels.astype(np.float32), res.detections, CAT.models)
    empty, zm = _core.visible_labels(depth, scene.camera, res.labels, [], CAT.models)
    assert empty.max() == 0 and np.isnan(zm).all()


def _merged_pair(neighbour: str, distance_mm: float, exposed: float):
    """A 90 mm shell and a touching neighbour, exact depth, both in one segment: the scene, its
    render, and identify without and with match.refit_residual."""
    sc = ev.sim.Scene()
    a = sc.add_object("shell-90", 0, 0, phi=0.3, exposed_ratio=0.9)
    sc.add_neighbour(a, neighbour, distance_mm=distance_mm, exposed_ratio=exposed)
    r = sc.render_depth()
    merged = (r.labels > 0).astype(np.int32)
    cfg = ev.Config()
    cfg.match.refit_residual = False
    without = ev.identify(r.depth_mm, sc.camera, CAT, cfg, labels=merged)
    return sc, r, without, ev.identify(r.depth_mm, sc.camera, CAT, ev.Config(), labels=merged)


def test_second_fit_explains_the_rest_of_a_merged_segment():
    """One segment over two touching shells (a segmentation that merged them): the first fit
    explains the larger shell; match.refit_residual fits what it leaves and finds the other."""
    sc, r, single, res = _merged_pair("shell-75", 88, 0.8)
    assert [d.name for d in single.detections] == ["shell-90"]
    assert sorted(d.name for d in res.detections) == ["shell-75", "shell-90"]
    gt = sc.ground_truth(r)
    for k, g in enumerate(gt, start=1):
        d = next(d for d in res.detections if d.obj_id == g["obj_id"])
        assert np.abs(np.asarray(d.position_mm) - np.asarray(g["info"]["position_mm"])).max() < 3.0
        # segment_label names the detection's pixels: all of them for the second fit, the first
        # fit's segment without the part the second explains (its `pixels` is what it was fitted to)
        n = (res.labels == d.segment_label).sum()
        assert n == d.pixels if d.name == "shell-75" else 0.55 * d.pixels < n < 0.75 * d.pixels
        assert _best_iou(r.labels == k, res.object_labels) > 0.95
    assert set(np.unique(res.labels)) == {0, 1, 2}


def _strip_and_bump(height_mm: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Depth of a plane 700 mm away with a 250 mm long strip of a buried 75 mm cylinder and a
    round soil lump (radius 18 mm), both `height_mm` proud, 1.36 mm per pixel, 0.5 mm noise."""
    rng = np.random.default_rng(seed)
    v, u = np.mgrid[0:480, 0:640].astype(float)
    x, y = (u - 320) * 1.36, (v - 240) * 1.36
    R = 37.5
    d = np.abs(y - 60.0)
    strip = np.where((np.abs(x) < 125) & (d < R), np.sqrt(np.maximum(R * R - d * d, 0)) - (R - height_mm), 0)
    strip = np.maximum(strip, 0)
    r = np.hypot(x - 0, y + 120)
    bump = height_mm * np.exp(-0.5 * (r / 9.0) ** 2)  # 2 sigma = 18 mm
    depth = (700.0 - np.maximum(strip, bump) + rng.normal(0, 0.5, u.shape)).astype(np.float32)
    return depth, strip > 0.5, bump > 0.5


def test_segmentation_keeps_a_low_shell_strip_and_drops_a_lump_of_the_same_height():
    depth, strip, bump = _strip_and_bump(12.5)
    labels = ev.segment(depth, ev.Config())
    ks = [k for k in np.unique(labels[strip]) if k > 0]
    assert len(ks) == 1 and _iou(strip, labels == ks[0]) > 0.6
    assert (labels[bump] > 0).mean() < 0.05
    cfg = ev.Config()
    cfg.segment.min_elongated_height_mm = 0.0  # the exception off: only min_object_height_mm
    assert (ev.segment(depth, cfg)[strip] > 0).mean() < 0.05


def test_barely_proud_shell_is_fitted_with_slide_and_nose_unobservable():
    """Condition 2 (70 % buried, top 13.6 mm above the soil), exact depth: the protrusion is
    below match.min_protrusion_mm; being elongated, it is fitted, but its slide and nose
    direction are not claimed, and the truth lies in the reported interval."""
    scene = ev.sim.paper_scene(2, "shell-75", 0)
    render = scene.render_depth()
    res = ev.identify(render.depth_mm, scene.camera, CAT, ev.Config(), labels=render.labels)
    assert len(res.detections) == 1, res.notes
    d = res.detections[0]
    assert any("shell-shaped" in n for n in res.notes)
    assert not d.observable.axial and not d.observable.nose_sign
    g = scene.ground_truth(render)[0]["info"]
    e = np.asarray(g["position_mm"]) - np.asarray(d.position_mm)
    a = np.asarray(d.axis)
    along = float(e @ a)
    assert d.axial_min_mm <= along <= d.axial_max_mm
    assert np.linalg.norm(e - along * a) < 3.0  # across the axis it is accurate
    own = [c for c in d.candidates if c.obj_id == d.obj_id]
    runner = [c for c in d.candidates if c.obj_id == d.runner_up_obj_id]
    assert len(own) == 6 and len(runner) == 6 and len(d.candidates) == 12  # both types, 3 slides x 2 noses
    assert abs(sum(c.weight for c in d.candidates) - 1) < 1e-9
    assert abs(sum(c.weight for c in own) - d.type_confidence) < 1e-9
    assert d.type_confidence <= 0.7 and d.runner_up_confidence >= 0.3 - 1e-12
    cfg = ev.Config()
    cfg.match.min_elongated_protrusion_mm = 0.0
    res = ev.identify(render.depth_mm, scene.camera, CAT, cfg, labels=render.labels)
    assert not res.detections and "stands only" in res.notes[0]


def test_two_equal_shells_in_one_segment_are_both_found():
    """One segment over two touching 90 mm shells of equal size: the first fit explains only
    half of it (below match.min_explained), so alone it is rejected; the second fit of the rest
    finds the other shell, and together they explain the segment."""
    sc, r, alone, res = _merged_pair("shell-90", 100, 0.9)
    assert not alone.detections and "explains" in alone.notes[0]
    assert [d.name for d in res.detections] == ["shell-90", "shell-90"]
    for k, g in enumerate(sc.ground_truth(r), start=1):
        p = np.asarray(g["info"]["position_mm"])
        err = min(np.abs(np.asarray(d.position_mm) - p).max() for d in res.detections)
        assert err < 3.0, err
        assert _best_iou(r.labels == k, res.object_labels) > 0.95


@pytest.mark.parametrize("big", [2**31 - 1, 10**9])
def test_label_ids_are_ids_not_counts(big):
    """Labels up to int32's maximum (ids from another program) are fitted without per-label
    tables of that size, and every id comes back as given; a part relabelled by the second fit
    gets an unused id."""
    sc, r, _, res_small = _merged_pair("shell-75", 88, 0.8)
    merged = np.where(r.labels > 0, big, 0).astype(np.int32)
    res = ev.identify(r.depth_mm, sc.camera, CAT, ev.Config(), labels=merged)
    assert sorted(d.name for d in res.detections) == sorted(d.name for d in res_small.detections)
    first = next(d for d in res.detections if d.name == "shell-90")
    second = next(d for d in res.detections if d.name == "shell-75")
    assert first.segment_label == big and second.segment_label not in (0, big)
    assert set(np.unique(res.labels)) == {0, big, second.segment_label}
    assert (res.labels == second.segment_label).sum() == second.pixels
    for a, b in zip(sorted(res.detections, key=lambda d: d.name), sorted(res_small.detections, key=lambda d: d.name)):
        np.testing.assert_allclose(a.position_mm, b.position_mm, atol=1e-9)
    with pytest.raises(ev.InvalidInputError, match=">= 0"):
        ev.identify(r.depth_mm, sc.camera, CAT, ev.Config(), labels=np.where(r.labels > 0, -big, 0).astype(np.int32))


def _lower_shell(model, seed):
    """Paper condition 9 (noisy depth, our segmentation): the identify result and the lying lower
    shell of the stack (the truth, its index and its detection, the one nearest its centre)."""
    scene, render, depth = _scene(9, model, seed)
    gt = scene.ground_truth(render)
    k = next(i for i, g in enumerate(gt) if abs(g["info"]["theta_deg"]) < 1.0)
    res = ev.identify(depth, scene.camera, CAT, ev.Config())
    p = np.asarray(gt[k]["info"]["position_mm"])
    d = min(res.detections, key=lambda d: np.linalg.norm(np.asarray(d.position_mm).ravel() - p))
    return scene, render, depth, gt[k], k + 1, res, d


def test_a_low_strips_slide_is_placed_by_the_window_counted_finely():
    """Paper condition 9, 75 mm, seed 1: the stack's lower shell lies level and stands 8.7 mm out
    of the soil (11 mm with the noise), a low strip whose ends and nose are in the soil's noise;
    its slide and nose are reported not observable. What places them is the window's free space,
    and on the slide's 1,200-point sample of it (one point standing for ~16) the fit came out
    nose-flipped and 66 mm off, so its object pixels reached IoU 0.860. The window counted 4x as
    finely on a low strip gives 2.0 mm and IoU 0.930."""
    scene, render, depth, g, k, res, d = _lower_shell("shell-75", 1)
    assert any("shell-shaped" in n for n in res.notes) and not d.observable.axial
    p, a = np.asarray(g["info"]["position_mm"]), np.asarray(g["info"]["axis"])
    assert np.linalg.norm(np.asarray(d.position_mm).ravel() - p) < 5.0, d.position_mm
    assert float(np.dot(np.asarray(d.axis).ravel(), a)) > 0.99  # the nose towards the truth's
    assert _best_iou(render.labels == k, res.object_labels) >= 0.9


def test_the_pieces_of_a_shell_cut_by_an_occluder_are_fitted_as_one():
    """Paper condition 9, 90 mm, seed 1: the upper shell's nose lies across the middle of the
    lower one, and the segmentation cuts the lower shell in two. The smaller piece (996 px) stands
    12 mm out of its surroundings and is dropped; the other piece alone gave a 75 mm shell 27 mm
    off (IoU 0.651 of the lower shell's visible mask). The piece's fit explains most of the
    dropped one (match.join_pieces), and both fitted as one segment give the 90 mm shell, whose
    visible pixels then cover both pieces: IoU 0.866 (the slide of a strip this low is not
    observable: 7.1 mm off)."""
    scene, render, depth, g, k, res, d = _lower_shell("shell-90", 1)
    truth = render.labels == k
    assert d.obj_id == g["obj_id"] == 2
    assert any("fitted again with it as one segment" in n for n in res.notes), res.notes
    assert len(res.detections) == 2
    p = np.asarray(g["info"]["position_mm"])
    assert np.linalg.norm(np.asarray(d.position_mm).ravel() - p) < 10.0, d.position_mm
    # both pieces are the detection's: its visible pixels span the truth's both sides of the occluder
    mine = res.object_labels == res.detections.index(d) + 1
    cols = np.flatnonzero(truth.any(axis=0))
    left, right = truth & (np.arange(truth.shape[1]) < cols.min() + 30), truth & (np.arange(truth.shape[1]) > cols.max() - 30)
    assert (mine & left).sum() > 0.5 * left.sum() and (mine & right).sum() > 0.5 * right.sum()
    assert _iou(truth, mine) >= 0.85
    cfg = ev.Config()
    cfg.match.join_pieces = False
    off = ev.identify(depth, scene.camera, CAT, cfg)
    assert _best_iou(truth, off.object_labels) < 0.7  # the piece alone: what the option mends
