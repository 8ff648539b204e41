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
  const double bg_mm =
      std::max(seeds.histogram_origin_mm + near_half * seeds.bin_width_mm, seeds.threshold_mm);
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
  if (cfg.method == "markers") {
    cv::Mat valid(depth.size(), CV_8U);
    for (int y = 0; y < depth.rows; ++y) {
      const float* z = depth.ptr<float>(y);
      uint8_t* v = valid.ptr<uint8_t>(y);
      for (int x = 0; x < depth.cols; ++x) v[x] = std::isfinite(z[x]) ? 1 : 0;
    }
    return segment_markers(depth, seeds, valid, cfg);
  }
  return dynamic_watershed(depth, seeds.seeds, cfg).labels;
}

}  // namespace excavision
