// Paper Section 4.3: the segmentation pipeline, "paper" and "markers" variants side by side.
#include "excavision/segment.hpp"

#include <opencv2/core.hpp>

#include <algorithm>
#include <cmath>

#include "excavision/dynamic_watershed.hpp"
#include "excavision/errors.hpp"
#include "excavision/seeds.hpp"
#include "excavision/types.hpp"
#include "excavision/watershed.hpp"

namespace excavision {
namespace {

// Seeds + Vincent & Soille (1991) flooding of the depth from the seed components and a
// background marker, for comparison with the paper's dynamic threshold.
cv::Mat segment_markers(const cv::Mat& depth, const SeedResult& seeds, const cv::Mat& valid, const SegmentConfig& cfg) {
  cv::Mat markers(depth.size(), CV_32S, cv::Scalar(0));
  const int k_objects = static_cast<int>(seeds.seed_component.size());
  if (k_objects == 0) return markers;
  std::vector<int32_t> marker_of(seeds.component_area_px.size(), 0);
  for (int k = 0; k < k_objects; ++k) marker_of[seeds.seed_component[k]] = k + 1;
  // The background marker: the soil fills most of the view, so it is the histogram's mode; its
  // noise spreads it over a peak, and the marker starts at the peak's near half-maximum so that
  // soil pixels nearer than the mode are not taken by an object's flood. Never nearer than the
  // seed threshold.
  const int32_t* h = seeds.histogram.ptr<int32_t>(0);
  int mode = 0;
  for (int b = 1; b < seeds.histogram.cols; ++b)
    if (h[b] > h[mode]) mode = b;
  int near_half = mode;
  while (near_half > 0 && 2 * h[near_half - 1] >= h[mode]) --near_half;
  double bg_mm = std::max(seeds.histogram_origin_mm + near_half * seeds.bin_width_mm, seeds.threshold_mm);
  if (!seeds.height_mm.empty()) {
    // seed_rule "soil_height" (depth = the relief, soil at zref): the background is the soil
    // within half the seed height of the plane.
    const double zref = seeds.soil_plane[2] > 0 ? 1.0 / seeds.soil_plane[2] : 1000.0;
    bg_mm = zref - 0.5 * cfg.min_seed_height_mm;
  }
  const int32_t background = k_objects + 1;
  for (int y = 0; y < depth.rows; ++y) {
    const float* z = depth.ptr<float>(y);
    const int32_t* c = seeds.components.ptr<int32_t>(y);
    int32_t* m = markers.ptr<int32_t>(y);
    for (int x = 0; x < depth.cols; ++x) {
      if (!std::isfinite(z[x])) continue;
      if (marker_of[c[x]]) m[x] = marker_of[c[x]];
      else if (z[x] >= bg_mm) m[x] = background;
    }
  }
  cv::Mat flooded = watershed(depth, markers, valid, cfg.connectivity == 8 ? 2 : 1, false);
  flooded.setTo(0, flooded == background);
  return smooth_and_filter_regions(flooded, valid, cfg);
}

// seed_rule "soil_height": the depth with the soil plane removed (zref - height, zref = the plane's
// depth at the image centre), so that the water level is a height above the soil; positive for
// validate_depth.
cv::Mat soil_relief(const SeedResult& seeds) {
  const double zref = seeds.soil_plane[2] > 0 ? 1.0 / seeds.soil_plane[2] : 1000.0;
  cv::Mat relief(seeds.height_mm.size(), CV_32F);
  for (int y = 0; y < relief.rows; ++y) {
    const float* h = seeds.height_mm.ptr<float>(y);
    float* o = relief.ptr<float>(y);
    for (int x = 0; x < relief.cols; ++x)
      o[x] = std::isfinite(h[x]) ? static_cast<float>(std::max(zref - h[x], 1e-3)) : h[x];
  }
  return relief;
}

// seed_rule "soil_height": drop the labels that nowhere reach min_seed_height_mm above the soil
// (soil pieces split off a region by the smoothing), renumbering the rest in order.
cv::Mat drop_low_labels(cv::Mat labels, const cv::Mat& height, double min_height_mm) {
  double kmax = 0;
  cv::minMaxLoc(labels, nullptr, &kmax);
  const int k = static_cast<int>(kmax);
  if (k == 0) return labels;
  std::vector<uint8_t> high(k + 1, 0);
  for (int y = 0; y < labels.rows; ++y) {
    const int32_t* l = labels.ptr<int32_t>(y);
    const float* h = height.ptr<float>(y);
    for (int x = 0; x < labels.cols; ++x)
      if (l[x] > 0 && h[x] > min_height_mm) high[l[x]] = 1;
  }
  std::vector<int32_t> to(k + 1, 0);
  int32_t next = 0;
  for (int i = 1; i <= k; ++i) to[i] = high[i] ? ++next : 0;
  if (next == k) return labels;
  for (int y = 0; y < labels.rows; ++y) {
    int32_t* l = labels.ptr<int32_t>(y);
    for (int x = 0; x < labels.cols; ++x) l[x] = to[l[x]];
  }
  return labels;
}

}  // namespace

cv::Mat segment(const cv::Mat& depth_in, const SegmentConfig& cfg, const Roi& roi) {
  if (depth_in.empty() || depth_in.type() != CV_32FC1)
    throw InvalidInput("segment: depth must be a non-empty CV_32FC1 image (mm, NaN invalid)");
  // find_seeds validates the depth in its first pass; outside a ROI it would no longer see it.
  if (roi.kind != Roi::Kind::None) validate_depth(depth_in);
  Config all;
  all.segment = cfg;
  all.validate();
  const cv::Mat depth = roi.kind == Roi::Kind::None ? depth_in : apply_roi(depth_in, roi);
  const SeedResult seeds = find_seeds(depth, cfg);
  const bool soil = cfg.seed_rule == "soil_height";
  if (soil && seeds.seeds.empty()) return cv::Mat(depth.size(), CV_32S, cv::Scalar(0));
  const cv::Mat relief = soil ? soil_relief(seeds) : depth;
  if (cfg.method == "markers") {
    cv::Mat valid(depth.size(), CV_8U);
    for (int y = 0; y < depth.rows; ++y) {
      const float* z = depth.ptr<float>(y);
      uint8_t* v = valid.ptr<uint8_t>(y);
      for (int x = 0; x < depth.cols; ++x) v[x] = std::isfinite(z[x]) ? 1 : 0;
    }
    cv::Mat out = segment_markers(relief, seeds, valid, cfg);
    return soil ? drop_low_labels(out, seeds.height_mm, cfg.min_seed_height_mm) : out;
  }
  cv::Mat out = dynamic_watershed(relief, seeds.seeds, cfg).labels;
  return soil ? drop_low_labels(out, seeds.height_mm, cfg.min_seed_height_mm) : out;
}

}  // namespace excavision
