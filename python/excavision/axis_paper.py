"""Axis estimation, the paper's method (paper Section 4.4; issue 6, deliverable 2), in the native core.

`paper_axis(points_xyz, camera_centre, radius_mm, config=None)` returns a read-only
`PaperAxisResult` (`_core.PaperAxisResult`): `found` (False is the paper's "no axis" outcome,
with `reason`), the principal axis `point` / unit `direction` (PCA of the ellipse centres), the
initial inertial axis (`inertial_point`, `inertial_direction`, `inertial_eigenvalues`), the slice
plane basis (`plane_u`, `plane_v`) and per-slice records `slices` (`PaperAxisSlice`: position,
point counts, status, conic type, ellipse centre in 2-D and world, semi-axes, angle).
See cpp/include/excavision/axis_paper.hpp for the steps.
"""
from __future__ import annotations

from typing import Union

import numpy as np

from . import _core
from .config import AxisConfig, Config
from .errors import InvalidInputError
from .fit import points_xyz_array

PaperAxisResult = _core.PaperAxisResult
PaperAxisSlice = _core.PaperAxisSlice

__all__ = ["PaperAxisResult", "PaperAxisSlice", "paper_axis"]


def _native_axis_config(config: Union[None, Config, AxisConfig, "_core.AxisConfig"]) -> "_core.AxisConfig":
    if config is None:
        return _core.AxisConfig()
    if isinstance(config, _core.AxisConfig):
        return config
    if isinstance(config, Config):
        config = config.axis
    if isinstance(config, AxisConfig):
        native = _core.AxisConfig()
        for key, value in config.model_dump().items():
            setattr(native, key, value)
        return native
    raise InvalidInputError(
        f"config must be None, an excavision Config, a Config.axis section or a native AxisConfig, got {type(config).__name__}"
    )


def paper_axis(points_xyz, camera_centre, radius_mm: float, config=None) -> PaperAxisResult:
    """The paper's axis of one object from its (N, 3) world points (mm).

    camera_centre: (3,) camera centre in the world (the slice point nearest to it centres the
    paper's selection circle). radius_mm: the object radius (calibre / 2). config: None (defaults:
    8 mm slices, +-2 mm slabs, Kanatani renormalization), a `Config`, its `axis` section or a
    native `_core.AxisConfig`.
    """
    p = points_xyz_array(points_xyz)
    c = np.asarray(camera_centre, dtype=np.float64).reshape(-1)
    if c.shape != (3,):
        raise InvalidInputError(f"camera_centre must hold 3 coordinates, got shape {np.shape(camera_centre)}")
    return _core.paper_axis(p, c, float(radius_mm), _native_axis_config(config))
