// Paper Section 4.3 (1): histogram threshold, binary image, labelling, centres of gravity.
// The labelling is hand-written (label_components) with OpenCV's label order; see third_party_notes.md.
#include "excavision/seeds.hpp"

#include <opencv2/core/hal/intrin.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include "excavision/errors.hpp"
#include "excavision/types.hpp"
#include "bit_runs.hpp"

namespace excavision {
namespace {

// Range and count of the finite values of one row; `bad` is set by a value that is neither NaN
// nor finite and > 0 (validate_depth's rule, checked in the same pass). Four independent
// accumulators: a single min/max chain would wait on the previous pixel's result.
int64_t finite_range(const float* z, int n, float& lo_out, float& hi_out, bool& bad) {
  float lo[4] = {lo_out, lo_out, lo_out, lo_out}, hi[4] = {hi_out, hi_out, hi_out, hi_out};
  int64_t count = 0;
  bool any_bad = false;
  int i = 0;
#if CV_SIMD128
  {
    // OpenCV's universal intrinsics, eight pixels a step in two independent halves. A NaN lane
    // leaves the minimum and the maximum as they are (v_min / v_max return their second operand
    // when one is NaN, as MINPS / MAXPS); every other lane is finite and > 0 unless `bad` is set,
    // and then validate_depth throws: the same range and count as the scalar rule (exact: min and
    // max do not round).
    const cv::v_float32x4 inf = cv::v_setall_f32(INFINITY), zero = cv::v_setzero_f32();
    cv::v_float32x4 vlo0 = cv::v_setall_f32(lo_out), vhi0 = cv::v_setall_f32(hi_out), vlo1 = vlo0, vhi1 = vhi0;
    cv::v_int32x4 vcount0 = cv::v_setzero_s32(), vcount1 = vcount0, vbad = cv::v_setzero_s32();
    auto lanes = [&](const cv::v_float32x4& v, cv::v_float32x4& vlo, cv::v_float32x4& vhi, cv::v_int32x4& vcount) {
      const cv::v_float32x4 number = v == v;  // NaN compares false
      const cv::v_float32x4 good = (v > zero) & (v < inf);  // good implies not NaN
      vbad = vbad | cv::v_reinterpret_as_s32(number ^ good);
      vcount = vcount - cv::v_reinterpret_as_s32(number);  // a true lane is -1
      vlo = cv::v_min(v, vlo);
      vhi = cv::v_max(v, vhi);
    };
    for (; i + 8 <= n; i += 8) {
      lanes(cv::v_load(z + i), vlo0, vhi0, vcount0);
      lanes(cv::v_load(z + i + 4), vlo1, vhi1, vcount1);
    }
    for (; i + 4 <= n; i += 4) lanes(cv::v_load(z + i), vlo0, vhi0, vcount0);
    count += cv::v_reduce_sum(vcount0 + vcount1);
    any_bad = cv::v_check_any(vbad);
    cv::v_store(lo, cv::v_min(vlo0, vlo1));
    cv::v_store(hi, cv::v_max(vhi0, vhi1));
  }
#endif
  for (; i + 4 <= n; i += 4)
    for (int j = 0; j < 4; ++j) {
      const float v = z[i + j];
      const bool ok = std::isfinite(v);
      any_bad |= v == v && !(ok && v > 0.0f);
      count += ok;
      lo[j] = ok && v < lo[j] ? v : lo[j];
      hi[j] = ok && v > hi[j] ? v : hi[j];
    }
  for (; i < n; ++i) {
    const float v = z[i];
    const bool ok = std::isfinite(v);
    any_bad |= v == v && !(ok && v > 0.0f);
    count += ok;
    lo[0] = ok && v < lo[0] ? v : lo[0];
    hi[0] = ok && v > hi[0] ? v : hi[0];
  }
  bad = bad || any_bad;
  lo_out = std::min(std::min(lo[0], lo[1]), std::min(lo[2], lo[3]));
  hi_out = std::max(std::max(hi[0], hi[1]), std::max(hi[2], hi[3]));
  return count;
}

// The valid depths' range and count over the whole image, validated in the same pass (a bad
// value makes validate_depth throw, naming the first bad pixel).
struct DepthScan {
  float lo = INFINITY, hi = -INFINITY;
  int64_t n_valid = 0;
};
DepthScan scan_depth(const cv::Mat& depth) {
  DepthScan s;
  bool bad = false;
  for (int y = 0; y < depth.rows; ++y) s.n_valid += finite_range(depth.ptr<float>(y), depth.cols, s.lo, s.hi, bad);
  if (bad) validate_depth(depth);
  return s;
}

// Histogram bins of width `step` from dmin to dmax.
int histogram_bins(float dmin, float dmax, double step) {
  const double span = (static_cast<double>(dmax) - dmin) / step;
  if (span >= double(1 << 24))
    throw InvalidInput("find_seeds: depth range / level_step_mm needs more than 2^24 histogram bins");
  return static_cast<int>(span) + 1;
}

// The depth histogram's binning (as depth_histogram's), and the nearest_fraction threshold on it.
struct DepthBins {
  float dmin;
  double step;
  float inv_step;
  int bins, last_bin;
  DepthBins(float dmin_, float dmax, double step_)
      : dmin(dmin_), step(step_), inv_step(static_cast<float>(1.0 / step_)), bins(histogram_bins(dmin_, dmax, step_)),
        last_bin(bins - 1) {}
  int of(float z) const { return std::min(last_bin, static_cast<int>((z - dmin) * inv_step)); }
  // The smallest float in a bin above b: "bin <= b" is "depth < first_above(b)" (`of` is monotone),
  // one vectorised comparison instead of a per-pixel bin (NaN compares false).
  float first_above(int b) const {
    if (b >= last_bin) return INFINITY;
    if (b < 0) return -INFINITY;
    float t = static_cast<float>(dmin + (b + 1) * step);
    while (of(t) > b) t = std::nextafter(t, -INFINITY);
    while (of(t) <= b) t = std::nextafter(t, INFINITY);
    return t;
  }
};

// The nearest_fraction rule: does a cumulative count reach the wanted count?
bool reaches_wanted(int64_t cum, double wanted) { return static_cast<double>(cum) >= wanted - 1e-9; }

// The threshold bin: the first whose cumulative count reaches `wanted`, capped to the last bin;
// `cum` gets the count up to it.
int threshold_bin(const int32_t* h, int bins, double wanted, int64_t& cum) {
  cum = 0;
  int last = 0;
  for (; last < bins; ++last) {
    cum += h[last];
    if (reaches_wanted(cum, wanted)) break;
  }
  return std::min(last, bins - 1);
}

// Full-image scratch images of the soil-height path, kept per thread: allocated anew on every
// call they were some 5 000 page faults (~7 ms of system time) per 640 x 480 image.
struct SoilScratch {
  cv::Mat valid;          // CV_8U 255 where the height is finite
  cv::Mat hz, w;          // height with 0 where invalid; the valid pixels' weight (1 or 0)
  cv::Mat soil, mf, hm, num, den;          // follow_local_soil
  cv::Mat blur_h, blur_w;                  // smooth_valid
  cv::Mat col_lo, col_hi, jumps, near;     // depth_jumps and its 5 x 5 neighbourhood
  cv::Mat hs, ws, padded, er, op;          // follow_local_soil's block-mean image (small)
};

SoilScratch& soil_scratch() {
  thread_local SoilScratch s;
  return s;
}

// The weight OpenCV's valid.convertTo(w, CV_32F, 1.0 / 255.0) gives a 255 pixel (the previous
// code's weight; not necessarily exactly 1.0f).
float weight_of_255() {
  static const float one = [] {
    cv::Mat a(1, 1, CV_8U, cv::Scalar(255)), b;
    a.convertTo(b, CV_32F, 1.0 / 255.0);
    return b.at<float>(0, 0);
  }();
  return one;
}

// valid = (h == h) (255 / 0), hz = h with 0 where invalid, w = valid's weight: one pass.
void valid_parts(const cv::Mat& h, SoilScratch& s) {
  s.valid.create(h.size(), CV_8U);
  s.hz.create(h.size(), CV_32F);
  s.w.create(h.size(), CV_32F);
  const float one = weight_of_255();
  for (int y = 0, rows = h.rows, cols = h.cols; y < rows; ++y) {
    const float* __restrict a = h.ptr<float>(y);
    uint8_t* __restrict v = s.valid.ptr<uint8_t>(y);
    float* __restrict z = s.hz.ptr<float>(y);
    float* __restrict w = s.w.ptr<float>(y);
    for (int x = 0; x < cols; ++x) {
      const bool ok = a[x] == a[x];
      v[x] = ok ? 255 : 0;
      z[x] = ok ? a[x] : 0.0f;
      w[x] = ok ? one : 0.0f;
    }
  }
}

// Gaussian smoothing over the valid pixels only (normalised convolution); NaN stays NaN.
// Input: s.valid, s.hz, s.w of the height (valid_parts). The same OpenCV blurs as before, into
// scratch images; the division and the NaN mask in one pass.
void smooth_valid(SoilScratch& s, double sigma, cv::Mat& out) {
  const int k = 2 * static_cast<int>(std::ceil(3.0 * sigma)) + 1;
  cv::GaussianBlur(s.hz, s.blur_h, cv::Size(k, k), sigma, sigma, cv::BORDER_REPLICATE);
  cv::GaussianBlur(s.w, s.blur_w, cv::Size(k, k), sigma, sigma, cv::BORDER_REPLICATE);
  out.create(s.hz.size(), CV_32F);
  const float floor_w = static_cast<float>(1e-6), nan = std::numeric_limits<float>::quiet_NaN();
  const int rows = out.rows, cols = out.cols;
  for (int y = 0; y < rows; ++y) {
    const float* __restrict a = s.blur_h.ptr<float>(y);
    const float* __restrict b = s.blur_w.ptr<float>(y);
    const uint8_t* __restrict v = s.valid.ptr<uint8_t>(y);
    float* __restrict o = out.ptr<float>(y);
    int x = 0;
#if CV_SIMD128
    {  // the same division and maximum, four pixels a step (exact: IEEE division, max does not round)
      const cv::v_float32x4 vf = cv::v_setall_f32(floor_w), vnan = cv::v_setall_f32(nan);
      const cv::v_uint32x4 zero = cv::v_setzero_u32();
      for (; x + 4 <= cols; x += 4) {
        const cv::v_float32x4 q = cv::v_load(a + x) / cv::v_max(cv::v_load(b + x), vf);
        const cv::v_float32x4 ok = cv::v_reinterpret_as_f32(cv::v_load_expand_q(v + x) != zero);
        cv::v_store(o + x, cv::v_select(ok, q, vnan));
      }
    }
#endif
    for (; x < cols; ++x) o[x] = v[x] ? a[x] / std::max(b[x], floor_w) : nan;
  }
}

// CV_8U 255 where a valid pixel differs by more than jump_mm from a valid 8-neighbour (the
// image border replicated): the 3 x 3 minimum and maximum of the valid depths, column triples
// first. Min and max do not round, so this equals OpenCV's erode / dilate of the same images.
void depth_jumps_into(const cv::Mat& depth, double jump_mm, SoilScratch& s, cv::Mat& jump) {
  constexpr float kBig = 1e9f;
  const int rows = depth.rows, cols = depth.cols;
  const float j = static_cast<float>(jump_mm);
  s.col_lo.create(1, cols, CV_32F);
  s.col_hi.create(1, cols, CV_32F);
  jump.create(depth.size(), CV_8U);
  float* __restrict lo = s.col_lo.ptr<float>(0);
  float* __restrict hi = s.col_hi.ptr<float>(0);
  for (int y = 0; y < rows; ++y) {
    const float* __restrict r0 = depth.ptr<float>(std::max(y - 1, 0));
    const float* __restrict r1 = depth.ptr<float>(y);
    const float* __restrict r2 = depth.ptr<float>(std::min(y + 1, rows - 1));
    int x = 0;
#if CV_SIMD128
    {  // four pixels a step: min / max do not round, NaN lanes replaced first
      const cv::v_float32x4 big = cv::v_setall_f32(kBig), nbig = cv::v_setall_f32(-kBig);
      for (; x + 4 <= cols; x += 4) {
        const cv::v_float32x4 a = cv::v_load(r0 + x), b = cv::v_load(r1 + x), c = cv::v_load(r2 + x);
        const cv::v_float32x4 oa = a == a, ob = b == b, oc = c == c;
        cv::v_store(lo + x, cv::v_min(cv::v_min(cv::v_select(oa, a, big), cv::v_select(ob, b, big)),
                                      cv::v_select(oc, c, big)));
        cv::v_store(hi + x, cv::v_max(cv::v_max(cv::v_select(oa, a, nbig), cv::v_select(ob, b, nbig)),
                                      cv::v_select(oc, c, nbig)));
      }
    }
#endif
    for (; x < cols; ++x) {
      const float a = r0[x], b = r1[x], c = r2[x];
      const float la = a == a ? a : kBig, lb = b == b ? b : kBig, lc = c == c ? c : kBig;
      const float ha = a == a ? a : -kBig, hb = b == b ? b : -kBig, hc = c == c ? c : -kBig;
      lo[x] = std::min(std::min(la, lb), lc);
      hi[x] = std::max(std::max(ha, hb), hc);
    }
    uint8_t* __restrict o = jump.ptr<uint8_t>(y);
    auto at = [&](int x, int xl, int xr) {
      const float zmin = std::min(std::min(lo[xl], lo[x]), lo[xr]);
      const float zmax = std::max(std::max(hi[xl], hi[x]), hi[xr]);
      const float z = r1[x];
      return static_cast<uint8_t>(z == z && ((zmax - z) > j || (z - zmin) > j) ? 255 : 0);  // NaN compares false
    };
    o[0] = at(0, 0, std::min(1, cols - 1));
    int xi = 1;
#if CV_SIMD128
    {  // interior, sixteen pixels a step; the four lane masks packed to bytes (-1 -> 255)
      const cv::v_float32x4 vj = cv::v_setall_f32(j);
      auto lanes = [&](int x) {
        const cv::v_float32x4 zmin = cv::v_min(cv::v_min(cv::v_load(lo + x - 1), cv::v_load(lo + x)), cv::v_load(lo + x + 1));
        const cv::v_float32x4 zmax = cv::v_max(cv::v_max(cv::v_load(hi + x - 1), cv::v_load(hi + x)), cv::v_load(hi + x + 1));
        const cv::v_float32x4 z = cv::v_load(r1 + x);
        return cv::v_reinterpret_as_s32((z == z) & (((zmax - z) > vj) | ((z - zmin) > vj)));
      };
      for (; xi + 16 <= cols - 1; xi += 16) {
        const cv::v_int16x8 a = cv::v_pack(lanes(xi), lanes(xi + 4)), b = cv::v_pack(lanes(xi + 8), lanes(xi + 12));
        cv::v_store(o + xi, cv::v_reinterpret_as_u8(cv::v_pack(a, b)));
      }
    }
#endif
    for (; xi < cols - 1; ++xi) o[xi] = at(xi, xi - 1, xi + 1);  // interior: no clamping
    if (cols > 1) o[cols - 1] = at(cols - 1, cols - 2, cols - 1);
  }
}


}  // namespace

namespace {

template <bool kErode>
void disc_morphology_impl(const cv::Mat& src, cv::Mat& dst, const std::vector<int>& half) {
  const int rows = src.rows, cols = src.cols, r = static_cast<int>(half.size()) / 2;
  int wmax = -1;
  for (int w : half) wmax = std::max(wmax, w);
  auto pick = [](float a, float b) { return kErode ? std::min(a, b) : std::max(a, b); };
#if CV_SIMD128
  auto vpick = [](const cv::v_float32x4& a, const cv::v_float32x4& b) {
    return kErode ? cv::v_min(a, b) : cv::v_max(a, b);
  };
#endif
  thread_local std::vector<float> runs;  // runs[(w * rows + y) * cols + x]
  runs.resize(static_cast<size_t>(wmax + 1) * rows * cols);
  for (int y = 0; y < rows; ++y) {
    const float* in = src.ptr<float>(y);
    std::copy(in, in + cols, runs.data() + static_cast<size_t>(y) * cols);
    for (int w = 1; w <= wmax; ++w) {
      const float* prev = runs.data() + (static_cast<size_t>(w - 1) * rows + y) * cols;
      float* cur = runs.data() + (static_cast<size_t>(w) * rows + y) * cols;
      auto at = [&](int x) { cur[x] = pick(pick(prev[x], in[std::max(x - w, 0)]), in[std::min(x + w, cols - 1)]); };
      const int x0 = std::min(w, cols), x1 = std::max(x0, cols - w);  // [x0, x1): no clamping
      for (int x = 0; x < x0; ++x) at(x);
      int x = x0;
#if CV_SIMD128
      for (; x + 4 <= x1; x += 4)
        cv::v_store(cur + x, vpick(vpick(cv::v_load(prev + x), cv::v_load(in + x - w)), cv::v_load(in + x + w)));
#endif
      for (; x < x1; ++x) at(x);
      for (x = x1; x < cols; ++x) at(x);
    }
  }
  dst.create(rows, cols, CV_32F);
  for (int y = 0; y < rows; ++y) {
    float* o = dst.ptr<float>(y);
    bool first = true;
    for (int dy = -r; dy <= r; ++dy) {
      const int w = half[dy + r];
      if (w < 0) continue;
      const float* h = runs.data() + (static_cast<size_t>(w) * rows + std::clamp(y + dy, 0, rows - 1)) * cols;
      if (first) {
        std::copy(h, h + cols, o);
        first = false;
        continue;
      }
      int x = 0;
#if CV_SIMD128
      for (; x + 4 <= cols; x += 4) cv::v_store(o + x, vpick(cv::v_load(o + x), cv::v_load(h + x)));
#endif
      for (; x < cols; ++x) o[x] = pick(o[x], h[x]);
    }
  }
}

}  // namespace

void disc_morphology(const cv::Mat& src, cv::Mat& dst, const cv::Mat& kernel, bool erode) {
  std::vector<int> half;
  if (src.type() != CV_32FC1 || src.empty() || !centred_runs(kernel, half) || src.data == dst.data ||
      *std::max_element(half.begin(), half.end()) < 0) {
    if (erode) cv::erode(src, dst, kernel, cv::Point(-1, -1), 1, cv::BORDER_REPLICATE);
    else cv::dilate(src, dst, kernel, cv::Point(-1, -1), 1, cv::BORDER_REPLICATE);
    return;
  }
  // min (erode) or max (dilate) over the element, the image border replicated: per row, the
  // runs' horizontal extremes for every half width (each from the previous one), then the
  // vertical extreme over the element's rows. Min and max do not round: OpenCV's result exactly.
  if (erode) disc_morphology_impl<true>(src, dst, half);
  else disc_morphology_impl<false>(src, dst, half);
}

namespace {

// Cells of `m` (CV_32F) where `sites` (CV_8U) is 0 take the value of the nearest cell where it
// is not (Euclidean, OpenCV's distance transform with per-pixel labels). False, and m untouched,
// when there is no such cell.
bool fill_from_nearest(cv::Mat& m, const cv::Mat& sites) {
  if (cv::countNonZero(sites) == 0) return false;
  cv::Mat dist, nearest;
  cv::distanceTransform(~sites, dist, nearest, cv::DIST_L2, cv::DIST_MASK_5, cv::DIST_LABEL_PIXEL);
  std::vector<float> value(static_cast<size_t>(m.total()) + 1, 0.0f);
  for (int y = 0; y < m.rows; ++y)
    for (int x = 0; x < m.cols; ++x)
      if (sites.at<uint8_t>(y, x)) value[static_cast<size_t>(nearest.at<int>(y, x))] = m.at<float>(y, x);
  for (int y = 0; y < m.rows; ++y)
    for (int x = 0; x < m.cols; ++x)
      if (!sites.at<uint8_t>(y, x)) m.at<float>(y, x) = value[static_cast<size_t>(nearest.at<int>(y, x))];
  return true;
}

// follow_local_soil on the scratch parts of h (valid_parts); afterwards s.hz is that of the
// result (h - soil where valid, 0 elsewhere), as smooth_valid needs it.
void follow_local_soil(cv::Mat& h, int window_px, SoilScratch& s) {
  if (window_px <= 0 || h.empty()) return;
  const int ds = std::clamp(window_px / 8, 1, 4);
  const cv::Size small((h.cols + ds - 1) / ds, (h.rows + ds - 1) / ds);
  cv::resize(s.hz, s.hs, small, 0, 0, cv::INTER_AREA);
  cv::resize(s.w, s.ws, small, 0, 0, cv::INTER_AREA);
  constexpr float kBig = 1e9f;
  for (int y = 0; y < s.hs.rows; ++y) {
    float* a = s.hs.ptr<float>(y);
    const float* b = s.ws.ptr<float>(y);
    for (int x = 0; x < s.hs.cols; ++x) a[x] = b[x] > 0.2f ? a[x] / b[x] : kBig;
  }
  const int r = std::max(1, static_cast<int>(std::lround(0.5 * window_px / ds)));
  const cv::Mat disc = cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(2 * r + 1, 2 * r + 1));
  // Padded by the disc's radius (replicated): a pit wall rising at the image border is a band
  // narrower than the disc inside the image, but continues beyond the border; discs centred
  // outside the image keep it.
  // The pad replicates the nearest measured cell, not an unmeasured border (the stereo range's
  // invalid margin): replicated unmeasured cells would leave discs centred outside the image
  // only their cap inside it, and a shell crossing the border would fill such caps and be kept as
  // soil (paper scene 16 image 0, stereo: 85 mm of shell taken for soil).
  // And what the pad continues is each border line opened along itself over a quarter of its
  // length (160 px along the top and bottom, 120 px along the sides): a container wall running
  // along the border stays, a shell crossing the border at 30-90 deg (55-130 px of a border line)
  // does not. Measured on the paper and random presets, depth and stereo: half the length also
  // dropped a soil bump cut by the border, which became a detection (paper scene 12 image 1).
  cv::Mat edge = s.hs.clone();
  const cv::Mat measured = s.hs < 0.5f * kBig;
  if (cv::countNonZero(measured) < static_cast<int>(s.hs.total())) fill_from_nearest(edge, measured);
  auto open_line = [](cv::Mat line, int len) {  // in place; line is one row or one column
    const bool row = line.rows == 1;
    const cv::Mat k = cv::getStructuringElement(cv::MORPH_RECT, row ? cv::Size(len, 1) : cv::Size(1, len));
    cv::Mat tmp;
    cv::morphologyEx(line, tmp, cv::MORPH_OPEN, k, cv::Point(-1, -1), 1, cv::BORDER_REPLICATE);
    tmp.copyTo(line);
  };
  const int len_row = std::max(3, (edge.cols / 4) | 1), len_col = std::max(3, (edge.rows / 4) | 1);
  open_line(edge.row(0), len_row);
  open_line(edge.row(edge.rows - 1), len_row);
  open_line(edge.col(0), len_col);
  open_line(edge.col(edge.cols - 1), len_col);
  cv::copyMakeBorder(edge, s.padded, r, r, r, r, cv::BORDER_REPLICATE);
  s.hs.copyTo(s.padded(cv::Rect(r, r, s.hs.cols, s.hs.rows)));
  disc_morphology(s.padded, s.er, disc, true);
  s.er.setTo(-kBig, s.er >= 0.5f * kBig);
  disc_morphology(s.er, s.op, disc, false);
  cv::Mat op = s.op(cv::Rect(r, r, s.hs.cols, s.hs.rows)).clone();
  if (!cv::checkRange(op, true, nullptr, -0.5f * kBig, 0.5f * kBig)) {
    // Cells whose every disc is unmeasured (a large invalid area: the stereo range's corner that
    // neither pair sees, a Kinect's shadow) take the opening of the nearest cell that has one.
    // (Skipping the local soil for the whole image instead, as before, left the soil's relief in
    // the heights of every stereo range: +-8 mm blobs that segments grew over.)
    if (!fill_from_nearest(op, op > -0.5f * kBig)) return;  // no valid soil at all
  }

