// Paper Section 4.3: the segmentation pipeline, "paper" and "markers" variants side by side.
#include "excavision/segment.hpp"

#include <opencv2/core.hpp>
#include <opencv2/core/hal/intrin.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <utility>
#include <vector>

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
  const int k_objects = static_cast<int>(seeds.seed_component.size());
  if (k_objects == 0) return cv::Mat(depth.size(), CV_32S, cv::Scalar(0));
  // The markers, flooded in place, do not leave this call: one buffer per thread (written whole).
  thread_local cv::Mat markers;
  markers.create(depth.size(), CV_32S);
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
    // seed_rule "soil_height" (depth = the relief zref - smoothed height): the background is the
    // soil, lower than background_height_mm above the local soil.
    const double zref = seeds.soil_plane[2] > 0 ? 1.0 / seeds.soil_plane[2] : 1000.0;
    bg_mm = zref - cfg.background_height_mm;
  }
  const int32_t background = k_objects + 1;
  for (int y = 0, rows = depth.rows, cols = depth.cols; y < rows; ++y) {
    const float* z = depth.ptr<float>(y);
    const int32_t* c = seeds.components.ptr<int32_t>(y);
    int32_t* m = markers.ptr<int32_t>(y);
    for (int x = 0; x < cols; ++x) {
      int32_t v = 0;
      if (std::isfinite(z[x])) {
        if (marker_of[c[x]]) v = marker_of[c[x]];
        else if (z[x] >= bg_mm) v = background;
      }
      m[x] = v;
    }
  }
  // One hierarchical queue on the relief quantised to a tenth of the level step (Vincent & Soille
  // 1991); the flood visits only the pixels that no marker holds.
  flood_levels_in_place(depth, markers, 0.1 * cfg.level_step_mm, cfg.connectivity);
  const int rows = depth.rows, cols = depth.cols;  // (locals: the int32 stores could alias the Mat's)
  for (int y = 0; y < rows; ++y) {
    int32_t* m = markers.ptr<int32_t>(y);
    for (int x = 0; x < cols; ++x) m[x] = m[x] == background ? 0 : m[x];
  }
  return smooth_and_filter_regions(markers, valid, cfg);
}

// seed_rule "soil_height": the depth with the local soil removed (zref - height, zref = the plane's
// depth at the image centre), so that the water level is a height above the soil; positive for
// validate_depth.
void soil_relief(const SeedResult& seeds, const cv::Mat& height, cv::Mat& relief) {
  const double zref = seeds.soil_plane[2] > 0 ? 1.0 / seeds.soil_plane[2] : 1000.0;
  relief.create(height.size(), CV_32F);
  for (int y = 0, rows = relief.rows, cols = relief.cols; y < rows; ++y) {
    const float* h = height.ptr<float>(y);
    float* o = relief.ptr<float>(y);
    for (int x = 0; x < cols; ++x)
      o[x] = std::isfinite(h[x]) ? static_cast<float>(std::max(zref - h[x], 1e-3)) : h[x];
  }
}

// seed_rule "soil_height": drop the labels that nowhere reach min_height_mm above the soil (soil
// pieces split off a region by the smoothing, clods) and those wholly within border_px of the
// image border (a pit wall's foot), renumbering the rest in order.
cv::Mat drop_low_labels(cv::Mat labels, const cv::Mat& height, double min_height_mm, double min_elongated_mm,
                        int border_px) {
  double kmax = 0;
  cv::minMaxLoc(labels, nullptr, &kmax);
  const int k = static_cast<int>(kmax);
  if (k == 0) return labels;
  std::vector<uint8_t> high(k + 1, 0), inner(k + 1, border_px <= 0 ? 1 : 0);
  std::vector<float> top(k + 1, -INFINITY);
  std::vector<PlanarMoments> mom(k + 1);
  for (int y = 0; y < labels.rows; ++y) {
    const int32_t* l = labels.ptr<int32_t>(y);
    const float* h = height.ptr<float>(y);
    const bool row_inner = y >= border_px && y < labels.rows - border_px;
    for (int x = 0; x < labels.cols; ++x) {
      if (l[x] <= 0) continue;
      top[l[x]] = std::max(top[l[x]], h[x]);  // NaN compares false: kept as is
      mom[l[x]].add(x, y);
      if (row_inner && x >= border_px && x < labels.cols - border_px) inner[l[x]] = 1;
    }
  }
  for (int i = 1; i <= k; ++i) {
    if (top[i] > min_height_mm) {
      high[i] = 1;
    } else if (min_elongated_mm > 0 && top[i] > min_elongated_mm) {
      high[i] = mom[i].elongated(kElongatedMinLengthPx);
    }
  }
  std::vector<int32_t> to(k + 1, 0);
  int32_t next = 0;
  for (int i = 1; i <= k; ++i) to[i] = high[i] && inner[i] ? ++next : 0;
  if (next == k) return labels;
  for (int y = 0; y < labels.rows; ++y) {
    int32_t* l = labels.ptr<int32_t>(y);
    for (int x = 0; x < labels.cols; ++x) l[x] = to[l[x]];
  }
  return labels;
}

}  // namespace

