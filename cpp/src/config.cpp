#include "excavision/config.hpp"

#include <cmath>
#include <sstream>

#include "excavision/errors.hpp"

namespace excavision {
namespace {

void require(bool ok, const std::string& field, const std::string& why) {
  if (!ok) throw InvalidInput("config " + field + ": " + why);
}

}  // namespace

void Config::validate() const {
  require(segment.method == "paper" || segment.method == "markers", "segment.method",
          "must be 'paper' or 'markers', got '" + segment.method + "'");
  require(segment.nearest_fraction > 0.0 && segment.nearest_fraction <= 1.0, "segment.nearest_fraction",
          "must be in (0, 1]");
  require(segment.min_seed_area_px >= 1, "segment.min_seed_area_px", "must be >= 1");
  require(segment.max_area_step_px >= 1, "segment.max_area_step_px", "must be >= 1");
  require(std::isfinite(segment.min_growth_mm) && segment.min_growth_mm >= 0.0, "segment.min_growth_mm",
          "must be finite and >= 0");
  require(std::isfinite(segment.level_step_mm) && segment.level_step_mm > 0.0, "segment.level_step_mm",
          "must be finite and > 0");
  require(segment.connectivity == 4 || segment.connectivity == 8, "segment.connectivity", "must be 4 or 8");
  require(segment.smoothing_radius_px >= 0, "segment.smoothing_radius_px", "must be >= 0");
  require(segment.min_region_area_px >= 1, "segment.min_region_area_px", "must be >= 1");
  require(segment.seed_rule == "soil_height" || segment.seed_rule == "nearest_fraction", "segment.seed_rule",
          "must be 'soil_height' or 'nearest_fraction', got '" + segment.seed_rule + "'");
  require(std::isfinite(segment.min_seed_height_mm) && segment.min_seed_height_mm > 0.0,
          "segment.min_seed_height_mm", "must be finite and > 0");
  require(segment.soil_window_px >= 0, "segment.soil_window_px", "must be >= 0");
  require(std::isfinite(segment.soil_window_mm) && segment.soil_window_mm >= 0.0, "segment.soil_window_mm",
          "must be finite and >= 0");
  require(std::isfinite(segment.background_height_mm), "segment.background_height_mm", "must be finite");
  require(std::isfinite(segment.min_object_height_mm), "segment.min_object_height_mm", "must be finite");
  require(std::isfinite(segment.min_elongated_height_mm) && segment.min_elongated_height_mm >= 0.0,
          "segment.min_elongated_height_mm", "must be finite and >= 0");
  require(std::isfinite(segment.jump_mm) && segment.jump_mm >= 0.0, "segment.jump_mm", "must be finite and >= 0");
  require(segment.fill_invalid_px >= 0, "segment.fill_invalid_px", "must be >= 0");
  require(segment.border_band_px >= 0, "segment.border_band_px", "must be >= 0");
  require(axis.method == "robust" || axis.method == "paper", "axis.method",
          "must be 'robust' or 'paper', got '" + axis.method + "'");
  require(std::isfinite(axis.slice_step_mm) && axis.slice_step_mm > 0.0, "axis.slice_step_mm", "must be > 0");
  require(std::isfinite(axis.slice_half_width_mm) && axis.slice_half_width_mm > 0.0, "axis.slice_half_width_mm",
          "must be > 0");
  static const char* conics[] = {"ls", "taubin", "renormalization", "hyper", "fns", "geometric", "circle"};
  bool known = false;
  for (const char* c : conics) known = known || axis.conic_method == c;
  require(known, "axis.conic_method", "unknown conic method '" + axis.conic_method + "'");
  require(stereo.block_size >= 3 && stereo.block_size % 2 == 1, "stereo.block_size", "must be odd and >= 3");
  require(std::isfinite(stereo.min_depth_mm) && stereo.min_depth_mm > 0.0, "stereo.min_depth_mm", "must be > 0");
  require(std::isfinite(stereo.max_depth_mm) && stereo.max_depth_mm > stereo.min_depth_mm, "stereo.max_depth_mm",
          "must be > stereo.min_depth_mm");
  require(stereo.subpixel == "equiangular" || stereo.subpixel == "parabola" || stereo.subpixel == "none",
          "stereo.subpixel", "must be 'equiangular', 'parabola' or 'none'");
  require(std::isfinite(match.noise_mm) && match.noise_mm > 0.0, "match.noise_mm", "must be > 0");
  require(std::isfinite(match.slide_step_mm) && match.slide_step_mm > 0.0, "match.slide_step_mm", "must be > 0");
  require(std::isfinite(match.correlation_px) && match.correlation_px >= 1.0, "match.correlation_px", "must be >= 1");
  require(match.min_segment_px >= 6, "match.min_segment_px", "must be >= 6");
  require(match.window_margin_px >= 0, "match.window_margin_px", "must be >= 0");
  require(std::isfinite(match.axial_observable_mm) && match.axial_observable_mm > 0.0, "match.axial_observable_mm",
          "must be > 0");
  require(match.min_explained >= 0.0 && match.min_explained <= 1.0, "match.min_explained", "must be in [0, 1]");
  require(std::isfinite(match.min_protrusion_mm), "match.min_protrusion_mm", "must be finite");
  require(std::isfinite(match.type_candidate_min) && match.type_candidate_min >= 0.0 && match.type_candidate_min <= 1.0,
          "match.type_candidate_min", "must be in [0, 1]");
  require(std::isfinite(match.min_elongated_protrusion_mm) && match.min_elongated_protrusion_mm >= 0.0,
          "match.min_elongated_protrusion_mm", "must be finite and >= 0");
  require(std::isfinite(match.model_floor_mm) && match.model_floor_mm >= 0.0, "match.model_floor_mm", "must be >= 0");
  require(match.gls_max_px >= 0, "match.gls_max_px", "must be >= 0");
  require(std::isfinite(match.gls_white_fraction) && match.gls_white_fraction > 0.0, "match.gls_white_fraction",
          "must be > 0");
  require(std::isfinite(match.model_floor_deg) && match.model_floor_deg >= 0.0, "match.model_floor_deg",
          "must be >= 0");
  require(std::isfinite(match.min_in_view_fraction) && match.min_in_view_fraction >= 0.0 && match.min_in_view_fraction <= 1.0,
          "match.min_in_view_fraction", "must be in [0, 1]");
  require(match.normal_half_window_px >= 1 && match.normal_half_window_px <= 50, "match.normal_half_window_px",
          "must be in [1, 50]");
  require(stereo.prefilter == "sobel" || stereo.prefilter == "none", "stereo.prefilter", "must be 'sobel' or 'none'");
  require(stereo.support_windows == "centred" || stereo.support_windows == "shiftable" ||
              stereo.support_windows == "multiple",
          "stereo.support_windows", "must be 'centred', 'shiftable' or 'multiple'");
  require(stereo.prefilter_cap >= 1 && stereo.prefilter_cap <= 127, "stereo.prefilter_cap", "must be in [1, 127]");
  require(stereo.texture_threshold >= 0, "stereo.texture_threshold", "must be >= 0");
  require(stereo.uniqueness_ratio >= 0 && stereo.uniqueness_ratio <= 99, "stereo.uniqueness_ratio",
          "must be in [0, 99]");
  require(stereo.lr_max_diff >= -1, "stereo.lr_max_diff", "must be >= 0, or -1 to disable");
  require(stereo.speckle_window_px >= 0, "stereo.speckle_window_px", "must be >= 0");
  require(stereo.slanted_iterations >= 1 && stereo.slanted_iterations <= 100, "stereo.slanted_iterations", "must be in [1, 100]");
  require(std::isfinite(stereo.segment_min_object_height_mm), "stereo.segment_min_object_height_mm", "must be finite");
  require(std::isfinite(stereo.match_min_elongated_protrusion_mm) && stereo.match_min_elongated_protrusion_mm >= 0.0,
          "stereo.match_min_elongated_protrusion_mm", "must be finite and >= 0");
  require(stereo.window_correction_smoothing_px >= 1 && stereo.window_correction_smoothing_px % 2 == 1,
          "stereo.window_correction_smoothing_px", "must be odd and >= 1");
  require(std::isfinite(stereo.speckle_range_px) && stereo.speckle_range_px >= 0.0, "stereo.speckle_range_px",
          "must be finite and >= 0");
}

}  // namespace excavision
