#include "excavision/camera.hpp"

#include <Eigen/LU>

#include <cmath>
#include <sstream>

#include "excavision/errors.hpp"

namespace excavision {

Camera::Camera(const Eigen::Matrix3d& K_, int width_, int height_, const Eigen::Matrix3d& R,
               const Eigen::Vector3d& t)
    : K(K_), width(width_), height(height_), R_w2c(R), t_w2c(t) {
  validate();
}

void Camera::validate() const {
  if (width <= 0 || height <= 0) {
    std::ostringstream s;
    s << "camera size must be positive, got " << width << "x" << height;
    throw InvalidInput(s.str());
  }
  if (!K.allFinite()) throw InvalidInput("camera K has non-finite entries");
  if (!(K(0, 0) > 0.0) || !(K(1, 1) > 0.0)) throw InvalidInput("camera K: fx and fy must be > 0");
  if (K(1, 0) != 0.0 || K(2, 0) != 0.0 || K(2, 1) != 0.0 || K(2, 2) != 1.0)
    throw InvalidInput("camera K must be upper triangular with K[2] = (0, 0, 1)");
  if (!R_w2c.allFinite() || !t_w2c.allFinite())
    throw InvalidInput("camera extrinsics R_w2c/t_w2c have non-finite entries");
  const double orth = (R_w2c.transpose() * R_w2c - Eigen::Matrix3d::Identity()).norm();
  if (orth > 1e-6 || R_w2c.determinant() < 0.0) {
    std::ostringstream s;
    s << "camera R_w2c is not a rotation (|R^T R - I| = " << orth << ", det = " << R_w2c.determinant()
      << ")";
    throw InvalidInput(s.str());
  }
}

Eigen::Vector2d Camera::project(const Eigen::Vector3d& p) const {
  if (!(p.z() > 0.0)) throw InvalidInput("project: point is not in front of the camera (z <= 0)");
  return {fx() * p.x() / p.z() + K(0, 1) * p.y() / p.z() + cx(), fy() * p.y() / p.z() + cy()};
}

Eigen::Vector3d Camera::backproject(double u, double v, double z_mm) const {
  const double y = (v - cy()) / fy();
  const double x = (u - cx() - K(0, 1) * y) / fx();
  return {x * z_mm, y * z_mm, z_mm};
}

Eigen::Vector3d Camera::ray(double u, double v) const { return backproject(u, v, 1.0).normalized(); }

Camera Camera::paper_rig(double height_mm) {
  if (!(height_mm > 0.0) || !std::isfinite(height_mm))
    throw InvalidInput("paper_rig: height_mm must be finite and > 0");
  Eigen::Matrix3d K;
  // f = 3.8 mm with 7.4 um pixels = 513.5 px; principal point at the image centre.
  K << 513.5, 0.0, 319.5, 0.0, 513.5, 239.5, 0.0, 0.0, 1.0;
  Eigen::Matrix3d R;
  // Looking straight down: camera x = world x, camera y = world -y, camera z = world -z.
  R << 1, 0, 0, 0, -1, 0, 0, 0, -1;
  const Eigen::Vector3d t = -R * Eigen::Vector3d(0.0, 0.0, height_mm);
  return Camera(K, 640, 480, R, t);
}

}  // namespace excavision
