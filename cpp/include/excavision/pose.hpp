// Rigid transform model-to-camera (R, t in mm), as in BOP.
#pragma once
#include <Eigen/Core>
#include <Eigen/Geometry>

namespace excavision {

struct Pose {
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d t = Eigen::Vector3d::Zero();

  Eigen::Vector3d apply(const Eigen::Vector3d& p) const { return R * p + t; }
  Pose inverse() const { return {R.transpose(), -(R.transpose() * t)}; }
  /// (this ∘ other): first other, then this.
  Pose operator*(const Pose& o) const { return {R * o.R, R * o.t + t}; }
  /// Throws InvalidInput unless R is a proper rotation (|RᵀR − I| < tol, det > 0) and all finite.
  void validate(double tol = 1e-6) const;

  /// The pose of a body of revolution whose base centre is at `base` and whose symmetry axis
  /// (model +z) points along `axis` (any length > 0). Roll is fixed by a deterministic choice.
  static Pose from_axis(const Eigen::Vector3d& base, const Eigen::Vector3d& axis);
};

/// Paper angles of a world-frame axis direction: θ = inclination above the horizontal plane,
/// φ = heading from world +x towards +y (radians).
struct AxisAngles {
  double theta = 0.0;
  double phi = 0.0;
};
AxisAngles axis_angles(const Eigen::Vector3d& axis_world);
Eigen::Vector3d axis_from_angles(double theta, double phi);

}  // namespace excavision
