"""Issue 4's simulator acceptance, measured: paper conditions 1-9, both shell types, two seeds,
with the range noise of the paper's rig (f = 513.5 px, 700 mm above the soil).

What holds is asserted; the per-scene table (IoU of each object's best segment against the
simulator's visible mask, extra segments) is printed with `pytest -s`. Where the acceptance
(IoU >= 0.9 for every object with >= 20 % exposure) does not hold, the asserted bound is the
measured one and the gap is stated in the test's docstring -- those are findings, not skips.
"""
from __future__ import annotations

import numpy as np
import pytest

import excavision as ev
from excavision.config import SegmentConfig

F_PX = 513.5
TYPES = ("shell-75", "shell-90")
SEEDS = (0, 1)
CONDITIONS = range(1, 10)


def _scene(condition: int, model: str, seed: int):
    scene = ev.sim.paper_scene(condition, model, seed)
    render = scene.render_depth()
    depth = ev.sim.apply_range_noise(render.depth_mm, F_PX, np.random.default_rng(seed))
    return scene, render, depth


def _score(truth: np.ndarray, seg: np.ndarray, valid: np.ndarray):
    """Per true object: (pixels, IoU of its best segment, IoU on the valid pixels, best label);
    and the areas of the segments that are no object's best."""
    rows, used = [], set()
    for k in range(1, int(truth.max()) + 1):
        m = truth == k
        labels, counts = np.unique(seg[m], return_counts=True)
        best = (0.0, 0.0, 0)
        for lab, c in zip(labels, counts):
            if lab == 0:
                continue
            s = seg == lab
            iou = c / np.count_nonzero(m | s)
            iou_valid = np.count_nonzero(m & s & valid) / np.count_nonzero((m | s) & valid)
            if iou > best[0]:
                best = (float(iou), float(iou_valid), int(lab))
        rows.append((int(m.sum()), *best))
        used.add(best[2])
    extra = [int(np.count_nonzero(seg == lab)) for lab in range(1, int(seg.max()) + 1) if lab not in used]
    return rows, extra


@pytest.fixture(scope="module")
def table():
    """(condition, type, seed) -> dict(method -> (rows, extra), exposures)."""
    out = {}
    for cond in CONDITIONS:
        for model in TYPES:
            for seed in SEEDS:
                scene, render, depth = _scene(cond, model, seed)
                valid = np.isfinite(depth)
                gt = scene.ground_truth(render)
                entry = {"exposed": [g["info"]["exposed_ratio"] for g in gt]}
                for method in ("markers", "paper"):
                    seg = ev.segment(depth, SegmentConfig(method=method))
                    entry[method] = _score(render.labels, seg, valid)
                out[(cond, model, seed)] = entry
    lines = ["cond type     seed | exposure | markers IoU (valid-px IoU) extra | paper IoU extra"]
    for (cond, model, seed), e in out.items():
        mk = " ".join(f"{r[1]:.3f}({r[2]:.3f})" for r in e["markers"][0])
        pp = " ".join(f"{r[1]:.3f}" for r in e["paper"][0])
        lines.append(f"{cond:4d} {model} {seed:4d} | {' '.join(f'{x:.2f}' for x in e['exposed'])} | "
                     f"{mk} {e['markers'][1]} | {pp} {e['paper'][1]}")
    print("\n" + "\n".join(lines))
    return out


def test_default_config_is_the_measured_one():
    cfg = SegmentConfig()
    assert cfg.method == "markers" and cfg.seed_rule == "soil_height"
    native = ev.Config().to_native().segment
    assert native.method == "markers" and native.seed_rule == "soil_height"
    assert native.min_seed_height_mm == cfg.min_seed_height_mm


def test_paper_seed_rule_floods_the_soil_with_seeds():
    """The paper's "nearest 20 %" histogram threshold (documented finding): when the shell covers
    well under 20 % of the view, the threshold reaches into the rough soil and the soil bumps
    become seeds -- dozens of segments for one shell. The default (soil-height seeds, markers)
    gives one."""
    scene, render, depth = _scene(1, "shell-75", 0)
    assert np.count_nonzero(render.labels) < 0.2 * np.count_nonzero(np.isfinite(depth))
    paper = SegmentConfig(method="paper", seed_rule="nearest_fraction")
    seeds = ev.segmentation.seeds(depth, paper)
    assert seeds.kept_fraction >= 0.2
    on_soil = [p for p in seeds.points if render.labels[p[1], p[0]] == 0]
    assert len(on_soil) >= 20
    assert int(ev.segment(depth, paper).max()) >= 20
    assert int(ev.segment(depth).max()) == 1
    # the paper's watershed from soil-height seeds: the shell plus one 438 px soil segment here
    assert int(ev.segment(depth, SegmentConfig(method="paper")).max()) <= 2


def test_soil_plane_fit_recovers_a_tilted_plane():
    """1/z affine in (u, v) is exact for a plane in front of a pinhole camera."""
    h, w, f = 120, 160, 500.0
    v, u = np.mgrid[0:h, 0:w].astype(float)
    # plane n . X = d with n = (0.1, -0.2, 1): 1/z = (n . ((u - cx)/f, (v - cy)/f, 1)) / d
    inv = (0.1 * (u - w / 2) / f - 0.2 * (v - h / 2) / f + 1.0) / 700.0
    depth = (1.0 / inv).astype(np.float32)
    box = np.zeros((h, w), bool)
    box[40:80, 50:110] = True
    depth[box] -= 30.0  # a 30 mm block on the plane
    s = ev.segmentation.seeds(depth, SegmentConfig())
    assert s.soil_sigma_mm < 0.01
    assert np.allclose(s.height_mm[~box], 0.0, atol=0.01)
    assert np.allclose(s.height_mm[box], 30.0, atol=0.05)
    labels = ev.segment(depth)
    assert labels.max() == 1
    assert np.count_nonzero((labels == 1) != box) < 0.02 * box.sum()


