// Core types, catalog and I/O against closed forms and the shared real data.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <algorithm>
#include <filesystem>
#include <map>
#include <fstream>

#include <opencv2/imgcodecs.hpp>

#include "excavision/excavision.hpp"

using namespace excavision;
namespace fs = std::filesystem;

namespace {
fs::path temp_dir(const std::string& name) {
  auto p = fs::temp_directory_path() / ("excavision_test_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(p);
  fs::create_directories(p);
  return p;
}
}  // namespace

TEST(Camera, PaperRigLooksStraightDown) {
  const Camera c = Camera::paper_rig();
  EXPECT_NEAR((c.center_world() - Eigen::Vector3d(0, 0, 700)).norm(), 0.0, 1e-12);
  // A soil point at world (100, 50, 0) is 700 mm away, right (u > cx) and up in the image (v < cy).
  const Eigen::Vector3d p = c.world_to_camera({100, 50, 0});
  EXPECT_DOUBLE_EQ(p.z(), 700.0);
  const Eigen::Vector2d uv = c.project(p);
  EXPECT_NEAR(uv.x(), 319.5 + 513.5 * 100.0 / 700.0, 1e-9);
  EXPECT_NEAR(uv.y(), 239.5 - 513.5 * 50.0 / 700.0, 1e-9);
  const Eigen::Vector3d back = c.camera_to_world(c.backproject(uv.x(), uv.y(), p.z()));
  EXPECT_NEAR((back - Eigen::Vector3d(100, 50, 0)).norm(), 0.0, 1e-9);
}

TEST(Camera, RejectsBadIntrinsicsAndExtrinsics) {
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();
  EXPECT_THROW(Camera(K, 0, 10), InvalidInput);
  K(0, 0) = -1;
  EXPECT_THROW(Camera(K, 10, 10), InvalidInput);
  K(0, 0) = std::nan("");
  EXPECT_THROW(Camera(K, 10, 10), InvalidInput);
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  R(0, 0) = 2;
  EXPECT_THROW(Camera(Eigen::Matrix3d::Identity(), 10, 10, R), InvalidInput);
  EXPECT_THROW(Camera::paper_rig().project({0, 0, -1}), InvalidInput);
}

TEST(Pose, FromAxisAndAngles) {
  const Eigen::Vector3d a = axis_from_angles(M_PI / 6, M_PI / 4);
  const AxisAngles ang = axis_angles(a * 3.0);
  EXPECT_NEAR(ang.theta, M_PI / 6, 1e-12);
  EXPECT_NEAR(ang.phi, M_PI / 4, 1e-12);
  const Pose p = Pose::from_axis({1, 2, 3}, a);
  EXPECT_NO_THROW(p.validate());
  EXPECT_NEAR((p.R.col(2) - a).norm(), 0.0, 1e-12);
  const Pose q = p * p.inverse();
  EXPECT_NEAR((q.R - Eigen::Matrix3d::Identity()).norm(), 0.0, 1e-12);
  EXPECT_NEAR(q.t.norm(), 0.0, 1e-12);
  EXPECT_THROW(Pose::from_axis({0, 0, 0}, {0, 0, 0}), InvalidInput);
}

TEST(Catalog, BuiltinShellsArePlausible) {
  const auto cat = builtin_catalog();
  ASSERT_EQ(cat.size(), 2u);
  EXPECT_NO_THROW(validate_catalog(cat));
  for (const auto& m : cat) {
    EXPECT_NEAR(m.max_radius_mm(), m.calibre_mm / 2, 1e-12) << m.name;
    EXPECT_GE(m.length_mm(), 280.0);
    EXPECT_LE(m.length_mm(), 340.0);
    EXPECT_GT(m.alpha_axial_m3, m.alpha_transverse_m3);
    // Body is cylindrical (zero slope), the ogive narrows, the base is chamfered.
    EXPECT_DOUBLE_EQ(m.radius_at(100.0), m.calibre_mm / 2);
    EXPECT_DOUBLE_EQ(m.slope_at(100.0), 0.0);
    EXPECT_LT(m.slope_at(m.length_mm() - 20.0), 0.0);
    EXPECT_GT(m.slope_at(1.0), 0.0);
    EXPECT_EQ(m.radius_at(-1.0), 0.0);
    EXPECT_EQ(m.radius_at(m.length_mm() + 1.0), 0.0);
  }
}

TEST(Catalog, ValidationNamesTheProblem) {
  auto m = builtin_catalog()[0];
  auto bad = m;
  bad.profile[3].z_mm = 10.0;  // z decreasing
  try {
    bad.validate();
    FAIL() << "no exception";
  } catch (const InvalidInput& e) {
    EXPECT_NE(std::string(e.what()).find("non-decreasing"), std::string::npos) << e.what();
  }
  bad = m;
  bad.profile[2].r_mm = -1.0;
  EXPECT_THROW(bad.validate(), InvalidInput);
  auto dup = builtin_catalog();
  dup[1].id = dup[0].id;
  EXPECT_THROW(validate_catalog(dup), InvalidInput);
  EXPECT_THROW(validate_catalog({}), InvalidInput);
}

TEST(Catalog, MeshIsClosedAndHasTheRightVolume) {
  // A cylinder of r = 10, h = 50: the tessellated mesh's volume (divergence theorem) is that of
  // the inscribed prism, n/2 sin(2 pi / n) r^2 h, closed form.
  BodyOfRevolution cyl;
  cyl.id = 7;
  cyl.name = "cyl";
  cyl.calibre_mm = 20;
  cyl.profile = {{0, 10}, {50, 10}};
  std::vector<Eigen::Vector3d> V;
  std::vector<Eigen::Vector3i> F;
  const int n = 32;
  cyl.tessellate(n, V, F);
  double vol = 0;
  for (const auto& f : F) vol += V[f[0]].dot(V[f[1]].cross(V[f[2]])) / 6.0;
  EXPECT_NEAR(vol, 0.5 * n * std::sin(2 * M_PI / n) * 100.0 * 50.0, 1e-6);
  // Every edge is shared by exactly two faces with opposite orientation (watertight).
  std::map<std::pair<int, int>, int> edges;
  for (const auto& f : F)
    for (int k = 0; k < 3; ++k) edges[{f[k], f[(k + 1) % 3]}]++;
  for (const auto& [e, count] : edges) {
    EXPECT_EQ(count, 1);
    EXPECT_EQ(edges.count({e.second, e.first}), 1u);
  }
}

TEST(Depth, ValidateRejectsInfNegativeWrongType) {
  cv::Mat d(4, 4, CV_32FC1, cv::Scalar(500.0f));
  d.at<float>(1, 1) = std::nanf("");
  EXPECT_NO_THROW(validate_depth(d));
  d.at<float>(2, 2) = INFINITY;
  EXPECT_THROW(validate_depth(d), InvalidInput);
  d.at<float>(2, 2) = -3.0f;
  EXPECT_THROW(validate_depth(d), InvalidInput);
  EXPECT_THROW(validate_depth(cv::Mat()), InvalidInput);
  EXPECT_THROW(validate_depth(cv::Mat(4, 4, CV_64FC1, cv::Scalar(1.0))), InvalidInput);
  // Zero, -inf and the largest float on a row long enough for the vectorised test; the message
  // names the first bad pixel in row order.
  cv::Mat w(3, 40, CV_32FC1, cv::Scalar(500.0f));
  w.at<float>(0, 5) = std::numeric_limits<float>::max();
  w.at<float>(0, 6) = std::nanf("");
  EXPECT_NO_THROW(validate_depth(w));
  for (const float bad : {0.0f, -0.0f, -INFINITY, INFINITY, -1e-30f}) {
    cv::Mat x = w.clone();
    x.at<float>(1, 37) = bad;
    x.at<float>(2, 2) = -5.0f;
    try {
      validate_depth(x);
      ADD_FAILURE() << "no error for " << bad;
    } catch (const InvalidInput& e) {
      EXPECT_NE(std::string(e.what()).find("(u=37, v=1)"), std::string::npos) << e.what();
    }
  }
}

TEST(Io, DepthPngRoundTripAndOverwrite) {
  const auto dir = temp_dir("png");
  cv::Mat d(48, 64, CV_32FC1);
  cv::randu(d, 300.0, 900.0);
  for (int v = 0; v < d.rows; ++v)
    for (int u = 0; u < d.cols; ++u) d.at<float>(v, u) = std::round(d.at<float>(v, u) * 10.0f) / 10.0f;
  d.at<float>(3, 4) = std::nanf("");
  const std::string path = (dir / "d.png").string();
  io::write_depth_png(path, d, 0.1);
  EXPECT_THROW(io::write_depth_png(path, d, 0.1), FileExistsError);
  EXPECT_NO_THROW(io::write_depth_png(path, d, 0.1, true));
  const cv::Mat back = io::read_depth_png(path, 0.1);
  ASSERT_EQ(back.size(), d.size());
  EXPECT_TRUE(std::isnan(back.at<float>(3, 4)));
  for (int v = 0; v < d.rows; ++v)
    for (int u = 0; u < d.cols; ++u)
      if (!(v == 3 && u == 4)) EXPECT_NEAR(back.at<float>(v, u), d.at<float>(v, u), 1e-3);
  // Independent oracle: OpenCV's own reader sees the raw uint16 values.
  const cv::Mat raw = cv::imread(path, cv::IMREAD_UNCHANGED);
  EXPECT_EQ(raw.type(), CV_16UC1);
  EXPECT_EQ(raw.at<uint16_t>(0, 0), static_cast<uint16_t>(std::lround(d.at<float>(0, 0) / 0.1)));
  // Out of 16-bit range at this scale.
  cv::Mat far(2, 2, CV_32FC1, cv::Scalar(7000.0f));
  EXPECT_THROW(io::write_depth_png((dir / "far.png").string(), far, 0.1), InvalidInput);
  fs::remove_all(dir);
}

TEST(Io, TruncatedAndForeignFilesAreTypedErrors) {
  const auto dir = temp_dir("trunc");
  cv::Mat d(32, 32, CV_32FC1, cv::Scalar(700.0f));
  const std::string path = (dir / "d.png").string();
  io::write_depth_png(path, d);
  const auto size = fs::file_size(path);
  fs::resize_file(path, size / 2);
  EXPECT_THROW(io::read_depth_png(path), FileFormatError);
  EXPECT_THROW(io::read_depth_png((dir / "missing.png").string()), FileFormatError);
  {
    std::ofstream f(dir / "text.png");
    f << "not a png";
  }
  EXPECT_THROW(io::read_depth_png((dir / "text.png").string()), FileFormatError);
  cv::Mat g(8, 8, CV_8UC1, cv::Scalar(3));
  io::write_gray_png((dir / "g.png").string(), g);
  EXPECT_THROW(io::read_depth_png((dir / "g.png").string()), FileFormatError);  // 8-bit, not 16
  fs::remove_all(dir);
}

TEST(Io, SceneCameraJson) {
  const auto dir = temp_dir("json");
  const auto good = dir / "scene_camera.json";
  {
    std::ofstream f(good);
    f << R"({"0": {"cam_K": [513.5, 0, 319.5, 0, 513.5, 239.5, 0, 0, 1], "depth_scale": 0.1,
             "cam_R_w2c": [1, 0, 0, 0, -1, 0, 0, 0, -1], "cam_t_w2c": [0, 0, 700],
             "width": 640, "height": 480}})";
  }
  const auto cams = io::read_scene_camera(good.string());
  ASSERT_EQ(cams.count(0), 1u);
  EXPECT_DOUBLE_EQ(cams.at(0).depth_scale, 0.1);
  EXPECT_NEAR((cams.at(0).camera.center_world() - Eigen::Vector3d(0, 0, 700)).norm(), 0.0, 1e-12);
  const auto bad = dir / "bad.json";
  for (const char* text : {R"({"0": {"cam_K": [1, 2]}})", R"({"x": {}})", "{not json", R"([1, 2])",
                           R"({"0": {"cam_K": [1, 0, 0, 0, 1, 0, 0, 0, 1]}})"}) {
    std::ofstream(bad) << text;
    try {
      io::read_scene_camera(bad.string());
      ADD_FAILURE() << "accepted: " << text;
    } catch (const FileFormatError& e) {
      EXPECT_NE(std::string(e.what()).find("bad.json"), std::string::npos) << e.what();
    }
  }
  fs::remove_all(dir);
}

