// Internal interface of the SAD band kernel (stereo_kernel.inl). Plain pointers only: the kernel is
// compiled twice (baseline and AVX2, chosen at run time), and a translation unit built for AVX2 must
// not emit inline library code (std::, cv::) that the linker could share with baseline code.
#pragma once
#include <cstddef>
#include <cstdint>

namespace excavision::stereo_detail {

struct KernelPair {
  const uint8_t* ref = nullptr;   ///< prefiltered reference (row-major, ref_step bytes per row)
  std::ptrdiff_t ref_step = 0;
  /// Linearised target: horizontal = rows reversed (T(y, x - j) at tgt[y*step + W-1-x+j]),
  /// vertical = transposed and flipped (T(y - j, x) at tgt[x*step + H-1-y+j]); contiguous in j.
  /// Each row has at least 32 readable bytes past its end (the AVX2 kernel reads whole vectors of
  /// disparities, up to 15 past the range; their costs are masked out).
  const uint8_t* tgt = nullptr;
  std::ptrdiff_t tgt_step = 0;
  int vertical = 0;
  int jmin = 0, D = 0;            ///< this pair's own integer disparity axis [jmin, jmin + D)
  const int* idx = nullptr;       ///< common k -> own index idx[k] (and idx[k]+1) ...
  const float* w = nullptr;       ///< ... with weight w[k] on idx[k]+1; nullptr = identity axis
  const uint16_t* texture = nullptr; ///< window sum of |derivative| along this pair's baseline
  std::ptrdiff_t texture_step = 0;     ///< in uint16 elements
  double scale = 1.0;
  /// 0: the window stays inside the target over the whole range. 1: a stripe along the image side
  /// where it does only for own disparities j <= (x or y) - r (the window's far side reaches the
  /// target's first column or row); the kernel masks the rest (generic path only, never fused).
  int partial = 0;
};

struct KernelBand {
  int W = 0, H = 0;
  int x0 = 0, x1 = 0, y0 = 0, y1 = 0;  ///< output pixels [x0, x1) x [y0, y1)
  int r = 7;
  int dmin = 0, Dc = 0;                ///< common axis
  int np = 0;
  KernelPair pairs[2];
  int fused = 0;                       ///< all pairs on the identity axis: sum ADs before aggregating
  int wide = 0;                        ///< 32-bit costs (uint16 would overflow)
  int max_ad = 255;                    ///< largest absolute difference of one pair (2 x prefilter cap)
  int subpixel = 1;                    ///< 0 none, 1 equiangular, 2 parabola
  int uniqueness = 15;
  float texture_threshold = 0.f;
  int lr_max_diff = -1;
  int lr_pair = -1;                    ///< index of the horizontal pair for the reference-back check
  int lr_keep_occluded = 1;            ///< with two pairs, keep pixels the check finds occluded (see lr_check)
  float* out = nullptr;                ///< disparity (common axis), NaN invalid
  std::ptrdiff_t out_step = 0;         ///< in floats
  void* workspace = nullptr;           ///< kernel_workspace_bytes(band)
};

std::size_t kernel_workspace_bytes(const KernelBand& band);
void run_band_baseline(const KernelBand& band);
void run_band_avx2(const KernelBand& band);
/// Whether run_band runs the AVX2 build: the CPU has AVX2 (x86, GCC or Clang); false elsewhere.
bool band_kernel_uses_avx2();
/// The band kernel the matcher runs: run_band_avx2 when band_kernel_uses_avx2(), else the baseline.
void run_band(const KernelBand& band);

}  // namespace excavision::stereo_detail
