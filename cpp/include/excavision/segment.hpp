// Segmentation stage (paper Section 4.3): ROI -> histogram seeds -> region growing -> labels.
#pragma once
#include <opencv2/core.hpp>

#include "excavision/config.hpp"
#include "excavision/roi.hpp"

namespace excavision {

/// One label per object: CV_32S, 0 = background / invalid, 1..K objects.
///
/// Seeds by cfg.seed_rule (see SegmentConfig): "nearest_fraction" is the paper's histogram rule,
/// and the pipeline below is the paper's. "soil_height" (default) measures the height above the
/// local soil (a fitted plane, then its residual relief: follow_local_soil), seeds where the
/// smoothed height exceeds min_seed_height_mm away from depth steps (jump_mm: objects resting on
/// one another get a seed each), and both methods run on the relief zref - height; the markers'
/// background is the soil below background_height_mm (smoothed height, the height itself within
/// 2 px of a depth step), the dynamic watershed grows only above it; then labels that nowhere
/// reach min_object_height_mm (min_elongated_height_mm when is_elongated in pixels) or lie
/// wholly within border_band_px of the border are dropped,
/// invalid pixels within fill_invalid_px take their nearest valid pixel's label, and labels
/// split at depth steps are merged again (detail::merge_enclosed).
///
/// cfg.method "paper": ROI, seeds (4.3 (1)), dynamic-threshold watershed (4.3 (2)), smoothing,
/// labelling, area filter. "markers": the same seeds, but every seed's component is a marker of a
/// Vincent-Soille flood of the depth itself (altitude = distance, as in "paper"), with one more
/// marker for the background: the valid pixels at or beyond the near half-maximum of the
/// histogram's mode (the soil) and beyond the seed threshold; the background label is dropped and the same smoothing, labelling
/// and area filter follow. NaN pixels are never labelled, except by fill_invalid_px ("soil_height").
/// Throws InvalidInput on invalid depth (see validate_depth), config or ROI. All-NaN or constant
/// depth gives a defined result (no object when there is nothing nearer than the rest).
/// `focal_px` > 0 (the camera's fx; identify passes it): the local soil's window is
/// cfg.soil_window_mm at the soil plane's depth (which then wins over soil_window_px); 0 = no
/// camera, soil_window_px. Negative or non-finite: InvalidInput.
cv::Mat segment(const cv::Mat& depth_mm, const SegmentConfig& cfg = SegmentConfig(), const Roi& roi = Roi(),
                double focal_px = 0.0);

/// Shell-shaped: a region whose second moments about its centroid (sxx, sxy, syy: mean squared
/// offsets, in any unit) give a principal length sqrt(12 l1) >= min_length and a principal
/// aspect sqrt(l1 / l2) >= 2.5. A partly buried shell shows a strip (285-335 mm long, <= 90 mm
/// wide: aspect >= 3); a clod (<= 36 mm) or a soil bump (round) does not.
bool is_elongated(double sxx, double sxy, double syy, double min_length);
/// Running first and second moments of 2-D points, for is_elongated.
struct PlanarMoments {
  double n = 0, sx = 0, sy = 0, sxx = 0, sxy = 0, syy = 0;
  void add(double x, double y) {
    n += 1; sx += x; sy += y; sxx += x * x; sxy += x * y; syy += y * y;
  }
  /// is_elongated of the central moments; false without points.
  bool elongated(double min_length) const {
    if (n <= 0) return false;
    const double mx = sx / n, my = sy / n;
    return is_elongated(sxx / n - mx * mx, sxy / n - mx * my, syy / n - my * my, min_length);
  }
};
/// Lengths of is_elongated: a shell's exposed strip is at least this long (mm), and in pixels at
/// the paper rig's scale (1.36 mm/px at 700 mm).
constexpr double kElongatedMinLengthMm = 100.0;
constexpr double kElongatedMinLengthPx = 70.0;

namespace detail {
/// seed_rule "soil_height", last step of segment: two labels are merged when their shared
/// boundary (4-neighbour pairs; a label's boundary includes its pairs with background and invalid
/// pixels) is at least a quarter of the boundary of each, or at least a quarter of the boundary of
/// one that is a fragment (at most a fifth of the other's area). Labels renumbered 1..K in order.
void merge_enclosed(cv::Mat& labels);
}  // namespace detail

}  // namespace excavision
