"""Why the silhouette pixels of the trinocular range image are bad (issue 7): a breakdown by cause.

    .venv/bin/python bench/stereo_silhouette_causes.py [--count 1] [--seed 0] [--cache /tmp/x.npz] [key=value ...]

On the simulator's paper scenes (the band, occlusion classes and "bad" of bench/stereo_sim_accuracy.py:
missing, or more than 1 px off the exact disparity), the matcher is run on both pairs (T), the
horizontal pair alone (H) and the vertical pair alone (V), and on both pairs with every filter off
(R: no texture, uniqueness, left-right or speckle test, no refinement: the plain winner-take-all).
Each bad pixel of T (and of H, the goal's denominator) is put in one class:
- side: on the shell (label > 0) or on the soil next to it;
- missing, and then whether the plain winner-take-all R had it right (a filter removed a right
  answer) or wrong (the cost itself is wrong there);
- wrong, and then "other side" when the value is nearer the disparity of the nearest pixel of the
  other label than its own truth (fattening: the window's texture of the other surface wins),
  else "off" (between the surfaces or off both);
and the occlusion class of the true disparity (which pair's target cannot see the pixel).
For T's bad pixels it also counts those H or V had right (the answer was in one pair alone).
"""
from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path

import numpy as np
from scipy import ndimage

import excavision as ev
from excavision import _core

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "python"))
from _stereo_scenes import add_scene_arguments, occluded, scenes_from_arguments, silhouette_band  # noqa: E402

CLASSES = ("neither", "horizontal", "vertical", "both")


def main() -> None:
    ap = argparse.ArgumentParser()
    add_scene_arguments(ap)
    a = ap.parse_args()
    scenes, over = scenes_from_arguments(a)
    config = ev.Config(stereo=over)
    cfg = config.stereo
    opt = _core.MatchOptions.from_config(config.to_native().stereo)
    raw = ev.Config(stereo={**over, "texture_threshold": 0, "uniqueness_ratio": 0, "lr_max_diff": -1,
                            "speckle_window_px": 0, "slanted_refinement": False, "window_correction": False,
                            "support_windows": "centred"})
    ropt = _core.MatchOptions.from_config(raw.to_native().stereo)
    counts = {"T": Counter(), "H": Counter()}
    answer_in = Counter()
    band_px = Counter()
    for s in scenes:
        cams, depth, labels, ims = s["rig"], s["depth"], s["labels"], s["images"]
        f = cams[0].K[0, 0]
        fb = f * 100.0
        dmin = int(np.floor(fb / cfg.max_depth_mm)) - 1  # as disparity_range_for_depth
        nd = int(np.ceil(fb / cfg.min_depth_mm)) + 1 - dmin + 1
        run = {
            "T": _core.match_multibaseline(ims[0], [ims[1], ims[2]], ["horizontal", "vertical"], [1.0, 1.0], dmin, nd, opt),
            "H": _core.match_multibaseline(ims[0], [ims[1]], ["horizontal"], [1.0], dmin, nd, opt),
            "V": _core.match_multibaseline(ims[0], [ims[2]], ["vertical"], [1.0], dmin, nd, opt),
        }
        R = {"T": _core.match_multibaseline(ims[0], [ims[1], ims[2]], ["horizontal", "vertical"], [1.0, 1.0], dmin, nd,
                                            ropt),
             "H": _core.match_multibaseline(ims[0], [ims[1]], ["horizontal"], [1.0], dmin, nd, ropt)}
        dtrue = fb / depth
        band = silhouette_band(labels, depth, f, int(np.ceil(fb / cfg.min_depth_mm)) + 2 + cfg.block_size // 2)
        cls = occluded(dtrue).astype(int) + 2 * occluded(dtrue, vertical=True)
        # the disparity of the nearest pixel of another label (the other side of the silhouette)
        other = np.full(dtrue.shape, np.nan)
        for lab in np.unique(labels):
            mine = labels == lab
            _, (iy, ix) = ndimage.distance_transform_edt(mine, return_indices=True)
            other[mine] = dtrue[iy, ix][mine]

        def good(d):
            with np.errstate(invalid="ignore"):
                return np.isfinite(d) & (np.abs(d - dtrue) <= 1.0)

        for k, c in enumerate(CLASSES):
            band_px[c] += int((band & (cls == k)).sum())
        for name in ("T", "H"):
            d = run[name]
            bad = band & ~good(d)
            ys, xs = np.nonzero(bad)
            for y, x in zip(ys, xs):
                side = "shell" if labels[y, x] > 0 else "soil"
                if not np.isfinite(d[y, x]):
                    kind = "missing, R right" if good(R[name][y:y + 1, x:x + 1])[0, 0] else "missing, R wrong"
                else:
                    near_other = abs(d[y, x] - other[y, x]) < abs(d[y, x] - dtrue[y, x])
                    kind = "wrong, other side" if near_other else "wrong, off"
                counts[name][(side, kind, CLASSES[cls[y, x]])] += 1
            if name == "T":
                gh, gv = good(run["H"]), good(run["V"])
                for k, c in enumerate(CLASSES):
                    m = bad & (cls == k)
                    answer_in[(c, "H right")] += int((m & gh).sum())
                    answer_in[(c, "V right")] += int((m & gv).sum())
                    answer_in[(c, "H or V right")] += int((m & (gh | gv)).sum())
                    answer_in[(c, "bad")] += int(m.sum())
    print(f"{len(scenes)} scenes, stereo overrides {over or '{}'}; band px by class: {dict(band_px)}")
    tot = {n: sum(c.values()) for n, c in counts.items()}
    print(f"bad: T {tot['T']}, H {tot['H']}, ratio {tot['T'] / max(tot['H'], 1):.3f}")
    keys = sorted(set(counts["T"]) | set(counts["H"]), key=lambda k: -counts["T"][k])
    print(f"  {'side':6s} {'kind':18s} {'occluded in':11s} {'T':>6s} {'H':>6s}")
    for k in keys:
        print(f"  {k[0]:6s} {k[1]:18s} {k[2]:11s} {counts['T'][k]:6d} {counts['H'][k]:6d}")
    for group, idx in (("side", 0), ("kind", 1), ("class", 2)):
        agg = {n: Counter() for n in counts}
        for n, c in counts.items():
            for k, v in c.items():
                agg[n][k[idx]] += v
        print(f"by {group}: " + "; ".join(f"{g} T {agg['T'][g]} H {agg['H'][g]}" for g in sorted(agg["T"] | agg["H"])))
    print("T's bad pixels that one pair alone had right:")
    for c in CLASSES:
        print(f"  {c:10s} bad {answer_in[(c, 'bad')]:6d}: H right {answer_in[(c, 'H right')]}, V right"
              f" {answer_in[(c, 'V right')]}, either {answer_in[(c, 'H or V right')]}")


if __name__ == "__main__":
    main()