  cv::resize(op, s.soil, h.size(), 0, 0, cv::INTER_LINEAR);
  // Pixels this near the soil estimate are soil: 5 mm, or 3 sigma of the soil about the opening
  // when that is less (at least 2 mm). The opening is a lower envelope: a noisy depth image's soil
  // lies 4.6 mm above it with sigma 2.7 mm (the paper preset's stereo-like noise), and 5 mm holds
  // it; a stereo range's smooth soil lies 1.1 mm above it with sigma 0.95 mm, and there 5 mm also
  // took in the flanks of low objects, so that the estimate crept up onto them (paper scene 18
  // image 0: a mostly buried shell, 10 mm proud, lost to the soil; scene 11 image 1: the tip of
  // an upright nose lowered from 16 to 11 mm).
  float kBand = 5.0f;
  {
    thread_local std::vector<float> dev;
    dev.clear();
    for (int y = 0; y < h.rows; y += 4) {
      const float* a = h.ptr<float>(y);
      const float* so = s.soil.ptr<float>(y);
      for (int x = 0; x < h.cols; x += 4) {
        const float d = a[x] - so[x];
        if (std::fabs(d) < 10.0f) dev.push_back(d);  // NaN compares false
      }
    }
    if (dev.size() >= 100) {
      auto mid = dev.begin() + dev.size() / 2;
      std::nth_element(dev.begin(), mid, dev.end());
      const float med = *mid;
      for (float& d : dev) d = std::fabs(d - med);
      std::nth_element(dev.begin(), mid, dev.end());
      kBand = std::clamp(3.0f * 1.4826f * *mid, 2.0f, 5.0f);
    }
  }
  // A small window (0.15 of the disc; measured against 0.25 and 0.4 on the simulator, see
  // bench/bench_segment_sim.py) follows the steep foot of a pit wall and the soil's own slow
  // relief; inside an object there is no soil pixel near and the opening stays.
  const int win = (static_cast<int>(0.15 * window_px) / 2) * 2 + 1;
  const float one = weight_of_255();
  const int rows = h.rows, cols = h.cols;
  s.mf.create(h.size(), CV_32F);
  s.hm.create(h.size(), CV_32F);
  for (int it = 0; it < 2; ++it) {
    // mask = |h - soil| < kBand (NaN compares false), as a weight; hm = hz * weight.
    for (int y = 0; y < rows; ++y) {
      const float* __restrict a = h.ptr<float>(y);
      const float* __restrict so = s.soil.ptr<float>(y);
      const float* __restrict z = s.hz.ptr<float>(y);
      float* __restrict m = s.mf.ptr<float>(y);
      float* __restrict hm = s.hm.ptr<float>(y);
      for (int x = 0; x < cols; ++x) {
        const float f = std::fabs(a[x] - so[x]) < kBand ? one : 0.0f;
        m[x] = f;
        hm[x] = z[x] * f;
      }
    }
    cv::boxFilter(s.hm, s.num, CV_32F, cv::Size(win, win), cv::Point(-1, -1), false, cv::BORDER_REPLICATE);
    cv::boxFilter(s.mf, s.den, CV_32F, cv::Size(win, win), cv::Point(-1, -1), false, cv::BORDER_REPLICATE);
    for (int y = 0; y < rows; ++y) {
      float* __restrict so = s.soil.ptr<float>(y);
      const float* __restrict n = s.num.ptr<float>(y);
      const float* __restrict d = s.den.ptr<float>(y);
      int x = 0;
#if CV_SIMD128
      {  // four pixels a step; the quotients of the lanes not taken are discarded
        const cv::v_float32x4 five = cv::v_setall_f32(5.0f);
        for (; x + 4 <= cols; x += 4) {
          const cv::v_float32x4 dv = cv::v_load(d + x);
          cv::v_store(so + x, cv::v_select(dv > five, cv::v_load(n + x) / dv, cv::v_load(so + x)));
        }
      }
#endif
      for (; x < cols; ++x)
        if (d[x] > 5.0f) so[x] = n[x] / d[x];
    }
  }
  for (int y = 0; y < rows; ++y) {  // h -= soil (NaN stays NaN); hz of the result
    float* __restrict a = h.ptr<float>(y);
    const float* __restrict so = s.soil.ptr<float>(y);
    const uint8_t* __restrict v = s.valid.ptr<uint8_t>(y);
    float* __restrict z = s.hz.ptr<float>(y);
    for (int x = 0; x < cols; ++x) {
      a[x] -= so[x];
      z[x] = v[x] ? a[x] : 0.0f;
    }
  }
}

}  // namespace

