"""Trinocular / binocular SAD stereo against ground truth and an independent oracle (cv2.StereoBM):
shared Middlebury pairs, analytic trinocular renders, sub-pixel statistics, rectification of a
real OpenCV calibration, bad input."""
from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from scipy import ndimage

import excavision as ev
from excavision import _core
from _stereo_scenes import occluded, paper_trinocular, render, sim_accuracy, sim_paper_scenes

# Middlebury 2014 motorcycle calibration (scikit-image's docstring).
MOTO_F, MOTO_B, MOTO_DOFFS = 994.978, 193.001, 31.086


def _read_gray(path):
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    assert img is not None, path
    return img


def _stereobm(left, right, nd, block):
    cv2.setNumThreads(1)
    d = cv2.StereoBM_create(numDisparities=nd, blockSize=block).compute(left, right).astype(np.float32) / 16.0
    d[d < 0] = np.nan  # StereoBM marks invalid with (minDisparity - 1) * 16
    return d


def _bad_rate(disp, gt, mask, thr=2.0):
    valid = mask & np.isfinite(disp)
    return int(valid.sum()), float((np.abs(disp - gt)[valid] > thr).mean())


@pytest.fixture(scope="module")
def cones(shared_data):
    root = shared_data / "middlebury" / "cones"
    gt = cv2.imread(str(root / "disp_left.tif"), cv2.IMREAD_UNCHANGED).astype(np.float32)
    nonocc = _read_gray(root / "occlusion.png") == 255
    return _read_gray(root / "left.png"), _read_gray(root / "right.png"), gt, nonocc & (gt > 0)


@pytest.fixture(scope="module")
def motorcycle(shared_data):
    root = shared_data / "middlebury" / "motorcycle"
    gt = np.load(root / "motorcycle_disp.npz")["arr_0"].astype(np.float32)
    return (_read_gray(root / "motorcycle_left.png"), _read_gray(root / "motorcycle_right.png"), gt,
            np.isfinite(gt))  # inf = unknown


# ------------------------------------------------------------------ binocular vs StereoBM
@pytest.mark.parametrize("name", ["cones", "motorcycle"])
def test_binocular_beats_stereobm_on_middlebury(name, request):
    left, right, gt, mask = request.getfixturevalue(name)
    nd, block = 64, 15
    ours = ev.stereo.match_pair(left, right, 0, nd, block_size=block)
    assert ours.dtype == np.float32 and ours.shape == left.shape
    n_bm, bad_bm = _bad_rate(_stereobm(left, right, nd, block), gt, mask)
    n_ours, bad_ours = _bad_rate(ours, gt, mask)
    assert n_ours >= n_bm, f"{name}: {n_ours} valid pixels vs StereoBM {n_bm}"
    assert bad_ours <= bad_bm, f"{name}: bad-2.0 {bad_ours:.4f} vs StereoBM {bad_bm:.4f}"


def test_motorcycle_disparity_to_depth_matches_calibration(motorcycle):
    left, right, gt, mask = motorcycle
    d = ev.stereo.match_pair(left, right, 0, 64)
    z = ev.stereo.disparity_to_depth(d, MOTO_F, MOTO_B, MOTO_DOFFS)
    z_gt = MOTO_F * MOTO_B / (gt.astype(np.float64) + MOTO_DOFFS)
    # Closed form at one disparity, then the whole map against the ground-truth depth.
    assert ev.stereo.disparity_to_depth(np.float32([[50.0]]), MOTO_F, MOTO_B, MOTO_DOFFS)[0, 0] == pytest.approx(
        MOTO_F * MOTO_B / 81.086, rel=1e-6)
    ok = mask & np.isfinite(z)
    rel = np.abs(z[ok] - z_gt[ok]) / z_gt[ok]
    assert 1500 < np.median(z_gt[ok]) < 3500  # the scene is 1.5-3.5 m away: units are mm
    assert np.median(rel) < 0.005
    assert np.mean(rel < 0.03) > 0.9


# ------------------------------------------------------------------ trinocular renders
@pytest.fixture(scope="module")
def textured_scene():
    cams = paper_trinocular()
    images, depth, label = render(cams)
    return cams, images, depth, label


def _shell_stats(depth_est, depth, label, f=513.5, baseline=100.0):
    shell = label == 1
    valid = np.isfinite(depth_est)
    err = np.abs(depth_est - depth)
    disp_err = np.abs(f * baseline / depth_est - f * baseline / depth)
    return (float(valid[shell].mean()), float(np.median(err[shell & valid])),
            float((disp_err[shell & valid] > 1.0).mean()), float(np.median(err[~shell & valid])))


def test_trinocular_depth_on_textured_shell(textured_scene):
    cams, images, depth, label = textured_scene
    z, valid = ev.stereo.range_from_trinocular(images, cams)
    assert z.dtype == np.float32 and valid.dtype == bool and z.shape == depth.shape
    np.testing.assert_array_equal(valid, np.isfinite(z))
    cover, med, bad1, med_soil = _shell_stats(z, depth, label)
    # Paper window (15 x 15): a convex shell biases the window average by ~ +0.3 mm.
    assert cover > 0.85 and med < 0.8 and bad1 < 0.04 and med_soil < 0.5, (cover, med, bad1, med_soil)
    # A 9 x 9 window on raw intensities meets the 0.5 mm / 2 % on the shell.
    # The default range image is refined (stereo.slanted_refinement); it must not lose accuracy
    # against the plain SAD result on this smooth convex shell (measured: median 0.481 -> 0.463 mm,
    # bad-1 2.59 -> 2.55 %; 2.39 % before the rival fill: the refined result has 60 shell pixels the
    # plain one lacks, 25 of them > 1 px off, at the top limb and beside the caps, against 26 and 6
    # before it; before the refinement's neighbour-support rule 0.609 mm and 3.90 %, its planes moved
    # pixels one window half-width inside the silhouette off the shell). With min_depth_mm 330 and
    # the partial stripes (issue 7 stop 9) both got better and the bad-1 order flipped by a hair:
    # plain 0.476 mm / 2.204 %, refined 0.462 mm / 2.222 % (with 400 on the same code: plain
    # 0.481 / 2.592 %, refined 0.463 / 2.553 %), so bad-1 may exceed the plain one by 0.1 point.
    plain, _ = ev.stereo.range_from_trinocular(images, cams, ev.Config(stereo={"slanted_refinement": False}))
    _, med0, bad10, _ = _shell_stats(plain, depth, label)
    assert med <= med0 + 0.005 and bad1 <= bad10 + 0.001, (med0, med, bad10, bad1)
    cfg = ev.Config(stereo={"block_size": 9, "prefilter": "none"})
    z9, _ = ev.stereo.range_from_trinocular(images, ev.stereo.Rig.from_cameras(cams), cfg)
    cover, med, bad1, _ = _shell_stats(z9, depth, label)
    assert cover > 0.9 and med <= 0.5 and bad1 <= 0.02, (cover, med, bad1)


def test_window_correction_removes_the_convex_bias(textured_scene):
    # A SAD window returns about the window average of the disparity: on the convex shell that is
    # too far (~ +0.3 mm here). The correction (d += B d - B B d) must take that bias out against
    # the exact render and lower the median error; on the planar soil it only adds a little noise
    # (measured +0.03 mm of median error on this render, +0.01 mm on the simulator's soils).
    cams, images, depth, label = textured_scene
    shell = label == 1
    off, _ = ev.stereo.range_from_trinocular(images, cams, ev.Config(stereo={"window_correction": False}))
    on, _ = ev.stereo.range_from_trinocular(images, cams)
    assert ev.Config().stereo.window_correction
    np.testing.assert_array_equal(np.isfinite(on), np.isfinite(off))  # a correction, not a filter
    bias_off = np.nanmedian((off - depth)[shell])
    bias_on = np.nanmedian((on - depth)[shell])
    assert bias_off > 0.2 and abs(bias_on) < 0.15, (bias_off, bias_on)
    _, med_off, _, soil_off = _shell_stats(off, depth, label)
    _, med_on, bad1_on, soil_on = _shell_stats(on, depth, label)
    assert med_on < med_off - 0.03 and bad1_on < 0.04, (med_off, med_on, bad1_on)
    assert soil_on < soil_off + 0.05, (soil_off, soil_on)