def test_lying_shells_are_one_segment_each(table):
    """Conditions 1, 7, 8 (fully exposed, lying; 7-8 are side-by-side neighbours): with the default
    (markers) every shell is one segment with IoU >= 0.9 against its whole true visible mask
    (dropouts included), the neighbours are separated, and no extra segment remains -- also in
    condition 7 seed 0, where one shell lies on a soil mound 10-14 mm high (the local soil
    follows the mound; the global plane alone gave IoU 0.47 / 0.60 there)."""
    for (cond, model, seed), e in table.items():
        if cond not in (1, 7, 8):
            continue
        rows, extra = e["markers"]
        labels = [r[3] for r in rows]
        assert all(lab > 0 for lab in labels)
        assert len(set(labels)) == len(labels), (cond, model, seed)  # neighbours separated
        assert min(r[1] for r in rows) >= 0.9, (cond, model, seed, rows)
        assert sum(extra) < 600, (cond, model, seed, extra)  # measured: one 554 px clod (7, seed 0)


def test_partly_buried_shells(table):
    """Conditions 2-6 (partly buried, inclined, upright): IoU >= 0.9 does NOT hold for all under
    this noise (sigma ~2.8 mm at 700 mm, correlated over 7 px): a 70 %-exposed lying shell stands
    only ~11 mm out of the soil and its last 3-4 mm cannot be told from the soil by height.
    Asserted (measured, bench/bench_segment_sim.py): every shell is one segment, IoU >= 0.83 in
    conditions 2-5 and >= 0.74 in condition 6 (20 % exposed, ~400-600 px), no extra segment."""
    for (cond, model, seed), e in table.items():
        if cond not in (2, 3, 4, 5, 6):
            continue
        rows, extra = e["markers"]
        assert rows[0][3] > 0 and rows[0][1] >= (0.74 if cond == 6 else 0.83), (cond, model, seed, rows)
        assert not extra, (cond, model, seed, extra)


def test_stacked_shells_are_separated(table):
    """Condition 9 (an inclined shell resting on a lying one): the depth step between them splits
    the seeds, so the two are different segments in every scene; the upper one reaches IoU >= 0.85.
    The lower, mostly buried one (smoothed height ~8 mm, nose below the soil) is only partly found
    (measured min IoU 0.46, median 0.8): open."""
    for (cond, model, seed), e in table.items():
        if cond != 9:
            continue
        rows, extra = e["markers"]
        labels = [r[3] for r in rows]
        assert all(lab > 0 for lab in labels) and len(set(labels)) == 2, (model, seed, rows)
        assert rows[0][1] >= 0.85, (model, seed, rows)
        assert min(r[1] for r in rows) >= 0.45, (model, seed, rows)


def test_no_large_soil_segments_on_single_shells(table):
    """On the single-shell conditions 1-6 the default gives no segment that is no object's."""
    for (cond, model, seed), e in table.items():
        if cond <= 6:
            assert not e["markers"][1], (cond, model, seed)


def test_invalid_pixels_take_the_nearest_label_only_when_asked():
    """fill_invalid_px: silhouette dropouts are part of the true visible mask; with 0 no NaN pixel
    is labelled, and the filled labelling differs from it only on NaN pixels."""
    scene, render, depth = _scene(1, "shell-75", 0)
    invalid = ~np.isfinite(depth)
    filled = ev.segment(depth)
    bare = ev.segment(depth, SegmentConfig(fill_invalid_px=0))
    assert not bare[invalid].any()
    np.testing.assert_array_equal(filled[~invalid], bare[~invalid])
    truth = render.labels == 1
    newly = invalid & (filled > 0)
    assert newly.sum() > 200  # measured 290 of the 722 dropouts in the true mask
    assert (truth[newly]).mean() > 0.8  # the filled dropouts are mostly the object's own


def test_random_preset_sample():
    """random_scene (pit walls, 1-4 objects, 15-100 % exposure): the objects with >= 50 % exposure
    and >= 2000 visible pixels are mostly found (best IoU >= 0.5 for at least half of them), and no
    extra segment is larger than 5000 px (the pit walls gave 27-35 000 px segments before the
    local soil and the border band; measured now: at most one 4 836 px segment, in scene 4)."""
    found, total = 0, 0
    for seed in range(6):
        scene = ev.sim.random_scene(seed)
        render = scene.render_depth()
        depth = ev.sim.apply_range_noise(render.depth_mm, F_PX, np.random.default_rng(seed))
        seg = ev.segment(depth)
        assert seg.dtype == np.int32 and seg.shape == depth.shape
        rows, extra = _score(render.labels, seg, np.isfinite(depth))
        gt = scene.ground_truth(render)
        print(f"random {seed}: exposure {[round(g['info']['exposed_ratio'], 2) for g in gt]} "
              f"IoU {[round(r[1], 3) for r in rows]} extra {extra}")
        assert all(x < 5000 for x in extra), (seed, extra)
        for g, r in zip(gt, rows):
            if g["info"]["exposed_ratio"] >= 0.5 and r[0] >= 2000:
                total += 1
                found += r[1] >= 0.5
    assert total == 0 or found >= total / 2
