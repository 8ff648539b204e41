#include "excavision/rig.hpp"

#include <cmath>
#include <algorithm>
#include <limits>

#include <Eigen/Geometry>
#include <Eigen/LU>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>
#ifdef _OPENMP
#include <omp.h>
#endif

#include "excavision/errors.hpp"

namespace excavision {
namespace {

constexpr double kDeg = M_PI / 180.0;
/// Orthogonality tolerance: the vertical pair is matched along image columns, so a baseline that
/// is off by angle a shifts its matches sideways by d*sin(a): 0.5 degree is ~1 px at d = 130 px.
constexpr double kMaxOrthogonalityErrorDeg = 0.5;

cv::Mat to_cv(const Eigen::Matrix3d& m) {
  cv::Mat c(3, 3, CV_64F);
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) c.at<double>(i, j) = m(i, j);
  return c;
}

Eigen::Matrix3d to_eigen(const cv::Mat& c) {
  cv::Mat d;
  c.convertTo(d, CV_64F);
  Eigen::Matrix3d m;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) m(i, j) = d.at<double>(i, j);
  return m;
}

cv::Mat dist_mat(const std::vector<double>& d) {
  if (d.empty()) return cv::Mat();
  return cv::Mat(d, true).reshape(1, 1);
}

bool no_distortion(const std::vector<double>& d) {
  for (double x : d)
    if (x != 0.0) return false;
  return true;
}

double angle_deg(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return std::acos(std::clamp(a.normalized().dot(b.normalized()), -1.0, 1.0)) / kDeg;
}

}  // namespace

Rig::Rig(std::vector<Camera> cams, std::vector<std::vector<double>> dist)
    : cameras(std::move(cams)), distortion(std::move(dist)) {
  if (distortion.empty()) distortion.resize(cameras.size());
  validate();
}

Eigen::Vector3d Rig::baseline(int k) const {
  const Camera& c0 = cameras.at(0);
  return c0.R_w2c * (cameras.at(k).center_world() - c0.center_world());
}

void Rig::validate() const {
  if (cameras.size() != 2 && cameras.size() != 3)
    throw InvalidInput("a stereo rig has 2 or 3 cameras (reference, horizontal[, vertical]), got " +
                       std::to_string(cameras.size()));
  if (!distortion.empty() && distortion.size() != cameras.size())
    throw InvalidInput("rig: one distortion vector per camera (or none), got " + std::to_string(distortion.size()));
  for (std::size_t k = 0; k < cameras.size(); ++k) {
    try {
      cameras[k].validate();
    } catch (const InvalidInput& e) {
      throw InvalidInput("rig camera " + std::to_string(k) + ": " + e.what());
    }
    if (cameras[k].width != cameras[0].width || cameras[k].height != cameras[0].height)
      throw InvalidInput("rig camera " + std::to_string(k) + " is " + std::to_string(cameras[k].width) + "x" +
                         std::to_string(cameras[k].height) + ", the reference " + std::to_string(cameras[0].width) +
                         "x" + std::to_string(cameras[0].height) + " (mismatched sizes)");
    if (!distortion.empty())
      for (double d : distortion[k])
        if (!std::isfinite(d)) throw InvalidInput("rig camera " + std::to_string(k) + ": non-finite distortion");
  }
  const Eigen::Vector3d b1 = baseline(1);
  if (!(b1.norm() > 1e-6)) throw InvalidInput("rig: camera 1 sits on the reference camera (zero baseline)");
  const double a1 = angle_deg(b1, Eigen::Vector3d::UnitX());
  if (a1 > 45.0)
    throw InvalidInput("rig: camera 1 must be offset along +x of the reference image (horizontal pair); its "
                       "baseline is " + std::to_string(a1) + " degrees from it");
  if (cameras.size() == 3) {
    const Eigen::Vector3d b2 = baseline(2);
    if (!(b2.norm() > 1e-6)) throw InvalidInput("rig: camera 2 sits on the reference camera (zero baseline)");
    const double a2 = angle_deg(b2, Eigen::Vector3d::UnitY());
    if (a2 > 45.0)
      throw InvalidInput("rig: camera 2 must be offset along +y of the reference image (vertical pair); its "
                         "baseline is " + std::to_string(a2) + " degrees from it");
    const double off = std::abs(90.0 - angle_deg(b1, b2));
    if (off > kMaxOrthogonalityErrorDeg)
      throw InvalidInput("rig: baselines not orthogonal: " + std::to_string(90.0 - off) + " degrees apart (L-shaped "
                         "rig needs 90 +- " + std::to_string(kMaxOrthogonalityErrorDeg) + ")");
  }
}