def test_trinocular_helps_at_silhouettes_parallel_to_horizontal_baseline(textured_scene):
    cams, images, depth, label = textured_scene
    f = cams[0].K[0, 0]
    # Pixels within 5 mm (at their depth) of the shell's long, horizontal silhouettes.
    edge = np.abs(np.diff(label, axis=0, prepend=label[:1])) > 0
    dist_mm = ndimage.distance_transform_edt(~edge) * depth / f
    u = np.arange(label.shape[1])[None, :]
    band = (dist_mm <= 5.0) & (np.abs(u - cams[0].K[0, 2]) < 0.8 * 140 * f / 650)

    def bad(z):  # wrong by more than 1 px, or missing
        d_err = np.abs(f * 100 / z - f * 100 / depth)
        return int((band & ~(d_err <= 1.0)).sum())

    tri = bad(ev.stereo.range_from_trinocular(images, cams)[0])
    hor = bad(ev.stereo.range_from_trinocular(images[:2], cams[:2])[0])
    assert band.sum() > 1000
    assert tri <= 0.75 * hor, (tri, hor)


@pytest.fixture(scope="module")
def sim_scenes():
    return sim_paper_scenes(1, 0)  # the 18 paper scenes (9 conditions x 2 types), exact depth and labels


def test_simulator_paper_scenes_accuracy(sim_scenes):
    # Issue 7 acceptance on the simulator (pooled over the 18 scenes, against the exact render),
    # default settings (slanted refinement on). Measured (bench/stereo_sim_accuracy.py): median
    # 0.496 mm (plain Van Cittert step 0.533), bias +0.03 mm, bad-1 1.33 %
    # (goal 2 %; 2.49 % without the refinement), cover 0.952, silhouette ratio 0.773 (goal 0.5, not
    # met; the horizontal pair alone with the same settings, refinement included): trinocular
    # 10738 missing + 2445 wrong, horizontal pair 13664 + 3386. Before the refinement's rival fill
    # (holes whose plane clearly beats the surfaces on either side) 0.804, with 13097 + 2473 and
    # 15901 + 3453, bad-1 1.39 %, median 0.490 mm, cover 0.942; the bounds below catch regressions.
    # Issue 7 stop 9 (partial stripes, min_depth_mm 400 -> 330): median 0.486 mm, bias +0.04 mm,
    # bad-1 1.18 %, cover 0.9486, ratio 0.753 (8637 + 1850 against 11261 + 2658; the band is
    # 52,903 px instead of 64,452: it is restricted to where both pairs see the whole range).
    # Stop 10 (the refinement's pair mask per disparity in the stripes too): cover 0.9507, median
    # 0.4852 mm, bad-1 1.183 %, ratio 0.770 (8879 + 1845); with 400: 0.9519, 0.4870, 1.213 %, 0.783.
    r = sim_accuracy(sim_scenes, classes=True)
    assert r["median_mm"] <= 0.5 and abs(r["bias_mm"]) < 0.1, r
    assert r["cover"] > 0.945 and r["bad1"] < 0.0137, r
    assert r["sil_ratio"] < 0.79, r  # the vertical pair helps at silhouettes, if not yet by half
    assert r["tri_missing"] < 11500 and r["tri_wrong"] <= 2473, r  # filled, and not with wrong depth
    # Where only the horizontal target is occluded the vertical pair answers (measured: 1132 + 72
    # bad against the horizontal pair's 2977 + 231); where only the vertical one is, the summed
    # cost is worse than the horizontal pair alone (892 + 214 against 511 + 118: open, issue 7).
    h = r["by_class"]["horizontal"]
    assert h["tri_missing"] + h["tri_wrong"] < 0.6 * (h["hor_missing"] + h["hor_wrong"]), r["by_class"]
    assert sum(c["band"] for c in r["by_class"].values()) == r["band"], r
    # Keeping the pixels occluded in the horizontal view: fewer missing, few more wrong
    # (measured 0.773 vs 0.817; 10738 vs 11542 missing, 2445 vs 2380 wrong; before the rival fill,
    # which now recovers part of those pixels, 0.804 vs 0.876, 13097 vs 14569, 2473 vs 2387).
    # With min_depth_mm 330 (stop 9; smaller band, see above): 0.753 vs 0.789, 8637 vs 9173
    # missing, 1850 vs 1813 wrong (10487 vs 10986 bad); same code with 400: 0.773 vs 0.816,
    # 13178 vs 13919 bad. Bounds 0.03 and 400 px (were 0.04 and 500 on the larger band).
    drop = sim_accuracy(sim_scenes, ev.Config(stereo={"lr_keep_occluded": False}))
    assert r["sil_ratio"] < drop["sil_ratio"] - 0.03, (r, drop)
    assert r["tri_missing"] + r["tri_wrong"] < drop["tri_missing"] + drop["tri_wrong"] - 400, (r, drop)
    assert drop["hor_missing"] == r["hor_missing"] and drop["hor_wrong"] == r["hor_wrong"]  # one pair: unchanged
    # The smoothing of the correction must beat the plain step, without bias (same pixels).
    plain = sim_accuracy(sim_scenes, ev.Config(stereo={"window_correction_smoothing_px": 1}))
    assert plain["tri_missing"] == r["tri_missing"] and plain["shell_valid"] == r["shell_valid"]
    assert r["median_mm"] < plain["median_mm"] - 0.02 and abs(plain["bias_mm"]) < 0.1, (r, plain)


def test_occlusion_classes_match_a_step_in_closed_form():
    # A fronto-parallel near strip (disparity 30, columns 200-299, rows 100-179) over a far
    # background (disparity 22): the horizontal target hides the 8 background columns left of the
    # strip (192-199: the strip lands on them), the vertical one the 8 rows above it (92-99).
    d = np.full((240, 400), 22.0)
    d[100:180, 200:300] = 30.0
    want_h = np.zeros(d.shape, bool)
    want_h[100:180, 192:200] = True
    want_v = np.zeros(d.shape, bool)
    want_v[92:100, 200:300] = True
    np.testing.assert_array_equal(occluded(d), want_h)
    np.testing.assert_array_equal(occluded(d, vertical=True), want_v)
    d[0, 0] = np.nan  # invalid pixels hide nothing and are not reported
    assert not occluded(d)[0, 0] and occluded(d).sum() == want_h.sum()


def test_slanted_refinement_on_shell_limbs_and_silhouettes(sim_scenes):
    # Paper scenes 7 and 8 (both types, one condition), against the exact render. Without the
    # refinement (measured): bad-1 4.15 / 3.64 %, silhouette bad pixels 321 + 393 against 358 + 492
    # for the plain horizontal pair (0.84); with it: 1.02 / 0.59 %, 195 + 203 (0.47), shell cover
    # 0.964 / 0.971 -> 0.977 / 0.981, median 0.616 / 0.569 -> 0.637 / 0.555 mm. With the rival fill,
    # pooled over both: bad-1 3.85 -> 0.60 %, silhouettes 151 + 142 against 531 + 319 (0.34).
    two = sim_scenes[6:8]
    old = sim_accuracy(two, ev.Config(stereo={"slanted_refinement": False}))
    new = sim_accuracy(two, ev.Config(stereo={"slanted_refinement": True}))
    plain_hor = old["hor_missing"] + old["hor_wrong"]
    old_tri, new_tri = old["tri_missing"] + old["tri_wrong"], new["tri_missing"] + new["tri_wrong"]
    assert old["bad1"] > 0.03 and new["bad1"] < 0.012, (old, new)
    assert new_tri <= 0.5 * plain_hor < old_tri, (old, new)
    assert new["cover"] >= old["cover"] and new["median_mm"] <= 0.65 and abs(new["bias_mm"]) < 0.15, (old, new)
    # Both pairs' costs at once help: the refined horizontal pair alone keeps more bad pixels.
    assert new_tri < 0.8 * (new["hor_missing"] + new["hor_wrong"]), new


