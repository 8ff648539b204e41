"""Speed of the trinocular SAD matcher against OpenCV StereoBM, measured in the same run.

640 x 480, 64 disparities, 15 x 15 window, one thread on both sides (cv2.setNumThreads(1) and
MatchOptions.threads = 1): trinocular (both pairs summed, Okutomi-Kanade) vs StereoBM on one pair
(goal: ratio <= 1.0), our binocular mode vs StereoBM, and two-thread scaling. Prints ratios only;
timings on a shared machine are noisy, so each figure is the best of several runs (CPU time for
the one-thread figures, wall time for the scaling).

    .venv/bin/python bench/bench_stereo.py [--repeats 7] [--no-slanted]

The slanted-plane refinement (stereo.slanted_refinement) works only near discontinuities and
holes, which the fronto-parallel scene has none of: its cost is measured separately on one of the
simulator's paper scenes (two shells on soil), range image with and without it (it is on by default
in the range image, StereoConfig; the matcher figures above are without it).
"""
from __future__ import annotations

import argparse
import time

import cv2
import numpy as np

import excavision as ev
from excavision import _core


def scene(w: int = 640, h: int = 480, d: int = 40, seed: int = 0):
    """A random-texture fronto-parallel scene: camera 1 sees it at u - d, camera 2 at v - d."""
    rng = np.random.default_rng(seed)
    big = cv2.GaussianBlur(rng.integers(0, 256, (h + d, w + d)).astype(np.float32), (0, 0), 1.2)
    big = cv2.normalize(big, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    ref = big[:h, :w].copy()
    horiz = big[:h, d:d + w].copy()   # horiz(u - d) = ref(u)
    vert = big[d:d + h, :w].copy()    # vert(v - d) = ref(v)
    return ref, horiz, vert


def best_of(fn, repeats: int, clock=time.process_time) -> float:
    """Best time of `repeats` runs. One-thread figures use process CPU time (robust to other jobs
    on a shared machine); the thread-scaling figures need wall time (CPU time sums the threads)."""
    fn()
    times = []
    for _ in range(repeats):
        t = clock()
        fn()
        times.append(clock() - t)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--no-slanted", action="store_true", help="skip the slanted refinement figures")
    args = ap.parse_args()
    ref, horiz, vert = scene()
    nd, block = 64, 15
    cv2.setNumThreads(1)
    bm = cv2.StereoBM_create(numDisparities=nd, blockSize=block)
    t_bm = best_of(lambda: bm.compute(ref, horiz), args.repeats)

    def opts(threads: int) -> _core.MatchOptions:
        o = _core.MatchOptions()
        o.block_size = block
        o.threads = threads
        return o

    def tri(threads: int):
        return lambda: _core.match_multibaseline(ref, [horiz, vert], ["horizontal", "vertical"], [1.0, 1.0],
                                                 0, nd, opts(threads))

    t_tri1 = best_of(tri(1), args.repeats)
    # The whole range image as identify --source stereo runs it (rig check, matcher, window-bias
    # correction, depth): the paper rig seen from 650 mm, the same images.
    cam = ev.Camera.paper_rig()
    rig = ev.stereo.Rig.from_cameras([cam] + [ev.Camera(cam.K, cam.width, cam.height, cam.R_w2c, cam.t_w2c - o)
                                              for o in (np.array([100.0, 0, 0]), np.array([0, 100.0, 0]))])
    cfg = ev.config.StereoConfig(min_depth_mm=51350.0 / 63.0, max_depth_mm=51350.0 / 2.0, slanted_refinement=False)
    t_range1 = best_of(lambda: ev.stereo.range_from_trinocular([ref, horiz, vert], rig, cfg, threads=1),
                       args.repeats)
    t_bin1 = best_of(lambda: ev.stereo.match_pair(ref, horiz, 0, nd, block_size=block, threads=1), args.repeats)
    wall1 = best_of(tri(1), 3 * args.repeats, time.perf_counter)
    wall2 = best_of(tri(2), 3 * args.repeats, time.perf_counter)
    print(f"640x480, {nd} disparities, {block}x{block}, best of {args.repeats}")
    print(f"cv2.StereoBM one pair, 1 thread      : {t_bm * 1e3:7.2f} ms")
    print(f"ours binocular, 1 thread             : {t_bin1 * 1e3:7.2f} ms   ratio to StereoBM {t_bin1 / t_bm:5.2f}")
    print(f"ours trinocular (both pairs), 1 thr. : {t_tri1 * 1e3:7.2f} ms   ratio to StereoBM {t_tri1 / t_bm:5.2f}"
          "   (goal <= 1.0)")
    print(f"ours range image (+ correction), 1 : {t_range1 * 1e3:7.2f} ms   ratio to StereoBM {t_range1 / t_bm:5.2f}"
          "   (identify --source stereo)")
    print(f"ours trinocular wall, 1 / 2 threads  : {wall1 * 1e3:7.2f} / {wall2 * 1e3:.2f} ms   scaling "
          f"{wall1 / wall2:5.2f}x   (goal >= 1.7; needs two idle cores)")
    if args.no_slanted:
        return
    from excavision.sim.dataset import preset_scenes

    for k, (sid, _, sc) in enumerate(preset_scenes("paper", 1, 0)):
        if k == 7:  # scene 8 of the paper preset
            break
    images, srig = sc.render_stereo(), sc.rig()
    on = ev.Config(stereo={"slanted_refinement": True})  # the default
    off = ev.Config(stereo={"slanted_refinement": False})
    t_p0 = best_of(lambda: ev.stereo.range_from_trinocular(images, srig, off, threads=1), args.repeats)
    t_p1 = best_of(lambda: ev.stereo.range_from_trinocular(images, srig, on, threads=1), args.repeats)
    w_p1 = best_of(lambda: ev.stereo.range_from_trinocular(images, srig, on, threads=1), args.repeats, time.perf_counter)
    w_p2 = best_of(lambda: ev.stereo.range_from_trinocular(images, srig, on, threads=2), args.repeats, time.perf_counter)
    print(f"paper scene {sid}, range image, 1 thread : {t_p0 * 1e3:7.2f} ms   ratio to StereoBM {t_p0 / t_bm:5.2f}")
    print(f"  + slanted refinement, 1 thread     : {t_p1 * 1e3:7.2f} ms   ratio to StereoBM {t_p1 / t_bm:5.2f}"
          f"   (refinement alone {(t_p1 - t_p0) / t_bm:5.2f})")
    print(f"  + slanted refinement wall, 1 / 2 thr.: {w_p1 * 1e3:7.2f} / {w_p2 * 1e3:.2f} ms   scaling {w_p1 / w_p2:5.2f}x")


if __name__ == "__main__":
    main()
