"""One `fuse` update with 3 hypotheses (2 candidates + other) on one and on two scan lines.
Goal (issue 8): <= 0.2 s. Prints times; no assertions.   python bench/bench_metalfinder.py"""
import time

import numpy as np

import excavision as ev
from excavision import metalfinder as mf

cat = ev.Catalog.builtin()
shell = cat[1]
det = mf.Detector()
nose = np.array([0.0, 0.0, -20.0])
cands = []
for phi in (0.0, np.radians(30)):
    into = np.array([np.cos(-0.26) * np.cos(phi), np.cos(-0.26) * np.sin(phi), np.sin(-0.26)])
    cands.append({"position_mm": list(nose + 0.5 * shell.length_mm * into), "axis": list(-into), "weight": 0.5})
detection = {"obj_id": 1, "covariance": np.diag([9, 9, 9, 4e-4, 4e-4]).tolist(), "candidates": cands,
             "position_mm": cands[0]["position_mm"], "axis": cands[0]["axis"]}
hyps = mf.hypotheses_from_detection(detection, cat)
rng = np.random.default_rng(0)
t0 = time.perf_counter()
plan = mf.plan(hyps, det, n_lines=2)
t_plan = time.perf_counter() - t0
lines = [np.array(line) for line in plan["lines"]]
for n in (1, 2):
    r = mf.simulate_readings(lines[:n], mf.shell_target(hyps[0]), det, rng)
    times = []
    for _ in range(10):
        t0 = time.perf_counter()
        mf.fuse(hyps, r, det)
        times.append(time.perf_counter() - t0)
    print(f"fuse, 3 hypotheses, {n} line(s), {len(r.value)} readings: median {1e3 * np.median(times):.1f} ms "
          f"(goal 200 ms, ratio {np.median(times) / 0.2:.2f})")
print(f"plan 2 lines: {1e3 * t_plan:.0f} ms")
