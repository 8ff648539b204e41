// Multiple-baseline SAD against closed forms: band-limited textures shifted by known (also
// fractional) disparities, rendered exactly; rig validation and bad input.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <random>
#include <vector>

#include "excavision/excavision.hpp"
#include "../../cpp/src/stereo_kernel.hpp"  // internal: the band kernel's two builds, compared below

using namespace excavision;

namespace {

/// Sum of sinusoids (wavelengths 4-20 px): exact to evaluate at any sub-pixel position.
struct Texture {
  std::vector<double> kx, ky, ph;
  explicit Texture(unsigned seed) {
    std::mt19937 g(seed);
    std::uniform_real_distribution<double> lam(std::log(4.0), std::log(20.0)), ang(0, M_PI), p(0, 2 * M_PI);
    for (int i = 0; i < 24; ++i) {
      const double k = 2 * M_PI / std::exp(lam(g)), a = ang(g);
      kx.push_back(k * std::cos(a));
      ky.push_back(k * std::sin(a));
      ph.push_back(p(g));
    }
  }
  double operator()(double x, double y) const {
    double s = 0;
    for (size_t i = 0; i < kx.size(); ++i) s += std::sin(kx[i] * x + ky[i] * y + ph[i]);
    return 128.0 + 110.0 / std::sqrt(12.0) * s;
  }
  /// Image whose pixel (x, y) shows the texture at (x + dx, y + dy).
  cv::Mat image(int w, int h, double dx, double dy) const {
    cv::Mat m(h, w, CV_8UC1);
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x) m.at<uint8_t>(y, x) = cv::saturate_cast<uint8_t>((*this)(x + dx, y + dy));
    return m;
  }
};

struct Stats {
  double median = NAN;
  double valid = 0;
  double bad = 0;  // share of valid pixels off by more than 0.5 px
};

Stats stats(const cv::Mat& d, double truth, cv::Rect roi) {
  std::vector<float> v;
  int bad = 0;
  for (int y = roi.y; y < roi.y + roi.height; ++y)
    for (int x = roi.x; x < roi.x + roi.width; ++x) {
      const float z = d.at<float>(y, x);
      if (!std::isfinite(z)) continue;
      v.push_back(z);
      bad += std::abs(z - truth) > 0.5;
    }
  Stats s;
  s.valid = static_cast<double>(v.size()) / roi.area();
  if (!v.empty()) {
    std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
    s.median = v[v.size() / 2];
    s.bad = static_cast<double>(bad) / v.size();
  }
  return s;
}

constexpr int W = 200, H = 160;

}  // namespace

TEST(Stereo, BinocularIntegerAndFractionalShifts) {
  const Texture t(3);
  const cv::Mat left = t.image(W, H, 0, 0);
  for (double d : {12.0, 12.25, 12.5, 12.8}) {
    const cv::Mat right = t.image(W, H, d, 0);  // right(x - d) = left(x)
    const cv::Mat disp = match_pair(left, right, 0, 32);
    const Stats s = stats(disp, d, cv::Rect(40, 10, W - 50, H - 20));
    EXPECT_GT(s.valid, 0.95) << "d=" << d;
    EXPECT_NEAR(s.median, d, 0.06) << "d=" << d;
    EXPECT_LT(s.bad, 0.01) << "d=" << d;
  }
}

TEST(Stereo, NegativeMinimumDisparityAndNoSubpixel) {
  const Texture t(4);
  const cv::Mat left = t.image(W, H, 0, 0), right = t.image(W, H, -3.0, 0);
  MatchOptions o;
  o.subpixel = "none";
  const Stats s = stats(match_pair(left, right, -8, 16, o), -3.0, cv::Rect(20, 10, W - 40, H - 20));
  EXPECT_GT(s.valid, 0.95);
  EXPECT_EQ(s.median, -3.0);
}

