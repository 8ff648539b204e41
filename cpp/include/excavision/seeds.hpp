// Paper Section 4.3 (1): seeds from the histogram of the range image. The objects stand out of
// the soil, so the nearest part of the depth histogram is mostly object: threshold it to keep
// the nearest `nearest_fraction` of the valid pixels, label the binary image, and take the centre
// of gravity of every component larger than `min_seed_area_px` as a seed.
#pragma once
#include <opencv2/core.hpp>
#include <limits>
#include <vector>

#include "excavision/config.hpp"

namespace excavision {

struct SeedResult {
  cv::Mat histogram;              ///< CV_32S 1 x B: valid pixels per depth bin
  double histogram_origin_mm = 0; ///< lower edge of bin 0 (the nearest valid depth)
  double bin_width_mm = 0;        ///< = level_step_mm
  double threshold_mm = 0;        ///< binary = valid depth < threshold_mm (upper edge of a bin)
  double kept_fraction = 0;       ///< fraction of the valid pixels that the threshold keeps
  cv::Mat binary;                 ///< CV_8U, 255 = near pixel
  cv::Mat components;             ///< CV_32S connected components of `binary` (OpenCV labels)
  std::vector<int> component_area_px;   ///< per component label (index 0 = background)
  std::vector<int> seed_component;      ///< component label of each seed
  std::vector<cv::Point2d> centroids;   ///< centre of gravity of each seed's component
  std::vector<cv::Point> seeds;         ///< the seed pixel: the centroid, moved onto the component
  /// seed_rule "soil_height" only (else empty / NaN): CV_32F height in front of the soil plane
  /// (plane depth - depth, mm, NaN invalid), the plane 1/z = a (u - W/2) + b (v - H/2) + c and
  /// the robust (MAD) spread of the soil inliers about it.
  cv::Mat height_mm;
  /// seed_rule "soil_height": height_mm smoothed over the valid pixels (normalised Gaussian,
  /// sigma 3 px: seeds and the kept-label rule; sigma 1.5 px: the relief and the background marker).
  cv::Mat height_smooth_mm, height_fine_mm;
  double soil_plane[3] = {0, 0, 0};
  double soil_sigma_mm = std::numeric_limits<double>::quiet_NaN();
  /// seed_rule "soil_height": the local soil's window in pixels as used (soil_window_px, or
  /// soil_window_mm converted with the focal length); 0 when the local soil did not run.
  int soil_window_px = 0;
};

/// The local soil's window in pixels: cfg.soil_window_mm * focal_px / zref_mm rounded (1 to max_px,
/// the image's larger side: a wider disc is the whole image), when focal_px > 0,
/// cfg.soil_window_mm > 0 and zref_mm > 0 (finite); else cfg.soil_window_px.
int soil_window_pixels(const SegmentConfig& cfg, double focal_px, double zref_mm, int max_px);

/// The soil plane of seed_rule "soil_height": 1/z affine in the pixel coordinates, fitted by
/// least squares to a regular subsample (every 4th row and column) of the valid pixels, starting
/// from the far half of the histogram and refitted (up to 10 times) to the pixels within
/// max(3 sigma, 2 level steps) of the plane, sigma = 1.4826 median |residual|. Fills r.height_mm,
/// r.soil_plane, r.soil_sigma_mm; returns false (height all NaN) when fewer than 3 pixels or a
/// degenerate layout leave the plane undetermined. `median_mm` starts the trimming.
bool fit_soil_plane(const cv::Mat& depth_mm, double median_mm, double level_step_mm, SeedResult& r);

/// The local soil of seed_rule "soil_height": `height_mm` (height above the plane, NaN invalid)
/// minus the plane's residual relief, found by a grey opening with a disc of `window_px` diameter
/// (on a 4x block-mean image; it removes the objects, narrower than the disc, and keeps mounds and
/// pit walls, wider than it) and refined twice by the mean height of the pixels within 5 mm of it
/// in a window of 0.15 window_px. In place.
void follow_local_soil(cv::Mat& height_mm, int window_px);

/// Connected components of `bin` (CV_8U, nonzero = foreground) into `lab` (CV_32S, the same size,
/// written whole), numbered as OpenCV's connectedComponents(WithStats) numbers them: by each
/// component's first 2 x 2 block in block-raster order for connectivity 8 (OpenCV's
/// Spaghetti/BBDT block scan), by its first pixel in raster order for 4 (SAUF). Area, bounding
/// box (inclusive) and centre of gravity (the integer coordinate sums over the area, in double,
/// as OpenCV) per label; label 0 = background (its area only).
struct Components {
  int n = 0;  ///< labels, background included
  std::vector<int> area, left, top, right, bottom;
  std::vector<double> cx, cy;
};
void label_components(const cv::Mat& bin, cv::Mat& lab, int connectivity, Components& out);

/// cv::erode (erode = true) or cv::dilate of a CV_32F image with a structuring element whose rows
/// are centred runs (MORPH_ELLIPSE, MORPH_RECT, MORPH_CROSS), anchor at the centre, the border
/// replicated, one iteration: the same image (min and max do not round), computed from the rows'
/// running extremes instead of per element pixel. Other inputs go to OpenCV. NaN-free input.
void disc_morphology(const cv::Mat& src, cv::Mat& dst, const cv::Mat& kernel, bool erode);

/// CV_8U 255 where a valid pixel differs by more than `jump_mm` from a valid 8-neighbour.
cv::Mat depth_jumps(const cv::Mat& depth_mm, double jump_mm);

/// With cfg.seed_rule "soil_height" the binary image is instead height_smooth_mm > min_seed_height_mm
/// without the pixels at a depth step > cfg.jump_mm, the height being above the local soil (see
/// follow_local_soil, cfg.soil_window_px)
/// (threshold_mm = NaN, kept_fraction = the share of valid pixels it keeps); the histogram is
/// still computed. Without a determined soil plane there are no seeds.
/// Paper 4.3 (1) on `depth_mm` (CV_32FC1, NaN = invalid). Uses cfg.nearest_fraction,
/// min_seed_area_px (strictly larger components give seeds), level_step_mm (histogram bin) and
/// connectivity. The threshold is the upper edge of the first bin at which the cumulative count
/// reaches nearest_fraction of the valid pixels, so at least that fraction is kept.
/// All-NaN input gives an empty histogram, threshold NaN and no seeds; when the threshold keeps
/// every valid pixel (e.g. constant depth) nothing is nearer than the rest and there are no seeds. When the centroid of a
/// component does not lie on it (a curved or ring-shaped component) the seed is the component's
/// pixel nearest to the centroid, so that every seed lies on valid depth.
/// Throws InvalidInput on a non-float image or on inf, negative or zero depth (validate_depth).
SeedResult find_seeds(const cv::Mat& depth_mm, const SegmentConfig& cfg);

/// Full-image buffers of find_seeds that a caller may keep between calls (segment() keeps one per
/// thread) so that they are not allocated, page-faulted and freed on every image. The result of
/// find_seeds(depth, cfg, &ws) shares `binary`, `components` and the height images with `ws`: it
/// is valid until `ws` is used again.
struct SeedWorkspace {
  cv::Mat binary, components;
  cv::Mat height_mm, height_smooth_mm, height_fine_mm;  ///< seed_rule "soil_height"
};
/// `focal_px` > 0 (the camera's fx): the local soil's window is cfg.soil_window_mm at the soil
/// plane's depth (soil_window_pixels).
SeedResult find_seeds(const cv::Mat& depth_mm, const SegmentConfig& cfg, SeedWorkspace* ws, double focal_px = 0.0);

/// find_seeds(depth_mm, cfg).seeds, the same points, without the image products (histogram,
/// binary, components): segment()'s paper pipeline needs only the points. seed_rule
/// "nearest_fraction": the threshold bin is guessed from every 8th row's histogram and checked
/// exactly by the counts below it and below the previous bin, taken in the thresholding pass
/// itself (the whole histogram decides when the guess is wrong); the components are labelled as
/// bit runs (label_runs) and a seed's component looked up in its row's runs. Other seed rules:
/// find_seeds(depth_mm, cfg).seeds. The same exceptions as find_seeds.
std::vector<cv::Point> find_seed_points(const cv::Mat& depth_mm, const SegmentConfig& cfg);

}  // namespace excavision
