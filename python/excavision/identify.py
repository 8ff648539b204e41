"""`ev.identify`: range image -> which object, where, how sure (issue 6, robust method).

Runs segmentation (unless labels are given), then the native per-segment fit
(`_core.identify_segments`): known-radius cylinder per catalog type, profile slide with free
space, observability, candidates, covariance. Returns a `Result`; `report_entry()` gives the
JSON report's image record (CONTRACT §5).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from . import _core
from .catalog import Catalog
from .config import Config
from .errors import InvalidInputError
from .types import Camera, Detection

__all__ = ["Result", "identify", "detection_to_json"]


@dataclass
class Result:
    """`labels`: the segments the fits used (int32, 0 = background; the segmentation, with the
    parts of a segment that a second fit explained relabelled, so that each detection's
    `segment_label` names its pixels). `object_labels`: k = `detections[k - 1]`'s visible pixels,
    its fitted body rendered back, cut by the soil around it and by nearer surfaces (the object's
    pixels down to the soil line, which height alone cannot give)."""

    detections: list[Detection]
    labels: np.ndarray
    stage_ms: dict[str, float] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    object_labels: np.ndarray | None = None

    def report_entry(self, scene_id: int, im_id: int, camera: Camera) -> dict:
        return {"scene_id": int(scene_id), "im_id": int(im_id), "stage_ms": dict(self.stage_ms),
                "notes": list(self.notes),
                "detections": [detection_to_json(d, f"{scene_id}/{im_id}/{n}", camera)
                               for n, d in enumerate(self.detections)]}


def detection_to_json(d: Detection, det_id: str, camera: Camera) -> dict:
    theta, phi = _core.axis_angles(d.axis)
    return {
        "id": det_id, "obj_id": int(d.obj_id), "name": d.name, "score": float(d.score),
        "R": [float(x) for x in np.asarray(d.pose_m2c.R).ravel()], "t": [float(x) for x in d.pose_m2c.t],
        "position_mm": [float(x) for x in d.position_mm], "axis": [float(x) for x in d.axis],
        "theta_deg": math.degrees(theta), "phi_deg": math.degrees(phi),
        "covariance": np.asarray(d.covariance).tolist(),
        "observable": {"axial": bool(d.observable.axial), "nose_sign": bool(d.observable.nose_sign)},
        "axial_interval_mm": [float(d.axial_min_mm), float(d.axial_max_mm)],
        "type_confidence": float(d.type_confidence),
        "runner_up": {"obj_id": int(d.runner_up_obj_id), "confidence": float(d.runner_up_confidence)},
        "rms_mm": float(d.rms_mm), "pixels": int(d.pixels),
        "candidates": [{"position_mm": [float(x) for x in c.position_mm], "axis": [float(x) for x in c.axis],
                        "weight": float(c.weight), "obj_id": int(c.obj_id)} for c in d.candidates],
    }


def identify(depth_mm: np.ndarray, camera: Camera, catalog: Catalog | None = None, config: Config | None = None,
             labels: np.ndarray | None = None, roi=None) -> Result:
    """Identify every object in a depth image (mm, NaN invalid) seen by `camera`.

    `labels` (int, 0 = background) skips segmentation, e.g. for a segmentation of your own.
    `roi` (as `ev.segment`'s: `(x, y, width, height)`, an `(N, 2)` polygon of `(x, y)` pixels or
    an `ev.Roi`) keeps only that part of the image, e.g. to exclude the container's walls: the
    pixels outside it are treated as unmeasured (NaN) by segmentation and by every fit, and
    `labels` outside it as background. `depth_mm` and `labels` themselves are not changed.
    """
    depth_mm = np.asarray(depth_mm)
    if depth_mm.ndim != 2:
        raise InvalidInputError(f"depth_mm must be a 2-D (H, W) array, got shape {depth_mm.shape}")
    if depth_mm.dtype.kind != "f":
        raise InvalidInputError(f"depth_mm must be a floating-point array (mm, NaN invalid), got dtype {depth_mm.dtype}")
    if not isinstance(camera, Camera):
        raise InvalidInputError(f"camera must be an excavision Camera, got {type(camera).__name__}")
    catalog = catalog or Catalog.builtin()
    config = config or Config()
    if len(catalog) == 0:
        raise InvalidInputError("catalog is empty")
    native = config.to_native()
    if roi is not None:
        from .segment import roi_mask

        inside = roi_mask(depth_mm.shape, roi)
        depth_mm = np.where(inside, depth_mm, np.nan).astype(depth_mm.dtype, copy=False)
        if labels is not None:
            labels = np.asarray(labels)
            if labels.shape != depth_mm.shape:
                raise InvalidInputError(f"labels shape {labels.shape} does not match depth_mm {depth_mm.shape}")
            labels = np.where(inside, labels, 0).astype(labels.dtype, copy=False)
    stage: dict[str, float] = {}
    if labels is None:
        from .segment import segment  # issue 4

        t0 = time.perf_counter()
        labels = segment(depth_mm, config, camera=camera)  # soil_window_mm at the soil's depth
        stage["segment"] = 1e3 * (time.perf_counter() - t0)
    labels = np.ascontiguousarray(labels)
    if labels.dtype.kind not in "iu":
        raise InvalidInputError(f"labels must be an integer array, got {labels.dtype}")
    r = _core.identify_segments(depth_mm, camera, catalog.models, native, labels.astype(np.int32, copy=False))
    stage.update(r.stage_ms)
    return Result(list(r.detections), r.labels, stage, list(r.notes), r.object_labels)
