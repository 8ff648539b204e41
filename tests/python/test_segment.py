"""Segmentation (paper Section 4.3): ev.watershed against scikit-image's watershed as an oracle,
the seeds and segment() API, and the real Kinect clouds of mOSD (learn33, learn40)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage as ndi
from skimage.segmentation import watershed as sk_watershed

import excavision as ev
from excavision import _core
from excavision.config import SegmentConfig
from excavision.segment import dynamic_watershed, regional_minima, roi_mask, seeds

RNG_SEEDS = range(12)


def random_markers(rng: np.random.Generator, shape, k: int) -> np.ndarray:
    m = np.zeros(shape, np.int32)
    m.flat[rng.choice(m.size, k, replace=False)] = rng.permutation(np.arange(1, k + 1))
    return m


# ----------------------------------------------------------------------------- oracle: scikit-image
@pytest.mark.parametrize("connectivity", [1, 2])
@pytest.mark.parametrize("line", [False, True])
def test_random_float_images_without_ties_match_skimage(connectivity, line):
    for s in RNG_SEEDS:
        rng = np.random.default_rng(s)
        img = rng.random((37, 53))  # continuous values: no ties
        mk = random_markers(rng, img.shape, int(rng.integers(2, 12)))
        ours = ev.watershed(img, mk, connectivity=connectivity, watershed_line=line)
        np.testing.assert_array_equal(ours, sk_watershed(img, mk, connectivity=connectivity, watershed_line=line))


@pytest.mark.parametrize("connectivity", [1, 2])
@pytest.mark.parametrize("line", [False, True])
def test_uint8_images_with_plateaus_match_skimage_and_are_deterministic(connectivity, line):
    # Four grey levels: plateaus everywhere, so ties are settled by queue entry time. The heap
    # discipline is scikit-image's, so the labels agree exactly, not only up to tie-breaking.
    for s in RNG_SEEDS:
        rng = np.random.default_rng(100 + s)
        img = rng.integers(0, 4, (41, 47)).astype(np.uint8)
        mk = random_markers(rng, img.shape, int(rng.integers(2, 9)))
        ours = ev.watershed(img, mk, connectivity=connectivity, watershed_line=line)
        np.testing.assert_array_equal(ours, sk_watershed(img, mk, connectivity=connectivity, watershed_line=line))
        np.testing.assert_array_equal(ours, ev.watershed(img, mk, connectivity=connectivity, watershed_line=line))


def test_flat_plateau_is_split_by_distance():
    img = np.zeros((9, 21), np.uint8)
    mk = np.zeros(img.shape, np.int32)
    mk[4, 2], mk[4, 18] = 1, 2
    ours = ev.watershed(img, mk)
    np.testing.assert_array_equal(ours, sk_watershed(img, mk))
    assert (ours[:, :10] == 1).all() and (ours[:, 11:] == 2).all()
    lined = ev.watershed(img, mk, watershed_line=True)
    np.testing.assert_array_equal(lined, sk_watershed(img, mk, watershed_line=True))
    assert (lined == 0).any() and set(np.unique(lined)) == {0, 1, 2}


def test_skimage_docstring_example_overlapping_circles():
    x, y = np.indices((80, 80))
    image = ((x - 28) ** 2 + (y - 28) ** 2 < 16**2) | ((x - 44) ** 2 + (y - 52) ** 2 < 20**2)
    distance = ndi.distance_transform_edt(image)
    markers = np.zeros(image.shape, np.int32)
    markers[28, 28], markers[44, 52] = 1, 2
    for line in (False, True):
        ours = ev.watershed(-distance, markers, mask=image, watershed_line=line)
        np.testing.assert_array_equal(ours, sk_watershed(-distance, markers, mask=image, watershed_line=line))
        assert (ours[~image] == 0).all()


@pytest.mark.parametrize("connectivity", [1, 2])
def test_mask_and_default_markers_match_skimage(connectivity):
    for s in RNG_SEEDS:
        rng = np.random.default_rng(200 + s)
        img = ndi.gaussian_filter(rng.random((48, 40)), 2.0)
        mask = rng.random(img.shape) > 0.15
        np.testing.assert_array_equal(ev.watershed(img, connectivity=connectivity),
                                      sk_watershed(img, connectivity=connectivity))
        np.testing.assert_array_equal(ev.watershed(img, mask=mask, connectivity=connectivity),
                                      sk_watershed(img, mask=mask, connectivity=connectivity))
        mk = random_markers(rng, img.shape, 6)
        ours = ev.watershed(img, mk, mask=mask, connectivity=connectivity, watershed_line=True)
        np.testing.assert_array_equal(ours, sk_watershed(img, mk, mask=mask, connectivity=connectivity,
                                                         watershed_line=True))
        assert (ours[~mask] == 0).all()
        q = (img * 10).astype(np.uint8)  # plateaus in the default-marker path too
        np.testing.assert_array_equal(ev.watershed(q, connectivity=connectivity),
                                      sk_watershed(q, connectivity=connectivity))


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.int16, np.int32, np.float32, np.float64, bool])
def test_input_dtypes_match_skimage(dtype):
    rng = np.random.default_rng(7)
    img = (rng.random((30, 30)) * (1 if dtype is bool else 200)).round().astype(dtype)
    mk = random_markers(rng, img.shape, 5)
    ours = ev.watershed(img, mk)
    assert ours.dtype == np.int32
    np.testing.assert_array_equal(ours, sk_watershed(img, mk))


def test_regional_minima_match_skimage_local_minima():
    from skimage.measure import label
    from skimage.morphology import local_minima

    rng = np.random.default_rng(3)
    img = rng.integers(0, 5, (25, 31)).astype(np.float64)
    for c in (1, 2):
        expected = label(local_minima(img, connectivity=c), connectivity=c)
        np.testing.assert_array_equal(regional_minima(img, connectivity=c), expected)
    assert regional_minima(np.full((5, 5), 3.0)).max() == 0  # constant: no minimum (as skimage)


def test_watershed_bad_input_raises_typed_errors():
    img = np.zeros((5, 5))
    with pytest.raises(ev.InvalidInputError):
        ev.watershed(img, np.zeros((4, 5), np.int32))
    with pytest.raises(ev.InvalidInputError):
        ev.watershed(img, connectivity=3)
    with pytest.raises(ev.InvalidInputError):
        ev.watershed(img, mask=np.ones((5, 4), bool))
    with pytest.raises(ev.InvalidInputError):
        ev.watershed(np.zeros((2, 3, 4)))
    with pytest.raises(ev.InvalidInputError):
        ev.watershed(img, np.zeros((5, 5), np.float64))
    bad = img.copy()
    bad[2, 2] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        ev.watershed(bad)


# ----------------------------------------------------------------------------- seeds and segment()
def cylinders_scene(shape=(240, 320), soil_mm=700.0) -> tuple[np.ndarray, np.ndarray]:
    """Two half-buried horizontal cylinders (R = 37.5 mm) seen from 700 mm, closed form."""
    px_mm = 700.0 / 513.5
    yy, xx = np.mgrid[: shape[0], : shape[1]]
    height = np.zeros(shape)
    truth = np.zeros(shape, np.int32)
    for i, (y0, x0, x1) in enumerate([(70, 30, 150), (170, 140, 300)], start=1):
        dy = (yy - y0) * px_mm
        inside = (np.abs(dy) < 37.5) & (xx >= x0) & (xx <= x1)
        h = np.where(inside, np.sqrt(np.clip(37.5**2 - dy**2, 0, None)), 0.0)
        truth[h > height] = i
        height = np.maximum(height, h)
    return (soil_mm - height).astype(np.float32), truth


def best_iou(labels: np.ndarray, truth_mask: np.ndarray) -> float:
    ks = np.unique(labels[truth_mask])
    ks = ks[ks > 0]
    if ks.size == 0:
        return 0.0
    return max(float((truth_mask & (labels == k)).sum() / (truth_mask | (labels == k)).sum()) for k in ks)


def test_seeds_expose_the_paper_intermediates():
    depth, truth = cylinders_scene()
    cfg = SegmentConfig(nearest_fraction=0.1, seed_rule="nearest_fraction", method="paper")
    s = seeds(depth, cfg)
    valid = np.isfinite(depth)
    assert s.histogram.sum() == valid.sum()
    assert s.binary.dtype == np.uint8 and s.binary.shape == depth.shape
    np.testing.assert_array_equal(s.binary > 0, depth < s.threshold_mm)
    assert 0.1 <= s.kept_fraction < 0.1 + s.histogram.max() / valid.sum() + 1e-12
    assert s.points.shape == (2, 2) and s.centroids.shape == (2, 2)
    assert sorted(truth[s.points[:, 1], s.points[:, 0]]) == [1, 2]
    assert (s.component_area_px[s.seed_component] > cfg.min_seed_area_px).all()


@pytest.mark.parametrize("method", ["paper", "markers"])
def test_segment_finds_cylinders(method):
    depth, truth = cylinders_scene()
    cfg = ev.Config()
    cfg.segment.method = method
    cfg.segment.nearest_fraction = 0.1  # the objects fill 19 % of this view
    labels = ev.segment(depth, cfg)
    assert labels.dtype == np.int32 and labels.shape == depth.shape
    assert labels.max() == 2
    for i in (1, 2):
        assert best_iou(labels, truth == i) >= 0.9


def test_segment_roi_and_config_forms():
    depth, truth = cylinders_scene()
    cfg = SegmentConfig(nearest_fraction=0.1, seed_rule="nearest_fraction", method="paper")
    full = ev.segment(depth, cfg)
    np.testing.assert_array_equal(full, ev.segment(depth, ev.Config(segment=cfg)))
    right = ev.segment(depth, cfg, roi=(160, 0, 160, 240))  # x, y, width, height
    assert (right[:, :160] == 0).all() and right.max() == 1
    poly = np.array([[0, 0], [319, 0], [319, 120], [0, 120]])
    top = ev.segment(depth, cfg, roi=poly)
    assert (top[121:] == 0).all() and best_iou(top, truth == 1) >= 0.9
    assert roi_mask(depth.shape, (160, 0, 160, 240)).sum() == 160 * 240
    with pytest.raises(ev.InvalidInputError):
        ev.segment(depth, cfg, roi=(0, 0, 0, 10))
    with pytest.raises(ev.InvalidInputError):
        ev.segment(depth.astype(np.int32), cfg)
    with pytest.raises(ev.InvalidInputError):
        ev.segment(depth, "paper")


@pytest.mark.parametrize("connectivity", [4, 8])
def test_seed_components_match_opencv_on_the_whole_image(connectivity):
    """find_seeds labels the bounding box of the near pixels with its own labelling; the labels,
    their order, the areas and the centres of gravity must be those of one
    connectedComponentsWithStats call on the whole binary image (opencv-python, an independent
    build, as the oracle). Fragmented binaries (sigma 0.3: many components touching only
    diagonally, or sharing a 2 x 2 block) test the label order."""
    cv2 = pytest.importorskip("cv2")
    rng = np.random.default_rng(connectivity)
    for _ in range(80):
        h, w = rng.integers(3, 120, 2)
        depth = (700 - 50 * ndi.gaussian_filter(rng.normal(size=(h, w)), rng.uniform(0.3, 4))).astype(np.float32)
        if rng.random() < 0.3:
            depth[rng.random(depth.shape) < 0.1] = np.nan
        cfg = SegmentConfig(seed_rule="nearest_fraction", connectivity=connectivity,
                            nearest_fraction=float(rng.uniform(0.05, 0.6)), min_seed_area_px=int(rng.integers(1, 20)))
        s = seeds(depth, cfg)
        _, labels, stats, centroids = cv2.connectedComponentsWithStats(s.binary, connectivity=connectivity,
                                                                       ltype=cv2.CV_32S)
        np.testing.assert_array_equal(s.components, labels)
        np.testing.assert_array_equal(s.component_area_px, stats[:, cv2.CC_STAT_AREA])
        # (find_seeds divides the sums in box coordinates, then adds the box origin: a last-bit
        # difference from the whole-image division)
        np.testing.assert_allclose(s.centroids, centroids[s.seed_component].reshape(-1, 2), rtol=0, atol=1e-9)


def test_seed_components_on_images_two_pixels_wide():
    """The near pixels' box must hold every near pixel also on images 2-3 px wide, where OpenCV
    4.6's cv::boundingRect (Debian) is one column short (measured: 209 of 200,000 random binaries
    up to 12 x 40, all 2-3 px wide): the second pixel of the lower row was left unlabelled.
    Oracle: opencv-python's labelling of the whole binary."""
    cv2 = pytest.importorskip("cv2")
    cfg = SegmentConfig(method="paper", seed_rule="nearest_fraction")
    depth = np.array([[656.2, 657.4], [655.0, 655.8]], np.float32)
    s = seeds(depth, cfg)
    np.testing.assert_array_equal(s.binary, [[0, 0], [255, 255]])
    np.testing.assert_array_equal(s.components, [[0, 0], [1, 1]])
    rng = np.random.default_rng(5)
    for _ in range(200):
        h, w = int(rng.integers(1, 9)), int(rng.integers(1, 4))
        depth = (700 + rng.normal(0, 5, (h, w))).astype(np.float32)
        for connectivity in (4, 8):
            s = seeds(depth, cfg.model_copy(update={"connectivity": connectivity, "min_seed_area_px": 1}))
            n, labels = cv2.connectedComponents(s.binary, connectivity=connectivity, ltype=cv2.CV_32S)
            np.testing.assert_array_equal(s.components, labels)
            np.testing.assert_array_equal(s.component_area_px, np.bincount(labels.ravel(), minlength=n))