namespace detail {

// seed_rule "soil_height": two labels are merged when their shared boundary is at least a quarter
// of the boundary of each (the inside of a cup behind its rim, the far side of a steep face: split
// from their object by the depth-step rule of the seeds; measured 28-41 % of each for the mOSD
// bowl and cup split at their rims), or at least a quarter of the boundary of one that is a
// fragment, at most a fifth of the other's area (soil strips the stereo window lifts along a
// shell's side, 169-1,013 px beside shells of 11,000-17,000 px). Two objects resting on one another
// share a small part of the boundary of at least one of them and stay apart: on the depth path
// <= 5 % for the simulated stacks; on stereo ranges, which smooth the valley between them, up to
// 26 % of the smaller one's boundary but <= 18 % of the other's (paper scene 17 image 0: 103 of 402
// and 582 pairs; random scene 0: 29 % and 15 %). 4-neighbour pairs; the boundary with background
// or invalid pixels counts too. Labels renumbered 1..K in order.
void merge_enclosed(cv::Mat& labels) {
  double kmax = 0;
  cv::minMaxLoc(labels, nullptr, &kmax);
  const int k = static_cast<int>(kmax);
  if (k < 2) return;
  std::map<std::pair<int32_t, int32_t>, int64_t> shared;
  std::vector<int64_t> boundary(k + 1, 0), area(k + 1, 0);
  auto pair_up = [&](int32_t a, int32_t b) {
    if (a == b) return;
    if (a > 0) ++boundary[a];
    if (b > 0) ++boundary[b];
    if (a > 0 && b > 0) ++shared[{std::min(a, b), std::max(a, b)}];
  };
  const int rows = labels.rows, cols = labels.cols;
  for (int y = 0; y < rows; ++y) {
    const int32_t* l = labels.ptr<int32_t>(y);
    const int32_t* d = y + 1 < rows ? labels.ptr<int32_t>(y + 1) : nullptr;
    int x = 0;
#if CV_SIMD128
    if (d)  // four pixels a step where a pixel equals its right and lower neighbours (no pair)
      while (x + 5 <= cols) {
        const cv::v_int32x4 a = cv::v_load(l + x);
        if (!cv::v_check_all((a == cv::v_load(l + x + 1)) & (a == cv::v_load(d + x)))) break;
        x += 4;
      }
#endif
    for (; x < cols; ++x) {
      if (x + 1 < cols) pair_up(l[x], l[x + 1]);
      if (d) pair_up(l[x], d[x]);
#if CV_SIMD128
      if (d && (x & 3) == 3)  // back to the fast run when the next four pixels have no pair
        while (x + 6 <= cols) {
          const cv::v_int32x4 a = cv::v_load(l + x + 1);
          if (!cv::v_check_all((a == cv::v_load(l + x + 2)) & (a == cv::v_load(d + x + 1)))) break;
          x += 4;
        }
#endif
    }
  }
  if (shared.empty()) return;
  for (int y = 0; y < rows; ++y) {  // areas by runs (one add per run)
    const int32_t* l = labels.ptr<int32_t>(y);
    int32_t label = l[0], run = 0;
    for (int x = 0; x < cols; ++x) {
      if (l[x] == label) {
        ++run;
      } else {
        if (label > 0) area[label] += run;
        label = l[x];
        run = 1;
      }
    }
    if (label > 0) area[label] += run;
  }
  std::vector<int32_t> parent(k + 1);
  for (int i = 0; i <= k; ++i) parent[i] = i;
  auto root = [&](int32_t i) {
    while (parent[i] != i) i = parent[i] = parent[parent[i]];
    return i;
  };
  bool any = false;
  for (const auto& [ab, n] : shared) {
    const auto [a, b] = ab;
    const bool a_part = 4 * n >= boundary[a], b_part = 4 * n >= boundary[b];
    const bool a_fragment = 5 * area[a] <= area[b], b_fragment = 5 * area[b] <= area[a];
    if ((a_part && b_part) || (a_part && a_fragment) || (b_part && b_fragment)) {
      const int32_t ra = root(a), rb = root(b);
      if (ra != rb) parent[std::max(ra, rb)] = std::min(ra, rb);
      any = true;
    }
  }
  if (!any) return;
  std::vector<int32_t> to(k + 1, 0);
  int32_t next = 0;
  for (int i = 1; i <= k; ++i)
    if (root(i) == i) to[i] = ++next;
  for (int i = 1; i <= k; ++i) to[i] = to[root(i)];
  for (int y = 0; y < labels.rows; ++y) {
    int32_t* l = labels.ptr<int32_t>(y);
    for (int x = 0; x < labels.cols; ++x) l[x] = to[l[x]];
  }
}

}  // namespace detail

