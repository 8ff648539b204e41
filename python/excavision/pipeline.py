"""Dataset-level runs behind the CLI: identify every image of a BOP dataset (results CSV + JSON
report, CONTRACT §5) and evaluate results against the ground truth (paper Table 1 columns)."""
from __future__ import annotations

import math
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Callable

import numpy as np

from . import io
from .catalog import Catalog
from .config import Config
from .errors import FileFormatError, InvalidInputError

__all__ = ["identify_dataset", "evaluate"]


def _identify_one(args) -> tuple[list[io.ResultRow], dict]:
    root, split, scene_id, im_id, source, config_dict, threads, roi = args
    from .identify import identify
    from .stereo import range_from_trinocular

    config = Config.model_validate(config_dict)
    ds_rec = _record(root, split, scene_id, im_id)
    catalog = Catalog.from_toml(Path(root) / "models" / "catalog.toml") if (
        Path(root) / "models" / "catalog.toml").exists() else Catalog.builtin()
    t0 = time.perf_counter()
    stage: dict[str, float] = {}
    if source == "stereo":
        if ds_rec.stereo_images is None:
            raise FileFormatError(f"{root}: image {scene_id}/{im_id} has no stereo/ images (scene_stereo.json)")
        ts = time.perf_counter()
        depth, _ = range_from_trinocular(ds_rec.stereo_images, ds_rec.stereo_cameras, config, threads=threads)
        stage["stereo"] = 1e3 * (time.perf_counter() - ts)
    else:
        depth = ds_rec.depth_mm
    result = identify(depth, ds_rec.camera, catalog, config.for_source(source), roi=roi)
    elapsed = time.perf_counter() - t0
    result.stage_ms.update(stage)
    result.stage_ms["image_total"] = 1e3 * elapsed
    rows = [io.ResultRow(scene_id, im_id, d.obj_id, d.score, np.asarray(d.pose_m2c.R), np.asarray(d.pose_m2c.t),
                         elapsed) for d in result.detections]
    return rows, result.report_entry(scene_id, im_id, ds_rec.camera)


def _record(root, split, scene_id, im_id) -> io.ImageRecord:
    ds = io.read_dataset(root, split, load_images=False)
    rec = ds.image(scene_id, im_id)
    io.load_image_data(Path(root) / split, rec)
    return rec


def identify_dataset(root: str | Path, split: str = "test", source: str = "depth", config: Config | None = None,
                     jobs: int = 1, progress: Callable[[int, int], None] | None = None, roi=None
                     ) -> tuple[list[io.ResultRow], dict]:
    """Identify every image; returns the results rows and the JSON report. `roi` (as
    `ev.identify`'s, the same for every image) keeps only that part of each image; the report
    then records it as `"roi"` (a list)."""
    if source not in ("depth", "stereo"):
        raise InvalidInputError(f"source must be 'depth' or 'stereo', got {source!r}")
    if jobs < 1:
        raise InvalidInputError("jobs must be >= 1")
    config = config or Config()
    if roi is not None:
        from .segment import Roi, _as_roi

        if isinstance(roi, Roi):
            raise InvalidInputError("identify_dataset: roi must be (x, y, width, height) or an (N, 2) polygon list, "
                                    "not an ev.Roi (it goes to the worker processes and into the report)")
        _as_roi(roi)  # a malformed ROI fails here, before any image is read
        roi = np.asarray(roi).tolist()
    ds = io.read_dataset(root, split, load_images=False)
    # One matcher thread per worker process when the processes already fill the cores (measured:
    # two OpenMP threads per process under --jobs 2 are slower than one).
    threads = 1 if jobs > 1 else 0
    tasks = [(str(root), split, r.scene_id, r.im_id, source, config.model_dump(), threads, roi) for r in ds.images]
    rows: list[io.ResultRow] = []
    images: list[dict] = []
    if jobs == 1:
        outs = map(_identify_one, tasks)
    else:
        pool = ProcessPoolExecutor(max_workers=jobs)
        outs = pool.map(_identify_one, tasks)
    try:
        for n, (r, entry) in enumerate(outs, start=1):
            rows.extend(r)
            images.append(entry)
            if progress:
                progress(n, len(tasks))
    finally:
        if jobs > 1:
            pool.shutdown()
    report: dict = {"images": images}
    if roi is not None:
        report["roi"] = roi
    return rows, report


def _angles(axis) -> tuple[float, float]:
    a = np.asarray(axis, float)
    a = a / np.linalg.norm(a)
    return math.degrees(math.asin(np.clip(a[2], -1, 1))), math.degrees(math.atan2(a[1], a[0]))


