// fit_cylinder against synthetic cylinders with known axis/radius, half-arcs seen from above,
// heavy outliers, and degenerate input.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "excavision/cylinder_fit.hpp"
#include "excavision/errors.hpp"

using namespace excavision;

namespace {

struct Scene {
  PointsXYZ points;
  Eigen::Vector3d point, axis;
  double radius;
};

// Points on the camera-facing half of a cylinder (the part a range sensor above it sees), plus
// uniformly scattered outliers in the bounding box.
Scene make(const Eigen::Vector3d& point, const Eigen::Vector3d& axis, double r, double len, int n_in,
           double outlier_fraction, double noise, uint64_t seed, double arc = M_PI) {
  std::mt19937_64 g(seed);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  std::normal_distribution<double> N(0.0, noise);
  const Eigen::Vector3d a = axis.normalized();
  // e_up: the radial direction towards the sensor (world +z projected off the axis).
  Eigen::Vector3d up = Eigen::Vector3d::UnitZ() - a.z() * a;
  if (up.norm() < 1e-6) up = Eigen::Vector3d::UnitX() - a.x() * a;
  up.normalize();
  const Eigen::Vector3d side = a.cross(up);
  const int n_out = static_cast<int>(std::round(n_in * outlier_fraction / (1.0 - outlier_fraction)));
  Scene s{PointsXYZ(n_in + n_out, 3), point, a, r};
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(INFINITY), hi = -lo;
  for (int i = 0; i < n_in; ++i) {
    const double t = (U(g) - 0.5) * len, phi = (U(g) - 0.5) * arc;
    const Eigen::Vector3d x = point + t * a + (r + N(g)) * (std::cos(phi) * up + std::sin(phi) * side);
    s.points.row(i) = x.transpose();
    lo = lo.cwiseMin(x);
    hi = hi.cwiseMax(x);
  }
  for (int i = 0; i < n_out; ++i) {
    Eigen::Vector3d x;
    for (int k = 0; k < 3; ++k) x[k] = lo[k] - r + U(g) * (hi[k] - lo[k] + 2 * r);
    s.points.row(n_in + i) = x.transpose();
  }
  return s;
}

double angle_deg(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return std::acos(std::min(1.0, std::abs(a.normalized().dot(b.normalized())))) * 180.0 / M_PI;
}

double axis_distance(const Cylinder& c, const Eigen::Vector3d& p) { return (p - c.point).cross(c.axis).norm(); }

}  // namespace

TEST(CylinderFit, ExactOnNoiseFreeHalfArcFreeRadius) {
  const Scene s = make({10, -20, 650}, {1, 0.3, 0.1}, 37.5, 250, 800, 0.0, 0.0, 1);
  const Cylinder c = fit_cylinder(s.points);
  EXPECT_LT(angle_deg(c.axis, s.axis), 1e-4);
  EXPECT_NEAR(c.radius_mm, 37.5, 1e-4);
  EXPECT_LT(axis_distance(c, s.point), 1e-3);
  EXPECT_LT(c.rms_mm, 1e-4);
  EXPECT_EQ(c.inliers.size(), 800u);
}

TEST(CylinderFit, FiftyPercentOutliersKnownAndFreeRadius) {
  for (uint64_t seed = 1; seed <= 5; ++seed) {
    const Eigen::Vector3d axis(std::cos(0.3 * seed), std::sin(0.3 * seed), 0.2 * (seed % 3));
    const Scene s = make({0, 0, 600}, axis, 45.0, 200, 1000, 0.5, 0.5, seed);
    CylinderFitOptions known;
    known.radius_mm = 45.0;
    const Cylinder k = fit_cylinder(s.points, known);
    EXPECT_LT(angle_deg(k.axis, s.axis), 1.0) << seed;
    EXPECT_LT(axis_distance(k, s.point), 1.5) << seed;
    EXPECT_DOUBLE_EQ(k.radius_mm, 45.0);
    EXPECT_GT(k.inliers.size(), 850u) << seed;
    EXPECT_LT(k.inliers.size(), 1150u) << seed;
    const Cylinder f = fit_cylinder(s.points);
    EXPECT_LT(angle_deg(f.axis, s.axis), 1.5) << seed;
    EXPECT_NEAR(f.radius_mm, 45.0, 1.5) << seed;
    EXPECT_NEAR(f.rms_mm, 0.5, 0.2) << seed;
  }
}