def test_slanted_refinement_fills_holes_only_next_to_their_own_surface(sim_scenes):
    # Against the exact render of the 18 paper scenes. Filling a hole with a plane that bridges the
    # gap between a near and a far surface (intermediate depths at an occlusion edge) raised the
    # soil beside a shell into a false detection (paper preset scene 1 image 0); a fill must stay
    # within 1 px of the nearest valid pixel in some direction, and (neighbour support) with at
    # least 4 of its 8 neighbours on its plane. Measured: 5604 pixels filled, 2.7 % of them > 1 px
    # off, with the rival fill (holes whose plane beats the surfaces on either side by 1.5 x); before
    # it 2184, 2.4 % (before the support rule: 3585, 6.3 %; before both: 5941, 12.1 %); the valid
    # pixels it moves: 2580 -> 462 off by > 1 px (before the rival fill 2396 -> 438; before the
    # support rule 4574 -> 2025).
    on = ev.Config(stereo={"slanted_refinement": True})
    off = ev.Config(stereo={"slanted_refinement": False})
    filled = filled_bad = moved_bad_before = moved_bad_after = 0
    for s in sim_scenes:
        cams, depth = s["rig"], s["depth"]
        fb = cams[0].K[0, 0] * 100.0
        z0, _ = ev.stereo.range_from_trinocular(s["images"], cams, off)
        z1, _ = ev.stereo.range_from_trinocular(s["images"], cams, on)
        with np.errstate(divide="ignore", invalid="ignore"):
            bad0, bad1 = np.abs(fb / z0 - fb / depth) > 1.0, np.abs(fb / z1 - fb / depth) > 1.0
        fill = ~np.isfinite(z0) & np.isfinite(z1)
        moved = np.isfinite(z0) & np.isfinite(z1) & (z0 != z1)
        filled += int(fill.sum())
        filled_bad += int((fill & bad1).sum())
        moved_bad_before += int((moved & bad0).sum())
        moved_bad_after += int((moved & bad1).sum())
    assert filled > 1800 and filled_bad < 0.04 * filled, (filled, filled_bad)
    assert moved_bad_after < 0.3 * moved_bad_before, (moved_bad_before, moved_bad_after)


def test_slanted_follow_slope_fills_steep_shell_limbs_against_the_exact_render(sim_scenes):
    # Issue 7, silhouettes (bench/stereo_silhouette_causes.py): the largest cause of the bad pixels
    # within 5 mm of silhouettes is shell holes where neither pair is occluded (4332 of 10724 for
    # the trinocular result). On the 18 paper scenes 3440 of the 5834 such holes had a plane within
    # 1 px of the truth that the fill refused because the plane's value at the hole is pixels from
    # the nearest valid pixel a few pixels inwards on a steep limb. stereo.slanted_follow_slope
    # carries the plane to that pixel (and widens the neighbours' tolerance with the slope).
    # Measured off -> on: ratio 0.770 -> 0.686 (trinocular 8879 + 1845 -> 7013 + 1854, horizontal
    # pair 11261 + 2658 -> 10335 + 2600), shell bad-1 1.183 -> 1.076 %, cover 0.9507 -> 0.9623,
    # median 0.4852 -> 0.4941 mm; shell pixels of the band missing 5936 -> 4184; pixels the
    # refinement fills 6987 (2.5 % > 1 px off) -> 9795 (5.8 %): of the 2819 new ones 2515 are on
    # the shells (177 off) and 304 on the soil beside them (211 off: why it is not the default).
    off = sim_accuracy(sim_scenes)
    on = sim_accuracy(sim_scenes, ev.Config(stereo={"slanted_follow_slope": True}))
    assert on["sil_ratio"] < off["sil_ratio"] - 0.06, (off, on)
    assert on["tri_missing"] < off["tri_missing"] - 1500 and on["tri_wrong"] < off["tri_wrong"] + 100, (off, on)
    assert on["bad1"] < off["bad1"] - 0.0005 and on["cover"] > off["cover"] + 0.008, (off, on)
    assert on["median_mm"] <= 0.5 and abs(on["bias_mm"]) < 0.1, on
    # The shell pixels of the band it fills are mostly right: against the plain SAD result.
    cfg_on = ev.Config(stereo={"slanted_follow_slope": True})
    cfg_off = ev.Config(stereo={"slanted_follow_slope": False})
    new = new_bad = 0
    for s in sim_scenes:
        cams, depth, labels = s["rig"], s["depth"], s["labels"]
        fb = cams[0].K[0, 0] * 100.0
        z0 = ev.stereo.range_from_trinocular(s["images"], cams, cfg_off)[0]
        z1 = ev.stereo.range_from_trinocular(s["images"], cams, cfg_on)[0]
        with np.errstate(divide="ignore", invalid="ignore"):
            bad = np.abs(fb / z1 - fb / depth) > 1.0
        m = ~np.isfinite(z0) & np.isfinite(z1) & (labels > 0)
        new += int(m.sum())
        new_bad += int((m & bad).sum())
    assert new > 2000 and new_bad < 0.1 * new, (new, new_bad)


def test_slanted_refinement_leaves_a_plane_without_discontinuities_alone():
    # A slanted textured plane, binocular, rendered exactly: its only holes are the image frame the
    # window cannot match, which is no discontinuity, so the refinement must change no pixel (it
    # used to refine a band along the frame: 7423 pixels moved, median error 0.034 -> 0.038 px).
    from _stereo_scenes import Texture
    tex = Texture(11, lo=4.0, hi=20.0)
    h, w = 240, 320
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    left = np.clip(np.rint(tex(x, y)), 0, 255).astype(np.uint8)
    right = np.clip(np.rint(tex((x + 20.0) / (1 - 16.0 / w), y)), 0, 255).astype(np.uint8)
    plain = ev.stereo.match_multibaseline(left, [right], ["horizontal"], 0, 48)
    refined = ev.stereo.match_multibaseline(left, [right], ["horizontal"], 0, 48, slanted_refinement=True)
    assert np.isfinite(plain).mean() > 0.6 and np.isfinite(plain[8:h - 8, 60:w - 8]).all()  # holes: the frame only
    np.testing.assert_array_equal(refined, plain)


def test_slanted_refinement_keeps_middlebury_ahead_of_stereobm(cones):
    # Binocular, same window: the refinement must not lose StereoBM's bad-2.0 comparison (measured:
    # cones 2.92 % -> 2.22 % bad-2.0, 116023 -> 116673 valid; StereoBM 2.97 %, 115583).
    left, right, gt, mask = cones
    plain = ev.stereo.match_multibaseline(left, [right], ["horizontal"], 0, 64)
    refined = ev.stereo.match_multibaseline(left, [right], ["horizontal"], 0, 64, slanted_refinement=True)
    n0, bad0 = _bad_rate(plain, gt, mask)
    n1, bad1 = _bad_rate(refined, gt, mask)
    n_bm, bad_bm = _bad_rate(_stereobm(left, right, 64, 15), gt, mask)
    assert n1 >= n0 >= n_bm and bad1 < bad0 - 0.003 and bad1 < bad_bm, (n0, bad0, n1, bad1, n_bm, bad_bm)


def test_slanted_refinement_is_the_range_image_default(textured_scene):
    # On in the range image (StereoConfig, both sides), off in the bare matcher (MatchOptions,
    # comparable to StereoBM): the default range is the refined one, not the plain one.
    cams, images, _, _ = textured_scene
    assert ev.Config().stereo.slanted_refinement and ev.Config().to_native().stereo.slanted_refinement
    assert _core.Config().stereo.slanted_refinement and not _core.MatchOptions().slanted_refinement
    default, _ = ev.stereo.range_from_trinocular(images, cams)
    on, _ = ev.stereo.range_from_trinocular(images, cams, ev.Config(stereo={"slanted_refinement": True}))
    off, _ = ev.stereo.range_from_trinocular(images, cams, ev.Config(stereo={"slanted_refinement": False}))
    np.testing.assert_array_equal(default, on)
    assert not np.array_equal(np.isfinite(default), np.isfinite(off)) or np.nanmax(np.abs(default - off)) > 0.1


