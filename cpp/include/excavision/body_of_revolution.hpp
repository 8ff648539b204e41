// Catalog model: a body of revolution given by its profile r(z), model frame of CONTRACT §2
// (symmetry axis +z, origin at the centre of the base, nose towards +z).
#pragma once
#include <Eigen/Core>
#include <string>
#include <vector>

namespace excavision {

struct ProfilePoint {
  double z_mm = 0.0;
  double r_mm = 0.0;
};

struct BodyOfRevolution {
  int id = 0;                       ///< BOP obj_id (> 0, unique in a catalog)
  std::string name;
  double calibre_mm = 0.0;
  std::vector<ProfilePoint> profile;  ///< z non-decreasing from 0 (base) to the tip, r >= 0
  double alpha_axial_m3 = 0.0;      ///< metal-finder induced-dipole polarizabilities; 0 = derive
  double alpha_transverse_m3 = 0.0;

  /// Throws InvalidInput naming the model and the problem (id <= 0, fewer than 2 points,
  /// non-finite values, z not starting at 0, z decreasing, r < 0, zero length, calibre <= 0).
  void validate() const;
  double length_mm() const;      ///< z of the last profile point
  double max_radius_mm() const;
  /// Piecewise-linear radius at height z (0 outside [0, length]). At a step (equal z) the
  /// larger radius is returned.
  double radius_at(double z_mm) const;
  /// dr/dz at z (0 outside; the slope of the segment containing z).
  double slope_at(double z_mm) const;
  /// Surface triangle mesh: `segments` around the axis, one ring per profile point,
  /// flat caps where r > 0 at the ends. Vertices in the model frame (mm).
  void tessellate(int segments, std::vector<Eigen::Vector3d>& vertices,
                  std::vector<Eigen::Vector3i>& faces) const;
};

/// The built-in catalog: the 75 mm and 90 mm shells (single source of truth for C++ and Python).
std::vector<BodyOfRevolution> builtin_catalog();
/// Validates every model and that ids and names are unique; throws InvalidInput otherwise.
void validate_catalog(const std::vector<BodyOfRevolution>& models);

}  // namespace excavision