namespace {
struct LabelScratch {
  std::vector<uint64_t> bits;
  RunLabels lab;
  std::vector<int32_t> final_of;
};
// This thread's labelling memory, reached once per call: a thread_local named in the pixel loop
// is looked up again (__tls_get_addr in a shared library) at every use.
__attribute__((noinline)) LabelScratch& label_scratch() {
  thread_local LabelScratch s;
  return s;
}
}  // namespace

// Hand-written: OpenCV's labelling goes through its thread pool on every call and computes the
// statistics in a further pass (third_party_notes.md). The binary as bit rows, its pixel runs
// joined by union-find (bit_runs.hpp: OpenCV's label order), the statistics per run (the sums of
// the x of a run in closed form, all integers: the same as per pixel), the labels written by runs.
void label_components(const cv::Mat& bin, cv::Mat& lab, int connectivity, Components& out) {
  const int rows = bin.rows, cols = bin.cols, nw = (cols + 63) / 64;
  LabelScratch& scratch = label_scratch();
  std::vector<uint64_t>& bits = scratch.bits;
  bits.assign(static_cast<size_t>(rows) * nw, 0);
  for (int y = 0; y < rows; ++y) {
    const uint8_t* b = bin.ptr<uint8_t>(y);
    uint64_t* r = bits.data() + static_cast<size_t>(y) * nw;
    int x = 0;
#if CV_SIMD128
    const cv::v_uint8x16 zero = cv::v_setzero_u8();
    for (; x + 16 <= cols; x += 16)  // x & 63 is 0, 16, 32 or 48: the 16 bits stay in one word
      r[x >> 6] |= static_cast<uint64_t>(cv::v_signmask(cv::v_load(b + x) != zero)) << (x & 63);
#endif
    for (; x < cols; ++x)
      if (b[x]) r[x >> 6] |= uint64_t{1} << (x & 63);
  }
  RunLabels& L = scratch.lab;
  label_runs(bits, rows, nw, cols, connectivity == 8, L);
  const int n = static_cast<int>(L.order.size()) + 1;
  std::vector<int32_t>& final_of = scratch.final_of;  // per root run
  final_of.assign(L.runs.size(), 0);
  for (int c = 1; c < n; ++c) final_of[L.order[c - 1]] = c;
  out.n = n;
  out.area.assign(n, 0);
  out.left.assign(n, cols);
  out.top.assign(n, rows);
  out.right.assign(n, -1);
  out.bottom.assign(n, -1);
  std::vector<uint64_t> sx(n, 0), sy(n, 0);
  int64_t foreground = 0;
  for (int y = 0; y < rows; ++y) std::fill_n(lab.ptr<int32_t>(y), cols, 0);
  for (const Run& r : L.runs) {
    const int32_t f = final_of[L.parent[r.id]];
    const int len = r.x1 - r.x0 + 1;
    std::fill_n(lab.ptr<int32_t>(r.y) + r.x0, len, f);
    foreground += len;
    out.area[f] += len;
    out.left[f] = std::min(out.left[f], static_cast<int>(r.x0));
    out.right[f] = std::max(out.right[f], static_cast<int>(r.x1));
    out.top[f] = std::min(out.top[f], static_cast<int>(r.y));
    out.bottom[f] = std::max(out.bottom[f], static_cast<int>(r.y));
    sx[f] += static_cast<uint64_t>(r.x0 + r.x1) * static_cast<uint64_t>(len) / 2;  // x0 + ... + x1
    sy[f] += static_cast<uint64_t>(r.y) * static_cast<uint64_t>(len);
  }
  out.area[0] = static_cast<int>(static_cast<int64_t>(rows) * cols - foreground);
  out.cx.assign(n, 0.0);
  out.cy.assign(n, 0.0);
  for (int c = 1; c < n; ++c) {  // as OpenCV: the integer sums over the area, in double
    const double a = out.area[c];
    out.cx[c] = static_cast<double>(sx[c]) / a;
    out.cy[c] = static_cast<double>(sy[c]) / a;
  }
}

