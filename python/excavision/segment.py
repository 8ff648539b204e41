"""Segmentation, paper Section 4.3: ROI, histogram seeds, the dynamic-threshold watershed and a
Vincent-Soille watershed with scikit-image semantics. All loops run in the native core.

Convention (DESIGN.md, "Reading the paper's watershed"): altitude = distance from the camera. A seed
descends to the nearest point of its object, the water level is a distance threshold raised by
`level_step_mm`, and a region stops growing when one step adds >= `max_area_step_px` pixels
(checked once the water is `min_growth_mm` below the region's minimum; 0 = the literal rule).
`excavision.segment` is the function; this module is `excavision.segmentation`.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from . import _core
from .config import Config, SegmentConfig
from .errors import InvalidInputError

__all__ = ["Seeds", "Roi", "roi_mask", "seeds", "dynamic_watershed", "segment", "watershed", "regional_minima",
           "adjusted_rand_index"]

Roi = _core.segment.Roi


@dataclass(frozen=True)
class Seeds:
    """Intermediate products of paper 4.3 (1), for figures and tests."""

    histogram: np.ndarray          # (B,) int32 valid pixels per depth bin
    histogram_origin_mm: float     # lower edge of bin 0
    bin_width_mm: float
    threshold_mm: float            # binary = depth < threshold_mm
    kept_fraction: float           # share of valid pixels the threshold keeps (>= nearest_fraction)
    binary: np.ndarray             # (H, W) uint8, 255 = near
    components: np.ndarray         # (H, W) int32 connected components of `binary`
    component_area_px: np.ndarray  # (C,) int32, index 0 = background
    seed_component: np.ndarray     # (K,) int32 component of each seed
    centroids: np.ndarray          # (K, 2) float64 centre of gravity (x, y) of each seed's component
    points: np.ndarray             # (K, 2) int32 seed pixels (x, y), on the component
    height_mm: np.ndarray          # seed_rule "soil_height": (H, W) float32 height above the soil plane, else (0, 0)
    soil_plane: np.ndarray         # (3,) 1/z = a (u - W/2) + b (v - H/2) + c ("soil_height"; else zeros)
    soil_sigma_mm: float           # robust spread of the soil about the plane ("soil_height"; else NaN)
    soil_window_px: int = 0        # the local soil's window as used ("soil_height"; 0 when it did not run)


def _native_segment_config(config: Config | SegmentConfig | None) -> "_core.SegmentConfig":
    if config is None:
        config = SegmentConfig()
    elif isinstance(config, Config):
        config = config.segment
    elif not isinstance(config, SegmentConfig):
        raise InvalidInputError(f"config must be a Config or SegmentConfig, got {type(config).__name__}")
    native = _core.SegmentConfig()
    for key, value in config.model_dump().items():
        setattr(native, key, value)
    return native


def _as_roi(roi) -> "_core.segment.Roi":
    if roi is None:
        return Roi()
    if isinstance(roi, Roi):
        return roi
    try:
        arr = np.asarray(roi, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidInputError(f"roi must be numbers (pixels), got {roi!r}") from None
    if not np.all(np.isfinite(arr)):
        raise InvalidInputError(f"roi has a non-finite value: {roi!r}")
    if arr.ndim == 1 and arr.shape[0] == 4:
        x, y, w, h = (int(v) for v in arr)
        return Roi.rectangle(x, y, w, h)
    if arr.ndim == 2 and arr.shape[1] == 2:
        return Roi.polygon(np.ascontiguousarray(np.rint(arr), dtype=np.int32))
    raise InvalidInputError("roi must be None, a Roi, (x, y, width, height) or an (N, 2) polygon of (x, y) pixels")


def roi_mask(shape: Sequence[int], roi) -> np.ndarray:
    """(H, W) bool: True inside the ROI (the part of the image that is segmented)."""
    h, w = (int(v) for v in shape[:2])
    return _core.segment.roi_mask(h, w, _as_roi(roi)).astype(bool)


def _depth(depth_mm) -> np.ndarray:
    d = np.asarray(depth_mm)
    if d.ndim != 2:
        raise InvalidInputError(f"depth_mm must be a 2-D (H, W) array, got shape {d.shape}")
    if d.dtype.kind != "f":
        raise InvalidInputError(f"depth_mm must be floating point (mm, NaN invalid), got {d.dtype}")
    return d


def _focal_px(camera) -> float:
    """fx of `camera` (an `ev.Camera`), 0.0 for None: the local soil's window is then soil_window_px."""
    if camera is None:
        return 0.0
    K = getattr(camera, "K", None)
    if K is None:
        raise InvalidInputError(f"camera must be an excavision Camera or None, got {type(camera).__name__}")
    return float(np.asarray(K)[0, 0])


