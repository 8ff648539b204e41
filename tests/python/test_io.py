"""BOP datasets, results, depth and cloud files: round trips, oracles and corrupt input."""
from __future__ import annotations

import json

import numpy as np
import pytest

import excavision as ev
from excavision import io


def _scene(rng, cam, n_obj=2):
    depth = (700.0 - rng.integers(0, 400, size=(cam.height, cam.width)) * 0.1).astype(np.float32)
    depth[rng.random(depth.shape) < 0.05] = np.nan
    gt = []
    for k in range(n_obj):
        axis = ev.axis_from_angles(rng.uniform(0, 1.5), rng.uniform(-3, 3))
        pose_w = ev.Pose.from_axis(rng.uniform(-100, 100, 3), axis)
        R = cam.R_w2c @ pose_w.R
        t = cam.R_w2c @ pose_w.t + cam.t_w2c
        gt.append(io.GtObject(1 + k % 2, R, t, {"visib_fract": float(rng.random()), "exposed_ratio": 0.5,
                                                 "ends_visible": [True, False]}))
    stereo = [rng.integers(0, 256, size=(cam.height, cam.width), dtype=np.uint8) for _ in range(3)]
    return depth, gt, stereo


def _stereo_cams(cam):
    out = [cam]
    for offset in ([-100.0, 0, 0], [0, -100.0, 0]):
        out.append(ev.Camera(cam.K, cam.width, cam.height, cam.R_w2c, cam.t_w2c + np.array(offset)))
    return out


@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory):
    """Two scenes, three images, with gt, gt_info and stereo images; 0.1 mm depth steps."""
    root = tmp_path_factory.mktemp("bop") / "ds"
    rng = np.random.default_rng(7)
    K = np.array([[120.0, 0, 31.5], [0, 120.0, 23.5], [0, 0, 1]])
    cam = ev.Camera(K, 64, 48, np.diag([1.0, -1.0, -1.0]), np.array([0, 0, 700.0]))
    written = {}
    with io.DatasetWriter(root, ev.Catalog.builtin()) as w:
        for scene_id, im_id in [(1, 0), (1, 1), (2, 5)]:
            depth, gt, stereo = _scene(rng, cam)
            w.add_image(scene_id, im_id, cam, depth, 0.1, gt, stereo, _stereo_cams(cam))
            written[(scene_id, im_id)] = (depth, gt, stereo)
    return root, written


def test_bop_round_trip_is_identical(small_dataset, tmp_path):
    root, written = small_dataset
    ds = io.read_dataset(root)
    assert [(r.scene_id, r.im_id) for r in ds.images] == sorted(written)
    assert ds.catalog == ev.Catalog.builtin()
    for rec in ds.images:
        depth, gt, stereo = written[(rec.scene_id, rec.im_id)]
        np.testing.assert_allclose(rec.depth_mm, depth, atol=1e-3)  # 0.1 mm steps survive PNG16
        assert np.array_equal(np.isnan(rec.depth_mm), np.isnan(depth))
        for a, b in zip(rec.gt, gt):
            assert a.obj_id == b.obj_id and a.info == b.info
            np.testing.assert_array_equal(a.R, b.R)
            np.testing.assert_array_equal(a.t, b.t)
        for a, b in zip(rec.stereo_images, stereo):
            np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(rec.stereo_cameras[1].t_w2c, [-100.0, 0, 700.0])
    # Written again from what was read: byte-identical JSON and PNG files.
    io.write_dataset(tmp_path / "copy", ds)
    for f in sorted(p.relative_to(root) for p in root.rglob("*") if p.is_file()):
        assert (tmp_path / "copy" / f).read_bytes() == (root / f).read_bytes(), f


