"""Segmentation quality on the simulator (issue 4 acceptance), per paper condition. Prints a table;
asserts nothing.

    .venv/bin/python bench/bench_segment_sim.py [--seeds 0 1] [--random 6]

Scenes: ev.sim.paper_scene(condition, type, seed) for conditions 1-9, both shell types, with the
paper rig's range noise (ev.sim.apply_range_noise, f = 513.5 px), as tests/python/test_segment_sim.py.
IoU of an object = |S ∩ T| / |S ∪ T| of its best segment S against the simulator's true visible
mask T (all of its pixels, dropouts included); "valid" restricts both to pixels with depth.
Columns per method: IoU min / median over the objects with >= 20 % exposure, the number of them
below 0.9, objects sharing a segment with another (merged), and the pixels of segments that are
no object's best (extra). Methods: the default (soil_height + markers), soil_height + paper, the
paper's own pipeline (nearest_fraction + paper), and "identify": `ev.identify(...).object_labels`
with the default configuration (each detection's fitted body rendered back, cut by the soil and by
nearer surfaces; an object without a detection scores 0).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

import excavision as ev
from excavision.config import SegmentConfig

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "python"))
from test_segment_sim import F_PX, _scene, _score  # noqa: E402

METHODS = {
    "default": SegmentConfig(),
    "soil+paper": SegmentConfig(method="paper"),
    "paper": SegmentConfig(method="paper", seed_rule="nearest_fraction"),
    "identify": None,  # object_labels of ev.identify
}


def _labels(name: str, cfg, depth: np.ndarray, camera) -> np.ndarray:
    if cfg is None:
        return ev.identify(depth, camera, ev.Catalog.builtin(), ev.Config()).object_labels
    return ev.segment(depth, cfg)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--random", type=int, default=6, help="random-preset scenes (seeds 0..N-1)")
    ap.add_argument("--methods", nargs="+", default=list(METHODS))
    args = ap.parse_args()
    methods = {k: METHODS[k] for k in args.methods}
    stats = {m: {c: [] for c in range(1, 10)} for m in methods}
    merged = {m: {c: 0 for c in range(1, 10)} for m in methods}
    extra = {m: {c: 0 for c in range(1, 10)} for m in methods}
    for cond in range(1, 10):
        for model in ("shell-75", "shell-90"):
            for seed in args.seeds:
                scene, render, depth = _scene(cond, model, seed)
                valid = np.isfinite(depth)
                gt = scene.ground_truth(render)
                for name, cfg in methods.items():
                    seg = _labels(name, cfg, depth, scene.camera)
                    rows, ex = _score(render.labels, seg, valid)
                    labs = [r[3] for r in rows]
                    merged[name][cond] += sum(1 for lab in labs if lab > 0 and labs.count(lab) > 1)
                    extra[name][cond] += sum(ex)
                    for g, r in zip(gt, rows):
                        if g["info"]["exposed_ratio"] >= 0.2 - 1e-9:
                            stats[name][cond].append((r[1], r[2]))
    head = "cond | " + " | ".join(f"{m:^38s}" for m in methods)
    sub = "     | " + " | ".join(f"{'IoU min/med':>11s} {'valid':>9s} {'<0.9':>4s} {'mrg':>3s} {'extra px':>8s}"
                                 for _ in methods)
    print(head)
    print(sub)
    for cond in range(1, 10):
        cells = []
        for m in methods:
            v = np.array(stats[m][cond])
            cells.append(f"{v[:, 0].min():.3f}/{np.median(v[:, 0]):.3f} {v[:, 1].min():.2f}/{np.median(v[:, 1]):.2f} "
                         f"{int((v[:, 0] < 0.9).sum()):2d}/{len(v):<2d}{merged[m][cond]:3d} {extra[m][cond]:8d}")
        print(f"{cond:4d} | " + " | ".join(cells))
    allv = {m: np.array([x for c in range(1, 10) for x in stats[m][c]]) for m in methods}
    print("all  | " + " | ".join(f"{v[:, 0].min():.3f}/{np.median(v[:, 0]):.3f} {'':9s} {int((v[:, 0] < 0.9).sum()):2d}/{len(v):<3d}"
                                 f"{'':14s}" for v in allv.values()))
    if args.random:
        print(f"random preset, seeds 0..{args.random - 1}: per scene exposure, best IoU, extra segments (px)")
        for seed in range(args.random):
            scene = ev.sim.random_scene(seed)
            render = scene.render_depth()
            depth = ev.sim.apply_range_noise(render.depth_mm, F_PX, np.random.default_rng(seed))
            gt = scene.ground_truth(render)
            line = [f"  {seed}: exposure {[round(g['info']['exposed_ratio'], 2) for g in gt]}"]
            for name, cfg in methods.items():
                rows, ex = _score(render.labels, _labels(name, cfg, depth, scene.camera), np.isfinite(depth))
                line.append(f"{name}: IoU {[round(r[1], 2) for r in rows]} extra {ex}")
            print("\n      ".join(line))


if __name__ == "__main__":
    main()
