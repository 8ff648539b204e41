"""CONTRACT §7: the names user scripts import, called the way the contract writes them. A table
of (call, expected parameters) taken from the contract text; each is resolved on the package and
its signature checked, and the return values of the cheap ones are checked by calling them."""
from __future__ import annotations

import inspect

import numpy as np
import pytest

import excavision as ev

# name -> the leading parameters, in order, as CONTRACT §7 writes the call
CONTRACT_CALLS = {
    "identify": ["depth_mm", "camera", "catalog", "config"],
    "segment": ["depth_mm", "config"],
    "watershed": ["image", "markers", "connectivity", "mask", "watershed_line"],
    "fit_conic": ["points_xy", "method"],
    "stereo.range_from_trinocular": ["images", "rig", "config"],
    "stereo.match_pair": ["left", "right", "min_disparity", "num_disparities", "block_size"],
    "fit_cylinder": ["points_xyz", "radius"],
    "io.read_dataset": ["path"],
    "io.write_results_csv": ["path", "rows"],
    "Catalog.from_toml": ["path"],
    "Config.from_toml": ["path"],
}
DEFAULTS = {
    "identify": {"catalog": None, "config": None},
    "segment": {"config": None},
    "watershed": {"markers": None, "connectivity": 1, "mask": None, "watershed_line": False},
    "fit_conic": {"method": "hyper"},
    "stereo.range_from_trinocular": {"config": None},
    "stereo.match_pair": {"block_size": 15},
    "fit_cylinder": {"radius": None},
}


def _resolve(name: str):
    obj = ev
    for part in name.split("."):
        obj = getattr(obj, part)
    return obj


@pytest.mark.parametrize("name", list(CONTRACT_CALLS))
def test_contract_signature(name):
    params = list(inspect.signature(_resolve(name)).parameters.values())
    names = [p.name for p in params]
    expected = CONTRACT_CALLS[name]
    assert names[:len(expected)] == expected, (name, names)
    for key, value in DEFAULTS.get(name, {}).items():
        p = params[names.index(key)]
        assert p.default == value, (name, key, p.default)


def test_contract_values_and_types():
    assert isinstance(ev.__version__, str) and ev.__version__.count(".") == 2
    cat = ev.Catalog.builtin()
    assert [m.name for m in cat] == ["shell-75", "shell-90"]
    K = np.array([[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]])
    cam = ev.Camera(K, 640, 480)  # R_w2c, t_w2c default: world = camera
    np.testing.assert_allclose(cam.K, K)
    cam = ev.Camera(K, 640, 480, R_w2c=np.diag([1.0, -1, -1]), t_w2c=np.array([0, 0, 700.0]))
    np.testing.assert_allclose(cam.camera_to_world(np.array([0.0, 0, 700])), [0, 0, 0], atol=1e-12)
    assert isinstance(ev.Config(), ev.Config)
    r = ev.identify(np.full((480, 640), np.nan, np.float32), cam)
    assert r.detections == [] and r.labels.shape == (480, 640) and isinstance(r.stage_ms, dict)
    assert ev.segment(np.full((480, 640), 700.0, np.float32)).dtype == np.int32
    w = ev.watershed(np.array([[0, 1, 0]], float), np.array([[1, 0, 2]], np.int32))
    np.testing.assert_array_equal(w, [[1, 1, 2]])  # a tie goes to the earlier marker, as scikit-image's
    t = np.linspace(0, np.pi, 50)
    c = ev.fit_conic(np.c_[37.5 * np.cos(t), 37.5 * np.sin(t)])
    assert isinstance(c, ev.Conic) and c.is_ellipse and np.allclose(c.axes, 37.5)
    rng = np.random.default_rng(0)
    a = rng.uniform(0, 2 * np.pi, 400)
    z = rng.uniform(0, 200, 400)
    cyl = ev.fit_cylinder(np.c_[37.5 * np.cos(a), 37.5 * np.sin(a), z], radius=37.5)
    assert isinstance(cyl, ev.Cylinder) and abs(abs(cyl.axis[2]) - 1) < 1e-9 and cyl.radius == pytest.approx(37.5)
    assert {"point", "axis", "radius", "inliers", "rms"} <= set(dir(cyl))
    left = rng.integers(0, 256, (60, 80), dtype=np.uint8)
    right = np.roll(left, -4, axis=1)
    d = ev.stereo.match_pair(left, right, 0, 16, 7)
    assert d.dtype == np.float32 and np.nanmedian(d[:, 20:60]) == pytest.approx(4.0, abs=0.05)
