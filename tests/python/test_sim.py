"""Scene simulator (issue 3) against closed forms, independent oracles and its own ground truth."""
from __future__ import annotations

import filecmp
from pathlib import Path

import numpy as np
import pytest

import excavision as ev
from excavision import _core
from excavision.sim import geometry as geo

R_CYL, L_CYL = 37.5, 250.0


@pytest.fixture(scope="module")
def cylinder() -> ev.BodyOfRevolution:
    return ev.BodyOfRevolution(99, "cylinder", 2 * R_CYL, np.array([[0.0, R_CYL], [L_CYL, R_CYL]]))


@pytest.fixture(scope="module")
def catalog() -> ev.Catalog:
    return ev.Catalog.builtin()


def _world_rays(cam: ev.Camera) -> tuple[np.ndarray, np.ndarray]:
    """Camera centre and world directions (camera-frame z = 1, so t = z-depth) of every pixel."""
    K = np.asarray(cam.K)
    v, u = np.mgrid[0:cam.height, 0:cam.width]
    d_cam = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u, float)], -1)
    return np.asarray(cam.center_world), d_cam.reshape(-1, 3) @ np.asarray(cam.R_w2c)


def _closed_form_cylinder(o, d, base, axis, R, L):
    """Nearest t of the rays o + t d on a capped cylinder (base point, unit axis, radius, length)."""
    oc = o - base
    dpar, opar = d @ axis, oc @ axis
    dp = d - dpar[:, None] * axis
    op = oc - opar * axis
    A, B, C = (dp * dp).sum(1), 2 * (dp @ op), op @ op - R * R
    disc = B * B - 4 * A * C
    t = np.full(len(d), np.inf)
    with np.errstate(invalid="ignore", divide="ignore"):
        for s in (-1.0, 1.0):
            ts = (-B + s * np.sqrt(disc)) / (2 * A)
            z = opar + ts * dpar
            ok = (disc >= 0) & (ts > 0) & (z >= 0) & (z <= L)
            t = np.where(ok & (ts < t), ts, t)
        for zc in (0.0, L):
            ts = (zc - opar) / dpar
            p = oc + ts[:, None] * d - zc * axis
            ok = (ts > 0) & ((p * p).sum(1) <= R * R)
            t = np.where(ok & (ts < t), ts, t)
    return t


# ----------------------------------------------------------------------------- depth vs. closed form
def test_lone_cylinder_on_plane_matches_closed_form(cylinder):
    scene = ev.sim.Scene(soil=None, seed=1)
    phi = np.radians(23.0)
    k = scene.add_object(cylinder, 20.0, -15.0, phi, 0.0, exposed_ratio=1.0)
    obj = scene.objects[k]
    np.testing.assert_allclose(obj.centre_world[2], R_CYL, atol=0.05)  # lying on the plane
    r = scene.render_depth()
    o, d = _world_rays(scene.camera)
    t_ref = _closed_form_cylinder(o, d, np.asarray(obj.pose_m2w.t), obj.axis_world, R_CYL, L_CYL).reshape(480, 640)
    on_obj = r.labels == 1
    assert on_obj.sum() > 5000
    # Every pixel whose closed-form ray meets the cylinder shows it, and nothing else does.
    np.testing.assert_array_equal(on_obj, np.isfinite(t_ref))
    assert np.abs(r.depth_mm[on_obj] - t_ref[on_obj]).max() < 0.01
    np.testing.assert_allclose(r.depth_mm[~on_obj], 700.0, atol=1e-3)  # the plane z = 0


def test_plane_alone_is_constant_and_tilted_camera_matches_ray_plane():
    scene = ev.sim.Scene(soil=None)
    r = scene.render_depth()
    np.testing.assert_allclose(r.depth_mm, 700.0, atol=1e-3)
    assert not r.labels.any()
    # A camera pitched by 20 deg about its x axis: depth of the plane z = 0 by ray-plane.
    a = np.radians(20.0)
    base = np.asarray(ev.Camera.paper_rig().R_w2c)
    Rx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    R = Rx @ base
    c = np.array([0.0, 50.0, 800.0])
    cam = ev.Camera(np.asarray(ev.Camera.paper_rig().K), 640, 480, R, -R @ c)
    out = _core.sim.render(cam, ev.sim.Scene(cam).soil, [], [], False)
    o, dirs = _world_rays(cam)
    np.testing.assert_allclose(out["depth_mm"].ravel(), -o[2] / dirs[:, 2], rtol=0, atol=2e-3)


