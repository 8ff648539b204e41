"""Scene simulator (issue 3): soil, buried catalog bodies, the paper's rig and the trinocular rig;
exact depth, labels, textured grey renders, range noise, ground truth, presets and datasets.

Rendering is ray casting in the native core (`_core.sim`); placement and truth are vectorised numpy.

    import numpy as np, excavision as ev
    scene = ev.sim.Scene(soil=ev.sim.SoilSpec(), seed=1)          # paper rig, rough soil
    k = scene.add_object("shell-75", 0.0, 0.0, phi=np.radians(20), theta=np.radians(30), exposed_ratio=0.5)
    scene.add_neighbour(k, "shell-90", distance_mm=160.0, relative_heading=np.radians(30))
    r = scene.render_depth()                   # .depth_mm (NaN = nothing), .labels (k + 1), .points_world
    left_right_up = scene.render_stereo()      # three uint8 images of scene.rig()
    noisy = ev.sim.apply_range_noise(r.depth_mm, 513.5, np.random.default_rng(0))
    truth = scene.ground_truth(r)              # per object: R_m2c, t_m2c, info {visib_fract, exposed_ratio, ...}
    scene9 = ev.sim.paper_scene(9, "shell-90", seed=3)   # the paper's conditions 1..9

Choices where the issue is silent: an object's position is its centre (half-way along the axis);
exposed ratio 1 rests the body on the soil, 0 buries it 1 mm under; an end (base, nose) is
visible when >= 5 visible pixels lie within 5 % of the length of it; 5-9 metal-finder dipoles at
the centres of equal axial slices, weighted by steel volume; a support of a stack sits as high as
it can while touching the upper body from below (its exposed ratio is measured, not requested).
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
