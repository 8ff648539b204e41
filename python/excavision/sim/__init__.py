"""Scene simulator (issue 3): soil, buried catalog bodies, the paper's rig and the trinocular rig;
exact depth, labels, textured grey renders, range noise, ground truth, presets and datasets.

Rendering is ray casting in the native core (`_core.sim`); placement and truth are vectorised numpy.
"""
from __future__ import annotations

from .dataset import PRESETS, preset_jobs, preset_scenes, write_simulated_dataset
from .geometry import axis_world, bodies_intersect, exposed_ratio, solve_centre_height, vertical_extent
from .noise import RangeNoise, apply_range_noise, range_sigma_mm
from .presets import PAPER_CONDITIONS, paper_scene, random_scene
from .scene import DepthRender, PlacedObject, Scene, trinocular_rig
from .soil import SoilSpec, footprint_on_plane, make_soil

__all__ = [
    "PAPER_CONDITIONS", "PRESETS", "DepthRender", "PlacedObject", "RangeNoise", "Scene", "SoilSpec",
    "apply_range_noise", "axis_world", "bodies_intersect", "exposed_ratio", "footprint_on_plane", "make_soil",
    "paper_scene", "preset_jobs", "preset_scenes", "random_scene", "range_sigma_mm", "solve_centre_height", "trinocular_rig",
    "vertical_extent", "write_simulated_dataset",
]
