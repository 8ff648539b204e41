"""Speed of `ev.identify` (issue 6 acceptance: whole identify on a 640x480 depth image with two
objects <= 10 ms, one thread). Prints the per-stage times of `Result.stage_ms` and the whole call,
as CPU time (time.process_time), best of --repeat, for one object (paper condition 1) and two
objects (conditions 7 and 8), with and without the segmentation (true labels), and the ratio to
the 10 ms goal. Asserts nothing.

    OMP_NUM_THREADS=1 .venv/bin/python bench/bench_identify.py [--repeat 7] [--seed 0] [--model shell-75]
    .venv/bin/python bench/bench_identify.py --dump DIR   # writes DIR/cond<c>/ for bench/cpp/bench_identify
                                                          # and bench/cpp/bench_axis_pcl

The stage times inside `stage_ms` are wall times of the best (lowest CPU) repeat; on a loaded
machine they can exceed the CPU time. `visible` is the visible-pixel labelling and the stack
check after the fits (`Result.object_labels`); `other` is the whole call's CPU time less every
timed stage (segment, backproject, fit_and_match, visible): input checks, label compaction,
bounding boxes, the protrusion gate, the result's conversion to Python (on a loaded machine the
stages' wall times can push it below zero).
"""
from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

# One thread (set before numpy / OpenCV / the native module load). CPU time counts every thread anyway.
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENCV_FOR_THREADS_NUM", "1")

import numpy as np  # noqa: E402

import excavision as ev  # noqa: E402

GOAL_MS = 10.0
F_PX = 513.5  # the paper rig's focal length (the simulator's range noise model)


def scene_depth(condition: int, model: str, seed: int):
    scene = ev.sim.paper_scene(condition, model, seed=seed)
    r = scene.render_depth()
    depth = ev.sim.apply_range_noise(r.depth_mm, F_PX, np.random.default_rng(seed))
    return scene, r, depth


def best_of(fn, repeat: int):
    best_cpu, best_res = float("inf"), None
    for _ in range(repeat):
        t0 = time.process_time()
        res = fn()
        dt = 1e3 * (time.process_time() - t0)
        if dt < best_cpu:
            best_cpu, best_res = dt, res
    return best_cpu, best_res


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--model", default="shell-75")
    ap.add_argument("--dump", help="write the scenes (depth, true labels, camera) for bench/cpp/bench_identify")
    args = ap.parse_args()
    if args.dump:
        for cond in (1, 7, 8):
            scene, r, depth = scene_depth(cond, args.model, args.seed)
            out = Path(args.dump) / f"cond{cond}"
            out.mkdir(parents=True, exist_ok=True)
            np.ascontiguousarray(depth, dtype=np.float32).tofile(out / "depth.f32")
            np.ascontiguousarray(r.labels, dtype=np.int32).tofile(out / "labels.i32")
            c = scene.camera
            nums = [c.width, c.height, *np.asarray(c.K).ravel(), *np.asarray(c.R_w2c).ravel(), *np.asarray(c.t_w2c).ravel()]
            (out / "camera.txt").write_text(" ".join(repr(float(x)) if i > 1 else str(int(x)) for i, x in enumerate(nums)) + "\n")
            # per label k + 1 (true labels): the true axis (world), for bench/cpp/bench_axis_pcl
            (out / "truth.txt").write_text("".join(f"{k + 1} " + " ".join(repr(float(a)) for a in g["info"]["axis"]) + "\n"
                                                   for k, g in enumerate(scene.ground_truth(r))))
            print(f"wrote {out}")
        return
    stages = ("segment", "backproject", "fit_and_match", "fit_cylinder", "slide", "refine", "visible")
    outer = ("segment", "backproject", "fit_and_match", "visible")  # disjoint; the rest is "other"
    print(f"ev.identify, 640x480, {args.model}, seed {args.seed}, CPU ms best of {args.repeat} (stages: wall ms)")
    print(f"{'scene':34s} {'labels':6s} {'objs':>4s} {'found':>5s} "
          + " ".join(f"{s:>13s}" for s in stages) + f" {'other':>7s} {'whole (CPU)':>11s} {'/ 10 ms':>7s}")
    for cond in (1, 7, 8):
        scene, r, depth = scene_depth(cond, args.model, args.seed)
        assert depth.shape == (480, 640), depth.shape
        n_obj = len(scene.ground_truth(r))
        cfg = ev.Config()
        cfg.match.min_protrusion_mm = 5.0  # as the calibration benches with true labels
        for labels_name, labels in (("true", r.labels), ("own", None)):
            c = cfg if labels is not None else ev.Config()
            cpu, res = best_of(lambda: ev.identify(depth, scene.camera, config=c, labels=labels), args.repeat)
            cells = " ".join(f"{res.stage_ms.get(s, float('nan')):13.2f}" for s in stages)
            other = cpu - sum(res.stage_ms.get(s, 0.0) for s in outer)
            name = f"cond {cond}: {ev.sim.PAPER_CONDITIONS[cond][0]}"[:34]
            print(f"{name:34s} {labels_name:6s} {n_obj:4d} {len(res.detections):5d} {cells} {other:7.2f} {cpu:11.2f} "
                  f"{cpu / GOAL_MS:6.2f}x")


if __name__ == "__main__":
    main()
