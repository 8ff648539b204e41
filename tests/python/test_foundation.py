"""Core types, config mirror and catalog: against closed forms and the C++ side."""
from __future__ import annotations

import math

import numpy as np
import pytest

import excavision as ev
from excavision import _core


def test_version_and_native_module():
    assert ev.__version__ == _core.__version__
    assert ev.__version__.count(".") == 2


def test_paper_rig_projection_closed_form():
    cam = ev.Camera.paper_rig()
    assert (cam.width, cam.height) == (640, 480)
    np.testing.assert_allclose(cam.center_world, [0, 0, 700])
    p = cam.world_to_camera(np.array([70.0, -35.0, 0.0]))
    u, v = cam.project(p)
    assert u == pytest.approx(319.5 + 513.5 * 70 / 700)
    assert v == pytest.approx(239.5 + 513.5 * 35 / 700)


def test_camera_accepts_contract_signature_and_rejects_bad_input():
    K = np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]])
    cam = ev.Camera(K, 640, 480)
    np.testing.assert_array_equal(cam.R_w2c, np.eye(3))
    with pytest.raises(ev.InvalidInputError, match="fx and fy"):
        ev.Camera(np.diag([0.0, 1.0, 1.0]), 10, 10)
    with pytest.raises(ev.InvalidInputError, match="not a rotation"):
        ev.Camera(K, 640, 480, R_w2c=np.diag([1.0, 1.0, 2.0]))
    with pytest.raises(ev.InvalidInputError, match="size must be positive"):
        ev.Camera(K, -1, 480)
    with pytest.raises(ev.InvalidInputError, match="K must be an array of numbers"):
        ev.Camera("K", 640, 480)


def test_camera_pickles():
    import pickle

    cam = ev.Camera.paper_rig(650.0)
    back = pickle.loads(pickle.dumps(cam))
    np.testing.assert_array_equal(back.K, cam.K)
    np.testing.assert_array_equal(back.t_w2c, cam.t_w2c)


def test_axis_angles_closed_form():
    # CONTRACT §2 / the paper: θ inclination above the horizontal, φ heading from +x towards +y
    for theta, phi in [(0.0, 0.0), (math.radians(30), math.radians(90)), (math.radians(-20), math.radians(200))]:
        expected = [math.cos(theta) * math.cos(phi), math.cos(theta) * math.sin(phi), math.sin(theta)]
        np.testing.assert_allclose(ev.axis_from_angles(theta, phi), expected, atol=1e-12)
    t, p = ev.axis_angles(np.array([0.0, 0.8660254037844387, 0.5]))
    assert t == pytest.approx(math.radians(30)) and p == pytest.approx(math.radians(90))


def test_axis_angles_round_trip():
    for theta, phi in [(0.0, 0.0), (math.radians(30), math.radians(120)), (math.radians(90), 0.0)]:
        a = ev.axis_from_angles(theta, phi)
        t2, p2 = ev.axis_angles(a)
        assert t2 == pytest.approx(theta)
        if abs(theta) < math.pi / 2 - 1e-9:
            assert p2 == pytest.approx(phi)


def test_pose_validation():
    p = ev.Pose.from_axis(np.array([0.0, 0, 0]), np.array([0.0, 0, 2]))
    np.testing.assert_allclose(p.R[:, 2], [0, 0, 1])
    with pytest.raises(ev.InvalidInputError):
        ev.Pose(np.diag([1.0, 1.0, -1.0]), np.zeros(3))


# ------------------------------------------------------------------------------- config
def test_config_defaults_mirror_cpp():
    """Both sides must carry the same defaults, field by field (the C++ struct is the reference)."""
    py = ev.Config().model_dump()
    native = _core.Config()
    for section, fields in py.items():
        nsec = getattr(native, section)
        native_fields = {k for k in dir(nsec) if not k.startswith("_")}
        assert native_fields == set(fields), f"{section}: fields differ"
        for key, value in fields.items():
            assert getattr(nsec, key) == value, f"{section}.{key}: python {value!r} != C++ {getattr(nsec, key)!r}"
    assert {k for k in dir(native) if not k.startswith("_")} - {"validate"} == set(py)


