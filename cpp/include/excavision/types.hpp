// Value types shared by every stage: depth image, point cloud, detection.
#pragma once
#include <Eigen/Core>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "excavision/pose.hpp"

namespace excavision {

/// Depth image: cv::Mat of CV_32FC1, z-depth in mm in the camera frame, NaN = invalid.
using DepthImage = cv::Mat;
/// Throws InvalidInput unless `depth` is a non-empty CV_32FC1 image whose valid pixels are
/// finite and > 0 (NaN marks invalid; inf, negative and zero are rejected).
void validate_depth(const cv::Mat& depth);

/// N x 3 points in mm, row-major so that numpy (N, 3) arrays map onto it without a copy.
using PointsXYZ = Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>;

/// An organised or unorganised cloud as read from a PCD/PLY file.
struct LabeledCloud {
  PointsXYZ points;             ///< NaN rows for missing points of organised clouds
  std::vector<uint32_t> labels; ///< empty when the file has no label field
  int width = 0;                ///< organised: image width; unorganised: number of points
  int height = 1;               ///< organised: image height; unorganised: 1
  bool organized() const { return height > 1; }
};

/// A pose of the hidden part that the camera cannot settle (issue 8's hypotheses).
struct PoseCandidate {
  Eigen::Vector3d position_mm = Eigen::Vector3d::Zero();  ///< world, model centre
  Eigen::Vector3d axis = Eigen::Vector3d::UnitX();       ///< world, unit, base -> nose
  double weight = 0.0;
  int obj_id = 0;  ///< catalog type of this candidate (the detection's, or a runner-up type's)
};

struct Observability {
  bool axial = true;      ///< slide along the axis is determined (an end or profile slope in view)
  bool nose_sign = true;  ///< which way the nose points is determined
};

struct Detection {
  int obj_id = 0;
  std::string name;
  double score = 0.0;
  Pose pose_m2c;                                          ///< model-to-camera (BOP)
  Eigen::Vector3d position_mm = Eigen::Vector3d::Zero();  ///< world, model centre (half-way)
  Eigen::Vector3d axis = Eigen::Vector3d::UnitX();        ///< world, unit, base -> nose
  /// World position (3) + axis direction (2, tangent plane), mm and rad.
  Eigen::Matrix<double, 5, 5> covariance = Eigen::Matrix<double, 5, 5>::Zero();
  Observability observable;
  std::vector<PoseCandidate> candidates;
  /// Admissible slide of the model centre along the axis (mm, relative to position_mm); a
  /// zero-width interval when the slide is observable.
  double axial_min_mm = 0.0;
  double axial_max_mm = 0.0;
  double type_confidence = 1.0;  ///< posterior of this type among the catalog types
  int runner_up_obj_id = 0;      ///< 0 when the catalog has one type
  double runner_up_confidence = 0.0;
  int segment_label = 0;         ///< label of the segment this detection explains
  int pixels = 0;                ///< valid depth pixels of that segment
  double rms_mm = 0.0;           ///< RMS radial residual of the fit
};

}  // namespace excavision