def test_slanted_refinement_leaves_creases_and_pit_walls_at_the_frame_alone():
    # Random preset image (seed 23, image 28: a shell's nose near the left frame, pit-wall creases),
    # against the exact render. The refinement's planes used to lift single pixels and one-pixel
    # runs 5-10 mm (0.5-1 px) off creases and the pit wall at the frame, where the segmentation
    # then cut strips into false detections (random preset stereo: 8 -> 12 false). A change now
    # needs 4 of its 8 neighbours on its plane. Measured: pixels the refinement makes > 5 mm
    # wrong / right 279 / 849 (before the rule 849 / 1283); > 5 mm wrong in all 2113 -> 1543.
    from excavision.sim.presets import random_scene
    sc = random_scene(23 * 100003 + 28)
    exact = sc.render_depth().depth_mm
    images, rig = sc.render_stereo(), sc.rig()
    z0, _ = ev.stereo.range_from_trinocular(images, rig, ev.Config(stereo={"slanted_refinement": False}))
    z1, _ = ev.stereo.range_from_trinocular(images, rig, ev.Config(stereo={"slanted_refinement": True}))
    with np.errstate(invalid="ignore"):
        bad0, bad1 = np.abs(z0 - exact) > 5.0, np.abs(z1 - exact) > 5.0  # False where NaN
    changed = np.isfinite(z1) & ~(z0 == z1)  # moved or filled
    made_bad = int((changed & bad1 & ~bad0).sum())  # right or missing before, > 5 mm wrong now
    made_good = int((changed & ~bad1 & bad0).sum())  # > 5 mm wrong before, right now
    assert made_good > 500 and made_bad < 0.45 * made_good, (made_bad, made_good)
    assert bad1.sum() < 0.85 * bad0.sum(), (bad0.sum(), bad1.sum())


def test_rotated_rig_is_rectified(textured_scene):
    cams, _, depth, label = textured_scene
    # Cameras 1 and 2 turned 1.5 degrees about their optical axes (same centres): the common
    # rectification must bring the result back to the aligned quality.
    turned = [cams[0]]
    for k, deg in ((1, 1.5), (2, -1.5)):
        a = np.radians(deg)
        Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
        R = Rz @ cams[k].R_w2c
        turned.append(ev.Camera(cams[k].K, cams[k].width, cams[k].height, R, -R @ cams[k].center_world))
    rig = ev.stereo.Rig.from_cameras(turned)
    assert not rig.rectify().aligned
    images, _, _ = render(turned)
    z, _ = ev.stereo.range_from_trinocular(images, rig)
    cover, med, bad1, med_soil = _shell_stats(z, depth, label)
    assert cover > 0.8 and med < 0.9 and bad1 < 0.06 and med_soil < 0.6, (cover, med, bad1, med_soil)


def test_unequal_baselines_share_one_inverse_depth_axis(textured_scene):
    # Vertical baseline 70 mm, horizontal 100 mm: the vertical pair's costs are resampled onto the
    # horizontal pair's disparity axis before the sum (Okutomi & Kanade's inverse-depth axis).
    _, _, depth, label = textured_scene
    cams = paper_trinocular(100.0, 70.0)
    images, _, _ = render(cams)
    z, _ = ev.stereo.range_from_trinocular(images, cams)
    cover, med, bad1, med_soil = _shell_stats(z, depth, label)
    assert cover > 0.85 and med < 0.8 and bad1 < 0.04 and med_soil < 0.5, (cover, med, bad1, med_soil)
    # Near the left border only the vertical pair sees the point: depth still comes out.
    left_strip = (slice(150, 400), slice(20, 120))
    strip_ok = np.isfinite(z[left_strip])
    assert strip_ok.mean() > 0.8
    assert np.median(np.abs(z[left_strip][strip_ok] - depth[left_strip][strip_ok])) < 1.0


# ------------------------------------------------------------------ sub-pixel
def _step_scene(d_far=20, d_near=30, h=200, w=300):
    """A fronto-parallel textured square (disparity d_near, rows 60-139, columns 120-199) over a
    fronto-parallel background (d_far), rendered exactly into the horizontal (x - d) and vertical
    (y - d) targets: returns reference, targets and the true disparity."""
    def tex(seed):
        r = np.random.default_rng(seed)
        t = cv2.GaussianBlur(r.integers(0, 256, (h + 64, w + 64)).astype(np.float32), (0, 0), 1.2)
        return cv2.normalize(t, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    far, near = tex(1), tex(2)
    y0, y1, x0, x1 = 60, 140, 120, 200
    truth = np.full((h, w), float(d_far))
    truth[y0:y1, x0:x1] = d_near
    ref = far[:h, :w].copy()
    ref[y0:y1, x0:x1] = near[y0:y1, x0:x1]
    hor = far[:h, d_far:d_far + w].copy()  # hor(y, x - d) = scene(y, x)
    hor[y0:y1, x0 - d_near:x1 - d_near] = near[y0:y1, x0:x1]
    ver = far[d_far:d_far + h, :w].copy()
    ver[y0 - d_near:y1 - d_near, x0:x1] = near[y0:y1, x0:x1]
    return ref, [hor, ver], truth


@pytest.mark.parametrize("support", ["shiftable", "multiple"])
def test_second_pass_windows_fill_a_step_edge_without_fattening(support):
    # Trinocular, against the exact disparity of a step edge: the centred 15 x 15 window leaves
    # holes along the square's sides, where the window straddles the edge and the background is
    # hidden from the horizontal target (measured in rows 70-129, columns 60-259: 400 missing,
    # 7 more than 1 px off). The second pass (support_windows) re-matches the band with windows
    # that need not straddle the edge and, with both pairs, the better pair's cost. Measured:
    # shiftable 0 missing, 0 off, none of the background columns 110-119 hidden from the
    # horizontal target fattened; multiple windows 29 missing, 50 off, 14 of them fattened.
    ref, targets, truth = _step_scene()
    dirs = ["horizontal", "vertical"]
    plain = ev.stereo.match_multibaseline(ref, targets, dirs, 0, 48)
    second = ev.stereo.match_multibaseline(ref, targets, dirs, 0, 48, support_windows=support)
    roi = (slice(70, 130), slice(60, 260))

    def counts(d):
        ok = np.isfinite(d[roi])
        return int((~ok).sum()), int((ok & (np.abs(d[roi] - truth[roi]) > 1.0)).sum())

    def fattened(d):  # background hidden from the horizontal target, given another disparity
        return int(np.sum(np.abs(d[70:130, 110:120] - 20.0) > 1.0))

    m0, w0 = counts(plain)
    m1, w1 = counts(second)
    assert m0 > 300 and w0 <= 10, (m0, w0)
    if support == "shiftable":
        assert m1 <= 10 and w1 <= w0 and fattened(second) <= 5, (m0, w0, m1, w1, fattened(second))
    else:
        assert m1 + w1 < 0.25 * (m0 + w0) and fattened(second) <= 30, (m0, w0, m1, w1, fattened(second))
    # Sub-pixel on the chosen window's own costs: on these fronto-parallel sides (integer true
    # disparities) the re-matched pixels are not pulled off (measured median 0.04 px, shiftable).
    changed = np.isfinite(second) & ~(plain == second)
    near = changed & (np.abs(second - truth) <= 1.0)
    assert near.sum() > 500 and np.median(np.abs(second - truth)[near]) < 0.1, near.sum()
    # Off by default, in the matcher and in the range image.
    assert _core.MatchOptions().support_windows == "centred" and ev.Config().stereo.support_windows == "centred"


def test_equiangular_does_not_pixel_lock_and_parabola_does():
    # A slanted textured plane, binocular: disparity 20 -> 36 across the image, rendered exactly.
    from _stereo_scenes import Texture
    tex = Texture(11, lo=4.0, hi=20.0)
    h, w = 240, 320
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    disp_of_x = lambda xl: 20.0 + 16.0 * xl / w  # noqa: E731
    left = np.clip(np.rint(tex(x, y)), 0, 255).astype(np.uint8)
    # right(x') shows left(x) with x' = x - d(x)  =>  x = (x' + 20) / (1 - 16 / w)
    right = np.clip(np.rint(tex((x + 20.0) / (1 - 16.0 / w), y)), 0, 255).astype(np.uint8)
    truth = disp_of_x(x)
    shares = {}
    for method in ("equiangular", "parabola"):
        d = ev.stereo.match_pair(left, right, 0, 48, subpixel=method)
        ok = np.isfinite(d)
        assert ok.mean() > 0.6 and np.median(np.abs(d[ok] - truth[ok])) < 0.1, method
        hist = ev.stereo.subpixel_histogram(d, bins=10)
        assert hist.sum() == ok.sum()
        shares[method] = hist / hist.sum()
    eq, pa = shares["equiangular"], shares["parabola"]
    # Uniform truth fractions: equiangular stays near 10 % per bin; parabola piles up at 0 and 1.
    assert eq.max() < 0.16, eq
    chi2_eq = float(((eq - 0.1) ** 2 / 0.1).sum())
    chi2_pa = float(((pa - 0.1) ** 2 / 0.1).sum())
    assert chi2_pa > 3 * chi2_eq, (chi2_eq, chi2_pa)
    assert pa[0] + pa[-1] > eq[0] + eq[-1] + 0.05, (pa, eq)


# ------------------------------------------------------------------ rig files
def test_opencv_yaml_rig_reads_and_rectifies_a_real_calibration(shared_data, tmp_path):
    # The shared stereo_calib.xml is OpenCV's image list; calibrate its 13 chessboard pairs here
    # (9 x 6 inner corners), write the YAML a calibration tool writes, read it back, rectify.
    root = shared_data / "opencv" / "stereo_calib"
    fs = cv2.FileStorage(str(root / "stereo_calib.xml"), cv2.FILE_STORAGE_READ)
    node = fs.getNode("imagelist")
    names = [node.at(i).string() for i in range(node.size())]
    fs.release()
    pattern = (9, 6)
    obj = np.zeros((54, 3), np.float32)
    obj[:, :2] = np.mgrid[0:9, 0:6].T.reshape(-1, 2) * 25.0
    objs, pts_l, pts_r, first = [], [], [], None
    for ln, rn in zip(names[0::2], names[1::2]):
        li, ri = _read_gray(root / ln), _read_gray(root / rn)
        okl, cl = cv2.findChessboardCorners(li, pattern)
        okr, cr = cv2.findChessboardCorners(ri, pattern)
        if not (okl and okr):
            continue
        crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.01)
        cl = cv2.cornerSubPix(li, cl, (11, 11), (-1, -1), crit)
        cr = cv2.cornerSubPix(ri, cr, (11, 11), (-1, -1), crit)
        objs.append(obj)
        pts_l.append(cl)
        pts_r.append(cr)
        first = first or (li, ri, cl, cr)
    assert len(objs) >= 8
    size = first[0].shape[::-1]
    _, K1, D1, _, _ = cv2.calibrateCamera(objs, pts_l, size, None, None)
    _, K2, D2, _, _ = cv2.calibrateCamera(objs, pts_r, size, None, None)
    rms, K1, D1, K2, D2, R, T, _, _ = cv2.stereoCalibrate(objs, pts_l, pts_r, K1, D1, K2, D2, size,
                                                          flags=cv2.CALIB_FIX_INTRINSIC)
    assert rms < 1.0
    path = tmp_path / "rig.yml"
    out = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    for key, value in (("K1", K1), ("D1", D1), ("K2", K2), ("D2", D2), ("R", R), ("T", T)):
        out.write(key, value)
    out.write("image_width", size[0])
    out.write("image_height", size[1])
    out.release()

    rig = ev.stereo.Rig.from_opencv_yaml(path)
    assert len(rig) == 2
    np.testing.assert_allclose(np.linalg.norm(rig.baseline(1)), np.linalg.norm(T), rtol=1e-9)
    rect = rig.rectify()
    assert not rect.aligned and rect.baseline_h_mm == pytest.approx(np.linalg.norm(T), rel=0.02)
    li, ri, cl, cr = first
    rl, rr = rect.apply([li, ri])
    okl, ql = cv2.findChessboardCorners(rl, pattern)
    okr, qr = cv2.findChessboardCorners(rr, pattern)
    assert okl and okr
    cl, cr, ql, qr = (np.asarray(p).reshape(-1, 2) for p in (cl, cr, ql, qr))
    before = np.abs(cl[:, 1] - cr[:, 1])
    after = np.abs(ql[:, 1] - qr[:, 1])
    assert np.median(after) < 1.0 and np.median(after) < np.median(before), (np.median(before), np.median(after))
    assert np.all(ql[:, 0] - qr[:, 0] > 0)  # right camera sees the left pixel at u - d, d > 0
    with pytest.raises(ev.FileFormatError):
        ev.stereo.Rig.from_opencv_yaml(root / "stereo_calib.xml")  # an image list, not a calibration