def test_bop_files_follow_the_contract(small_dataset):
    root, _ = small_dataset
    sdir = root / "test" / "000001"
    cams = json.loads((sdir / "scene_camera.json").read_text())
    assert set(cams["0"]) == {"cam_K", "depth_scale", "cam_R_w2c", "cam_t_w2c", "width", "height"}
    gt = json.loads((sdir / "scene_gt.json").read_text())
    assert set(gt["1"][0]) == {"obj_id", "cam_R_m2c", "cam_t_m2c"}
    stereo = json.loads((sdir / "scene_stereo.json").read_text())
    assert len(stereo["0"]["cameras"]) == 3
    assert (sdir / "depth" / "000001.png").is_file() and (sdir / "stereo" / "000001_2.png").is_file()
    for name in ("catalog.toml", "models_info.json", "obj_000001.ply", "obj_000002.ply"):
        assert (root / "models" / name).is_file()
    # OpenCV as an independent reader of the depth PNG: raw value * depth_scale = mm.
    cv2 = pytest.importorskip("cv2")
    raw = cv2.imread(str(sdir / "depth" / "000000.png"), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint16
    depth = io.read_depth(sdir / "depth" / "000000.png", 0.1)
    ok = raw > 0
    np.testing.assert_allclose(depth[ok], raw[ok] * 0.1, rtol=1e-6)


def test_writer_never_overwrites(small_dataset):
    root, _ = small_dataset
    cam = ev.Camera.paper_rig()
    with pytest.raises(FileExistsError, match="000001"):
        io.DatasetWriter(root).add_image(1, 0, cam, np.full((480, 640), 700.0, np.float32))
    with pytest.raises(FileExistsError):
        io.write_results_csv(root / "models" / "catalog.toml", [])


def test_load_only_json(small_dataset):
    root, _ = small_dataset
    ds = io.read_dataset(root, load_images=False)
    assert all(r.depth_mm is None for r in ds.images)
    assert ds.image(2, 5).gt[0].obj_id == 1
    with pytest.raises(KeyError):
        ds.image(3, 0)


def _copy(src, dst):
    import shutil

    shutil.copytree(src, dst)
    return dst


@pytest.mark.parametrize(
    "rel, content, message",
    [
        ("test/000001/scene_camera.json", "{bad json", "scene_camera.json.*invalid JSON"),
        ("test/000001/scene_camera.json", '{"0": {"cam_K": [1, 2, 3]}}', "cam_K"),
        ("test/000001/scene_camera.json",
         '{"0": {"cam_K": [100, 0, 31.5, 0, 100, 23.5, 0, 0, 1], "width": 64, "height": 48}}', "depth_scale"),
        ("test/000001/scene_camera.json",
         '{"0": {"cam_K": [100, 0, 31.5, 0, 100, 23.5, 0, 0, 1], "width": 64, "height": 48, "depth_scale": 1,'
         ' "cam_R_w2c": [1, 0, 0, 0, 1, 0, 0, 0, 1]}}', "go together"),
        ("test/000001/scene_gt.json", '{"0": [{"obj_id": 1}, {"obj_id": 2}]}', "cam_R_m2c"),
        ("test/000001/scene_gt.json", '{"9": []}', "not in scene_camera"),
        ("test/000001/scene_gt.json",
         '{"0": [{"obj_id": 77, "cam_R_m2c": [1,0,0,0,1,0,0,0,1], "cam_t_m2c": [0,0,0]},'
         ' {"obj_id": 1, "cam_R_m2c": [1,0,0,0,1,0,0,0,1], "cam_t_m2c": [0,0,0]}], "1": []}', "obj_id 77"),
        ("test/000001/scene_gt.json",
         '{"0": [{"obj_id": 1, "cam_R_m2c": [2,0,0,0,1,0,0,0,1], "cam_t_m2c": [0,0,0]},'
         ' {"obj_id": 1, "cam_R_m2c": [1,0,0,0,1,0,0,0,1], "cam_t_m2c": [0,0,0]}], "1": []}', "not a rotation"),
        ("test/000001/scene_stereo.json", '{"0": {"cameras": []}}', "3 cameras"),
        ("models/catalog.toml", "[[model]]\nid = 1\n", "missing field"),
    ],
)
def test_corrupt_dataset_files(small_dataset, tmp_path, rel, content, message):
    root = _copy(small_dataset[0], tmp_path / "ds")
    (root / rel).write_text(content)
    with pytest.raises(ev.FileFormatError, match=message) as info:
        io.read_dataset(root)
    assert rel.split("/")[-1] in str(info.value)


def test_truncated_png_in_dataset(small_dataset, tmp_path):
    root = _copy(small_dataset[0], tmp_path / "ds")
    png = root / "test" / "000002" / "depth" / "000005.png"
    png.write_bytes(png.read_bytes()[:-30])
    with pytest.raises(ev.FileFormatError, match="000005.png.*truncated"):
        io.read_dataset(root)
    gray = root / "test" / "000002" / "stereo" / "000005_1.png"
    png.write_bytes(b"")
    with pytest.raises(ev.FileFormatError, match="not a PNG"):
        io.read_depth(png)
    gray.write_bytes(gray.read_bytes()[:100])
    with pytest.raises(ev.FileFormatError, match="000005_1.png"):
        io.read_gray_png(gray)


def test_depth_size_mismatch(small_dataset, tmp_path):
    root = _copy(small_dataset[0], tmp_path / "ds")
    png = root / "test" / "000002" / "depth" / "000005.png"
    png.unlink()
    io.write_depth_png(png, np.full((10, 10), 700.0, np.float32))
    with pytest.raises(ev.FileFormatError, match="does not match scene_camera"):
        io.read_dataset(root)


def test_depth_npy(tmp_path):
    d = np.full((4, 5), 650.0)
    d[1, 2] = np.nan
    np.save(tmp_path / "d.npy", d)
    out = io.read_depth(tmp_path / "d.npy")
    assert out.dtype == np.float32 and np.isnan(out[1, 2]) and out[0, 0] == 650.0
    np.save(tmp_path / "mm.npy", np.array([[0, 700]], dtype=np.uint16))
    out = io.read_depth(tmp_path / "mm.npy")
    assert np.isnan(out[0, 0]) and out[0, 1] == 700.0
    np.save(tmp_path / "inf.npy", np.array([[np.inf, 1.0]]))
    with pytest.raises(ev.FileFormatError, match="inf.npy.*invalid value"):
        io.read_depth(tmp_path / "inf.npy")
    np.save(tmp_path / "3d.npy", np.zeros((2, 2, 2)))
    with pytest.raises(ev.FileFormatError, match="2-D"):
        io.read_depth(tmp_path / "3d.npy")
    (tmp_path / "junk.npy").write_bytes(b"\x93NUMPY junk")
    with pytest.raises(ev.FileFormatError, match="junk.npy"):
        io.read_depth(tmp_path / "junk.npy")


def test_depth_png_bad_arrays(tmp_path):
    with pytest.raises(ev.InvalidInputError, match="floating-point"):
        io.write_depth_png(tmp_path / "a.png", np.zeros((3, 3), dtype=np.int32))
    with pytest.raises(ev.InvalidInputError, match="must be uint8"):
        io.write_gray_png(tmp_path / "g.png", np.zeros((3, 3)))
    with pytest.raises(ev.InvalidInputError, match="2-D"):
        io.write_depth_png(tmp_path / "a.png", np.zeros(3, dtype=np.float32))
    with pytest.raises(ev.InvalidInputError, match="invalid value"):
        io.write_depth_png(tmp_path / "a.png", np.full((3, 3), -1.0, np.float32))
    assert not (tmp_path / "a.png").exists()


def test_results_csv_round_trip_and_format(tmp_path):
    rng = np.random.default_rng(1)
    rows = [io.ResultRow(1, 0, 2, 0.875, ev.Pose.from_axis(np.zeros(3), rng.normal(size=3)).R,
                         rng.normal(size=3) * 100, 0.0123) for _ in range(3)]
    path = tmp_path / "results.csv"
    io.write_results_csv(path, rows)
    lines = path.read_text().splitlines()
    assert lines[0] == "scene_id,im_id,obj_id,score,R,t,time"
    fields = lines[1].split(",")
    assert len(fields) == 7 and len(fields[4].split()) == 9 and len(fields[5].split()) == 3
    back = io.read_results_csv(path)
    for a, b in zip(rows, back):
        np.testing.assert_array_equal(a.R, b.R)
        np.testing.assert_array_equal(a.t, b.t)
        assert (a.scene_id, a.im_id, a.obj_id, a.score, a.time) == (b.scene_id, b.im_id, b.obj_id, b.score, b.time)
    (tmp_path / "bad.csv").write_text("scene_id,im_id,obj_id,score,R,t,time\n1,0,1,0.5,1 0 0,0 0 0,0.1\n")
    with pytest.raises(ev.FileFormatError, match="bad.csv: line 2"):
        io.read_results_csv(tmp_path / "bad.csv")
    with pytest.raises(ev.InvalidInputError, match="non-finite"):
        io.write_results_csv(tmp_path / "nan.csv", [io.ResultRow(1, 0, 1, np.nan, np.eye(3), np.zeros(3), 0.1)])


def test_report_round_trip_and_checks(tmp_path):
    det = {"id": "1/0/0", "obj_id": 1, "name": "shell-75", "score": 0.9, "R": [1, 0, 0, 0, 1, 0, 0, 0, 1],
           "t": [0, 0, 700], "position_mm": [0, 0, 0], "axis": [1, 0, 0], "theta_deg": 0.0, "phi_deg": 0.0,
           "covariance": np.eye(5).tolist(), "observable": {"axial": False, "nose_sign": False},
           "candidates": [{"position_mm": [0, 0, 0], "axis": [1, 0, 0], "weight": 1.0}]}
    report = {"images": [{"scene_id": 1, "im_id": 0, "stage_ms": {"segment": 1.0}, "detections": [det]}]}
    io.write_report(tmp_path / "r.json", report)
    assert io.read_report(tmp_path / "r.json") == report
    assert io.find_detection(report, "1/0/0")["name"] == "shell-75"
    twice = {"images": [report["images"][0], report["images"][0]]}
    with pytest.raises(ev.FileFormatError, match="appears twice"):
        io.write_report(tmp_path / "r2.json", twice)
    (tmp_path / "r3.json").write_text('{"images": [{"scene_id": 1}]}')
    with pytest.raises(ev.FileFormatError, match="r3.json"):
        io.read_report(tmp_path / "r3.json")


def test_shared_kinect_pcd(shared_data):
    cloud = io.read_cloud(shared_data / "pcl" / "learn33.pcd")
    assert (cloud.width, cloud.height) == (640, 480) and cloud.organized
    labels = cloud.label_image()
    assert labels.shape == (480, 640)
    depth = cloud.depth_image()
    assert np.array_equal(np.isnan(depth), labels == 0)  # label 0 = NaN points (mOSD README)
    valid = depth[~np.isnan(depth)]
    assert 400 < np.median(valid) < 3000  # a table scene seen by a Kinect, in mm
    cam = cloud.estimate_camera()
    assert cam.K[0, 0] == pytest.approx(525, rel=0.05)  # Kinect's nominal focal length
    objects = np.unique(labels[labels >= 20] // 10)
    assert len(objects) >= 3
    plain = io.read_cloud(shared_data / "pcl" / "sac_plane_test.pcd")
    assert plain.labels is None and plain.height == 1 and len(plain.points_mm) == plain.width
    with pytest.raises(ev.InvalidInputError):
        plain.depth_image()


def test_corrupt_cloud(tmp_path):
    (tmp_path / "x.pcd").write_text("# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\n")
    with pytest.raises(ev.FileFormatError, match="x.pcd"):
        io.read_cloud(tmp_path / "x.pcd")
    (tmp_path / "x.xyz").write_text("1 2 3\n")
    with pytest.raises(ev.FileFormatError, match="extension"):
        io.read_cloud(tmp_path / "x.xyz")


HEADER = "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2\nHEIGHT 1\nPOINTS 2\n"
CORRUPT_CLOUDS = {
    "garbage.pcd": (b"garbage\n", "no DATA line"),
    "empty.pcd": (b"", "no DATA line"),
    "random.pcd": (bytes(range(256)) * 8, "not a PCD file"),
    "version_only.pcd": (b"VERSION 0.7\n", "no DATA line"),
    "no_fields.pcd": (b"VERSION 0.7\nWIDTH 1\nHEIGHT 1\nDATA ascii\n1 2 3\n", "no FIELDS line"),
    "lengths.pcd": (b"FIELDS x y z\nSIZE 4 4\nTYPE F F F\nWIDTH 1\nHEIGHT 1\nDATA ascii\n1 2 3\n", "different lengths"),
    "points.pcd": (HEADER.replace("POINTS 2", "POINTS 3").encode() + b"DATA ascii\n1 2 3\n4 5 6\n", "POINTS differs"),
    "word.pcd": ((HEADER + "DATA ascii\n1 2 3\n4 abc 6\n").encode(), "'abc' is not a number"),
    "short_line.pcd": ((HEADER + "DATA ascii\n1 2 3\n4 5\n").encode(), "has 2 values"),
    "truncated.pcd": ((HEADER + "DATA ascii\n1 2 3\n").encode(), "ends after 1 of 2"),
    "binary_short.pcd": ((HEADER + "DATA binary\n").encode() + b"\0" * 20, "shorter than its header"),
    "inf.pcd": ((HEADER + "DATA ascii\n1 2 3\n4 inf 6\n").encode(), "infinite coordinate"),
    "garbage.ply": (b"garbage\n", "no 'ply' magic"),
    "no_end.ply": (b"ply\nformat ascii 1.0\nelement vertex 1\n", "no end_header"),
}


@pytest.mark.parametrize("name", list(CORRUPT_CLOUDS))
def test_corrupt_cloud_files_raise_typed_errors(tmp_path, name):
    """PCL's reader crashes the process on some malformed headers: each case runs in a child
    process, so a crash fails this test instead of killing the test run."""
    import subprocess
    import sys

    data, message = CORRUPT_CLOUDS[name]
    (tmp_path / name).write_bytes(data)
    code = ("import excavision as ev, sys\n"
            "try:\n    ev.io.read_cloud(sys.argv[1])\nexcept ev.FileFormatError as e:\n    print(e)\n"
            "else:\n    print('no error')\n")
    r = subprocess.run([sys.executable, "-c", code, str(tmp_path / name)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, (r.returncode, r.stderr[-500:])
    assert message in r.stdout and name in r.stdout, r.stdout
    assert "libpng" not in r.stderr and "PCL" not in r.stderr.upper(), r.stderr


def test_good_ascii_cloud_still_reads(tmp_path):
    (tmp_path / "ok.pcd").write_text(HEADER + "DATA ascii\n1 2 3\nnan nan nan\n")
    c = io.read_cloud(tmp_path / "ok.pcd")
    assert c.points_mm.shape == (2, 3) and np.allclose(c.points_mm[0], [1000, 2000, 3000]) and np.isnan(c.points_mm[1]).all()


def test_results_csv_numpy_scalars_round_trip_and_bad_rows(tmp_path):
    row = io.ResultRow(1, 0, 1, np.float64(0.5), np.eye(3), np.zeros(3), np.float32(0.25))
    io.write_results_csv(tmp_path / "r.csv", [row])
    assert "np.float" not in (tmp_path / "r.csv").read_text()
    back = io.read_results_csv(tmp_path / "r.csv")
    assert back[0].score == 0.5 and back[0].time == 0.25
    head = ",".join(io.RESULTS_HEADER)
    eye = " ".join(["1", "0", "0", "0", "1", "0", "0", "0", "1"])
    for name, line, message in [
        ("ones", f"1,0,1,0.5,{' '.join(['1'] * 9)},0 0 0,0.1", "not a rotation"),
        ("nan_score", f"1,0,1,nan,{eye},0 0 0,0.1", "score and time must be finite"),
        ("neg_time", f"1,0,1,0.5,{eye},0 0 0,-1", "time >= 0"),
    ]:
        (tmp_path / f"{name}.csv").write_text(head + "\n" + line + "\n")
        with pytest.raises(ev.FileFormatError, match=message):
            io.read_results_csv(tmp_path / f"{name}.csv")
    (tmp_path / "latin.csv").write_bytes(head.encode() + b"\n\xff\xfe\n")
    with pytest.raises(ev.FileFormatError, match="not UTF-8"):
        io.read_results_csv(tmp_path / "latin.csv")
    with pytest.raises(ev.FileFormatError, match="is a directory"):
        io.read_results_csv(tmp_path)


def _report():
    det = {"id": "1/0/0", "obj_id": 1, "name": "shell-75", "score": 0.9, "R": np.eye(3).ravel().tolist(),
           "t": [0.0, 0.0, 700.0], "position_mm": [0.0, 0.0, 30.0], "axis": [1.0, 0.0, 0.0], "theta_deg": 0.0,
           "phi_deg": 0.0, "covariance": np.eye(5).tolist(), "observable": {"axial": True, "nose_sign": False},
           "candidates": [{"position_mm": [0.0, 0.0, 30.0], "axis": [1.0, 0.0, 0.0], "weight": 1.0}]}
    return {"images": [{"scene_id": 1, "im_id": 0, "stage_ms": {}, "detections": [det]}]}


@pytest.mark.parametrize("field, value, message", [
    ("covariance", np.eye(3).tolist(), "covariance must be a 5 x 5"),
    ("obj_id", "x", "obj_id must be an integer"),
    ("candidates", "abc", "candidates must be a list"),
    ("position_mm", [1.0, 2.0], "position_mm must be a list of 3"),
    ("axis", [2.0, 0.0, 0.0], "axis must be a unit vector"),
    ("observable", {"axial": 1}, "observable must hold booleans"),
    ("candidates", [{"position_mm": [0, 0, 0], "weight": 1.0}], "needs position_mm, axis and weight"),
    ("R", [1.0] * 8, "R must be a list of 9"),
])
def test_read_report_rejects_malformed_detections(tmp_path, field, value, message):
    import json

    rep = _report()
    rep["images"][0]["detections"][0][field] = value
    (tmp_path / "rep.json").write_text(json.dumps(rep))
    with pytest.raises(ev.FileFormatError, match=message) as info:
        io.read_report(tmp_path / "rep.json")
    assert "1/0/0" in str(info.value) and "rep.json" in str(info.value)


def test_read_report_good_and_non_list_detections(tmp_path):
    import json

    (tmp_path / "ok.json").write_text(json.dumps(_report()))
    assert io.find_detection(io.read_report(tmp_path / "ok.json"), "1/0/0")["obj_id"] == 1
    rep = _report()
    rep["images"][0]["detections"] = 5
    (tmp_path / "bad.json").write_text(json.dumps(rep))
    with pytest.raises(ev.FileFormatError, match="detections must be a list"):
        io.read_report(tmp_path / "bad.json")


def test_metalfinder_inputs_bad_encoding_and_detector_types(tmp_path):
    from excavision.cli import _detector
    from excavision.metalfinder.readings import read_readings_csv

    (tmp_path / "r.csv").write_bytes(b"x_mm,y_mm,z_mm,value\n\xff,1,2,3\n")
    with pytest.raises(ev.FileFormatError, match="not UTF-8"):
        read_readings_csv(tmp_path / "r.csv")
    (tmp_path / "d.toml").write_text('gain = "big"\n')
    with pytest.raises(ev.FileFormatError, match="d.toml: Detector.gain must be a number"):
        _detector(str(tmp_path / "d.toml"))
    (tmp_path / "d2.toml").write_text("segments = 2.5\n")
    with pytest.raises(ev.FileFormatError, match="segments must be a number"):
        _detector(str(tmp_path / "d2.toml"))


def test_stereo_camera_0_must_be_the_depth_camera(small_dataset, tmp_path):
    import json

    root = _copy(small_dataset[0], tmp_path / "ds")
    spath = root / "test/000001/scene_stereo.json"
    data = json.loads(spath.read_text())
    data["0"]["cameras"][0]["t_w2c"][0] += 5.0  # the rig's reference camera moved by 5 mm
    spath.write_text(json.dumps(data))
    with pytest.raises(ev.FileFormatError, match="scene_stereo.json: image 0: camera 0 differs"):
        io.read_dataset(root)


def test_gt_obj_id_must_be_an_integer(small_dataset, tmp_path):
    import json

    root = _copy(small_dataset[0], tmp_path / "ds")
    gpath = root / "test/000001/scene_gt.json"
    data = json.loads(gpath.read_text())
    data["0"][0]["obj_id"] = [1]
    gpath.write_text(json.dumps(data))
    with pytest.raises(ev.FileFormatError, match="scene_gt.json.*obj_id must be an integer"):
        io.read_dataset(root)


def test_corrupt_png_data_is_a_typed_error_and_nothing_is_printed(tmp_path):
    """libpng prints its errors on stderr before OpenCV returns an empty image; the reader checks
    chunk CRCs, inflates the data and checks the row filters first (child process: stderr)."""
    import struct
    import subprocess
    import sys
    import zlib

    io.write_depth_png(tmp_path / "a.png", np.full((20, 30), 700.0, np.float32))
    b = (tmp_path / "a.png").read_bytes()
    i = b.find(b"IDAT")
    n = struct.unpack(">I", b[i - 4:i])[0]

    def with_idat(data: bytes) -> bytes:
        chunk = b"IDAT" + data
        return b[:i - 4] + struct.pack(">I", len(data)) + chunk + struct.pack(">I", zlib.crc32(chunk)) + b[i + 8 + n:]

    raw = zlib.decompress(b[i + 4:i + 4 + n])
    row = len(raw) // 20
    bad_filter = bytearray(raw)
    bad_filter[3 * row] = 9
    cases = {
        "crc.png": (b[:i + 4 + n // 2] + bytes([b[i + 4 + n // 2] ^ 0xFF]) + b[i + 5 + n // 2:], "CRC mismatch"),
        "deflate.png": (with_idat(b[i + 4:i + 6] + bytes(n - 2)), "corrupt PNG image data (zlib"),
        "short.png": (with_idat(zlib.compress(raw[:-row])), "header says"),
        "filter.png": (with_idat(zlib.compress(bytes(bad_filter))), "row 3 has filter type 9"),
    }
    for name, (data, _) in cases.items():
        (tmp_path / name).write_bytes(data)
    code = ("import excavision as ev, sys\n"
            "for p in sys.argv[1:]:\n"
            "    try:\n        ev.io.read_depth(p)\n        print(p, 'no error')\n"
            "    except ev.FileFormatError as e:\n        print(e)\n")
    r = subprocess.run([sys.executable, "-c", code, *(str(tmp_path / k) for k in cases)], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    for (name, (_, message)), line in zip(cases.items(), lines[-len(cases):]):
        assert name in line and message in line, line
    assert "libpng" not in r.stderr, r.stderr
    np.testing.assert_array_equal(io.read_depth(tmp_path / "a.png"), np.full((20, 30), 700.0, np.float32))