TEST(Io, ReadsSharedKinectPcdWithLabels) {
  const std::string path = std::string(EXCAVISION_SHARED_DATA) + "/pcl/learn33.pcd";
  const LabeledCloud c = io::read_cloud(path);
  EXPECT_EQ(c.width, 640);
  EXPECT_EQ(c.height, 480);
  ASSERT_EQ(c.labels.size(), 640u * 480u);
  // Labels (mOSD README): 0 for NaN points, 1-9 table, 10*k + j part j of object k - 1 (k >= 2).
  // (DESIGN.md's "10k+j" means ten times k, not ten thousand.)
  size_t objects = 0, finite = 0;
  for (size_t i = 0; i < c.labels.size(); ++i) {
    const bool ok = std::isfinite(c.points(i, 2));
    finite += ok;
    if (c.labels[i] >= 20) {
      ++objects;
      EXPECT_TRUE(ok);
    }
  }
  EXPECT_GT(objects, 1000u);
  EXPECT_EQ(finite, 307200u - 128069u);  // every non-zero label is a finite point
  EXPECT_EQ(std::count(c.labels.begin(), c.labels.end(), 0u), 128069);
  EXPECT_THROW(io::read_cloud(std::string(EXCAVISION_SHARED_DATA) + "/pcl/none.pcd"), FileFormatError);
}
