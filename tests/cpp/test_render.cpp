// Renderer of the simulator against closed forms: ray vs. cylinder, cone and plane.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "excavision/errors.hpp"
#include "excavision/render.hpp"

using namespace excavision;

namespace {

BodyOfRevolution cylinder(double R, double L) {
  BodyOfRevolution b;
  b.id = 1;
  b.name = "cylinder";
  b.calibre_mm = 2 * R;
  b.profile = {{0.0, R}, {L, R}};
  return b;
}

HeightField plane(double a, double b, double c) {  // z = a x + b y + c, exact under bilinear
  cv::Mat z(41, 61, CV_64FC1);
  const double x0 = -600, y0 = -400, step = 20;
  for (int j = 0; j < z.rows; ++j)
    for (int i = 0; i < z.cols; ++i) z.at<double>(j, i) = a * (x0 + i * step) + b * (y0 + j * step) + c;
  return HeightField(z, x0, y0, step);
}

// Closed form: nearest t > 0 of o + t d on the capped cylinder x^2 + y^2 = R^2, 0 <= z <= L.
double cylinder_closed_form(const Eigen::Vector3d& o, const Eigen::Vector3d& d, double R, double L) {
  double best = INFINITY;
  const double A = d.x() * d.x() + d.y() * d.y(), B = 2 * (o.x() * d.x() + o.y() * d.y()),
               C = o.x() * o.x() + o.y() * o.y() - R * R;
  const double disc = B * B - 4 * A * C;
  if (A > 0 && disc >= 0) {
    for (double s : {-1.0, 1.0}) {
      const double t = (-B + s * std::sqrt(disc)) / (2 * A);
      const double z = o.z() + t * d.z();
      if (t > 0 && z >= 0 && z <= L) best = std::min(best, t);
    }
  }
  for (double zc : {0.0, L}) {
    if (d.z() == 0) continue;
    const double t = (zc - o.z()) / d.z();
    const Eigen::Vector3d p = o + t * d;
    if (t > 0 && p.x() * p.x() + p.y() * p.y() <= R * R) best = std::min(best, t);
  }
  return best;
}

}  // namespace

TEST(Render, RayVsCylinderMatchesClosedForm) {
  const double R = 37.5, L = 250.0;
  const BodyOfRevolution cyl = cylinder(R, L);
  std::mt19937 gen(7);
  std::uniform_real_distribution<double> U(-1.0, 1.0);
  int hits = 0;
  for (int k = 0; k < 20000; ++k) {
    const Eigen::Vector3d o(300 * U(gen), 300 * U(gen), L / 2 + 300 * U(gen));
    const Eigen::Vector3d target(R * U(gen), R * U(gen), L / 2 + 0.6 * L * U(gen));
    const Eigen::Vector3d d = target - o;
    if ((o.x() * o.x() + o.y() * o.y() < R * R) && o.z() > 0 && o.z() < L) continue;  // inside
    double t;
    Eigen::Vector3d n;
    const double ref = cylinder_closed_form(o, d, R, L);
    const bool hit = intersect_body_model(cyl, o, d, 1e-9, t, n);
    ASSERT_EQ(hit, std::isfinite(ref)) << "ray " << k;
    if (!hit) continue;
    ++hits;
    EXPECT_NEAR(t * d.norm(), ref * d.norm(), 1e-6);
    EXPECT_NEAR(n.norm(), 1.0, 1e-9);
    EXPECT_LT(n.dot(d), 0.0);  // outward normal faces the incoming ray
  }
  EXPECT_GT(hits, 5000);
}

TEST(Render, RayVsConeMatchesClosedForm) {
  // Cone r = 40 (1 - z / 100): a vertical ray at radius rho hits the surface at z = 100 (1 - rho / 40).
  BodyOfRevolution cone = cylinder(40, 100);
  cone.profile = {{0.0, 40.0}, {100.0, 0.0}};
  for (double rho = 0.5; rho < 40; rho += 1.5) {
    double t;
    Eigen::Vector3d n;
    ASSERT_TRUE(intersect_body_model(cone, {rho, 0, 500}, {0, 0, -1}, 1e-9, t, n));
    EXPECT_NEAR(500 - t, 100 * (1 - rho / 40), 1e-9);
    // Outward normal of the cone surface: (1, 0, slope 40/100) normalised.
    EXPECT_NEAR(n.x(), 1 / std::sqrt(1 + 0.16), 1e-9);
    EXPECT_NEAR(n.z(), 0.4 / std::sqrt(1 + 0.16), 1e-9);
  }
  double t;
  Eigen::Vector3d n;
  EXPECT_FALSE(intersect_body_model(cone, {41, 0, 500}, {0, 0, -1}, 1e-9, t, n));
  // From below the base cap is hit.
  ASSERT_TRUE(intersect_body_model(cone, {10, 5, -300}, {0, 0, 1}, 1e-9, t, n));
  EXPECT_NEAR(t, 300, 1e-9);
  EXPECT_NEAR(n.z(), -1, 1e-12);
}

