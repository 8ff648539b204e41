"""Type identification, camera alone and with the metal finder settling what the camera leaves
open (issue 6 type accuracy, issue 8 loop). Random simulator scenes, true segmentation,
stereo-like range noise (the records of bench/calibration.py). Every detection whose type
confidence is below --settle (default 0.9) goes to the metal-finder loop: its candidates (the
runner-up type's included, match.type_candidate_min) are scanned with readings simulated from
the scene's true metal, the image's other detections known; the type is then the obj_id of the
fused best candidate. Prints both accuracies and the decisions. Asserts nothing.

    .venv/bin/python bench/type_settle.py [FIRST] [LAST] [--settle 0.9] [--lines 3]
"""
from __future__ import annotations

import argparse

import numpy as np

import excavision as ev
from excavision import metalfinder as mf
from excavision.identify import detection_to_json

from _calib import records


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("first", type=int, nargs="?", default=0)
    ap.add_argument("last", type=int, nargs="?", default=200)
    ap.add_argument("--settle", type=float, default=0.9)
    ap.add_argument("--lines", type=int, default=3)
    ap.add_argument("--type-candidate-min", type=float, default=None,
                    help="match.type_candidate_min (1: candidates of the detection's type only)")
    args = ap.parse_args()
    cat = ev.Catalog.builtin()
    det_model = mf.Detector()
    rng = np.random.default_rng(0)
    n = cam_ok = sys_ok = missed = settled = 0
    decisions: dict[str, int] = {}
    rows = []
    wrong_accepts = 0  # accepted with the wrong type or a position > 15 mm off: a confident wrong answer
    scene_cache: dict[int, object] = {}
    for rec in records(args.first, args.last, type_candidate_min=args.type_candidate_min):
        n += 1
        if rec.det is None:
            missed += 1
            continue
        truth_id = rec.truth["obj_id"]
        ok_cam = rec.det.obj_id == truth_id
        cam_ok += ok_cam
        if rec.det.type_confidence >= args.settle:
            sys_ok += ok_cam
            continue
        settled += 1
        if rec.seed not in scene_cache:  # the scene of this seed, once (several objects may come)
            sc = ev.sim.random_scene(rec.seed)
            scene_cache = {rec.seed: (sc, sc.ground_truth(sc.render_depth()))}
        scene, gts = scene_cache[rec.seed]
        dj = detection_to_json(rec.det, "0/0/0", scene.camera)
        hyps = mf.hypotheses_from_detection(dj, cat)
        # The scene's other shells are known metal (as identify would report them; here their truth).
        others = [g for j, g in enumerate(gts) if j != rec.k]
        known = mf.target_from_truth([g["info"] for g in others], [g["obj_id"] for g in others], cat) if others else None
        metal = mf.target_from_truth([g["info"] for g in gts], [g["obj_id"] for g in gts], cat)
        try:
            out = mf.scan_loop(hyps, lambda line, j: mf.simulate_readings([line], metal, det_model, rng), det_model,
                               max_lines=args.lines, known=known)
        except ev.InvalidInputError as e:  # e.g. no line outside the keep-out zones: the camera's answer stands
            decisions["no plan"] = decisions.get("no plan", 0) + 1
            sys_ok += ok_cam
            rows.append((rec.seed, rec.k, truth_id, rec.det.obj_id, round(rec.det.type_confidence, 2), len(hyps),
                         "no plan:", str(e)))
            continue
        r = out.result
        pose_id = r.pose.get("obj_id")
        decisions[r.decision] = decisions.get(r.decision, 0) + 1
        # accepted: the type is the best candidate's; escalated or other: the camera's answer stands,
        # flagged for a person (counted wrong here unless the camera was right).
        final = pose_id if (r.decision == "accept" and pose_id) else rec.det.obj_id
        e = float("nan")
        if r.best != "other":
            e = float(np.linalg.norm(np.asarray(r.pose["position_mm"]) - rec.truth["info"]["position_mm"]))
        if r.decision == "accept":
            wrong_accepts += bool(pose_id != truth_id or e > 15.0)
        sys_ok += final == truth_id
        rows.append((rec.seed, rec.k, truth_id, rec.det.obj_id, round(rec.det.type_confidence, 2),
                     len(hyps), {h.obj_id for h in hyps}, r.decision, r.best, pose_id,
                     round(r.posterior[r.best], 3), len(out.lines), f"err {e:.1f} mm (vision {np.linalg.norm(rec.e_pos):.1f})", r.flags, r.reasons, {k: round(v, 3) for k, v in r.posterior.items()}))
    print("seed k truth camera conf n_hyp types decision best best_obj p_best lines")
    for row in rows:
        print(*row)
    print(f"objects {n} (>= 20 % exposure), missed {missed}; camera type accuracy {cam_ok / n:.4f}; "
          f"{settled} below confidence {args.settle} sent to the metal finder ({decisions}); "
          f"type accuracy with it {sys_ok / n:.4f}; accepted with a wrong type or > 15 mm off: {wrong_accepts}")


if __name__ == "__main__":
    main()