namespace {

// seed_rule "soil_height": an invalid pixel within max_px of a labelled pixel takes the label of
// its nearest valid pixel (the silhouette dropouts of a range sensor lie half on the object, half
// on the soil; the nearest valid pixel tells which half).
void fill_invalid(cv::Mat& labels, const cv::Mat& valid, int max_px) {
  if (max_px <= 0 || cv::countNonZero(labels) == 0) return;
  // Full-image masks and the distance images kept per thread (fresh, they page-fault per call).
  thread_local cv::Mat invalid, dist, nearest;
  cv::compare(valid, 0, invalid, cv::CMP_EQ);
  if (cv::countNonZero(invalid) == 0) return;
  // Only the neighbourhood of the labels matters: the bounding box of the labels, padded. (A plain
  // scan, not cv::boundingRect of labels > 0: OpenCV 4.6's is one column short on some 8-bit images.)
  int bx0 = labels.cols, by0 = labels.rows, bx1 = -1, by1 = -1;
  for (int y = 0; y < labels.rows; ++y) {
    const int32_t* l = labels.ptr<int32_t>(y);
    const int cols = labels.cols;
    int x0 = 0, x1 = cols - 1;
#if CV_SIMD128
    const cv::v_int32x4 zero = cv::v_setzero_s32();  // four pixels a step to the first label
    while (x0 + 4 <= cols && !cv::v_check_any(cv::v_load(l + x0) > zero)) x0 += 4;
#endif
    while (x0 < cols && l[x0] <= 0) ++x0;
    if (x0 == cols) continue;
#if CV_SIMD128
    while (x1 - 3 > x0 && !cv::v_check_any(cv::v_load(l + x1 - 3) > zero)) x1 -= 4;  // and to the last
#endif
    while (l[x1] <= 0) --x1;  // stops at x0 at the latest
    bx0 = std::min(bx0, x0);
    bx1 = std::max(bx1, x1);
    by0 = std::min(by0, y);
    by1 = y;
  }
  cv::Rect box(bx0, by0, bx1 - bx0 + 1, by1 - by0 + 1);  // not empty: countNonZero(labels) > 0
  const int pad = max_px + 1;
  box = cv::Rect(box.x - pad, box.y - pad, box.width + 2 * pad, box.height + 2 * pad) &
        cv::Rect(0, 0, labels.cols, labels.rows);
  cv::distanceTransform(invalid(box), dist, nearest, cv::DIST_L2, cv::DIST_MASK_5, cv::DIST_LABEL_PIXEL);
  // nearest: index of the nearest zero (valid) pixel, numbered 1.. in raster order of the zero
  // pixels, so at most the box's area. (Sized once: growing it per valid pixel cost 6.7 M
  // instructions per Kinect call.)
  thread_local std::vector<int32_t> label_of_buffer;
  std::vector<int32_t>& label_of = label_of_buffer;  // (the thread-local address taken once)
  label_of.assign(static_cast<size_t>(box.area()) + 1, 0);
  for (int y = 0; y < box.height; ++y) {
    const uint8_t* in = invalid.ptr<uint8_t>(box.y + y) + box.x;
    const int32_t* l = labels.ptr<int32_t>(box.y + y) + box.x;
    const int32_t* nr = nearest.ptr<int32_t>(y);
    for (int x = 0; x < box.width; ++x)
      if (!in[x] && static_cast<size_t>(nr[x]) < label_of.size()) label_of[nr[x]] = l[x];
  }
  for (int y = 0; y < box.height; ++y) {
    const uint8_t* in = invalid.ptr<uint8_t>(box.y + y) + box.x;
    int32_t* l = labels.ptr<int32_t>(box.y + y) + box.x;
    const float* d = dist.ptr<float>(y);
    const int32_t* nr = nearest.ptr<int32_t>(y);
    for (int x = 0; x < box.width; ++x)
      if (in[x] && d[x] <= max_px && static_cast<size_t>(nr[x]) < label_of.size()) l[x] = label_of[nr[x]];
  }
}

}  // namespace

bool is_elongated(double sxx, double sxy, double syy, double min_length) {
  const double tr = 0.5 * (sxx + syy), det = sxx * syy - sxy * sxy;
  const double disc = std::sqrt(std::max(0.0, tr * tr - det));
  const double l1 = tr + disc, l2 = std::max(tr - disc, 1e-12);
  return std::sqrt(12.0 * l1) >= min_length && l1 >= 2.5 * 2.5 * l2;
}