cv::Mat depth_jumps(const cv::Mat& depth, double jump_mm) {
  // First differences to the 8 neighbours: the step between two objects resting on one another
  // is often one pixel pair with dropouts around it (a second difference would need both
  // neighbours). A steep smooth face can split too; segment() merges a region back into the one
  // that encloses it (merge_enclosed).
  cv::Mat jump;
  depth_jumps_into(depth, jump_mm, soil_scratch(), jump);
  return jump;
}

void follow_local_soil(cv::Mat& h, int window_px) {
  if (window_px <= 0 || h.empty()) return;
  SoilScratch& s = soil_scratch();
  valid_parts(h, s);
  follow_local_soil(h, window_px, s);
}

bool fit_soil_plane(const cv::Mat& depth, double median_mm, double level_step_mm, SeedResult& r) {
  const int rows = depth.rows, cols = depth.cols;
  const double cu = 0.5 * cols, cv_ = 0.5 * rows;
  // Written whole below (NaN where there is no height), or set NaN when the plane is undetermined;
  // create() keeps a caller's buffer of the right size.
  r.height_mm.create(depth.size(), CV_32F);
  const float nan = std::numeric_limits<float>::quiet_NaN();
  auto fail = [&r, nan]() {
    r.height_mm.setTo(nan);
    return false;
  };
  r.soil_sigma_mm = std::numeric_limits<double>::quiet_NaN();
  // Subsample: (u, v, z) of every 4th row and column (19 200 points at 640 x 480: three
  // parameters, and the trimming's median, need no more; every 2nd cost 4x the time).
  std::vector<float> su, sv, sz;
  for (int y = 0; y < rows; y += 4) {
    const float* z = depth.ptr<float>(y);
    for (int x = 0; x < cols; x += 4)
      if (std::isfinite(z[x])) {
        su.push_back(static_cast<float>(x - cu));
        sv.push_back(static_cast<float>(y - cv_));
        sz.push_back(z[x]);
      }
  }
  const size_t n = sz.size();
  if (n < 3) return fail();
  std::vector<uint8_t> in(n);
  for (size_t i = 0; i < n; ++i) in[i] = sz[i] >= median_mm;
  double p[3] = {0, 0, 0};
  std::vector<double> res(n), absr;
  double sigma = 0;
  bool ok = false;
  for (int it = 0; it < 10; ++it) {
    cv::Matx33d A = cv::Matx33d::zeros();
    cv::Vec3d b(0, 0, 0);
    size_t m = 0;
    for (size_t i = 0; i < n; ++i) {
      if (!in[i]) continue;
      const cv::Vec3d a(su[i], sv[i], 1.0);
      const double w = 1.0 / sz[i];
      A += a * a.t();
      b += a * w;
      ++m;
    }
    if (m < 3) break;
    cv::Vec3d q;
    if (!cv::solve(A, b, q, cv::DECOMP_CHOLESKY)) {
      // Degenerate layout (e.g. one row): fall back to a constant 1/z.
      if (A(2, 2) <= 0) break;
      q = cv::Vec3d(0, 0, b[2] / A(2, 2));
    }
    p[0] = q[0]; p[1] = q[1]; p[2] = q[2];
    ok = true;
    absr.clear();
    for (size_t i = 0; i < n; ++i) {
      const double inv = p[0] * su[i] + p[1] * sv[i] + p[2];
      res[i] = inv > 0 ? 1.0 / inv - sz[i] : INFINITY;
      if (in[i] && std::isfinite(res[i])) absr.push_back(std::fabs(res[i]));
    }
    if (absr.empty()) { ok = false; break; }
    std::nth_element(absr.begin(), absr.begin() + absr.size() / 2, absr.end());
    sigma = 1.4826 * absr[absr.size() / 2];
    const double band = std::max(3.0 * sigma, 2.0 * level_step_mm);
    bool changed = false;
    for (size_t i = 0; i < n; ++i) {
      const uint8_t now = std::fabs(res[i]) < band;
      changed |= now != in[i];
      in[i] = now;
    }
    if (!changed) break;
  }
  if (!ok) return fail();
  r.soil_plane[0] = p[0]; r.soil_plane[1] = p[1]; r.soil_plane[2] = p[2];
  r.soil_sigma_mm = sigma;
  for (int y = 0; y < rows; ++y) {
    const float* __restrict z = depth.ptr<float>(y);
    float* __restrict h = r.height_mm.ptr<float>(y);
    const double row0 = p[1] * (y - cv_) + p[2];
    int x = 0;
#if CV_SIMD128_64F
    {  // the same double operations (no fused multiply-add), two pixels a lane pair, four a step
      const cv::v_float64x2 vp0 = cv::v_setall_f64(p[0]), vcu = cv::v_setall_f64(cu), vrow0 = cv::v_setall_f64(row0),
                            one = cv::v_setall_f64(1.0), zero = cv::v_setzero_f64(),
                            dnan = cv::v_setall_f64(std::numeric_limits<double>::quiet_NaN());
      const cv::v_float32x4 inf = cv::v_setall_f32(INFINITY), vnan = cv::v_setall_f32(nan);
      for (; x + 4 <= cols; x += 4) {
        const cv::v_float32x4 zf = cv::v_load(z + x);
        const cv::v_int32x4 xi(x, x + 1, x + 2, x + 3);
        const cv::v_float64x2 inv0 = vp0 * (cv::v_cvt_f64(xi) - vcu) + vrow0;
        const cv::v_float64x2 inv1 = vp0 * (cv::v_cvt_f64_high(xi) - vcu) + vrow0;
        const cv::v_float64x2 h0 = cv::v_select(inv0 > zero, one / inv0 - cv::v_cvt_f64(zf), dnan);
        const cv::v_float64x2 h1 = cv::v_select(inv1 > zero, one / inv1 - cv::v_cvt_f64_high(zf), dnan);
        cv::v_store(h + x, cv::v_select(cv::v_abs(zf) < inf, cv::v_cvt_f32(h0, h1), vnan));
      }
    }
#endif
    for (; x < cols; ++x) {
      const double inv = p[0] * (x - cu) + row0;
      h[x] = std::isfinite(z[x]) && inv > 0 ? static_cast<float>(1.0 / inv - z[x]) : nan;
    }
  }
  return true;
}

