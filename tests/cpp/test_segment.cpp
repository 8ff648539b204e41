// Segmentation (paper Section 4.3) on closed-form scenes: horizontal cylinders of radius R lying
// partly buried in flat soil seen straight down from 700 mm (the paper's rig, 1.363 mm/px), so
// that the true visible mask of every object is known exactly.
#include <gtest/gtest.h>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include <array>
#include <cmath>
#include <limits>

#include "excavision/excavision.hpp"

using namespace excavision;

namespace {

constexpr double kSoilMm = 700.0;
constexpr double kPxMm = 700.0 / 513.5;
const float kNaN = std::numeric_limits<float>::quiet_NaN();

struct SceneCylinder {
  double y0_px, x0_px, x1_px;  // axis row, first and last column
  double radius_mm, centre_height_mm;  // axis height above the soil (< radius: partly buried)
};

// depth = soil - height of the highest surface; truth = 1-based index of the visible cylinder.
cv::Mat render_cylinders(const std::vector<SceneCylinder>& cyl, cv::Mat* truth, int rows = 480, int cols = 640) {
  cv::Mat depth(rows, cols, CV_32F, cv::Scalar(kSoilMm));
  if (truth) *truth = cv::Mat(rows, cols, CV_32S, cv::Scalar(0));
  for (int y = 0; y < rows; ++y)
    for (int x = 0; x < cols; ++x) {
      double best = 0.0;
      int who = 0;
      for (size_t i = 0; i < cyl.size(); ++i) {
        const SceneCylinder& c = cyl[i];
        if (x < c.x0_px || x > c.x1_px) continue;
        const double dy = (y - c.y0_px) * kPxMm;
        if (std::abs(dy) >= c.radius_mm) continue;
        const double h = c.centre_height_mm + std::sqrt(c.radius_mm * c.radius_mm - dy * dy);
        if (h > best) {
          best = h;
          who = static_cast<int>(i) + 1;
        }
      }
      depth.at<float>(y, x) = static_cast<float>(kSoilMm - best);
      if (truth) truth->at<int32_t>(y, x) = who;
    }
  return depth;
}

double iou(const cv::Mat& a, const cv::Mat& b) {
  const double inter = cv::countNonZero(a & b), uni = cv::countNonZero(a | b);
  return uni > 0 ? inter / uni : 0.0;
}

// Best IoU of the true object `id` against any label.
double best_iou(const cv::Mat& labels, const cv::Mat& truth, int id, int* which = nullptr) {
  double best = 0.0;
  double mx;
  cv::minMaxLoc(labels, nullptr, &mx);
  for (int k = 1; k <= static_cast<int>(mx); ++k) {
    const double v = iou(labels == k, truth == id);
    if (v > best) {
      best = v;
      if (which) *which = k;
    }
  }
  return best;
}

int n_labels(const cv::Mat& labels) {
  double mx;
  cv::minMaxLoc(labels, nullptr, &mx);
  return static_cast<int>(mx);
}

const std::vector<SceneCylinder> kTwoApart = {{150, 100, 320, 37.5, 0.0}, {330, 300, 540, 45.0, -5.0}};

// These objects cover 10 % of the view, so the paper's nearest 20 % would reach the soil bin (and
// give no seed at all); 6 % keeps only object pixels. The paper's figure assumes objects fill
// more of the container (the ROI).
// The paper's own pipeline: histogram seeds (4.3 (1)) and the dynamic watershed (4.3 (2)).
SegmentConfig paper_cfg() {
  SegmentConfig cfg;
  cfg.seed_rule = "nearest_fraction";
  cfg.method = "paper";
  return cfg;
}

SegmentConfig scene_cfg() {
  SegmentConfig cfg = paper_cfg();
  cfg.nearest_fraction = 0.06;
  return cfg;
}

}  // namespace

// ------------------------------------------------------------------ ROI
TEST(Roi, RectangleAndPolygonMasks) {
  const cv::Mat r = roi_mask(cv::Size(20, 10), Roi::from_rectangle(2, 3, 5, 4));
  EXPECT_EQ(cv::countNonZero(r), 20);
  EXPECT_EQ(r.at<uint8_t>(3, 2), 255);
  EXPECT_EQ(r.at<uint8_t>(6, 6), 255);
  EXPECT_EQ(r.at<uint8_t>(7, 6), 0);
  // Clipped at the border.
  EXPECT_EQ(cv::countNonZero(roi_mask(cv::Size(20, 10), Roi::from_rectangle(-5, -5, 10, 10))), 25);
  // Axis-aligned square polygon, boundary included: 11 x 11 pixels.
  const cv::Mat p = roi_mask(cv::Size(40, 40), Roi::from_polygon({{5, 5}, {15, 5}, {15, 15}, {5, 15}}));
  EXPECT_EQ(cv::countNonZero(p), 121);
  EXPECT_EQ(cv::countNonZero(roi_mask(cv::Size(4, 3), Roi())), 12);
}

TEST(Roi, BadRoisThrow) {
  EXPECT_THROW(Roi::from_rectangle(0, 0, 0, 5), InvalidInput);
  EXPECT_THROW(Roi::from_polygon({{0, 0}, {1, 1}}), InvalidInput);
  EXPECT_THROW(roi_mask(cv::Size(10, 10), Roi::from_rectangle(20, 20, 5, 5)), InvalidInput);
}

TEST(Roi, ExcludedContainerRimGivesNoSeed) {
  // A near container rim along the border would be the nearest thing in view.
  cv::Mat depth = render_cylinders(kTwoApart, nullptr);
  depth.rowRange(0, 20).setTo(500.0f);
  SegmentConfig cfg = scene_cfg();
  const cv::Mat with_rim = segment(depth, cfg);
  const cv::Mat inside = segment(depth, cfg, Roi::from_rectangle(0, 25, 640, 455));
  EXPECT_GT(cv::countNonZero(with_rim.rowRange(0, 20)), 0);
  EXPECT_EQ(cv::countNonZero(inside.rowRange(0, 25)), 0);
  EXPECT_EQ(n_labels(inside), 2);
}

// ------------------------------------------------------------------ seeds (paper 4.3 (1))
TEST(Seeds, ThresholdKeepsTheNearestFraction) {
  // depth = 600 + x mm: exactly one column per 1 mm bin.
  cv::Mat depth(50, 100, CV_32F);
  for (int y = 0; y < 50; ++y)
    for (int x = 0; x < 100; ++x) depth.at<float>(y, x) = 600.0f + x + 0.5f;
  SegmentConfig cfg = paper_cfg();
  const SeedResult s = find_seeds(depth, cfg);
  EXPECT_EQ(s.histogram.cols, 100);
  EXPECT_DOUBLE_EQ(s.histogram_origin_mm, 600.5);
  EXPECT_NEAR(s.threshold_mm, 620.5, 1e-9);  // 20 columns = 20 %
  EXPECT_NEAR(s.kept_fraction, 0.20, 1e-12);
  EXPECT_EQ(cv::countNonZero(s.binary), 20 * 50);
  EXPECT_EQ(cv::countNonZero(s.binary.colRange(0, 20)), 20 * 50);
  ASSERT_EQ(s.seeds.size(), 1u);  // one 1000 px component
  EXPECT_NEAR(s.centroids[0].x, 9.5, 1e-9);
  EXPECT_NEAR(s.centroids[0].y, 24.5, 1e-9);
}

