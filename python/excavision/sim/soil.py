"""Soil of a simulated pit: the nominal plane z = 0 plus roughness, bumps, clods and an optional
container wall at the image border, as a height field in the world frame (mm)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import _core
from ..errors import InvalidInputError
from ..types import Camera

__all__ = ["SoilSpec", "make_soil", "footprint_on_plane"]


@dataclass
class SoilSpec:
    """Parameters of the soil surface. All lengths in mm; `flat()` is the nominal plane alone."""

    roughness_mm: float = 1.0          # std of the fine, correlated roughness
    roughness_scale_mm: float = 10.0   # its correlation length
    bumps: int = 3                     # broad Gaussian bumps/hollows
    bump_height_mm: float = 12.0       # their peak height (sign random)
    bump_radius_mm: float = 120.0
    clods: int = 25                    # small lumps of soil
    clod_radius_mm: tuple[float, float] = (6.0, 18.0)
    clod_height_mm: tuple[float, float] = (3.0, 10.0)
    pit_wall: bool = False             # container wall rising at the image border
    wall_height_mm: float = 150.0
    wall_inset: float = 0.06           # wall foot this fraction of the footprint inside the border
    wall_ramp_mm: float = 25.0         # horizontal run of the (steep) wall face
    step_mm: float = 2.0               # grid step of the height field

    @classmethod
    def flat(cls, step_mm: float = 2.0) -> "SoilSpec":
        return cls(roughness_mm=0.0, bumps=0, clods=0, pit_wall=False, step_mm=step_mm)

    def validate(self) -> None:
        for name in ("roughness_mm", "bump_height_mm", "wall_height_mm", "wall_ramp_mm"):
            v = getattr(self, name)
            if not np.isfinite(v) or v < 0:
                raise InvalidInputError(f"SoilSpec.{name} must be finite and >= 0, got {v}")
        for name in ("roughness_scale_mm", "bump_radius_mm", "step_mm"):
            v = getattr(self, name)
            if not np.isfinite(v) or v <= 0:
                raise InvalidInputError(f"SoilSpec.{name} must be finite and > 0, got {v}")
        if self.bumps < 0 or self.clods < 0:
            raise InvalidInputError("SoilSpec.bumps and clods must be >= 0")
        if not 0 <= self.wall_inset < 0.5:
            raise InvalidInputError("SoilSpec.wall_inset must be in [0, 0.5)")
        for name in ("clod_radius_mm", "clod_height_mm"):
            lo, hi = getattr(self, name)
            if not (0 < lo <= hi) or not np.isfinite(hi):
                raise InvalidInputError(f"SoilSpec.{name} must be a range 0 < lo <= hi")


def footprint_on_plane(camera: Camera, z_mm: float = 0.0) -> tuple[float, float, float, float]:
    """(x_min, x_max, y_min, y_max) of the image corners' rays meeting the plane z = z_mm.
    Raises InvalidInputError when a corner ray does not meet the plane in front of the camera
    (a camera that looks away from the soil)."""
    c = np.asarray(camera.center_world, float)
    Rt = np.asarray(camera.R_w2c, float).T
    pts = []
    for u, v in ((0, 0), (camera.width - 1, 0), (0, camera.height - 1), (camera.width - 1, camera.height - 1)):
        d = Rt @ np.asarray(camera.backproject(float(u), float(v), 1.0))
        if not d[2] < 0 or c[2] <= z_mm:
            raise InvalidInputError(
                f"camera looks away from the soil: the ray through image corner ({u}, {v}) does not meet the plane "
                f"z = {z_mm:g} mm in front of the camera (camera centre {np.round(c, 1).tolist()} mm, ray "
                f"direction {np.round(d, 3).tolist()})")
        pts.append(c + (z_mm - c[2]) / d[2] * d)
    p = np.array(pts)
    return float(p[:, 0].min()), float(p[:, 0].max()), float(p[:, 1].min()), float(p[:, 1].max())


def make_soil(spec: SoilSpec, camera: Camera, rng: np.random.Generator, margin_mm: float = 150.0) -> _core.sim.HeightField:
    """Height field covering the camera's footprint (plus a margin) for `spec`, drawn from `rng`."""
    from scipy import ndimage

    spec.validate()
    x0, x1, y0, y1 = footprint_on_plane(camera, 0.0)
    fx0, fx1, fy0, fy1 = x0, x1, y0, y1
    x0, x1, y0, y1 = x0 - margin_mm, x1 + margin_mm, y0 - margin_mm, y1 + margin_mm
    step = spec.step_mm
    nx, ny = int(np.ceil((x1 - x0) / step)) + 1, int(np.ceil((y1 - y0) / step)) + 1
    if nx * ny > 4_000_000:
        raise InvalidInputError(f"soil grid of {nx} x {ny} samples at {step} mm is too large; raise SoilSpec.step_mm")
    xs = x0 + step * np.arange(nx)
    ys = y0 + step * np.arange(ny)
    X, Y = np.meshgrid(xs, ys)
    z = np.zeros((ny, nx))
    if spec.roughness_mm > 0:
        white = rng.standard_normal((ny, nx))
        sm = ndimage.gaussian_filter(white, spec.roughness_scale_mm / step, mode="wrap")
        z += spec.roughness_mm * sm / max(sm.std(), 1e-12)
    cx = 0.5 * (fx0 + fx1)
    cy = 0.5 * (fy0 + fy1)
    hx, hy = 0.5 * (fx1 - fx0), 0.5 * (fy1 - fy0)
    def window(bx: float, by: float, reach: float) -> tuple[slice, slice]:
        i0, i1 = np.searchsorted(xs, [bx - reach, bx + reach])
        j0, j1 = np.searchsorted(ys, [by - reach, by + reach])
        return slice(j0, j1), slice(i0, i1)

    for _ in range(spec.bumps):
        bx, by = cx + rng.uniform(-hx, hx), cy + rng.uniform(-hy, hy)
        amp = spec.bump_height_mm * rng.uniform(0.5, 1.0) * rng.choice([-1.0, 1.0])
        rad = spec.bump_radius_mm * rng.uniform(0.6, 1.4)
        w = window(bx, by, 5 * rad)  # exp(-12.5) beyond: below 1e-5 of the peak
        z[w] += amp * np.exp(-((X[w] - bx) ** 2 + (Y[w] - by) ** 2) / (2 * rad**2))
    for _ in range(spec.clods):
        bx, by = cx + rng.uniform(-hx, hx), cy + rng.uniform(-hy, hy)
        rad = rng.uniform(*spec.clod_radius_mm)
        hgt = rng.uniform(*spec.clod_height_mm)
        w = window(bx, by, rad + step)
        r2 = ((X[w] - bx) ** 2 + (Y[w] - by) ** 2) / rad**2
        z[w] += np.where(r2 < 1, hgt * np.sqrt(np.clip(1 - r2, 0, 1)), 0.0)  # a lump: half-ellipsoid
    if spec.pit_wall:
        ix, iy = hx * (1 - spec.wall_inset), hy * (1 - spec.wall_inset)
        out = np.maximum(np.abs(X - cx) - ix, np.abs(Y - cy) - iy)
        z = np.maximum(z, spec.wall_height_mm * np.clip(out / spec.wall_ramp_mm, 0, 1))
    return _core.sim.HeightField(np.ascontiguousarray(z), float(x0), float(y0), float(step))