def test_config_paper_defaults():
    c = ev.Config()
    assert c.segment.nearest_fraction == 0.20
    assert c.segment.min_seed_area_px == 150
    assert c.segment.max_area_step_px == 1300
    assert c.axis.slice_step_mm == 8.0
    assert c.stereo.block_size == 15
    assert c.axis.method == "robust"


def test_config_toml_round_trip_and_errors(tmp_path):
    c = ev.Config()
    c.segment.max_area_step_px = 900
    c.axis.method = "paper"
    path = tmp_path / "cfg.toml"
    c.write_toml(path)
    back = ev.Config.from_toml(path)
    assert back == c
    native = back.to_native()
    assert native.segment.max_area_step_px == 900 and native.axis.method == "paper"
    with pytest.raises(FileExistsError):
        c.write_toml(path)
    (tmp_path / "bad.toml").write_text("[segment]\nnearest_fraction = 3.0\n")
    with pytest.raises(ev.FileFormatError, match="bad.toml.*nearest_fraction"):
        ev.Config.from_toml(tmp_path / "bad.toml")
    (tmp_path / "typo.toml").write_text("[segmnt]\nx = 1\n")
    with pytest.raises(ev.FileFormatError, match="segmnt"):
        ev.Config.from_toml(tmp_path / "typo.toml")
    (tmp_path / "broken.toml").write_text("[segment\n")
    with pytest.raises(ev.FileFormatError, match="invalid TOML"):
        ev.Config.from_toml(tmp_path / "broken.toml")
    # cross-field and finiteness rules (checked by the C++ validate) fail when the file is read,
    # naming the file, not later in identify
    for name, text, field in [("even.toml", "[stereo]\nblock_size = 16\n", "block_size"),
                              ("range.toml", "[stereo]\nmin_depth_mm = 900.0\nmax_depth_mm = 400.0\n", "depth"),
                              ("nan.toml", "[match]\nmin_protrusion_mm = nan\n", "min_protrusion_mm")]:
        (tmp_path / name).write_text(text)
        with pytest.raises(ev.FileFormatError, match=f"{name}.*{field}"):
            ev.Config.from_toml(tmp_path / name)


def test_native_config_validation_names_field():
    n = _core.Config()
    n.stereo.block_size = 14
    with pytest.raises(ev.InvalidInputError, match="stereo.block_size"):
        n.validate()


# ------------------------------------------------------------------------------- catalog
def test_builtin_catalog():
    cat = ev.Catalog.builtin()
    assert [m.name for m in cat] == ["shell-75", "shell-90"]
    for m in cat:
        assert 280 <= m.length_mm <= 340
        assert m.max_radius_mm == pytest.approx(m.calibre_mm / 2)
        assert m.alpha_axial_m3 > m.alpha_transverse_m3 > 0
    assert cat[1].name == "shell-75" and cat["shell-90"].id == 2
    with pytest.raises(KeyError):
        cat[99]
    # radius_at is vectorised and piecewise linear between profile points.
    m = cat[1]
    z = m.profile[:, 0]
    np.testing.assert_allclose(m.radius_at(z[1:-1]), m.profile[1:-1, 1])
    mid = 0.5 * (z[4] + z[5])
    assert m.radius_at(mid) == pytest.approx(0.5 * (m.profile[4, 1] + m.profile[5, 1]))


def test_catalog_toml_round_trip(tmp_path):
    cat = ev.Catalog.builtin()
    path = tmp_path / "catalog.toml"
    cat.write_toml(path)
    back = ev.Catalog.from_toml(path)
    assert back == cat
    for a, b in zip(cat, back):
        np.testing.assert_array_equal(a.profile, b.profile)


