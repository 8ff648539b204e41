"""Write a one-image BOP dataset for the controller example: the paper's rig over flat soil with
one raised box (a stand-in object), so the controller's summary has something to find."""
import sys

import numpy as np

import excavision as ev

out = sys.argv[1]
cam = ev.Camera.paper_rig()
depth = np.full((cam.height, cam.width), 700.0, np.float32)
depth[200:260, 250:400] = 650.0  # 50 mm above the soil
with ev.io.DatasetWriter(out) as w:
    w.add_image(1, 0, cam, depth, depth_scale=0.1)
print(f"wrote {out}")
