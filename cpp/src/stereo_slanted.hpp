// Internal: slanted-plane refinement of a SAD disparity image in a band around its depth
// discontinuities and holes (PatchMatch stereo, Bleyer, Rhemann & Rother 2011, limited to the band).
#pragma once
#include <cmath>
#include <cstdint>
#include <vector>

#include <opencv2/core.hpp>

namespace excavision::stereo_detail {

// Discontinuities of a disparity image (NaN invalid): 255 at a valid pixel whose 4-neighbour is
// valid and more than jump_px away, or is a hole where hole_counts(x, y) (a hole counts only
// where some pair could match, not in the frame the window cannot reach); 0 elsewhere.
template <class HoleCounts>
cv::Mat disparity_edges(const cv::Mat& disp, float jump_px, int threads, HoleCounts hole_counts) {
  const int H = disp.rows, W = disp.cols;
  cv::Mat edge(H, W, CV_8U, cv::Scalar(0));
#pragma omp parallel for num_threads(threads) schedule(static)
  for (int y = 0; y < H; ++y) {
    const float* d = disp.ptr<float>(y);
    uint8_t* e = edge.ptr<uint8_t>(y);
    for (int x = 0; x < W; ++x) {
      if (!(d[x] == d[x])) continue;
      bool jump = false;
      const int nx[4] = {x - 1, x + 1, x, x}, ny[4] = {y, y, y - 1, y + 1};
      for (int k = 0; k < 4 && !jump; ++k) {
        if (nx[k] < 0 || nx[k] >= W || ny[k] < 0 || ny[k] >= H) continue;
        const float q = disp.ptr<float>(ny[k])[nx[k]];
        jump = q == q ? std::fabs(q - d[x]) > jump_px : hole_counts(nx[k], ny[k]);
      }
      e[x] = jump ? 255 : 0;
    }
  }
  return edge;
}

// Sums of a least-squares plane dd = c + a dx + b dy over samples (dx, dy, dd): s = n, sx, sy,
// sxx, syy, sxy, sd, sxd, syd.
struct PlaneMoments {
  double s[9] = {0, 0, 0, 0, 0, 0, 0, 0, 0};
  void add(double dx, double dy, double dd) {
    s[0] += 1;
    s[1] += dx;
    s[2] += dy;
    s[3] += dx * dx;
    s[4] += dy * dy;
    s[5] += dx * dy;
    s[6] += dd;
    s[7] += dx * dd;
    s[8] += dy * dd;
  }
};

struct SlantedPair {
  cv::Mat ref;      ///< prefiltered reference (8-bit), as the matcher used it for this pair
  cv::Mat tgt;      ///< prefiltered target (8-bit, not linearised)
  bool vertical = false;
  double scale = 1.0;  ///< target offset = scale * d along x (horizontal) or y (vertical)
  int lo = 0, hi = -1; ///< pixel centres (x or y) whose window stays in the target over the range
  /// [plo, lo): the matcher's partial stripe (KernelPair::partial): where another pair takes part
  /// too, this one does for the disparities its window can evaluate (scale x d <= centre - r)
  int plo = 0;
};

struct SlantedParams {
  int r = 7;                     ///< window half-size (the matcher's)
  float dmin = 0.f, dmax = 0.f;  ///< disparity range on the common axis
  int iterations = 3;            ///< red-black propagation sweeps
  float gamma = 30.f;            ///< adaptive support weight exp(-|I(q) - I(p)| / gamma); <= 0: uniform
  float truncate = 20.f;         ///< per-pixel absolute difference truncated here (prefiltered units)
  float max_slope = 3.f;         ///< |dd/dx|, |dd/dy| bound (px/px)
  float jump_px = 1.f;           ///< neighbours further apart than this mark a discontinuity
  float fill_factor = 1.1f;      ///< a hole is filled when its cost <= this x the band's median cost ...
  float rival_ratio = 1.5f;      ///< ... or when every rival surface costs >= this x its plane (see refine_slanted)
  float rival_fill_factor = 2.f; ///< ... and its cost <= this x the band's median cost
  float keep_px = 0.5f;          ///< a valid pixel keeps its SAD value unless the plane moves it further
  int support_min = 4;           ///< a changed pixel needs this many of its 8 neighbours on its plane ...
  float support_px = 0.5f;       ///< ... within this (their proposed values: plane if changed, else SAD)
  int stride = 2;                ///< window sample step (2: 8 x 8 of the 15 x 15 window)
  /// The two fill checks follow the plane's slope: a hole's plane is compared with the nearest
  /// valid SAD pixel at that pixel (not its value at the hole), and the neighbours' tolerance is
  /// support_px x (1 + the larger |slope|). Off: both at the hole's value, as before. On a shell's
  /// steep limb the plane's value at the hole is pixels from the valid pixel a few pixels inwards,
  /// so the right plane was refused there (18 paper scenes: 3,440 of the 5,834 shell holes within
  /// 5 mm of a silhouette where neither pair is occluded had a plane within 1 px of the truth).
  bool follow_slope = false;
};

/// Refines `disp` (CV_32FC1, NaN invalid) in place. `raw` is the reference image (weights).
/// `rival_filled` (optional): 1 where a hole was filled through rival_ratio (not the cost limit).
void refine_slanted(cv::Mat& disp, const cv::Mat& raw, const std::vector<SlantedPair>& pairs,
                    const SlantedParams& p, int threads, cv::Mat* rival_filled = nullptr);

}  // namespace excavision::stereo_detail