TEST(Render, FlatPlaneIsConstantDepth) {
  RenderScene scene;
  scene.soil = plane(0, 0, 0);
  const RenderOutput out = render(Camera::paper_rig(), scene, true);
  for (int v = 0; v < out.depth_mm.rows; ++v)
    for (int u = 0; u < out.depth_mm.cols; ++u) {
      ASSERT_NEAR(out.depth_mm.at<float>(v, u), 700.0f, 1e-3f);
      ASSERT_EQ(out.labels.at<int>(v, u), 0);
    }
}

TEST(Render, TiltedPlaneMatchesRayPlaneIntersection) {
  const double a = 0.1, b = -0.05, c = 12.0;
  RenderScene scene;
  scene.soil = plane(a, b, c);
  const Camera cam = Camera::paper_rig(650.0);
  const RenderOutput out = render(cam, scene);
  const Eigen::Vector3d o = cam.center_world();
  const Eigen::Vector3d nrm(-a, -b, 1.0);
  for (int v = 0; v < cam.height; v += 7)
    for (int u = 0; u < cam.width; u += 7) {
      const Eigen::Vector3d d = cam.R_w2c.transpose() * cam.backproject(u, v, 1.0);
      const double t = (c - nrm.dot(o)) / nrm.dot(d);  // n.(o + t d) = c
      ASSERT_NEAR(out.depth_mm.at<float>(v, u), t, 1e-3) << u << "," << v;
    }
}

TEST(Render, SoilHidesBuriedBody) {
  RenderScene scene;
  scene.soil = plane(0, 0, 0);
  // A cylinder lying with its axis 40 mm below the soil (radius 37.5): entirely buried.
  scene.bodies.push_back({cylinder(37.5, 250), Pose::from_axis({-125, 0, -40}, {1, 0, 0})});
  const RenderOutput out = render(Camera::paper_rig(), scene);
  EXPECT_EQ(cv::countNonZero(out.labels), 0);
  // Raised to 20 mm below: the top strip shows, and only where the top is above z = 0.
  scene.bodies[0].model_to_world = Pose::from_axis({-125, 0, -20}, {1, 0, 0});
  const RenderOutput out2 = render(Camera::paper_rig(), scene, true);
  EXPECT_GT(cv::countNonZero(out2.labels), 100);
  for (int v = 0; v < out2.labels.rows; ++v)
    for (int u = 0; u < out2.labels.cols; ++u)
      if (out2.labels.at<int>(v, u) == 1) ASSERT_GE(out2.points_world.at<cv::Vec3f>(v, u)[2], -1e-3f);
}

TEST(Render, BadInputThrowsTypedErrors) {
  EXPECT_THROW(HeightField(cv::Mat::zeros(1, 5, CV_64FC1), 0, 0, 1), InvalidInput);
  EXPECT_THROW(HeightField(cv::Mat::zeros(5, 5, CV_64FC1), 0, 0, 0), InvalidInput);
  EXPECT_THROW(HeightField(cv::Mat::zeros(5, 5, CV_32FC1), 0, 0, 1), InvalidInput);
  cv::Mat bad = cv::Mat::zeros(5, 5, CV_64FC1);
  bad.at<double>(2, 2) = NAN;
  EXPECT_THROW(HeightField(bad, 0, 0, 1), InvalidInput);
  RenderScene scene;
  scene.soil = plane(0, 0, 0);
  // Looking up (camera z = world +z): no ray meets the soil.
  const Camera up(Camera::paper_rig().K, 640, 480, Eigen::Matrix3d::Identity(), Eigen::Vector3d(0, 0, -700));
  EXPECT_THROW(render(up, scene), InvalidInput);
  // Camera centre under the soil.
  scene.soil = plane(0, 0, 800);
  EXPECT_THROW(render(Camera::paper_rig(), scene), InvalidInput);
  ShadingParams sh;
  sh.octaves = 0;
  scene.soil = plane(0, 0, 0);
  EXPECT_THROW(render_gray(Camera::paper_rig(), scene, sh), InvalidInput);
}

