"""Trinocular stereo (paper Sections 2, 4.1-4.2): the three-eye camera's range image.

Multiple-baseline SAD (Okutomi & Kanade 1993): the horizontal and the vertical pair's costs are
summed on one inverse-depth axis before the winner-take-all, aggregated with running sums in the
C++ core (`excavision._core`), with equiangular sub-pixel refinement (no pixel-locking). Binocular
mode (`match_pair`) is the same matcher with one pair.

    depth_mm, valid = ev.stereo.range_from_trinocular(images, rig, config)
    disparity = ev.stereo.match_pair(left, right, min_disparity=0, num_disparities=64)
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from . import _core
from .config import Config, StereoConfig
from .errors import InvalidInputError
from .types import Camera

__all__ = ["Rig", "disparity_to_depth", "fraction_histogram", "match_multibaseline", "match_pair",
           "range_from_trinocular", "subpixel_histogram"]


class Rig:
    """Two or three cameras: 0 = reference (the range image's camera), 1 = horizontal (offset along
    +x of the reference image), 2 = vertical (offset along +y). Validated on construction."""

    def __init__(self, native: _core.Rig):
        self._native = native

    @classmethod
    def from_cameras(cls, cameras: Sequence[Camera], distortion: Sequence[Sequence[float]] | None = None) -> "Rig":
        """From `ev.Camera`s (as `read_dataset` gives in `ImageRecord.stereo_cameras`)."""
        cams = list(cameras)
        dist = [list(map(float, d)) for d in distortion] if distortion is not None else []
        return cls(_core.Rig(cams, dist))

    @classmethod
    def from_opencv_yaml(cls, path: str | Path) -> "Rig":
        """OpenCV FileStorage YAML/XML: K1|M1, D1, K2|M2, D2, R, T (x2 = R x1 + T, as
        cv2.stereoCalibrate), optional K3|M3, D3, R13, T13, and image_width/image_height or
        image_size. The world frame is camera 1's (the reference)."""
        return cls(_core.Rig.from_opencv_file(str(path)))

    @property
    def cameras(self) -> list[Camera]:
        return list(self._native.cameras)

    @property
    def native(self) -> _core.Rig:
        return self._native

    def baseline(self, k: int) -> np.ndarray:
        """Centre of camera k in the reference camera frame (mm)."""
        return np.asarray(self._native.baseline(k))

    def rectify(self) -> _core.RectifiedRig:
        """The common rectification (`.aligned` when nothing needs warping; `.apply(images)`)."""
        return _core.rectify(self._native)

    def __len__(self) -> int:
        return len(self._native.cameras)

    def __repr__(self) -> str:
        return repr(self._native)


def _as_rig(rig: Rig | Sequence[Camera]) -> Rig:
    if isinstance(rig, Rig):
        return rig
    if isinstance(rig, _core.Rig):
        return Rig(rig)
    return Rig.from_cameras(rig)


def _stereo_config(config: Config | StereoConfig | None) -> _core.StereoConfig:
    if config is None:
        config = Config()
    if isinstance(config, StereoConfig):
        config = Config(stereo=config)
    if not isinstance(config, Config):
        raise InvalidInputError(f"config must be an ev.Config or ev.config.StereoConfig, got {type(config).__name__}")
    return config.to_native().stereo


def _options(block_size: int, subpixel: str, threads: int, **validation) -> _core.MatchOptions:
    o = _core.MatchOptions()
    o.block_size = int(block_size)
    o.subpixel = subpixel
    o.threads = int(threads)
    for key, value in validation.items():
        if value is not None:
            setattr(o, key, value)
    return o


def match_pair(left: np.ndarray, right: np.ndarray, min_disparity: int, num_disparities: int, block_size: int = 15,
               *, subpixel: str = "equiangular", prefilter: str | None = None, uniqueness_ratio: int | None = None,
               texture_threshold: int | None = None, lr_max_diff: int | None = None,
               speckle_window_px: int | None = None, speckle_range_px: float | None = None,
               threads: int = 0) -> np.ndarray:
    """Binocular mode on a rectified pair (right sees the left pixel at u - d): float32 disparity
    of the left image in px, NaN invalid. Validation defaults are `StereoConfig`'s."""
    o = _options(block_size, subpixel, threads, prefilter=prefilter, uniqueness_ratio=uniqueness_ratio,
                 texture_threshold=texture_threshold, lr_max_diff=lr_max_diff,
                 speckle_window_px=speckle_window_px, speckle_range_px=speckle_range_px)
    return _core.match_pair(left, right, int(min_disparity), int(num_disparities), o)


def match_multibaseline(reference: np.ndarray, targets: Sequence[np.ndarray], directions: Sequence[str],
                        min_disparity: int, num_disparities: int, scales: Sequence[float] | None = None,
                        block_size: int = 15, *, subpixel: str = "equiangular", threads: int = 0,
                        **validation) -> np.ndarray:
    """Rectified multi-baseline matching: `directions` "horizontal" (target sees u - s*d) or
    "vertical" (v - s*d), `scales` s per pair (default 1). Disparity on the common axis, NaN invalid."""
    scales = [1.0] * len(targets) if scales is None else [float(s) for s in scales]
    o = _options(block_size, subpixel, threads, **validation)
    return _core.match_multibaseline(reference, list(targets), list(directions), scales, int(min_disparity),
                                     int(num_disparities), o)


def range_from_trinocular(images: Sequence[np.ndarray], rig: Rig | Sequence[Camera],
                          config: Config | StereoConfig | None = None, threads: int = 0
                          ) -> tuple[np.ndarray, np.ndarray]:
    """Range image of the reference camera: (depth_mm float32 z-depth, NaN invalid; valid bool).

    `images` are the raw 8-bit grey images of the rig's cameras (0 reference, 1 horizontal,
    2 vertical); the rig is rectified when not already aligned. Depth range, window and
    validation come from `config.stereo`. Pixels seen by only two cameras still get depth."""
    native_rig = _as_rig(rig).native
    depth, valid, _ = _core.range_from_rig(list(images), native_rig, _stereo_config(config), int(threads))
    return depth, valid


def subpixel_histogram(disparity: np.ndarray, bins: int = 10) -> np.ndarray:
    """Counts of the fractional parts d - floor(d) of the finite disparities in `bins` equal bins
    of [0, 1). Pixel-locking shows as piles near 0 and 1."""
    return np.asarray(_core.subpixel_histogram(np.asarray(disparity, dtype=np.float32), int(bins)))


fraction_histogram = subpixel_histogram


def disparity_to_depth(disparity: np.ndarray, focal_px: float, baseline_mm: float, doffs_px: float = 0.0
                       ) -> np.ndarray:
    """Triangulation z = f B / (d + doffs) in mm (doffs: Middlebury's principal-point offset between
    the two cameras, 0 for our rectified rigs); NaN where d + doffs <= 0 or d is NaN."""
    d = np.asarray(disparity, dtype=np.float64) + float(doffs_px)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(d > 0, float(focal_px) * float(baseline_mm) / d, np.nan)
    return z.astype(np.float32)