TEST(Seeds, OneSeedPerCylinderOnItsAxis) {
  cv::Mat truth;
  const cv::Mat depth = render_cylinders(kTwoApart, &truth);
  const SeedResult s = find_seeds(depth, scene_cfg());
  ASSERT_EQ(s.seeds.size(), 2u);
  // By symmetry the near band of a horizontal cylinder is centred on its axis and mid-length.
  EXPECT_NEAR(s.centroids[0].y, 150.0, 0.5);
  EXPECT_NEAR(s.centroids[0].x, 210.0, 0.5);
  EXPECT_NEAR(s.centroids[1].y, 330.0, 0.5);
  EXPECT_NEAR(s.centroids[1].x, 420.0, 0.5);
  for (size_t k = 0; k < 2; ++k) EXPECT_EQ(truth.at<int32_t>(s.seeds[k]), static_cast<int>(k) + 1);
}

TEST(Seeds, OnlyComponentsLargerThanMinSeedArea) {
  cv::Mat depth(100, 100, CV_32F, cv::Scalar(700.0f));
  depth(cv::Rect(10, 10, 10, 15)).setTo(650.0f);  // 150 px: not "> 150"
  depth(cv::Rect(50, 50, 11, 15)).setTo(650.0f);  // 165 px
  depth.at<float>(90, 90) = 600.0f;                // single-pixel object
  SegmentConfig cfg = paper_cfg();
  cfg.nearest_fraction = 0.01;
  const SeedResult s = find_seeds(depth, cfg);
  ASSERT_EQ(s.seeds.size(), 1u);
  EXPECT_EQ(s.component_area_px[s.seed_component[0]], 165);
  EXPECT_TRUE(cv::Rect(50, 50, 11, 15).contains(s.seeds[0]));
}

TEST(Seeds, CentroidOffTheComponentIsMovedOntoIt) {
  cv::Mat depth(101, 101, CV_32F, cv::Scalar(700.0f));
  for (int y = 0; y < 101; ++y)
    for (int x = 0; x < 101; ++x) {
      const double r = std::hypot(x - 50.0, y - 50.0);
      if (r > 20 && r < 26) depth.at<float>(y, x) = 650.0f;  // ring: centroid in the hole
    }
  SegmentConfig cfg = paper_cfg();
  cfg.nearest_fraction = 0.05;
  const SeedResult s = find_seeds(depth, cfg);
  ASSERT_EQ(s.seeds.size(), 1u);
  EXPECT_NEAR(s.centroids[0].x, 50.0, 1e-6);
  EXPECT_EQ(depth.at<float>(s.seeds[0]), 650.0f);
  EXPECT_NEAR(std::hypot(s.seeds[0].x - 50.0, s.seeds[0].y - 50.0), 21.0, 1.0);
}

TEST(Seeds, DegenerateInputs) {
  const cv::Mat nan(30, 40, CV_32F, cv::Scalar(kNaN));
  const SeedResult a = find_seeds(nan, SegmentConfig());
  EXPECT_TRUE(a.seeds.empty());
  EXPECT_TRUE(std::isnan(a.threshold_mm));
  const SeedResult c = find_seeds(cv::Mat(30, 40, CV_32F, cv::Scalar(700.0f)), SegmentConfig());
  EXPECT_TRUE(c.seeds.empty());  // nothing is nearer than the rest
  EXPECT_THROW(find_seeds(cv::Mat(3, 3, CV_64F, cv::Scalar(1.0)), SegmentConfig()), InvalidInput);
}

TEST(Seeds, SeedPointsAreFindSeedsPoints) {
  // find_seed_points (segment()'s paper pipeline) guesses the threshold bin from every 8th row and
  // checks it: the same points as find_seeds on random scenes of blobs, rings and NaN holes, also
  // where the guess is wrong (every 8th row nearer than the rest) or the range is one bin.
  cv::RNG rng(11);
  int compared = 0, with_seeds = 0;
  for (int trial = 0; trial < 240; ++trial) {
    const int sizes[][2] = {{1, 1}, {2, 2}, {1, 9}, {9, 1}, {37, 53}, {120, 161}, {97, 250}, {240, 320}};
    const int rows = sizes[trial % 8][0], cols = sizes[trial % 8][1];
    cv::Mat depth(rows, cols, CV_32F);
    rng.fill(depth, cv::RNG::NORMAL, 700.0, rng.uniform(0.0, 3.0));
    const int blobs = rng.uniform(0, 6);
    for (int b = 0; b < blobs; ++b) {
      const double cy = rng.uniform(0.0, double(rows)), cx = rng.uniform(0.0, double(cols));
      const double r = rng.uniform(2.0, std::max(3.0, cols / 4.0)), hole = trial % 3 == 0 ? 0.6 * r : -1.0;
      const float top = static_cast<float>(rng.uniform(10.0, 60.0));
      for (int y = 0; y < rows; ++y)
        for (int x = 0; x < cols; ++x) {
          const double d = std::hypot(y - cy, x - cx);
          if (d < r && d > hole) depth.at<float>(y, x) -= top * static_cast<float>(std::sqrt(1.0 - d * d / (r * r)));
        }
    }
    if (trial % 4 == 1)  // every 8th row nearest: the sampled histogram guesses the wrong bin
      for (int y = 0; y < rows; y += 8) depth.row(y).setTo(600.0f + static_cast<float>(rng.uniform(0.0, 5.0)));
    if (trial % 5 == 2) depth.setTo(650.0f + static_cast<float>(rng.uniform(0.0, 0.5)));  // one bin
    const double holes = trial % 2 ? rng.uniform(0.0, 0.5) : 0.0;
    for (int y = 0; y < rows; ++y)
      for (int x = 0; x < cols; ++x)
        if (rng.uniform(0.0, 1.0) < holes) depth.at<float>(y, x) = kNaN;
    SegmentConfig cfg = paper_cfg();
    const double fractions[] = {0.02, 0.1, 0.2, 0.5, 1.0};
    const double steps[] = {1.0, 0.25, 3.0};
    cfg.nearest_fraction = fractions[trial % 5];
    cfg.level_step_mm = steps[trial % 3];
    cfg.connectivity = trial % 7 < 3 ? 4 : 8;
    cfg.min_seed_area_px = rows * cols > 100 ? 20 : 1;
    const SeedResult full = find_seeds(depth, cfg);
    const std::vector<cv::Point> points = find_seed_points(depth, cfg);
    ASSERT_EQ(points, full.seeds) << "trial " << trial;
    ++compared;
    with_seeds += !points.empty();
  }
  EXPECT_EQ(compared, 240);
  EXPECT_GT(with_seeds, 60);  // the comparison is not only of empty lists
  // The same exceptions.
  EXPECT_THROW(find_seed_points(cv::Mat(3, 3, CV_64F, cv::Scalar(1.0)), paper_cfg()), InvalidInput);
  EXPECT_THROW(find_seed_points(cv::Mat(3, 3, CV_32F, cv::Scalar(-1.0)), paper_cfg()), InvalidInput);
  SegmentConfig bad = paper_cfg();
  bad.nearest_fraction = 0.0;
  EXPECT_THROW(find_seed_points(cv::Mat(3, 3, CV_32F, cv::Scalar(700.0)), bad), InvalidInput);
  EXPECT_TRUE(find_seed_points(cv::Mat(30, 40, CV_32F, cv::Scalar(kNaN)), paper_cfg()).empty());
}

