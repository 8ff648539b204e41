// Pinhole camera in the OpenCV convention (x right, y down, z forward), with its extrinsics
// relative to the world (pit) frame of CONTRACT §2 (x, y horizontal, z up, mm).
#pragma once
#include <Eigen/Core>

namespace excavision {

struct Camera {
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();
  int width = 0;
  int height = 0;
  /// World-to-camera rotation and translation: x_cam = R_w2c * x_world + t_w2c (mm).
  Eigen::Matrix3d R_w2c = Eigen::Matrix3d::Identity();
  Eigen::Vector3d t_w2c = Eigen::Vector3d::Zero();

  Camera() = default;
  Camera(const Eigen::Matrix3d& K_, int width_, int height_,
         const Eigen::Matrix3d& R = Eigen::Matrix3d::Identity(),
         const Eigen::Vector3d& t = Eigen::Vector3d::Zero());

  /// Throws InvalidInput when K, size or extrinsics are not a usable camera
  /// (non-finite, f <= 0, K[2] != (0,0,1), size <= 0, R not a rotation).
  void validate() const;

  double fx() const { return K(0, 0); }
  double fy() const { return K(1, 1); }
  double cx() const { return K(0, 2); }
  double cy() const { return K(1, 2); }

  /// Camera centre in world coordinates (mm).
  Eigen::Vector3d center_world() const { return -R_w2c.transpose() * t_w2c; }
  Eigen::Vector3d world_to_camera(const Eigen::Vector3d& p_world) const { return R_w2c * p_world + t_w2c; }
  Eigen::Vector3d camera_to_world(const Eigen::Vector3d& p_cam) const { return R_w2c.transpose() * (p_cam - t_w2c); }
  /// Pixel (u, v) of a camera-frame point; z must be > 0.
  Eigen::Vector2d project(const Eigen::Vector3d& p_cam) const;
  /// Camera-frame point at pixel (u, v) with z-depth z_mm.
  Eigen::Vector3d backproject(double u, double v, double z_mm) const;
  /// Unit ray direction in the camera frame through pixel (u, v).
  Eigen::Vector3d ray(double u, double v) const;

  /// The paper's rig: 700 mm above the soil looking straight down, 640x480, f = 513.5 px.
  /// Image x points along world +x, image y along world -y (so z_cam = -z_world + height).
  static Camera paper_rig(double height_mm = 700.0);
};

}  // namespace excavision