namespace {

// binary = (depth < t) as 255 / 0 (NaN compares false: cv::compare's CMP_LT) and, in the same pass,
// its bounding box (the rows with a pixel set; the columns from the OR of all rows).
cv::Rect less_than_with_box(const cv::Mat& depth, float t, cv::Mat& binary) {
  const int rows = depth.rows, cols = depth.cols;
  binary.create(depth.size(), CV_8U);
  thread_local std::vector<uint8_t> column_any;
  std::vector<uint8_t>& any_col = column_any;
  any_col.assign(cols, 0);
  int y0 = rows, y1 = -1;
  for (int y = 0; y < rows; ++y) {
    const float* z = depth.ptr<float>(y);
    uint8_t* b = binary.ptr<uint8_t>(y);
    uint8_t* a = any_col.data();
    unsigned row_any = 0;
    int x = 0;
#if CV_SIMD128
    {
      const cv::v_float32x4 vt = cv::v_setall_f32(t);
      cv::v_uint8x16 acc = cv::v_setzero_u8();
      for (; x + 16 <= cols; x += 16) {
        const cv::v_int32x4 m0 = cv::v_reinterpret_as_s32(cv::v_load(z + x) < vt);
        const cv::v_int32x4 m1 = cv::v_reinterpret_as_s32(cv::v_load(z + x + 4) < vt);
        const cv::v_int32x4 m2 = cv::v_reinterpret_as_s32(cv::v_load(z + x + 8) < vt);
        const cv::v_int32x4 m3 = cv::v_reinterpret_as_s32(cv::v_load(z + x + 12) < vt);
        const cv::v_uint8x16 m = cv::v_reinterpret_as_u8(cv::v_pack(cv::v_pack(m0, m1), cv::v_pack(m2, m3)));
        cv::v_store(b + x, m);
        cv::v_store(a + x, cv::v_load(a + x) | m);
        acc = acc | m;
      }
      row_any = cv::v_check_any(acc) ? 1u : 0u;
    }
#endif
    for (; x < cols; ++x) {
      const uint8_t m = z[x] < t ? 255 : 0;
      b[x] = m;
      a[x] |= m;
      row_any |= m;
    }
    if (row_any) {
      y0 = std::min(y0, y);
      y1 = y;
    }
  }
  if (y1 < 0) return cv::Rect();
  int x0 = 0, x1 = cols - 1;
  while (!any_col[x0]) ++x0;
  while (!any_col[x1]) --x1;
  return cv::Rect(x0, y0, x1 - x0 + 1, y1 - y0 + 1);
}

void check_seed_config(const SegmentConfig& cfg) {
  if (!(cfg.nearest_fraction > 0.0 && cfg.nearest_fraction <= 1.0))
    throw InvalidInput("segment.nearest_fraction must be in (0, 1]");
  if (!(std::isfinite(cfg.level_step_mm) && cfg.level_step_mm > 0.0))
    throw InvalidInput("segment.level_step_mm must be finite and > 0");
  if (cfg.min_seed_area_px < 1) throw InvalidInput("segment.min_seed_area_px must be >= 1");
  if (cfg.connectivity != 4 && cfg.connectivity != 8) throw InvalidInput("segment.connectivity must be 4 or 8");
  if (cfg.seed_rule != "soil_height" && cfg.seed_rule != "nearest_fraction")
    throw InvalidInput("segment.seed_rule must be 'soil_height' or 'nearest_fraction'");
  if (!(std::isfinite(cfg.min_seed_height_mm) && cfg.min_seed_height_mm > 0.0))
    throw InvalidInput("segment.min_seed_height_mm must be finite and > 0");
}

// The histogram of the finite depths, bin = min(bins - 1, trunc((z - dmin) * inv_step)) in float,
// added to h[0 .. bins) (which the caller zeroes).
void depth_histogram(const cv::Mat& depth, float dmin, float inv_step, int bins, int32_t* h) {
  const int rows = depth.rows, cols = depth.cols, last_bin = bins - 1;
  auto bin_of = [dmin, inv_step, last_bin](float z) {
    return std::min(last_bin, static_cast<int>((z - dmin) * inv_step));
  };
  // Neighbouring pixels fall in the same bin: four interleaved sub-histograms keep the
  // increments from waiting on each other.
  // Bin `bins` takes the non-finite pixels of the vectorised loop and is not counted; four
  // non-finite pixels in a row are skipped (the dropouts of a range sensor come in patches).
  const int lanes = bins <= (1 << 16) ? 4 : 1;
  std::vector<int32_t> sub(static_cast<size_t>(bins + 1) * lanes, 0);
  for (int y = 0; y < rows; ++y) {
    const float* row = depth.ptr<float>(y);
    int x = 0;
#if CV_SIMD128
    // bin_of four pixels at a time: the same float subtraction and multiplication, truncation
    // (v_trunc) and clamp, lane by lane.
    const cv::v_float32x4 inf = cv::v_setall_f32(INFINITY), vdmin = cv::v_setall_f32(dmin),
                          vinv = cv::v_setall_f32(inv_step);
    const cv::v_int32x4 vlast = cv::v_setall_s32(last_bin), vnone = cv::v_setall_s32(bins);
    const cv::v_int32x4 vlane(0, 1, 2, 3);
    int32_t* const hist4 = sub.data();  // (a local pointer: the stores below cannot move it)
    alignas(16) int32_t b4[4];
    for (; x + 4 <= cols; x += 4) {
      const cv::v_float32x4 v = cv::v_load(row + x);
      const cv::v_int32x4 ok = cv::v_reinterpret_as_s32(cv::v_abs(v) < inf);
      if (!cv::v_check_any(ok)) continue;
      const cv::v_int32x4 b = cv::v_min(cv::v_trunc((v - vdmin) * vinv), vlast);
      if (lanes == 4) {  // the sub-histogram index 4 bin + lane computed in the lanes
        cv::v_store_aligned(b4, cv::v_shl<2>(cv::v_select(ok, b, vnone)) + vlane);
        ++hist4[b4[0]];
        ++hist4[b4[1]];
        ++hist4[b4[2]];
        ++hist4[b4[3]];
      } else {
        cv::v_store_aligned(b4, cv::v_select(ok, b, vnone));
        ++sub[b4[0]];
        ++sub[b4[1]];
        ++sub[b4[2]];
        ++sub[b4[3]];
      }
    }
#endif
    for (; x < cols; ++x)
      if (std::isfinite(row[x])) ++sub[static_cast<size_t>(bin_of(row[x])) * lanes + (x & (lanes - 1))];
  }
  for (int b = 0; b < bins; ++b)
    for (int l = 0; l < lanes; ++l) h[b] += sub[static_cast<size_t>(b) * lanes + l];
}

// find_seed_points' memory, kept per thread.
struct PointScratch {
  std::vector<uint64_t> bits, column_any;
  std::vector<int32_t> sample, final_of, area;
  std::vector<uint64_t> sx, sy;
  RunLabels lab;
};
__attribute__((noinline)) PointScratch& point_scratch() {
  thread_local PointScratch s;
  return s;
}

// One pass over the depth: `bits` (bit rows of nw words, bits.size() = rows * nw) of depth < t_hi,
// the counts of depth < t_hi and of depth < t_lo (NaN compares false), and the bounding box of
// the set bits (empty: none).
struct ThresholdCounts {
  int64_t below_hi = 0, below_lo = 0;
  cv::Rect box;
};
// Set bits per byte value.
constexpr std::array<uint8_t, 256> kBitCount = [] {
  std::array<uint8_t, 256> t{};
  for (int i = 0; i < 256; ++i) t[i] = static_cast<uint8_t>((i & 1) + t[i / 2]);
  return t;
}();
ThresholdCounts threshold_bits(const cv::Mat& depth, float t_hi, float t_lo, PointScratch& s, int nw) {
  const int rows = depth.rows, cols = depth.cols;
  s.bits.assign(static_cast<size_t>(rows) * nw, 0);
  s.column_any.assign(nw, 0);
  ThresholdCounts out;
  int y0 = rows, y1 = -1;
  int64_t hi_count = 0, lo_count = 0;
  for (int y = 0; y < rows; ++y) {
    const float* z = depth.ptr<float>(y);
    uint64_t* r = s.bits.data() + static_cast<size_t>(y) * nw;
    int x = 0;
#if CV_SIMD128
    {
      const cv::v_float32x4 vh = cv::v_setall_f32(t_hi), vl = cv::v_setall_f32(t_lo);
      for (; x + 16 <= cols; x += 16) {  // x & 63 is 0, 16, 32 or 48: the 16 bits stay in one word
        const cv::v_float32x4 a = cv::v_load(z + x), b = cv::v_load(z + x + 4), c = cv::v_load(z + x + 8),
                              d = cv::v_load(z + x + 12);
        const cv::v_int16x8 h0 = cv::v_pack(cv::v_reinterpret_as_s32(a < vh), cv::v_reinterpret_as_s32(b < vh));
        const cv::v_int16x8 h1 = cv::v_pack(cv::v_reinterpret_as_s32(c < vh), cv::v_reinterpret_as_s32(d < vh));
        const unsigned mh = static_cast<unsigned>(cv::v_signmask(cv::v_pack(h0, h1)));
        if (!mh) continue;  // nothing below t_hi, so nothing below t_lo <= t_hi
        const cv::v_int16x8 l0 = cv::v_pack(cv::v_reinterpret_as_s32(a < vl), cv::v_reinterpret_as_s32(b < vl));
        const cv::v_int16x8 l1 = cv::v_pack(cv::v_reinterpret_as_s32(c < vl), cv::v_reinterpret_as_s32(d < vl));
        const unsigned ml = static_cast<unsigned>(cv::v_signmask(cv::v_pack(l0, l1)));
        r[x >> 6] |= static_cast<uint64_t>(mh) << (x & 63);
        // the counts from the packed masks' sign bits (no POPCNT in the x86-64 baseline)
        hi_count += kBitCount[mh & 0xff] + kBitCount[mh >> 8];
        lo_count += kBitCount[ml & 0xff] + kBitCount[ml >> 8];
      }
    }
#endif
    for (; x < cols; ++x) {
      if (!(z[x] < t_hi)) continue;
      r[x >> 6] |= uint64_t{1} << (x & 63);
      ++hi_count;
      lo_count += z[x] < t_lo;
    }
    uint64_t any = 0;
    for (int j = 0; j < nw; ++j) {
      any |= r[j];
      s.column_any[j] |= r[j];
    }
    if (any) {
      y0 = std::min(y0, y);
      y1 = y;
    }
  }
  out.below_hi = hi_count;
  out.below_lo = lo_count;
  if (y1 >= 0) {
    int j0 = 0, j1 = nw - 1;
    while (!s.column_any[j0]) ++j0;
    while (!s.column_any[j1]) --j1;
    const int x0 = 64 * j0 + __builtin_ctzll(s.column_any[j0]);
    const int x1 = 64 * j1 + 63 - __builtin_clzll(s.column_any[j1]);
    out.box = cv::Rect(x0, y0, x1 - x0 + 1, y1 - y0 + 1);
  }
  return out;
}

}  // namespace