# ----------------------------------------------------------------------------- exposed ratio
def _exposed_oracle(model, pose, soil, dz=0.4):
    """Independent brute force: top of the body on vertical columns by point sampling of the
    inside test r_xy <= r(z) in the model frame (profile interpolated by numpy), against the
    soil height."""
    x, y = geo.footprint_grid(model, pose, n_target=6000)
    lo, hi = geo.z_range(model, pose)
    zs = np.arange(lo - dz, hi + dz, dz)
    R, t = np.asarray(pose.R), np.asarray(pose.t)
    prof = np.asarray(model.profile)
    tops = np.full(len(x), -np.inf)
    for s in range(0, len(x), 1000):
        X = np.stack(np.broadcast_arrays(x[s:s + 1000, None], y[s:s + 1000, None], zs[None, :]), -1).reshape(-1, 3)
        q = (X - t) @ R
        r = np.interp(q[:, 2], prof[:, 0], prof[:, 1], left=-1.0, right=-1.0)
        inside = np.hypot(q[:, 0], q[:, 1]) <= r
        Z = np.where(inside.reshape(-1, len(zs)), zs[None, :], -np.inf)
        tops[s:s + 1000] = Z.max(1)
    foot = np.isfinite(tops)
    h = soil.height_at(x[foot], y[foot])
    return float(np.mean(tops[foot] > h))


@pytest.mark.parametrize("mid,theta_deg,e", [(1, 0, 0.7), (2, 30, 0.4), (1, 60, 0.5), (2, 90, 0.2), (1, 45, 0.15)])
def test_exposed_ratio_within_2_percent_of_request(catalog, mid, theta_deg, e):
    scene = ev.sim.Scene(soil=ev.sim.SoilSpec(roughness_mm=1.5, bumps=2, clods=30), seed=mid + theta_deg)
    k = scene.add_object(mid, 30.0, -20.0, np.radians(40.0), np.radians(theta_deg), exposed_ratio=e)
    o = scene.objects[k]
    assert abs(o.exposed_ratio - e) <= 0.02
    assert abs(_exposed_oracle(o.model, o.pose_m2w, scene.soil) - e) <= 0.02


def test_exposed_ratio_of_horizontal_cylinder_closed_form(cylinder):
    # Axis at height c < 0 on the plane z = 0: the exposed strip is |s| < sqrt(R^2 - c^2) wide,
    # so the ratio is sqrt(R^2 - c^2) / R and the centre must sit at c = -R sqrt(1 - e^2).
    for e in (0.2, 0.5, 0.8, 0.95):
        scene = ev.sim.Scene(soil=None)
        k = scene.add_object(cylinder, 0.0, 0.0, np.radians(-35.0), 0.0, exposed_ratio=e)
        c = scene.objects[k].centre_world[2]
        assert abs(np.sqrt(R_CYL**2 - c**2) / R_CYL - e) <= 0.02
        assert c == pytest.approx(-R_CYL * np.sqrt(1 - e * e), abs=0.02 * R_CYL)
    scene = ev.sim.Scene(soil=None)
    k = scene.add_object(cylinder, 0.0, 0.0, 0.0, 0.0, exposed_ratio=0.0)
    assert scene.objects[k].exposed_ratio == 0.0
    assert scene.ground_truth()[0]["info"]["px_count_visib"] == 0


