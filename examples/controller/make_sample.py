"""Write a one-image BOP dataset for the controller example: a simulated pit with a 75 mm shell
(paper condition 1) seen by the paper's rig, with stereo-like range noise."""
import sys

import numpy as np

import excavision as ev

out = sys.argv[1]
scene = ev.sim.paper_scene(1, "shell-75", seed=0)
r = scene.render_depth()
depth = ev.sim.apply_range_noise(r.depth_mm, 513.5, np.random.default_rng(0))
with ev.io.DatasetWriter(out) as w:
    w.add_image(1, 0, scene.camera, depth, depth_scale=1.0)
print(f"wrote {out}")
