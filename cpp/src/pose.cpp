#include "excavision/pose.hpp"

#include <Eigen/LU>

#include <cmath>
#include <sstream>

#include "excavision/errors.hpp"

namespace excavision {

void Pose::validate(double tol) const {
  if (!R.allFinite() || !t.allFinite()) throw InvalidInput("pose has non-finite entries");
  const double orth = (R.transpose() * R - Eigen::Matrix3d::Identity()).norm();
  if (orth > tol || R.determinant() < 0.0) {
    std::ostringstream s;
    s << "pose R is not a rotation (|R^T R - I| = " << orth << ")";
    throw InvalidInput(s.str());
  }
}

Pose Pose::from_axis(const Eigen::Vector3d& base, const Eigen::Vector3d& axis) {
  const double n = axis.norm();
  if (!base.allFinite() || !axis.allFinite() || !(n > 0.0))
    throw InvalidInput("Pose::from_axis: base and axis must be finite and the axis non-zero");
  const Eigen::Vector3d z = axis / n;
  // Deterministic roll: model x is the direction of the world/camera axis least aligned with z,
  // orthogonalised. Roll is never observable and never scored.
  Eigen::Vector3d helper = Eigen::Vector3d::UnitX();
  if (std::abs(z.x()) > 0.9) helper = Eigen::Vector3d::UnitY();
  const Eigen::Vector3d x = (helper - helper.dot(z) * z).normalized();
  const Eigen::Vector3d y = z.cross(x);
  Pose p;
  p.R.col(0) = x;
  p.R.col(1) = y;
  p.R.col(2) = z;
  p.t = base;
  return p;
}

AxisAngles axis_angles(const Eigen::Vector3d& a) {
  const double n = a.norm();
  if (!a.allFinite() || !(n > 0.0)) throw InvalidInput("axis_angles: axis must be finite, non-zero");
  const Eigen::Vector3d u = a / n;
  AxisAngles out;
  out.theta = std::asin(std::max(-1.0, std::min(1.0, u.z())));
  out.phi = std::atan2(u.y(), u.x());
  return out;
}

Eigen::Vector3d axis_from_angles(double theta, double phi) {
  if (!std::isfinite(theta) || !std::isfinite(phi)) throw InvalidInput("axis_from_angles: non-finite angle");
  return {std::cos(theta) * std::cos(phi), std::cos(theta) * std::sin(phi), std::sin(theta)};
}

}  // namespace excavision