// ------------------------------------------------------------------ dynamic watershed (4.3 (2))
TEST(DynamicWatershed, IsolatedPartlyBuriedCylindersAreFound) {
  cv::Mat truth;
  const cv::Mat depth = render_cylinders(kTwoApart, &truth);
  const SegmentConfig cfg = scene_cfg();
  const SeedResult s = find_seeds(depth, cfg);
  const DynamicWatershedResult r = dynamic_watershed(depth, s.seeds, cfg);
  ASSERT_EQ(n_labels(r.labels), 2);
  for (int id = 1; id <= 2; ++id) EXPECT_GE(best_iou(r.labels, truth, id), 0.9) << "cylinder " << id;
  // The seed descends to the ridge (the nearest line of the cylinder), and the growth stops at
  // the step where the water reaches the soil (level 700 mm, the step of the soil's bin).
  for (int k = 0; k < 2; ++k) {
    EXPECT_TRUE(r.kept[k]);
    EXPECT_NEAR(r.minima[k].y, kTwoApart[k].y0_px, 1.0);
    EXPECT_GT(r.level_mm[k], kSoilMm - 3.0);
    EXPECT_LE(r.level_mm[k], kSoilMm + 1.0);
  }
}

TEST(DynamicWatershed, LabelsOnlyAreTheLabels) {
  // dynamic_watershed_labels (segment()'s paper pipeline) smooths the regions read from the
  // flood's padded state image (invalid pixels kBlocked there, 0 in the region image): the same
  // labels as dynamic_watershed on random blob scenes with NaN holes, regions that freeze (small
  // area steps) and give pixels back, regions that touch, both connectivities, with and without
  // smoothing. (It fails when the view onto the state is one pixel off.)
  cv::RNG rng(5);
  int frozen = 0, labelled = 0;
  for (int trial = 0; trial < 60; ++trial) {
    const int rows = 60 + rng.uniform(0, 120), cols = 60 + rng.uniform(0, 160);
    cv::Mat depth(rows, cols, CV_32F);
    rng.fill(depth, cv::RNG::NORMAL, 700.0, 1.0);
    for (int b = 0; b < 5; ++b) {
      const double cy = rng.uniform(0.0, double(rows)), cx = rng.uniform(0.0, double(cols));
      const double r = rng.uniform(6.0, 30.0);
      const float top = static_cast<float>(rng.uniform(15.0, 50.0));
      for (int y = 0; y < rows; ++y)
        for (int x = 0; x < cols; ++x) {
          const double d = std::hypot(y - cy, x - cx);
          if (d < r) depth.at<float>(y, x) -= top * static_cast<float>(std::sqrt(1.0 - d * d / (r * r)));
        }
    }
    for (int y = 0; y < rows; ++y)
      for (int x = 0; x < cols; ++x)
        if (rng.uniform(0.0, 1.0) < 0.05) depth.at<float>(y, x) = kNaN;
    SegmentConfig cfg = paper_cfg();
    cfg.nearest_fraction = 0.15;
    cfg.min_seed_area_px = 10;
    cfg.connectivity = trial % 2 ? 8 : 4;
    cfg.smoothing_radius_px = trial % 3;
    cfg.max_area_step_px = trial % 4 == 0 ? 40 : 300;
    cfg.min_region_area_px = 20;
    const std::vector<cv::Point> seeds = find_seeds(depth, cfg).seeds;
    const DynamicWatershedResult full = dynamic_watershed(depth, seeds, cfg);
    const cv::Mat labels = dynamic_watershed_labels(depth, seeds, cfg);
    ASSERT_EQ(labels.size(), full.labels.size());
    ASSERT_EQ(cv::countNonZero(labels != full.labels), 0) << "trial " << trial;
    for (double l : full.level_mm) frozen += std::isfinite(l);
    labelled += cv::countNonZero(labels) > 0;
  }
  EXPECT_GT(frozen, 30);    // regions that gave pixels back
  EXPECT_GT(labelled, 40);  // and images with labels
}

TEST(DynamicWatershed, LiteralAreaRuleStopsAtTheTopOfALongShell) {
  // A 300 mm shell lying at 700 mm: its top band widens by 2 x 220 px x (dw/dh) per 1 mm level,
  // over 1300 px in the first millimetres, so the literal rule stops there; waiting until the
  // water is 3 mm below the ridge (min_growth_mm; the default 5 mm also allows for noise) lets it
  // reach the soil.
  cv::Mat truth;
  const cv::Mat depth = render_cylinders(kTwoApart, &truth);
  SegmentConfig cfg = scene_cfg();
  const SeedResult s = find_seeds(depth, cfg);
  cfg.min_growth_mm = 0.0;
  const DynamicWatershedResult literal = dynamic_watershed(depth, s.seeds, cfg);
  EXPECT_LT(best_iou(literal.labels, truth, 1), 0.5);
  EXPECT_LT(literal.level_mm[0], kSoilMm - 30.0);
  cfg.min_growth_mm = 3.0;
  EXPECT_GE(best_iou(dynamic_watershed(depth, s.seeds, cfg).labels, truth, 1), 0.9);
  // Whatever the ridge's offset to the level grid (set by the other shell's top, the nearest
  // depth): the first band may be a sliver and the next step ~2800 px.
  for (double wait_mm : {3.0, SegmentConfig().min_growth_mm})
    for (double shift : {0.0, 0.25, 0.5, 0.75}) {
      cfg.min_growth_mm = wait_mm;
      std::vector<SceneCylinder> cyl = kTwoApart;
      cyl[1].centre_height_mm -= shift;
      cv::Mat t;
      const cv::Mat d = render_cylinders(cyl, &t);
      const cv::Mat labels = dynamic_watershed(d, find_seeds(d, cfg).seeds, cfg).labels;
      for (int id = 1; id <= 2; ++id)
        EXPECT_GE(best_iou(labels, t, id), 0.9) << "wait " << wait_mm << " shift " << shift << " id " << id;
    }
}

