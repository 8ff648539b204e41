// Paper axis method (paper Section 4.4, issue 6 deliverable 2): the axis of a lying cylinder's
// camera-facing surface, computed here in closed form, is recovered; the per-slice records are
// consistent; degenerate data give "no axis" and bad input a typed error.
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cmath>
#include <random>

#include "excavision/axis_paper.hpp"
#include "excavision/errors.hpp"

using namespace excavision;

namespace {

const Eigen::Vector3d kCamera(0.0, 0.0, 700.0);  // the paper's rig: 700 mm above, looking down

// Surface points of a cylinder (axis point c, unit axis d, radius r, length L) that face the
// camera: the outward normal n has n·(camera - p) > 0. Angular step 1 deg, axial step 1 mm.
std::vector<Eigen::Vector3d> visible_cylinder(const Eigen::Vector3d& c, const Eigen::Vector3d& d, double r, double L,
                                              double sigma = 0.0, unsigned seed = 1) {
  Eigen::Vector3d e1 = d.unitOrthogonal(), e2 = d.cross(e1);
  std::mt19937 gen(seed);
  std::normal_distribution<double> noise(0.0, 1.0);
  std::vector<Eigen::Vector3d> pts;
  for (double t = -L / 2; t <= L / 2 + 1e-9; t += 1.0)
    for (int k = 0; k < 360; ++k) {
      const double a = k * M_PI / 180.0;
      const Eigen::Vector3d n = std::cos(a) * e1 + std::sin(a) * e2;
      const Eigen::Vector3d p = c + t * d + r * n;
      if (n.dot(kCamera - p) <= 0.0) continue;
      Eigen::Vector3d q = p;
      if (sigma > 0) q += sigma * Eigen::Vector3d(noise(gen), noise(gen), noise(gen));
      pts.push_back(q);
    }
  return pts;
}

double angle_deg(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return std::acos(std::min(1.0, std::abs(a.normalized().dot(b.normalized())))) * 180.0 / M_PI;
}

Eigen::Vector3d horizontal(double heading_deg) {
  const double h = heading_deg * M_PI / 180.0;
  return {std::cos(h), std::sin(h), 0.0};
}

}  // namespace

TEST(AxisPaper, LyingCylinderAxisExact) {
  const Eigen::Vector3d c(20.0, -10.0, 0.0), d = horizontal(30.0);
  const double r = 37.5;
  const auto pts = visible_cylinder(c, d, r, 300.0);
  const PaperAxisResult res = paper_axis(pts, kCamera, r, AxisConfig{});
  ASSERT_TRUE(res.found) << res.reason;
  EXPECT_TRUE(res.reason.empty());
  EXPECT_LT(angle_deg(res.direction, d), 0.5);
  EXPECT_NEAR(res.direction.norm(), 1.0, 1e-12);
  EXPECT_GE(res.direction.dot(res.inertial_direction), 0.0);  // oriented like the inertial axis
  // The axis passes through the cylinder axis: distance of res.point from the true line.
  const Eigen::Vector3d w = res.point - c;
  EXPECT_LT((w - w.dot(d) * d).norm(), 0.5);
  EXPECT_EQ(res.num_points, static_cast<int>(pts.size()));
  // Slices every 8 mm over ~300 mm; interior ones are circles of the true radius.
  EXPECT_GE(res.num_slices_used, 30);
  for (std::size_t i = 1; i < res.slices.size(); ++i)
    EXPECT_NEAR(res.slices[i].position_mm - res.slices[i - 1].position_mm, 8.0, 1e-9);
  int checked = 0;
  for (const auto& s : res.slices) {
    if (s.status != SliceStatus::Ellipse || std::abs(s.position_mm) > 120.0) continue;
    EXPECT_TRUE(s.is_ellipse);
    EXPECT_EQ(s.conic_type, ConicType::Ellipse);
    EXPECT_NEAR(s.semi_axes[0], r, 0.3);
    EXPECT_NEAR(s.semi_axes[1], r, 0.3);
    const Eigen::Vector3d wc = s.center_world - c;
    EXPECT_LT((wc - wc.dot(d) * d).norm(), 0.3);
    // The selection circle: every selected point lies within r of the nearest point.
    EXPECT_LE(s.num_selected_points, s.num_slab_points);
    EXPECT_GT(s.num_selected_points, 5);
    ++checked;
  }
  EXPECT_GE(checked, 25);
  // Plane basis: orthonormal, perpendicular to the inertial axis, v towards the camera.
  EXPECT_NEAR(res.plane_u.dot(res.inertial_direction), 0.0, 1e-12);
  EXPECT_NEAR(res.plane_v.dot(res.inertial_direction), 0.0, 1e-12);
  EXPECT_NEAR(res.plane_u.dot(res.plane_v), 0.0, 1e-12);
  EXPECT_GT(res.plane_v.dot(kCamera - res.inertial_point), 0.0);
}