SeedResult find_seeds(const cv::Mat& depth, const SegmentConfig& cfg) { return find_seeds(depth, cfg, nullptr); }

int soil_window_pixels(const SegmentConfig& cfg, double focal_px, double zref_mm, int max_px) {
  if (!(focal_px > 0.0 && cfg.soil_window_mm > 0.0 && zref_mm > 0.0 && std::isfinite(focal_px) &&
        std::isfinite(zref_mm)))
    return cfg.soil_window_px;
  const double px = std::round(cfg.soil_window_mm * focal_px / zref_mm);
  return static_cast<int>(std::clamp(px, 1.0, static_cast<double>(std::max(max_px, 1))));
}

SeedResult find_seeds(const cv::Mat& depth, const SegmentConfig& cfg, SeedWorkspace* ws, double focal_px) {
  if (depth.empty() || depth.type() != CV_32FC1)
    throw InvalidInput("find_seeds: depth must be a non-empty CV_32FC1 image (mm, NaN invalid)");
  check_seed_config(cfg);

  SeedResult r;
  if (ws) {  // create() below keeps these buffers when the size matches
    r.binary = ws->binary;
    r.components = ws->components;
    r.height_mm = ws->height_mm;
    r.height_smooth_mm = ws->height_smooth_mm;
    r.height_fine_mm = ws->height_fine_mm;
  }
  auto keep = [&r, ws]() {
    if (ws) {
      ws->binary = r.binary;
      ws->components = r.components;
      if (!r.height_mm.empty()) ws->height_mm = r.height_mm;
      if (!r.height_smooth_mm.empty()) ws->height_smooth_mm = r.height_smooth_mm;
      if (!r.height_fine_mm.empty()) ws->height_fine_mm = r.height_fine_mm;
    }
  };
  // Only seed_rule "soil_height" fills the heights: the other rule returns them empty.
  auto no_heights = [&r]() {
    r.height_mm = cv::Mat();
    r.height_smooth_mm = cv::Mat();
    r.height_fine_mm = cv::Mat();
  };
  if (cfg.seed_rule != "soil_height") no_heights();
  r.bin_width_mm = cfg.level_step_mm;
  // Written whole by the comparison below (or zeroed where there is none): no memset here.
  r.binary.create(depth.size(), CV_8U);
  // Plain local loop bounds and accumulators: the histogram stores would otherwise make the
  // compiler reload them every pixel.
  const int rows = depth.rows, cols = depth.cols;
  const DepthScan scan = scan_depth(depth);
  const int64_t n_valid = scan.n_valid;
  const float dmin = scan.lo, dmax = scan.hi;
  if (n_valid == 0) {
    r.binary.setTo(0);
    r.histogram = cv::Mat(1, 0, CV_32S);
    r.histogram_origin_mm = r.threshold_mm = std::numeric_limits<double>::quiet_NaN();
    r.components.create(depth.size(), CV_32S);
    r.components.setTo(0);
    r.component_area_px = {static_cast<int>(depth.total())};
    no_heights();
    keep();
    return r;
  }
  const double step = cfg.level_step_mm;
  const DepthBins db(dmin, dmax, step);
  const int bins = db.bins;
  r.histogram_origin_mm = dmin;
  r.histogram = cv::Mat(1, bins, CV_32S, cv::Scalar(0));
  int32_t* h = r.histogram.ptr<int32_t>(0);
  depth_histogram(depth, dmin, db.inv_step, bins, h);
  const double wanted = cfg.nearest_fraction * static_cast<double>(n_valid);
  int64_t cum = 0;
  const int last = threshold_bin(h, bins, wanted, cum);
  r.threshold_mm = dmin + (last + 1) * step;
  r.kept_fraction = static_cast<double>(cum) / static_cast<double>(n_valid);
  bool no_contrast = last == bins - 1;
  cv::Rect binary_box;  // the bounding box of r.binary's set pixels (empty: none), from its thresholding
  if (cfg.seed_rule == "soil_height") {
    // The far half of the histogram starts the soil fit.
    int mid = 0;
    int64_t c = 0;
    for (; mid < bins; ++mid) {
      c += h[mid];
      if (2 * c >= n_valid) break;
    }
    const double median_mm = dmin + std::min(mid, bins - 1) * step;
    r.threshold_mm = std::numeric_limits<double>::quiet_NaN();
    no_contrast = !fit_soil_plane(depth, median_mm, step, r);
    int64_t kept = 0;
    if (no_contrast) {
      r.binary.setTo(0);
      r.height_smooth_mm = cv::Mat();
      r.height_fine_mm = cv::Mat();
    } else {
      // The intermediate images live in per-thread scratch buffers (SoilScratch).
      SoilScratch& s = soil_scratch();
      valid_parts(r.height_mm, s);
      // The window: soil_window_px, or soil_window_mm at the plane's depth at the image centre.
      r.soil_window_px = soil_window_pixels(cfg, focal_px, r.soil_plane[2] > 0 ? 1.0 / r.soil_plane[2] : 0.0,
                                            std::max(rows, cols));
      follow_local_soil(r.height_mm, r.soil_window_px, s);
      smooth_valid(s, 3.0, r.height_smooth_mm);
      smooth_valid(s, 1.5, r.height_fine_mm);
      const bool jumps = cfg.jump_mm > 0;
      if (jumps) depth_jumps_into(depth, cfg.jump_mm, s, s.jumps);
      // binary = smoothed height > min_seed_height_mm (NaN compares false), without the depth steps,
      // and its bounding box in the same pass (the rows with a pixel set; the columns from the OR
      // of all rows). Not cv::boundingRect: OpenCV 4.6's is one column short on some 8-bit images
      // (test_soil_height_seed_components_on_images_two_pixels_wide).
      const float t = static_cast<float>(cfg.min_seed_height_mm);
      thread_local std::vector<uint8_t> column_any;
      std::vector<uint8_t>& any_col = column_any;
      any_col.assign(cols, 0);
      int y0 = rows, y1 = -1;
      for (int y = 0; y < rows; ++y) {
        const float* hs = r.height_smooth_mm.ptr<float>(y);
        const uint8_t* j = jumps ? s.jumps.ptr<uint8_t>(y) : nullptr;
        uint8_t* b = r.binary.ptr<uint8_t>(y);
        uint8_t* a = any_col.data();
        int64_t row_kept = 0;
        for (int x = 0; x < cols; ++x) {
          const bool on = hs[x] > t && !(j && j[x]);
          b[x] = on ? 255 : 0;
          a[x] |= b[x];
          row_kept += on;
        }
        if (row_kept) {
          y0 = std::min(y0, y);
          y1 = y;
        }
        kept += row_kept;
      }
      if (y1 >= 0) {
        int x0 = 0, x1 = cols - 1;
        while (!any_col[x0]) ++x0;
        while (!any_col[x1]) --x1;
        binary_box = cv::Rect(x0, y0, x1 - x0 + 1, y1 - y0 + 1);
      }
      if (jumps) {
        // The smoothing must not carry an object's height over its silhouette onto the soil:
        // within 2 px of a depth step the relief is the height itself.
        cv::dilate(s.jumps, s.near, cv::Mat::ones(5, 5, CV_8U));
        r.height_mm.copyTo(r.height_fine_mm, s.near);
      }
    }
    r.kept_fraction = static_cast<double>(kept) / static_cast<double>(n_valid);
  } else if (last == bins - 1) {
    // every valid pixel: the depth is finite or NaN (validated), and NaN compares false
    binary_box = less_than_with_box(depth, INFINITY, r.binary);
  } else {
    binary_box = less_than_with_box(depth, db.first_above(last), r.binary);
  }

  // Label only the bounding box of the near pixels (the objects), on even coordinates so that
  // OpenCV's 2 x 2 block scan, and with it the label order, is the same as on the whole image.
  cv::Rect box = binary_box;
  if (box.area() > 0) {
    const int x0 = box.x & ~1, y0 = box.y & ~1;
    box = cv::Rect(x0, y0, box.x + box.width - x0, box.y + box.height - y0);
  } else {
    box = cv::Rect(0, 0, std::min(2, cols), std::min(2, rows));
  }
  // The labels are written straight into the box of the components image; only the rest of it
  // is zeroed (no full-image memset, no copy).
  r.components.create(depth.size(), CV_32S);
  const cv::Rect above(0, 0, cols, box.y), below(0, box.y + box.height, cols, rows - box.y - box.height),
      left(0, box.y, box.x, box.height), right(box.x + box.width, box.y, cols - box.x - box.width, box.height);
  for (const cv::Rect& outside : {above, below, left, right})
    if (outside.area() > 0) r.components(outside).setTo(0);
  cv::Mat cc = r.components(box);
  Components comp;
  label_components(r.binary(box), cc, cfg.connectivity, comp);
  const int nc = comp.n;
  r.component_area_px = comp.area;
  r.component_area_px[0] += static_cast<int>(depth.total()) - box.area();  // background outside
  // When the threshold keeps every valid pixel (constant depth, or a depth range inside one bin)
  // nothing stands out of the rest: no seeds.
  for (int c = 1; c < nc && !no_contrast; ++c) {
    if (r.component_area_px[c] <= cfg.min_seed_area_px) continue;
    const cv::Point2d g(comp.cx[c] + box.x, comp.cy[c] + box.y);
    cv::Point s(static_cast<int>(std::lround(g.x)), static_cast<int>(std::lround(g.y)));
    s.x = std::clamp(s.x, 0, depth.cols - 1);
    s.y = std::clamp(s.y, 0, depth.rows - 1);
    if (r.components.at<int32_t>(s) != c) {
      // The centre of gravity is off the component: take its nearest pixel (raster order on ties).
      const cv::Rect cbox(comp.left[c] + box.x, comp.top[c] + box.y, comp.right[c] - comp.left[c] + 1,
                          comp.bottom[c] - comp.top[c] + 1);
      double best = INFINITY;
      for (int y = cbox.y; y < cbox.y + cbox.height; ++y) {
        const int32_t* cr = r.components.ptr<int32_t>(y);
        for (int x = cbox.x; x < cbox.x + cbox.width; ++x) {
          if (cr[x] != c) continue;
          const double d2 = (x - g.x) * (x - g.x) + (y - g.y) * (y - g.y);
          if (d2 < best) {
            best = d2;
            s = cv::Point(x, y);
          }
        }
      }
    }
    r.seed_component.push_back(c);
    r.centroids.push_back(g);
    r.seeds.push_back(s);
  }
  keep();
  return r;
}