TEST(DynamicWatershed, FloodAndComponentTreeAgreeOnIsolatedObjects) {
  const cv::Mat depth = render_cylinders(kTwoApart, nullptr);
  for (int conn : {4, 8}) {
    SegmentConfig cfg = scene_cfg();
    cfg.connectivity = conn;
    const SeedResult s = find_seeds(depth, cfg);
    const DynamicWatershedResult a = dynamic_watershed(depth, s.seeds, cfg);
    const DynamicWatershedResult b = dynamic_watershed_tree(depth, s.seeds, cfg);
    EXPECT_EQ(cv::countNonZero(a.grown != b.grown), 0) << "connectivity " << conn;
    EXPECT_EQ(a.grown_area_px, b.grown_area_px);
    EXPECT_EQ(a.level_mm, b.level_mm);
  }
}

TEST(DynamicWatershed, AreaStepRuleOnATerracedPyramid) {
  // Square terraces 10 px wide, 1 mm apart: each level adds a ring of known area, (20 + 20 i)^2 -
  // (20 i)^2 around a 20 x 20 top; the rule stops before the first ring of >= max_area_step_px.
  cv::Mat depth(200, 200, CV_32F, cv::Scalar(0));
  for (int y = 0; y < 200; ++y)
    for (int x = 0; x < 200; ++x) {
      const int ring = std::max(std::abs(2 * x - 199), std::abs(2 * y - 199)) / 20;  // 0..9
      depth.at<float>(y, x) = 600.0f + ring + 0.5f;
    }
  SegmentConfig cfg;
  cfg.smoothing_radius_px = 0;
  cfg.min_region_area_px = 1;
  cfg.max_area_step_px = 2500;  // rings add 1200, 2000, 2800, ...: stops before the third
  cfg.min_growth_mm = 0.0;  // the literal rule
  for (bool tree : {false, true}) {
    const auto r = tree ? dynamic_watershed_tree(depth, {{100, 100}}, cfg) : dynamic_watershed(depth, {{100, 100}}, cfg);
    EXPECT_EQ(r.grown_area_px[0], 60 * 60) << (tree ? "tree" : "flood");
    EXPECT_EQ(cv::countNonZero(r.labels), 60 * 60);
    EXPECT_NEAR(r.level_mm[0], 603.0, 1e-4);  // the refused step: the grid level (1 mm) of the third ring
  }
}

TEST(DynamicWatershed, TouchingCylindersAreSeparated) {
  // Axes 60 mm apart with R = 37.5 mm, 15 mm above the soil: the surfaces meet in a valley
  // 37.5 mm above the soil, so the two regions meet long before the water reaches the soil.
  const double dy_px = 60.0 / kPxMm;
  const std::vector<SceneCylinder> touching = {{240 - dy_px / 2, 150, 450, 37.5, 15.0},
                                          {240 + dy_px / 2, 180, 480, 37.5, 15.0}};
  cv::Mat truth;
  const cv::Mat depth = render_cylinders(touching, &truth);
  const SegmentConfig cfg = scene_cfg();
  const SeedResult s = find_seeds(depth, cfg);
  ASSERT_EQ(s.seeds.size(), 2u);
  const DynamicWatershedResult r = dynamic_watershed(depth, s.seeds, cfg);
  int la = 0, lb = 0;
  EXPECT_GE(best_iou(r.labels, truth, 1, &la), 0.9);
  EXPECT_GE(best_iou(r.labels, truth, 2, &lb), 0.9);
  EXPECT_NE(la, lb);
  // The component tree stops both regions one level before the valley (37.5 mm above the soil).
  const DynamicWatershedResult t = dynamic_watershed_tree(depth, s.seeds, cfg);
  for (int k = 0; k < 2; ++k) EXPECT_LE(t.level_mm[k], kSoilMm - 37.5 + 1.0);
  EXPECT_LT(best_iou(t.labels, truth, 1), 0.9);
}

TEST(DynamicWatershed, BorderTouchingObjectAndNanHoles) {
  std::vector<SceneCylinder> cyl = {{240, -50, 200, 37.5, 5.0}};  // cut by the left border
  cv::Mat truth;
  cv::Mat depth = render_cylinders(cyl, &truth);
  depth(cv::Rect(60, 230, 12, 8)).setTo(kNaN);  // a hole of missing depth inside the object
  depth(cv::Rect(400, 100, 30, 30)).setTo(kNaN);  // and one in the soil
  SegmentConfig cfg = scene_cfg();
  cfg.nearest_fraction = 0.03;  // one object, 4.5 % of the view
  const cv::Mat labels = segment(depth, cfg);
  ASSERT_EQ(n_labels(labels), 1);
  cv::Mat visible = (truth == 1);
  visible.setTo(0, depth != depth);
  EXPECT_GE(iou(labels == 1, visible), 0.9);
  EXPECT_EQ(cv::countNonZero(labels(cv::Rect(60, 230, 12, 8))), 0);  // NaN never labelled
  EXPECT_GT(cv::countNonZero(labels.col(0)), 0);
}

TEST(DynamicWatershed, DegenerateInputs) {
  const SegmentConfig cfg;
  const cv::Mat nan(40, 50, CV_32F, cv::Scalar(kNaN));
  EXPECT_EQ(cv::countNonZero(segment(nan, cfg)), 0);
  EXPECT_EQ(cv::countNonZero(dynamic_watershed(nan, {}, cfg).labels), 0);
  EXPECT_EQ(cv::countNonZero(segment(cv::Mat(40, 50, CV_32F, cv::Scalar(700.0f)), cfg)), 0);
  // Single-pixel objects: below every area limit.
  cv::Mat dots(60, 60, CV_32F, cv::Scalar(700.0f));
  for (int i = 5; i < 60; i += 10) dots.at<float>(i, i) = 650.0f;
  EXPECT_EQ(cv::countNonZero(segment(dots, cfg)), 0);
  // A seed on NaN or outside the image is an input error, not a crash.
  cv::Mat d(20, 20, CV_32F, cv::Scalar(700.0f));
  d.at<float>(5, 5) = kNaN;
  EXPECT_THROW(dynamic_watershed(d, {{5, 5}}, cfg), InvalidInput);
  EXPECT_THROW(dynamic_watershed(d, {{25, 5}}, cfg), InvalidInput);
  EXPECT_THROW(dynamic_watershed_tree(d, {{-1, 0}}, cfg), InvalidInput);
  SegmentConfig tiny;
  tiny.level_step_mm = 1e-9;
  d.at<float>(5, 5) = 100.0f;
  EXPECT_THROW(dynamic_watershed(d, {{5, 5}}, tiny), InvalidInput);       // the flood would span 6e11 levels
  EXPECT_THROW(dynamic_watershed_tree(d, {{5, 5}}, tiny), InvalidInput);
  // Duplicated seeds on one object give one region.
  const cv::Mat depth = render_cylinders(kTwoApart, nullptr);
  const auto r = dynamic_watershed(depth, {{210, 150}, {211, 150}, {420, 330}}, cfg);
  EXPECT_EQ(n_labels(r.labels), 2);
  EXPECT_EQ(std::count(r.kept.begin(), r.kept.end(), true), 2);
}