Rig Rig::from_opencv_file(const std::string& path) {
  cv::FileStorage fs;
  try {
    if (!fs.open(path, cv::FileStorage::READ)) throw FileFormatError(path, "cannot open as OpenCV FileStorage");
  } catch (const cv::Exception& e) {
    throw FileFormatError(path, std::string("not an OpenCV FileStorage file: ") + e.what());
  }
  auto mat = [&](std::initializer_list<const char*> names, bool required) {
    for (const char* n : names) {
      cv::Mat m;
      if (!fs[n].empty()) {
        fs[n] >> m;
        if (!m.empty()) return m;
      }
    }
    if (required) throw FileFormatError(path, std::string("missing matrix ") + *names.begin());
    return cv::Mat();
  };
  int w = 0, h = 0;
  if (!fs["image_width"].empty() && !fs["image_height"].empty()) {
    fs["image_width"] >> w;
    fs["image_height"] >> h;
  } else {
    cv::Mat s = mat({"image_size", "imageSize"}, false);
    if (s.total() != 2) throw FileFormatError(path, "missing image size (image_width/image_height or image_size)");
    s.convertTo(s, CV_64F);
    w = static_cast<int>(s.at<double>(0));
    h = static_cast<int>(s.at<double>(1));
  }
  auto vec = [](const cv::Mat& m) {
    std::vector<double> v;
    if (m.empty()) return v;
    cv::Mat d;
    m.convertTo(d, CV_64F);
    d = d.reshape(1, 1);
    v.assign(d.ptr<double>(0), d.ptr<double>(0) + d.total());
    return v;
  };
  auto t3 = [&](const cv::Mat& m, const char* what) {
    if (m.total() != 3) throw FileFormatError(path, std::string(what) + " must have 3 elements");
    const std::vector<double> v = vec(m);
    return Eigen::Vector3d(v[0], v[1], v[2]);
  };
  auto r33 = [&](const cv::Mat& m, const char* what) {
    if (m.rows != 3 || m.cols != 3) throw FileFormatError(path, std::string(what) + " must be 3x3");
    return to_eigen(m);
  };
  std::vector<Camera> cams;
  std::vector<std::vector<double>> dist;
  try {
    cams.emplace_back(r33(mat({"K1", "M1"}, true), "K1"), w, h);
    dist.push_back(vec(mat({"D1"}, false)));
    cams.emplace_back(r33(mat({"K2", "M2"}, true), "K2"), w, h, r33(mat({"R", "R12"}, true), "R"),
                      t3(mat({"T", "T12"}, true), "T"));
    dist.push_back(vec(mat({"D2"}, false)));
    const cv::Mat k3 = mat({"K3", "M3"}, false);
    if (!k3.empty()) {
      cams.emplace_back(r33(k3, "K3"), w, h, r33(mat({"R13", "R3"}, true), "R13"), t3(mat({"T13", "T3"}, true), "T13"));
      dist.push_back(vec(mat({"D3"}, false)));
    }
  } catch (const InvalidInput& e) {
    throw FileFormatError(path, e.what());
  }
  return Rig(cams, dist);
}

std::vector<cv::Mat> RectifiedRig::apply(const std::vector<cv::Mat>& images) const {
  if (aligned) return images;
  std::vector<cv::Mat> out(images.size());
  for (std::size_t k = 0; k < images.size(); ++k)
    cv::remap(images[k], out[k], map_x.at(k), map_y.at(k), cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar(0));
  return out;
}

