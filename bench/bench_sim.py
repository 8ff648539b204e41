"""Simulator timings (issue 3): depth render and three stereo renders of a 640x480 two-object scene.

Goals from the issue: < 100 ms depth, < 400 ms for the three stereo images. Prints numbers (median
of repeats) and, as the peer measured in the same run, a numpy ray-plane depth of the same pixels
(the least work any renderer of this image can do). No assertions.

    .venv/bin/python bench/bench_sim.py [--repeats N]
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np

import excavision as ev


def median_ms(fn, repeats: int) -> tuple[float, float]:
    """(wall, CPU summed over threads) median milliseconds; CPU shows the work when the machine
    is shared and the wall clock is not ours."""
    fn()  # warm-up
    ts, cs = [], []
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        fn()
        ts.append(time.perf_counter() - t)
        cs.append(time.process_time() - c)
    return 1e3 * float(np.median(ts)), 1e3 * float(np.median(cs))


def numpy_plane_depth(cam: ev.Camera) -> np.ndarray:
    K = np.asarray(cam.K)
    v, u = np.mgrid[0:cam.height, 0:cam.width]
    d = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones(u.shape)], -1) @ np.asarray(cam.R_w2c)
    return (-np.asarray(cam.center_world)[2] / d[..., 2]).astype(np.float32)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    t = time.perf_counter()
    scene = ev.sim.paper_scene(8, 2, seed=1)  # two 90 mm shells on rough soil with clods
    build_ms = 1e3 * (time.perf_counter() - t)
    models = [o.model for o in scene.objects]
    poses = [o.pose_m2w for o in scene.objects]
    cam = scene.camera
    depth_ms = median_ms(lambda: ev._core.sim.render(cam, scene.soil, models, poses, False), args.repeats)
    geom_ms = median_ms(lambda: scene.render_depth(), args.repeats)
    stereo_ms = median_ms(lambda: scene.render_stereo(), args.repeats)
    gt_ms = median_ms(lambda: scene.ground_truth(), max(1, args.repeats // 2))
    peer_ms = median_ms(lambda: numpy_plane_depth(cam), args.repeats)
    print(f"scene: paper condition 8, two shell-90, {cam.width}x{cam.height}, soil {scene.soil}")
    print(f"threads: OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}, cpus={os.cpu_count()}")
    print(f"load average: {os.getloadavg()[0]:.2f}")
    print(f"{'':34s} {'wall ms':>8s} {'cpu ms':>8s}")
    print(f"scene build (placement, burial)   {build_ms:8.1f}")
    print(f"depth + labels                    {depth_ms[0]:8.1f} {depth_ms[1]:8.1f}   (goal < 100 ms)")
    print(f"depth + labels + points/normals   {geom_ms[0]:8.1f} {geom_ms[1]:8.1f}")
    print(f"three stereo images (with noise)  {stereo_ms[0]:8.1f} {stereo_ms[1]:8.1f}   (goal < 400 ms)")
    print(f"ground truth (visibility renders) {gt_ms[0]:8.1f} {gt_ms[1]:8.1f}")
    print(f"peer: numpy ray-plane depth       {peer_ms[0]:8.1f} {peer_ms[1]:8.1f}   "
          f"depth/peer (wall) = {depth_ms[0] / peer_ms[0]:.2f}")


if __name__ == "__main__":
    main()