// ------------------------------------------------------------------ segment()
TEST(Segment, PaperAndMarkersFindIsolatedCylinders) {
  cv::Mat truth;
  const cv::Mat depth = render_cylinders(kTwoApart, &truth);
  for (const char* method : {"paper", "markers"}) {
    SegmentConfig cfg = scene_cfg();
    cfg.method = method;
    const cv::Mat labels = segment(depth, cfg);
    EXPECT_EQ(labels.type(), CV_32S);
    EXPECT_EQ(n_labels(labels), 2) << method;
    for (int id = 1; id <= 2; ++id) EXPECT_GE(best_iou(labels, truth, id), 0.9) << method << " " << id;
  }
}

TEST(Segment, DefaultSoilHeightRuleFindsCylindersOnATiltedSoil) {
  cv::Mat truth;
  cv::Mat depth = render_cylinders(kTwoApart, &truth);
  // Tilt the scene: add a plane in 1/z to every pixel (1/z affine in (u, v) is a plane).
  for (int y = 0; y < depth.rows; ++y)
    for (int x = 0; x < depth.cols; ++x) {
      float& z = depth.at<float>(y, x);
      z = static_cast<float>(1.0 / (1.0 / z + 2e-7 * (x - 320) - 1e-7 * (y - 240)));
    }
  const SegmentConfig dflt;
  EXPECT_EQ(dflt.seed_rule, "soil_height");
  const SeedResult s = find_seeds(depth, dflt);
  EXPECT_LT(s.soil_sigma_mm, 0.05);
  EXPECT_EQ(s.seeds.size(), 2u);
  cv::Mat soil_h;
  s.height_mm.copyTo(soil_h, truth == 0);
  double lo = 0, hi = 0;
  cv::minMaxLoc(soil_h, &lo, &hi, nullptr, nullptr, truth == 0);
  EXPECT_LT(std::max(std::abs(lo), std::abs(hi)), 0.1);
  for (const char* method : {"markers", "paper"}) {
    SegmentConfig cfg;
    cfg.method = method;
    const cv::Mat labels = segment(depth, cfg);
    EXPECT_EQ(n_labels(labels), 2) << method;
    for (int id = 1; id <= 2; ++id) EXPECT_GE(best_iou(labels, truth, id), 0.9) << method << " " << id;
  }
}

TEST(Segment, BadInputThrowsTyped) {
  cv::Mat depth(10, 10, CV_32F, cv::Scalar(700.0f));
  SegmentConfig cfg;
  cfg.method = "magic";
  EXPECT_THROW(segment(depth, cfg), InvalidInput);
  cfg.method = "markers";
  cfg.seed_rule = "nearest";
  EXPECT_THROW(segment(depth, cfg), InvalidInput);
  cfg.seed_rule = "soil_height";
  cfg.min_seed_height_mm = 0.0;
  EXPECT_THROW(segment(depth, cfg), InvalidInput);
  // The soil-height fields: each bad value alone is a typed error.
  const auto bad = [&](auto set) {
    SegmentConfig c;
    set(c);
    EXPECT_THROW(segment(depth, c), InvalidInput);
  };
  bad([](SegmentConfig& c) { c.soil_window_px = -1; });
  bad([](SegmentConfig& c) { c.soil_window_mm = -1.0; });
  bad([](SegmentConfig& c) { c.soil_window_mm = std::numeric_limits<double>::infinity(); });
  EXPECT_THROW(segment(depth, SegmentConfig(), Roi(), -513.5), InvalidInput);
  EXPECT_THROW(segment(depth, SegmentConfig(), Roi(), std::numeric_limits<double>::quiet_NaN()), InvalidInput);
  bad([](SegmentConfig& c) { c.background_height_mm = std::numeric_limits<double>::quiet_NaN(); });
  bad([](SegmentConfig& c) { c.min_object_height_mm = std::numeric_limits<double>::infinity(); });
  bad([](SegmentConfig& c) { c.jump_mm = -1.0; });
  bad([](SegmentConfig& c) { c.fill_invalid_px = -1; });
  bad([](SegmentConfig& c) { c.border_band_px = -1; });
  depth.at<float>(2, 2) = std::numeric_limits<float>::infinity();
  EXPECT_THROW(segment(depth, SegmentConfig()), InvalidInput);
  EXPECT_THROW(segment(cv::Mat(), SegmentConfig()), InvalidInput);
}

// ------------------------------------------------------------------ Vincent-Soille watershed
TEST(Watershed, PlateauIsSplitByDistance) {
  const cv::Mat img(1, 9, CV_8U, cv::Scalar(3));
  cv::Mat markers(1, 9, CV_32S, cv::Scalar(0));
  markers.at<int32_t>(0, 0) = 1;
  markers.at<int32_t>(0, 8) = 2;
  const cv::Mat l = watershed(img, markers);
  for (int x = 0; x < 9; ++x) EXPECT_EQ(l.at<int32_t>(0, x), x < 4 ? 1 : (x > 4 ? 2 : l.at<int32_t>(0, 4)));
  const cv::Mat w = watershed(img, markers, cv::Mat(), 1, true);
  EXPECT_EQ(w.at<int32_t>(0, 4), 0);  // the middle pixel is the line
  EXPECT_EQ(cv::countNonZero(w == 0), 1);
}

TEST(Watershed, BasinsOfTwoMinimaAndMask) {
  // V-shaped profile along x: minima at x = 2 and x = 12, ridge at x = 7.
  cv::Mat img(5, 15, CV_32F);
  for (int y = 0; y < 5; ++y)
    for (int x = 0; x < 15; ++x) img.at<float>(y, x) = static_cast<float>(std::min(std::abs(x - 2), std::abs(x - 12)));
  const cv::Mat mk = regional_minima_markers(img);
  EXPECT_EQ(n_labels(mk), 2);
  const cv::Mat l = watershed(img);
  EXPECT_EQ(cv::countNonZero(l.colRange(0, 7) == 1), 35);
  EXPECT_EQ(cv::countNonZero(l.colRange(8, 15) == 2), 35);
  cv::Mat mask(5, 15, CV_8U, cv::Scalar(1));
  mask.col(10).setTo(0);
  const cv::Mat lm = watershed(img, cv::Mat(), mask);
  EXPECT_EQ(cv::countNonZero(lm.col(10)), 0);
  EXPECT_EQ(cv::countNonZero(watershed(cv::Mat(4, 4, CV_8U, cv::Scalar(7)))), 0);  // constant: no minima
}

TEST(Watershed, BadInputThrowsTyped) {
  const cv::Mat img(4, 4, CV_32F, cv::Scalar(1));
  EXPECT_THROW(watershed(img, cv::Mat(), cv::Mat(), 3), InvalidInput);
  EXPECT_THROW(watershed(img, cv::Mat(3, 4, CV_32S, cv::Scalar(0))), InvalidInput);
  EXPECT_THROW(watershed(img, cv::Mat(4, 4, CV_16U, cv::Scalar(0))), InvalidInput);
  cv::Mat bad = img.clone();
  bad.at<float>(1, 1) = kNaN;
  EXPECT_THROW(watershed(bad), InvalidInput);
  cv::Mat mask(4, 4, CV_8U, cv::Scalar(1));
  mask.at<uint8_t>(1, 1) = 0;
  cv::Mat mk(4, 4, CV_32S, cv::Scalar(0));
  mk.at<int32_t>(0, 0) = 1;
  EXPECT_NO_THROW(watershed(bad, mk, mask));  // NaN outside the mask is fine
}