def test_buried_parts_never_visible(catalog):
    scene = ev.sim.Scene(soil=ev.sim.SoilSpec(roughness_mm=2.0, bumps=3, clods=40), seed=5)
    scene.add_object(1, -80.0, 0.0, 0.3, np.radians(35.0), exposed_ratio=0.45)
    scene.add_object(2, 150.0, 30.0, 2.0, np.radians(10.0), exposed_ratio=0.6)
    r = scene.render_depth()
    for k, o in enumerate(scene.objects):
        mask = r.labels == k + 1
        assert mask.sum() > 500
        p = r.points_world[mask].astype(float)
        # Every visible object point is at or above the soil there.
        assert np.all(p[:, 2] >= scene.soil.height_at(p[:, 0], p[:, 1]) - 1e-3)
        # Where the body alone would be seen but the scene shows soil, the soil is in front.
        alone = _core.sim.render(scene.camera, None, [o.model], [o.pose_m2w], False)
        hidden = (alone["labels"] == 1) & (r.labels == 0)
        assert hidden.sum() > 500
        assert np.all(r.depth_mm[hidden] <= alone["depth_mm"][hidden] + 1e-3)
        g = scene.ground_truth(r)[k]["info"]
        assert g["visib_fract"] == pytest.approx(mask.sum() / (alone["labels"] == 1).sum())


# ----------------------------------------------------------------------------- stereo
@pytest.fixture(scope="module")
def stereo_scene():
    scene = ev.sim.paper_scene(8, 1, seed=2)
    return scene, scene.render_stereo(sensor_noise=2.0), scene.render_depth()


@pytest.mark.parametrize("cam_index", [1, 2])
def test_stereo_images_consistent_with_depth(stereo_scene, cam_index):
    import cv2

    scene, imgs, r0 = stereo_scene
    cam = scene.rig()[cam_index]
    c0 = np.asarray(scene.camera.center_world)
    assert np.linalg.norm(np.asarray(cam.center_world) - c0) == pytest.approx(100.0)
    P = r0.points_world.reshape(-1, 3).astype(float)
    pc = P @ np.asarray(cam.R_w2c).T + np.asarray(cam.t_w2c)
    K = np.asarray(cam.K)
    u = K[0, 0] * pc[:, 0] / pc[:, 2] + K[0, 2]
    v = K[1, 1] * pc[:, 1] / pc[:, 2] + K[1, 2]
    # The true disparity of the rectified pair is f B / z along the baseline's image axis.
    shift = (np.arange(640)[None, :] - u.reshape(480, 640)) if cam_index == 1 else \
        (np.arange(480)[:, None] - v.reshape(480, 640))
    np.testing.assert_allclose(shift, 513.5 * 100.0 / r0.depth_mm, rtol=1e-5)
    # Pixels also seen from camera c (not occluded there), away from the border.
    rc = scene.render_depth(cam)
    ui, vi = np.rint(u).astype(int), np.rint(v).astype(int)
    ok = (ui >= 8) & (ui < 632) & (vi >= 8) & (vi < 472)
    zc = np.full(len(u), np.nan)
    zc[ok] = rc.depth_mm[vi[ok], ui[ok]]
    ok &= np.abs(zc - pc[:, 2]) < 1.0
    assert ok.mean() > 0.7
    ref = imgs[0].astype(np.float32).ravel()

    def mad(off: float) -> float:
        mx = (u + (off if cam_index == 1 else 0)).reshape(480, 640).astype(np.float32)
        my = (v + (off if cam_index == 2 else 0)).reshape(480, 640).astype(np.float32)
        warped = cv2.remap(imgs[cam_index].astype(np.float32), mx, my, cv2.INTER_LINEAR)
        return float(np.abs(warped.ravel() - ref)[ok].mean())

    aligned, off2 = mad(0.0), mad(2.0)
    noise_mad = np.sqrt(2) * 2.0 * np.sqrt(2 / np.pi)  # |n0 - n1| of two N(0, 2^2) images
    assert aligned < 1.25 * noise_mad
    assert off2 > 3 * aligned


def test_stereo_images_are_textured_8bit(stereo_scene):
    _, imgs, r0 = stereo_scene
    assert len(imgs) == 3 and all(i.dtype == np.uint8 and i.shape == (480, 640) for i in imgs)
    soil, metal = imgs[0][r0.labels == 0], imgs[0][r0.labels > 0]
    assert soil.std() > 10 and metal.std() > 10  # texture for a matcher everywhere


