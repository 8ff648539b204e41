// Robust cylinder fitting to 3-D points (known or free radius), tolerating >= 50 % outliers.
// The robust identify method (issue 6) fits the catalog radius first: a known radius is far
// better conditioned on a one-sided, partly buried surface than a free conic/cylinder (DESIGN.md).
#pragma once
#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "excavision/types.hpp"

namespace excavision {

struct CylinderFitOptions {
  double radius_mm = 0.0;          ///< > 0: known radius (not estimated); 0: free radius
  double inlier_mm = 0.0;          ///< inlier band |dist - r|; 0 = automatic (3 % of r, >= 1 mm)
  int directions = 60;             ///< coarse axis directions tried (hemisphere lattice)
  int max_sample_points = 300;     ///< points used by the hypothesis search (the refinement
                                   ///< uses <= ~1500, the inliers and RMS all)
  int ransac_iterations = 25;      ///< per direction, circle hypotheses in the projected plane
  double min_radius_mm = 5.0;      ///< free radius: admissible range
  double max_radius_mm = 500.0;
  uint64_t seed = 1;               ///< deterministic sampling
};

struct Cylinder {
  Eigen::Vector3d point = Eigen::Vector3d::Zero();  ///< on the axis, nearest the inliers' centroid
  Eigen::Vector3d axis = Eigen::Vector3d::UnitZ();  ///< unit; sign: the larger |component| positive
  double radius_mm = 0.0;
  std::vector<int> inliers;                         ///< indices into the input points
  double rms_mm = 0.0;                              ///< RMS radial residual of the inliers
  double extent_min_mm = 0.0;                       ///< inliers' span along the axis from `point`
                                                    ///< (0.5 % / 99.5 % quantiles)
  double extent_max_mm = 0.0;
  int iterations = 0;                               ///< refinement iterations used
};

/// Fit a cylinder to N x 3 points. Throws InvalidInput for fewer than 6 finite points, non-finite
/// input (NaN rows are rejected: filter them first), a bad option, or degenerate geometry
/// (all points on a line or a point); NumericalError when no hypothesis has enough inliers.
Cylinder fit_cylinder(const PointsXYZ& points, const CylinderFitOptions& options = {});

/// Distance of each point to the axis line of `c`, minus its radius (signed radial residual).
Eigen::VectorXd cylinder_residuals(const Cylinder& c, const PointsXYZ& points);

namespace detail {
/// Tests only (this thread): bit 1 runs fit_cylinder's refinement through Eigen's unsupported
/// LevenbergMarquardt (QR of the m x 4 or m x 5 Jacobian) instead of small_lm's normal equations
/// (the same MINPACK algorithm: the same fit up to rounding); 0 = fast.
void set_cylinder_fit_reference(int flags);
}  // namespace detail

}  // namespace excavision