// flood_levels (the markers method's bucket queue) against watershed (itself checked against
// scikit-image pixel for pixel): random integer reliefs with plateaus, single-pixel markers at
// distinct levels (so that no marker tie is involved), NaN holes; 4- and 8-neighbourhood.
TEST(Watershed, BucketFloodEqualsHeapFloodOnQuantisedReliefs) {
  cv::RNG rng(17);
  for (int t = 0; t < 60; ++t) {
    const int rows = 5 + rng.uniform(0, 40), cols = 5 + rng.uniform(0, 40);
    const int levels = 2 + rng.uniform(0, 12);
    cv::Mat relief(rows, cols, CV_32F);
    for (int y = 0; y < rows; ++y)
      for (int x = 0; x < cols; ++x) relief.at<float>(y, x) = static_cast<float>(rng.uniform(0, levels));
    cv::Mat mask(rows, cols, CV_8U, cv::Scalar(1));
    for (int k = 0; k < rows * cols / 10; ++k) {
      const int y = rng.uniform(0, rows), x = rng.uniform(0, cols);
      relief.at<float>(y, x) = std::numeric_limits<float>::quiet_NaN();
      mask.at<uint8_t>(y, x) = 0;
    }
    cv::Mat markers(rows, cols, CV_32S, cv::Scalar(0));
    std::vector<int> used(levels + 1, 0);
    int label = 0;
    for (int k = 0; k < 6; ++k) {
      const int y = rng.uniform(0, rows), x = rng.uniform(0, cols);
      const float v = relief.at<float>(y, x);
      if (!(v == v) || used[static_cast<int>(v)] || markers.at<int32_t>(y, x)) continue;
      used[static_cast<int>(v)] = 1;
      markers.at<int32_t>(y, x) = ++label;
    }
    for (int conn : {4, 8}) {
      const cv::Mat bucket = flood_levels(relief, markers, 1.0, conn);
      cv::Mat filled = relief.clone();
      filled.setTo(0.0f, mask == 0);
      const cv::Mat heap = watershed(filled, markers, mask, conn == 8 ? 2 : 1, false);
      EXPECT_EQ(cv::countNonZero(bucket != heap), 0) << "trial " << t << " connectivity " << conn;
    }
  }
  EXPECT_THROW(flood_levels(cv::Mat(3, 3, CV_64F, cv::Scalar(0)), cv::Mat(3, 3, CV_32S, cv::Scalar(0)), 1.0, 4),
               InvalidInput);
  EXPECT_THROW(flood_levels(cv::Mat(3, 3, CV_32F, cv::Scalar(0)), cv::Mat(3, 3, CV_32S, cv::Scalar(0)), 0.0, 4),
               InvalidInput);
}

// A 240 x 320 height image: a broad mound (Gaussian, sigma 90 px, 12 mm, centred) with a block
// (30 mm) on it; truth = the block's pixels.
static cv::Mat mound_with_block(const cv::Rect& block, cv::Mat& truth) {
  const int rows = 240, cols = 320;
  cv::Mat h(rows, cols, CV_32F);
  truth = cv::Mat(rows, cols, CV_8U, cv::Scalar(0));
  for (int y = 0; y < rows; ++y)
    for (int x = 0; x < cols; ++x) {
      const double r2 = (x - 160.0) * (x - 160.0) + (y - 120.0) * (y - 120.0);
      h.at<float>(y, x) = static_cast<float>(12.0 * std::exp(-r2 / (2 * 90.0 * 90.0)));
    }
  h(block) += 30.0;
  truth(block).setTo(255);
  return h;
}

// follow_local_soil against the construction: a broad mound (Gaussian, sigma 90 px, 12 mm) is
// soil and goes, a 40 x 60 px block (30 mm) on it is an object and stays.
TEST(Segment, LocalSoilFollowsAMoundAndKeepsAnObject) {
  cv::Mat truth;
  cv::Mat h = mound_with_block(cv::Rect(140, 100, 60, 40), truth);
  h.at<float>(5, 5) = std::numeric_limits<float>::quiet_NaN();
  cv::Mat local = h.clone();
  follow_local_soil(local, 100);
  EXPECT_TRUE(std::isnan(local.at<float>(5, 5)));
  local.at<float>(5, 5) = 0.0f;
  double lo = 0, hi = 0;
  cv::minMaxLoc(local, &lo, &hi, nullptr, nullptr, truth == 0);
  EXPECT_LT(std::max(std::abs(lo), std::abs(hi)), 2.0);  // the mound is soil (it was up to 12 mm)
  cv::minMaxLoc(local, &lo, &hi, nullptr, nullptr, truth);
  EXPECT_GT(lo, 25.0);  // the block stands out of the local soil
  EXPECT_LT(hi, 35.0);
}

// The same mound and block beside a 130 x 130 px unmeasured corner (a stereo range's corner that
// neither pair sees): wider than the window, so some discs there hold no soil. The local soil
// must still follow the mound everywhere else (it used to be skipped for the whole image then).
TEST(Segment, LocalSoilFollowsTheMoundBesideALargeUnmeasuredCorner) {
  cv::Mat truth;
  cv::Mat h = mound_with_block(cv::Rect(170, 130, 60, 40), truth);
  const cv::Rect corner(0, 0, 130, 130);
  h(corner).setTo(std::numeric_limits<float>::quiet_NaN());
  cv::Mat local = h.clone();
  follow_local_soil(local, 100);
  cv::Mat soil = truth == 0;
  soil(corner).setTo(0);
  EXPECT_EQ(cv::countNonZero(local(corner) == local(corner)), 0);  // NaN stays NaN
  double lo = 0, hi = 0;
  cv::minMaxLoc(local, &lo, &hi, nullptr, nullptr, soil);
  EXPECT_LT(std::max(std::abs(lo), std::abs(hi)), 2.0);  // the mound is soil (it was up to 12 mm)
  cv::minMaxLoc(local, &lo, &hi, nullptr, nullptr, truth);
  EXPECT_GT(lo, 25.0);
  EXPECT_LT(hi, 35.0);
}

