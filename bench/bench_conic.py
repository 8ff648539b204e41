"""Speed of conic fitting: µs per fit of ev.fit_conic (each method) on 100 points of a noisy
half-arc of a 37.5 mm circle (a shell slice), against cv2.fitEllipseAMS / fitEllipseDirect on
the same points, measured in the same run: best of several batches of thread CPU time, Python
call overhead included.
No assertions: run `python bench/bench_conic.py`."""
from __future__ import annotations

import time

import cv2
import numpy as np

import excavision as ev


def per_call_us(fn, batches: int = 15, calls: int = 2000) -> float:
    """Best per-call thread CPU time: one thread's cost, robust to a machine shared with other
    jobs (wall-clock time on a loaded machine includes time spent descheduled)."""
    best = float("inf")
    for _ in range(batches):
        t0 = time.thread_time()
        for _ in range(calls):
            fn()
        best = min(best, (time.thread_time() - t0) / calls)
    return best * 1e6


def main() -> None:
    rng = np.random.default_rng(0)
    t = np.linspace(0, np.pi, 100)
    pts = np.c_[37.5 * np.cos(t), 37.5 * np.sin(t)] + rng.normal(0, 0.3, (100, 2))
    pts32 = pts.astype(np.float32)
    ams = per_call_us(lambda: cv2.fitEllipseAMS(pts32))
    direct = per_call_us(lambda: cv2.fitEllipseDirect(pts32))
    print(f"OpenCV {cv2.__version__}: fitEllipseAMS {ams:7.2f} us   fitEllipseDirect {direct:7.2f} us  (100 points)")
    for method in ("hyper", "ls", "taubin", "renormalization", "fns", "geometric", "circle"):
        us = per_call_us(lambda: ev.fit_conic(pts, method), calls=1000 if method != "geometric" else 300)
        c = ev.fit_conic(pts, method)
        print(f"excavision {method:16s} {us:7.2f} us  ratio to AMS {us / ams:5.2f}  (iterations {c.iterations})")
    us = per_call_us(lambda: ev.fit_conic(pts, "circle", radius=37.5))
    print(f"excavision {'circle r=37.5':16s} {us:7.2f} us  ratio to AMS {us / ams:5.2f}")


if __name__ == "__main__":
    main()