def test_soil_height_seed_components_on_images_two_pixels_wide():
    """The same for seed_rule "soil_height", whose binary (smoothed height above the local soil)
    was boxed with cv::boundingRect: on a 13 x 2 image with a ridge along row 3 the binary is that
    row, and OpenCV 4.6 (Debian) boxed it one column short, so (3, 1) was left unlabelled and the
    component's area was 1 instead of 2. Oracle: opencv-python's labelling of the whole binary
    (an independent build), on that image and on random 2-3 px wide images."""
    cv2 = pytest.importorskip("cv2")
    y = np.arange(13, dtype=np.float64)[:, None]
    depth = (700.0 - 22.0 * np.exp(-((y - 3.0) ** 2) / (2 * 1.5**2)) + np.zeros((1, 2))).astype(np.float32)
    s = seeds(depth, SegmentConfig(seed_rule="soil_height"))
    expected_binary = np.zeros((13, 2), np.uint8)
    expected_binary[3] = 255
    np.testing.assert_array_equal(s.binary, expected_binary)
    np.testing.assert_array_equal(s.components, expected_binary // 255)
    np.testing.assert_array_equal(s.component_area_px, [24, 2])
    rng = np.random.default_rng(1)
    checked = 0
    for _ in range(600):
        h, w = int(rng.integers(9, 20)), int(rng.integers(2, 4))
        depth = (700 + rng.normal(0, rng.uniform(1, 30), (h, w))).astype(np.float32)
        for connectivity in (4, 8):
            cfg = SegmentConfig(seed_rule="soil_height", connectivity=connectivity, min_seed_area_px=1,
                                soil_window_px=int(rng.integers(0, 30)))
            s = seeds(depth, cfg)
            n, labels = cv2.connectedComponents(s.binary, connectivity=connectivity, ltype=cv2.CV_32S)
            np.testing.assert_array_equal(s.components, labels)
            np.testing.assert_array_equal(s.component_area_px, np.bincount(labels.ravel(), minlength=n))
            checked += n > 1
    assert checked > 20  # binaries with near pixels were among them


def test_segment_keeps_no_state_between_calls():
    """segment() keeps its full-image scratch buffers per thread: a call must not see the previous
    one. Oracle: the same pipeline from the stateless parts (seeds, then the dynamic watershed),
    on scenes of changing sizes, methods and seed rules, each segmented again after the others."""
    depth, _ = cylinders_scene()
    other = np.ascontiguousarray(depth[::-1, :].T[:, :200])  # another size, objects elsewhere
    holes = depth.copy()
    holes[::7, ::5] = np.nan
    paper = SegmentConfig(nearest_fraction=0.1, seed_rule="nearest_fraction", method="paper")
    scenes = [depth, other, holes, np.full((30, 40), np.nan, np.float32), np.full((60, 50), 700.0, np.float32)]
    expected = [dynamic_watershed(d, seeds(d, paper).points, paper)["labels"] for d in scenes]
    assert expected[0].max() == 2 and expected[1].max() >= 1 and expected[2].max() == 2
    first = {m: ev.segment(depth, SegmentConfig(method=m)) for m in ("paper", "markers")}
    for _ in range(2):
        for d, want in zip(scenes, expected):
            np.testing.assert_array_equal(ev.segment(d, paper), want)
            for m, labels in first.items():
                np.testing.assert_array_equal(ev.segment(depth, SegmentConfig(method=m)), labels)


def test_degenerate_depth_gives_defined_results():
    assert ev.segment(np.full((40, 50), np.nan, np.float32)).max() == 0
    assert ev.segment(np.full((40, 50), 700.0, np.float32)).max() == 0
    s = seeds(np.full((40, 50), np.nan, np.float32))
    assert s.points.shape == (0, 2) and np.isnan(s.threshold_mm) and s.histogram.size == 0
    bad = np.full((10, 10), 700.0, np.float32)
    bad[3, 3] = -1.0
    with pytest.raises(ev.InvalidInputError):
        ev.segment(bad)
    with pytest.raises(ev.InvalidInputError):
        dynamic_watershed(np.full((10, 10), 700.0, np.float32), [[20, 20]])


def test_dynamic_watershed_formulations_agree_on_isolated_objects():
    depth, _ = cylinders_scene()
    cfg = SegmentConfig(nearest_fraction=0.1, seed_rule="nearest_fraction", method="paper")
    pts = seeds(depth, cfg).points
    flood = dynamic_watershed(depth, pts, cfg)
    tree = dynamic_watershed(depth, pts, cfg, formulation="tree")
    np.testing.assert_array_equal(flood["grown"], tree["grown"])
    np.testing.assert_array_equal(flood["level_mm"], tree["level_mm"])
    assert flood["kept"].all()


def test_dynamic_watershed_recovers_after_an_error_inside_the_flood():
    """The flood keeps its queue and state image per thread. An error raised in the middle of a
    flood (a span of more than 2^20 levels) must leave nothing behind: before and after it the
    flood equals the component tree (stateless) on isolated objects, and an image of another size
    in between does not change that either."""
    depth, _ = cylinders_scene()
    cfg = SegmentConfig(nearest_fraction=0.1, seed_rule="nearest_fraction", method="paper")
    pts = seeds(depth, cfg).points
    tree = dynamic_watershed(depth, pts, cfg, formulation="tree")
    ramp = np.tile(np.linspace(700.0, 900.0, 64, dtype=np.float32), (48, 1))
    fine = SegmentConfig(level_step_mm=1e-4)
    wide = np.tile(np.linspace(700.0, 799.0, 64, dtype=np.float32), (48, 1))
    both_seeds, wide_cfg = [[0, 10], [0, 37]], SegmentConfig(level_step_mm=1e-4, max_area_step_px=10**6)
    both = dynamic_watershed(wide, both_seeds, wide_cfg)["grown"]
    assert set(np.unique(both)) == {1, 2}
    for _ in range(2):
        flood = dynamic_watershed(depth, pts, cfg)
        np.testing.assert_array_equal(flood["grown"], tree["grown"])
        np.testing.assert_array_equal(flood["labels"], tree["labels"])
        with pytest.raises(ev.InvalidInputError, match="2\\^20 levels"):
            dynamic_watershed(ramp, [[0, 10], [0, 30]], fine)
        # Just under 2^20 levels at the same step: the levels the failed flood had queued are
        # flooded here, with two fronts (whose meeting depends on the queue order): the same as
        # before any error.
        np.testing.assert_array_equal(dynamic_watershed(wide, both_seeds, wide_cfg)["grown"], both)


def test_segment_config_defaults_match_native():
    native = _core.SegmentConfig()
    for key, value in SegmentConfig().model_dump().items():
        assert getattr(native, key) == value, key
    cfg = SegmentConfig(min_growth_mm=0.0)
    assert ev.Config(segment=cfg).to_native().segment.min_growth_mm == 0.0


# ----------------------------------------------------------------------------- real Kinect clouds
def table_view_depth(cloud: ev.io.Cloud, camera_height_mm: float = 1000.0) -> np.ndarray:
    """The organised cloud as the paper's rig would see it: depth along the table normal from a
    virtual camera `camera_height_mm` above the table (same pixel grid). The Kinect looks
    obliquely at the table, so its raw z grows along the table and its nearest 20 % is the front
    edge of the table, not the objects; the paper's rig looks straight down at the soil."""
    p = cloud.points_mm
    ok = np.all(np.isfinite(p), axis=1)
    q = p[ok]
    keep = np.ones(len(q), bool)
    for band_mm in (30.0, 30.0, 30.0, 10.0, 10.0, 10.0):  # trimmed least squares: the table dominates
        c = q[keep].mean(axis=0)
        n = np.linalg.svd(q[keep] - c, full_matrices=False)[2][2]
        n = n if n @ (-c) > 0 else -n  # towards the camera
        keep = np.abs((q - c) @ n) < band_mm
    height = np.full(len(p), np.nan, np.float32)
    height[ok] = (q - c) @ n
    return (camera_height_mm - height).reshape(cloud.height, cloud.width)


# The local soil's window must be wider than the objects (see SegmentConfig.soil_window_px): the
# default 100 px is sized for the paper rig's shells (55-66 px wide at 700 mm); the mOSD objects
# in this 1 m table view are up to ~150 px wide. With 100 px the local soil takes their tops for
# soil (ARI learn33 0.940 / 0.903, learn40 0.863 / 0.837, paper / markers). Until session 6 the
# local soil was skipped on these clouds by a defect (any image region without measured soil
# within the window switched it off: their 42 % of NaN pixels), which is how 100 px passed.
KINECT_SEGMENT = {"soil_window_px": 200}
# The same window in millimetres (soil_window_mm, used when the camera is given): the table view
# keeps the Kinect's pixel grid (fx = 525.0 px, fitted to the clouds' points) with the table at
# 1000 mm, so 380 mm is 199 px. The default 136.3 mm (100 px at the paper rig) is 72 px here: the
# mOSD objects are some 2.8 times wider than the shells, which no window in mm can absorb
# (ARI with the default and the camera: learn33 0.627 / 0.609, learn40 0.216 / 0.222).
KINECT_FX = 525.0
KINECT_SEGMENT_MM = {"soil_window_mm": 380.0}


def kinect_camera() -> ev.Camera:
    return ev.Camera(np.array([[KINECT_FX, 0.0, 319.5], [0.0, KINECT_FX, 239.5], [0.0, 0.0, 1.0]]), 640, 480)


@pytest.fixture(scope="module", params=["learn33", "learn40"])
def kinect(request, shared_data):
    cloud = ev.io.read_cloud(shared_data / "pcl" / f"{request.param}.pcd")
    labels = cloud.label_image().astype(np.int64)
    # mOSD: 0 NaN, 1-9 table, 10 j + i = part i of object j (parts of one object are split where
    # it is seen as disjoint pieces); objects = label // 10.
    objects = np.where(labels >= 10, labels // 10, 0)
    return request.param, table_view_depth(cloud), objects


def test_kinect_every_object_found_by_a_method(kinect):
    name, depth, objects = kinect
    found, paper = {}, {}
    for method in ("paper", "markers"):
        cfg = ev.Config()
        cfg.segment.method = method
        cfg.segment.soil_window_px = KINECT_SEGMENT["soil_window_px"]
        labels = ev.segment(depth, cfg)
        assert labels.dtype == np.int32
        # NaN pixels are labelled only within fill_invalid_px of a valid pixel of the same label
        invalid = ~np.isfinite(depth)
        near = ndi.distance_transform_edt(invalid) <= cfg.segment.fill_invalid_px
        assert (labels[invalid & ~near] == 0).all()
        assert (ev.segment(depth, cfg.segment.model_copy(update={"fill_invalid_px": 0}))[invalid] == 0).all()
        for j in np.unique(objects[objects > 0]):
            m = objects == j
            if m.sum() > 500:
                found[j] = max(found.get(j, 0.0), best_iou(labels, m))
                if method == "paper":
                    paper[j] = best_iou(labels, m)
    assert len(found) >= 3
    for j, v in found.items():
        assert v >= 0.8, f"{name}: object {j} best IoU {v:.3f}"
    for j, v in paper.items():  # the paper method alone does it too
        assert v >= 0.8, f"{name}: paper method, object {j} IoU {v:.3f}"


_ari = ev.segmentation.adjusted_rand_index


def test_ari_oracle():
    """Values from scikit-learn's adjusted_rand_score documentation."""
    a = np.array([0, 0, 1, 1, 2, 2])
    assert _ari(a, a + 5) == pytest.approx(1.0)
    assert _ari(np.array([0, 0, 1, 1]), np.array([0, 0, 1, 2])) == pytest.approx(0.5714285714285715)
    assert _ari(np.array([0, 0, 1, 1]), np.array([0, 1, 0, 1])) == pytest.approx(-0.5)


def test_kinect_default_ari_and_no_over_or_under_segmentation(kinect):
    """The default (soil_height) on the mOSD clouds: every object of > 500 px is one segment
    (no second segment covering >= 10 % of it) and no segment covers >= 10 % of two objects;
    ARI on the valid pixels >= 0.9 for both methods (measured with KINECT_SEGMENT: learn33 0.983
    paper / 0.944 markers, learn40 0.976 / 0.950)."""
    name, depth, objects = kinect
    valid = np.isfinite(depth)
    ids = [j for j in np.unique(objects[objects > 0]) if (objects == j).sum() > 500]
    for method in ("paper", "markers"):
        labels = ev.segment(depth, SegmentConfig(method=method, **KINECT_SEGMENT))
        for j in ids:
            m = objects == j
            ks, counts = np.unique(labels[m], return_counts=True)
            assert int(((ks > 0) & (counts >= 0.1 * m.sum())).sum()) == 1, (name, method, j, ks, counts)
        for k in range(1, labels.max() + 1):
            lk = labels == k
            assert sum((lk & (objects == j)).sum() >= 0.1 * (objects == j).sum() for j in ids) <= 1, (name, method, k)
        assert _ari(objects[valid], labels[valid]) >= 0.9, (name, method)


def test_kinect_literal_stop_rule_loses_flat_topped_objects(kinect):
    # Kinect noise (~2 mm at 1 m) spreads a flat top over a few levels, each adding > 1300 px:
    # the literal rule (min_growth_mm = 0) stops on the top; the default wait is 5 mm.
    name, depth, objects = kinect
    paper = dict(method="paper", seed_rule="nearest_fraction")
    literal = ev.segment(depth, SegmentConfig(min_growth_mm=0.0, **paper))
    default = ev.segment(depth, SegmentConfig(**paper))
    ious = [(best_iou(literal, objects == j), best_iou(default, objects == j))
            for j in np.unique(objects[objects > 0]) if (objects == j).sum() > 500]
    assert any(lit < 0.5 <= 0.8 <= dflt for lit, dflt in ious), ious


def test_edge_shapes_negative_labels_and_empty_markers_match_skimage():
    rng = np.random.default_rng(9)
    for t in range(150):
        h, w = (int(v) for v in rng.integers(1, 25, 2))  # includes 1 x N and N x 1
        img = rng.integers(0, int(rng.choice([2, 5, 255])), (h, w)).astype(np.uint8)
        mk = np.zeros((h, w), np.int32)
        k = int(rng.integers(0, min(6, h * w) + 1))
        if k:
            mk.flat[rng.choice(h * w, k, replace=False)] = rng.integers(-3, 8, k)  # negative labels are markers too
        mask = None if t % 3 else rng.random((h, w)) > rng.uniform(0, 1)
        c, line = int(rng.choice([1, 2])), bool(t % 2)
        for markers in (mk, None):
            np.testing.assert_array_equal(
                ev.watershed(img, markers, connectivity=c, mask=mask, watershed_line=line),
                sk_watershed(img, markers, connectivity=c, mask=mask, watershed_line=line))


def test_unpickled_arrays_are_accepted():
    # an unpickled array carries its own dtype object: the bindings compare dtypes by equality
    import pickle

    rng = np.random.default_rng(5)
    img = rng.random((40, 50))
    markers = np.zeros((40, 50), np.int32)
    markers[5, 5], markers[30, 40] = 1, 2
    a = ev.watershed(img, markers)
    b = ev.watershed(pickle.loads(pickle.dumps(img)), pickle.loads(pickle.dumps(markers)))
    np.testing.assert_array_equal(a, b)
    depth = np.full((120, 160), 700.0, np.float32)
    depth[40:80, 40:120] = 650.0
    np.testing.assert_array_equal(ev.segment(depth), ev.segment(pickle.loads(pickle.dumps(depth))))


# ----------------------------------------------------------------------------- soil_window_mm
def test_soil_window_mm_is_that_width_at_the_soil_depth(kinect):
    """With a camera the local soil's window is round(soil_window_mm * fx / z), z the soil plane's
    depth at the image centre (the oracle: the same window given in pixels, without a camera),
    and the Kinect ARI with the window in mm is that of the 200 px override (within 0.005)."""
    name, depth, objects = kinect
    valid = np.isfinite(depth)
    cam = kinect_camera()
    for method in ("paper", "markers"):
        cfg = SegmentConfig(method=method, **KINECT_SEGMENT_MM)
        s = seeds(depth, cfg, camera=cam)
        z = 1.0 / s.soil_plane[2]
        assert 980.0 < z < 1020.0, z  # the virtual camera is 1000 mm above the table
        assert s.soil_window_px == round(380.0 * KINECT_FX / z)
        assert seeds(depth, cfg).soil_window_px == cfg.soil_window_px  # no camera: pixels
        by_mm = ev.segment(depth, cfg, camera=cam)
        np.testing.assert_array_equal(by_mm, ev.segment(depth, cfg.model_copy(
            update={"soil_window_px": s.soil_window_px, "soil_window_mm": 0.0}), camera=cam))
        override = ev.segment(depth, SegmentConfig(method=method, **KINECT_SEGMENT))
        a_mm, a_px = _ari(objects[valid], by_mm[valid]), _ari(objects[valid], override[valid])
        assert a_mm >= 0.9 and a_mm >= a_px - 0.005, (name, method, a_mm, a_px)
        # soil_window_mm = 0: the pixels win even with a camera
        np.testing.assert_array_equal(
            ev.segment(depth, SegmentConfig(method=method, soil_window_mm=0.0, **KINECT_SEGMENT), camera=cam),
            override)


def test_soil_window_mm_default_is_100_px_at_the_paper_rig():
    """The default 136.3 mm at the paper rig (fx 513.5 px, soil at 700 mm) is the 100 px default:
    the labels with the camera are those without it."""
    cam = ev.Camera.paper_rig()
    rng = np.random.default_rng(3)
    for cond, model in ((1, "shell-75"), (7, "shell-90"), (8, "shell-75")):
        render = ev.sim.paper_scene(cond, model, 0).render_depth()
        depth = ev.sim.apply_range_noise(render.depth_mm, 513.5, rng).astype(np.float32)
        assert seeds(depth, camera=cam).soil_window_px == 100
        for method in ("paper", "markers"):
            cfg = SegmentConfig(method=method)
            labels = ev.segment(depth, cfg, camera=cam)
            assert labels.max() >= 1
            np.testing.assert_array_equal(labels, ev.segment(depth, cfg))


def test_soil_window_mm_bad_values():
    with pytest.raises(ValueError):
        SegmentConfig(soil_window_mm=-1.0)
    with pytest.raises(ValueError):
        SegmentConfig(soil_window_mm=float("nan"))
    native = _core.SegmentConfig()
    native.soil_window_mm = -1.0
    depth = np.full((60, 80), 700.0, np.float32)
    with pytest.raises(ev.errors.InvalidInputError, match="soil_window_mm"):
        _core.segment.segment(depth, native)
    with pytest.raises(ev.errors.InvalidInputError, match="camera"):
        ev.segment(depth, camera="not a camera")
    with pytest.raises(ev.errors.InvalidInputError, match="focal_px"):
        _core.segment.segment(depth, _core.SegmentConfig(), focal_px=float("nan"))