// At the image border, below an 8-row unmeasured margin (a stereo range's): a container wall
// running along the whole top border (a 24 px ramp to 150 mm) is soil, but a shell crossing the
// bottom border at 30 deg (a 70 px wide, 80 mm high strip) is not: it keeps its height right
// up to the border (paper scene 16 image 0 lost 85 mm of such a shell to the soil). Without the
// border lines' opening (or with a window shorter than the 140 px the shell covers of the
// border line) the shell's end fails.
TEST(Segment, LocalSoilKeepsAShellCrossingTheBorderButNotAWall) {
  const int rows = 480, cols = 640;  // the full size: the border lines are opened over a quarter
  cv::Mat h(rows, cols, CV_32F, cv::Scalar(0.0f)), strip(rows, cols, CV_8U, cv::Scalar(0));
  for (int y = 0; y < rows; ++y)
    for (int x = 0; x < cols; ++x) {
      if (y < 32) h.at<float>(y, x) = static_cast<float>(150.0 * (32 - y) / 24.0 > 150.0 ? 150.0 : 150.0 * (32 - y) / 24.0);
      // the line through (60, 140) at 30 deg to the bottom border: 140 px of the border line
      const double d = std::abs(0.5 * (x - 60.0) - 0.8660254 * (y - 140.0));
      if (y > 140 && d < 35.0) {
        h.at<float>(y, x) = 80.0f;
        strip.at<uint8_t>(y, x) = 255;
      }
    }
  h.rowRange(0, 8).setTo(std::numeric_limits<float>::quiet_NaN());
  cv::Mat local = h.clone();
  follow_local_soil(local, 100);
  double lo = 0, hi = 0;
  cv::Mat near_border = strip.clone();
  near_border.rowRange(0, rows - 30).setTo(0);
  ASSERT_GT(cv::countNonZero(near_border), 500);
  cv::minMaxLoc(local, &lo, &hi, nullptr, nullptr, near_border);
  EXPECT_GT(lo, 60.0);  // the shell's end at the border stands out
  // The wall is soil: nowhere does it stand out by more than what 4 px cells resolve of a
  // 6 mm/px ramp (away from the side borders, where this wall, unlike a container's, has no
  // side walls to continue; at its foot the estimate overshoots, which leaves heights < 0).
  for (int y = 8; y < 32; ++y)
    for (int x = 100; x <= 540; ++x)
      ASSERT_LT(local.at<float>(y, x), 0.3 * h.at<float>(y, x) + 5.0) << y << " " << x;
}

// disc_morphology against OpenCV's erode / dilate (the oracle) with the border replicated: random
// images with plateaus, ellipses, rectangles and crosses of several sizes, images smaller than
// the element included.
TEST(Segment, DiscMorphologyEqualsOpenCV) {
  cv::RNG rng(7);
  for (int t = 0; t < 60; ++t) {
    const int rows = rng.uniform(1, 70), cols = rng.uniform(1, 90), r = rng.uniform(0, 14);
    const int shape = t % 3 == 0 ? cv::MORPH_ELLIPSE : t % 3 == 1 ? cv::MORPH_RECT : cv::MORPH_CROSS;
    const cv::Mat k = cv::getStructuringElement(shape, cv::Size(2 * r + 1, 2 * r + 1));
    cv::Mat img(rows, cols, CV_32F);
    rng.fill(img, cv::RNG::UNIFORM, -50.0, 50.0);
    if (t % 2) img.setTo(3.0f, img > 20.0f);  // plateaus
    for (const bool erode : {true, false}) {
      cv::Mat want, got;
      if (erode) cv::erode(img, want, k, cv::Point(-1, -1), 1, cv::BORDER_REPLICATE);
      else cv::dilate(img, want, k, cv::Point(-1, -1), 1, cv::BORDER_REPLICATE);
      disc_morphology(img, got, k, erode);
      ASSERT_EQ(got.size(), want.size());
      EXPECT_EQ(cv::norm(got, want, cv::NORM_INF), 0.0) << "trial " << t << " r " << r << " erode " << erode;
    }
  }
}

// smooth_and_filter_regions (bit rows, run labelling) against the same steps done with OpenCV (the
// oracle: per region the box padded by 2 r + 1, cv::morphologyEx open then close with the
// MORPH_ELLIPSE disc, the closing's new pixels kept only where free and valid, then
// cv::connectedComponents on the box and the area filter, labels numbered by region, then in
// OpenCV's label order). Random region images: blobs, speckle, one-pixel lines and bridges, boxes
// wider than 64 px and at the image border, invalid pixels; radii 0-4, 4- and 8-connectivity.
cv::Mat smooth_and_filter_opencv(const cv::Mat& regions, const cv::Mat& valid, const SegmentConfig& cfg) {
  const int rad = cfg.smoothing_radius_px, pad = 2 * rad + 1;
  const cv::Mat disc = cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(2 * rad + 1, 2 * rad + 1));
  double kmax = 0;
  cv::minMaxLoc(regions, nullptr, &kmax);
  cv::Mat out(regions.size(), CV_32S, cv::Scalar(0));
  int32_t next = 0;
  for (int k = 1; k <= static_cast<int>(kmax); ++k) {
    const cv::Mat mk = regions == k;
    if (cv::countNonZero(mk) == 0) continue;
    cv::Rect box = cv::boundingRect(mk);
    if (rad > 0)
      box = cv::Rect(box.x - pad, box.y - pad, box.width + 2 * pad, box.height + 2 * pad) &
            cv::Rect(0, 0, regions.cols, regions.rows);
    cv::Mat m = regions(box) == k;
    if (rad > 0) {
      cv::morphologyEx(m, m, cv::MORPH_OPEN, disc);
      cv::morphologyEx(m, m, cv::MORPH_CLOSE, disc);
      for (int y = 0; y < box.height; ++y)
        for (int x = 0; x < box.width; ++x) {
          const cv::Point p(box.x + x, box.y + y);
          if (!m.at<uint8_t>(y, x) || regions.at<int32_t>(p) == k) continue;
          if (!(regions.at<int32_t>(p) <= 0 && out.at<int32_t>(p) == 0 && valid.at<uint8_t>(p))) m.at<uint8_t>(y, x) = 0;
        }
    }
    cv::Mat cc;
    const int nc = cv::connectedComponents(m, cc, cfg.connectivity, CV_32S);
    std::vector<int> area(nc, 0), to(nc, 0);
    for (int y = 0; y < cc.rows; ++y)
      for (int x = 0; x < cc.cols; ++x) ++area[cc.at<int32_t>(y, x)];
    for (int c = 1; c < nc; ++c)
      if (area[c] >= cfg.min_region_area_px) to[c] = ++next;
    for (int y = 0; y < cc.rows; ++y)
      for (int x = 0; x < cc.cols; ++x)
        if (to[cc.at<int32_t>(y, x)]) out.at<int32_t>(box.y + y, box.x + x) = to[cc.at<int32_t>(y, x)];
  }
  return out;
}