def seeds(depth_mm: np.ndarray, config: Config | SegmentConfig | None = None, roi=None, camera=None) -> Seeds:
    """Seeds: binary image, connected components, centres of gravity of the components larger than
    `min_seed_area_px`. The binary image is paper 4.3 (1)'s histogram threshold keeping the
    nearest fraction (`seed_rule="nearest_fraction"`) or, by default (`"soil_height"`), the pixels
    more than `min_seed_height_mm` in front of a fitted soil plane. With `camera` the local soil's
    window is `soil_window_mm` at the soil's depth (see `segment`)."""
    d = _depth(depth_mm)
    r = _as_roi(roi)
    if r.kind != "none":
        _core.validate_depth(d)
        d = np.where(roi_mask(d.shape, r), d, np.nan).astype(np.float32)
    out = _core.segment.find_seeds(d, _native_segment_config(config), _focal_px(camera))
    points = out.pop("seeds")
    return Seeds(points=points, **out)


def dynamic_watershed(depth_mm: np.ndarray, seed_points: np.ndarray,
                      config: Config | SegmentConfig | None = None, formulation: str = "flood") -> dict:
    """Paper 4.3 (2) from given seed pixels (K, 2) of (x, y). Returns a dict: `labels` (final),
    `grown` (region k = seed k before smoothing), `minima`, `kept`, `level_mm`, `grown_area_px`.

    `formulation`: "flood" (default; one hierarchical queue, touching regions grow side by side)
    or "tree" (component tree; a region stops one level before it would touch another)."""
    if formulation not in ("flood", "tree"):
        raise InvalidInputError(f"formulation must be 'flood' or 'tree', got {formulation!r}")
    d = _depth(depth_mm)
    _core.validate_depth(d)
    pts = np.asarray(seed_points, dtype=np.int64).reshape(-1, 2)
    return _core.segment.dynamic_watershed(d, pts.astype(np.int32), _native_segment_config(config),
                                           formulation == "tree")


def segment(depth_mm: np.ndarray, config: Config | SegmentConfig | None = None, roi=None,
            camera=None) -> np.ndarray:
    """Labels (H, W) int32, 0 = background/invalid: ROI -> seeds -> `config.segment.method`
    ("markers", the default: seeds + Vincent-Soille on the depth; "paper": dynamic-threshold
    watershed). With the default `seed_rule="soil_height"` both run on the height above the local
    soil (plane + its residual relief), seeds are split at depth steps, NaN dropouts within
    `fill_invalid_px` take the nearest label (so the labels cover the object's visible mask),
    clods / border bands / enclosed pieces are dropped or merged (see config.hpp);
    `method="paper", seed_rule="nearest_fraction"` is the paper's pipeline, unchanged.

    `camera` (an `ev.Camera`, optional; `ev.identify` passes its own): the local soil's window is
    then `soil_window_mm` at the soil's depth, round(soil_window_mm * fx / z), z the soil plane's
    depth at the image centre; without a camera, or with soil_window_mm = 0, it is
    `soil_window_px`. So with a camera soil_window_mm wins over soil_window_px."""
    d = _depth(depth_mm)
    return _core.segment.segment(d, _native_segment_config(config), _as_roi(roi), _focal_px(camera))