# ----------------------------------------------------------------------------- range noise
def test_range_noise_sigma_dropouts_and_gradation():
    rng = np.random.default_rng(0)
    depth = np.full((240, 320), 700.0, np.float32)
    model = ev.sim.RangeNoise(window_px=1, quantum_mm=0.0, silhouette_drop_prob=0.0)
    noisy = ev.sim.apply_range_noise(depth, 513.5, rng, model)
    sigma = 700.0**2 * model.sigma_disparity_px / (513.5 * 100.0)
    assert np.nanstd(noisy - depth) == pytest.approx(sigma, rel=0.03)
    # Correlated over the window: neighbours agree, far pixels do not.
    model = ev.sim.RangeNoise(window_px=9, quantum_mm=0.0, silhouette_drop_prob=0.0)
    e = ev.sim.apply_range_noise(depth, 513.5, rng, model) - depth
    assert np.nanstd(e) == pytest.approx(sigma, rel=0.1)
    assert np.corrcoef(e[:, :-1].ravel(), e[:, 1:].ravel())[0, 1] > 0.8
    assert abs(np.corrcoef(e[:, :-20].ravel(), e[:, 20:].ravel())[0, 1]) < 0.1
    # 1 mm gradation, silhouettes dropped, flat texture dropped.
    step = depth.copy()
    step[:, 160:] = 650.0
    out = ev.sim.apply_range_noise(step, 513.5, rng, ev.sim.RangeNoise(silhouette_drop_prob=1.0))
    ok = np.isfinite(out)
    np.testing.assert_array_equal(out[ok], np.rint(out[ok]))
    assert not ok[:, 158:162].any() and ok[:, :150].mean() > 0.99
    tex = np.zeros_like(depth)
    tex[:, :160] = rng.normal(128, 20, (240, 160))
    out = ev.sim.apply_range_noise(depth, 513.5, rng, ev.sim.RangeNoise(), texture=tex)
    assert np.isfinite(out[:, :140]).mean() > 0.99 and not np.isfinite(out[:, 180:]).any()


# ----------------------------------------------------------------------------- ground truth
def test_ground_truth_poses_ends_and_dipoles(catalog):
    scene = ev.sim.paper_scene(1, 2, seed=4)  # one 90 mm shell lying on the soil
    upright = ev.sim.paper_scene(6, 1, seed=4)  # one 75 mm shell upright, 20 % exposed
    for sc, base_vis, nose_vis in ((scene, True, True), (upright, False, True)):
        (g,) = sc.ground_truth()
        o = sc.objects[0]
        info = g["info"]
        Rwc, twc = np.asarray(sc.camera.R_w2c), np.asarray(sc.camera.t_w2c)
        R_m2w = np.asarray(info["R_m2w"]).reshape(3, 3)
        np.testing.assert_allclose(g["R_m2c"], Rwc @ R_m2w, atol=1e-12)
        np.testing.assert_allclose(g["t_m2c"], Rwc @ np.asarray(info["t_m2w"]) + twc, atol=1e-9)
        # Model centre, projected with the model-to-camera pose, lands on a pixel of the object.
        c_cam = g["R_m2c"] @ np.array([0, 0, o.model.length_mm / 2]) + g["t_m2c"]
        np.testing.assert_allclose(c_cam, Rwc @ np.asarray(info["position_mm"]) + twc, atol=1e-9)
        assert (info["base_visible"], info["nose_visible"]) == (base_vis, nose_vis)
        d = np.asarray(info["dipoles_world_mm"])
        assert 5 <= len(d) <= 9 and sum(info["dipole_weights"]) == pytest.approx(1.0)
        off = d - np.asarray(info["t_m2w"])
        np.testing.assert_allclose(np.cross(off, np.asarray(info["axis"])), 0, atol=1e-9)  # on the axis
        assert info["lowest_z_mm"] < info["highest_z_mm"]
    (g,) = scene.ground_truth()
    assert g["info"]["visib_fract"] > 0.97 and g["info"]["theta_deg"] == pytest.approx(0.0)
    assert g["info"]["lowest_z_mm"] >= scene.soil.min_mm - 1e-6
    assert g["info"]["highest_z_mm"] == pytest.approx(g["info"]["lowest_z_mm"] + 90.0, abs=1e-6)


