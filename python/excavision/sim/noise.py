"""Range noise of a stereo-like sensor for depth-only scenes (issue 3): sigma(z) = z^2 sigma_d / (f B),
spatially correlated over the matching window, dropouts near silhouettes and on low texture, and
the paper's 1 mm range gradation."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InvalidInputError

__all__ = ["RangeNoise", "apply_range_noise", "range_sigma_mm"]


@dataclass
class RangeNoise:
    sigma_disparity_px: float = 0.25    # disparity noise of the matcher (px)
    baseline_mm: float = 100.0          # the rig's baseline
    window_px: int = 7                  # correlation window of the error (a matching window)
    silhouette_jump_mm: float = 10.0    # depth step that makes a silhouette
    silhouette_px: int = 2              # dropout band on each side of a silhouette
    silhouette_drop_prob: float = 0.5
    low_texture_std: float = 3.0        # local grey std below which matching fails (needs a texture)
    texture_window_px: int = 15
    quantum_mm: float = 1.0             # range gradation; 0 keeps the float value

    def validate(self) -> None:
        for name in ("sigma_disparity_px", "silhouette_jump_mm", "low_texture_std", "quantum_mm"):
            v = getattr(self, name)
            if not np.isfinite(v) or v < 0:
                raise InvalidInputError(f"RangeNoise.{name} must be finite and >= 0, got {v}")
        if not np.isfinite(self.baseline_mm) or self.baseline_mm <= 0:
            raise InvalidInputError("RangeNoise.baseline_mm must be > 0")
        if self.window_px < 1 or self.texture_window_px < 1 or self.silhouette_px < 0:
            raise InvalidInputError("RangeNoise windows must be >= 1 px and silhouette_px >= 0")
        if not 0 <= self.silhouette_drop_prob <= 1:
            raise InvalidInputError("RangeNoise.silhouette_drop_prob must be in [0, 1]")


def range_sigma_mm(z_mm: np.ndarray, f_px: float, model: RangeNoise) -> np.ndarray:
    """Stereo range error sigma(z) = z^2 sigma_d / (f B) (mm)."""
    return np.asarray(z_mm) ** 2 * model.sigma_disparity_px / (f_px * model.baseline_mm)


def apply_range_noise(depth_mm: np.ndarray, f_px: float, rng: np.random.Generator, model: RangeNoise | None = None,
                      texture: np.ndarray | None = None) -> np.ndarray:
    """Noisy copy of an exact depth image (float32, NaN invalid). `texture` (grey image of the
    same view, optional) drives the low-texture dropouts."""
    import cv2
    from scipy import ndimage

    model = model or RangeNoise()
    model.validate()
    depth = np.asarray(depth_mm, np.float32)
    if depth.ndim != 2:
        raise InvalidInputError("apply_range_noise: depth must be 2-D")
    if not np.isfinite(f_px) or f_px <= 0:
        raise InvalidInputError("apply_range_noise: f_px must be > 0")
    valid = np.isfinite(depth)
    z = np.where(valid, depth, 0.0).astype(np.float64)
    # Correlated unit-variance noise: a w x w box filter of white noise has std 1/w.
    w = model.window_px
    n = rng.standard_normal(depth.shape)
    if w > 1:
        n = cv2.blur(n, (w, w), borderType=cv2.BORDER_REFLECT) * w
    out = z + range_sigma_mm(z, f_px, model) * n
    drop = ~valid
    # Silhouettes: a depth step between neighbours, widened to a band, dropped at random.
    zz = np.where(valid, z, np.inf)
    jump = np.zeros_like(valid)
    for ax in (0, 1):
        d = np.abs(np.diff(zz, axis=ax))
        step = ~(d <= model.silhouette_jump_mm)  # includes steps to invalid pixels
        if ax == 0:
            jump[1:, :] |= step
            jump[:-1, :] |= step
        else:
            jump[:, 1:] |= step
            jump[:, :-1] |= step
    if model.silhouette_px > 0:
        jump = ndimage.binary_dilation(jump, iterations=model.silhouette_px)
    drop |= jump & (rng.random(depth.shape) < model.silhouette_drop_prob)
    if texture is not None:
        tex = np.asarray(texture, np.float64)
        if tex.shape != depth.shape:
            raise InvalidInputError("apply_range_noise: texture must have the depth's shape")
        k = (model.texture_window_px, model.texture_window_px)
        mean = cv2.blur(tex, k)
        std = np.sqrt(np.maximum(cv2.blur(tex * tex, k) - mean * mean, 0.0))
        drop |= std < model.low_texture_std
    if model.quantum_mm > 0:
        out = np.rint(out / model.quantum_mm) * model.quantum_mm
    out = out.astype(np.float32)
    out[drop | ~(out > 0)] = np.nan
    return out
