// Internal: second SAD pass with shiftable windows (Bobick & Intille 1999, "Large occlusion stereo";
// the "multiple windows" of Fusiello et al. 1997 and Hirschmueller et al. 2002) in a band around the
// first pass's depth discontinuities and holes. See refine_shiftable.
#pragma once
#include <vector>

#include <opencv2/core.hpp>

namespace excavision::stereo_detail {

struct ShiftablePair {
  cv::Mat ref;      ///< prefiltered reference (8-bit), as the matcher used it for this pair
  cv::Mat tgt;      ///< prefiltered target (8-bit, not linearised)
  cv::Mat texture;  ///< CV_16U window sums of |derivative| at window centres (the matcher's texture map)
  bool vertical = false;
  double scale = 1.0;   ///< target offset = scale * d along x (horizontal) or y (vertical)
  int jmin = 0, D = 0;  ///< the pair's own integer disparity axis [jmin, jmin + D) (the matcher's)
  int lo = 0, hi = -1;  ///< window centres (x or y) whose window stays in the target over the range
};

struct ShiftableParams {
  int r = 7;                 ///< window half-size (the matcher's)
  int dmin = 0, Dc = 0;      ///< common disparity axis [dmin, dmin + Dc)
  int shift = 7;             ///< largest offset (per axis) of the window centre from the pixel
  int shift_step = 1;        ///< offsets -shift, -shift + step, ..., shift (1: every window containing the pixel)
  float jump_px = 1.5f;      ///< 4-neighbours further apart than this mark a discontinuity
  int margin = 3;            ///< candidate disparities: the window's first-pass range +- margin
  float keep_px = 1.f;       ///< a valid pixel takes the new value only when it moves further than this
  int uniqueness = 11;       ///< StereoBM's rule, on the shiftable cost over the candidate range
  float texture_threshold = 10.f;  ///< on the chosen window (its centre's texture sum)
  int subpixel = 1;          ///< 0 none, 1 equiangular, 2 parabola: on the chosen window's own costs
  int mode = 0;              ///< 0 shiftable windows, 1 multiple windows (Hirschmueller 2002: centre + best mw_best of 8)
  int mw_best = 4;
  bool pair_min = true;      ///< with both pairs: twice the better pair's window cost (one may be occluded)
  bool fill_holes = true;    ///< re-match holes of the band too (else valid pixels only)
  bool slope_correction = true;  ///< carry a shifted window's value to the pixel along its surface's slope
  float plane_tol_px = 2.f;  ///< the slope's plane: first-pass pixels of the window within this of its value ...
  int plane_min_px = 20;     ///< ... at least this many (else the pixel is left as it was)
};

/// Re-matches the pixels of `disp` (CV_32FC1, common axis, NaN invalid) within r of a
/// discontinuity: the cost of a disparity is the smallest 15 x 15 SAD (both pairs summed, as the
/// first pass) over the windows that contain the pixel, so a window can avoid the other side of a
/// depth edge (foreground fattening). Returns the number of pixels changed or filled.
int refine_shiftable(cv::Mat& disp, const std::vector<ShiftablePair>& pairs, const ShiftableParams& p, int threads,
                     cv::Mat* changed = nullptr);

}  // namespace excavision::stereo_detail
