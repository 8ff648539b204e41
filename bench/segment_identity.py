"""Bit-identity check of the segmentation across a code change. Prints counts; asserts nothing.

    .venv/bin/python bench/segment_identity.py save DIR      # before the change
    .venv/bin/python bench/segment_identity.py compare DIR   # after it: exit status 1 on a difference

Inputs (cached in DIR/inputs.npz on the first run): the bench_segment paper-rig scene, the Kinect
learn33/learn40 table views, the paper preset conditions 1-9 x both types x seeds 0-1 and the
random preset seeds 0-5 (paper-rig range noise), random synthetic scenes with NaN holes of odd
sizes (down to 1 x 9 and 2 x 2), constant and all-NaN images, exact depth of condition 7. Each is
segmented with 9 configurations (both methods, both seed rules, connectivity 4, no depth steps,
a small soil window) and a ROI; `ev.segmentation.seeds` products (binary, components, points,
heights, histogram, centroids, soil plane) for three of them. Arrays are compared byte for byte.
"""
import sys
from pathlib import Path

import numpy as np

import excavision as ev
from excavision.config import SegmentConfig

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests" / "python"))
sys.path.insert(0, str(REPO / "bench"))
D = Path(sys.argv[2]) if len(sys.argv) > 2 else Path(".")

def inputs():
    f = D / "inputs.npz"
    if f.exists():
        z = np.load(f)
        return {k: z[k] for k in z.files}
    from test_segment import table_view_depth
    from test_segment_sim import _scene
    import bench_segment
    out = {}
    out["bench_paper"] = bench_segment.paper_scene(np.random.default_rng(0))
    shared = REPO.parent / "shared" / "data" / "pcl"
    for n in ("learn33", "learn40"):
        out[n] = table_view_depth(ev.io.read_cloud(shared / f"{n}.pcd"))
    for cond in range(1, 10):
        for model in ("shell-75", "shell-90"):
            for seed in (0, 1):
                out[f"c{cond}_{model}_{seed}"] = _scene(cond, model, seed)[2].astype(np.float32)
    for seed in range(6):
        scene = ev.sim.random_scene(seed)
        render = scene.render_depth()
        out[f"random{seed}"] = ev.sim.apply_range_noise(render.depth_mm, 513.5, np.random.default_rng(seed)).astype(np.float32)
    rng = np.random.default_rng(7)
    for i, (h, w) in enumerate([(480, 640), (37, 53), (1, 9), (120, 161), (481, 643), (2, 2)]):
        z = 700 + rng.normal(0, 2, (h, w))
        yy, xx = np.mgrid[:h, :w]
        for _ in range(3):
            cy, cx, r = rng.uniform(0, h), rng.uniform(0, w), rng.uniform(3, max(4, w / 5))
            z = np.minimum(z, 700 - 40 * np.sqrt(np.clip(1 - ((yy - cy) ** 2 + (xx - cx) ** 2) / r**2, 0, None)) - (((yy - cy) ** 2 + (xx - cx) ** 2) < r * r) * 5)
        z[rng.random((h, w)) < 0.05] = np.nan
        out[f"synth{i}"] = z.astype(np.float32)
    out["const"] = np.full((60, 80), 650.0, np.float32)
    out["allnan"] = np.full((30, 40), np.nan, np.float32)
    t = ev.sim.paper_scene(7, "shell-75", 0).render_depth().depth_mm.astype(np.float32)
    out["exact_c7"] = t
    np.savez_compressed(f, **out)
    return out

CFGS = {
    "default": SegmentConfig(),
    "soil_paper": SegmentConfig(method="paper"),
    "nf_markers": SegmentConfig(method="markers", seed_rule="nearest_fraction"),
    "nf_paper": SegmentConfig(method="paper", seed_rule="nearest_fraction"),
    "nf_paper_01": SegmentConfig(method="paper", seed_rule="nearest_fraction", nearest_fraction=0.1),
    "default_c4": SegmentConfig(connectivity=4),
    "default_nojump": SegmentConfig(jump_mm=0.0),
    "soil_paper_c4": SegmentConfig(method="paper", connectivity=4),
    "default_w40": SegmentConfig(soil_window_px=40),
}

def run():
    res = {}
    ins = inputs()
    for name, d in ins.items():
        for cn, cfg in CFGS.items():
            key = f"{name}|{cn}"
            try:
                res[key + "|labels"] = ev.segment(d, cfg)
            except Exception as e:
                res[key + "|labels_err"] = np.array(repr(e))
            if cn in ("default", "nf_paper", "default_w40"):
                try:
                    s = ev.segmentation.seeds(d, cfg)
                    for a in ("binary", "components", "points", "height_mm", "histogram", "centroids", "soil_plane"):
                        res[f"{key}|seeds.{a}"] = np.asarray(getattr(s, a))
                except Exception as e:
                    res[key + "|seeds_err"] = np.array(repr(e))
        if name in ("bench_paper", "learn33", "c7_shell-75_0"):
            res[f"{name}|roi|labels"] = ev.segment(d, SegmentConfig(), roi=(20, 30, d.shape[1] - 60, d.shape[0] - 50))
    return res

if __name__ == "__main__":
    mode = sys.argv[1]
    D.mkdir(parents=True, exist_ok=True)
    res = run()
    f = D / "before.npz"
    if mode == "save":
        np.savez_compressed(f, **res)
        print("saved", len(res), "arrays")
    else:
        ref = np.load(f)
        bad = []
        keys = set(ref.files) | set(res)
        for k in sorted(keys):
            if k not in ref.files or k not in res:
                bad.append(("missing", k)); continue
            a, b = ref[k], res[k]
            if a.dtype != b.dtype or a.shape != b.shape or a.tobytes() != b.tobytes():
                bad.append(("diff", k))
        print("compared", len(keys), "arrays;", len(bad), "differ")
        for x in bad[:30]: print(x)
        sys.exit(1 if bad else 0)
