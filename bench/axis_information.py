"""How well can the axis of a steep, barely exposed shell be known? (issue 6, conditions 4-6)

Monte Carlo over paper-preset scenes of one condition: true segmentation, the simulator's
stereo-like range noise, several noise draws per scene. For each detection it compares the axis
error with the axis uncertainty the fit itself reports (the covariance's two tangent components,
from the Hessian scaled by the residual noise: for an efficient fit that is the information the
segment's points hold). Prints the error RMS / max, the fraction within the acceptance bound, the
median reported sigma per tangent component, and the axis NEES (2 dof; mean 2 if calibrated).
If the reported sigma is above the bound, the bound asks for more than the segment's points say.

    .venv/bin/python bench/axis_information.py [--condition 6] [--scenes 6] [--draws 2] [--bound 3]
        [--set match.gls_max_px=4000 ...]

--set SECTION.FIELD=VALUE changes a config field (repeatable), e.g. the GLS refinement
(match.gls_max_px). bench/axis_crb.py gives the bound these errors compare with.
"""
from __future__ import annotations

import argparse

import numpy as np
from scipy.stats import chi2

import excavision as ev
from _config_set import apply_sets

F_PX = 513.5  # the paper rig's focal length (the simulator's range noise model)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--condition", type=int, default=6)
    ap.add_argument("--scenes", type=int, default=6, help="scenes per catalog type")
    ap.add_argument("--draws", type=int, default=2, help="noise draws per scene")
    ap.add_argument("--bound", type=float, default=3.0, help="acceptance bound on the axis error, degrees")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE")
    args = ap.parse_args()
    cat = ev.Catalog.builtin()
    cfg = ev.Config()
    cfg.match.min_protrusion_mm = 5.0  # true labels, as bench/_calib.py
    apply_sets(cfg, args.set)
    err, sig, nees, wrong_type = [], [], [], 0
    for model in ("shell-75", "shell-90"):
        for seed in range(args.scenes):
            scene = ev.sim.paper_scene(args.condition, model, seed=seed)
            r = scene.render_depth()
            truth = scene.objects[0]
            for k in range(args.draws):
                depth = ev.sim.apply_range_noise(r.depth_mm, F_PX, np.random.default_rng(1000 * seed + k))
                res = ev.identify(depth, scene.camera, cat, cfg, labels=r.labels)
                for d in res.detections:
                    a = np.asarray(d.axis)
                    t = np.asarray(truth.axis_world) * np.sign(np.dot(truth.axis_world, a))
                    e1, e2 = ev._core.axis_tangent_basis(a)
                    e = np.array([-(t @ e1), -(t @ e2)])
                    C = np.asarray(d.covariance)[3:, 3:]
                    err.append(np.degrees(np.arccos(min(1.0, float(t @ a)))))
                    sig.append(np.degrees(np.sqrt(np.diag(C))))
                    nees.append(float(e @ np.linalg.solve(C, e)))
                    wrong_type += d.name != model
    err, sig, nees = np.array(err), np.array(sig), np.array(nees)
    print(f"condition {args.condition}: {len(err)} detections ({2 * args.scenes} scenes x {args.draws} noise draws), "
          f"{wrong_type} of a wrong type")
    print(f"  axis error: RMS {np.sqrt(np.mean(err ** 2)):.2f} deg, max {err.max():.2f} deg, "
          f"within {args.bound:g} deg: {np.mean(err <= args.bound):.2f}")
    print(f"  reported sigma per tangent component: median {np.median(sig):.2f} deg "
          f"(an isotropic 2-D error of that sigma has RMS {np.sqrt(2) * np.median(sig):.2f} deg)")
    print(f"  axis NEES (2 dof): mean {nees.mean():.2f} (2 ideal), inside 95 %: {np.mean(nees <= chi2.ppf(0.95, 2)):.2f}")


if __name__ == "__main__":
    main()