def test_paper_presets_follow_the_nine_conditions():
    for cond, (_, n, theta_deg, e) in ev.sim.PAPER_CONDITIONS.items():
        scene = ev.sim.paper_scene(cond, 1 + cond % 2, seed=11)
        assert len(scene.objects) == n and scene.condition == cond
        top = scene.objects[0]
        assert np.degrees(top.theta) == pytest.approx(theta_deg)
        assert abs(top.exposed_ratio - e) <= 0.02
        if cond == 8:
            dphi = np.degrees(scene.objects[1].phi - top.phi)
            assert abs(dphi) == pytest.approx(30.0)
        if cond == 9:  # the support touches the upper body from below without overlapping
            sup = scene.objects[1]
            assert sup.stacked_with == {0}
            assert sup.exposed_ratio > 0.2  # the lower shell shows: the upper one rests on it
            assert not geo.bodies_intersect(sup.model, sup.pose_m2w, top.model, top.pose_m2w, tol_mm=0.0)
            lifted = ev.Pose(np.asarray(sup.pose_m2w.R), np.asarray(sup.pose_m2w.t) + [0, 0, 1.0])
            assert geo.bodies_intersect(sup.model, lifted, top.model, top.pose_m2w, tol_mm=0.0)


def test_neighbour_at_distance_heading_and_height():
    scene = ev.sim.Scene(soil=None)
    k = scene.add_object(1, -60.0, 0.0, 0.3, 0.0, exposed_ratio=0.8)
    j = scene.add_neighbour(k, 2, 180.0, np.radians(20.0), height_mm=-15.0, theta=np.radians(10.0), side=-1)
    a, b = scene.objects[k], scene.objects[j]
    d = b.centre_world - a.centre_world
    assert np.hypot(d[0], d[1]) == pytest.approx(180.0)
    assert d[:2] @ np.array([np.cos(a.phi), np.sin(a.phi)]) == pytest.approx(0.0, abs=1e-9)  # side by side
    assert np.cos(a.phi) * d[1] - np.sin(a.phi) * d[0] < 0  # right of the heading (2-D cross product)
    assert d[2] == pytest.approx(-15.0)
    assert np.degrees(b.phi - a.phi) == pytest.approx(20.0) and np.degrees(b.theta) == pytest.approx(10.0)
    assert b.requested_exposed_ratio is None and 0.0 < b.exposed_ratio <= 1.0
    with pytest.raises(ev.InvalidInputError, match="intersects"):
        scene.add_neighbour(k, 1, 30.0, exposed_ratio=0.8)
    # Placed by the depth of its lowest point (paper Fig. 13); the truth reports it back.
    i = scene.add_object(1, 120.0, 150.0, 1.0, np.radians(45.0), lowest_z_mm=-120.0)
    info = scene.ground_truth()[i]["info"]
    assert info["lowest_z_mm"] == pytest.approx(-120.0)
    V, _ = scene.objects[i].model.tessellate(512)  # independent: the mesh's vertices in the world
    Vw = V @ np.asarray(scene.objects[i].pose_m2w.R).T + np.asarray(scene.objects[i].pose_m2w.t)
    assert info["lowest_z_mm"] == pytest.approx(Vw[:, 2].min(), abs=0.01)
    assert info["highest_z_mm"] == pytest.approx(Vw[:, 2].max(), abs=0.01)


def test_random_scenes_are_valid():
    for seed in range(4):
        scene = ev.sim.random_scene(seed)
        assert 1 <= len(scene.objects) <= 4
        for i, a in enumerate(scene.objects):
            assert 0.0 <= np.degrees(a.theta) <= 90.0
            if a.requested_exposed_ratio is not None:
                assert 0.15 - 1e-9 <= a.requested_exposed_ratio <= 1.0
                assert abs(a.exposed_ratio - a.requested_exposed_ratio) <= 0.02
            for j, b in enumerate(scene.objects[:i]):
                if j not in a.stacked_with:
                    assert not geo.bodies_intersect(a.model, a.pose_m2w, b.model, b.pose_m2w)