TEST(CylinderFit, NarrowArcKnownRadiusBeatsFreeRadius) {
  // A barely exposed shell: a 60-degree arc. The known radius keeps the axis; a free radius
  // wanders (the reason the robust method uses the catalog radius).
  double err_known = 0.0, err_free = 0.0;
  for (uint64_t seed = 1; seed <= 8; ++seed) {
    const Scene s = make({0, 0, 600}, {1, 0.2, 0.05}, 37.5, 150, 600, 0.0, 0.7, 100 + seed, M_PI / 3);
    CylinderFitOptions known;
    known.radius_mm = 37.5;
    err_known += axis_distance(fit_cylinder(s.points, known), s.point);
    err_free += axis_distance(fit_cylinder(s.points), s.point);
  }
  EXPECT_LT(err_known / 8, 1.0);
  EXPECT_LT(err_known, err_free);
}

TEST(CylinderFit, VerticalCylinder) {
  const Scene s = make({5, 5, 500}, {0, 0, 1}, 30.0, 100, 500, 0.3, 0.3, 9, 2 * M_PI);
  const Cylinder c = fit_cylinder(s.points);
  EXPECT_LT(angle_deg(c.axis, {0, 0, 1}), 1.0);
  EXPECT_GT(c.axis.z(), 0.0);  // sign convention: largest component positive
  EXPECT_NEAR(c.radius_mm, 30.0, 0.5);
}

TEST(CylinderFit, DegenerateInputIsTyped) {
  PointsXYZ few(5, 3);
  few.setRandom();
  EXPECT_THROW(fit_cylinder(few), InvalidInput);
  PointsXYZ line(20, 3);
  for (int i = 0; i < 20; ++i) line.row(i) << i, 2 * i, 3 * i;
  EXPECT_THROW(fit_cylinder(line), InvalidInput);
  PointsXYZ nan = PointsXYZ::Random(20, 3);
  nan(3, 1) = std::nan("");
  EXPECT_THROW(fit_cylinder(nan), InvalidInput);
  CylinderFitOptions bad;
  bad.radius_mm = -1;
  EXPECT_THROW(fit_cylinder(PointsXYZ::Random(20, 3), bad), InvalidInput);
}

TEST(CylinderFit, HugeCoordinatesDoNotCostPrecision) {
  const Scene s = make({1e6, -2e6, 3e5}, {0.2, 1, 0}, 40.0, 200, 600, 0.0, 0.1, 5);
  const Cylinder c = fit_cylinder(s.points);
  EXPECT_LT(angle_deg(c.axis, s.axis), 0.2);
  EXPECT_NEAR(c.radius_mm, 40.0, 0.2);
}

TEST(CylinderFit, SmallLmRefinementFollowsEigensLm) {
  // The refinement's LM runs on the normal equations (small_lm, summed per point by the cylinder
  // functor); Eigen's LevenbergMarquardt on the QR of the same Jacobian is the oracle: the same
  // MINPACK algorithm, so the same fit up to rounding, in the same number of iterations. A wrong
  // residual, Jacobian row or normal-equation sum lands elsewhere or stops at another iterate.
  int compared = 0;
  for (uint64_t seed = 1; seed <= 6; ++seed) {
    const Eigen::Vector3d axis(std::cos(0.7 * seed), std::sin(0.7 * seed), 0.15 * (seed % 4));
    const Scene s = make({3, -4, 620}, axis, 37.5 + 3 * seed, 180, 900, 0.3, 0.4, 40 + seed, seed % 2 ? M_PI : 0.6 * M_PI);
    for (const double radius : {s.radius, 0.0}) {
      CylinderFitOptions o;
      o.radius_mm = radius;
      detail::set_cylinder_fit_reference(1);
      const Cylinder ref = fit_cylinder(s.points, o);
      detail::set_cylinder_fit_reference(0);
      const Cylinder c = fit_cylinder(s.points, o);
      EXPECT_LT(angle_deg(c.axis, ref.axis), 1e-5) << seed << " " << radius;
      EXPECT_LT((c.point - ref.point).norm(), 1e-6) << seed << " " << radius;
      EXPECT_NEAR(c.radius_mm, ref.radius_mm, 1e-7) << seed << " " << radius;
      EXPECT_NEAR(c.rms_mm, ref.rms_mm, 1e-7) << seed << " " << radius;
      EXPECT_EQ(c.iterations, ref.iterations) << seed << " " << radius;
      EXPECT_EQ(c.inliers, ref.inliers) << seed << " " << radius;
      // and found the cylinder (with the known radius: a free one wanders on the narrower arcs)
      if (radius > 0.0) {
        EXPECT_LT(angle_deg(c.axis, s.axis), 1.0) << seed;
        EXPECT_LT(axis_distance(c, s.point), 1.5) << seed;
      }
      EXPECT_GT(c.iterations, 3) << "no refinement to compare: " << seed;
      ++compared;
    }
  }
  EXPECT_EQ(compared, 12);
}