def mssd(model, R_est, t_est, R_gt, t_gt, n_around: int = 36) -> float:
    """BOP MSSD (mm) of a body of revolution: min over the symmetry (roll about the model axis) of
    the max over model vertices of |P_est S x - P_gt x|. The roll is searched on a 5° grid and
    refined by golden section around the best grid angle."""
    V = np.asarray(model.tessellate(n_around)[0])  # the mesh's vertices: n_around meridians per profile point
    R_est, R_gt = np.asarray(R_est, float), np.asarray(R_gt, float)
    t_est, t_gt = np.asarray(t_est, float).reshape(3), np.asarray(t_gt, float).reshape(3)
    gt = V @ R_gt.T + t_gt

    def err(beta: np.ndarray) -> np.ndarray:
        c, s = np.cos(beta)[:, None], np.sin(beta)[:, None]
        x = c * V[None, :, 0] - s * V[None, :, 1]
        y = s * V[None, :, 0] + c * V[None, :, 1]
        P = np.stack([x, y, np.broadcast_to(V[None, :, 2], x.shape)], axis=-1) @ R_est.T + t_est
        return np.linalg.norm(P - gt[None], axis=-1).max(axis=1)

    grid = np.radians(np.arange(0.0, 360.0, 5.0))
    e = err(grid)
    k = int(np.argmin(e))
    lo, hi = grid[k] - np.radians(5.0), grid[k] + np.radians(5.0)
    g = (math.sqrt(5) - 1) / 2
    for _ in range(40):
        a, b = hi - g * (hi - lo), lo + g * (hi - lo)
        ea, eb = err(np.array([a, b]))
        if ea < eb:
            hi = b
        else:
            lo = a
    return float(min(e[k], err(np.array([0.5 * (lo + hi)]))[0]))


def evaluate(root: str | Path, results_csv: str | Path, split: str = "test") -> dict:
    """Per paper condition (scene_gt_info `condition`, else all): errors of the model centre in
    world x/y/z, heading phi and inclination theta (paper Table 1), type accuracy, misses,
    false detections; plus BOP MSSD (max symmetric surface distance, mm; the roll about the axis
    is a symmetry, so the nose/base axis and centre define it)."""
    ds = io.read_dataset(root, split, load_images=False)
    rows = io.read_results_csv(results_csv)
    by_image: dict[tuple[int, int], list[io.ResultRow]] = {}
    for r in rows:
        by_image.setdefault((r.scene_id, r.im_id), []).append(r)
    keys = ("dx", "dy", "dz", "dphi", "dtheta", "type_ok", "mssd", "missed", "gt", "false")
    stats: dict[str, dict[str, list]] = {}

    def add(cond: str, key: str, value) -> None:
        for c in {cond, "all"}:
            stats.setdefault(c, {k: [] for k in keys})[key].append(value)

    for rec in ds.images:
        if rec.gt is None:
            raise FileFormatError(f"{root}: image {rec.scene_id}/{rec.im_id} has no scene_gt.json to evaluate against")
        cam = rec.camera
        dets = list(by_image.get((rec.scene_id, rec.im_id), []))
        conds = set()
        for g in rec.gt:
            cond = str(g.info.get("condition", "all"))
            conds.add(cond)
            add(cond, "gt", 1)
            model = ds.catalog[g.obj_id]
            L = model.length_mm
            R_w = cam.R_w2c.T @ g.R
            c_w = cam.R_w2c.T @ (g.t - cam.t_w2c) + R_w[:, 2] * L / 2
            best, best_d = None, np.inf
            for d in dets:
                Rd = cam.R_w2c.T @ d.R
                cd = cam.R_w2c.T @ (d.t - cam.t_w2c) + Rd[:, 2] * ds.catalog[d.obj_id].length_mm / 2
                dist = np.linalg.norm(cd - c_w)
                if dist < best_d:
                    best, best_d = (d, Rd, cd), dist
            if best is None or best_d > 0.5 * L:
                add(cond, "missed", 1)
                continue
            d, Rd, cd = best
            dets.remove(d)
            e = cd - c_w
            th_t, ph_t = _angles(R_w[:, 2])
            th_d, ph_d = _angles(Rd[:, 2])
            add(cond, "dx", e[0])
            add(cond, "dy", e[1])
            add(cond, "dz", e[2])
            add(cond, "dtheta", th_d - th_t)
            add(cond, "dphi", (ph_d - ph_t + 180) % 360 - 180)
            add(cond, "type_ok", d.obj_id == g.obj_id)
            # BOP MSSD with the true model's vertices; a detection of another type is placed with
            # its centre and axis (model origin at the base, so shift by the length difference).
            t_est = cd - Rd[:, 2] * L / 2
            add(cond, "mssd", mssd(model, Rd, t_est, R_w, c_w - R_w[:, 2] * L / 2))
        for _ in dets:
            add(sorted(conds)[0] if conds else "all", "false", 1)
    out = {}
    for cond, s in sorted(stats.items()):
        n = len(s["gt"])

        # Statistics of an empty set are None (JSON null), not NaN: nothing was matched.
        def rms(k):
            return float(np.sqrt(np.mean(np.square(s[k])))) if s[k] else None

        def mx(k):
            return float(np.max(np.abs(s[k]))) if s[k] else None

        out[cond] = {"objects": n, "found": len(s["dx"]), "missed": len(s["missed"]),
                     "type_accuracy": float(np.mean(s["type_ok"])) if s["type_ok"] else None,
                     **{f"rms_{k}": rms(k) for k in ("dx", "dy", "dz", "dphi", "dtheta")},
                     **{f"max_{k}": mx(k) for k in ("dx", "dy", "dz", "dphi", "dtheta")},
                     "mssd_mean_mm": float(np.mean(s["mssd"])) if s["mssd"] else None,
                     "mssd_max_mm": float(np.max(s["mssd"])) if s["mssd"] else None,
                     "false_detections": len(s["false"])}
    return out
