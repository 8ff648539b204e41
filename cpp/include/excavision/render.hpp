// Scene renderer of the simulator (issue 3): ray casting of a pinhole camera against a soil
// height field z = h(x, y) and bodies of revolution placed in the world (pit) frame of CONTRACT §2.
// Every surface is intersected exactly (bodies: one cone/cylinder frustum per profile segment plus
// flat caps, closed-form quadratics; soil: ray march + Illinois refinement on the bilinear
// field), and the nearest hit wins, so soil hides the buried parts of the bodies by itself.
#pragma once
#include <Eigen/Core>
#include <opencv2/core.hpp>

#include <cstdint>
#include <vector>

#include "excavision/body_of_revolution.hpp"
#include "excavision/camera.hpp"
#include "excavision/pose.hpp"
#include "excavision/types.hpp"

namespace excavision {

/// Soil surface z = h(x, y) in the world frame (mm) sampled on a regular grid: sample (row j,
/// col i) sits at x = x0_mm + i * step_mm, y = y0_mm + j * step_mm. Bilinear in between; outside
/// the grid the border value continues (the soil never ends).
struct HeightField {
  cv::Mat z_mm;  ///< CV_64FC1, rows along world y, columns along world x, at least 2 x 2
  double x0_mm = 0.0;
  double y0_mm = 0.0;
  double step_mm = 1.0;

  HeightField() = default;
  HeightField(cv::Mat z, double x0, double y0, double step);
  /// Throws InvalidInput unless z is a finite CV_64FC1 grid of >= 2 x 2 samples and step > 0.
  void validate() const;
  double height_at(double x_mm, double y_mm) const;
  /// Upward unit normal (-dh/dx, -dh/dy, 1) normalised, from the bilinear patch at (x, y).
  Eigen::Vector3d normal_at(double x_mm, double y_mm) const;
  double min_mm() const { return min_; }
  double max_mm() const { return max_; }
  /// Highest sample of block (bi, bj) of kBlock x kBlock cells (borders included): the ray
  /// march skips the space above it.
  static constexpr int kBlock = 8;
  double block_max(int bi, int bj) const { return block_max_.at<double>(bj, bi); }
  bool has_blocks() const { return !block_max_.empty(); }

 private:
  double min_ = 0.0, max_ = 0.0;
  cv::Mat block_max_;
};

/// One catalog body placed in the world by its model-to-world pose.
struct PlacedBody {
  BodyOfRevolution model;
  Pose model_to_world;
};

struct RenderScene {
  bool has_soil = true;
  HeightField soil;
  std::vector<PlacedBody> bodies;
  /// Throws InvalidInput on an invalid height field, model or pose.
  void validate() const;
};

/// The nearest surface along a ray. label: 0 = soil, k = body index + 1, -1 = nothing hit.
struct RayHit {
  double t = 0.0;  ///< ray parameter: point = origin + t * direction (direction not normalised)
  int label = -1;
  Eigen::Vector3d point_world = Eigen::Vector3d::Zero();
  Eigen::Vector3d normal_world = Eigen::Vector3d::UnitZ();  ///< outward unit normal
  Eigen::Vector3d point_model = Eigen::Vector3d::Zero();    ///< bodies only: hit in the model frame
};

/// Exact ray vs. a body of revolution given in its model frame (origin o, direction d, both in
/// the model frame). Returns true and the smallest t > t_min (and the outward model-frame normal)
/// when the ray meets the surface.
bool intersect_body_model(const BodyOfRevolution& model, const Eigen::Vector3d& o, const Eigen::Vector3d& d,
                          double t_min, double& t, Eigen::Vector3d& normal_model);
/// Ray vs. the soil height field: smallest t in (t_min, t_max) where the ray goes below h.
bool intersect_soil(const HeightField& soil, const Eigen::Vector3d& o, const Eigen::Vector3d& d, double t_min,
                    double t_max, double& t);
/// Nearest hit of one ray in the scene (world frame); the normal is filled only when asked.
RayHit cast_ray(const RenderScene& scene, const Eigen::Vector3d& origin_world, const Eigen::Vector3d& dir_world,
                double t_min = 1e-9, bool with_normal = true);
/// Batch of rays (world frame, OpenMP): t (NaN = miss) and label (-1 miss, 0 soil, k body k-1).
/// Throws InvalidInput on mismatched sizes, non-finite rays or an invalid scene.
void cast_rays(const RenderScene& scene, const PointsXYZ& origins_world, const PointsXYZ& dirs_world,
               Eigen::VectorXd& t, Eigen::VectorXi& label);

struct RenderOutput {
  cv::Mat depth_mm;       ///< CV_32FC1 z-depth in the camera frame, NaN where nothing is hit
  cv::Mat labels;         ///< CV_32SC1: 0 = soil or nothing, k = body index + 1
  cv::Mat points_world;   ///< CV_32FC3 hit points (world mm), NaN where nothing; only with geometry
  cv::Mat normals_world;  ///< CV_32FC3 outward unit normals (world); only with geometry
};

/// Ray casts every pixel centre (u = column, v = row) of the camera (OpenMP over rows).
/// Throws InvalidInput on an invalid camera or scene, when the camera centre is below the soil,
/// and when no pixel sees anything (a camera that looks away from the scene).
RenderOutput render(const Camera& camera, const RenderScene& scene, bool with_geometry = false);

/// Procedural texture and Lambertian shading of the trinocular renders. The grey of a surface
/// point depends on the point alone (soil texture in world coordinates, rusty metal texture in
/// the model frame so that it moves with the body), never on the view: the three cameras see
/// the same grey at the same point, as a matte scene does.
struct ShadingParams {
  std::uint64_t seed = 1;
  Eigen::Vector3d light_dir_world = Eigen::Vector3d(0.3, -0.2, 1.0).normalized();  ///< towards the light
  double ambient = 0.35;
  double diffuse = 0.65;
  double soil_albedo = 0.55;
  double soil_contrast = 0.45;   ///< relative amplitude of the soil texture
  double steel_albedo = 0.60;
  double rust_albedo = 0.32;
  double metal_contrast = 0.35;  ///< relative amplitude of the fine texture on the metal
  double rust_scale_mm = 25.0;   ///< size of the rust patches
  double texture_scale_mm = 3.0; ///< finest lattice spacing of the value noise
  int octaves = 4;
  double background = 0.0;       ///< grey where a ray hits nothing
  void validate() const;
};

/// Noise-free grey image (CV_32FC1, 0..255) of the camera; sensor noise is added by the caller.
cv::Mat render_gray(const Camera& camera, const RenderScene& scene, const ShadingParams& shading);

/// fBm value noise in [-1, 1] at a 3-D point (lattice spacing `scale_mm` at the finest octave).
double fbm_noise(const Eigen::Vector3d& p_mm, double scale_mm, int octaves, std::uint64_t seed);

}  // namespace excavision