cv::Mat segment(const cv::Mat& depth_in, const SegmentConfig& cfg, const Roi& roi, double focal_px) {
  if (depth_in.empty() || depth_in.type() != CV_32FC1)
    throw InvalidInput("segment: depth must be a non-empty CV_32FC1 image (mm, NaN invalid)");
  // find_seeds validates the depth in its first pass; outside a ROI it would no longer see it.
  if (roi.kind != Roi::Kind::None) validate_depth(depth_in);
  Config all;
  all.segment = cfg;
  all.validate();
  const cv::Mat depth = roi.kind == Roi::Kind::None ? depth_in : apply_roi(depth_in, roi);
  // The full-image buffers that do not leave this call (seed binary and components, the grown
  // regions) are kept per thread: allocating them anew page-faults some 2.7 MB per 640 x 480 call.
  thread_local SeedWorkspace seed_buffers;
  thread_local cv::Mat grown_buffer, relief_buffer, valid_buffer;
  if (!(std::isfinite(focal_px) && focal_px >= 0.0)) throw InvalidInput("segment: focal_px must be finite and >= 0");
  // The paper's pipeline needs only the seed points and the labels (find_seed_points,
  // dynamic_watershed_labels: the same as find_seeds' points and dynamic_watershed's labels).
  if (cfg.method == "paper" && cfg.seed_rule == "nearest_fraction")
    return dynamic_watershed_labels(depth, find_seed_points(depth, cfg), cfg);
  const SeedResult seeds = find_seeds(depth, cfg, &seed_buffers, focal_px);
  const bool soil = cfg.seed_rule == "soil_height";
  if (soil && seeds.seeds.empty()) return cv::Mat(depth.size(), CV_32S, cv::Scalar(0));
  // The markers flood the smoothed height (its background marker is a height threshold); the
  // dynamic watershed the height itself (its stop rule counts pixels per level).
  if (soil) soil_relief(seeds, cfg.method == "markers" ? seeds.height_fine_mm : seeds.height_mm, relief_buffer);
  const cv::Mat relief = !soil ? depth : relief_buffer;
  cv::Mat& valid = valid_buffer;  // 1 where the depth is finite
  if (cfg.method == "markers" || soil) {
    valid.create(depth.size(), CV_8U);
    for (int y = 0; y < depth.rows; ++y) {
      const float* z = depth.ptr<float>(y);
      uint8_t* v = valid.ptr<uint8_t>(y);
      for (int x = 0; x < depth.cols; ++x) v[x] = std::isfinite(z[x]) ? 1 : 0;
    }
  }
  if (cfg.method == "markers") {
    cv::Mat out = segment_markers(relief, seeds, valid, cfg);
    if (!soil) return out;
    out = drop_low_labels(out, seeds.height_smooth_mm, cfg.min_object_height_mm, cfg.min_elongated_height_mm,
                          cfg.border_band_px);
    fill_invalid(out, valid, cfg.fill_invalid_px);
    if (cfg.jump_mm > 0) detail::merge_enclosed(out);
    return out;
  }
  if (!soil) return dynamic_watershed(relief, seeds.seeds, cfg, &grown_buffer).labels;
  // seed_rule "soil_height": the regions grow on the pixels above the background height only
  // (the soil is no part of any region; the paper's rule stops a region there anyway).
  // (In place in the relief buffer: the relief is not needed after this.)
  cv::Mat grown_on = relief_buffer;
  std::vector<float> at_seed;
  for (const cv::Point& p : seeds.seeds) at_seed.push_back(relief.at<float>(p));
  const float bg = static_cast<float>(cfg.background_height_mm), nan = std::numeric_limits<float>::quiet_NaN();
  for (int y = 0; y < grown_on.rows; ++y) {
    const float* f = seeds.height_fine_mm.ptr<float>(y);
    float* g = grown_on.ptr<float>(y);
    for (int x = 0; x < grown_on.cols; ++x) g[x] = f[x] < bg ? nan : g[x];
  }
  for (size_t i = 0; i < seeds.seeds.size(); ++i) grown_on.at<float>(seeds.seeds[i]) = at_seed[i];
  cv::Mat out = dynamic_watershed(grown_on, seeds.seeds, cfg, &grown_buffer).labels;
  out = drop_low_labels(out, seeds.height_smooth_mm, cfg.min_object_height_mm, cfg.min_elongated_height_mm,
                          cfg.border_band_px);
  fill_invalid(out, valid, cfg.fill_invalid_px);
  if (cfg.jump_mm > 0) detail::merge_enclosed(out);
  return out;
}

}  // namespace excavision