RectifiedRig rectify(const Rig& rig) {
  rig.validate();
  const Camera& c0 = rig.cameras[0];
  RectifiedRig rr;
  rr.width = c0.width;
  rr.height = c0.height;
  const std::size_t n = rig.cameras.size();
  const auto dist = [&](std::size_t k) { return rig.distortion.empty() ? std::vector<double>{} : rig.distortion[k]; };
  std::vector<Eigen::Matrix3d> R_k0(n);  // reference camera frame -> camera k frame
  for (std::size_t k = 0; k < n; ++k) R_k0[k] = rig.cameras[k].R_w2c * c0.R_w2c.transpose();
  const Eigen::Vector3d b1 = rig.baseline(1);
  const Eigen::Vector3d b2 = n == 3 ? rig.baseline(2) : Eigen::Vector3d::Zero();

  bool aligned = true;
  for (std::size_t k = 0; k < n; ++k) {
    aligned = aligned && (R_k0[k] - Eigen::Matrix3d::Identity()).norm() < 1e-9 &&
              (rig.cameras[k].K - c0.K).norm() < 1e-9 && no_distortion(dist(k));
  }
  aligned = aligned && std::abs(b1.y()) < 1e-9 * b1.norm() && std::abs(b1.z()) < 1e-9 * b1.norm();
  if (n == 3) aligned = aligned && std::abs(b2.x()) < 1e-9 * b2.norm() && std::abs(b2.z()) < 1e-9 * b2.norm();
  rr.baseline_h_mm = b1.norm();
  rr.baseline_v_mm = n == 3 ? b2.norm() : 0.0;
  if (aligned) {
    rr.aligned = true;
    rr.K = c0.K;
    return rr;
  }
  const cv::Size size(c0.width, c0.height);
  std::vector<Eigen::Matrix3d> R_rect_k(n);  // camera k frame -> rectified frame
  if (n == 2) {
    // Binocular: OpenCV's rectification of the pair (Bouguet), zero disparity at infinity.
    const Eigen::Matrix3d R = R_k0[1];
    const Eigen::Vector3d t = rig.cameras[1].R_w2c * (c0.center_world() - rig.cameras[1].center_world());
    cv::Mat R1, R2, P1, P2, Q;
    cv::Mat T = (cv::Mat_<double>(3, 1) << t.x(), t.y(), t.z());
    cv::stereoRectify(to_cv(c0.K), dist_mat(dist(0)), to_cv(rig.cameras[1].K), dist_mat(dist(1)), size, to_cv(R), T, R1,
                      R2, P1, P2, Q, cv::CALIB_ZERO_DISPARITY, 0.0);
    R_rect_k[0] = to_eigen(R1);
    R_rect_k[1] = to_eigen(R2);
    rr.K = to_eigen(P1(cv::Rect(0, 0, 3, 3)));
    rr.baseline_h_mm = -P2.at<double>(0, 3) / P2.at<double>(0, 0);
    if (!(rr.baseline_h_mm > 0))
      throw InvalidInput("rig: after rectification camera 1 is not to the right of the reference camera");
  } else {
    // Trinocular: one rotation for all three (x = horizontal baseline, y = vertical baseline made
    // orthogonal), so both pairs share the rectified reference image.
    const Eigen::Vector3d ex = b1.normalized();
    const Eigen::Vector3d ey = (b2 - b2.dot(ex) * ex).normalized();
    const Eigen::Vector3d ez = ex.cross(ey);
    Eigen::Matrix3d R;
    R.row(0) = ex.transpose();
    R.row(1) = ey.transpose();
    R.row(2) = ez.transpose();
    for (std::size_t k = 0; k < n; ++k) R_rect_k[k] = R * R_k0[k].transpose();
    rr.K = c0.K;
    rr.baseline_v_mm = b2.dot(ey);
  }
  rr.R_rect_ref = R_rect_k[0];
  rr.map_x.resize(n);
  rr.map_y.resize(n);
  for (std::size_t k = 0; k < n; ++k)
    cv::initUndistortRectifyMap(to_cv(rig.cameras[k].K), dist_mat(dist(k)), to_cv(R_rect_k[k]), to_cv(rr.K), size,
                                CV_32FC1, rr.map_x[k], rr.map_y[k]);
  return rr;
}