TEST(DynamicWatershed, SmoothAndFilterEqualsOpenCV) {
  cv::RNG rng(11);
  int pieces = 0;
  for (int t = 0; t < 240; ++t) {
    const int rows = rng.uniform(1, 150), cols = rng.uniform(1, 210);
    cv::Mat regions(rows, cols, CV_32S, cv::Scalar(0));
    const int k = rng.uniform(1, 6);
    for (int i = 0; i < 3 * k; ++i) {
      const int label = rng.uniform(-1, k + 1);  // -1: another background value
      const cv::Point c(rng.uniform(0, cols), rng.uniform(0, rows));
      switch (rng.uniform(0, 4)) {
        case 0: cv::circle(regions, c, rng.uniform(1, 40), cv::Scalar(label), -1); break;
        case 1: cv::rectangle(regions, c, c + cv::Point(rng.uniform(1, 100), rng.uniform(1, 30)), cv::Scalar(label), -1); break;
        case 2: cv::line(regions, c, cv::Point(rng.uniform(0, cols), rng.uniform(0, rows)), cv::Scalar(label), 1); break;
        default: {  // speckle
          cv::Mat noise(rows, cols, CV_8U);
          rng.fill(noise, cv::RNG::UNIFORM, 0, 100);
          regions.setTo(label, noise < 8);
        }
      }
    }
    cv::Mat noise(rows, cols, CV_8U), valid;
    rng.fill(noise, cv::RNG::UNIFORM, 0, 100);
    valid = noise >= (t % 3 == 0 ? 0 : 10);
    SegmentConfig cfg;
    cfg.smoothing_radius_px = t % 5;
    cfg.connectivity = t % 2 ? 8 : 4;
    cfg.min_region_area_px = rng.uniform(1, 40);
    const cv::Mat want = smooth_and_filter_opencv(regions, valid, cfg);
    const cv::Mat got = smooth_and_filter_regions(regions, valid, cfg);
    double kmax = 0;
    cv::minMaxLoc(want, nullptr, &kmax);
    pieces += static_cast<int>(kmax);
    ASSERT_EQ(cv::countNonZero(got != want), 0) << "trial " << t << " " << rows << " x " << cols << " r "
                                                << cfg.smoothing_radius_px << " connectivity " << cfg.connectivity;
  }
  EXPECT_GT(pieces, 500);  // the trials do label many pieces
}

// is_elongated on closed-form second moments: a uniform w x h rectangle has w^2/12 and h^2/12.
TEST(Segment, IsElongatedClosedForms) {
  auto rect = [](double w, double h, double angle) {
    const double a = w * w / 12.0, b = h * h / 12.0, c = std::cos(angle), s = std::sin(angle);
    return std::array<double, 3>{a * c * c + b * s * s, (a - b) * c * s, a * s * s + b * c * c};
  };
  for (double ang : {0.0, 0.4, 1.2, 2.5}) {
    auto m = rect(250.0, 57.0, ang);  // a 70 %-buried 75 mm shell's strip
    EXPECT_TRUE(excavision::is_elongated(m[0], m[1], m[2], 100.0)) << ang;
    m = rect(36.0, 36.0, ang);  // the largest clod
    EXPECT_FALSE(excavision::is_elongated(m[0], m[1], m[2], 10.0)) << ang;
    m = rect(90.0, 20.0, ang);  // long enough in aspect, too short
    EXPECT_FALSE(excavision::is_elongated(m[0], m[1], m[2], 100.0)) << ang;
    m = rect(240.0, 100.0, ang);  // aspect 2.4 < 2.5
    EXPECT_FALSE(excavision::is_elongated(m[0], m[1], m[2], 100.0)) << ang;
    m = rect(260.0, 100.0, ang);  // aspect 2.6
    EXPECT_TRUE(excavision::is_elongated(m[0], m[1], m[2], 100.0)) << ang;
  }
  EXPECT_FALSE(excavision::is_elongated(0, 0, 0, 1.0));
}

// merge_enclosed on rectangles in a 200 x 300 background: a 30 x 60 label beside a 100 x 60 one
// along its 60 px side shares 60 pairs, a third of its own boundary (180) but under a fifth of the
// other's (320), and is not a fragment (1,800 > 6,000 / 5): two objects, kept apart (the rule of
// stop 6 merged them: stacked shells on a stereo range). A 40 x 60 label beside a 60 x 60 one (a
// quarter of both boundaries: a cup's inside behind its rim) and a 10 x 60 fragment beside a
// 100 x 60 label (a soil strip along a shell) are merged; labels renumbered in order.
TEST(Segment, MergeEnclosedNeedsAQuarterOfBothBoundariesUnlessAFragment) {
  auto two = [](int wa, int wb) {
    cv::Mat l(200, 300, CV_32S, cv::Scalar(0));
    l(cv::Rect(50, 70, wa, 60)).setTo(1);
    l(cv::Rect(50 + wa, 70, wb, 60)).setTo(2);
    return l;
  };
  cv::Mat stacked = two(30, 100);
  detail::merge_enclosed(stacked);
  EXPECT_EQ(cv::countNonZero(stacked == 1), 30 * 60);
  EXPECT_EQ(cv::countNonZero(stacked == 2), 100 * 60);
  cv::Mat cup = two(40, 60);
  detail::merge_enclosed(cup);
  EXPECT_EQ(cv::countNonZero(cup == 1), 100 * 60);
  EXPECT_EQ(cv::countNonZero(cup == 2), 0);
  cv::Mat strip = two(10, 100);
  detail::merge_enclosed(strip);
  EXPECT_EQ(cv::countNonZero(strip == 1), 110 * 60);
  // A third label apart from both keeps its place in the order (renumbered 3 -> 2).
  cv::Mat three = two(10, 100);
  three(cv::Rect(200, 150, 50, 30)).setTo(3);
  detail::merge_enclosed(three);
  EXPECT_EQ(cv::countNonZero(three == 1), 110 * 60);
  EXPECT_EQ(cv::countNonZero(three == 2), 50 * 30);
  EXPECT_EQ(cv::countNonZero(three == 3), 0);
}

// soil_window_mm in pixels at the soil's depth: closed forms.
TEST(Seeds, SoilWindowMmToPixels) {
  SegmentConfig cfg;  // 100 px, 136.3 mm
  EXPECT_EQ(soil_window_pixels(cfg, 513.5, 700.0, 640), 100);   // the paper rig: 99.99
  EXPECT_EQ(soil_window_pixels(cfg, 525.0, 1000.0, 640), 72);   // the Kinect table view: 71.56
  EXPECT_EQ(soil_window_pixels(cfg, 0.0, 700.0, 640), 100);     // no camera: soil_window_px
  EXPECT_EQ(soil_window_pixels(cfg, 513.5, 0.0, 640), 100);     // no soil depth
  EXPECT_EQ(soil_window_pixels(cfg, 513.5, std::numeric_limits<double>::infinity(), 640), 100);
  EXPECT_EQ(soil_window_pixels(cfg, 513.5, 10.0, 640), 640);    // clamped to the image's larger side
  cfg.soil_window_mm = 0.0;
  EXPECT_EQ(soil_window_pixels(cfg, 513.5, 700.0, 640), 100);   // 0 = always pixels
  cfg.soil_window_mm = 380.0;
  cfg.soil_window_px = 7;
  EXPECT_EQ(soil_window_pixels(cfg, 525.0, 1000.0, 640), 200);  // 199.5 rounds up
  EXPECT_EQ(soil_window_pixels(cfg, 525.0, 1e9, 640), 1);       // at least 1
}
