// Multiple-baseline SAD stereo (paper Sections 4.1-4.2; Okutomi & Kanade 1993, "A multiple-baseline
// stereo", IEEE PAMI 15(4)): the costs of every pair are summed on one inverse-depth axis before the
// winner-take-all, so the vertical pair decides where the horizontal pair is ambiguous (edges
// parallel to the horizontal baseline) and vice versa. Binocular mode is the same matcher with one
// pair, so it can be compared with OpenCV StereoBM on the same data.
#pragma once
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "excavision/config.hpp"

namespace excavision {

/// Where a target camera sees the reference pixel (u, v) at common-axis disparity d:
/// Horizontal: (u - scale*d, v); Vertical: (u, v - scale*d). Images are rectified to the reference.
enum class PairDirection { Horizontal, Vertical };

struct StereoPair {
  cv::Mat target;                 ///< CV_8UC1, same size as the reference
  PairDirection direction = PairDirection::Horizontal;
  double scale = 1.0;             ///< this pair's disparity per unit of the common axis (B_k f_k / B_0 f_0)
};

/// Matcher settings. Defaults follow the paper (15 x 15 SAD) and OpenCV StereoBM's validation.
struct MatchOptions {
  int block_size = 15;
  std::string subpixel = "equiangular";  ///< "equiangular" | "parabola" | "none"
  std::string prefilter = "sobel";       ///< "sobel" (derivative along each pair's baseline, clipped) | "none"
  int prefilter_cap = 31;                ///< clip of the Sobel prefilter (StereoBM's preFilterCap)
  int texture_threshold = 10;            ///< min window sum of |clipped derivative| (StereoBM semantics)
  int uniqueness_ratio = 11;             ///< percent; second best outside +-1 must be this much worse (StereoBM rule)
  int lr_max_diff = 1;                   ///< reference-back consistency (px); < 0 disables
  /// With both pairs: a pixel the reference-back check finds occluded in the horizontal view (a
  /// nearer point wins its target pixel) keeps the depth the sum gave it, as a point seen by the
  /// reference and vertical cameras; only mismatches (a farther point wins) are removed. One pair
  /// (binocular, or near the borders): both are removed, as StereoBM / SGBM do.
  bool lr_keep_occluded = true;
  int speckle_window_px = 100;           ///< cv::filterSpeckles region size; 0 disables
  double speckle_range_px = 2.0;         ///< max disparity step inside a speckle region
  /// A SAD window returns (to first order) the window average B d of the true disparity d, which
  /// is biased by (w^2 - 1)/24 times its Laplacian on curved surfaces (shells: convex, so too far).
  /// The correction is one Van Cittert deconvolution step, d += B d - B B d, computed from the
  /// doubly smoothed result so that it adds little noise, with averages over the valid pixels of
  /// each window; only where the windows are all valid (never across a silhouette or a hole) and
  /// the step is below half a pixel. Off by default in
  /// the matcher (comparable to StereoBM); on in the range image (StereoConfig).
  bool window_correction = false;
  /// Smoothing window (odd, px) of the corrected result: the correction is computed so that the
  /// smoothing adds no curvature bias (see correct_window_bias); 1 = the plain Van Cittert step.
  int window_correction_smoothing_px = 7;
  /// Slanted-plane refinement (PatchMatch stereo, Bleyer et al. 2011) in a band of the window's
  /// half-size around the SAD result's discontinuities and holes: per pixel the best plane
  /// d = c + a dx + b dy by warped, adaptive-support-weighted SAD over both pairs, from local plane
  /// fits, neighbours' planes and random perturbations; holes are filled where a plane explains the
  /// window about as well as the band's valid pixels; a filled or moved pixel is kept only where
  /// at least 4 of its 8 neighbours lie on its plane (within 0.5 px). Off by default in the
  /// matcher (comparable to StereoBM); on in the range image (StereoConfig).
  bool slanted_refinement = false;
  int slanted_iterations = 3;            ///< red-black propagation sweeps of that refinement
  /// The refinement's hole fill follows the plane's slope: a hole's plane must meet the nearest
  /// valid pixel in some direction at that pixel (carried along its slope), and its neighbours'
  /// tolerance grows with the slope. Fills the holes on a shell's steep limbs; off by default.
  bool slanted_follow_slope = false;
  /// Support of a second SAD pass over a band of the window's half-size around the first pass's
  /// discontinuities (4-neighbours > 1.5 px apart) and holes, before the slanted refinement:
  /// "centred" = no second pass; "shiftable" = shiftable windows (Bobick & Intille 1999): the cost
  /// of a disparity is the smallest window SAD over the windows that contain the pixel (offsets up
  /// to the half-size), so a window beside a depth edge need not straddle it (foreground
  /// fattening), the value carried to the pixel along its surface's slope; "multiple" = multiple
  /// windows (Hirschmueller, Innocent & Garibaldi 2002): 3 x 3 sub-windows of a third of the
  /// window, the centre one plus the best 4 of the other 8. Both: with two pairs, twice the better
  /// pair's cost (one of them may be occluded next to the edge); candidates are the first pass's
  /// disparities in the pixel's window +- 3, validated as the first pass (uniqueness over the
  /// candidates, texture and sub-pixel on the chosen window). Off ("centred") by default, here and
  /// in StereoConfig: on the simulator's paper scenes both fill most silhouette holes but put
  /// shell pixels next to the limbs onto the soil (bad-1 1.33 -> 2.24 / 1.98 %).
  std::string support_windows = "centred";
  int threads = 0;                       ///< OpenMP threads; 0 = runtime default
};

/// Options from the configuration section (block size, sub-pixel, validation).
MatchOptions match_options_from(const StereoConfig& config);

/// Multiple-baseline SAD on a common disparity axis d in [min_disparity, min_disparity + num_disparities),
/// in units of a pair with scale 1. Returns CV_32FC1 disparities (sub-pixel), NaN where invalid.
/// A pixel uses every pair whose window stays in view over the whole range; near the borders that
/// is one pair alone; with none, the pixel is invalid. Throws InvalidInput on bad input.
cv::Mat match_multibaseline(const cv::Mat& reference, const std::vector<StereoPair>& pairs, int min_disparity,
                            int num_disparities, const MatchOptions& options = {});

/// Binocular mode: rectified left/right (right sees the left pixel at u - d). Same matcher.
cv::Mat match_pair(const cv::Mat& left, const cv::Mat& right, int min_disparity, int num_disparities,
                   const MatchOptions& options = {});

/// Disparity range [min, min + num) covering the depths [min_depth_mm, max_depth_mm] for f*B (px*mm).
void disparity_range_for_depth(double focal_baseline_px_mm, double min_depth_mm, double max_depth_mm,
                               int& min_disparity, int& num_disparities);

/// Histogram of the fractional parts d - floor(d) of the finite disparities, `bins` equal bins on [0, 1)
/// (counts). A pixel-locking sub-pixel method piles them up near 0 and 1.
std::vector<double> subpixel_histogram(const cv::Mat& disparity, int bins = 10);

}  // namespace excavision