# ----------------------------------------------------------------------------- bad requests
def test_bad_requests_raise_typed_errors(cylinder):
    scene = ev.sim.Scene(soil=None)
    for e in (-0.1, 1.01, float("nan")):
        with pytest.raises(ev.InvalidInputError, match="exposed ratio"):
            scene.add_object(1, 0.0, 0.0, 0.0, 0.0, exposed_ratio=e)
    scene.add_object(cylinder, 0.0, 0.0, 0.0, 0.0, exposed_ratio=1.0)
    with pytest.raises(ev.InvalidInputError, match="intersects object 0"):
        scene.add_object(cylinder, 30.0, 20.0, 0.4, 0.0, exposed_ratio=1.0)
    assert len(scene.objects) == 1
    scene.add_object(cylinder, 30.0, 20.0, 0.4, 0.0, exposed_ratio=1.0, stacked_with=(0,))  # allowed
    with pytest.raises(ev.InvalidInputError, match="theta"):
        scene.add_object(1, 0.0, 200.0, 0.0, np.radians(100.0))
    with pytest.raises(ev.InvalidInputError, match="outside the camera's view"):
        scene.add_object(1, 2000.0, 0.0, 0.0, 0.0, exposed_ratio=1.0)
    K = np.asarray(ev.Camera.paper_rig().K)
    up = ev.Camera(K, 640, 480, np.eye(3), np.array([0.0, 0.0, -700.0]))  # optical axis = world +z
    with pytest.raises(ev.InvalidInputError, match="looks away"):
        ev.sim.Scene(up)
    soil = ev.sim.Scene().soil
    with pytest.raises(ev.InvalidInputError, match="looks away"):
        _core.sim.render(up, soil, [], [], False)
    with pytest.raises(ev.InvalidInputError, match="paper condition"):
        ev.sim.paper_scene(10)
    with pytest.raises(ev.InvalidInputError):
        ev.sim.SoilSpec(step_mm=0).validate()


# ----------------------------------------------------------------------------- CLI and datasets
def _run(args: list[str]) -> None:
    from typer.testing import CliRunner

    from excavision.cli import app

    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output + repr(res.exception)


def test_cli_paper_dataset_reads_back_with_the_same_truth(tmp_path):
    out = tmp_path / "paper"
    _run(["simulate", str(out), "--preset", "paper", "--count", "1", "--seed", "3", "--no-stereo"])
    ds = ev.io.read_dataset(out)
    assert len(ds.images) == 18 and ds.catalog == ev.Catalog.builtin()
    conds = sorted({g.info["condition"] for rec in ds.images for g in rec.gt})
    assert conds == list(range(1, 10))
    for rec in ds.images:
        for g in rec.gt:
            if g.info["exposed_ratio_requested"] is not None:
                assert abs(g.info["exposed_ratio"] - g.info["exposed_ratio_requested"]) <= 0.02
    # The truth read back is the truth of the scenes (rebuilt here for every third image).
    jobs = {(s, i): make for s, i, make in ev.sim.preset_jobs("paper", 1, 3)}
    for rec in ds.images[::3]:
        scene = jobs[(rec.scene_id, rec.im_id)]()
        r = scene.render_depth()
        gt = scene.ground_truth(r)
        assert len(rec.gt) == len(gt)
        for got, want in zip(rec.gt, gt):
            assert got.obj_id == want["obj_id"]
            np.testing.assert_allclose(got.R, want["R_m2c"], atol=1e-12)
            np.testing.assert_allclose(got.t, want["t_m2c"], atol=1e-9)
            assert got.info["condition"] == scene.condition
            for key in ("exposed_ratio", "visib_fract", "px_count_visib", "base_visible", "nose_visible"):
                assert got.info[key] == pytest.approx(want["info"][key])
        # Noisy range image at 1 mm gradation, close to the exact depth where valid.
        assert rec.depth_scale == 1.0
        ok = np.isfinite(rec.depth_mm)
        assert ok.mean() > 0.8
        assert np.median(np.abs(rec.depth_mm[ok] - r.depth_mm[ok])) < 3.0


