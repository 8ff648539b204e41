"""How far per-pixel pair selection could take the silhouette goal (issue 7): bounds, not a method.

    .venv/bin/python bench/stereo_view_oracle.py [--count 1] [--seed 0] [--cache /tmp/x.npz] [--raw] [key=value ...]

On the simulator's paper scenes (as bench/stereo_sim_accuracy.py, same silhouette band, same
occlusion classes from the true disparity), the same matcher is run three times: both pairs
(T, the range image), the horizontal pair alone (H) and the vertical pair alone (V). Printed per
class, missing + wrong (> 1 px off), and the ratio against H (the goal's denominator):
- "class oracle": T, except H where the truth says only the vertical pair is occluded and V where
  only the horizontal one is, i.e. a view selection that always knows which pair is occluded;
- "any of 3": a pixel is bad only when T, H and V are all bad (a selector that always picks a
  right answer among the three, when there is one; its bad pixels are printed as missing).
The class oracle is the ceiling of occlusion-robust pair combination (Kang, Szeliski & Chai 2001;
Nakamura et al. 1996) as long as the classes "neither" and "both" keep T's counts.
With --raw, the plain SAD result (no slanted refinement, no window correction).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

import excavision as ev
from excavision import _core

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "python"))
from _stereo_scenes import add_scene_arguments, occluded, scenes_from_arguments, silhouette_band  # noqa: E402

NAMES = ("neither", "horizontal", "vertical", "both")


def main() -> None:
    ap = argparse.ArgumentParser()
    add_scene_arguments(ap)
    ap.add_argument("--raw", action="store_true", help="plain SAD (no refinement, no window correction)")
    a = ap.parse_args()
    scenes, over = scenes_from_arguments(a)
    if a.raw:
        over.update(slanted_refinement="false", window_correction="false")
    config = ev.Config(stereo=over)
    cfg = config.stereo
    opt = _core.MatchOptions.from_config(config.to_native().stereo)
    rows = {k: {c: [0, 0] for c in NAMES} for k in ("both pairs", "horizontal", "vertical", "class oracle", "any of 3")}
    for si, s in enumerate(scenes):
        cams, depth, labels, ims = s["rig"], s["depth"], s["labels"], s["images"]
        f = cams[0].K[0, 0]
        fb = f * 100.0
        dmin = int(np.floor(fb / cfg.max_depth_mm)) - 1  # as disparity_range_for_depth
        nd = int(np.ceil(fb / cfg.min_depth_mm)) + 1 - dmin + 1
        T = _core.match_multibaseline(ims[0], [ims[1], ims[2]], ["horizontal", "vertical"], [1.0, 1.0], dmin, nd, opt)
        H = _core.match_multibaseline(ims[0], [ims[1]], ["horizontal"], [1.0], dmin, nd, opt)
        V = _core.match_multibaseline(ims[0], [ims[2]], ["vertical"], [1.0], dmin, nd, opt)
        if si == 0:  # the same matcher as the range image (the paper rig needs no rectification)
            z, _ = ev.stereo.range_from_trinocular(ims, cams, config)
            assert np.array_equal(np.isfinite(z), np.isfinite(T)), "T differs from range_from_trinocular"
        dtrue = fb / depth
        band = silhouette_band(labels, depth, f, int(np.ceil(fb / cfg.min_depth_mm)) + 2 + cfg.block_size // 2)
        cls = occluded(dtrue).astype(int) + 2 * occluded(dtrue, vertical=True)
        O = T.copy()
        O[cls == 2] = H[cls == 2]
        O[cls == 1] = V[cls == 1]

        def good(d):
            with np.errstate(invalid="ignore"):
                return np.isfinite(d) & (np.abs(d - dtrue) <= 1.0)

        anyg = good(T) | good(H) | good(V)
        for name, d in (("both pairs", T), ("horizontal", H), ("vertical", V), ("class oracle", O)):
            g = good(d)
            for k, c in enumerate(NAMES):
                m = band & (cls == k)
                rows[name][c][0] += int((m & ~np.isfinite(d)).sum())
                rows[name][c][1] += int((m & np.isfinite(d) & ~g).sum())
        for k, c in enumerate(NAMES):
            rows["any of 3"][c][0] += int((band & (cls == k) & ~anyg).sum())
    hor = sum(sum(v) for v in rows["horizontal"].values())
    print(f"{len(scenes)} scenes, stereo overrides {over or '{}'}; per class missing + wrong; ratio against the horizontal pair")
    for name, r in rows.items():
        tot = sum(sum(v) for v in r.values())
        print(f"  {name:12s} {tot:6d} (ratio {tot / max(hor, 1):.3f}): "
              + ", ".join(f"{c} {r[c][0]} + {r[c][1]}" for c in NAMES))


if __name__ == "__main__":
    main()