# ------------------------------------------------------------------ bad input
def _occlusion_scene(d_bg=10, d_fg=22, box=(160, 120, 280, 220), h=300, w=400):
    """Fronto-parallel textured background at disparity d_bg and a textured box (x0, y0, x1, y1)
    at d_fg, drawn exactly into the reference, the horizontal (u - d) and the vertical (v - d)
    target in painter's order. Reference pixels in [x0 - (d_fg - d_bg), x0) left of the box are
    hidden from the horizontal camera, those above it from the vertical one."""
    rng = np.random.default_rng(5)

    def tex(shape):
        t = cv2.GaussianBlur(rng.integers(0, 256, shape).astype(np.float32), (0, 0), 1.2)
        return cv2.normalize(t, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)

    bg, fg = tex((h + 64, w + 64)), tex((h + 64, w + 64))
    x0, y0, x1, y1 = box
    ref = bg[:h, :w].copy()
    ref[y0:y1, x0:x1] = fg[y0:y1, x0:x1]
    hor = bg[:h, d_bg:d_bg + w].copy()                         # hor(u) = bg(u + d_bg)
    hor[y0:y1, x0 - d_fg:x1 - d_fg] = fg[y0:y1, x0:x1]
    ver = bg[d_bg:d_bg + h, :w].copy()
    ver[y0 - d_fg:y1 - d_fg, x0:x1] = fg[y0:y1, x0:x1]
    return ref, hor, ver


def test_pixels_occluded_in_the_horizontal_view_keep_depth_from_the_vertical_pair():
    # Paper: range wherever at least two cameras see the point. The strip left of the box is seen
    # by the reference and the vertical camera only: the reference-back check along the horizontal
    # pair finds it occluded there, which with both pairs is no reason to drop it.
    d_bg, d_fg, (x0, y0, x1, y1) = 10, 30, (160, 120, 280, 220)
    ref, hor, ver = _occlusion_scene(d_bg, d_fg, (x0, y0, x1, y1))
    strip = (slice(y0 + 10, y1 - 10), slice(x0 - (d_fg - d_bg), x0))  # occluded in hor only

    def run(pairs, keep):
        return ev.stereo.match_multibaseline(ref, pairs[0], pairs[1], 0, 40, lr_keep_occluded=keep)

    tri_keep = run(([hor, ver], ["horizontal", "vertical"]), True)
    tri_drop = run(([hor, ver], ["horizontal", "vertical"]), False)
    good = lambda d: int((np.abs(d[strip] - d_bg) <= 1).sum())  # noqa: E731 (NaN compares False)
    n = tri_keep[strip].size
    assert good(tri_keep) > 0.5 * n and good(tri_keep) > good(tri_drop) + 0.2 * n, (good(tri_keep), good(tri_drop), n)
    # The kept pixels are right, not just present, and elsewhere nothing changes for the worse.
    kept = np.isfinite(tri_keep[strip])
    assert np.mean(np.abs(tri_keep[strip][kept] - d_bg) <= 1) > 0.95
    # Binocular: the horizontal pair cannot see the strip; the check still removes it.
    bino = run(([hor], ["horizontal"]), True)
    assert good(bino) < 0.2 * n, good(bino)


@pytest.mark.parametrize("threads", [1, 2, 3])
def test_speckle_filter_equals_opencv_filterspeckles(cones, threads):
    # The matcher's own (parallel) speckle filter against cv2.filterSpeckles on the same 1/16-px
    # disparities: a 5 x 5 window on cones leaves many small regions to remove.
    left, right, _, _ = cones
    raw = ev.stereo.match_pair(left, right, 0, 64, block_size=5, speckle_window_px=0, threads=threads)
    ours = ev.stereo.match_pair(left, right, 0, 64, block_size=5, speckle_window_px=100, speckle_range_px=2.0,
                                threads=threads)
    fixed = np.where(np.isfinite(raw), np.rint(raw * 16), -32768).astype(np.int16)
    cv2.filterSpeckles(fixed, -32768, 100, 32)
    expected = fixed != -32768
    removed = int((np.isfinite(raw) & ~expected).sum())
    assert removed > 1000, removed
    np.testing.assert_array_equal(np.isfinite(ours), expected)