RangeImage range_from_rig(const std::vector<cv::Mat>& images, const Rig& rig, const StereoConfig& config,
                          int threads) {
  Config whole;
  whole.stereo = config;
  whole.validate();
  const RectifiedRig rr = rectify(rig);
  if (images.size() != rig.cameras.size())
    throw InvalidInput("range_from_rig: " + std::to_string(images.size()) + " images for a rig of " +
                       std::to_string(rig.cameras.size()) + " cameras");
  for (std::size_t k = 0; k < images.size(); ++k) {
    const cv::Mat& im = images[k];
    if (im.empty()) throw InvalidInput("image " + std::to_string(k) + " is empty");
    if (im.type() != CV_8UC1) throw InvalidInput("image " + std::to_string(k) + " must be 8-bit grey");
    if (im.cols != rr.width || im.rows != rr.height)
      throw InvalidInput("image " + std::to_string(k) + " is " + std::to_string(im.cols) + "x" +
                         std::to_string(im.rows) +
                         ", its camera " + std::to_string(rr.width) + "x" + std::to_string(rr.height));
  }
  const std::vector<cv::Mat> rect = rr.apply(images);
  const double fx = rr.K(0, 0), fy = rr.K(1, 1), fb = fx * rr.baseline_h_mm;

  // z-depth in the rectified frame is z * (R r)_z for the reference ray r = K^-1 p (r_z = 1).
  const Eigen::Matrix3d Kinv = rig.cameras[0].K.inverse();
  cv::Mat tilt(rr.height, rr.width, CV_32F), qx(rr.height, rr.width, CV_32F), qy(rr.height, rr.width, CV_32F);
  double tmin = 1.0, tmax = 1.0;
  if (!rr.aligned) {
    tmin = std::numeric_limits<double>::infinity();
    tmax = -tmin;
    for (int v = 0; v < rr.height; ++v)
      for (int u = 0; u < rr.width; ++u) {
        const Eigen::Vector3d r = rr.R_rect_ref * (Kinv * Eigen::Vector3d(u, v, 1.0));
        if (!(r.z() > 1e-6)) throw InvalidInput("rig: rectification turns the reference view past 90 degrees");
        const Eigen::Vector3d q = rr.K * (r / r.z());
        tilt.at<float>(v, u) = static_cast<float>(r.z());
        qx.at<float>(v, u) = static_cast<float>(q.x());
        qy.at<float>(v, u) = static_cast<float>(q.y());
        tmin = std::min(tmin, r.z());
        tmax = std::max(tmax, r.z());
      }
  }
  int dmin = 0, nd = 0;
  disparity_range_for_depth(fb, config.min_depth_mm * tmin, config.max_depth_mm * tmax, dmin, nd);
  std::vector<StereoPair> pairs{{rect[1], PairDirection::Horizontal, 1.0}};
  if (rect.size() == 3) pairs.push_back({rect[2], PairDirection::Vertical, fy * rr.baseline_v_mm / fb});
  MatchOptions opt = match_options_from(config);
  opt.threads = threads;

  RangeImage out;
  out.disparity = match_multibaseline(rect[0], pairs, dmin, nd, opt);
  cv::Mat z_rect(out.disparity.size(), CV_32F);
  int nt = std::max(threads, 1);
#ifdef _OPENMP
  if (threads == 0) nt = omp_get_max_threads();
#endif
#pragma omp parallel for num_threads(nt) schedule(static)
  for (int v = 0; v < z_rect.rows; ++v) {
    const float* d = out.disparity.ptr<float>(v);
    float* z = z_rect.ptr<float>(v);
    for (int u = 0; u < z_rect.cols; ++u)
      z[u] = d[u] > 0.f ? static_cast<float>(fb / d[u]) : std::numeric_limits<float>::quiet_NaN();
  }
  if (rr.aligned) {
    out.depth_mm = z_rect;
  } else {
    // Back on the reference camera's own grid: nearest sample (no blending across silhouettes).
    cv::Mat zr;
    cv::remap(z_rect, zr, qx, qy, cv::INTER_NEAREST, cv::BORDER_CONSTANT,
              cv::Scalar(std::numeric_limits<float>::quiet_NaN()));
    out.depth_mm = zr / tilt;
  }
  cv::compare(out.depth_mm, out.depth_mm, out.valid, cv::CMP_EQ);
  return out;
}

}  // namespace excavision
