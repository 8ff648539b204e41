"""Accuracy of the trinocular range image on the simulator's paper scenes (issue 7 acceptance),
against the exact render of the reference camera (metric: tests/python/_stereo_scenes.sim_accuracy).

    .venv/bin/python bench/stereo_sim_accuracy.py [--count 1] [--seed 0] [--cache /tmp/x.npz] [--classes] [key=value ...]

The paper preset with `count` images per (condition, type): 9 x 2 x count scenes. Extra
`key=value` arguments override `StereoConfig` fields (e.g. uniqueness_ratio=5). Printed, pooled
over all scenes: shell coverage, median |dz| and bad-1; silhouette bad pixels (missing and wrong,
counted separately and together) of the trinocular result and of the horizontal pair alone;
with --classes also split by which pair's target camera cannot see the pixel (true depth): where
neither pair is occluded (windows straddling the edge) a third eye helps only through the summed
cost, where one pair is occluded the other pair can answer, where both are nothing can.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import excavision as ev

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "python"))
from _stereo_scenes import add_scene_arguments, scenes_from_arguments, sim_accuracy  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    add_scene_arguments(ap)
    ap.add_argument("--classes", action="store_true", help="split the silhouette counts by occlusion class")
    a = ap.parse_args()
    scenes, over = scenes_from_arguments(a)
    r = sim_accuracy(scenes, ev.Config(stereo=over), classes=a.classes)
    print(f"{len(scenes)} scenes, stereo overrides {over or '{}'}")
    print(f"shells: cover {r['cover']:.4f}, median |dz| {r['median_mm']:.4f} mm, bad-1 {100 * r['bad1']:.3f} %")
    print(f"silhouettes ({r['band']} px within 5 mm): trinocular {r['tri_missing']} missing + {r['tri_wrong']} wrong"
          f" = {r['tri_missing'] + r['tri_wrong']}; horizontal pair {r['hor_missing']} missing + {r['hor_wrong']} wrong"
          f" = {r['hor_missing'] + r['hor_wrong']}; ratio {r['sil_ratio']:.3f}")
    for c, v in r.get("by_class", {}).items():
        print(f"  occluded in {c:10s} ({v['band']:6d} px): trinocular {v['tri_missing']} + {v['tri_wrong']},"
              f" horizontal pair {v['hor_missing']} + {v['hor_wrong']} (missing + wrong)")


if __name__ == "__main__":
    main()