@pytest.mark.parametrize("threads", [2, 3])
def test_range_image_does_not_depend_on_the_thread_count(textured_scene, threads):
    # Every stage runs over row blocks in parallel (kernel bands, speckle filter and its fixed-point
    # passes, the window correction's passes): the range image must be bit-identical to one thread,
    # trinocular and binocular, with the default validation, speckle filter and correction on.
    cams, images, depth, label = textured_scene
    for n in (3, 2):
        for cfg in (None, ev.Config(stereo={"slanted_refinement": True})):  # its sweeps are red-black
            one, _ = ev.stereo.range_from_trinocular(images[:n], cams[:n], cfg, threads=1)
            many, _ = ev.stereo.range_from_trinocular(images[:n], cams[:n], cfg, threads=threads)
            assert np.isfinite(one).mean() > 0.5
            np.testing.assert_array_equal(many, one)


def test_unpickled_images_are_accepted():
    # pickle gives arrays whose uint8 dtype is equal to, but not the same object as, numpy's.
    import pickle
    rng = np.random.default_rng(1)
    a = rng.integers(0, 256, (60, 90), dtype=np.uint8)
    b = np.roll(a, -3, axis=1)
    a2, b2 = pickle.loads(pickle.dumps((a, b)))
    np.testing.assert_array_equal(ev.stereo.match_pair(a2, b2, 0, 16), ev.stereo.match_pair(a, b, 0, 16))


def test_bad_input_raises_typed_errors():
    rng = np.random.default_rng(0)
    a = rng.integers(0, 256, (120, 160), dtype=np.uint8)
    b = np.roll(a, -4, axis=1)
    with pytest.raises(ev.InvalidInputError, match="is 159x120"):
        ev.stereo.match_pair(a, b[:, :159].copy(), 0, 16)
    with pytest.raises(ev.InvalidInputError, match="uint8"):
        ev.stereo.match_pair(a, b.astype(np.float32), 0, 16)
    with pytest.raises(ev.InvalidInputError, match="empty"):
        ev.stereo.match_pair(np.zeros((0, 160), np.uint8), b, 0, 16)
    with pytest.raises(ev.InvalidInputError, match="exceeds the image width"):
        ev.stereo.match_pair(a, b, 0, 160)
    with pytest.raises(ev.InvalidInputError, match="block_size"):
        ev.stereo.match_pair(a, b, 0, 16, block_size=8)
    with pytest.raises(ev.InvalidInputError, match="support_windows must be"):
        ev.stereo.match_multibaseline(a, [b], ["horizontal"], 0, 16, support_windows="adaptive")
    cams = paper_trinocular()
    imgs = [rng.integers(0, 256, (480, 640), dtype=np.uint8) for _ in range(3)]
    with pytest.raises(ev.InvalidInputError, match="2 images for a rig of 3"):
        ev.stereo.range_from_trinocular(imgs[:2], cams)
    with pytest.raises(ev.InvalidInputError, match="image 2 is 320x480"):
        ev.stereo.range_from_trinocular(imgs[:2] + [imgs[2][:, :320].copy()], cams)
    with pytest.raises(ev.InvalidInputError, match="zero baseline"):
        ev.stereo.Rig.from_cameras([cams[0], cams[0], cams[2]])
    c0 = cams[0]
    a10 = np.radians(10)
    skew = ev.Camera(c0.K, 640, 480, c0.R_w2c, c0.t_w2c - np.array([-100 * np.sin(a10), 100 * np.cos(a10), 0]))
    with pytest.raises(ev.InvalidInputError, match="not orthogonal"):
        ev.stereo.Rig.from_cameras([c0, cams[1], skew])
    with pytest.raises(ev.InvalidInputError, match="mismatched sizes"):
        ev.stereo.Rig.from_cameras([c0, ev.Camera(c0.K, 320, 240, c0.R_w2c, cams[1].t_w2c), cams[2]])
    K = c0.K.copy()
    K[0, 0] = 0.0
    with pytest.raises(ev.InvalidInputError):  # degenerate calibration: f = 0
        ev.stereo.Rig.from_cameras([ev.Camera(K, 640, 480), cams[1], cams[2]])
    with pytest.raises(ev.InvalidInputError, match="min_depth_mm"):
        ev.stereo.range_from_trinocular(imgs, cams, ev.config.StereoConfig.model_construct(min_depth_mm=-1.0))
    with pytest.raises(ev.InvalidInputError, match="window_correction_smoothing_px"):
        ev.stereo.range_from_trinocular(imgs, cams, ev.Config(stereo={"window_correction_smoothing_px": 4}))
    with pytest.raises(ev.InvalidInputError, match="slanted_iterations"):
        ev.stereo.match_multibaseline(a, [b], ["horizontal"], 0, 16, slanted_refinement=True, slanted_iterations=0)
    with pytest.raises(ev.InvalidInputError, match="window_correction_smoothing_px"):
        ev.stereo.match_multibaseline(a, [b], ["horizontal"], 0, 16, window_correction=True,
                                      window_correction_smoothing_px=0)


@pytest.mark.parametrize("seed", [1111, 1112])
def test_upright_nose_tips_are_found_on_the_stereo_range(seed):
    """Paper condition 6, 75 mm (the end-to-end dataset's scene 11): only the nose tip is out of
    the soil. The SAD window rounds it off: its smoothed height is 16-19 mm against 28-31 mm on
    exact depth, under segment.min_object_height_mm (16), so identify --source stereo found
    neither (2 of 4 on condition 6). Config.for_source("stereo") segments with
    stereo.segment_min_object_height_mm (13); end to end, stereo 42 -> 44 of 48 with no false
    detection, while 13 for the depth path too added two false ones there (clods). (Since
    session 6 the local soil runs on stereo ranges, and the default 16 mm finds seed 1111's tip
    too; the stereo settings are what this test holds.)"""
    from excavision.stereo import range_from_trinocular

    scene = ev.sim.paper_scene(6, 1, seed=seed)
    cfg = ev.Config()
    depth, _ = range_from_trinocular(scene.render_stereo(), scene.rig(), cfg)
    st = cfg.for_source("stereo")
    assert st.segment.min_object_height_mm == cfg.stereo.segment_min_object_height_mm
    assert cfg.segment.min_object_height_mm == 16.0  # the caller's config is not changed
    res = ev.identify(depth, scene.camera, config=st)
    assert len(res.detections) == 1, res.notes
    d = res.detections[0]
    g = scene.ground_truth()[0]
    e = np.asarray(d.position_mm) - g["info"]["position_mm"]
    assert float(e @ np.linalg.solve(np.asarray(d.covariance)[:3, :3], e)) <= 16.3  # chi2(3) 99.9 %
    if d.obj_id != g["obj_id"]:
        assert d.type_confidence < 0.9
    with pytest.raises(ev.InvalidInputError):
        cfg.for_source("laser")


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1818, 1819])
def test_stacked_shells_are_both_found_on_the_stereo_range(seed):
    """Paper condition 9, 90 mm (the end-to-end dataset's scene 18): a shell inclined 30 deg lies
    on a lower one that is mostly buried. The SAD window blurs the step between them, so the
    two make one segment on the stereo range; the first fit on the whole segment (47 % explained,
    1.56 mm RMS) was pulled 63 mm off the upper shell, and the lower one stands 9.6 mm out (13 mm
    on exact depth), under match.min_elongated_protrusion_mm (10): identify --source stereo found
    neither. The partial first fit is now fitted again without the second body's pixels, and
    for_source("stereo") lowers the strip's height to stereo.match_min_elongated_protrusion_mm (8)."""
    from excavision.stereo import range_from_trinocular

    scene = ev.sim.paper_scene(9, 2, seed=seed)
    cfg = ev.Config()
    depth, _ = range_from_trinocular(scene.render_stereo(), scene.rig(), cfg)
    st = cfg.for_source("stereo")
    assert st.match.min_elongated_protrusion_mm == cfg.stereo.match_min_elongated_protrusion_mm == 8.0
    assert cfg.match.min_elongated_protrusion_mm == 10.0  # the caller's config is not changed
    assert st.match.correlation_px == 225.0 and cfg.match.correlation_px == 49.0  # the 15 x 15 window
    res = ev.identify(depth, scene.camera, config=st)
    truth = scene.ground_truth()
    assert len(res.detections) == len(truth) == 2, res.notes
    for g in truth:
        p = np.asarray(g["info"]["position_mm"])
        d = min(res.detections, key=lambda d: np.linalg.norm(np.asarray(d.position_mm) - p))
        e = np.asarray(d.position_mm) - p
        assert d.obj_id == g["obj_id"]
        assert float(e @ np.linalg.solve(np.asarray(d.covariance)[:3, :3], e)) <= 16.3  # chi2(3) 99.9 %
        if d.observable.axial:
            assert np.abs(e).max() <= 5.0, e