TEST(Render, LambertianShadingOfAnUntexturedPlane) {
  RenderScene scene;
  scene.soil = plane(0, 0, 0);
  ShadingParams sh;
  sh.soil_contrast = 0.0;  // albedo constant: grey = 255 albedo (ambient + diffuse max(0, n . l))
  const double expected = 255.0 * sh.soil_albedo * (sh.ambient + sh.diffuse * sh.light_dir_world.normalized().z());
  const cv::Mat g = render_gray(Camera::paper_rig(), scene, sh);
  double lo, hi;
  cv::minMaxLoc(g, &lo, &hi);
  EXPECT_NEAR(lo, expected, 1e-3);
  EXPECT_NEAR(hi, expected, 1e-3);
  // A plane tilted towards the light is brighter by exactly its n . l.
  const double a = 0.2;
  scene.soil = plane(-a, 0, 0);  // z = -0.2 x: normal (0.2, 0, 1) / |.|
  const Eigen::Vector3d n = Eigen::Vector3d(a, 0, 1).normalized();
  const cv::Mat g2 = render_gray(Camera::paper_rig(), scene, sh);
  EXPECT_NEAR(g2.at<float>(240, 320),
              255.0 * sh.soil_albedo * (sh.ambient + sh.diffuse * n.dot(sh.light_dir_world.normalized())), 1e-3);
}

TEST(Render, FbmNoiseIsBoundedSeededAndSmooth) {
  double sum = 0, sum2 = 0, max_step = 0;
  const int n = 20000;
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3d p(0.37 * i, 0.11 * i, 5.0);
    const double v = fbm_noise(p, 3.0, 4, 42);
    ASSERT_GE(v, -1.0);
    ASSERT_LE(v, 1.0);
    ASSERT_EQ(v, fbm_noise(p, 3.0, 4, 42));  // deterministic
    sum += v;
    sum2 += v * v;
    max_step = std::max(max_step, std::abs(fbm_noise(p + Eigen::Vector3d(0.01, 0, 0), 3.0, 4, 42) - v));
  }
  const double mean = sum / n, sd = std::sqrt(sum2 / n - mean * mean);
  EXPECT_LT(std::abs(mean), 0.05);
  EXPECT_GT(sd, 0.15);        // a texture, not a constant
  EXPECT_LT(max_step, 0.05);  // continuous: 0.01 mm moves change it little
  int differ = 0;
  for (int i = 0; i < 100; ++i)
    differ += fbm_noise(Eigen::Vector3d(1.3 * i, 0.7 * i, 0), 3.0, 4, 42) != fbm_noise(Eigen::Vector3d(1.3 * i, 0.7 * i, 0), 3.0, 4, 43);
  EXPECT_GT(differ, 95);  // another seed, another texture
}

TEST(Render, RoughSoilHitIsOnTheSurfaceAndFirst) {
  std::mt19937 gen(3);
  std::normal_distribution<double> N(0.0, 4.0);
  cv::Mat z(170, 200, CV_64FC1);
  for (int j = 0; j < z.rows; ++j)
    for (int i = 0; i < z.cols; ++i) z.at<double>(j, i) = N(gen) + (i > 120 ? 60.0 : 0.0);  // with a wall
  const HeightField hf(z, -200, -170, 2.0);
  std::uniform_real_distribution<double> U(-1.0, 1.0);
  int checked = 0;
  for (int k = 0; k < 3000; ++k) {
    // Rays that stay over the grid (outside it the border values continue and the ray is
    // marched, not solved per cell).
    const Eigen::Vector3d o(60 * U(gen), 60 * U(gen), 200 + 50 * U(gen));
    const Eigen::Vector3d d(0.3 * U(gen), 0.3 * U(gen), -1.0);
    double t;
    ASSERT_TRUE(intersect_soil(hf, o, d, 1e-9, INFINITY, t)) << k;
    const Eigen::Vector3d p = o + t * d;
    ASSERT_NEAR(p.z(), hf.height_at(p.x(), p.y()), 1e-6) << k;
    // No earlier crossing: the ray is above the surface at fine steps before the hit.
    for (double s = 0.0; s < t - 1e-3; s += 0.05) {
      const Eigen::Vector3d q = o + s * d;
      ASSERT_GT(q.z(), hf.height_at(q.x(), q.y()) - 1e-9) << k << " at s=" << s;
    }
    ++checked;
  }
  EXPECT_EQ(checked, 3000);
}