CONTRACT_EXAMPLE = """
[[model]]
id = 1                       # BOP obj_id
name = "shell-75"
calibre_mm = 75.0
profile = [[0.0, 33.0], [3.0, 37.5], [190.0, 37.5], [280.0, 8.0], [285.0, 0.0]]
[model.metal_finder]
alpha_axial_m3 = 1.2e-2
alpha_transverse_m3 = 3.0e-3
"""


def test_catalog_reads_contract_example(tmp_path):
    (tmp_path / "c.toml").write_text(CONTRACT_EXAMPLE)
    cat = ev.Catalog.from_toml(tmp_path / "c.toml")
    m = cat[1]
    assert m.length_mm == 285.0 and m.alpha_axial_m3 == 1.2e-2
    assert m.radius_at(235.0) == pytest.approx(37.5 + (8.0 - 37.5) * 45 / 90)


@pytest.mark.parametrize(
    "text, message",
    [
        (CONTRACT_EXAMPLE.replace("[190.0, 37.5]", "[2.0, 37.5]"), "non-decreasing"),
        (CONTRACT_EXAMPLE.replace("[190.0, 37.5]", "[190.0, -37.5]"), "r must be >= 0"),
        (CONTRACT_EXAMPLE.replace('name = "shell-75"\n', ""), "missing field"),
        (CONTRACT_EXAMPLE + CONTRACT_EXAMPLE.replace('"shell-75"', '"other"'), "duplicate id"),
        (CONTRACT_EXAMPLE.replace("calibre_mm", "calibre"), "unknown field"),
        (CONTRACT_EXAMPLE.replace("[[0.0, 33.0],", "[[0.0, 33.0, 1.0],"), "pairs"),
        (CONTRACT_EXAMPLE.replace("calibre_mm = 75.0", "calibre_mm = 200.0"), "disagree by more than 15 %"),
        ("[[model]]\nid = \n", "invalid TOML"),
        ("", "at least one"),
    ],
)
def test_bad_catalogs_raise_typed_errors(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ev.FileFormatError, match=message) as info:
        ev.Catalog.from_toml(path)
    assert "bad.toml" in str(info.value)


def test_mesh_ply_is_read_back_by_pcl(tmp_path):
    """Independent reader: PCL (through our read_cloud) parses the binary PLY we write."""
    from excavision.catalog import write_ply_mesh

    m = ev.Catalog.builtin()[2]
    path = tmp_path / "obj_000002.ply"
    write_ply_mesh(path, m, segments=48)
    with pytest.raises(FileExistsError):
        write_ply_mesh(path, m)
    cloud = ev.io.read_cloud(path)  # PLY in mm
    v, f = m.tessellate(48)
    np.testing.assert_allclose(cloud.points_mm, v, atol=1e-4)
    r = np.hypot(cloud.points_mm[:, 0], cloud.points_mm[:, 1])
    assert r.max() == pytest.approx(m.max_radius_mm, abs=1e-4)
    assert cloud.points_mm[:, 2].max() == pytest.approx(m.length_mm)


@pytest.mark.parametrize("args, message", [
    ((np.eye(2), 640, 480), r"K must have shape \(3, 3\), got \(2, 2\)"),
    (("abc", 640, 480), "K must be an array of numbers"),
    ((np.eye(3), 640.0, 480), "width must be an integer, got float"),
    ((np.eye(3), 640, 0), "size must be positive"),
    ((np.eye(3), 640, 480, np.eye(3), [0, 0]), r"t_w2c must have shape \(3, 1\) or \(3,\)"),
    ((np.eye(3), 640, 480, None, [0, 0, np.nan]), "NaN or inf"),
])
def test_camera_bad_arguments_are_typed_errors(args, message):
    with pytest.raises(ev.InvalidInputError, match=message):
        ev.Camera(*args)


def test_camera_accepts_array_likes():
    K = [[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]]
    c = ev.Camera(K, np.int64(640), 480, t_w2c=np.array([[0.0], [0.0], [700.0]]))
    assert c.width == 640 and np.allclose(c.t_w2c, [0, 0, 700]) and np.allclose(c.K, K)