def _image_2d(image) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim != 2:
        raise InvalidInputError(f"image must be 2-D, got shape {img.shape}")
    if img.dtype.kind not in "biuf":
        raise InvalidInputError(f"image must be a real numeric array, got dtype {img.dtype}")
    return np.ascontiguousarray(img, dtype=np.float64)  # scikit-image floods float64 as well


def _mask_2d(mask, shape) -> np.ndarray | None:
    if mask is None:
        return None
    m = np.asarray(mask)
    if m.shape != shape:
        raise InvalidInputError(f"mask (shape {m.shape}) must have the same shape as image (shape {shape})")
    return np.ascontiguousarray(m != 0, dtype=np.uint8)


def watershed(image: np.ndarray, markers: np.ndarray | None = None, connectivity: int = 1,
              mask: np.ndarray | None = None, watershed_line: bool = False) -> np.ndarray:
    """Vincent-Soille immersion watershed with the semantics of `skimage.segmentation.watershed`
    (2-D): int labels, 0 = unlabelled; markers=None floods from the regional minima (labelled in
    raster order); connectivity 1 (4-neighbourhood) or 2 (8); `mask` limits the flood;
    `watershed_line=True` leaves a one-pixel line of 0 between regions. Plateaus are split by
    queue entry time (geodesic distance), deterministically. Returns int32 (scikit-image returns
    the markers' dtype). Marker counts and footprint arrays are not supported."""
    img = _image_2d(image)
    if connectivity not in (1, 2):
        raise InvalidInputError(f"connectivity must be 1 or 2, got {connectivity!r}")
    m = _mask_2d(mask, img.shape)
    k = None
    if markers is not None:
        k = np.asarray(markers)
        if k.shape != img.shape:
            raise InvalidInputError(f"markers (shape {k.shape}) must have the same shape as image (shape {img.shape})")
        if k.dtype.kind not in "biu":
            raise InvalidInputError(f"markers must be an integer label array, got dtype {k.dtype}")
        if k.size and (k.min() < np.iinfo(np.int32).min or k.max() > np.iinfo(np.int32).max):
            raise InvalidInputError("markers must fit in int32")
        k = np.ascontiguousarray(k, dtype=np.int32)
    return _core.segment.watershed(img, k, m, int(connectivity), bool(watershed_line))


def regional_minima(image: np.ndarray, mask: np.ndarray | None = None, connectivity: int = 1) -> np.ndarray:
    """The default markers of `watershed`: regional minima labelled 1..K in raster order."""
    img = _image_2d(image)
    return _core.segment.regional_minima(img, _mask_2d(mask, img.shape), int(connectivity))


def adjusted_rand_index(truth: np.ndarray, pred: np.ndarray) -> float:
    """Adjusted Rand index (Hubert & Arabie 1985) of two labelings of the same pixels, from their
    contingency table: 1 = identical up to renaming, about 0 = chance agreement."""
    t, q = np.asarray(truth).ravel(), np.asarray(pred).ravel()
    if t.shape != q.shape or t.size < 2:
        raise InvalidInputError(f"truth and pred must label the same >= 2 pixels, got {t.size} and {q.size}")
    _, ti = np.unique(t, return_inverse=True)
    _, pi = np.unique(q, return_inverse=True)
    table = np.zeros((ti.max() + 1, pi.max() + 1), np.int64)
    np.add.at(table, (ti, pi), 1)

    def pairs(x):
        return x * (x - 1) / 2.0

    s, a, b = pairs(table).sum(), pairs(table.sum(1)).sum(), pairs(table.sum(0)).sum()
    expected = a * b / pairs(table.sum())
    denom = (a + b) / 2 - expected
    return 1.0 if denom == 0 else float((s - expected) / denom)