TEST(Stereo, TrinocularFusedAndResampledAxes) {
  const Texture t(5);
  const double d = 10.4;
  const cv::Mat ref = t.image(W, H, 0, 0), horiz = t.image(W, H, d, 0);
  // Equal baselines: both pairs on one axis (fused). Vertical baseline 1.5x: resampled axis.
  for (double s : {1.0, 1.5}) {
    const cv::Mat vert = t.image(W, H, 0, s * d);
    const std::vector<StereoPair> pairs{{horiz, PairDirection::Horizontal, 1.0}, {vert, PairDirection::Vertical, s}};
    const cv::Mat disp = match_multibaseline(ref, pairs, 0, 24, MatchOptions{});
    const int x0 = 7 + 23, y0 = 7 + static_cast<int>(std::ceil(s * 23));
    const Stats both = stats(disp, d, cv::Rect(x0, y0, W - 7 - x0, H - 7 - y0));
    EXPECT_GT(both.valid, 0.95) << "scale " << s;
    EXPECT_NEAR(both.median, d, 0.06) << "scale " << s;
    // Borders where one pair is out of view still get depth from the other (paper: >= 2 cameras).
    const Stats left_strip = stats(disp, d, cv::Rect(8, y0, x0 - 9, H - 7 - y0));
    const Stats top_strip = stats(disp, d, cv::Rect(x0, 8, W - 7 - x0, y0 - 9));
    EXPECT_GT(left_strip.valid, 0.9) << "vertical pair alone, scale " << s;
    EXPECT_NEAR(left_strip.median, d, 0.1);
    EXPECT_GT(top_strip.valid, 0.9) << "horizontal pair alone";
    EXPECT_NEAR(top_strip.median, d, 0.1);
    // The corner, where both pairs' windows leave their targets for the far disparities (issue 7
    // stop 9, partial stripes): depth where the horizontal pair still evaluates d and d + 1 (x - 7
    // >= 12); before, it had none (one pair alone for part of the range was not used).
    const Stats corner = stats(disp, d, cv::Rect(7 + 13, 8, x0 - 8 - 13, y0 - 9));
    EXPECT_GT(corner.valid, 0.9) << "scale " << s;
    EXPECT_NEAR(corner.median, d, 0.1);
  }
}

