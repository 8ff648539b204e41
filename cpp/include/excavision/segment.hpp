// Segmentation stage (paper Section 4.3): ROI -> histogram seeds -> region growing -> labels.
#pragma once
#include <opencv2/core.hpp>

#include "excavision/config.hpp"
#include "excavision/roi.hpp"

namespace excavision {

/// One label per object: CV_32S, 0 = background / invalid, 1..K objects.
///
/// Seeds by cfg.seed_rule (see SegmentConfig): "nearest_fraction" is the paper's histogram rule;
/// "soil_height" (default) thresholds the height above a fitted soil plane, and then both methods
/// below run on the depth with that plane removed (zref - height), the markers' background is
/// the soil within min_seed_height_mm / 2 of the plane, and labels that nowhere reach
/// min_seed_height_mm above it are dropped.
///
/// cfg.method "paper": ROI, seeds (4.3 (1)), dynamic-threshold watershed (4.3 (2)), smoothing,
/// labelling, area filter. "markers": the same seeds, but every seed's component is a marker of a
/// Vincent-Soille flood of the depth itself (altitude = distance, as in "paper"), with one more
/// marker for the background: the valid pixels at or beyond the near half-maximum of the
/// histogram's mode (the soil) and beyond the seed threshold; the background label is dropped and the same smoothing, labelling
/// and area filter follow. NaN pixels are never labelled.
/// Throws InvalidInput on invalid depth (see validate_depth), config or ROI. All-NaN or constant
/// depth gives a defined result (no object when there is nothing nearer than the rest).
cv::Mat segment(const cv::Mat& depth_mm, const SegmentConfig& cfg = SegmentConfig(), const Roi& roi = Roi());

}  // namespace excavision