TEST(AxisPaper, LyingCylinderAxisWithNoise) {
  // 90 mm shell body, 0.3 mm isotropic noise: the conic fits scatter, the centres' PCA averages.
  for (double heading : {0.0, 45.0, 100.0}) {
    const Eigen::Vector3d c(0.0, 30.0, -5.0), d = horizontal(heading);
    const auto pts = visible_cylinder(c, d, 45.0, 350.0, 0.3, static_cast<unsigned>(heading) + 7);
    const PaperAxisResult res = paper_axis(pts, kCamera, 45.0, AxisConfig{});
    ASSERT_TRUE(res.found) << res.reason;
    EXPECT_LT(angle_deg(res.direction, d), 0.5) << "heading " << heading;
  }
}

TEST(AxisPaper, ConfigurableSliceStep) {
  const Eigen::Vector3d d = horizontal(-20.0);
  const auto pts = visible_cylinder(Eigen::Vector3d::Zero(), d, 37.5, 200.0);
  AxisConfig cfg;
  cfg.slice_step_mm = 20.0;
  cfg.slice_half_width_mm = 3.0;
  const PaperAxisResult res = paper_axis(pts, kCamera, 37.5, cfg);
  ASSERT_TRUE(res.found) << res.reason;
  EXPECT_LT(angle_deg(res.direction, d), 0.5);
  for (std::size_t i = 1; i < res.slices.size(); ++i)
    EXPECT_NEAR(res.slices[i].position_mm - res.slices[i - 1].position_mm, 20.0, 1e-9);
  EXPECT_LE(res.slices.size(), 12u);
}

TEST(AxisPaper, FlatPatchGivesNoAxis) {
  // Soil-like plane: every slice is a straight line, no conic is an ellipse -> no axis, no throw.
  std::vector<Eigen::Vector3d> pts;
  for (int i = -100; i <= 100; ++i)
    for (int j = -20; j <= 20; ++j) pts.emplace_back(i, 0.5 * j, 0.0);
  const PaperAxisResult res = paper_axis(pts, kCamera, 37.5, AxisConfig{});
  EXPECT_FALSE(res.found);
  EXPECT_EQ(res.num_slices_used, 0);
  EXPECT_NE(res.reason.find("no axis"), std::string::npos);
  EXPECT_FALSE(res.slices.empty());
  for (const auto& s : res.slices) EXPECT_NE(s.status, SliceStatus::Ellipse);
  EXPECT_FALSE(res.direction.allFinite());
}

TEST(AxisPaper, SingleSliceGivesNoAxis) {
  // A 3 mm long piece of cylinder fits in one slab: one ellipse cannot give an axis.
  const auto pts = visible_cylinder(Eigen::Vector3d::Zero(), horizontal(0.0), 37.5, 2.0);
  const PaperAxisResult res = paper_axis(pts, kCamera, 37.5, AxisConfig{});
  EXPECT_FALSE(res.found);
  EXPECT_LE(res.num_slices_used, 1);
  EXPECT_FALSE(res.reason.empty());
}

TEST(AxisPaper, FewPointsGiveNoAxis) {
  const std::vector<Eigen::Vector3d> pts{{0, 0, 0}, {10, 0, 1}, {20, 0, 0}, {30, 1, 0}};
  const PaperAxisResult res = paper_axis(pts, kCamera, 37.5, AxisConfig{});
  EXPECT_FALSE(res.found);
  for (const auto& s : res.slices) EXPECT_EQ(s.status, SliceStatus::TooFewPoints);
}

TEST(AxisPaper, BadInputThrows) {
  const auto good = visible_cylinder(Eigen::Vector3d::Zero(), horizontal(0.0), 37.5, 100.0);
  EXPECT_THROW(paper_axis({}, kCamera, 37.5), InvalidInput);
  auto nan_pts = good;
  nan_pts[3].y() = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW(paper_axis(nan_pts, kCamera, 37.5), InvalidInput);
  EXPECT_THROW(paper_axis(good, Eigen::Vector3d(0, std::numeric_limits<double>::infinity(), 0), 37.5), InvalidInput);
  EXPECT_THROW(paper_axis(good, kCamera, 0.0), InvalidInput);
  EXPECT_THROW(paper_axis(good, kCamera, -1.0), InvalidInput);
  EXPECT_THROW(paper_axis(good, kCamera, std::numeric_limits<double>::quiet_NaN()), InvalidInput);
  AxisConfig cfg;
  cfg.slice_step_mm = 0.0;
  EXPECT_THROW(paper_axis(good, kCamera, 37.5, cfg), InvalidInput);
  cfg = AxisConfig{};
  cfg.slice_half_width_mm = -2.0;
  EXPECT_THROW(paper_axis(good, kCamera, 37.5, cfg), InvalidInput);
  cfg = AxisConfig{};
  cfg.conic_method = "bogus";
  EXPECT_THROW(paper_axis(good, kCamera, 37.5, cfg), InvalidInput);
  cfg = AxisConfig{};
  cfg.slice_step_mm = 1e-6;  // 1e8 slices over 100 mm
  EXPECT_THROW(paper_axis(good, kCamera, 37.5, cfg), InvalidInput);
  const std::vector<Eigen::Vector3d> same(50, Eigen::Vector3d(1, 2, 3));
  EXPECT_THROW(paper_axis(same, kCamera, 37.5), InvalidInput);
  try {
    paper_axis(good, kCamera, -1.0);
    FAIL() << "no throw";
  } catch (const InvalidInput& e) {
    EXPECT_NE(std::string(e.what()).find("radius_mm"), std::string::npos);
  }
}
