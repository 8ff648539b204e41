"""`excavision show` (CONTRACT §6): figures of every stage of one image, and the geometry helpers
behind them checked against the native camera and the simulator's truth."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

import excavision as ev
from excavision import figures, io


def _exe() -> str:
    return str(Path(sys.executable).with_name("excavision"))


def test_segment_points_world_matches_the_native_camera():
    scene = ev.sim.paper_scene(3, "shell-90", seed=2)
    r = scene.render_depth()
    cam = scene.camera
    mask = r.labels == 1
    P = figures.segment_points_world(r.depth_mm, cam, mask)
    v, u = np.nonzero(mask & np.isfinite(r.depth_mm))
    assert len(P) == len(u) > 1000
    for k in np.random.default_rng(0).choice(len(u), 25, replace=False):
        ref = cam.camera_to_world(cam.backproject(float(u[k]), float(v[k]), float(r.depth_mm[v[k], u[k]])))
        np.testing.assert_allclose(P[k], ref, atol=1e-6)
    # and they are the simulator's own surface points of that object
    np.testing.assert_allclose(P, r.points_world[mask & np.isfinite(r.depth_mm)], atol=0.05)


def test_ground_truth_poses_back_to_world_cover_the_visible_truth():
    scene = ev.sim.paper_scene(7, "shell-75", seed=1)  # two touching shells
    r = scene.render_depth()
    gt = scene.ground_truth(r)
    rec = io.ImageRecord(1, 0, scene.camera, 1.0, gt=[io.GtObject(g["obj_id"], g["R_m2c"], g["t_m2c"]) for g in gt])
    poses = figures._gt_poses_m2w(rec)
    for k, (p, o) in enumerate(zip(poses, scene.objects)):
        np.testing.assert_allclose(np.asarray(p.R), np.asarray(o.pose_m2w.R), atol=1e-9)
        np.testing.assert_allclose(np.asarray(p.t), np.asarray(o.pose_m2w.t), atol=1e-6)
        alone = figures._render(scene.camera, [o.model], [p])["labels"] == 1
        visible = r.labels == k + 1
        assert visible.sum() > 500 and np.all(alone[visible])


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("show") / "ds"
    ev.sim.write_simulated_dataset(root, "paper", 1, seed=4, stereo=True)
    return root


def test_cli_show_writes_every_stage_and_refuses_to_overwrite(dataset, tmp_path):
    out = tmp_path / "fig"
    r = subprocess.run([_exe(), "show", str(dataset), "--scene", "7", "--image", "0", "--out", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    for name in figures.FIGURES:
        img = cv2.imread(str(out / name))
        assert img is not None and img.shape[0] > 200 and img.shape[1] > 400, name
        assert img.std() > 5, name  # not a blank canvas
    before = (out / "axes.png").read_bytes()
    r = subprocess.run([_exe(), "show", str(dataset), "--scene", "7", "--image", "0", "--out", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 1 and "exists" in r.stderr and "--force" in r.stderr
    assert (out / "axes.png").read_bytes() == before
    r = subprocess.run([_exe(), "show", str(dataset), "--scene", "7", "--image", "0", "--out", str(out), "--force",
                        "--source", "stereo"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


def test_cli_show_bad_input(dataset, tmp_path):
    r = subprocess.run([_exe(), "show", str(dataset), "--scene", "99", "--image", "0", "--out", str(tmp_path / "x")],
                       capture_output=True, text=True)
    assert r.returncode == 1 and "no image 99/0" in r.stderr, r.stderr
    r = subprocess.run([_exe(), "show", str(dataset), "--scene", "1", "--image", "0", "--out", str(tmp_path / "x"),
                        "--source", "laser"], capture_output=True, text=True)
    assert r.returncode == 1 and "source must be" in r.stderr, r.stderr
    assert not (tmp_path / "x").exists()
