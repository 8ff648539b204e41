"""Hypotheses the metal finder must settle: the detection's candidate poses of the hidden part,
each a whole shell with its vision prior, plus an explicit other/clutter hypothesis."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..catalog import Catalog
from ..errors import InvalidInputError

__all__ = ["Hypothesis", "hypotheses_from_detection", "tangent_basis"]

MIN_POS_VAR_MM2 = 1.0
MIN_AXIS_VAR_RAD2 = 1e-4


def tangent_basis(axis: np.ndarray) -> np.ndarray:
    """Two unit vectors (2, 3) orthogonal to `axis`: the first horizontal when possible, so that
    the covariance's axis components are heading-like and inclination-like."""
    u = np.asarray(axis, float) / np.linalg.norm(axis)
    e1 = np.cross([0.0, 0.0, 1.0], u)
    if np.linalg.norm(e1) < 1e-6:
        e1 = np.array([1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(u, e1)
    return np.stack([e1, e2])


@dataclass
class Hypothesis:
    label: str                    # candidate index ("0", "1", ...) or "other"
    centre_mm: np.ndarray         # world, model centre
    axis: np.ndarray              # world, unit
    length_mm: float
    alpha_axial_m3: float
    alpha_transverse_m3: float
    radius_mm: float
    prior: float                  # prior probability
    covariance: np.ndarray        # 5x5: position (mm) + axis tangent (rad)
    obj_id: int = 0               # catalog type (0: not given)
    profile: np.ndarray | None = None  # catalog [[z, r], ...]: dipoles weighted by volume (None: evenly)

    def target(self, centre=None, axis=None, n_dipoles: int | None = None):
        """The metal of this hypothesis (optionally at another pose) as the finder sees it:
        `n_dipoles` (default: dipole_count of its length) weighted by the profile's volume."""
        from .physics import TargetModel, dipole_count, volume_weights

        n_dipoles = dipole_count(self.length_mm) if n_dipoles is None else n_dipoles
        w = None if self.profile is None else volume_weights(self.profile, n_dipoles)
        return TargetModel.shell(self.centre_mm if centre is None else centre, self.axis if axis is None else axis,
                                 self.length_mm, self.alpha_axial_m3, self.alpha_transverse_m3, n_dipoles, w)

    def __post_init__(self) -> None:
        self.centre_mm = np.asarray(self.centre_mm, float).reshape(3)
        a = np.asarray(self.axis, float).reshape(3)
        if not (np.all(np.isfinite(self.centre_mm)) and np.all(np.isfinite(a)) and np.linalg.norm(a) > 0):
            raise InvalidInputError(f"hypothesis {self.label}: centre and axis must be finite, axis non-zero")
        self.axis = a / np.linalg.norm(a)
        cov = np.asarray(self.covariance, float).reshape(5, 5)
        if not np.all(np.isfinite(cov)):
            raise InvalidInputError(f"hypothesis {self.label}: covariance is not finite")
        cov = 0.5 * (cov + cov.T)
        # A slide that vision cannot observe has (near) infinite variance; a fit that vision pins
        # exactly has ~0. Clamp both so the prior stays a proper Gaussian.
        w, V = np.linalg.eigh(cov)
        floor = np.array([MIN_POS_VAR_MM2] * 3 + [MIN_AXIS_VAR_RAD2] * 2)
        w = np.clip(w, floor.min(), 1e6)
        cov = (V * w) @ V.T + np.diag(floor)
        self.covariance = cov


def hypotheses_from_detection(detection: dict, catalog: Catalog | None = None, p_other: float = 0.1) -> list[Hypothesis]:
    """From a report detection (CONTRACT §5): one hypothesis per candidate (weight = prior) with
    the detection's covariance; `other` is added by the fusion itself. A candidate's `obj_id`
    (a runner-up type the camera could not rule out) selects its body: length, polarizabilities
    and radius; without one it is the detection's type."""
    catalog = catalog or Catalog.builtin()

    def model_of(obj_id):
        try:
            return catalog[int(obj_id)]
        except (KeyError, TypeError, ValueError):
            raise InvalidInputError(f"detection obj_id {obj_id!r} is not in the catalog") from None

    model_of(detection.get("obj_id"))
    cands = detection.get("candidates") or [
        {"position_mm": detection["position_mm"], "axis": detection["axis"], "weight": 1.0}
    ]
    weights = np.array([float(c.get("weight", 1.0)) for c in cands])
    if not np.all(np.isfinite(weights)) or np.any(weights < 0) or weights.sum() <= 0:
        raise InvalidInputError("candidate weights must be finite, >= 0 and not all 0")
    weights = weights / weights.sum() * (1.0 - p_other)
    cov = np.asarray(detection.get("covariance", np.diag([25.0, 25.0, 25.0, 1e-3, 1e-3])), float)
    out = []
    for i, (c, w) in enumerate(zip(cands, weights)):
        oid = int(c.get("obj_id") or detection["obj_id"])
        model = model_of(oid)
        alpha_ax = model.alpha_axial_m3 or 1e-4 * model.length_mm * model.calibre_mm**2 / 1e3
        alpha_tr = model.alpha_transverse_m3 or 0.25 * alpha_ax
        out.append(Hypothesis(str(i), c["position_mm"], c["axis"], model.length_mm, alpha_ax, alpha_tr,
                              model.max_radius_mm, float(w), cov, oid, np.asarray(model.profile, float)))
    return out