def _bodies_interpenetrate(a, b, catalog, fraction=0.6):
    """Independent check: points every 2 mm on both axes closer than `fraction` of the sum of
    the profile radii there (numpy interpolation of the catalog profiles)."""
    def samples(d):
        m = catalog[d.obj_id]
        prof = np.asarray(m.profile, dtype=float)
        z = np.arange(0.0, m.length_mm + 1e-9, 2.0)
        r = np.interp(z, prof[:, 0], prof[:, 1])
        p = np.asarray(d.position_mm).ravel() + np.outer(z - 0.5 * m.length_mm, np.asarray(d.axis).ravel())
        return p[r > 0], r[r > 0]
    pa, ra = samples(a)
    pb, rb = samples(b)
    dist = np.linalg.norm(pa[:, None, :] - pb[None, :, :], axis=2)
    return bool((dist < fraction * (ra[:, None] + rb[None, :])).any())


@pytest.mark.slow
def test_fragments_of_a_steep_shell_are_one_detection_on_the_stereo_range():
    """Random scene 23 * 100003 + 8 (the random-preset stereo check's image 8): a fully exposed
    shell inclined 61 deg. Its steep flank is invalid on the stereo range, which splits it into
    five segments, and each fitted a shell of its own (4 of them 80-160 mm off, one with the
    nose flipped though claimed observable). Solid bodies cannot interpenetrate: such fits are
    now fitted again as one segment. Checked: no two detections interpenetrate, at most one per
    true object, and the steep shell's is within 5 mm and inside its covariance."""
    from excavision.stereo import range_from_trinocular

    scene = ev.sim.random_scene(23 * 100003 + 8)
    cfg = ev.Config()
    depth, _ = range_from_trinocular(scene.render_stereo(), scene.rig(), cfg)
    res = ev.identify(depth, scene.camera, config=cfg.for_source("stereo"))
    catalog = ev.Catalog.builtin()
    dets = res.detections
    for i in range(len(dets)):
        for j in range(i + 1, len(dets)):
            assert not _bodies_interpenetrate(dets[i], dets[j], catalog), (i, j)
    truth = scene.ground_truth()
    near = [[d for d in dets if np.linalg.norm(np.asarray(d.position_mm).ravel() - g["info"]["position_mm"]) < 150]
            for g in truth]
    assert all(len(n) <= 1 for n in near), [len(n) for n in near]
    steep = max(range(len(truth)), key=lambda k: truth[k]["info"]["exposed_ratio"] * truth[k]["info"]["theta_deg"])
    assert truth[steep]["info"]["theta_deg"] > 55 and len(near[steep]) == 1, res.notes
    d, g = near[steep][0], truth[steep]
    e = np.asarray(d.position_mm).ravel() - g["info"]["position_mm"]
    assert np.abs(e).max() <= 5.0, e
    assert float(e @ np.linalg.solve(np.asarray(d.covariance)[:3, :3], e)) <= 16.3
    assert any("interpenetrate" in n for n in res.notes), res.notes


def test_interpenetrating_fits_that_do_not_fit_as_one_are_kept():
    """The other side of the rule above: random seed 120 (true segmentation, stereo-like range
    noise, as bench/calibration.py) has two shells the simulator placed interpenetrating (objects
    0 and 3, by the same test on the true poses). Both fits are right to 0.5 mm, and their union
    fits no single body: both must stay, with a note."""
    from types import SimpleNamespace

    scene = ev.sim.random_scene(120)
    r = scene.render_depth()
    depth = ev.sim.apply_range_noise(r.depth_mm, 513.5, np.random.default_rng(120))
    cfg = ev.Config()
    cfg.match.min_protrusion_mm = 5.0
    catalog = ev.Catalog.builtin()
    truth = scene.ground_truth(r)
    bodies = [SimpleNamespace(obj_id=g["obj_id"], position_mm=np.asarray(g["info"]["position_mm"]),
                              axis=np.asarray(g["info"]["axis"])) for g in truth]
    assert _bodies_interpenetrate(bodies[0], bodies[3], catalog)
    res = ev.identify(depth, scene.camera, config=cfg, labels=r.labels)
    assert any("interpenetrate and do not fit as one" in n for n in res.notes), res.notes
    for k in (0, 3):
        d = next(d for d in res.detections if d.segment_label == k + 1)
        assert np.abs(np.asarray(d.position_mm).ravel() - truth[k]["info"]["position_mm"]).max() < 2.0


@pytest.mark.slow
def test_stereo_segment_does_not_grow_over_the_soil():
    """Random scene 23 * 100003 + 37 (image 37 of bench/e2e_audit.sh's dataset): a 99 %-exposed
    shell. The stereo range leaves a corner that neither pair sees (the disparity range's
    margins), wider than the local soil's window; that switched the local soil off for the whole
    image, the heights kept the soil's relief (+-8 mm), and the shell's segment grew over a soil
    rise to 33,547 px against its 14,475 (then "not a catalog object", 22 % explained). Now the
    corner takes the nearest soil, the segment is the shell's, and the shell is found."""
    from excavision.stereo import range_from_trinocular

    scene = ev.sim.random_scene(23 * 100003 + 37)
    cfg = ev.Config()
    depth, _ = range_from_trinocular(scene.render_stereo(), scene.rig(), cfg)
    st = cfg.for_source("stereo")
    assert st.segment.border_band_px == cfg.segment.border_band_px + cfg.stereo.block_size // 2 + 1
    # The unseen corner is there: since issue 7 stop 9 (partial stripes, min_depth_mm 330) an L of
    # the near end's stripe (164 px) by the far end's margin (63 px) along each side, no longer a
    # square (x and y < 137 with 400).
    corner = ~np.isfinite(depth[:60, :60])
    assert corner.mean() > 0.95 and (~np.isfinite(depth[:160, :60])).mean() > 0.95
    r = scene.render_depth()
    truth = scene.ground_truth(r)
    k = int(np.argmax([g["info"]["exposed_ratio"] * (r.labels == i + 1).sum() for i, g in enumerate(truth)]))
    obj = r.labels == k + 1
    labels = ev.segment(depth, st)
    ids, counts = np.unique(labels[obj & (labels > 0)], return_counts=True)
    main = int(ids[np.argmax(counts)])
    assert counts.max() >= 0.85 * obj.sum()
    assert (labels == main).sum() <= 1.25 * obj.sum(), ((labels == main).sum(), obj.sum())
    res = ev.identify(depth, scene.camera, config=st)
    p = np.asarray(truth[k]["info"]["position_mm"])
    assert min(np.abs(np.asarray(d.position_mm) - p).max() for d in res.detections) <= 5.0