// The AVX2 build of the band kernel against the baseline build (the generic kernel: no fast path)
// on the same bands, in the partial stripes (KernelPair::partial: one pair's window leaves its
// target for the far disparities, issue 7) and in the fused cells: every output pixel bit-identical
// (NaN where NaN). Sobel-range images (0..62, fill 31 as the matcher's padding), true disparity
// varying over the image, noise, texture below the threshold in places; uniqueness, sub-pixel fit
// (both kinds) and the reference-back check on, so each rule sees pixels it decides.
TEST(Stereo, Avx2KernelMatchesTheGenericOneInThePartialStripes) {
  using namespace excavision::stereo_detail;
  // The AVX2 build wherever the matcher's dispatch (run_band) would run it, i.e. wherever the CPU
  // has AVX2 (this machine kind does); elsewhere the baseline against itself, so that the test
  // runs on every CPU instead of being skipped.
#if defined(__GNUC__) && (defined(__x86_64__) || defined(__i386__))
  ASSERT_EQ(band_kernel_uses_avx2(), static_cast<bool>(__builtin_cpu_supports("avx2")));
#endif
  const int W = 170, H = 140, r = 7, cap = 31;
  std::mt19937 g(11);
  std::uniform_int_distribution<int> val(0, 2 * cap), noise(-3, 3), tex(0, 4000);
  cv::Mat ref(H, W, CV_8UC1), th(H, W, CV_8UC1), tv(H, W, CV_8UC1);
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) ref.at<uint8_t>(y, x) = static_cast<uint8_t>(val(g));
  auto truth = [&](int x, int y) { return 6 + (x + y) / 12; };  // 6 .. 31 px
  auto clampv = [&](int v) { return static_cast<uint8_t>(std::clamp(v, 0, 2 * cap)); };
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      // th(y, x - d) = ref(y, x), tv(y - d, x) = ref(y, x): fill each target from the reference.
      th.at<uint8_t>(y, x) = clampv(ref.at<uint8_t>(y, std::min(W - 1, x + truth(x, y))) + noise(g));
      tv.at<uint8_t>(y, x) = clampv(ref.at<uint8_t>(std::min(H - 1, y + truth(x, y)), x) + noise(g));
    }
  std::vector<uint16_t> texture(static_cast<std::size_t>(W) * H);
  for (auto& t : texture) t = static_cast<uint16_t>(tex(g));

  int checked = 0, finite_partial = 0;
  for (const int Dc : {17, 40, 64}) {
    for (const int dmin : {0, 2}) {
      // Linearised targets (KernelPair::tgt), 32 + Dc spare bytes per row filled with the cap.
      const int spare = 32 + Dc;
      std::vector<uint8_t> lh(static_cast<std::size_t>(H) * (W + spare), cap), lv(static_cast<std::size_t>(W) * (H + spare), cap);
      for (int y = 0; y < H; ++y)
        for (int x = 0; x < W; ++x) {
          lh[static_cast<std::size_t>(y) * (W + spare) + (W - 1 - x)] = th.at<uint8_t>(y, x);
          lv[static_cast<std::size_t>(x) * (H + spare) + (H - 1 - y)] = tv.at<uint8_t>(y, x);
        }
      const int lo = r + dmin + Dc - 1, plo = r + dmin;  // the matcher's full-range and partial limits
      for (const int uniq : {15, 0}) {
        for (const int sub : {1, 2}) {
          // Cells: both partial (from the corner over the whole image), the horizontal pair partial
          // below the top stripe, the vertical one partial right of the left stripe; and fused.
          struct Cell { int x0, y0, ph, pv; };
          for (const Cell c : {Cell{plo, plo, 1, 1}, Cell{plo, lo, 1, 0}, Cell{lo, plo, 0, 1}, Cell{lo, lo, 0, 0}}) {
            KernelBand b;
            b.W = W;
            b.H = H;
            b.x0 = c.x0;
            b.x1 = W - r;
            b.y0 = c.y0;
            b.y1 = H - r;
            b.r = r;
            b.dmin = dmin;
            b.Dc = Dc;
            b.np = 2;
            b.fused = !c.ph && !c.pv;
            b.max_ad = 2 * cap;
            b.subpixel = sub;
            b.uniqueness = uniq;
            b.texture_threshold = 800.f;
            b.lr_max_diff = 1;
            b.lr_pair = 0;
            b.lr_keep_occluded = 1;
            for (int a = 0; a < 2; ++a) {
              KernelPair& p = b.pairs[a];
              p.ref = ref.ptr<uint8_t>(0);
              p.ref_step = static_cast<std::ptrdiff_t>(ref.step);
              p.tgt = a == 0 ? lh.data() : lv.data();
              p.tgt_step = a == 0 ? W + spare : H + spare;
              p.vertical = a;
              p.jmin = dmin;
              p.D = Dc;
              p.texture = texture.data();
              p.texture_step = W;
              p.partial = a == 0 ? c.ph : c.pv;
            }
            std::vector<char> ws(kernel_workspace_bytes(b) + 64);
            b.workspace = ws.data() + ((64 - reinterpret_cast<std::uintptr_t>(ws.data()) % 64) % 64);
            cv::Mat generic(H, W, CV_32FC1, cv::Scalar(-1.f)), fast(H, W, CV_32FC1, cv::Scalar(-1.f));
            b.out = generic.ptr<float>(0);
            b.out_step = W;
            run_band_baseline(b);
            b.out = fast.ptr<float>(0);
            if (band_kernel_uses_avx2()) run_band_avx2(b);
            else run_band_baseline(b);
            for (int y = b.y0; y < b.y1; ++y)
              for (int x = b.x0; x < b.x1; ++x) {
                const float u = generic.at<float>(y, x), v = fast.at<float>(y, x);
                ASSERT_TRUE(std::isnan(u) ? std::isnan(v) : u == v)
                    << "x " << x << " y " << y << " Dc " << Dc << " dmin " << dmin << " uniqueness " << uniq
                    << " subpixel " << sub << " partial " << c.ph << c.pv << ": generic " << u << ", AVX2 " << v;
                ++checked;
                finite_partial += std::isfinite(u) && (x < lo || y < lo);
              }
          }
        }
      }
    }
  }
  EXPECT_GT(checked, 500000);
  EXPECT_GT(finite_partial, 20000);  // the stripes do get depth, so both builds decide there
}