std::vector<cv::Point> find_seed_points(const cv::Mat& depth, const SegmentConfig& cfg) {
  if (depth.empty() || depth.type() != CV_32FC1)
    throw InvalidInput("find_seeds: depth must be a non-empty CV_32FC1 image (mm, NaN invalid)");
  check_seed_config(cfg);
  if (cfg.seed_rule != "nearest_fraction") return find_seeds(depth, cfg).seeds;
  const int rows = depth.rows, cols = depth.cols;
  const DepthScan scan = scan_depth(depth);
  const int64_t n_valid = scan.n_valid;
  if (n_valid == 0) return {};
  const float dmin = scan.lo, dmax = scan.hi;
  const DepthBins db(dmin, dmax, cfg.level_step_mm);
  const int bins = db.bins, last_bin = db.last_bin;
  // find_seeds' threshold (threshold_bin on the same bins).
  const double wanted = cfg.nearest_fraction * static_cast<double>(n_valid);
  auto reaches = [wanted](int64_t cum) { return reaches_wanted(cum, wanted); };
  PointScratch& s = point_scratch();
  const int nw = (cols + 63) / 64;
  // A guess of that bin from every 8th row's histogram, checked exactly by the counts below and
  // above it (cum(g - 1) < wanted <= cum(g)) in the thresholding pass itself; when the guess is
  // wrong, the whole histogram decides and the pass is run again.
  int last = -1;
  {
    std::vector<int32_t>& h = s.sample;
    h.assign(bins, 0);
    int64_t n = 0;
    for (int y = 0; y < rows; y += 8) {
      const float* z = depth.ptr<float>(y);
      for (int x = 0; x < cols; ++x)
        if (std::isfinite(z[x])) {
          ++h[db.of(z[x])];
          ++n;
        }
    }
    const double part = cfg.nearest_fraction * static_cast<double>(n);
    int64_t cum = 0;
    for (int b = 0; b < bins && n > 0; ++b) {
      cum += h[b];
      if (static_cast<double>(cum) >= part - 1e-9) {
        last = b;
        break;
      }
    }
  }
  ThresholdCounts tc;
  bool exact = false;
  if (last >= 0) {
    tc = threshold_bits(depth, db.first_above(last), db.first_above(last - 1), s, nw);
    exact = reaches(tc.below_hi) && (last == 0 || !reaches(tc.below_lo));
  }
  if (!exact) {
    std::vector<int32_t>& h = s.sample;
    h.assign(bins, 0);
    depth_histogram(depth, dmin, db.inv_step, bins, h.data());
    int64_t cum = 0;
    last = threshold_bin(h.data(), bins, wanted, cum);
    if (last < last_bin) tc = threshold_bits(depth, db.first_above(last), -INFINITY, s, nw);
  }
  // Every valid pixel kept (constant depth, or a range inside one bin): nothing stands out, no seeds.
  if (last >= last_bin || tc.box.area() == 0) return {};

  // find_seeds' labelling on the bounding box at even coordinates, on the whole width here: the
  // same pieces in the same order (the box starts on an even row and column, so its 2 x 2 blocks
  // are the image's), and the centres of gravity from the sums in the box's coordinates, as there.
  const int bx = tc.box.x & ~1, by = tc.box.y & ~1;
  RunLabels& L = s.lab;
  label_runs(s.bits, rows, nw, cols, cfg.connectivity == 8, L);
  const int n = static_cast<int>(L.order.size()) + 1;
  s.final_of.assign(L.runs.size(), 0);
  for (int c = 1; c < n; ++c) s.final_of[L.order[c - 1]] = c;
  s.area.assign(n, 0);
  s.sx.assign(n, 0);
  s.sy.assign(n, 0);
  for (const Run& r : L.runs) {
    const int32_t f = s.final_of[L.parent[r.id]];
    const int len = r.x1 - r.x0 + 1;
    s.area[f] += len;
    s.sx[f] += static_cast<uint64_t>(r.x0 - bx + r.x1 - bx) * static_cast<uint64_t>(len) / 2;
    s.sy[f] += static_cast<uint64_t>(r.y - by) * static_cast<uint64_t>(len);
  }
  auto label_at = [&](cv::Point p) {  // the component of pixel p (0: none); runs are in raster order
    const auto it = std::lower_bound(L.runs.begin(), L.runs.end(), p, [](const Run& r, const cv::Point& q) {
      return r.y < q.y || (r.y == q.y && r.x1 < q.x);
    });
    return it != L.runs.end() && it->y == p.y && it->x0 <= p.x ? s.final_of[L.parent[it->id]] : 0;
  };
  std::vector<cv::Point> seeds;
  for (int c = 1; c < n; ++c) {
    if (s.area[c] <= cfg.min_seed_area_px) continue;
    const double a = s.area[c];
    const cv::Point2d g(static_cast<double>(s.sx[c]) / a + bx, static_cast<double>(s.sy[c]) / a + by);
    cv::Point p(static_cast<int>(std::lround(g.x)), static_cast<int>(std::lround(g.y)));
    p.x = std::clamp(p.x, 0, cols - 1);
    p.y = std::clamp(p.y, 0, rows - 1);
    if (label_at(p) != c) {
      // The centre of gravity is off the component: its nearest pixel (raster order on ties).
      double best = INFINITY;
      for (const Run& r : L.runs) {
        if (s.final_of[L.parent[r.id]] != c) continue;
        for (int x = r.x0; x <= r.x1; ++x) {
          const double d2 = (x - g.x) * (x - g.x) + (r.y - g.y) * (r.y - g.y);
          if (d2 < best) {
            best = d2;
            p = cv::Point(x, r.y);
          }
        }
      }
    }
    seeds.push_back(p);
  }
  return seeds;
}

}  // namespace excavision
