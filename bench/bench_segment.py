"""Segmentation speed and quality (paper Section 4.3). Prints numbers and ratios; asserts nothing.

    .venv/bin/python bench/bench_segment.py [--repeat 30]

Speed, 640 x 480, one thread: `ev.segment` (validation + histogram seeds + dynamic-threshold
watershed + smoothing/labelling) against `skimage.segmentation.watershed` flooding the same depth
from the same seed pixels, and against `cv2.watershed` on the same image as 8-bit BGR with the same
seeds. Times are CPU time of this process (time.process_time), so a library that used more threads
would be charged for all of them; thread pools are also set to one thread.
Quality: the mOSD Kinect clouds learn33/learn40 in the table view of tests/python/test_segment.py:
best IoU per object, adjusted Rand index, over-/under-segmentation counts, both methods.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENCV_FOR_THREADS_NUM", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402
from skimage.segmentation import watershed as sk_watershed  # noqa: E402

import excavision as ev  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests" / "python"))
from test_segment import KINECT_SEGMENT, table_view_depth  # noqa: E402

cv2.setNumThreads(1)


def paper_scene(rng: np.random.Generator) -> np.ndarray:
    """640 x 480 paper rig: three shells (R 37.5 / 45 mm) partly buried in rough soil at 700 mm."""
    px_mm = 700.0 / 513.5
    yy, xx = np.mgrid[:480, :640]
    height = rng.normal(0.0, 0.7, (480, 640))
    for y0, x0, x1, r, zc in [(110, 60, 300, 37.5, 0.0), (250, 280, 560, 45.0, -10.0), (390, 80, 330, 37.5, 5.0)]:
        dy = (yy - y0) * px_mm
        inside = (np.abs(dy) < r) & (xx >= x0) & (xx <= x1)
        h = np.where(inside, zc + np.sqrt(np.clip(r * r - dy * dy, 0, None)), 0.0)
        height = np.maximum(height, h)
    return (700.0 - height).astype(np.float32)


def cpu_ms(fn, repeat: int) -> float:
    fn()
    times = []
    for _ in range(repeat):
        t = time.process_time()
        fn()
        times.append(time.process_time() - t)
    return 1e3 * float(np.median(times))


def bench_speed(name: str, depth: np.ndarray, cfg: ev.Config, repeat: int) -> None:
    paper_seeds = cfg.segment.model_copy(update={"seed_rule": "nearest_fraction"})
    pts = ev.segmentation.seeds(depth, paper_seeds).points  # the paper pipeline's seeds
    valid = np.isfinite(depth)
    markers = np.zeros(depth.shape, np.int32)
    markers[pts[:, 1], pts[:, 0]] = np.arange(1, len(pts) + 1)
    filled = np.where(valid, depth, np.nanmax(depth)).astype(np.float64)
    lo, hi = np.nanmin(depth), np.nanmax(depth)
    gray = np.clip((filled - lo) / max(hi - lo, 1e-6) * 255.0, 0, 255).astype(np.uint8)
    bgr = cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)

    # The speed criterion is for seeds + the paper's dynamic watershed: the paper's
    # pipeline (histogram seeds, nearest_fraction). The default (soil-height seeds + markers) and
    # soil-height seeds + the dynamic watershed are timed as well.
    paper = cfg.model_copy(deep=True)
    paper.segment.method, paper.segment.seed_rule = "paper", "nearest_fraction"
    soil_paper = cfg.model_copy(deep=True)
    soil_paper.segment.method, soil_paper.segment.seed_rule = "paper", "soil_height"
    default = cfg.model_copy(deep=True)
    default.segment.method, default.segment.seed_rule = "markers", "soil_height"
    t_ours = cpu_ms(lambda: ev.segment(depth, paper), repeat)
    t_default = cpu_ms(lambda: ev.segment(depth, default), repeat)
    t_soil_paper = cpu_ms(lambda: ev.segment(depth, soil_paper), repeat)
    t_dws = cpu_ms(lambda: ev.segmentation.dynamic_watershed(depth, pts, paper_seeds), repeat)
    t_sk = cpu_ms(lambda: sk_watershed(filled, markers, mask=valid), max(3, repeat // 5))
    t_cv = cpu_ms(lambda: cv2.watershed(bgr, markers.copy()), repeat)
    t_vs = cpu_ms(lambda: ev.watershed(filled, markers, mask=valid), max(3, repeat // 5))
    print(f"{name}: {len(pts)} seeds, {valid.sum()} valid px")
    print(f"  ev.segment, paper (histogram seeds + dynamic watershed) {t_ours:7.2f} ms")
    print(f"  skimage.segmentation.watershed         {t_sk:7.2f} ms   ratio skimage/paper = {t_sk / t_ours:5.1f}")
    print(f"  cv2.watershed                          {t_cv:7.2f} ms   ratio cv2/paper     = {t_cv / t_ours:5.1f}")
    print(f"  ev.segment, default (soil_height + markers)        {t_default:7.2f} ms   "
          f"skimage/it = {t_sk / t_default:4.1f}  cv2/it = {t_cv / t_default:4.1f}")
    print(f"  ev.segment, soil_height + paper                    {t_soil_paper:7.2f} ms   "
          f"skimage/it = {t_sk / t_soil_paper:4.1f}  cv2/it = {t_cv / t_soil_paper:4.1f}")
    print(f"  dynamic watershed alone (given seeds)  {t_dws:7.2f} ms   ratio skimage/it   = {t_sk / t_dws:5.1f}")
    print(f"  ev.watershed (Vincent-Soille, same)    {t_vs:7.2f} ms   ratio skimage/ev.watershed = {t_sk / t_vs:5.1f}")


ari = ev.segmentation.adjusted_rand_index


def quality(name: str, depth: np.ndarray, objects: np.ndarray) -> None:
    valid = np.isfinite(depth)
    ids = [j for j in np.unique(objects[objects > 0]) if (objects == j).sum() > 500]
    for method, rule in (("paper", "nearest_fraction"), ("markers", "nearest_fraction"),
                         ("paper", "soil_height"), ("markers", "soil_height")):
        cfg = ev.Config()
        cfg.segment.method = method
        cfg.segment.seed_rule = rule
        cfg.segment.soil_window_px = KINECT_SEGMENT["soil_window_px"]  # objects up to ~150 px wide
        labels = ev.segment(depth, cfg)
        ious, over = [], 0
        for j in ids:
            m = objects == j
            ks, counts = np.unique(labels[m], return_counts=True)
            ious.append(max([(m & (labels == k)).sum() / (m | (labels == k)).sum() for k in ks if k > 0] or [0.0]))
            over += int(((ks > 0) & (counts >= 0.1 * m.sum())).sum() >= 2)
        under = 0
        for k in range(1, labels.max() + 1):
            lk = labels == k
            covered = [j for j in ids if (lk & (objects == j)).sum() >= 0.1 * (objects == j).sum()]
            under += int(len(covered) >= 2)
        table_fp = float((labels[(objects == 0) & valid] > 0).mean())
        print(f"  {name} {method:7s} {rule:16s}: labels {labels.max():2d}  IoU per object "
              + " ".join(f"{j}:{v:.3f}" for j, v in zip(ids, ious))
              + f"  ARI {ari(objects[valid], labels[valid]):.3f}  over-seg {over}  under-seg {under}"
              + f"  table px labelled {100 * table_fp:.1f} %")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=30)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    cfg = ev.Config()
    cfg.segment.nearest_fraction = 0.1  # the three shells fill 13 % of the view
    print("== speed (CPU ms, median)")
    bench_speed("paper-rig scene 640x480", paper_scene(rng), cfg, args.repeat)
    shared = REPO.parent / "shared" / "data" / "pcl"
    clouds = {n: ev.io.read_cloud(shared / f"{n}.pcd") for n in ("learn33", "learn40")}
    kcfg = ev.Config()
    kcfg.segment.soil_window_px = KINECT_SEGMENT["soil_window_px"]
    bench_speed("Kinect learn33 table view 640x480", table_view_depth(clouds["learn33"]), kcfg, args.repeat)
    print("== quality on mOSD Kinect clouds (objects = label // 10, > 500 px)")
    for n, cloud in clouds.items():
        labels = cloud.label_image().astype(np.int64)
        quality(n, table_view_depth(cloud), np.where(labels >= 10, labels // 10, 0))


if __name__ == "__main__":
    main()
