// The stereo rig (paper Section 2: Digiclops three-eye camera, L-shaped baselines) and the range
// image it gives (paper 4.2: range by triangulation wherever at least two cameras see the point).
#pragma once
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "excavision/camera.hpp"
#include "excavision/config.hpp"
#include "excavision/stereo.hpp"

namespace excavision {

/// Two (binocular) or three cameras: 0 = reference (the range image's camera), 1 = horizontal
/// (offset along the reference image x axis), 2 = vertical (offset along the image y axis).
struct Rig {
  std::vector<Camera> cameras;
  /// OpenCV distortion coefficients per camera (k1 k2 p1 p2 [k3 ...]); empty = none.
  std::vector<std::vector<double>> distortion;

  Rig() = default;
  Rig(std::vector<Camera> cameras, std::vector<std::vector<double>> distortion = {});

  /// Throws InvalidInput: wrong count, bad camera, mismatched sizes, zero baseline, the horizontal
  /// baseline not along +x of the reference image after rectification is possible (pointing
  /// backwards / along the optical axis), baselines not orthogonal (> 0.5 degree off).
  void validate() const;
  /// Centre of camera k in the reference camera frame (mm): the baseline vector.
  Eigen::Vector3d baseline(int k) const;

  /// OpenCV FileStorage (YAML or XML) as written by stereoCalibrate-based tools: K1|M1, D1, K2|M2, D2,
  /// R, T (x2 = R x1 + T), optionally K3|M3, D3, R13, T13 for the vertical camera, and the size
  /// as image_width + image_height or image_size [w, h]. World = camera 1 (reference) frame.
  static Rig from_opencv_file(const std::string& path);
};

/// Common rectification: every camera is turned (virtually) to one orientation whose x axis is the
/// horizontal baseline and y axis the vertical one, with one intrinsic matrix, so camera 1 sees a
/// reference pixel at u - d and camera 2 at v - d * (B2 / B1). With one rotation for both pairs the
/// costs stay on one reference grid, as the multiple-baseline sum needs. Binocular rigs use
/// cv::stereoRectify.
struct RectifiedRig {
  bool aligned = false;             ///< cameras already rectified: no warping at all
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();  ///< intrinsics of all rectified images
  Eigen::Matrix3d R_rect_ref = Eigen::Matrix3d::Identity();  ///< reference camera frame -> rectified
  double baseline_h_mm = 0.0, baseline_v_mm = 0.0;  ///< 0 when the camera is absent
  int width = 0, height = 0;
  std::vector<cv::Mat> map_x, map_y;  ///< per camera, CV_32F (empty when aligned)
  /// Rectified images (remap, linear) from the raw ones; the raw ones when aligned.
  std::vector<cv::Mat> apply(const std::vector<cv::Mat>& images) const;
};
RectifiedRig rectify(const Rig& rig);

struct RangeImage {
  cv::Mat depth_mm;   ///< CV_32F z-depth in the reference camera, NaN invalid
  cv::Mat valid;      ///< CV_8U 255 where depth_mm is finite
  cv::Mat disparity;  ///< CV_32F on the rectified reference grid (horizontal-pair px), NaN invalid
};

/// Paper 4.1-4.2: rectify, multiple-baseline SAD over the depth range of the configuration, and
/// z = f B / d back on the reference camera's own pixel grid.
RangeImage range_from_rig(const std::vector<cv::Mat>& images, const Rig& rig, const StereoConfig& config,
                          int threads = 0);

}  // namespace excavision