@pytest.mark.slow
def test_soil_in_a_stereo_segment_is_left_out_of_the_fit():
    """Paper condition 4, 90 mm (the end-to-end dataset's scene 8, image 1): on the stereo range
    the segmentation took 1,299 px of blurred soil beside the shell into its segment of 6,625,
    and the fit on the whole segment was 7.1 / 2.5 / 6.2 mm and 3.7 deg off, beyond its
    covariance (d2 22), where the true labels give 0.5 mm / 0.5 deg. match.refit_visible fits it
    again without the segment pixels its body does not show (RMS 1.30 -> 0.89 mm). Since the
    local-soil fix of session 6 the segmentation leaves that soil out (54 px), so the segment is
    built here: the true pixels grown 8 or 14 px into the soil on the left."""
    import cv2

    from excavision.stereo import range_from_trinocular

    scene = ev.sim.paper_scene(4, 2, seed=809)
    r = scene.render_depth()
    info = scene.ground_truth(r)[0]["info"]
    depth, _ = range_from_trinocular(scene.render_stereo(), scene.rig(), ev.Config())
    st = ev.Config().for_source("stereo")
    assert st.match.refit_visible
    off = st.model_copy(deep=True)
    off.match.refit_visible = False
    obj = (r.labels == 1).astype(np.uint8)
    mid = int(np.nonzero(obj)[1].mean())

    def fit(cfg, labels):
        res = ev.identify(depth, scene.camera, config=cfg, labels=labels)
        assert len(res.detections) == 1, res.notes
        d = res.detections[0]
        e = np.asarray(d.position_mm) - info["position_mm"]
        ang = math.degrees(math.acos(min(1.0, abs(float(np.dot(d.axis, info["axis"]))))))
        return d, e, ang

    for grow in (8, 14):
        seg = cv2.dilate(obj, np.ones((2 * grow + 1, 2 * grow + 1), np.uint8))
        seg[:, mid:] = obj[:, mid:]
        labels = ((seg > 0) & np.isfinite(depth)).astype(np.int32)
        assert ((labels > 0) & (obj == 0)).sum() >= 0.15 * (labels > 0).sum()  # the segment holds soil (truth)
        _, e, ang = fit(off, labels)
        assert np.abs(e).max() > 5.0 and ang > 1.5, (grow, e, ang)  # the fit it pulled
        d, e, ang = fit(st, labels)
        assert d.obj_id == 2 and float(np.dot(d.axis, info["axis"])) > 0
        assert np.abs(e).max() <= 3.0 and ang <= 1.0, (grow, e, ang)
        assert float(e @ np.linalg.solve(np.asarray(d.covariance)[:3, :3], e)) <= 16.3  # chi2(3) 99.9 %


@pytest.mark.slow
@pytest.mark.parametrize("make, pair", [(lambda: ev.sim.paper_scene(9, 1, seed=1717), (0, 1)),
                                        (lambda: ev.sim.random_scene(0), (0, 2))])
def test_stacked_shells_stay_apart_on_the_stereo_range(make, pair):
    """Paper preset scene 17 image 0 (condition 9: a 75 mm shell inclined on a lying one) and
    random scene 0. The stereo window smooths the valley between two shells that touch, so their
    labels meet; the lying shell's label shared 103 of its 402 boundary pairs with the upper one's
    (582), over the quarter at which segmentation merged a label into its neighbour (for a cup's
    inside behind its rim). Merged, the lying shell's fit slid 66 mm (flagged unobservable).
    Now a merge needs a quarter of both boundaries (or a fragment): both shells are segments of
    their own, and both are found within 5 mm (issue 7's end-to-end bound)."""
    from excavision.stereo import range_from_trinocular

    scene = make()
    cfg = ev.Config()
    depth, _ = range_from_trinocular(scene.render_stereo(), scene.rig(), cfg)
    st = cfg.for_source("stereo")
    truth = scene.render_depth().labels
    labels = ev.segment(depth, st)

    def best(k):
        seg, n = np.unique(labels[truth == k + 1], return_counts=True)
        n[seg == 0] = 0
        return int(seg[np.argmax(n)]), float(n.max() / (truth == k + 1).sum())

    (la, fa), (lb, fb) = best(pair[0]), best(pair[1])
    assert la != lb and fa > 0.5 and fb > 0.5, (la, fa, lb, fb)
    res = ev.identify(depth, scene.camera, config=st)
    gt = scene.ground_truth()
    for k in pair:
        p = np.asarray(gt[k]["info"]["position_mm"])
        e = min((np.asarray(d.position_mm).ravel() - p for d in res.detections), key=lambda v: np.abs(v).max())
        assert np.abs(e).max() <= 5.0, (k, e, res.notes)


def test_a_pair_takes_part_in_its_partial_stripe_for_the_disparities_it_can_evaluate():
    """Along the left side (top side) the horizontal (vertical) pair's window leaves its target for
    the far disparities only (d > x - r, or y - r): the matcher sums both pairs where both can
    evaluate d and doubles the other pair's cost where one cannot (no candidate where neither
    can); a winner on the last evaluable disparity is dropped, as one on the range end. Against
    a brute-force SAD (numpy, raw images, no validation) at pixels in the left stripe, the top
    stripe, their corner and the inside; binocular, the stripe stays empty."""
    rng = np.random.default_rng(7)
    H, W, r, dmin, D = 90, 120, 7, 2, 40
    ref, th, tv = (rng.integers(0, 256, (H, W), dtype=np.uint8) for _ in range(3))
    opts = dict(subpixel="none", prefilter="none", uniqueness_ratio=0, texture_threshold=0, lr_max_diff=-1,
                speckle_window_px=0, window_correction=False, slanted_refinement=False, threads=1)
    got = ev.stereo.match_multibaseline(ref, [th, tv], ["horizontal", "vertical"], dmin, D, **opts)

    def cost(x, y, d, vertical):
        a = ref[y - r:y + r + 1, x - r:x + r + 1].astype(int)
        if vertical:
            if y - r - d < 0:
                return None
            b = tv[y - r - d:y + r + 1 - d, x - r:x + r + 1]
        else:
            if x - r - d < 0:
                return None
            b = th[y - r:y + r + 1, x - r - d:x + r + 1 - d]
        return int(np.abs(a - b).sum())

    def expected(x, y):
        c = []
        for d in range(dmin, dmin + D):
            ch, cv = cost(x, y, d, False), cost(x, y, d, True)
            c.append(np.inf if ch is None and cv is None else 2 * (cv if ch is None else ch) if ch is None or cv is None
                     else ch + cv)
        c = np.asarray(c, float)
        last = int(np.flatnonzero(np.isfinite(c))[-1]) if np.isfinite(c).any() else -1
        best = int(np.argmin(c))
        if best == 0 or best == D - 1 or not np.isfinite(c[best]) or (last < D - 1 and best >= last):
            return np.nan
        return float(dmin + best)

    lo = r + dmin + D - 1  # where a pair sees the whole range
    pts = [(x, y) for x in (r + dmin, r + dmin + 5, 30, lo - 1, lo, 80) for y in (r + dmin + 3, 25, lo - 1, lo, 70)]
    stripe = 0
    for x, y in pts:
        e = expected(x, y)
        assert (np.isnan(e) and np.isnan(got[y, x])) or got[y, x] == e, (x, y, e, got[y, x])
        stripe += (x < lo or y < lo) and np.isfinite(e)
    assert stripe >= 10  # the stripes and the corner do get depth
    # left of the horizontal pair's stripe the vertical pair alone, where it sees the whole range
    # (as before); with its own window partial too, nothing (one pair for part of the range)
    assert np.isfinite(got[lo:H - r, r:r + dmin]).any()
    assert np.isnan(got[:lo, :r + dmin]).all() and np.isnan(got[:r + dmin, :lo]).all()
    bino = ev.stereo.match_multibaseline(ref, [th], ["horizontal"], dmin, D, **opts)
    assert np.isnan(bino[:, :lo]).all() and np.isfinite(bino[:, lo:W - r]).any()


@pytest.mark.slow
def test_the_default_depth_range_reaches_the_top_of_a_standing_shell():
    """Random seed 24 image 21: a 90 mm shell standing, its top 361 mm from the camera. With
    stereo.min_depth_mm = 400 (the default before issue 7's stop 9) the matcher had no disparity
    for its top and the shell was missed on stereo (nearest detection 151 mm away); the default
    (330) finds it at 0.8 mm."""
    from excavision.stereo import range_from_trinocular

    scene = ev.sim.random_scene(24 * 100003 + 21)
    r = scene.render_depth()
    g = max(scene.ground_truth(r), key=lambda g: g["info"]["position_mm"][2])
    assert g["obj_id"] == 2 and np.nanmin(r.depth_mm) < 365.0
    p = np.asarray(g["info"]["position_mm"])
    err = {}
    for md in (None, 400.0):
        cfg = ev.Config()
        if md is not None:
            cfg.stereo.min_depth_mm = md
        depth, _ = range_from_trinocular(scene.render_stereo(), scene.rig(), cfg)
        res = ev.identify(depth, scene.camera, ev.Catalog.builtin(), cfg.for_source("stereo"))
        near = [d for d in res.detections if d.obj_id == 2]
        err[md] = min((float(np.abs(np.asarray(d.position_mm).ravel() - p).max()) for d in near), default=np.inf)
    assert err[None] < 5.0, err
    assert err[400.0] > 50.0, err  # the old default: missed (the check has teeth)