TEST(Stereo, VerticalPairResolvesHorizontalStripes) {
  // Texture varying along y only: the horizontal pair has nothing to match (aperture problem),
  // the vertical pair fixes it; the sum on the common axis keeps the right answer.
  cv::Mat ref(H, W, CV_8UC1), horiz, vert(H, W, CV_8UC1);
  const double d = 9.3;
  const Texture t(8);
  auto stripes = [&t](double y) { return t(0.0, y); };
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      ref.at<uint8_t>(y, x) = cv::saturate_cast<uint8_t>(stripes(y));
      vert.at<uint8_t>(y, x) = cv::saturate_cast<uint8_t>(stripes(y + d));
    }
  horiz = ref.clone();
  const cv::Rect roi(40, 40, W - 50, H - 50);
  const cv::Mat h_only = match_pair(ref, horiz, 0, 24);
  EXPECT_LT(stats(h_only, d, roi).valid, 0.05);  // texture check: no x-derivative, no depth
  const std::vector<StereoPair> pairs{{horiz, PairDirection::Horizontal, 1.0}, {vert, PairDirection::Vertical, 1.0}};
  const cv::Mat tri = match_multibaseline(ref, pairs, 0, 24);
  const Stats s = stats(tri, d, roi);
  EXPECT_GT(s.valid, 0.9);
  EXPECT_NEAR(s.median, d, 0.1);
  EXPECT_LT(s.bad, 0.01);
}

TEST(Stereo, ThreadsGiveIdenticalResults) {
  const Texture t(6);
  const cv::Mat ref = t.image(W, H, 0, 0), horiz = t.image(W, H, 7.7, 0), vert = t.image(W, H, 0, 7.7);
  MatchOptions one, two;
  one.threads = 1;
  two.threads = 2;
  const std::vector<StereoPair> pairs{{horiz, PairDirection::Horizontal, 1.0}, {vert, PairDirection::Vertical, 1.0}};
  const cv::Mat a = match_multibaseline(ref, pairs, 0, 16, one), b = match_multibaseline(ref, pairs, 0, 16, two);
  int differ = 0;
  for (int y = 0; y < a.rows; ++y)
    for (int x = 0; x < a.cols; ++x) {
      const float p = a.at<float>(y, x), q = b.at<float>(y, x);
      differ += !(p == q || (std::isnan(p) && std::isnan(q)));
    }
  EXPECT_EQ(differ, 0);
  EXPECT_GT(cv::countNonZero(a == a), a.rows * a.cols / 2);
}

TEST(Stereo, SubpixelHistogramAndDepthRange) {
  cv::Mat d(2, 3, CV_32FC1);
  d.at<float>(0, 0) = 1.05f;
  d.at<float>(0, 1) = 2.95f;
  d.at<float>(0, 2) = NAN;
  d.at<float>(1, 0) = 3.5f;
  d.at<float>(1, 1) = -0.25f;  // fraction 0.75
  d.at<float>(1, 2) = 4.55f;
  const auto h = subpixel_histogram(d, 4);
  ASSERT_EQ(h.size(), 4u);
  EXPECT_EQ(h[0], 1);
  EXPECT_EQ(h[1], 0);
  EXPECT_EQ(h[2], 2);
  EXPECT_EQ(h[3], 2);
  int dmin = 0, nd = 0;
  disparity_range_for_depth(513.5 * 100.0, 400.0, 900.0, dmin, nd);
  EXPECT_LE(dmin, static_cast<int>(51350.0 / 900.0));
  EXPECT_GE(dmin + nd - 1, static_cast<int>(std::ceil(51350.0 / 400.0)));
  EXPECT_THROW(disparity_range_for_depth(51350.0, 900.0, 400.0, dmin, nd), InvalidInput);
}

TEST(Stereo, BadInputThrowsInvalidInput) {
  const Texture t(7);
  const cv::Mat a = t.image(W, H, 0, 0), b = t.image(W, H, 5, 0);
  EXPECT_THROW(match_pair(cv::Mat(), b, 0, 16), InvalidInput);
  EXPECT_THROW(match_pair(a, cv::Mat(), 0, 16), InvalidInput);
  EXPECT_THROW(match_pair(a, t.image(W - 1, H, 0, 0), 0, 16), InvalidInput);  // sizes
  cv::Mat f;
  b.convertTo(f, CV_32F);
  EXPECT_THROW(match_pair(a, f, 0, 16), InvalidInput);                 // types
  EXPECT_THROW(match_pair(a, b, 0, W), InvalidInput);                  // range exceeds the width
  EXPECT_THROW(match_pair(a, b, 0, 0), InvalidInput);
  MatchOptions o;
  o.block_size = 14;
  EXPECT_THROW(match_pair(a, b, 0, 16, o), InvalidInput);
  o = MatchOptions{};
  o.subpixel = "cubic";
  EXPECT_THROW(match_pair(a, b, 0, 16, o), InvalidInput);
  EXPECT_THROW(match_multibaseline(a, {}, 0, 16), InvalidInput);
  EXPECT_THROW(match_multibaseline(a, {{b, PairDirection::Vertical, 0.0}}, 0, 16), InvalidInput);
  EXPECT_THROW(match_multibaseline(a, {{b, PairDirection::Vertical, 1.0}}, 0, H), InvalidInput);  // exceeds height
}

