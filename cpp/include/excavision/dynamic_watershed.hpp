// The paper's dynamic-threshold watershed (Section 4.3 (2)) on a float depth image in mm.
//
// Convention (documented in /work/shared/DESIGN.md): altitude = distance from the camera, i.e. the
// range image inverted. Read literally ("brightness is the altitude", bright = near), a seed on an
// object would roll down onto the soil; with altitude = distance the seed descends to the nearest
// point of its object, the water level is a distance threshold raised one level step (1 mm) at a
// time, the region is the connected set of pixels below the level that holds the seed, and the
// growth stops when one step adds >= max_area_step_px pixels -- which happens when the water
// reaches the soil around the object.
#pragma once
#include <opencv2/core.hpp>
#include <vector>

#include "excavision/config.hpp"

namespace excavision {

struct DynamicWatershedResult {
  cv::Mat labels;                    ///< CV_32S, after open/close, labelling and the area filter
  cv::Mat grown;                     ///< CV_32S, region k = seed k (1-based) before smoothing
  std::vector<cv::Point> minima;     ///< per seed: where the descent from the seed ended
  std::vector<bool> kept;            ///< per seed: false when it was dropped (see below)
  std::vector<double> level_mm;      ///< per seed: the water level whose step was refused (region = depth below it), +inf if none
  std::vector<int> grown_area_px;    ///< per seed: pixels of its region before smoothing
};

/// Paper 4.3 (2). `depth_mm` is CV_32FC1, NaN = invalid (never labelled). `seeds` are pixel
/// positions on valid pixels. Uses cfg.level_step_mm, max_area_step_px, connectivity,
/// smoothing_radius_px and min_region_area_px.
///
/// The depth is quantised to level_step_mm on an absolute grid (level l = [l, l + 1) steps). Each seed
/// descends (steepest descent) to a local minimum of distance; from there its region is, level
/// after level, the connected set of pixels below the water level that holds it, flooded for all
/// seeds at once with one hierarchical queue. A region stops (frozen at the previous level) when
/// one step adds >= max_area_step_px pixels, once the water is min_growth_mm below the region's
/// minimum (0 = the paper's literal rule). Regions do not merge: a pixel belongs to the first
/// region that reaches it (FIFO within a level), so touching objects keep growing side by side.
/// A seed whose minimum is the same pixel as an earlier seed's, or is already flooded by another
/// region when its level comes, is a duplicate (kept = false).
/// Throws InvalidInput on bad types, seeds outside the image or on NaN, or when the flood would
/// span more than 2^20 levels. level_mm is +inf for a region that never stopped.
DynamicWatershedResult dynamic_watershed(const cv::Mat& depth_mm, const std::vector<cv::Point>& seeds,
                                         const SegmentConfig& cfg);
/// The same, with the region image `grown` kept in `*grown_buffer` between calls (reused when the
/// size matches; segment() keeps one per thread): the result's `grown` shares it and is valid
/// until the buffer is used again. `labels` is always a new image.
DynamicWatershedResult dynamic_watershed(const cv::Mat& depth_mm, const std::vector<cv::Point>& seeds,
                                         const SegmentConfig& cfg, cv::Mat* grown_buffer);

/// dynamic_watershed(depth_mm, seeds, cfg).labels, the same image, without the region image
/// `grown` (segment()'s paper pipeline: the smoothing reads the regions from the flood's state).
cv::Mat dynamic_watershed_labels(const cv::Mat& depth_mm, const std::vector<cv::Point>& seeds,
                                 const SegmentConfig& cfg);

/// The same rule as a component tree (max-tree on distance, DESIGN.md): each seed climbs the tree
/// of lower level sets from its minimum's node until one step adds >= max_area_step_px or the next
/// node would hold another seed's minimum; a region therefore stops one level before it would
/// touch another (the tree cannot share a node), and a seed whose starting node already holds
/// another seed's minimum is dropped. Identical to `dynamic_watershed` on isolated objects;
/// under-grows touching ones.
DynamicWatershedResult dynamic_watershed_tree(const cv::Mat& depth_mm, const std::vector<cv::Point>& seeds,
                                              const SegmentConfig& cfg);

/// The post-processing the paper applies after growing: per region a morphological opening then
/// closing with a disc of `smoothing_radius_px` (0 = none), never onto invalid pixels; then each
/// connected piece of each region is a label and pieces under `min_region_area_px` are dropped.
/// Labels are renumbered 1..K by region and then raster order. `valid` is CV_8U (non-zero valid).
cv::Mat smooth_and_filter_regions(const cv::Mat& regions, const cv::Mat& valid, const SegmentConfig& cfg);

}  // namespace excavision