def test_cli_random_dataset_is_deterministic_with_stereo(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    for out in (a, b):
        _run(["simulate", str(out), "--preset", "random", "--count", "1", "--seed", "9"])
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert any(p.parts[-2] == "stereo" for p in files) and (a / "test/000001/scene_stereo.json").exists()
    match, mismatch, errors = filecmp.cmpfiles(a, b, [str(p) for p in files], shallow=False)
    assert not mismatch and not errors and len(match) == len(files)
    ds = ev.io.read_dataset(a)
    rec = ds.images[0]
    assert len(rec.stereo_images) == 3 and len(rec.stereo_cameras) == 3
    np.testing.assert_allclose(rec.stereo_cameras[0].K, rec.camera.K)
    np.testing.assert_allclose(rec.stereo_cameras[1].center_world - rec.camera.center_world, [100, 0, 0], atol=1e-9)
    # Without --force an existing dataset is not overwritten; with it, it is replaced entirely:
    # nothing of the earlier dataset (its stereo images, its other scenes) survives to be read back.
    from typer.testing import CliRunner

    from excavision.cli import app

    before = {p: p.read_bytes() for p in a.rglob("*") if p.is_file()}
    res = CliRunner().invoke(app, ["simulate", str(a), "--preset", "random", "--count", "1", "--seed", "5"])
    assert res.exit_code == 1 and "exists" in res.output
    assert {p: p.read_bytes() for p in a.rglob("*") if p.is_file()} == before
    (a / "test/000007").mkdir()
    (a / "test/000007/scene_camera.json").write_text("{}")
    res = CliRunner().invoke(app, ["simulate", str(a), "--preset", "random", "--count", "1", "--seed", "5",
                                   "--no-stereo", "--force"])
    assert res.exit_code == 0, res.output
    assert not (a / "test/000001/scene_stereo.json").exists() and not (a / "test/000001/stereo").exists()
    assert not (a / "test/000007").exists()
    ds = ev.io.read_dataset(a)
    assert [(r.scene_id, r.im_id) for r in ds.images] == [(1, 0)] and ds.images[0].stereo_images is None


def test_simulate_does_not_touch_a_user_bop_dataset(tmp_path):
    # A plain BOP dataset has models/ without our catalog.toml: simulate must refuse before
    # writing anything, not replace the user's models and then complain about the scenes.
    from typer.testing import CliRunner

    from excavision.cli import app

    root = tmp_path / "userbop"
    (root / "models").mkdir(parents=True)
    (root / "models/models_info.json").write_text('{"1": {"diameter": 10.0}}')
    (root / "models/obj_000001.ply").write_bytes(b"user mesh")
    (root / "test/000001").mkdir(parents=True)
    before = {p: p.read_bytes() for p in root.rglob("*") if p.is_file()}
    res = CliRunner().invoke(app, ["simulate", str(root), "--preset", "random", "--count", "1", "--no-stereo"])
    assert res.exit_code == 1 and "no catalog.toml" in res.output and "--force" in res.output
    assert {p: p.read_bytes() for p in root.rglob("*") if p.is_file()} == before


def test_cli_exact_depth_and_bad_preset(tmp_path):
    from typer.testing import CliRunner

    from excavision.cli import app

    out = tmp_path / "exact"
    _run(["simulate", str(out), "--preset", "random", "--count", "1", "--seed", "5", "--no-stereo", "--exact-depth"])
    rec = ev.io.read_dataset(out).images[0]
    assert rec.stereo_images is None and rec.depth_scale == 0.05
    (_, _, make), = ev.sim.preset_jobs("random", 1, 5)
    exact = make().render_depth().depth_mm
    np.testing.assert_array_equal(np.isfinite(rec.depth_mm), np.isfinite(exact))
    assert np.nanmax(np.abs(rec.depth_mm - exact)) <= 0.025 + 1e-4  # half a PNG unit
    res = CliRunner().invoke(app, ["simulate", str(tmp_path / "x"), "--preset", "nine"])
    assert res.exit_code == 2 and "preset" in res.output