namespace {
std::vector<Camera> paper_trinocular() {
  const Camera c = Camera::paper_rig();
  return {c, Camera(c.K, c.width, c.height, c.R_w2c, c.t_w2c - Eigen::Vector3d(100, 0, 0)),
          Camera(c.K, c.width, c.height, c.R_w2c, c.t_w2c - Eigen::Vector3d(0, 100, 0))};
}
Eigen::Matrix3d rot_z(double deg) {
  const double a = deg * M_PI / 180;
  Eigen::Matrix3d R;
  R << std::cos(a), -std::sin(a), 0, std::sin(a), std::cos(a), 0, 0, 0, 1;
  return R;
}
}  // namespace

TEST(Rig, PaperRigIsAlignedAndValidated) {
  const Rig rig(paper_trinocular());
  EXPECT_NEAR((rig.baseline(1) - Eigen::Vector3d(100, 0, 0)).norm(), 0, 1e-9);
  EXPECT_NEAR((rig.baseline(2) - Eigen::Vector3d(0, 100, 0)).norm(), 0, 1e-9);
  const RectifiedRig rr = rectify(rig);
  EXPECT_TRUE(rr.aligned);
  EXPECT_DOUBLE_EQ(rr.baseline_h_mm, 100.0);
  EXPECT_DOUBLE_EQ(rr.baseline_v_mm, 100.0);

  auto cams = paper_trinocular();
  // Camera 2 moved to make the baselines 80 degrees apart.
  const Camera c = cams[0];
  cams[2] = Camera(c.K, c.width, c.height, c.R_w2c, c.t_w2c - rot_z(10) * Eigen::Vector3d(0, 100, 0));
  EXPECT_THROW(Rig{cams}, InvalidInput);
  cams = paper_trinocular();
  cams[1] = Camera(c.K, c.width + 2, c.height, c.R_w2c, cams[1].t_w2c);
  EXPECT_THROW(Rig{cams}, InvalidInput);  // mismatched sizes
  cams = paper_trinocular();
  cams[1] = cams[0];
  EXPECT_THROW(Rig{cams}, InvalidInput);  // zero baseline
  cams = paper_trinocular();
  cams.pop_back();
  cams.pop_back();
  EXPECT_THROW(Rig{cams}, InvalidInput);  // one camera
}

TEST(Rig, RotatedCamerasAreRectifiedOntoOneGrid) {
  // Cameras 1 and 2 turned by 2 degrees about their optical axes: not aligned, but one common
  // rotation makes both pairs row/column aligned.
  auto cams = paper_trinocular();
  for (int k : {1, 2}) {
    const Camera& c = cams[k];
    const Eigen::Matrix3d R = rot_z(k == 1 ? 2.0 : -2.0) * c.R_w2c;
    const Eigen::Vector3d C = c.center_world();
    cams[k] = Camera(c.K, c.width, c.height, R, -R * C);
  }
  const Rig rig(cams);
  const RectifiedRig rr = rectify(rig);
  EXPECT_FALSE(rr.aligned);
  ASSERT_EQ(rr.map_x.size(), 3u);
  // A world point projects to the same rectified row in cameras 0 and 1, same column in 0 and 2.
  const Eigen::Vector3d P(30, -20, 0);
  Eigen::Vector2d q[3];
  for (int k = 0; k < 3; ++k) {
    const Eigen::Matrix3d R_k0 = cams[k].R_w2c * cams[0].R_w2c.transpose();
    const Eigen::Matrix3d R_rect_k = rr.R_rect_ref * R_k0.transpose();
    const Eigen::Vector3d x = rr.K * (R_rect_k * cams[k].world_to_camera(P));
    q[k] = x.head<2>() / x.z();
  }
  EXPECT_NEAR(q[0].y(), q[1].y(), 1e-6);
  EXPECT_NEAR(q[0].x(), q[2].x(), 1e-6);
  EXPECT_NEAR(q[0].x() - q[1].x(), 513.5 * 100 / 700.0, 1e-6);
}
