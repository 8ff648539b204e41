// Axis estimation, the paper's method (paper Section 4.4; issue 6, deliverable 2).
//
// Faithful to the paper, including its weaknesses, so that its failures on inclined objects
// reproduce (DESIGN.md, "What the research found": the inertial axis of a one-sided surface is
// biased by 7-17 deg on inclined objects, and a 5-parameter conic on a part of an arc is far less
// precise than a circle of known radius). The robust method lives in identify.cpp.
//
//  1. inertial (PCA) axis of the object's 3-D points;
//  2. planes perpendicular to it every `AxisConfig::slice_step_mm`; the points within
//     `slice_half_width_mm` of a plane form its slice;
//  3. the paper's point selection: the slice point nearest the camera, and the slice points
//     within the object radius of it (measured in the slice plane);
//  4. a conic fit to the selected points in 2-D (`AxisConfig::conic_method`, Kanatani
//     renormalization by default, issue 5); slices whose conic is not an ellipse are dropped;
//  5. the ellipse centres back in 3-D; their PCA major axis is the object's principal axis.
#pragma once
#include <Eigen/Core>

#include <limits>
#include <string>
#include <vector>

#include "excavision/config.hpp"
#include "excavision/conic_fit.hpp"

namespace excavision {

/// Outcome of one slice, kept for figures and diagnostics.
enum class SliceStatus {
  Ellipse,       ///< fitted conic is an ellipse: its centre is used
  NotEllipse,    ///< fitted conic is a hyperbola/parabola/degenerate conic: dropped (paper 4.4)
  TooFewPoints,  ///< fewer than 5 selected points (a conic has 5 degrees of freedom): dropped
  FitFailed,     ///< the selected points are degenerate for a conic (e.g. collinear): dropped
};
std::string to_string(SliceStatus status);

struct PaperAxisSlice {
  /// Signed position of the slicing plane along the inertial axis, from the points' centroid (mm).
  double position_mm = 0.0;
  int num_slab_points = 0;      ///< points within the slab around the plane
  int num_selected_points = 0;  ///< of them, those kept by the paper's point selection
  /// The slab point nearest the camera (world, mm): the centre of the selection circle.
  Eigen::Vector3d nearest_point = Eigen::Vector3d::Zero();
  SliceStatus status = SliceStatus::TooFewPoints;
  /// Type of the fitted conic (Degenerate when no fit was made).
  ConicType conic_type = ConicType::Degenerate;
  bool is_ellipse = false;
  /// The conic iteration converged (Conic::converged); a non-converged ellipse is still used, as
  /// the paper has no such test.
  bool converged = false;
  /// Ellipse centre in the slice plane's (u, v) coordinates and in the world (mm); NaN unless an
  /// ellipse.
  Eigen::Vector2d center_2d = Eigen::Vector2d::Constant(std::numeric_limits<double>::quiet_NaN());
  Eigen::Vector3d center_world = Eigen::Vector3d::Constant(std::numeric_limits<double>::quiet_NaN());
  /// Semi-major, semi-minor axis (mm) and major-axis angle from u (rad); NaN unless an ellipse.
  Eigen::Vector2d semi_axes = Eigen::Vector2d::Constant(std::numeric_limits<double>::quiet_NaN());
  double angle = std::numeric_limits<double>::quiet_NaN();
};

struct PaperAxisResult {
  /// True when >= 2 slices gave an ellipse and the principal axis is defined. False is the
  /// paper's "no axis" outcome (a defined result, see `reason`), not an error.
  bool found = false;
  /// Empty when found; otherwise why no axis was found.
  std::string reason;
  /// Principal axis: the centroid of the ellipse centres and the unit PCA major direction of the
  /// centres, oriented to agree with `inertial_direction`. NaN when not found.
  Eigen::Vector3d point = Eigen::Vector3d::Constant(std::numeric_limits<double>::quiet_NaN());
  Eigen::Vector3d direction = Eigen::Vector3d::Constant(std::numeric_limits<double>::quiet_NaN());
  /// Initial inertial axis: centroid of all points and unit PCA major direction (sign: its largest
  /// component is positive), with the three PCA eigenvalues (mm², descending).
  Eigen::Vector3d inertial_point = Eigen::Vector3d::Zero();
  Eigen::Vector3d inertial_direction = Eigen::Vector3d::UnitX();
  Eigen::Vector3d inertial_eigenvalues = Eigen::Vector3d::Zero();
  /// Orthonormal basis of the slicing planes (perpendicular to the inertial direction); the 2-D
  /// slice coordinates are ((p - plane point)·u, (p - plane point)·v). v points towards the
  /// camera as far as it can.
  Eigen::Vector3d plane_u = Eigen::Vector3d::UnitY();
  Eigen::Vector3d plane_v = Eigen::Vector3d::UnitZ();
  std::vector<PaperAxisSlice> slices;  ///< in order of position
  int num_slices_used = 0;             ///< ellipse slices whose centres gave the axis
  int num_points = 0;                  ///< input points
};

/// The paper's axis estimation (Section 4.4) on one object's world points (mm).
/// `camera_centre_world`: the camera centre (for the nearest-point selection); `radius_mm`: the
/// object radius (catalog calibre / 2) for the selection circle. Uses cfg.slice_step_mm,
/// cfg.slice_half_width_mm and cfg.conic_method (cfg.method is not consulted: this is the
/// "paper" method whatever it says).
/// Throws InvalidInput on: no points, a non-finite point or camera centre, radius not finite and
/// > 0, bad slice step/half-width or unknown conic method, all points coincident (no inertial
/// axis), or more slices than 1e6 (a step absurdly small for the extent).
PaperAxisResult paper_axis(const std::vector<Eigen::Vector3d>& points_world,
                           const Eigen::Vector3d& camera_centre_world, double radius_mm,
                           const AxisConfig& cfg = {});

}  // namespace excavision
