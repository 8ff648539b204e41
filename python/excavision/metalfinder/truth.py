"""Metal-finder truth for simulated scenes (issue 3's ground truth): each object's dipoles and
weights become a TargetModel with the catalog's polarizabilities along its true axis."""
from __future__ import annotations

import numpy as np

from ..catalog import Catalog
from .physics import TargetModel, polarizability

__all__ = ["target_from_truth"]


def target_from_truth(infos: list[dict], obj_ids: list[int], catalog: Catalog | None = None) -> TargetModel:
    """All objects of a scene (scene_gt_info entries with `dipoles_world_mm`, `dipole_weights`,
    `axis`) as one TargetModel: the whole scene's metal, neighbours included."""
    catalog = catalog or Catalog.builtin()
    pos, alphas = [], []
    for info, obj_id in zip(infos, obj_ids):
        m = catalog[obj_id]
        a = polarizability(np.asarray(info["axis"], float), m.alpha_axial_m3, m.alpha_transverse_m3)
        w = np.asarray(info["dipole_weights"], float)
        w = w / w.sum()
        pos.append(np.asarray(info["dipoles_world_mm"], float))
        alphas.append(w[:, None, None] * a[None])
    return TargetModel(np.vstack(pos), np.concatenate(alphas))
