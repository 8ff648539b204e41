// Multiple-baseline SAD stereo: input checks, prefilter, target layout, the split of the image into
// cells by which pairs see a pixel, OpenMP over row bands, speckle filter. The aggregation itself is
// in stereo_kernel.inl.
#include "excavision/stereo.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <sstream>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>
#ifdef _OPENMP
#include <omp.h>
#endif

#include "excavision/errors.hpp"
#include "stereo_kernel.hpp"
#include "stereo_shiftable.hpp"
#include "stereo_slanted.hpp"

namespace excavision {
namespace {

using stereo_detail::KernelBand;
using stereo_detail::KernelPair;

void check_image(const cv::Mat& m, const std::string& what) {
  if (m.empty()) throw InvalidInput(what + " is empty");
  if (m.type() != CV_8UC1)
    throw InvalidInput(what + " must be an 8-bit single-channel (grey) image, got OpenCV type " +
                       std::to_string(m.type()));
}

void check_options(const MatchOptions& o) {
  if (o.block_size < 3 || o.block_size % 2 == 0)
    throw InvalidInput("block_size must be odd and >= 3, got " + std::to_string(o.block_size));
  if (o.subpixel != "equiangular" && o.subpixel != "parabola" && o.subpixel != "none")
    throw InvalidInput("subpixel must be 'equiangular', 'parabola' or 'none', got '" + o.subpixel + "'");
  if (o.prefilter != "sobel" && o.prefilter != "none")
    throw InvalidInput("prefilter must be 'sobel' or 'none', got '" + o.prefilter + "'");
  if (o.prefilter_cap < 1 || o.prefilter_cap > 127)
    throw InvalidInput("prefilter_cap must be in [1, 127], got " + std::to_string(o.prefilter_cap));
  if (o.texture_threshold < 0) throw InvalidInput("texture_threshold must be >= 0");
  if (o.uniqueness_ratio < 0 || o.uniqueness_ratio > 99) throw InvalidInput("uniqueness_ratio must be in [0, 99]");
  if (o.speckle_window_px < 0) throw InvalidInput("speckle_window_px must be >= 0");
  if (!std::isfinite(o.speckle_range_px) || o.speckle_range_px < 0) throw InvalidInput("speckle_range_px must be >= 0");
  if (o.threads < 0) throw InvalidInput("threads must be >= 0");
  if (o.slanted_iterations < 1 || o.slanted_iterations > 100)
    throw InvalidInput("slanted_iterations must be in [1, 100], got " + std::to_string(o.slanted_iterations));
  if (o.support_windows != "centred" && o.support_windows != "shiftable" && o.support_windows != "multiple")
    throw InvalidInput("support_windows must be 'centred', 'shiftable' or 'multiple', got '" + o.support_windows + "'");
  if (o.window_correction_smoothing_px < 1 || o.window_correction_smoothing_px % 2 == 0)
    throw InvalidInput("window_correction_smoothing_px must be odd and >= 1, got " +
                       std::to_string(o.window_correction_smoothing_px));
}

/// Derivative along the pair's baseline, clipped and offset to [0, 2 cap] (StereoBM's XSOBEL
/// prefilter, and its transpose for the vertical pair): removes the brightness offset between
/// cameras and keeps the texture that can be matched along that epipolar direction. Sobel to 16S,
/// then saturate(d + cap) clips the low end and a min the high end, in two 8-bit passes.
cv::Mat prefiltered(const cv::Mat& img, bool vertical, const MatchOptions& o) {
  if (o.prefilter == "none") return img;
  cv::Mat d, out;
  cv::Sobel(img, d, CV_16S, vertical ? 0 : 1, vertical ? 1 : 0, 3, 1.0, 0.0, cv::BORDER_REPLICATE);
  d.convertTo(out, CV_8U, 1.0, o.prefilter_cap);
  cv::min(out, cv::Scalar(2 * o.prefilter_cap), out);
  return out;
}

/// Window sum of |clipped derivative| (StereoBM's texture measure) from the prefiltered image, in
/// uint16 (exact up to 45 x 45 windows at cap 31; larger sums saturate, still above any threshold).
cv::Mat texture_map(const cv::Mat& img, const cv::Mat& pref, bool vertical, const MatchOptions& o) {
  cv::Mat a;
  if (o.prefilter == "none") {
    cv::Mat d;
    cv::Sobel(img, d, CV_16S, vertical ? 0 : 1, vertical ? 1 : 0, 3, 1.0, 0.0, cv::BORDER_REPLICATE);
    d = cv::abs(d);
    cv::min(d, cv::Scalar(o.prefilter_cap), d);
    d.convertTo(a, CV_8U);
  } else {
    cv::absdiff(pref, cv::Scalar(o.prefilter_cap), a);
  }
  cv::Mat t;
  cv::boxFilter(a, t, CV_16U, cv::Size(o.block_size, o.block_size), cv::Point(-1, -1), false, cv::BORDER_REPLICATE);
  return t;
}

/// The target linearised so that disparities are contiguous (see KernelPair::tgt), with `spare`
/// bytes at the end of each row: 32 for the AVX2 kernel's whole-vector reads, plus the disparity
/// range for the partial stripe (KernelPair::partial), whose windows read past the target's first
/// column or row for the disparities they then mask.
cv::Mat linearised_target(const cv::Mat& t, bool vertical, uchar fill, int spare) {
  const int rows = vertical ? t.cols : t.rows, cols = vertical ? t.rows : t.cols;
  cv::Mat padded(rows, cols + spare, CV_8UC1);
  padded.colRange(cols, cols + spare).setTo(cv::Scalar(fill));
  cv::Mat roi = padded.colRange(0, cols);
  if (vertical) cv::rotate(t, roi, cv::ROTATE_90_CLOCKWISE);  // transpose, then mirror each row
  else cv::flip(t, roi, 1);
  CV_Assert(roi.data == padded.data);
  return padded;
}

/// cv::filterSpeckles on a CV_16S image (4-connected regions of neighbours within max_diff, regions
/// of at most max_size pixels set to `bad`), with the same result, but on runs and parallel over
/// row bands: a run is a horizontal stretch of connected pixels, named by the index of its first
/// pixel; runs of a band are joined by union-find on the vertical links (parents always have the
/// smaller index), then the seams between bands, then region sizes from the run lengths.
/// cv::filterSpeckles is one serial per-pixel flood fill, a fifth of the matcher's time.
void filter_speckles(cv::Mat& fixed, short bad, int max_size, int max_diff, int threads) {
  CV_Assert(fixed.type() == CV_16SC1 && fixed.isContinuous());
  const int W = fixed.cols, H = fixed.rows, N = W * H;
  thread_local std::vector<int> rid_v, par_v, len_v;  // kept between calls: no page faults per image
  if (rid_v.size() < static_cast<std::size_t>(N)) {
    rid_v.resize(N);
    par_v.resize(N);
    len_v.resize(N);
  }
  short* d = fixed.ptr<short>(0);
  int *rid = rid_v.data(), *par = par_v.data(), *len = len_v.data();
  auto find = [par](int p) {
    while (par[p] != p) {
      par[p] = par[par[p]];
      p = par[p];
    }
    return p;
  };
  auto unite = [&find, par](int a, int b) {
    a = find(a);
    b = find(b);
    if (a < b) par[b] = a;
    else if (b < a) par[a] = b;
  };
  auto close = [d, max_diff](int p, int q) { return std::abs(static_cast<int>(d[p]) - static_cast<int>(d[q])) <= max_diff; };
  const int nb = std::max(1, std::min(threads, H / 16));
  std::vector<int> y0(nb + 1);
  for (int k = 0; k <= nb; ++k) y0[k] = static_cast<int>(static_cast<long long>(H) * k / nb);
  std::vector<std::vector<int>> starts(nb);
#pragma omp parallel for num_threads(nb) schedule(static)
  for (int k = 0; k < nb; ++k) {  // links stay inside the band: no two threads touch one tree
    std::vector<int>& st = starts[k];
    for (int y = y0[k]; y < y0[k + 1]; ++y) {
      const int row = y * W;
      int run = -1;
      for (int x = 0; x < W; ++x) {
        const int p = row + x;
        if (d[p] == bad) {
          rid[p] = run = -1;
          continue;
        }
        if (run < 0 || !close(p, p - 1)) {
          run = p;
          par[p] = p;
          len[p] = 0;
          st.push_back(p);
        }
        rid[p] = run;
        ++len[run];
      }
      if (y == y0[k]) continue;
      int la = -1, lb = -1;  // the last pair of runs joined: a run pair shares many columns
      for (int x = 0; x < W; ++x) {
        const int p = row + x, a = rid[p], b = rid[p - W];
        if (a < 0 || b < 0 || (a == la && b == lb) || !close(p, p - W)) continue;
        unite(a, b);
        la = a;
        lb = b;
      }
    }
    for (int s : st) par[s] = par[par[s]];  // in index order: every run now points at its band root
  }
  for (int k = 1; k < nb; ++k)
    for (int x = 0; x < W; ++x) {
      const int p = y0[k] * W + x;
      if (rid[p] >= 0 && rid[p - W] >= 0 && close(p, p - W)) unite(rid[p], rid[p - W]);
    }
  // Region sizes on the roots (len of a root becomes its region's size; runs are few).
  thread_local std::vector<int> size_v;
  if (size_v.size() < static_cast<std::size_t>(N)) size_v.resize(N);
  int* sz = size_v.data();
  for (int k = 0; k < nb; ++k)
    for (int s : starts[k]) sz[s] = 0;
  for (int k = 0; k < nb; ++k)
    for (int s : starts[k]) {
      int q = s;
      while (par[q] != q) q = par[q];
      par[s] = q;
      sz[q] += len[s];
    }
#pragma omp parallel for num_threads(nb) schedule(static)
  for (int k = 0; k < nb; ++k)
    for (int p = y0[k] * W; p < y0[k + 1] * W; ++p)
      if (rid[p] >= 0 && sz[par[rid[p]]] <= max_size) d[p] = bad;
}

/// See MatchOptions::window_correction. Windows of the matcher's size (B) and of the smoothing
/// size (S); averages are taken over the valid pixels only (normalised box filters; the outside of
/// the image and NaN count as invalid). The matched y is about the window average of the true d,
/// y ~ d + a lap d with a = (B^2 - 1) / 24; then B y ~ d + 2 a lap d, B B y ~ d + 3 a lap d and
/// S y ~ d + (a + a_S) lap d with a_S = a (S^2 - 1) / (B^2 - 1). So S y + g (B y - B B y) with
/// g = 1 + (S^2 - 1) / (B^2 - 1) is free of the second-order (curvature) bias and, for S > 1, also
/// averages the matching noise over S x S; S = 1 is the plain Van Cittert step y + B y - B B y.
/// Applied only where the B and the S windows are (all but a percent) valid, so never across a
/// silhouette with missing pixels, and where the step is below half a pixel.
/// cv::boxFilter (normalised, BORDER_CONSTANT) of src into dst, over row blocks in parallel when
/// threads > 1 (OpenCV runs this filter on one thread; serial, the three filters of the correction
/// were a quarter of the range image's instructions, all on the main thread). A block of a Mat is a
/// view into it, so its windows still read the rows above and below (OpenCV filters an ROI with its
/// real neighbours) and the image edges keep the constant border. OpenCV sums float images in
/// double: for disparities and 0/1 counts the running sums are exact, so the result does not
/// depend on where a block starts (checked bit-identical against one whole-image call).
void box_filter_rows(const cv::Mat& src, cv::Mat& dst, int ddepth, cv::Size k, int threads) {
  const int nb = threads > 1 ? std::max(1, std::min(4 * threads, src.rows / std::max(4 * k.height, 1))) : 1;
  if (nb == 1) {
    cv::boxFilter(src, dst, ddepth, k, cv::Point(-1, -1), true, cv::BORDER_CONSTANT);
    return;
  }
  dst.create(src.size(), CV_MAKETYPE(ddepth, src.channels()));
#pragma omp parallel for num_threads(threads) schedule(static)
  for (int b = 0; b < nb; ++b) {
    const int y0 = static_cast<int>(static_cast<long long>(src.rows) * b / nb);
    const int y1 = static_cast<int>(static_cast<long long>(src.rows) * (b + 1) / nb);
    cv::Mat out = dst.rowRange(y0, y1);
    cv::boxFilter(src.rowRange(y0, y1), out, ddepth, k, cv::Point(-1, -1), true, cv::BORDER_CONSTANT);
  }
}

void correct_window_bias(cv::Mat& disp, int block, int smooth, int threads) {
  const cv::Size kb(block, block), ks(smooth, smooth);
  // (y, valid) interleaved: one box filter gives both the sum and the count of a window. Buffers
  // kept between calls (no page faults on every image; box filters reuse a destination of the
  // right size and type).
  thread_local cv::Mat yv_t, b1_t, bs_t, by_t, s2_t;
  // Plain references: inside the parallel loops below the name of a thread_local would be each
  // worker's own (empty) buffer.
  cv::Mat &yv = yv_t, &b1 = b1_t, &bs = bs_t, &by = by_t, &s2 = s2_t;
  yv.create(disp.size(), CV_32FC2);
  by.create(disp.size(), CV_32FC1);
  // The per-pixel passes run over row blocks in parallel (serial, they were most of the
  // correction's time and limited the two-thread scaling of the range image).
#pragma omp parallel for num_threads(threads) schedule(static)
  for (int y = 0; y < disp.rows; ++y) {  // NaN -> 0 for the running sums, and the validity mask
    const float* d = disp.ptr<float>(y);
    float* p = yv.ptr<float>(y);
    for (int x = 0; x < disp.cols; ++x) {
      const bool ok = d[x] == d[x];
      p[2 * x] = ok ? d[x] : 0.f;
      p[2 * x + 1] = ok ? 1.f : 0.f;
    }
  }
  box_filter_rows(yv, b1, CV_32F, kb, threads);
#pragma omp parallel for num_threads(threads) schedule(static)
  for (int y = 0; y < disp.rows; ++y) {  // B y on the valid pixels (0 elsewhere: the next sum skips them)
    const float *p = b1.ptr<float>(y), *v = yv.ptr<float>(y);
    float* b = by.ptr<float>(y);
    for (int x = 0; x < disp.cols; ++x) b[x] = v[2 * x + 1] > 0.f ? p[2 * x] / p[2 * x + 1] : 0.f;
  }
  box_filter_rows(by, s2, CV_32F, kb, threads);  // B B y (/ count)
  if (smooth > 1) box_filter_rows(yv, bs, CV_32F, ks, threads);
  const float gain = 1.f + static_cast<float>(smooth * smooth - 1) / static_cast<float>(block * block - 1);
  constexpr float kMinValid = 0.99f;
#pragma omp parallel for num_threads(threads) schedule(static)
  for (int y = 0; y < disp.rows; ++y) {
    float* d = disp.ptr<float>(y);
    const float *p1 = by.ptr<float>(y), *p2 = s2.ptr<float>(y), *w = b1.ptr<float>(y);
    const float* ps = smooth > 1 ? bs.ptr<float>(y) : nullptr;
    for (int x = 0; x < disp.cols; ++x) {
      const float w1 = w[2 * x + 1];
      if (!(d[x] == d[x]) || w1 < kMinValid) continue;
      float base = d[x];
      if (smooth > 1) {
        if (ps[2 * x + 1] < kMinValid) continue;
        base = ps[2 * x] / ps[2 * x + 1];
      }
      const float c = base + gain * (p1[x] - p2[x] / w1) - d[x];
      if (c < 0.5f && c > -0.5f) d[x] += c;
    }
  }
}

struct PairPrep {
  cv::Mat ref, tgt, texture;
  cv::Mat tgt_plain;  ///< prefiltered target, not linearised (slanted refinement)
  bool vertical = false;
  double scale = 1.0;
  int jmin = 0, D = 0;
  std::vector<int> idx;
  std::vector<float> w;
  bool identity = true;
  int lo = 0, hi = -1;  ///< valid pixel centres along the baseline direction (x or y), inclusive
  /// [plo, lo): the partial stripe, where the window stays inside the target for own disparities
  /// j <= centre - r only (plo: the first centre with j = jmin among them)
  int plo = 0;
};

}  // namespace

MatchOptions match_options_from(const StereoConfig& c) {
  MatchOptions o;
  o.block_size = c.block_size;
  o.subpixel = c.subpixel;
  o.prefilter = c.prefilter;
  o.prefilter_cap = c.prefilter_cap;
  o.texture_threshold = c.texture_threshold;
  o.uniqueness_ratio = c.uniqueness_ratio;
  o.lr_max_diff = c.lr_max_diff;
  o.lr_keep_occluded = c.lr_keep_occluded;
  o.speckle_window_px = c.speckle_window_px;
  o.speckle_range_px = c.speckle_range_px;
  o.window_correction = c.window_correction;
  o.window_correction_smoothing_px = c.window_correction_smoothing_px;
  o.slanted_refinement = c.slanted_refinement;
  o.slanted_iterations = c.slanted_iterations;
  o.slanted_follow_slope = c.slanted_follow_slope;
  o.support_windows = c.support_windows;
  return o;
}

namespace stereo_detail {
std::size_t kernel_workspace_bytes(const KernelBand& b) {
  const std::size_t ncols = b.x1 - b.x0 + 2 * b.r, n = b.x1 - b.x0, cs = b.wide ? 4 : 2;
  std::size_t bytes = 0;
  auto add = [&bytes](std::size_t x) { bytes += (x + 63) & ~std::size_t(63); };
  const int nacc = b.fused ? 1 : b.np;
  for (int a = 0; a < nacc; ++a) {
    const std::size_t D = b.fused ? b.Dc : b.pairs[a].D;
    add(cs * ncols * D);
    add(cs * D);
  }
  add(4 * static_cast<std::size_t>(b.Dc));
  add(4 * n);
  add(4 * n);
  add(4 * static_cast<std::size_t>(b.W));
  add(4 * static_cast<std::size_t>(b.W));
  add(cs * (2 * static_cast<std::size_t>(b.Dc) + 32));
  // The AVX2 fast path: column sums and the ring of 2r+1 rows of differences, disparities padded
  // to a multiple of 16; one of each per pair in the partial stripes (not fused).
  const std::size_t dv = (static_cast<std::size_t>(b.Dc) + 15) / 16 * 16;
  std::size_t fast = 0;
  auto addf = [&fast](std::size_t x) { fast += (x + 63) & ~std::size_t(63); };
  for (int a = 0; a < (b.fused ? 1 : 2); ++a) {
    addf(2 * ncols * dv);
    addf((2 * static_cast<std::size_t>(b.r) + 1) * ncols * dv);
  }
  addf(4 * n);
  addf(4 * n);
  addf(4 * static_cast<std::size_t>(b.W));
  addf(4 * static_cast<std::size_t>(b.W));
  addf(2 * (2 * dv + 32));
  return std::max(bytes, fast);
}

bool band_kernel_uses_avx2() {
#if defined(__GNUC__) && (defined(__x86_64__) || defined(__i386__))
  return __builtin_cpu_supports("avx2");
#else
  return false;
#endif
}

void run_band(const KernelBand& band) {
  if (band_kernel_uses_avx2()) run_band_avx2(band);
  else run_band_baseline(band);
}
}  // namespace stereo_detail

cv::Mat match_multibaseline(const cv::Mat& reference, const std::vector<StereoPair>& pairs, int min_disparity,
                            int num_disparities, const MatchOptions& o) {
  check_options(o);
  check_image(reference, "reference image");
  if (pairs.empty() || pairs.size() > 2)
    throw InvalidInput("need 1 or 2 stereo pairs (binocular or L-shaped trinocular), got " +
                       std::to_string(pairs.size()));
  const int W = reference.cols, H = reference.rows, r = o.block_size / 2;
  if (o.block_size > W || o.block_size > H)
    throw InvalidInput("block_size " + std::to_string(o.block_size) + " exceeds the image size " +
                       std::to_string(W) + "x" + std::to_string(H));
  if (num_disparities < 1) throw InvalidInput("num_disparities must be >= 1, got " + std::to_string(num_disparities));
  const int dmin = min_disparity, Dc = num_disparities;

  std::vector<PairPrep> prep(pairs.size());
  for (std::size_t p = 0; p < pairs.size(); ++p) {
    const StereoPair& sp = pairs[p];
    const std::string name = "target image " + std::to_string(p + 1);
    check_image(sp.target, name);
    if (sp.target.size() != reference.size())
      throw InvalidInput(name + " is " + std::to_string(sp.target.cols) + "x" + std::to_string(sp.target.rows) +
                         ", the reference " + std::to_string(W) + "x" + std::to_string(H));
    if (!std::isfinite(sp.scale) || sp.scale <= 0.0)
      throw InvalidInput(name + ": disparity scale must be finite and > 0");
    PairPrep& q = prep[p];
    q.vertical = sp.direction == PairDirection::Vertical;
    q.scale = sp.scale;
    const double lo = sp.scale * dmin, hi = sp.scale * (dmin + Dc - 1);
    q.identity = sp.scale == 1.0;
    q.jmin = q.identity ? dmin : static_cast<int>(std::floor(lo));
    const int jmax = q.identity ? dmin + Dc - 1 : static_cast<int>(std::ceil(hi));
    q.D = std::max(jmax - q.jmin + 1, 2);
    const int extent = q.vertical ? H : W;
    // The pixel range whose window stays inside the target over the whole disparity range.
    q.lo = r + std::max(q.jmin + q.D - 1, 0);
    q.hi = extent - 1 - r + std::min(q.jmin, 0);
    q.plo = std::min(r + std::max(q.jmin, 0), q.lo);
    if (q.hi < q.lo) {
      std::ostringstream s;
      s << "disparity range [" << dmin << ", " << dmin + Dc << ") (x" << sp.scale << " for " << name
        << ") with block_size " << o.block_size << " exceeds the image " << (q.vertical ? "height " : "width ")
        << extent;
      throw InvalidInput(s.str());
    }
    if (!q.identity) {
      q.idx.resize(Dc);
      q.w.resize(Dc);
      for (int k = 0; k < Dc; ++k) {
        const double j = sp.scale * (dmin + k) - q.jmin;
        int i0 = std::min(static_cast<int>(std::floor(j)), q.D - 2);
        q.idx[k] = i0;
        q.w[k] = static_cast<float>(j - i0);
      }
    }
  }
  int threads = o.threads;
#ifdef _OPENMP
  if (threads == 0) threads = omp_get_max_threads();
#else
  threads = 1;
#endif
  // Per-pair images (prefilter, linearised target, texture): independent, so one thread per pair.
  // All input checks are done above: nothing in this region throws on valid input.
  const int npairs = static_cast<int>(pairs.size());
#pragma omp parallel for num_threads(std::min(threads, npairs)) schedule(static)
  for (int p = 0; p < npairs; ++p) {
    PairPrep& q = prep[p];
    q.ref = prefiltered(reference, q.vertical, o);
    q.tgt_plain = prefiltered(pairs[p].target, q.vertical, o);
    q.tgt = linearised_target(q.tgt_plain, q.vertical,
                              static_cast<uchar>(o.prefilter == "none" ? 0 : o.prefilter_cap), 32 + q.D);
    q.texture = texture_map(reference, q.ref, q.vertical, o);
  }
  const int max_ad = o.prefilter == "sobel" ? 2 * o.prefilter_cap : 255;
  const bool wide =
      static_cast<long long>(o.block_size) * o.block_size * max_ad * static_cast<long long>(pairs.size()) > 65535;

  // Cells: x split where a horizontal pair comes into view, y where a vertical one does.
  std::vector<int> xs{r, W - r}, ys{r, H - r};
  for (const PairPrep& q : prep) {
    auto& v = q.vertical ? ys : xs;
    v.push_back(q.plo);
    v.push_back(q.lo);
    v.push_back(q.hi + 1);
  }
  auto tidy = [](std::vector<int>& v, int a, int b) {
    for (int& x : v) x = std::clamp(x, a, b);
    std::sort(v.begin(), v.end());
    v.erase(std::unique(v.begin(), v.end()), v.end());
  };
  tidy(xs, r, W - r);
  tidy(ys, r, H - r);

  // NaN outside the kernel's cells; filled over row blocks in parallel (a serial fill was ~1 % of
  // the matcher's instructions, all on the main thread).
  cv::Mat out(H, W, CV_32FC1);
#pragma omp parallel for num_threads(threads) schedule(static)
  for (int y = 0; y < H; ++y) std::fill_n(out.ptr<float>(y), W, std::numeric_limits<float>::quiet_NaN());
  std::vector<KernelBand> tasks;
  for (std::size_t iy = 0; iy + 1 < ys.size(); ++iy) {
    for (std::size_t ix = 0; ix + 1 < xs.size(); ++ix) {
      KernelBand b;
      b.W = W;
      b.H = H;
      b.x0 = xs[ix];
      b.x1 = xs[ix + 1];
      b.r = r;
      b.dmin = dmin;
      b.Dc = Dc;
      b.fused = 1;
      b.wide = wide;
      b.max_ad = max_ad;
      b.subpixel = o.subpixel == "equiangular" ? 1 : o.subpixel == "parabola" ? 2 : 0;
      b.uniqueness = o.uniqueness_ratio;
      b.texture_threshold = static_cast<float>(o.texture_threshold);
      b.lr_max_diff = o.lr_max_diff;
      b.lr_keep_occluded = o.lr_keep_occluded ? 1 : 0;
      b.out = out.ptr<float>(0);
      b.out_step = static_cast<std::ptrdiff_t>(out.step1());
      // A pair takes part where its window stays inside its target over the whole range, and in
      // its partial stripe (for the disparities it can evaluate) where another pair takes part
      // too: with two pairs, the stripe along the left side (top side) is then matched by both
      // pairs up to the disparity the horizontal (vertical) pair reaches and by the other one
      // beyond, not by one pair alone for every disparity (in the corner both are partial).
      // Binocular, the stripe stays empty (as StereoBM's).
      int joining = 0;
      for (const PairPrep& q : prep) {
        const int at = q.vertical ? ys[iy] : xs[ix];
        joining += at >= q.plo && at <= q.hi;
      }
      for (const PairPrep& q : prep) {
        const int at = q.vertical ? ys[iy] : xs[ix];
        const bool partial = joining >= 2 && at >= q.plo && at < q.lo;
        if (!partial && (at < q.lo || at > q.hi)) continue;
        KernelPair& kp = b.pairs[b.np];
        kp.partial = partial ? 1 : 0;
        if (partial) b.fused = 0;
        kp.ref = q.ref.ptr<uint8_t>(0);
        kp.ref_step = static_cast<std::ptrdiff_t>(q.ref.step);
        kp.tgt = q.tgt.ptr<uint8_t>(0);
        kp.tgt_step = static_cast<std::ptrdiff_t>(q.tgt.step);
        kp.vertical = q.vertical;
        kp.jmin = q.jmin;
        kp.D = q.D;
        kp.idx = q.identity ? nullptr : q.idx.data();
        kp.w = q.identity ? nullptr : q.w.data();
        kp.texture = q.texture.ptr<uint16_t>(0);
        kp.texture_step = static_cast<std::ptrdiff_t>(q.texture.step1());
        kp.scale = q.scale;
        if (!q.vertical) b.lr_pair = b.np;
        b.fused = b.fused && q.identity;
        ++b.np;
      }
      if (b.np == 0) continue;  // seen by the reference alone: no depth
      // Row bands: one per thread, each re-initialising its column sums (2r+1 rows of overhead).
      const int rows = ys[iy + 1] - ys[iy];
      const int nb = std::max(1, std::min(threads, rows / (4 * (2 * r + 1))));
      for (int k = 0; k < nb; ++k) {
        KernelBand t = b;
        t.y0 = ys[iy] + static_cast<int>(static_cast<long long>(rows) * k / nb);
        t.y1 = ys[iy] + static_cast<int>(static_cast<long long>(rows) * (k + 1) / nb);
        if (t.y1 > t.y0) tasks.push_back(t);
      }
    }
  }
  // Largest tasks first (pixels x (pairs + 1), a rough cost): with dynamic scheduling the small
  // cells along the image sides then fill the gaps at the end instead of starting a big band last.
  std::stable_sort(tasks.begin(), tasks.end(), [](const KernelBand& a, const KernelBand& b) {
    auto cost = [](const KernelBand& t) { return static_cast<long long>(t.x1 - t.x0) * (t.y1 - t.y0) * (t.np + 1); };
    return cost(a) > cost(b);
  });
  const int ntasks = static_cast<int>(tasks.size());
#pragma omp parallel for schedule(dynamic) num_threads(threads)
  for (int i = 0; i < ntasks; ++i) {
    KernelBand t = tasks[i];
    // One workspace per thread, kept between calls (no page faults on every image); 64-byte aligned.
    thread_local std::vector<char> ws;
    const std::size_t need = stereo_detail::kernel_workspace_bytes(t) + 64;
    if (ws.size() < need) ws.assign(need, 0);
    char* base = ws.data();
    t.workspace = base + ((64 - reinterpret_cast<std::uintptr_t>(base) % 64) % 64);
    stereo_detail::run_band(t);
  }

  if (o.speckle_window_px > 0) {
    // cv::filterSpeckles on 1/16-px fixed point, as StereoBM's output; removed pixels -> NaN.
    // One pass to fixed point (NaN -> the "bad" value) and one back, without temporaries.
    const short bad = std::numeric_limits<short>::min();
    // Both passes over row blocks in parallel (serial, they were ~6 % of the matcher's
    // instructions, all on the main thread).
    cv::Mat fixed(H, W, CV_16SC1);
#pragma omp parallel for num_threads(threads) schedule(static)
    for (int y = 0; y < H; ++y) {
      const float* d = out.ptr<float>(y);
      short* f = fixed.ptr<short>(y);
      for (int x = 0; x < W; ++x)
        f[x] = d[x] == d[x] ? static_cast<short>(std::clamp(cvRound(16.0f * d[x]), -32767, 32767)) : bad;
    }
    filter_speckles(fixed, bad, o.speckle_window_px, static_cast<int>(std::lround(o.speckle_range_px * 16.0)), threads);
#pragma omp parallel for num_threads(threads) schedule(static)
    for (int y = 0; y < H; ++y) {
      float* d = out.ptr<float>(y);
      const short* f = fixed.ptr<short>(y);
      for (int x = 0; x < W; ++x)
        if (f[x] == bad) d[x] = std::numeric_limits<float>::quiet_NaN();
    }
  }
  if (o.support_windows != "centred") {
    std::vector<stereo_detail::ShiftablePair> sp;
    for (const PairPrep& q : prep)
      sp.push_back({q.ref, q.tgt_plain, q.texture, q.vertical, q.scale, q.jmin, q.D, q.lo, q.hi});
    stereo_detail::ShiftableParams P;
    P.r = r;
    P.dmin = dmin;
    P.Dc = Dc;
    P.uniqueness = o.uniqueness_ratio;
    P.texture_threshold = static_cast<float>(o.texture_threshold);
    P.subpixel = o.subpixel == "equiangular" ? 1 : o.subpixel == "parabola" ? 2 : 0;
    P.shift = r;
    P.mode = o.support_windows == "multiple" ? 1 : 0;
    stereo_detail::refine_shiftable(out, sp, P, threads);
  }
  cv::Mat rival_filled;
  if (o.slanted_refinement) {
    std::vector<stereo_detail::SlantedPair> sp;
    for (const PairPrep& q : prep) sp.push_back({q.ref, q.tgt_plain, q.vertical, q.scale, q.lo, q.hi, q.plo});
    stereo_detail::SlantedParams P;
    P.r = r;
    P.dmin = static_cast<float>(dmin);
    P.dmax = static_cast<float>(dmin + Dc - 1);
    P.iterations = o.slanted_iterations;
    P.follow_slope = o.slanted_follow_slope;
    stereo_detail::refine_slanted(out, reference, sp, P, threads, o.window_correction ? &rival_filled : nullptr);
  }
  if (o.window_correction) {
    // Holes filled through the rival test (see SlantedParams::rival_ratio) sit in windows that
    // straddle a silhouette; their values are 1.9 mm off in median on the simulator's shells (the
    // SAD pixels 0.49 mm). They take no part in the correction, neither corrected nor as window
    // members of their neighbours' correction (with them, those neighbours got worse: median
    // 0.490 -> 0.498 mm on the pixels valid before, with rival_ratio 1.4 and no cost cap).
    std::vector<std::pair<int, float>> kept;
    if (!rival_filled.empty())
      for (int y = 0; y < H; ++y) {
        const uint8_t* m = rival_filled.ptr<uint8_t>(y);
        float* d = out.ptr<float>(y);
        for (int x = 0; x < W; ++x)
          if (m[x]) {
            kept.emplace_back(y * W + x, d[x]);
            d[x] = std::numeric_limits<float>::quiet_NaN();
          }
      }
    correct_window_bias(out, o.block_size, o.window_correction_smoothing_px, threads);
    for (const auto& [i, v] : kept) out.ptr<float>(i / W)[i % W] = v;
  }
  return out;
}

cv::Mat match_pair(const cv::Mat& left, const cv::Mat& right, int min_disparity, int num_disparities,
                   const MatchOptions& options) {
  check_image(left, "left image");
  return match_multibaseline(left, {StereoPair{right, PairDirection::Horizontal, 1.0}}, min_disparity,
                             num_disparities, options);
}

void disparity_range_for_depth(double fb, double min_depth_mm, double max_depth_mm, int& min_disparity,
                               int& num_disparities) {
  if (!std::isfinite(fb) || fb <= 0.0) throw InvalidInput("focal length x baseline must be finite and > 0");
  if (!std::isfinite(min_depth_mm) || !std::isfinite(max_depth_mm) || min_depth_mm <= 0.0 ||
      max_depth_mm <= min_depth_mm)
    throw InvalidInput("depth range must satisfy 0 < min_depth_mm < max_depth_mm");
  // One disparity of margin each side, so the sub-pixel fit has neighbours at the range ends.
  min_disparity = static_cast<int>(std::floor(fb / max_depth_mm)) - 1;
  const int dmax = static_cast<int>(std::ceil(fb / min_depth_mm)) + 1;
  num_disparities = dmax - min_disparity + 1;
}

std::vector<double> subpixel_histogram(const cv::Mat& disparity, int bins) {
  if (disparity.empty() || disparity.type() != CV_32FC1)
    throw InvalidInput("disparity must be a non-empty float32 image");
  if (bins < 1) throw InvalidInput("bins must be >= 1");
  std::vector<double> h(bins, 0.0);
  for (int y = 0; y < disparity.rows; ++y) {
    const float* d = disparity.ptr<float>(y);
    for (int x = 0; x < disparity.cols; ++x) {
      if (!std::isfinite(d[x])) continue;
      const double f = d[x] - std::floor(d[x]);
      h[std::min(static_cast<int>(f * bins), bins - 1)] += 1.0;
    }
  }
  return h;
}

}  // namespace excavision
