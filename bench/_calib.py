"""Shared by bench/calibration.py and bench/calibration_failures.py: random simulator scenes with
true segmentation and stereo-like range noise, identified; one record per object with >= 20 %
exposure and >= 500 visible pixels, with its errors in the detection's own frame."""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

import excavision as ev
from _config_set import apply_sets


@dataclass
class ObjectRecord:
    seed: int
    k: int                 # object index in the scene (segment label k + 1)
    truth: dict            # scene.ground_truth() entry
    det: object | None     # the detection of its segment, if any
    e_pos: np.ndarray | None = None   # position error (mm); the slide within the interval removed
    e_5: np.ndarray | None = None     # position (3) + axis (2, tangent basis) error
    nees5: float = float("nan")


def records(first: int, last: int, stats: dict | None = None, type_candidate_min: float | None = None,
            sets: list[str] = ()):
    """Yield ObjectRecords for random scenes first..last-1; `stats` gets images and seconds;
    `sets`: SECTION.FIELD=VALUE config changes (_config_set.apply_sets)."""
    for seed in range(first, last):
        try:
            scene = ev.sim.random_scene(seed)
        except ev.InvalidInputError:
            continue
        r = scene.render_depth()
        depth = ev.sim.apply_range_noise(r.depth_mm, 513.5, np.random.default_rng(seed))
        cfg = ev.Config()
        cfg.match.min_protrusion_mm = 5.0  # true labels: the soil-clod gate is segmentation's job
        if type_candidate_min is not None:
            cfg.match.type_candidate_min = type_candidate_min
        apply_sets(cfg, list(sets))
        t0 = time.perf_counter()
        res = ev.identify(depth, scene.camera, config=cfg, labels=r.labels)
        if stats is not None:
            stats["images"] = stats.get("images", 0) + 1
            stats["seconds"] = stats.get("seconds", 0.0) + time.perf_counter() - t0
        for k, g in enumerate(scene.ground_truth(r)):
            info = g["info"]
            if info["exposed_ratio"] < 0.2 or info["px_count_visib"] < 500:
                continue
            d = next((x for x in res.detections if x.segment_label == k + 1), None)
            rec = ObjectRecord(seed, k, g, d)
            if d is not None:
                C = np.asarray(d.covariance)
                e = np.asarray(d.position_mm) - info["position_mm"]
                if not d.observable.axial:  # the slide is reported as an interval, not a Gaussian
                    a = np.asarray(d.axis)
                    e = e - a * np.clip(e @ a, d.axial_min_mm, d.axial_max_mm)
                e1, e2 = ev._core.axis_tangent_basis(np.asarray(d.axis))
                t = np.asarray(info["axis"]) * np.sign(np.dot(info["axis"], d.axis))
                rec.e_pos = e
                # Both parts reported minus true: the true axis's tangent components about the
                # reported one are minus the reported axis's error (the covariance's sign).
                rec.e_5 = np.concatenate([e, [-(t @ e1), -(t @ e2)]])
                rec.nees5 = float(rec.e_5 @ np.linalg.solve(C, rec.e_5))
            yield rec
