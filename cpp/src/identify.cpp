// Robust identify (issue 6): per segment and catalog type, a known-radius cylinder fit gives the
// axis line; the profile then slides along it (paper 4.5) scored against the range data with
// free-space terms; the cost curve over the slide and the nose direction gives observability,
// the admissible interval and the candidates; the fit's normal matrix gives the covariance.
#include "excavision/identify.hpp"

#include <algorithm>
#include <array>
#include <memory>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <sstream>
#include <string>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/LU>
#include <unsupported/Eigen/NonLinearOptimization>
#include <unsupported/Eigen/NumericalDiff>

#include "excavision/axis_paper.hpp"
#include "excavision/cylinder_fit.hpp"
#include "excavision/errors.hpp"
#include "excavision/segment.hpp"
#include "excavision/small_lm.hpp"
#include "correlated_noise.hpp"

namespace excavision {
namespace {

using Clock = std::chrono::steady_clock;
constexpr int kRefinedStarts = 2;  // starts refined on the full profile after the slide screening
double ms_since(Clock::time_point t0) { return std::chrono::duration<double, std::milli>(Clock::now() - t0).count(); }
// Adds the ms of its lifetime to `total` (a stage timer of g_timers).
struct AddElapsed {
  double& total;
  Clock::time_point t0 = Clock::now();
  explicit AddElapsed(double& t) : total(t) {}
  ~AddElapsed() { total += ms_since(t0); }
};

// Time spent in the fit's parts, per call of identify_segments (reported in stage_ms).
struct FitTimers {
  double cylinder = 0.0, starts = 0.0, slide = 0.0, refine = 0.0;
};
thread_local FitTimers g_timers;
thread_local int g_reference = 0;  // detail::set_identify_reference

// Points of one segment, and the other valid points of the window around it.
struct SegmentData {
  int label = 0;
  std::vector<Eigen::Vector3d> seg, around;
  std::vector<Eigen::Vector3d> normal;  ///< per seg point, unit towards the camera; 0 = unknown
  std::vector<Eigen::Vector3d> normal_wide;  ///< the same over a 3x wider baseline (less noise)
  std::vector<Eigen::Vector3d> seg_ray;  ///< unit line of sight of each seg point (set_rays)
  std::vector<int> seg_u, seg_v;  ///< image pixel of each seg point (the GLS refinement's grid)
  bool touches_border = false;
  Eigen::Vector3d eye = Eigen::Vector3d::Zero();  ///< camera centre (world)
  // Regular subsamples for the slide scans: `fine` (<= kFinePoints each; the window's with
  // match.refine_free_space or on a low strip <= kFineWindowPointsFreeSpace) scores the minimum and
  // the interval, `coarse` (<= kCoarsePoints) finds the basin; scale = full count / used count,
  // so that costs stay on the scale of the whole segment.
  struct Sub {
    std::vector<Eigen::Vector3d> seg, around;
    std::vector<Eigen::Vector3d> seg_ray;  ///< unit line of sight of each seg point (set_rays)
    double seg_scale = 1.0, around_scale = 1.0;
  } fine, coarse;
};

constexpr size_t kFinePoints = 1200, kCoarsePoints = 300;
// The fine window sample with match.refine_free_space: the refinement pulls on the window's points
// at the segment's stride (about 20,000 of them around a shell), and the slide that scores its
// result must count them about as finely. At 1,200 of ~19,700 points each sampled point stands
// for 16.4, so one sampled violator costs ~148: on random seed 24 image 19 the nose-flipped and
// the right-nose fits scored 6,180 and 6,275 on that sample, 6,721 and 6,368 on all points; with
// the refinement's free space the slide then chose the 75 mm type 24 mm off, and the other end
// of paper condition 9's unobservable slide (85.7 mm). At 4 x kFinePoints: 90 mm, 3.1 mm off.
constexpr size_t kFineWindowPointsFreeSpace = 4 * kFinePoints;
// The slide's truncation (slide_cost's cap, in squared noise units), shared by SlideBound's users.
constexpr double kSlideCap = 9.0;

void subsample(const std::vector<Eigen::Vector3d>& X, size_t n, std::vector<Eigen::Vector3d>& out, double& scale) {
  const size_t stride = std::max<size_t>(1, (X.size() + n - 1) / n);
  out.clear();
  for (size_t i = 0; i < X.size(); i += stride) out.push_back(X[i]);
  scale = out.empty() ? 1.0 : double(X.size()) / double(out.size());
}

// `window_points`: the fine window sample's size (kFinePoints, or kFineWindowPointsFreeSpace).
void make_subsamples(SegmentData& sd, size_t window_points) {
  subsample(sd.seg, kFinePoints, sd.fine.seg, sd.fine.seg_scale);
  subsample(sd.around, window_points, sd.fine.around, sd.fine.around_scale);
  subsample(sd.seg, kCoarsePoints, sd.coarse.seg, sd.coarse.seg_scale);
  subsample(sd.around, kCoarsePoints, sd.coarse.around, sd.coarse.around_scale);
}

// Unit lines of sight from `eye` to each point, computed once: the slide scans and the profile
// refinement used to normalise them again at every evaluation (the same expression, so the
// same values).
std::vector<Eigen::Vector3d> rays_to(const std::vector<Eigen::Vector3d>& X, const Eigen::Vector3d& eye) {
  std::vector<Eigen::Vector3d> r(X.size());
  for (size_t i = 0; i < X.size(); ++i) r[i] = (X[i] - eye).normalized();
  return r;
}

void set_rays(SegmentData& sd) {
  sd.seg_ray = rays_to(sd.seg, sd.eye);
  sd.fine.seg_ray = rays_to(sd.fine.seg, sd.eye);
  sd.coarse.seg_ray = rays_to(sd.coarse.seg, sd.eye);
}

// The profile sampled every 0.25 mm: the slide search evaluates r(z) millions of times.
struct Profile {
  double L = 0.0, step = 0.25;
  double inv_step = 4.0;  // 1 / step; step is a power of two, so z * inv_step == z / step exactly
  std::vector<double> r, slope, grad;  // r(z), dr/dz and sqrt(1 + slope^2) per bin
  explicit Profile(const BodyOfRevolution& m) : L(m.length_mm()) {
    const int n = static_cast<int>(std::ceil(L / step)) + 2;
    r.resize(n);
    for (int k = 0; k < n; ++k) r[k] = m.radius_at(std::min(L, k * step));
    slope.assign(n, 0.0);
    grad.assign(n, 1.0);
    for (int k = 0; k + 1 < n; ++k) {
      slope[k] = (r[k + 1] - r[k]) / step;
      grad[k] = std::sqrt(1.0 + slope[k] * slope[k]);
    }
    // The longest run of flat bins (r[k] == r[k + 1]: the cylinder part) strictly inside (0, L).
    for (int k = 1, run = -1; k + 1 < n; ++k) {
      if (r[k] == r[k + 1] && (k + 1) * step < L) {
        if (run < 0) run = k;
        if (k - run > flat1 - flat0) {
          flat0 = run;
          flat1 = k;
        }
      } else {
        run = -1;
      }
    }
  }
  int flat0 = 0, flat1 = -1;  // bins flat0..flat1 are flat (none when flat1 < flat0)
  double at(double z) const {
    if (z < 0.0 || z > L) return 0.0;
    const double u = z * inv_step;
    const int k = static_cast<int>(u);
    const double t = u - k;
    return r[k] + t * (r[k + 1] - r[k]);
  }
};

// A lower bound of the slide's cost (slide_cost, slide_cost_sorted) over every placement and both
// nose directions, for a given axis: the cost is at least the sum over the segment points of
// min(cap, (D(rho) / noise)^2) times the points' scale (the window's free-space term is >= 0),
// where D(rho) = min over the profile's 0.25 mm bins k of dist(rho, [r_k, r_k+1]) / grad_k. A
// point inside the model's length has |e| >= D(rho) / noise: its radial residual |rho - r(z)|
// is at least the bin's distance, and the line-of-sight divisor max(g, 0.3 grad_k) is at most
// grad_k (g = |rr - sign r' ar| <= sqrt(rr^2 + ar^2) sqrt(1 + r'^2) by Cauchy-Schwarz, the
// radial and axial directions being orthonormal and the ray a unit vector); one outside it
// costs the cap. D is 1-Lipschitz (each bin's term is 1 / grad_k-Lipschitz): tabulated every
// 0.25 mm of rho, a point between two entries gets max(D_j - (rho - rho_j), D_j+1 - (rho_j+1 - rho)),
// and beyond the table D(table end) (D grows with rho beyond the largest radius).
struct SlideBound {
  static constexpr double h = 0.25;
  std::vector<double> D;
  explicit SlideBound(const Profile& m) {
    const double rmax = *std::max_element(m.r.begin(), m.r.end());
    // Groups of 8 consecutive bins, each as one bin with their joint [low, high] and their largest
    // grad: a smaller term than any of its bins', so still a lower bound (and 8x fewer terms).
    // Consecutive groups with the same (low, high, grad) give the same term: the flat part is one.
    std::vector<std::array<double, 3>> bins;
    for (size_t k0 = 0; k0 + 1 < m.r.size(); k0 += 8) {
      std::array<double, 3> b{INFINITY, -INFINITY, 0.0};
      for (size_t k = k0; k < k0 + 8 && k + 1 < m.r.size(); ++k)
        b = {std::min({b[0], m.r[k], m.r[k + 1]}), std::max({b[1], m.r[k], m.r[k + 1]}), std::max(b[2], m.grad[k])};
      if (bins.empty() || bins.back() != b) bins.push_back(b);
    }
    D.assign(static_cast<size_t>(std::ceil((rmax + 20.0) / h)) + 1, INFINITY);
    for (size_t j = 0; j < D.size(); ++j) {
      const double rho = j * h;
      for (const auto& b : bins) D[j] = std::min(D[j], (rho < b[0] ? b[0] - rho : rho > b[1] ? rho - b[1] : 0.0) / b[2]);
    }
  }
  double at(double rho) const {
    const size_t j = static_cast<size_t>(rho / h);
    if (j + 1 >= D.size()) return D.back();
    return std::max({0.0, D[j] - (rho - j * h), D[j + 1] - ((j + 1) * h - rho)});
  }
  // The bound for the axis (p, a) over the points X scaled by `scale` (the slide's fine subsample).
  double cost(const std::vector<Eigen::Vector3d>& X, double scale, const Eigen::Vector3d& p, const Eigen::Vector3d& a,
              double noise, double cap) const {
    const double inv = 1.0 / noise;
    double sum = 0.0;
    for (const auto& x : X) {
      const Eigen::Vector3d v = x - p;
      const double e = at((v - v.dot(a) * a).norm()) * inv;
      sum += std::min(e * e, cap);
    }
    return sum * scale;
  }
};

// Axial coordinate s and distance to the axis rho of each point.
// With `eye` (the camera centre), also the line of sight's components along the radial
// direction (rr) and along the axis (ar), for residuals measured along the ray.
struct Cyl {
  std::vector<double> s, rho, rr, ar;
};

// Points farther than max_rho from the axis are left out (window points that far can never lie
// inside the model).
// `rays` (with eye): the points' unit lines of sight, precomputed (rays_to).
Cyl cylindrical(const std::vector<Eigen::Vector3d>& X, const Eigen::Vector3d& p, const Eigen::Vector3d& a,
                const Eigen::Vector3d* eye = nullptr, double max_rho = INFINITY,
                const std::vector<Eigen::Vector3d>* rays = nullptr) {
  Cyl c;
  c.s.reserve(X.size());
  c.rho.reserve(X.size());
  if (eye) {
    c.rr.reserve(X.size());
    c.ar.reserve(X.size());
  }
  for (size_t i = 0; i < X.size(); ++i) {
    const Eigen::Vector3d& x = X[i];
    const Eigen::Vector3d v = x - p;
    const double s = v.dot(a);
    const Eigen::Vector3d radial = v - s * a;
    const double rho = radial.norm();
    if (rho > max_rho) continue;
    c.s.push_back(s);
    c.rho.push_back(rho);
    if (eye) {
      const Eigen::Vector3d ray = rays ? (*rays)[i] : Eigen::Vector3d((x - *eye).normalized());
      c.rr.push_back(rho > 1e-9 ? radial.dot(ray) / rho : 0.0);
      c.ar.push_back(a.dot(ray));
    }
  }
  return c;
}

// Window points for the line-of-sight free-space term: each observed point X is replaced by the
// point of its line of sight's stretch in front of it, eye -> X, nearest the axis (axial
// coordinate s and distance rho). A model whose surface the camera would have to see through to
// observe X contains that point (deeper than the margin): X's range lies behind the model, so
// the model cannot be there. Exact for the cylinder part (the depth of a ray's passage through a
// cylinder is deepest at its nearest approach to the axis); on the tapered ends it tests the
// radius at the nearest approach, a slight under-count. A point inside the volume (the old test)
// has its nearest approach at or before it, so it still counts; a point in front of the model
// (soil above a buried part, an object lying on it) does not.
// The parameter t in [0, 1] of the nearest approach to an axis of the line of sight eye + t d
// (d = x - eye, from the eye to the point x), given both parts' components across the axis:
// q0 = (eye - p) across a, q1 = d across a. t = 1 (the point itself) when d runs along the axis.
inline double nearest_approach_t(const Eigen::Vector3d& q0, const Eigen::Vector3d& q1) {
  const double qq = q1.squaredNorm();
  return qq > 1e-12 ? std::clamp(-q0.dot(q1) / qq, 0.0, 1.0) : 1.0;
}

Cyl sight_cylindrical(const std::vector<Eigen::Vector3d>& X, const Eigen::Vector3d& p, const Eigen::Vector3d& a,
                      const Eigen::Vector3d& eye, double max_rho) {
  Cyl c;
  c.s.reserve(X.size());
  c.rho.reserve(X.size());
  const Eigen::Vector3d w0 = eye - p;
  const double s0 = w0.dot(a);
  const Eigen::Vector3d q0 = w0 - s0 * a;
  for (const Eigen::Vector3d& x : X) {
    const Eigen::Vector3d d = x - eye;  // t in [0, 1] runs from the eye to x
    const double da = d.dot(a);
    const Eigen::Vector3d q1 = d - da * a;
    const double t = nearest_approach_t(q0, q1);
    const double rho = (q0 + t * q1).norm();
    if (rho > max_rho) continue;
    c.s.push_back(s0 + t * da);
    c.rho.push_back(rho);
  }
  return c;
}

// One segment point's term of slide_cost, for z in [0, L].
inline double seg_term(const Profile& m, const Cyl& seg, size_t i, double z, int sign, double inv, double cap,
                       bool ray) {
  const double u = z * m.inv_step;
  const int k = static_cast<int>(u);
  const double rz = m.r[k] + (u - k) * (m.r[k + 1] - m.r[k]);
  double e = (seg.rho[i] - rz) * inv;
  if (ray) {
    const double g = std::abs(seg.rr[i] - sign * m.slope[k] * seg.ar[i]);
    e /= std::max(g, 0.3 * m.grad[k]);
  }
  return std::min(e * e, cap);
}

// Cost of the model with its base at axial coordinate `delta` and the nose towards sign * a
// (paper 4.5, with the proposed end-of-model term and free space):
//  - a segment point is explained when the profile radius at its axial position matches its
//    distance to the axis (truncated quadratic in units of the noise); outside the model it
//    costs the truncation (the model is too short or misplaced: the end term);
//  - an observed point of the window lying inside the model's volume is impossible (the camera
//    saw it, so nothing solid is in front of or around it): free-space violation.
//    Observed soil above a buried model part is outside its volume and costs nothing.
//    With match.line_of_sight the window's points come as sight_cylindrical gives them (the
//    nearest approach of each point's line of sight to the axis): a point costs when the camera
//    would have had to see through the model to observe it.
// `bound`: the caller only needs the cost when it is below this; the sum (of non-negative terms)
// stops as soon as its partial value, formed as the final one is, reaches the bound, and that
// partial value (>= bound) is returned. Costs below the bound are exact.
double slide_cost(const Profile& m, const Cyl& seg, const Cyl& around, double delta, int sign, double noise,
                  double cap, double seg_scale, double around_scale, double bound = INFINITY) {
  const double L = m.L, inv = 1.0 / noise, thr = 3.0 * noise;
  double cs = 0.0, ca = 0.0;
  const size_t ns = seg.s.size(), na = around.s.size();
  // A segment point's residual is its distance to the model surface along its line of sight,
  // where the range noise acts: the radial residual F = rho - r(z) divided by the derivative of
  // F along the ray, (u_rad - sign r'(z) a) . ray, floored at 0.3 |grad F| near grazing views.
  // (The radial residual alone weights the noise by the profile's slope, so that on a nose seen
  // end-on a thinner, blunter type fits noisy data better than the true one.)
  const bool ray = !seg.rr.empty();
  for (size_t i = 0; i < ns; ++i) {
    const double z = sign * (seg.s[i] - delta);
    if (z < 0.0 || z > L) {
      cs += cap;
      continue;
    }
    cs += seg_term(m, seg, i, z, sign, inv, cap, ray);
    if ((i & 15) == 15 && cs * seg_scale >= bound) return cs * seg_scale;
  }
  for (size_t j = 0; j < na; ++j) {
    const double z = sign * (around.s[j] - delta);
    if (z <= 0.0 || z >= L) continue;
    if (around.rho[j] < m.at(z) - thr) {
      ca += cap;
      if (cs * seg_scale + ca * around_scale >= bound) return cs * seg_scale + ca * around_scale;
    }
  }
  return cs * seg_scale + ca * around_scale;
}

// slide_cost by classes of points, for the coarse scan's many placements. Points sorted by s
// fall into contiguous classes for any placement: beyond the model's ends (a segment point costs
// the cap, a window point nothing), on its flat (cylinder) part, where a point's term does not
// depend on the placement (a prefix sum over the sorted points gives their total), and on the
// sloped ends, which are scored as in slide_cost. The classes are found by bisection with the
// same floating-point tests as slide_cost, so every term is slide_cost's; only the order of the
// sum differs (the window count is exact).
struct SortedCyl {
  std::vector<int> idx;     // point indices by ascending s
  std::vector<double> pre;  // prefix sums over idx of the flat-part terms (window points: counts)
};

SortedCyl sort_cyl(const Profile& m, const Cyl& c, bool window, double noise, double cap) {
  SortedCyl out;
  const size_t n = c.s.size();
  out.idx.resize(n);
  for (size_t i = 0; i < n; ++i) out.idx[i] = static_cast<int>(i);
  std::sort(out.idx.begin(), out.idx.end(), [&](int a, int b) { return c.s[a] < c.s[b]; });
  out.pre.assign(n + 1, 0.0);
  if (m.flat1 < m.flat0) return out;
  const double zf = (m.flat0 + 0.5) * m.step, inv = 1.0 / noise, thr = 3.0 * noise;
  const bool ray = !c.rr.empty();
  for (size_t j = 0; j < n; ++j) {
    const int i = out.idx[j];
    const double t = window ? (c.rho[i] < m.at(zf) - thr ? 1.0 : 0.0) : seg_term(m, c, i, zf, 1, inv, cap, ray);
    out.pre[j + 1] = out.pre[j] + t;
  }
  return out;
}

// `bound`: as slide_cost's. The point classes beyond the ends and on the flat part are summed
// from the bisections alone, before the sloped ends are scored; the sum then stops as soon as the
// cost cannot fall below `bound`, and a value >= bound is returned. The test is exact: it forms
// the cost as the final one is formed, with the sloped ends' terms summed so far (every term is
// >= 0, and a floating-point sum of non-negative terms, a product by a positive scale, never
// decreases as a term grows), so it is a lower bound of the final value; costs below the bound
// are the same, bit for bit.
double slide_cost_sorted(const Profile& m, const Cyl& seg, const SortedCyl& S, const Cyl& around, const SortedCyl& A,
                         double delta, int sign, double noise, double cap, double seg_scale, double around_scale,
                         double bound = INFINITY) {
  const double L = m.L, inv = 1.0 / noise, thr = 3.0 * noise;
  const bool ray = !seg.rr.empty(), flat = m.flat1 >= m.flat0;
  // Position t along the placement's z (ascending): j = t for sign +1, n - 1 - t for sign -1.
  auto first = [&](const Cyl& c, const SortedCyl& X, auto pred) {  // first t with pred(z(t)) (monotone)
    int lo = 0, hi = static_cast<int>(X.idx.size());
    while (lo < hi) {
      const int t = (lo + hi) / 2;
      const int j = sign > 0 ? t : static_cast<int>(X.idx.size()) - 1 - t;
      if (pred(sign * (c.s[X.idx[j]] - delta))) hi = t;
      else lo = t + 1;
    }
    return lo;
  };
  auto bin = [&](double z) { return static_cast<int>(z * m.inv_step); };
  auto range_sum = [&](const SortedCyl& X, int t0, int t1) {  // sum of pre over positions [t0, t1)
    const int n = static_cast<int>(X.idx.size());
    return sign > 0 ? X.pre[t1] - X.pre[t0] : X.pre[n - t0] - X.pre[n - t1];
  };
  // Window points: z <= 0 | (0, flat) | flat | (flat, L) | z >= L; only those inside the model
  // count. Their classes first: the flat part's count enters the bound below.
  const int wn = static_cast<int>(A.idx.size());
  const int wa = first(around, A, [&](double z) { return z > 0.0; });
  const int wd = std::max(wa, first(around, A, [&](double z) { return z >= L; }));
  const int wb = flat ? std::clamp(first(around, A, [&](double z) { return z > 0.0 && bin(z) >= m.flat0; }), wa, wd) : wd;
  const int wc = flat ? std::clamp(first(around, A, [&](double z) { return z > 0.0 && bin(z) > m.flat1; }), wb, wd) : wd;
  int count = flat ? static_cast<int>(std::lround(range_sum(A, wb, wc))) : 0;
  // Segment points: z < 0 | [0, flat) | flat | (flat, L] | z > L.
  double cs = 0.0;
  {
    const int n = static_cast<int>(S.idx.size());
    const int a = first(seg, S, [&](double z) { return !(z < 0.0); });
    const int d = first(seg, S, [&](double z) { return z > L; });
    const int b = flat ? std::max(a, first(seg, S, [&](double z) { return !(z < 0.0) && bin(z) >= m.flat0; })) : d;
    const int c = flat ? std::max(b, first(seg, S, [&](double z) { return !(z < 0.0) && bin(z) > m.flat1; })) : d;
    const double flat_sum = flat ? range_sum(S, b, c) : 0.0, ends = double(a + (n - d)) * cap;
    // The cost formed from the sloped ends' sum so far (`e`) as it is formed below.
    auto low = [&](double e) {
      if (flat) e += flat_sum;
      e += ends;
      return e * seg_scale + (cap * count) * around_scale;
    };
    const bool bounded = bound < INFINITY;
    if (bounded) {
      const double lb = low(0.0);
      if (lb >= bound) return lb;
    }
    // The sloped ends [a, b) and [c, d), checked every 16 terms.
    int k = 0;
    for (int part = 0; part < 2; ++part) {
      const int t0 = part == 0 ? a : c, t1 = part == 0 ? b : d;
      for (int t = t0; t < t1; ++t) {
        const int i = S.idx[sign > 0 ? t : n - 1 - t];
        cs += seg_term(m, seg, i, sign * (seg.s[i] - delta), sign, inv, cap, ray);
        if (bounded && (++k & 15) == 0) {
          const double lb = low(cs);
          if (lb >= bound) return lb;
        }
      }
    }
    if (flat) cs += flat_sum;
    cs += ends;
  }
  auto eval = [&](int t0, int t1) {
    for (int t = t0; t < t1; ++t) {
      const int i = A.idx[sign > 0 ? t : wn - 1 - t];
      const double z = sign * (around.s[i] - delta);
      if (around.rho[i] < m.at(z) - thr) ++count;
    }
  };
  eval(wa, wb);
  eval(wc, wd);
  return cs * seg_scale + (cap * count) * around_scale;
}

// Full-profile refinement (issue 6: "cylinder part first, then the full profile"): the axis
// (tilt 2, shift 2) and the slide are refined together so that every segment point's distance
// to the axis matches the profile radius at its axial position; points beyond the model's ends
// are pulled in by their distance past the end. Cauchy-weighted, Eigen's LM, analytic Jacobian.
// The line-of-sight residual r = N / G of a point inside the model's length, as df and row
// differentiate it: rr = radial.ray / rho, the obliquity G = |rr - sign r'(z) a.ray| floored at
// 0.3 grad (then fixed), its sign sg, N = rho - r(z) and the radial unit vector gg.
struct SightTerms {
  double rr, G, sg, N;
  bool floored;
  Eigen::Vector3d gg;
};
inline SightTerms sight_terms(const Profile& m, int k, double z, int sign, const Eigen::Vector3d& radial, double rho,
                              const Eigen::Vector3d& a, const Eigen::Vector3d& ray) {
  const double rr = radial.dot(ray) / rho, ar = a.dot(ray);
  const double inner = rr - sign * m.slope[k] * ar;
  const bool floored = std::abs(inner) < 0.3 * m.grad[k];
  return {rr, floored ? 0.3 * m.grad[k] : std::abs(inner), inner < 0 ? -1.0 : 1.0, rho - m.at(z), floored, radial / rho};
}

struct ProfileFunctor {
  using Scalar = double;
  using InputType = Eigen::VectorXd;
  using ValueType = Eigen::VectorXd;
  using JacobianType = Eigen::MatrixXd;
  enum { InputsAtCompileTime = Eigen::Dynamic, ValuesAtCompileTime = Eigen::Dynamic };
  const Profile* m;
  const std::vector<Eigen::Vector3d>* X;
  const Eigen::Vector3d* eye = nullptr;  ///< camera centre: residuals along the line of sight
  const std::vector<Eigen::Vector3d>* rays = nullptr;  ///< with eye: X's unit lines of sight (rays_to)
  std::vector<double> w;
  // Free space (match.refine_free_space; needs eye): window points whose line of sight passes
  // through the body by more than fs_margin, as slide_cost counts them with lines of sight. A
  // point's residual is its line of sight's penetration r(z*) - rho* - fs_margin at its nearest
  // approach (z*, rho*) to the axis (sight_cylindrical's), 0 where that is <= 0.
  const std::vector<Eigen::Vector3d>* win = nullptr;
  double fs_margin = 0.0;
  Eigen::Vector3d a0, p0, e1, e2;
  int sign = 1;
  int inputs() const { return 5; }
  int values() const { return static_cast<int>(X->size() + (win ? win->size() : 0)); }
  void unpack(const Eigen::VectorXd& x, Eigen::Vector3d& a, Eigen::Vector3d& p, double& delta) const {
    a = (a0 + x[0] * e1 + x[1] * e2).normalized();
    p = p0 + x[2] * e1 + x[3] * e2;
    delta = x[4];
  }
  // `ray`: x's unit line of sight if known (else computed from eye).
  double residual(const Eigen::Vector3d& x, const Eigen::Vector3d& a, const Eigen::Vector3d& p, double delta,
                  const Eigen::Vector3d* ray_in = nullptr) const {
    const Eigen::Vector3d v = x - p;
    const double s = v.dot(a);
    const double rho = (v - s * a).norm();
    const double z = sign * (s - delta), L = m->L;
    if (z < 0.0) return -z;
    if (z > L) return z - L;
    if (!eye) return rho - m->at(z);
    // Along the line of sight, as the slide scores it (slide_cost) and as the range noise acts.
    // Over random scenes 0-199 (true labels) this took the median / 90th-percentile errors
    // from 0.59 / 2.65 mm and 0.24 / 1.29 deg (radial residuals) to 0.51 / 2.19 mm and
    // 0.19 / 1.08 deg; condition 6 is unchanged (axis RMS 3.63 vs 3.67 deg over 24 draws).
    const int k = static_cast<int>(z / m->step);
    const Eigen::Vector3d ray = ray_in ? *ray_in : Eigen::Vector3d((x - *eye).normalized());
    const double rr = rho > 1e-9 ? (v - s * a).dot(ray) / rho : 0.0;
    const double g = std::abs(rr - sign * m->slope[k] * a.dot(ray));
    return (rho - m->at(z)) / std::max(g, 0.3 * m->grad[k]);
  }
  // residual() without eye (the radial residual, returned) and with it (along `ray`, in `er`)
  // from one evaluation of the shared terms: the same expressions, so the same values.
  double residual_pair(const Eigen::Vector3d& x, const Eigen::Vector3d& a, const Eigen::Vector3d& p, double delta,
                       const Eigen::Vector3d& ray, double& er) const {
    const Eigen::Vector3d v = x - p;
    const double s = v.dot(a);
    const double rho = (v - s * a).norm();
    const double z = sign * (s - delta), L = m->L;
    if (z < 0.0) return er = -z;
    if (z > L) return er = z - L;
    const double e = rho - m->at(z);
    const int k = static_cast<int>(z / m->step);
    const double rr = rho > 1e-9 ? (v - s * a).dot(ray) / rho : 0.0;
    const double g = std::abs(rr - sign * m->slope[k] * a.dot(ray));
    er = e / std::max(g, 0.3 * m->grad[k]);
    return e;
  }
  int operator()(const Eigen::VectorXd& x, Eigen::VectorXd& f) const {
    Eigen::Vector3d a, p;
    double delta;
    unpack(x, a, p, delta);
    for (size_t i = 0; i < X->size(); ++i) f[i] = w[i] * residual((*X)[i], a, p, delta, rays ? &(*rays)[i] : nullptr);
    if (win) {
      const State st = state(Eigen::Matrix<double, 5, 1>(x));
      double J[5];
      for (size_t j = 0; j < win->size(); ++j) f[X->size() + j] = free_row(j, st, J);
    }
    return 0;
  }
  // Analytic Jacobian of the residuals above (it replaced forward differences, which cost six
  // evaluations of all residuals per step). With v = x - p, s = v.a, g = (v - s a) / rho and
  // z = sign (s - delta): d rho / d tilt_k = -s g.(da/dx_k), d rho / d shift_k = -g.e_k,
  // d s / d tilt_k = v.(da/dx_k), d s / d shift_k = -a.e_k, dz = sign (ds - d delta); inside
  // the model d residual = d rho - r'(z) dz (r' of the 0.25 mm table, as `at` interpolates it).
  // Returns 6: the evaluations forward differences counted, so that LM's maxfev budget (which
  // counts them) stops the refinement where it did.
  int df(const Eigen::VectorXd& x, Eigen::MatrixXd& J) const {
    Eigen::Vector3d a, p;
    double delta;
    unpack(x, a, p, delta);
    const Eigen::Vector3d b = a0 + x[0] * e1 + x[1] * e2;
    const double nb = b.norm();
    const Eigen::Vector3d da0 = (e1 - a * a.dot(e1)) / nb, da1 = (e2 - a * a.dot(e2)) / nb;
    const double ae1 = a.dot(e1), ae2 = a.dot(e2), L = m->L;
    const Eigen::Vector3d me1 = -e1, me2 = -e2;  // d v / d shift
    for (size_t i = 0; i < X->size(); ++i) {
      const Eigen::Vector3d v = (*X)[i] - p;
      const double s = v.dot(a);
      const Eigen::Vector3d radial = v - s * a;
      const double rho = radial.norm();
      const double z = sign * (s - delta);
      // d residual = cr * d rho + cz * dz
      double cr = 1.0, cz = 0.0;
      if (z < 0.0) {
        cr = 0.0;
        cz = -1.0;
      } else if (z > L) {
        cr = 0.0;
        cz = 1.0;
      } else {
        const int k = static_cast<int>(z * m->inv_step);
        cz = -m->slope[k];
        if (eye && rho > 1e-9) {
          // Along the line of sight: r = N / G with N = rho - r(z) and the obliquity
          // G = |rr - sign r'(z) a.ray|, rr = radial.ray / rho (floored at 0.3 grad: then fixed).
          // dr = dN / G - N dG / G^2, d radial = dv - ds a - s da, d rr = (d radial.ray - rr d rho) / rho.
          const Eigen::Vector3d ray = rays ? (*rays)[i] : Eigen::Vector3d(((*X)[i] - *eye).normalized());
          const auto [rr, G, sg, N, floored, gg] = sight_terms(*m, k, z, sign, radial, rho, a, ray);
          // Per parameter j, with da_j = d a / d x_j and dv_j = d v / d x_j: ds = v.da + dv.a,
          // d radial = dv - ds a - s da. Tilts (j = 0, 1) have dv = 0, shifts (2, 3) da = 0 and the
          // slide (4) both, so their zero terms are left out (the same sums less exact zeros).
          const auto entry = [&](double dN, double dG) { return w[i] * (dN / G - N * dG / (G * G)); };
          const Eigen::Index row = static_cast<Eigen::Index>(i);
          for (int j = 0; j < 2; ++j) {  // tilts
            const Eigen::Vector3d& da = j == 0 ? da0 : da1;
            const double dsj = v.dot(da);
            const Eigen::Vector3d drad = -dsj * a - s * da;
            const double drho = gg.dot(drad);
            const double dN = drho + cz * (sign * dsj);
            const double dG = floored ? 0.0 : sg * ((drad.dot(ray) - rr * drho) / rho - sign * m->slope[k] * da.dot(ray));
            J(row, j) = entry(dN, dG);
          }
          for (int j = 2; j < 4; ++j) {  // shifts
            const Eigen::Vector3d& dv = j == 2 ? me1 : me2;
            const double dsj = dv.dot(a);
            const Eigen::Vector3d drad = dv - dsj * a;
            const double drho = gg.dot(drad);
            const double dN = drho + cz * (sign * dsj);
            const double dG = floored ? 0.0 : sg * ((drad.dot(ray) - rr * drho) / rho);
            J(row, j) = entry(dN, dG);
          }
          J(row, 4) = w[i] * ((cz * (sign * (0.0 - 1.0))) / G);  // the slide: d radial = 0
          continue;
        }
      }
      const Eigen::Vector3d g = rho > 1e-12 ? Eigen::Vector3d(radial / rho) : Eigen::Vector3d::Zero();
      const double ds[5] = {v.dot(da0), v.dot(da1), -ae1, -ae2, 0.0};
      const double drho[5] = {-s * g.dot(da0), -s * g.dot(da1), -g.dot(e1), -g.dot(e2), 0.0};
      for (int j = 0; j < 5; ++j) {
        const double dz = sign * (ds[j] - (j == 4 ? 1.0 : 0.0));
        J(static_cast<Eigen::Index>(i), j) = w[i] * (cr * drho[j] + cz * dz);
      }
    }
    if (win) {
      const State st = state(Eigen::Matrix<double, 5, 1>(x));
      double Jr[5];
      for (size_t j = 0; j < win->size(); ++j) {
        free_row(j, st, Jr);
        for (int l = 0; l < 5; ++l) J(static_cast<Eigen::Index>(X->size() + j), l) = Jr[l];
      }
    }
    return 6;
  }
  // The same residuals and Jacobian summed into the normal equations for small_lm, point by
  // point (row: one point's weighted residual, the return value, and its gradient J[5]), so the
  // m x 5 Jacobian is never stored. row repeats df's per-point derivatives and returns
  // w[i] * residual(...) exactly (df and operator() stay the reference of Eigen's LM).
  struct State {
    Eigen::Vector3d a, p, da0, da1;
    double delta, ae1, ae2;
  };
  State state(const Eigen::Matrix<double, 5, 1>& x) const {
    State st;
    const Eigen::Vector3d b = a0 + x[0] * e1 + x[1] * e2;
    const double nb = b.norm();
    st.a = b / nb;
    st.p = p0 + x[2] * e1 + x[3] * e2;
    st.delta = x[4];
    st.da0 = (e1 - st.a * st.a.dot(e1)) / nb;
    st.da1 = (e2 - st.a * st.a.dot(e2)) / nb;
    st.ae1 = st.a.dot(e1);
    st.ae2 = st.a.dot(e2);
    return st;
  }
  double row(size_t i, const State& st, double* J) const {
    const Eigen::Vector3d& xi = (*X)[i];
    const Eigen::Vector3d& a = st.a;
    const Eigen::Vector3d v = xi - st.p;
    const double s = v.dot(a);
    const Eigen::Vector3d radial = v - s * a;
    const double rho = radial.norm();
    const double z = sign * (s - st.delta), L = m->L, wi = w[i];
    if (z < 0.0 || z > L) {  // beyond an end: r = -z or z - L (cr = 0, cz = -1 or 1)
      const double czs = (z < 0.0 ? -1.0 : 1.0) * sign * wi;
      J[0] = czs * v.dot(st.da0);
      J[1] = czs * v.dot(st.da1);
      J[2] = -czs * st.ae1;
      J[3] = -czs * st.ae2;
      J[4] = -czs;
      return wi * (z < 0.0 ? -z : z - L);
    }
    const int k = static_cast<int>(z * m->inv_step);
    const double cz = -m->slope[k];
    if (eye && rho > 1e-9) {  // along the line of sight, as df
      const Eigen::Vector3d ray = rays ? (*rays)[i] : Eigen::Vector3d((xi - *eye).normalized());
      const auto [rr, G, sg, N, floored, gg] = sight_terms(*m, k, z, sign, radial, rho, a, ray);
      const double wG = wi / G, wNG2 = wi * N / (G * G);
      for (int j = 0; j < 2; ++j) {  // tilts
        const Eigen::Vector3d& da = j == 0 ? st.da0 : st.da1;
        const double dsj = v.dot(da);
        const Eigen::Vector3d drad = -dsj * a - s * da;
        const double drho = gg.dot(drad);
        const double dN = drho + cz * (sign * dsj);
        const double dG = floored ? 0.0 : sg * ((drad.dot(ray) - rr * drho) / rho - sign * m->slope[k] * da.dot(ray));
        J[j] = dN * wG - dG * wNG2;
      }
      for (int j = 2; j < 4; ++j) {  // shifts
        const Eigen::Vector3d dv = j == 2 ? Eigen::Vector3d(-e1) : Eigen::Vector3d(-e2);
        const double dsj = j == 2 ? -st.ae1 : -st.ae2;
        const Eigen::Vector3d drad = dv - dsj * a;
        const double drho = gg.dot(drad);
        const double dN = drho + cz * (sign * dsj);
        const double dG = floored ? 0.0 : sg * ((drad.dot(ray) - rr * drho) / rho);
        J[j] = dN * wG - dG * wNG2;
      }
      J[4] = (cz * (sign * (0.0 - 1.0))) * wG;
      return wi * (N / G);
    }
    const Eigen::Vector3d g = rho > 1e-12 ? Eigen::Vector3d(radial / rho) : Eigen::Vector3d::Zero();
    const double ds[5] = {v.dot(st.da0), v.dot(st.da1), -st.ae1, -st.ae2, 0.0};
    const double drho[5] = {-s * g.dot(st.da0), -s * g.dot(st.da1), -g.dot(e1), -g.dot(e2), 0.0};
    for (int j = 0; j < 5; ++j) J[j] = wi * (drho[j] + cz * (sign * (ds[j] - (j == 4 ? 1.0 : 0.0))));
    return wi * residual(xi, a, st.p, st.delta, rays ? &(*rays)[i] : nullptr);
  }
  // The nearest point to the axis (a, p) of the line of sight from the eye to x, on the stretch
  // from the eye to x (sight_cylindrical's).
  Eigen::Vector3d sight_nearest(const Eigen::Vector3d& x, const Eigen::Vector3d& a, const Eigen::Vector3d& p) const {
    const Eigen::Vector3d w0 = *eye - p, d = x - *eye;
    return *eye + nearest_approach_t(w0 - w0.dot(a) * a, d - d.dot(a) * a) * d;
  }
  // Window point j's free-space residual (its penetration, or 0) and its gradient
  // J[5]. The nearest approach moves with the axis, but the penetration's derivative is taken at
  // the fixed point y of the line of sight: exact for rho* (the nearest approach is a minimum
  // over the line, so its derivative along the line is 0, or the stretch's end holds it), and on
  // the cylinder part (r' = 0); on the tapered ends it leaves out r'(z*) dz*/dt dt.
  // At y it is minus the radial residual rho - r(z) of the profile fit, with its derivatives.
  double free_row(size_t j, const State& st, double* J) const {
    for (int l = 0; l < 5; ++l) J[l] = 0.0;
    const Eigen::Vector3d v = sight_nearest((*win)[j], st.a, st.p) - st.p;
    const double s = v.dot(st.a);
    const Eigen::Vector3d radial = v - s * st.a;
    const double rho = radial.norm();
    const double z = sign * (s - st.delta);
    if (!(z > 0.0 && z < m->L)) return 0.0;
    const double pen = m->at(z) - rho - fs_margin;
    if (!(pen > 0.0)) return 0.0;
    const int k = static_cast<int>(z * m->inv_step);
    const double cz = -m->slope[k];
    const Eigen::Vector3d g = rho > 1e-12 ? Eigen::Vector3d(radial / rho) : Eigen::Vector3d::Zero();
    const double ds[5] = {v.dot(st.da0), v.dot(st.da1), -st.ae1, -st.ae2, 0.0};
    const double drho[5] = {-s * g.dot(st.da0), -s * g.dot(st.da1), -g.dot(e1), -g.dot(e2), 0.0};
    for (int l = 0; l < 5; ++l) J[l] = -(drho[l] + cz * (sign * (ds[l] - (l == 4 ? 1.0 : 0.0))));
    return pen;
  }
  // small_lm's functor: the sum of squares (operator()'s residuals), and A = J'J, g = J'f.
  double sum_sq(const Eigen::Matrix<double, 5, 1>& x) const {
    const State st = state(x);
    double ss = 0.0;
    for (size_t i = 0; i < X->size(); ++i) {
      const double r = w[i] * residual((*X)[i], st.a, st.p, st.delta, rays ? &(*rays)[i] : nullptr);
      ss += r * r;
    }
    if (win) {
      double J[5];
      for (size_t j = 0; j < win->size(); ++j) {
        const double r = free_row(j, st, J);
        ss += r * r;
      }
    }
    return ss;
  }
  void normal_equations(const Eigen::Matrix<double, 5, 1>& x, Eigen::Matrix<double, 5, 5>& A,
                        Eigen::Matrix<double, 5, 1>& g) const {
    const State st = state(x);
    double a[15] = {}, b[5] = {}, J[5];
    const size_t nx = X->size(), n_all = nx + (win ? win->size() : 0);
    for (size_t i = 0; i < n_all; ++i) {
      const double r = i < nx ? row(i, st, J) : free_row(i - nx, st, J);
      if (i >= nx && r == 0.0) continue;  // J is 0 too
      for (int j = 0, n = 0; j < 5; ++j) {
        b[j] += J[j] * r;
        for (int l = j; l < 5; ++l) a[n++] += J[j] * J[l];
      }
    }
    for (int j = 0, n = 0; j < 5; ++j) {
      g[j] = b[j];
      for (int l = j; l < 5; ++l) A(j, l) = A(l, j) = a[n++];
    }
  }
};

struct TypeFit {
  bool ok = false;
  std::string why;
  Cylinder cyl;
  int sign = 1;
  double delta = 0.0, cost = INFINITY;
  double other_sign_cost = INFINITY, other_sign_delta = 0.0;
  double lo = 0.0, hi = 0.0;  // admissible delta interval for the best sign
  double axial_var = 0.0;
  double ray_rms_mm = 0.0;  // RMS of the inliers' residuals along the line of sight (0 = unknown)
  Eigen::Matrix4d cov4 = Eigen::Matrix4d::Identity();  // tilt (2), shift (2) in the fit's basis
  // A refinement whose inlier pass (inliers, rms_mm, ray_rms_mm) was left for later
  // (refine_profile with inliers = false): the pose it ran at; set_pending_inliers runs it.
  struct Pending {
    bool on = false;
    int sign = 1;
    Eigen::Vector3d a, p;
    double delta = 0.0;
  } pending;
};

// Normal matrix of the radial residuals at the fitted cylinder over its inliers: parameters are
// the axis tilt (e1, e2) and the axis-point shift (e1, e2) in the world tangent basis.
Eigen::Matrix4d fit_covariance(const Cylinder& c, const std::vector<Eigen::Vector3d>& X, double inflation) {
  Eigen::Vector3d e1, e2;
  axis_tangent_basis(c.axis, e1, e2);
  Eigen::Matrix4d JtJ = Eigen::Matrix4d::Zero();
  for (int i : c.inliers) {
    const Eigen::Vector3d v = X[i] - c.point;
    const double s = v.dot(c.axis);
    const Eigen::Vector3d perp = v - s * c.axis;
    const double d = std::max(perp.norm(), 1e-9);
    const Eigen::Vector3d g = perp / d;
    Eigen::Vector4d j(-s * g.dot(e1), -s * g.dot(e2), -g.dot(e1), -g.dot(e2));
    JtJ += j * j.transpose();
  }
  const double sigma2 = std::max(c.rms_mm * c.rms_mm, 1e-6);
  const Eigen::Matrix4d reg = 1e-9 * Eigen::Matrix4d::Identity();
  return sigma2 * inflation * (JtJ + reg).inverse();
}

void slide_search(const Profile& m, const SegmentData& sd, const MatchConfig& mc, TypeFit& f, bool interval,
                  bool coarse_only = false);
void refine_profile(const Profile& m, const SegmentData& sd, const MatchConfig& mc, TypeFit& f, size_t n_points = 600,
                    int max_fev = 150, bool inliers = true, bool free_space = false);
void set_pending_inliers(const Profile& m, const SegmentData& sd, const MatchConfig& mc, TypeFit& f);
void gls_refine(const Profile& m, const SegmentData& sd, const MatchConfig& mc, TypeFit& f);
bool inlier_pass(const Profile& m, const SegmentData& sd, const MatchConfig& mc, const TypeFit::Pending& pose,
                 TypeFit& f);

// A screening start's first steps: a coarse-only slide places the body, then a quick refinement
// (the axis of a direction-only start can be tilted by 10-20 deg, which the slide alone does not
// see through); the caller slides it again. (The refinement's inlier pass over all segment points
// waits: only the best kRefinedStarts starts are used after the screening, and nothing before
// the ranking reads inliers or RMS.)
void place_and_quick_refine(const Profile& m, const SegmentData& sd, const MatchConfig& mc, TypeFit& f) {
  slide_search(m, sd, mc, f, false, true);
  refine_profile(m, sd, mc, f, 250, 60, false);
}

// The slide delta is measured from the axis point; moving the point along the axis by t moves
// delta by -t.
double sign_dot(const Eigen::Vector3d& a, const Eigen::Vector3d& from, const Eigen::Vector3d& to) {
  return -a.dot(to - from);
}

// Several starts, each slid, refined on the full profile and slid again; the lowest cost (with
// free space) wins. Starts: the known-radius cylinder fit (right for exposed bodies at any
// inclination), the PCA major axis (long, shallow views), the normal of the visible patch
// (the cap of a near-vertical body), the steep start (highest point to the lowest fifth) and
// the normal-line complex (any inclination, also a nose seen end-on); the direction-only ones
// also positioned one radius behind the surface.
// The paper's method (Sections 4.4-4.5), kept selectable so that its failures are measured:
// the axis from PCA + per-slice conics + PCA of the ellipse centres, then the 1-D slide of the
// profile along that axis; no multi-start, no joint refinement.
TypeFit fit_type_paper(const BodyOfRevolution& model, const SegmentData& sd, const MatchConfig& mc,
                       const AxisConfig& ac, const Camera& cam) {
  const Profile m(model);
  TypeFit f;
  PaperAxisResult pa;
  try {
    pa = paper_axis(sd.seg, cam.center_world(), model.max_radius_mm(), ac);
  } catch (const std::exception& e) {
    f.why = std::string("paper axis: ") + e.what();
    return f;
  }
  if (!pa.found) {
    f.why = "paper axis: no axis (" + pa.reason + ")";
    return f;
  }
  f.cyl.axis = pa.direction.normalized();
  f.cyl.point = pa.point;
  // Radial residuals around the paper's axis give the inliers and the RMS for the covariance.
  const double c = std::max(1.0, 2.5 * mc.noise_mm);
  double ss = 0.0;
  for (size_t i = 0; i < sd.seg.size(); ++i) {
    const Eigen::Vector3d v = sd.seg[i] - f.cyl.point;
    const double e = (v - v.dot(f.cyl.axis) * f.cyl.axis).norm() - model.max_radius_mm();
    if (std::abs(e) < c) {
      f.cyl.inliers.push_back(static_cast<int>(i));
      ss += e * e;
    }
  }
  f.cyl.rms_mm = f.cyl.inliers.empty() ? mc.noise_mm : std::sqrt(ss / f.cyl.inliers.size());
  slide_search(m, sd, mc, f, true);
  f.cov4 = fit_covariance(f.cyl, sd.seg, mc.correlation_px);
  f.ok = f.cyl.inliers.size() >= 6 && f.cov4.allFinite();
  if (!f.ok) f.why = "paper axis: too few points near the fitted surface";
  return f;
}

// Place an axis of known direction `a` behind the visible surface: the 2-D centre, in the plane
// perpendicular to `a`, of a circle of the body's radius through the projected points
// (Cauchy-weighted Gauss-Newton from `point`, on at most ~500 points). Direction-only starts
// (PCA, the line complex) are otherwise off by more than the noise band and the slide sees
// nothing to match.
Eigen::Vector3d position_axis(const std::vector<Eigen::Vector3d>& X, const Eigen::Vector3d& a,
                              const Eigen::Vector3d& point, double radius, double band) {
  Eigen::Vector3d e1, e2;
  axis_tangent_basis(a, e1, e2);
  const size_t stride = std::max<size_t>(1, X.size() / 500);
  Eigen::Vector2d c(point.dot(e1), point.dot(e2));
  for (int it = 0; it < 15; ++it) {
    Eigen::Matrix2d A = Eigen::Matrix2d::Zero();
    Eigen::Vector2d b = Eigen::Vector2d::Zero();
    for (size_t i = 0; i < X.size(); i += stride) {
      const Eigen::Vector2d q(X[i].dot(e1) - c.x(), X[i].dot(e2) - c.y());
      const double d = q.norm();
      if (d < 1e-9) continue;
      const double r = d - radius, w = 1.0 / (1.0 + (r / band) * (r / band));
      const Eigen::Vector2d j = -q / d;  // d(d)/dc
      A += w * j * j.transpose();
      b -= w * j * r;
    }
    const Eigen::Vector2d step = (A + 1e-9 * Eigen::Matrix2d::Identity()).ldlt().solve(b);
    if (!step.allFinite()) break;
    // A step larger than the radius means the circle lost the points: stop there.
    c += step.norm() > radius ? Eigen::Vector2d(step * (radius / step.norm())) : step;
    if (step.norm() < 1e-3) break;
  }
  const double s = point.dot(a);
  return s * a + c.x() * e1 + c.y() * e2;
}

// Axis of a surface of revolution from its normals (Pottmann & Randrup 1998, "Rotational and
// helical surface approximation for reverse engineering"): every surface normal line meets the
// axis, so the axis (c, cbar) in Pluecker coordinates minimises sum (c . (p x n) + cbar . n)^2
// with |c| = 1, a 6x6 eigenproblem. It needs no direction hypothesis and no radius, so it works
// at any inclination, including a nose seen end-on where no cylinder part is in view.
bool line_complex_axis(const SegmentData& sd, const std::vector<Eigen::Vector3d>& normal, Eigen::Vector3d& axis,
                       Eigen::Vector3d& point) {
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  int n = 0;
  for (size_t i = 0; i < sd.seg.size(); ++i)
    if (normal[i].squaredNorm() > 0.5) {
      mean += sd.seg[i];
      ++n;
    }
  if (n < 30) return false;
  mean /= n;
  Eigen::Matrix<double, 6, 6> M = Eigen::Matrix<double, 6, 6>::Zero();
  for (size_t i = 0; i < sd.seg.size(); ++i) {
    const Eigen::Vector3d& nv = normal[i];
    if (nv.squaredNorm() < 0.5) continue;
    Eigen::Matrix<double, 6, 1> v;
    v << (sd.seg[i] - mean).cross(nv), nv;
    M += v * v.transpose();
  }
  // Eliminate cbar: for a given c the best cbar is -M22^-1 M21 c; then c is the smallest
  // eigenvector of the Schur complement.
  // M22 = sum n n^T is singular along the axis of a cylinder patch (its normals are all
  // perpendicular to it): a pseudo-inverse, which leaves cbar's component along c at zero.
  const Eigen::Matrix3d M11 = M.topLeftCorner<3, 3>(), M12 = M.topRightCorner<3, 3>();
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> e22(M.bottomRightCorner<3, 3>());
  Eigen::Vector3d inv = Eigen::Vector3d::Zero();
  for (int j = 0; j < 3; ++j)
    if (e22.eigenvalues()[j] > 1e-3 * e22.eigenvalues()[2]) inv[j] = 1.0 / e22.eigenvalues()[j];
  const Eigen::Matrix3d G = e22.eigenvectors() * inv.asDiagonal() * e22.eigenvectors().transpose() * M12.transpose();
  const Eigen::Matrix3d S = M11 - M12 * G;
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(0.5 * (S + S.transpose()));
  const Eigen::Vector3d c = es.eigenvectors().col(0);
  Eigen::Vector3d cbar = -G * c;
  cbar -= cbar.dot(c) * c;  // a line: zero pitch
  const Eigen::Vector3d foot = c.cross(cbar);
  if (!(c.allFinite() && foot.allFinite())) return false;
  axis = c.normalized();
  point = mean + foot;
  return true;
}

// The known-radius cylinder fit of a segment, shared by the catalog types: the first type fits
// it, the others re-position its axis for their own radius (the direction of a cylinder patch
// hardly depends on the radius assumed; the profile refinement does the rest).
struct SharedCylinder {
  bool tried = false, ok = false;
  Cylinder cyl;
  double radius = 0.0;
  std::string why;
  // The segment's radius-free start data, computed by the first type and reused by the others
  // (the same values: they depend on the points only): the PCA, the steep start's highest point
  // and lowest fifth, the two line-complex axes.
  bool starts_done = false;
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  Eigen::Matrix3d pca = Eigen::Matrix3d::Identity();  ///< eigenvectors, ascending eigenvalues
  Eigen::Vector3d low = Eigen::Vector3d::Zero();      ///< sum of the lowest fifth
  int nl = 0;
  size_t top = 0;
  bool lc_ok[2] = {false, false};
  Eigen::Vector3d lc_axis[2], lc_point[2];
};

// One catalog type's starts after the screening (slide, quick refinement, slide), by ascending
// cost; `why` says what failed when a start could not be made.
struct TypeScreen {
  std::vector<TypeFit> starts;
  std::string why;
};

TypeScreen screen_type(const BodyOfRevolution& model, const Profile& m, const SegmentData& sd, const MatchConfig& mc,
                       const Camera& cam, SharedCylinder& shared) {
  const double radius = model.max_radius_mm();
  std::vector<TypeFit> starts;
  std::string why;
  bool has_cyl = false;
  if (!shared.tried) {
    shared.tried = true;
    PointsXYZ P(sd.seg.size(), 3);
    for (size_t i = 0; i < sd.seg.size(); ++i) P.row(i) = sd.seg[i].transpose();
    CylinderFitOptions o;
    o.radius_mm = radius;
    o.inlier_mm = std::max(1.0, 2.5 * mc.noise_mm);
    try {
      const auto tc = Clock::now();
      shared.cyl = fit_cylinder(P, o);
      g_timers.cylinder += ms_since(tc);
      shared.radius = radius;
      shared.ok = true;
    } catch (const std::exception& e) {
      shared.why = e.what();
    }
  }
  why = shared.why;
  if (shared.ok) {
    TypeFit f;
    f.cyl = shared.cyl;
    if (shared.radius != radius)
      f.cyl.point = position_axis(sd.seg, f.cyl.axis, f.cyl.point, radius, std::max(1.0, 2.5 * mc.noise_mm));
    // A known-radius fit can also lie on the wrong side of a one-sided surface (a concave
    // solution): the axis must be farther from the camera than the surface it explains.
    const Eigen::Vector3d C = cam.center_world();
    int wrong = 0;
    for (int i : f.cyl.inliers) {
      const Eigen::Vector3d v = sd.seg[i] - f.cyl.point;
      const Eigen::Vector3d foot = f.cyl.point + v.dot(f.cyl.axis) * f.cyl.axis;
      wrong += (foot - sd.seg[i]).dot(C - sd.seg[i]) > 0.0;
    }
    if (2 * wrong <= static_cast<int>(f.cyl.inliers.size())) {
      starts.push_back(f);
      has_cyl = true;
    } else {
      why = "cylinder fit is concave towards the camera";
    }
  }
  if (!shared.starts_done) {
    shared.starts_done = true;
    // PCA of the visible points.
    Eigen::Vector3d mean = Eigen::Vector3d::Zero();
    for (const auto& x : sd.seg) mean += x;
    mean /= double(sd.seg.size());
    Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
    for (const auto& x : sd.seg) cov += (x - mean) * (x - mean).transpose();
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(cov);
    shared.mean = mean;
    shared.pca = es.eigenvectors();
    // The steep start's highest point and lowest fifth.
    std::vector<double> z;
    for (const auto& x : sd.seg) z.push_back(x.z());
    std::vector<double> zs = z;
    std::nth_element(zs.begin(), zs.begin() + zs.size() / 5, zs.end());
    const double z20 = zs[zs.size() / 5];
    for (size_t i = 0; i < sd.seg.size(); ++i) {
      if (z[i] <= z20) {
        shared.low += sd.seg[i];
        ++shared.nl;
      }
      if (z[i] > z[shared.top]) shared.top = i;
    }
    // The line complex from the normals over +-k px, and over +-3k px.
    for (int j = 0; j < 2; ++j)
      shared.lc_ok[j] = line_complex_axis(sd, j == 0 ? sd.normal : sd.normal_wide, shared.lc_axis[j], shared.lc_point[j]);
  }
  const Eigen::Vector3d& mean = shared.mean;
  const Eigen::Vector3d towards_cam = (cam.center_world() - mean).normalized();
  {
    // Major axis, the body's axis one radius behind the visible surface.
    TypeFit f;
    f.cyl.axis = shared.pca.col(2);
    Eigen::Vector3d back = -towards_cam;
    back -= back.dot(f.cyl.axis) * f.cyl.axis;
    f.cyl.point = mean + (back.norm() > 1e-6 ? back.normalized() : Eigen::Vector3d(-Eigen::Vector3d::UnitZ())) *
                             (0.7 * radius);
    starts.push_back(f);
  }
  {
    // Normal of the visible patch, through its centroid.
    TypeFit f;
    f.cyl.axis = shared.pca.col(0);
    f.cyl.point = mean;
    starts.push_back(f);
  }
  {
    // Steep bodies: the highest visible point (the nose or base sticking out) to the centroid of
    // the lowest fifth, one radius behind the surface towards the far side from the camera.
    const Eigen::Vector3d& low = shared.low;
    const int nl = shared.nl;
    const size_t top = shared.top;
    if (nl > 0 && (sd.seg[top] - low / nl).norm() > radius) {
      TypeFit f;
      f.cyl.axis = (sd.seg[top] - low / nl).normalized();
      f.cyl.point = low / nl - 0.7 * radius * Eigen::Vector3d::UnitZ();
      starts.push_back(f);
    }
  }
  // The line complex from the normals over +-k px, and over +-3k px: under stereo-like noise
  // the short baseline's normals scatter by ~0.3 rad, which can move the axis of a shallow,
  // partly exposed body into the wrong basin (random seed 59); the wide one needs a larger patch.
  for (int j = 0; j < 2; ++j) {
    if (shared.lc_ok[j]) {
      TypeFit f;
      f.cyl.axis = shared.lc_axis[j];
      f.cyl.point = shared.lc_point[j];
      starts.push_back(f);
    }
  }
  // Direction-only starts, also positioned one radius behind the surface.
  const double band = std::max(1.0, 2.5 * mc.noise_mm);
  for (size_t k = 0, n0 = starts.size(); k < n0; ++k) {
    if (k == 0 && has_cyl) continue;
    TypeFit f = starts[k];
    f.cyl.point = position_axis(sd.seg, f.cyl.axis, f.cyl.point, radius, band);
    starts.push_back(f);
  }
  // Near-duplicate starts (the PCA, steep and line-complex axes often agree) are slid once.
  {
    std::vector<TypeFit> kept;
    for (const auto& f : starts) {
      bool dup = false;
      for (const auto& k : kept) {
        const Eigen::Vector3d d = f.cyl.point - k.cyl.point;
        dup = dup || (std::abs(f.cyl.axis.dot(k.cyl.axis)) > std::cos(2.0 * M_PI / 180.0) &&
                      (d - d.dot(k.cyl.axis) * k.cyl.axis).norm() < 2.0);
      }
      if (!dup) kept.push_back(f);
    }
    starts.swap(kept);
  }
  // Every start is slid, given a quick refinement on a small subsample and slid again; only the
  // best few get the full refinement (the costly part).
  // Only the kRefinedStarts lowest costs are read after the screening. Once that many starts are
  // slid, a start whose refined axis cannot reach the highest of them at any placement
  // (SlideBound, with a 1e-9 margin over the sums' rounding) is not slid again: it could not be
  // among them. The kept starts and their costs are the same, bit for bit.
  static_assert(kRefinedStarts == 2, "the bound below keeps the two lowest costs");
  const bool bounded = !(g_reference & 32);
  std::unique_ptr<SlideBound> bound;
  double low[2] = {INFINITY, INFINITY};  // the two lowest costs of the starts slid again so far
  for (auto& f : starts) {
    if (f.cyl.rms_mm == 0.0) f.cyl.rms_mm = mc.noise_mm;
    place_and_quick_refine(m, sd, mc, f);
    if (bounded && std::isfinite(low[1])) {
      if (!bound) bound = std::make_unique<SlideBound>(m);
      if (bound->cost(sd.fine.seg, sd.fine.seg_scale, f.cyl.point, f.cyl.axis, mc.noise_mm, kSlideCap) >
          low[1] * (1.0 + 1e-9)) {
        f.cost = INFINITY;  // ranked last, never read
        continue;
      }
    }
    slide_search(m, sd, mc, f, false);
    if (f.cost < low[0]) {
      low[1] = low[0];
      low[0] = f.cost;
    } else if (f.cost < low[1]) {
      low[1] = f.cost;
    }
  }
  std::vector<int> order(starts.size());
  for (size_t k = 0; k < order.size(); ++k) order[k] = static_cast<int>(k);
  std::sort(order.begin(), order.end(), [&](int i, int j) { return starts[i].cost < starts[j].cost; });
  TypeScreen out;
  out.why = why;
  for (int k : order) out.starts.push_back(std::move(starts[k]));
  out.starts.resize(std::min<size_t>(out.starts.size(), kRefinedStarts));  // the others are never read
  // The kept starts' inlier passes wait too: a start that finish_type refines gets its own pass
  // there (which sets every field the screening's would have, unless it finds < 6 inliers; then
  // the screening's runs, see refine_profile); types_to_finish and screened_fit run theirs.
  return out;
}

// A shallow body's mirrored start (finish_type, with match.refine_free_space): the refined
// start's axis with its vertical component negated, through the same foot of the segment's
// centroid, when the start's inclination is between kMirrorMinDeg (the mirror is the same axis)
// and kMirrorMaxDeg (beyond it the mirror is a different body, and the upright noses of paper
// condition 6 and a pit wall's segment in random seed 24 image 30 took it: 13.3 mm off and a
// false detection).
// The exposed strip of a shallow, partly buried body does not tell which way its axis rises when
// its ends are not in the segment, and the refinement does not cross from one inclination to the
// other. Random preset (seed 11) image 26: a 90 mm shell at 15 deg, 30 % exposed; its segment
// (2,886 px, 65 of them soil) misses the nose tip and the soil line (1,223 px of the shell), and
// narrows where the body dives into the soil as a nose would. The true pose explains 91 % of it
// at slide cost 7,479; every start ended 13-19 deg off the true axis (screened costs >= 16,625),
// and the best fit, with the nose flipped and the base beyond the image's top border, cost 9,575
// (with match.refine_free_space; without it nothing explained 60 % of the segment). Its mirror
// reaches the true axis (3 deg, cost 7,300). Only with the refinement's free space: without it
// the mirror's refinement stopped 5 deg off (cost 10,215) and the fit came out 12 mm off with
// the slide claimed observable (d2 208.6), where the segment had been "not a catalog object".
constexpr double kMirrorMinDeg = 2.0, kMirrorMaxDeg = 25.0;

// The best few screened starts of a type refined on the full profile and slid again, and (with
// match.refine_free_space) the mirrored starts of the shallow ones (see kMirrorMaxDeg); the
// lowest cost wins, and gets its admissible interval and axial variance.
TypeFit finish_type(const Profile& m, const SegmentData& sd, const MatchConfig& mc, TypeScreen& ts) {
  TypeFit best;
  best.why = ts.why;
  const int refined = std::min<int>(kRefinedStarts, static_cast<int>(ts.starts.size()));
  for (int r = 0; r < refined; ++r) {
    TypeFit& f = ts.starts[r];
    if (!std::isfinite(f.cost)) continue;
    refine_profile(m, sd, mc, f, 600, 150, true, mc.refine_free_space);
    slide_search(m, sd, mc, f, false);
    if (!(f.cost < best.cost)) continue;
    set_pending_inliers(m, sd, mc, f);  // the screening's, if the refinement kept its pose
    f.cov4 = fit_covariance(f.cyl, sd.seg, mc.correlation_px);
    f.ok = f.cyl.inliers.size() >= 6 && f.cov4.allFinite();
    if (f.ok) best = f;
  }
  const int mirrored = mc.refine_free_space ? refined : 0;
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  if (mirrored > 0) {
    for (const auto& x : sd.seg) mean += x;
    mean /= double(sd.seg.size());
  }
  const double zmin = std::sin(kMirrorMinDeg * M_PI / 180.0), zmax = std::sin(kMirrorMaxDeg * M_PI / 180.0);
  for (int r = 0; r < mirrored; ++r) {
    const TypeFit& f = ts.starts[r];
    if (!std::isfinite(f.cost)) continue;
    const double az = std::abs(f.cyl.axis.z());
    if (az > zmax || az < zmin) continue;
    TypeFit g;
    g.cyl.axis = Eigen::Vector3d(f.cyl.axis.x(), f.cyl.axis.y(), -f.cyl.axis.z()).normalized();
    g.cyl.point = f.cyl.point + f.cyl.axis * f.cyl.axis.dot(mean - f.cyl.point);
    g.cyl.rms_mm = mc.noise_mm;
    place_and_quick_refine(m, sd, mc, g);
    slide_search(m, sd, mc, g, false);
    if (!std::isfinite(g.cost)) continue;
    refine_profile(m, sd, mc, g, 600, 150, true, mc.refine_free_space);
    slide_search(m, sd, mc, g, false);
    if (!(g.cost < best.cost)) continue;
    set_pending_inliers(m, sd, mc, g);
    g.cov4 = fit_covariance(g.cyl, sd.seg, mc.correlation_px);
    g.ok = g.cyl.inliers.size() >= 6 && g.cov4.allFinite();
    if (g.ok) best = g;
  }
  if (!best.ok && best.why.empty()) best.why = "no start converged";
  if (best.ok) gls_refine(m, sd, mc, best);  // match.gls_max_px (off: returns at once)
  if (best.ok) slide_search(m, sd, mc, best, true);  // admissible interval, axial variance
  return best;
}

// The posterior weight of a fit's other nose direction: 0 when the nose is observable (chi2 of
// the other direction's extra cost > 4) or the other direction has no finite fit, else the
// logistic of half that chi2 (the candidates and the covariance use the same weight).
double other_nose_weight(const TypeFit& g, double chi2_per_cost) {
  if (!std::isfinite(g.other_sign_delta) || !std::isfinite(g.other_sign_cost)) return 0.0;
  const double nose_chi2 = (g.other_sign_cost - g.cost) * chi2_per_cost;
  return nose_chi2 > 4.0 ? 0.0 : 1.0 / (1.0 + std::exp(0.5 * nose_chi2));
}

// A type left at its screening (see types_to_finish): its best screened start as it is, with
// its covariance; no interval (the type carries no weight in the posterior).
TypeFit screened_fit(const Profile& m, const SegmentData& sd, const MatchConfig& mc, const TypeScreen& ts) {
  TypeFit f;
  f.why = ts.why;
  if (ts.starts.empty() || !std::isfinite(ts.starts[0].cost)) {
    if (f.why.empty()) f.why = "no start converged";
    return f;
  }
  f = ts.starts[0];
  set_pending_inliers(m, sd, mc, f);
  f.cov4 = fit_covariance(f.cyl, sd.seg, mc.correlation_px);
  f.ok = f.cyl.inliers.size() >= 6 && f.cov4.allFinite();
  if (!f.ok) f.why = "no start converged";
  return f;
}

// Type screening: the full refinement (the costly part) is only worth running for the types that
// can carry weight in the type posterior. A type whose screened cost is more than
// kScreenGapCost above the best screened type, and whose gap also means chi2 > kScreenChi2 at
// a quarter of its size, keeps its screened fit. Measured over random scenes 0-199 (498
// segments, true labels): where the screened gap exceeded 1000, the final gap was at least
// 0.76 of it (min 978); below that it fell to 0.1-0.4 of it (279 -> 28, a live runner-up);
// the screened and the final best type differed twice, at gaps of 8 and 24.
constexpr double kScreenGapCost = 1000.0, kScreenChi2 = 20.0;

std::vector<char> types_to_finish(std::vector<TypeScreen>& screens, const std::vector<Profile>& profiles,
                                  const SegmentData& sd, const MatchConfig& mc) {
  std::vector<char> finish(screens.size(), 1);
  if (g_reference & 4) return finish;  // the reference: every type refined
  int best = -1;
  for (size_t k = 0; k < screens.size(); ++k)
    if (!screens[k].starts.empty() && std::isfinite(screens[k].starts[0].cost) &&
        (best < 0 || screens[k].starts[0].cost < screens[best].starts[0].cost))
      best = static_cast<int>(k);
  if (best < 0) return finish;
  set_pending_inliers(profiles[best], sd, mc, screens[best].starts[0]);  // its RMS is read below
  const TypeFit& b = screens[best].starts[0];
  // The posterior's scale (fit_segments), from the best screened start.
  const double sigma = std::clamp(b.ray_rms_mm > 0.0 ? b.ray_rms_mm : b.cyl.rms_mm, 0.5 * mc.noise_mm, 3.0 * mc.noise_mm);
  const double chi2_per_cost = (mc.noise_mm * mc.noise_mm) / (sigma * sigma) / mc.correlation_px;
  for (size_t k = 0; k < screens.size(); ++k) {
    if (static_cast<int>(k) == best || screens[k].starts.empty()) continue;
    const double gap = screens[k].starts[0].cost - b.cost;
    if (gap > kScreenGapCost && 0.25 * gap * chi2_per_cost > kScreenChi2) finish[k] = 0;
  }
  return finish;
}

// The index of the lowest-cost fit that is ok (the reported type), -1 when none is.
int best_fit(const std::vector<TypeFit>& fits) {
  int best = -1;
  for (size_t k = 0; k < fits.size(); ++k)
    if (fits[k].ok && (best < 0 || fits[k].cost < fits[best].cost)) best = static_cast<int>(k);
  return best;
}

// The type posterior compares each type at its best pose, so a runner-up type left in a wrong
// basin makes the winner look certain. Each refined type other than the best is also started
// from the best type's axis line, screened and refined as its own starts are, and keeps the
// cheaper fit. (Not re-positioned for its own radius: position_axis fits a cylinder's circle,
// which moves the axis off a nose seen end-on.) Random seed 24 image 38 (depth): an upright 90 mm
// shell, nose in view, 16 % exposed; its 90 mm fit ended 4.8 deg / 3.8 mm off the true axis at
// cost 3967, its pose on the true axis costs 3110, and the 75 mm fit 2974: typed 75 mm at 0.997.
// From the 75 mm fit's axis the 90 mm fit reaches 3093 (1.8 deg off): 0.67.
void cross_type_starts(const std::vector<Profile>& profiles, const SegmentData& sd, const MatchConfig& mc,
                       const std::vector<char>& finish, std::vector<TypeFit>& fits) {
  const int best = best_fit(fits);
  if (best < 0) return;
  const TypeFit& b = fits[best];
  std::vector<TypeFit> better(fits.size());
  for (size_t k = 0; k < fits.size(); ++k) {
    if (static_cast<int>(k) == best || !finish[k]) continue;
    const Profile& m = profiles[k];
    TypeFit f;
    f.cyl.axis = b.cyl.axis;
    f.cyl.point = b.cyl.point;
    f.cyl.rms_mm = mc.noise_mm;
    place_and_quick_refine(m, sd, mc, f);
    slide_search(m, sd, mc, f, false);
    if (!std::isfinite(f.cost)) continue;
    set_pending_inliers(m, sd, mc, f);
    TypeScreen ts;
    ts.starts.push_back(std::move(f));
    TypeFit g = finish_type(m, sd, mc, ts);
    if (g.ok && (!fits[k].ok || g.cost < fits[k].cost)) better[k] = std::move(g);
  }
  for (size_t k = 0; k < fits.size(); ++k)
    if (better[k].ok) fits[k] = std::move(better[k]);
}

void refine_profile(const Profile& m, const SegmentData& sd, const MatchConfig& mc, TypeFit& f, size_t n_points,
                    int max_fev, bool inliers, bool free_space) {
  const AddElapsed tick(g_timers.refine);
  // The refinement runs on at most ~n_points points (a regular subsample); inliers use all.
  std::vector<Eigen::Vector3d> sub, sub_ray;
  const size_t stride = std::max<size_t>(1, sd.seg.size() / n_points);
  for (size_t i = 0; i < sd.seg.size(); i += stride) {
    sub.push_back(sd.seg[i]);
    sub_ray.push_back(sd.seg_ray[i]);
  }
  ProfileFunctor pf;
  pf.m = &m;
  pf.X = &sub;
  pf.a0 = f.cyl.axis;
  pf.p0 = f.cyl.point;
  axis_tangent_basis(pf.a0, pf.e1, pf.e2);
  pf.sign = f.sign;
  pf.eye = &sd.eye;
  pf.rays = &sub_ray;
  Eigen::VectorXd x = Eigen::VectorXd::Zero(5);
  x[4] = f.delta;
  const double c = std::max(1.0, 2.5 * mc.noise_mm);
  // Free space (finish_type's refinements, match.refine_free_space): the window's points at the
  // segment's stride, each weighing as one segment point of the subsample, unweighted (the
  // penetration is past a 3-noise margin already: the camera saw the point, so the body cannot
  // be in front of it). Without it the refinement sees only the segment, and a segment that
  // misses the shell's foot (the pixels whose noise lowered them went to the soil) pulls the body
  // into the soil that the foot's pixels show: random seed 24 image 19 (depth), started at its
  // screened pose 5.4 deg / 22 mm off the true axis, ended 12.7 deg / 50 mm off, where 605
  // window points lie behind it (slide cost 9,858 against 5,636 at the truth), and the fit came
  // out nose-flipped. Per outer pass only the points whose line of sight comes within `band` of
  // violating at the pass's start pose are kept (the others cannot reach the body within it).
  std::vector<Eigen::Vector3d> win;
  const double band = 0.5 * *std::max_element(m.r.begin(), m.r.end());
  if (free_space && !sd.around.empty()) pf.fs_margin = 3.0 * mc.noise_mm;
  for (int outer = 0; outer < 2; ++outer) {
    Eigen::Vector3d a, p;
    double delta;
    pf.unpack(x, a, p, delta);
    pf.w.resize(sub.size());
    for (size_t i = 0; i < sub.size(); ++i) {
      const double e = pf.residual(sub[i], a, p, delta, &sub_ray[i]) / c;
      pf.w[i] = 1.0 / std::sqrt(1.0 + e * e);
    }
    if (free_space && !sd.around.empty()) {
      win.clear();
      for (size_t j = 0; j < sd.around.size(); j += stride) {
        const Eigen::Vector3d y = pf.sight_nearest(sd.around[j], a, p) - p;
        const double s = y.dot(a);
        const double z = pf.sign * (s - delta);
        if (!(z > -band && z < m.L + band)) continue;
        const double pen = m.at(std::clamp(z, 0.0, m.L)) - (y - s * a).norm() - pf.fs_margin;
        if (!(pen > -band)) continue;
        win.push_back(sd.around[j]);
      }
      pf.win = &win;
    }
    if (g_reference & 2) {  // the reference: forward differences
      Eigen::NumericalDiff<ProfileFunctor> nd(pf);
      Eigen::LevenbergMarquardt<Eigen::NumericalDiff<ProfileFunctor>> lm(nd);
      lm.parameters.maxfev = max_fev;
      lm.minimize(x);
      continue;
    }
    if (g_reference & 8) {  // the reference: Eigen's LM (QR of the m x 5 Jacobian)
      Eigen::LevenbergMarquardt<ProfileFunctor> lm(pf);
      lm.parameters.maxfev = max_fev;
      lm.minimize(x);
      continue;
    }
    // MINPACK's LM on the normal equations (small_lm.hpp): the same iterates up to rounding, at a
    // fraction of the QR's cost. The Jacobian counts 6 evaluations, as df's return tells Eigen's.
    if (sub.size() < 5) break;  // as Eigen's LM: fewer residuals than parameters, x unchanged
    detail::SmallLmParameters prm;
    prm.maxfev = max_fev;
    prm.jacobian_fev = 6;
    Eigen::Matrix<double, 5, 1> x5 = x;
    detail::small_lm<5>(pf, x5, prm);
    x = x5;
  }
  Eigen::Vector3d a, p;
  double delta;
  pf.unpack(x, a, p, delta);
  if (!(a.allFinite() && p.allFinite() && std::isfinite(delta))) return;  // keep the cylinder solution
  // Re-express on the refined axis: the point nearest the old one, radial RMS and inliers.
  f.cyl.axis = a;
  f.cyl.point = p + a * a.dot(f.cyl.point - p);
  f.delta = delta + (sign_dot(a, p, f.cyl.point));
  const TypeFit::Pending older = f.pending;  // a pass left for later by the screening, if on
  f.pending = {true, pf.sign, a, p, delta};
  if (!inliers) return;
  f.pending.on = false;
  // This pass sets every field the older one would have; only when it finds < 6 inliers (and
  // leaves them) are the older pass's values read, as when that pass had run first.
  if (!inlier_pass(m, sd, mc, f.pending, f) && older.on) inlier_pass(m, sd, mc, older, f);
}

// The inlier pass of a refinement (refine_profile) at the pose it ended at (f.pending), if not
// run yet: inliers and RMS of the radial residuals (the covariance's model), and the RMS along
// the line of sight over the same inliers (the scale of the slide's costs, for the type
// posterior). Both from one pass: residual_pair gives residual()'s radial and line-of-sight values.
// inlier_pass: the pass at `pose`; false (f unchanged) when it finds fewer than 6 inliers.
bool inlier_pass(const Profile& m, const SegmentData& sd, const MatchConfig& mc, const TypeFit::Pending& pose,
                 TypeFit& f) {
  ProfileFunctor pf;
  pf.m = &m;
  pf.sign = pose.sign;
  const Eigen::Vector3d &a = pose.a, &p = pose.p;
  const double delta = pose.delta, c = std::max(1.0, 2.5 * mc.noise_mm);
  double ss = 0.0, ss_ray = 0.0;
  std::vector<int> in;
  for (size_t i = 0; i < sd.seg.size(); ++i) {
    double er;
    const double e = pf.residual_pair(sd.seg[i], a, p, delta, sd.seg_ray[i], er);
    if (std::abs(e) < c) {
      in.push_back(static_cast<int>(i));
      ss += e * e;
      ss_ray += std::min(er * er, 9.0 * c * c);
    }
  }
  if (in.size() < 6) return false;
  f.cyl.inliers = in;
  f.cyl.rms_mm = std::sqrt(ss / in.size());
  f.ray_rms_mm = std::sqrt(ss_ray / in.size());
  return true;
}

void set_pending_inliers(const Profile& m, const SegmentData& sd, const MatchConfig& mc, TypeFit& f) {
  if (!f.pending.on) return;
  f.pending.on = false;
  inlier_pass(m, sd, mc, f.pending, f);
}

// Generalised least squares (match.gls_max_px): the range error is correlated over the matcher's
// window (match.correlation_px = w x w), and the profile refinement, which weighs every pixel as
// independent, then uses the residual's smooth part as if it were information. On a small
// segment (an upright nose 20 % out of the soil, paper condition 6: ~470-680 px) that costs most
// of what the pixels hold: bench/axis_crb.py puts the axis RMS of a fit weighted as white at
// 2.3-2.9 deg and the Cramer-Rao bound under the correlated noise at 0.8-1.1 deg (1.0-1.4 deg
// with a 5 % white floor). Here: Gauss-Newton on the line-of-sight residuals of the inliers
// (|r| < 2.5 noise at the start) of every segment pixel, with C = R + white I, R the window's
// triangle autocorrelation (correlated_noise.hpp), minimising r' C^-1 r; step halving keeps the
// cost decreasing. Residuals are exact along the lines of sight (ray_residual).
// Measured (bench/axis_information.py --condition 6, 24 detections, true labels): axis RMS
// 3.46 -> 3.03 deg, max 7.50 -> 5.07 deg, but not the bound: per draw it goes from 7.5 to 3.4
// deg or from 3.0 to 4.8 deg where the linearised GLS from the truth is at 0.2-1.5 deg (the GLS
// cost is not convex over the 3-7 deg from the white-noise fit's start), and the type is wrong
// on 6 of 24 instead of 4. So it stays off.
// The observed range minus the body's along x's line of sight `ray` (from the eye through x): the
// surface point x + t ray is found by Newton on N(t) = rho - r(z) (dN/dt = the signed obliquity
// rr - sign r'(z) a.ray), and the residual is -t. ProfileFunctor::residual's N / G is the first
// Newton step of it; the GLS refinement needs the exact value: on an upright nose the first-order
// residual at the true pose holds ~1.5 mm RMS of curvature terms (the depth error moves the point
// along the axis), smooth in the image, which the whitening takes for signal (paper condition 6,
// seed 2: first-order GLS cost 3,191 at the truth, 2,572 at the 7.5 deg white-noise fit).
// Beyond the profile's ends, or where the line of sight grazes the body, the first-order residual
// (the ends' axial distance) is returned.
double ray_residual(const ProfileFunctor& pf, const ProfileFunctor::State& st, const Eigen::Vector3d& x,
                    const Eigen::Vector3d& ray) {
  const Profile& m = *pf.m;
  double t = 0.0, first = NAN;
  for (int it = 0; it < 8; ++it) {
    const Eigen::Vector3d v = x + t * ray - st.p;
    const double s = v.dot(st.a);
    const Eigen::Vector3d radial = v - s * st.a;
    const double rho = radial.norm();
    const double z = pf.sign * (s - st.delta);
    if (!(z >= 0.0 && z <= m.L) || rho < 1e-9) break;
    const int k = static_cast<int>(z * m.inv_step);
    const double inner = radial.dot(ray) / rho - pf.sign * m.slope[k] * st.a.dot(ray);
    const double N = rho - m.at(z);
    if (std::abs(inner) < 0.3 * m.grad[k]) break;
    const double dt = -N / inner;
    t += dt;
    if (it == 0) first = -t;
    if (std::abs(dt) < 1e-7) return -t;
  }
  if (std::isfinite(first) && std::abs(t) < 3.0 * std::abs(first) + 1.0) return -t;
  return pf.residual(x, st.a, st.p, st.delta, &ray);
}

void gls_refine(const Profile& m, const SegmentData& sd, const MatchConfig& mc, TypeFit& f) {
  if (mc.gls_max_px <= 0 || sd.seg.size() > static_cast<size_t>(mc.gls_max_px) || sd.seg_u.size() != sd.seg.size())
    return;
  const AddElapsed tick(g_timers.refine);
  ProfileFunctor pf;
  pf.m = &m;
  pf.X = &sd.seg;
  pf.eye = &sd.eye;
  pf.rays = &sd.seg_ray;
  pf.sign = f.sign;
  pf.w.assign(sd.seg.size(), 1.0);
  pf.a0 = f.cyl.axis;
  pf.p0 = f.cyl.point;
  axis_tangent_basis(pf.a0, pf.e1, pf.e2);
  using Vec5 = Eigen::Matrix<double, 5, 1>;
  Vec5 x = Vec5::Zero();
  x[4] = f.delta;
  const double c = std::max(1.0, 2.5 * mc.noise_mm);
  std::vector<int> in, u, v;
  {
    const auto st = pf.state(x);
    for (size_t i = 0; i < sd.seg.size(); ++i)
      if (std::abs(ray_residual(pf, st, sd.seg[i], sd.seg_ray[i])) < c) {
        in.push_back(static_cast<int>(i));
        u.push_back(sd.seg_u[i]);
        v.push_back(sd.seg_v[i]);
      }
  }
  if (in.size() < 20) return;
  const int w = std::max(1, static_cast<int>(std::lround(std::sqrt(mc.correlation_px))));
  const detail::BoxCorrelation C(u, v, w, mc.gls_white_fraction);
  const Eigen::Index n = static_cast<Eigen::Index>(in.size());
  Eigen::VectorXd r(n), z(n), col(n), sol(n);
  Eigen::MatrixXd J(n, 5), Y(n, 5);
  // Residuals along the lines of sight (ray_residual), their Jacobian by central differences.
  const auto residuals = [&](const Vec5& xx, bool jac) {
    const auto st = pf.state(xx);
    for (Eigen::Index k = 0; k < n; ++k) {
      const size_t i = static_cast<size_t>(in[k]);
      r[k] = ray_residual(pf, st, sd.seg[i], sd.seg_ray[i]);
    }
    if (!jac) return;
    for (int j = 0; j < 5; ++j) {
      const double h = j < 2 ? 1e-5 : 1e-3;  // rad, mm
      Vec5 xp = xx, xm = xx;
      xp[j] += h;
      xm[j] -= h;
      const auto sp = pf.state(xp), sm = pf.state(xm);
      for (Eigen::Index k = 0; k < n; ++k) {
        const size_t i = static_cast<size_t>(in[k]);
        J(k, j) = (ray_residual(pf, sp, sd.seg[i], sd.seg_ray[i]) - ray_residual(pf, sm, sd.seg[i], sd.seg_ray[i])) / (2 * h);
      }
    }
  };
  // r' C^-1 r, and Y = C^-1 J, A = J' C^-1 J, g = J' C^-1 r when `normal`.
  Eigen::Matrix<double, 5, 5> A;
  Vec5 g;
  const auto whiten = [&](bool normal) {
    C.solve(r, z);
    if (normal) {
      for (int j = 0; j < 5; ++j) {
        col = J.col(j);
        C.solve(col, sol);
        Y.col(j) = sol;
      }
      A = J.transpose() * Y;
      g = Y.transpose() * r;
    }
    return r.dot(z);
  };
  residuals(x, true);
  double cost = whiten(true);
  for (int it = 0; it < 8; ++it) {
    const Vec5 dx = -A.ldlt().solve(g);
    if (!dx.allFinite()) break;
    bool accepted = false;
    for (double t = 1.0; t >= 0.125; t *= 0.5) {
      const Vec5 xn = x + t * dx;
      residuals(xn, false);
      const double cn = whiten(false);
      if (cn < cost) {
        x = xn;
        cost = cn;
        accepted = true;
        break;
      }
    }
    if (!accepted) break;
    residuals(x, true);
    cost = whiten(true);
    if (dx.head<2>().norm() < 1e-6 && dx.tail<3>().norm() < 1e-4) break;
  }
  Eigen::Vector3d a, p;
  double delta;
  pf.unpack(Eigen::VectorXd(x), a, p, delta);
  if (!(a.allFinite() && p.allFinite() && std::isfinite(delta))) return;
  // As refine_profile: the point nearest the old one on the new axis, and the inlier pass there.
  const Eigen::Vector3d point = p + a * a.dot(f.cyl.point - p);
  const double d_point = delta + sign_dot(a, p, point);
  TypeFit g_fit = f;
  g_fit.cyl.axis = a;
  g_fit.cyl.point = point;
  g_fit.delta = d_point;
  g_fit.pending = {true, pf.sign, a, p, delta};
  g_fit.pending.on = false;
  if (!inlier_pass(m, sd, mc, g_fit.pending, g_fit)) return;
  // The covariance stays the white-noise one (fit_covariance, x correlation_px) on the new
  // inliers: J' C^-1 J would claim the bound (0.7-0.8 deg per component on condition 6) that
  // this fit does not reach (axis NEES 16-22 with it), the white one stays conservative.
  g_fit.cov4 = fit_covariance(g_fit.cyl, sd.seg, mc.correlation_px);
  if (!g_fit.cov4.allFinite()) return;
  f = g_fit;
}

void slide_search(const Profile& m, const SegmentData& sd, const MatchConfig& mc, TypeFit& f, bool interval,
                  bool coarse_only) {
  const AddElapsed tick(g_timers.slide);
  const double rmax = *std::max_element(m.r.begin(), m.r.end());
  const Cyl seg = cylindrical(sd.fine.seg, f.cyl.point, f.cyl.axis, &sd.eye, INFINITY, &sd.fine.seg_ray);
  // (The fine window points are not needed by a coarse-only search.)
  // The window points by their lines of sight (match.line_of_sight) or where they lie. The
  // screening's first, coarse-only slide of each start keeps the volume test: its axis can be
  // tilted by 10-20 deg (the refinement after it corrects that), and a tilted body placed over
  // the segment cuts many lines of sight to the soil, so that the slide parked it beyond the
  // segment, where nothing pulls it back (random seed 24 image 24 on stereo: every start of the
  // right type parked, "explains 5 % of its points").
  auto window = [&](const std::vector<Eigen::Vector3d>& X) {
    return mc.line_of_sight && !coarse_only ? sight_cylindrical(X, f.cyl.point, f.cyl.axis, sd.eye, rmax)
                            : cylindrical(X, f.cyl.point, f.cyl.axis, nullptr, rmax);
  };
  const Cyl around = coarse_only ? Cyl() : window(sd.fine.around);
  const Cyl cseg = cylindrical(sd.coarse.seg, f.cyl.point, f.cyl.axis, &sd.eye, INFINITY, &sd.coarse.seg_ray);
  const Cyl caround = window(sd.coarse.around);
  const double L = m.L, cap = kSlideCap;
  const bool fast = !(g_reference & 1);
  // `bound`: see slide_cost (the exact cost when below it).
  // (The fine scans sort their points too when they run: a dozen placements or more per call.)
  const SortedCyl sseg = fast && !coarse_only ? sort_cyl(m, seg, false, mc.noise_mm, cap) : SortedCyl();
  const SortedCyl saround = fast && !coarse_only ? sort_cyl(m, around, true, mc.noise_mm, cap) : SortedCyl();
  auto cost = [&](double d, int sign, double bound = INFINITY) {
    if (fast)
      return slide_cost_sorted(m, seg, sseg, around, saround, d, sign, mc.noise_mm, cap, sd.fine.seg_scale,
                               sd.fine.around_scale, bound);
    return slide_cost(m, seg, around, d, sign, mc.noise_mm, cap, sd.fine.seg_scale, sd.fine.around_scale);
  };
  const SortedCyl scseg = fast ? sort_cyl(m, cseg, false, mc.noise_mm, cap) : SortedCyl();
  const SortedCyl scaround = fast ? sort_cyl(m, caround, true, mc.noise_mm, cap) : SortedCyl();
  auto coarse_cost = [&](double d, int sign, double bound) {
    if (fast)
      return slide_cost_sorted(m, cseg, scseg, caround, scaround, d, sign, mc.noise_mm, cap, sd.coarse.seg_scale,
                               sd.coarse.around_scale, bound);
    return slide_cost(m, cseg, caround, d, sign, mc.noise_mm, cap, sd.coarse.seg_scale, sd.coarse.around_scale);
  };
  // Where the previous search of this start put each nose direction's minimum (a hint only: it
  // orders the coarse scan so that most placements are rejected early, not its result).
  const bool have_hint = fast && std::isfinite(f.cost);
  const double hint[2] = {f.sign > 0 ? f.delta : f.other_sign_delta, f.sign > 0 ? f.other_sign_delta : f.delta};
  // The placements worth scanning cover the segment's extent along the axis (robust 1 % / 99 %
  // quantiles; a visible point outside the model costs the cap), with a margin; when the
  // segment is longer than the model (merged neighbours), every overlapping placement.
  std::vector<double> q = seg.s;
  const size_t i1 = q.size() / 100, i99 = q.size() - 1 - q.size() / 100;
  std::nth_element(q.begin(), q.begin() + i1, q.end());
  const double smin = q[i1];
  std::nth_element(q.begin(), q.begin() + i99, q.end());
  const double smax = q[i99];
  const double margin = 0.1 * L + 2.0 * mc.slide_step_mm;
  // Coarse scan of both nose directions, then a fine scan around the best of each.
  struct Best {
    double delta = 0.0, cost = INFINITY;
  } best[2];
  double lo_hi[2][2];
  std::vector<double> grid_[2];
  for (int si = 0; si < 2; ++si) {
    const int sign = si == 0 ? 1 : -1;
    // sign +1: the model spans s in [delta, delta + L]; sign -1: [delta - L, delta].
    double d0, d1;
    if (smax - smin < L) {
      d0 = sign > 0 ? smax - L - margin : smax - margin;
      d1 = sign > 0 ? smin + margin : smin + L + margin;
    } else {
      d0 = sign > 0 ? smin - L : smin;
      d1 = sign > 0 ? smax : smax + L;
    }
    // The coarse grid d0, d0 + step, ... (accumulated as the scan always did). Its first minimum
    // is wanted; the hinted placement is scored first so that the others can stop early: one
    // before the current best must be strictly cheaper to replace it, one after it cheaper.
    std::vector<double>& grid = grid_[si];
    grid.clear();
    for (double d = d0; d <= d1 + 1e-9; d += mc.slide_step_mm) grid.push_back(d);
    int bk = -1;
    if (have_hint && !grid.empty()) {
      bk = static_cast<int>(std::lround((hint[si] - d0) / mc.slide_step_mm));
      bk = std::clamp(bk, 0, static_cast<int>(grid.size()) - 1);
      best[si] = {grid[bk], coarse_cost(grid[bk], sign, INFINITY)};
    }
    const int hinted = bk;
    for (int k = 0; k < static_cast<int>(grid.size()); ++k) {
      if (k == hinted) continue;
      const bool before = bk >= 0 && k < bk;
      const double c = coarse_cost(grid[k], sign, before ? std::nextafter(best[si].cost, INFINITY) : best[si].cost);
      if (c < best[si].cost || (before && c == best[si].cost)) {
        best[si] = {grid[k], c};
        bk = k;
      }
    }
    if (coarse_only) {
      lo_hi[si][0] = lo_hi[si][1] = best[si].delta;
      continue;
    }
    best[si].cost = cost(best[si].delta, sign);
    // Golden-section-free fine search: bisection of the step around the best (the cost is
    // piecewise smooth at this scale). (A side at or above the best is never taken, so its cost
    // is only needed below the best.)
    for (double h = mc.slide_step_mm; h > mc.slide_step_mm / 16.0; h *= 0.5) {
      const double cm = cost(best[si].delta - h, sign, best[si].cost),
                   cp = cost(best[si].delta + h, sign, best[si].cost);
      if (cm < best[si].cost && cm <= cp) best[si] = {best[si].delta - h, cm};
      else if (cp < best[si].cost) best[si] = {best[si].delta + h, cp};
    }
    // The admissible interval: every delta whose cost is within the threshold, scanned at the
    // coarse step over the range (the cost may be flat over a long body part): the lowest and
    // the highest such grid placement (and the best), found from each end of the grid.
    const double thr = best[si].cost + 4.0 * mc.correlation_px, above = std::nextafter(thr, INFINITY);
    double lo = best[si].delta, hi = best[si].delta;
    if (interval && !fast) {  // the reference: every grid placement outside the interval so far
      for (double d : grid) {
        if (d > lo && d < hi) continue;
        if (cost(d, sign) <= thr) {
          lo = std::min(lo, d);
          hi = std::max(hi, d);
        }
      }
    } else if (interval) {
      int k_lo = static_cast<int>(grid.size());
      for (int k = 0; k < static_cast<int>(grid.size()) && grid[k] < lo; ++k)
        if (cost(grid[k], sign, above) <= thr) {
          lo = grid[k];
          k_lo = k;
          break;
        }
      for (int k = static_cast<int>(grid.size()) - 1; k > k_lo && grid[k] > hi; --k)
        if (cost(grid[k], sign, above) <= thr) {
          hi = grid[k];
          break;
        }
    }
    lo_hi[si][0] = lo;
    lo_hi[si][1] = hi;
  }
  const int bi = best[0].cost <= best[1].cost ? 0 : 1;
  f.sign = bi == 0 ? 1 : -1;
  f.delta = best[bi].delta;
  f.cost = best[bi].cost;
  f.other_sign_cost = best[1 - bi].cost;
  f.other_sign_delta = best[1 - bi].delta;
  f.lo = lo_hi[bi][0];
  f.hi = lo_hi[bi][1];
  if (!interval) return;
  // Axial variance: from the curvature of the cost at its minimum when the slide is observable,
  // uniform over the admissible interval otherwise.
  const double h = mc.slide_step_mm;
  const double cm = cost(f.delta - h, f.sign);
  const double cp = cost(f.delta + h, f.sign);
  const double curv = (cm + cp - 2 * f.cost) / (h * h);  // d2C/dd2; C ~ chi2 * correlation
  const double width = f.hi - f.lo;
  f.axial_var = width > mc.axial_observable_mm || !(curv > 0) ? width * width / 12.0 + h * h
                                                               : std::max(2.0 * mc.correlation_px / curv, 0.01);
}

Eigen::Matrix<double, 5, 5> world_covariance(const TypeFit& f, double lever_mm) {
  // Position of the model centre = axis point + shift + lever * tilt + slide * a.
  Eigen::Vector3d e1, e2;
  axis_tangent_basis(f.cyl.axis, e1, e2);
  Eigen::Matrix<double, 5, 5> J = Eigen::Matrix<double, 5, 5>::Zero();  // (pos 3, axis 2) <- (tilt 2, shift 2, slide)
  J.block<3, 1>(0, 0) = lever_mm * e1;
  J.block<3, 1>(0, 1) = lever_mm * e2;
  J.block<3, 1>(0, 2) = e1;
  J.block<3, 1>(0, 3) = e2;
  J.block<3, 1>(0, 4) = f.cyl.axis;
  J(3, 0) = 1.0;
  J(4, 1) = 1.0;
  Eigen::Matrix<double, 5, 5> S = Eigen::Matrix<double, 5, 5>::Zero();
  S.block<4, 4>(0, 0) = f.cov4;
  S(4, 4) = f.axial_var;
  // The axis components are reported in the tangent basis of the reported (nose) axis, which
  // for sign -1 differs from the fit axis's basis (e1 flips; e2 too when the axis is vertical).
  // The nose moves by sign times the fit axis's tilt: without that factor the position-axis
  // covariance had the wrong sign for sign -1 (upright noses, paper condition 6: the centre
  // below the tip moves against the tilt, correlation -0.95, reported +0.95).
  Eigen::Vector3d n1, n2;
  axis_tangent_basis(f.sign * f.cyl.axis, n1, n2);
  Eigen::Matrix<double, 5, 5> T = Eigen::Matrix<double, 5, 5>::Identity();
  T(3, 3) = f.sign * n1.dot(e1);
  T(3, 4) = f.sign * n1.dot(e2);
  T(4, 3) = f.sign * n2.dot(e1);
  T(4, 4) = f.sign * n2.dot(e2);
  Eigen::Matrix<double, 5, 5> out = T * J * S * J.transpose() * T.transpose();
  return 0.5 * (out + out.transpose());
}

// Model error the fit's own statistics do not see (profile mismatch of corroded shells, soil
// contact, correlated range noise): a floor on every position and axis variance. Measured on
// the paper preset (issue 6 notes): errors of 0.1-1.5 mm and 0.1-0.7 deg where the fit itself
// claims 0.05-0.4 mm. With the type-mixture covariance (the gross misses now carry their own
// width) 0.7 mm / 1 deg puts 97 % / 95 % of random scenes 0-39 inside the 95 % ellipsoid
// (position / position + axis); 1.5 mm gave 98 % / 97 %, 0.7 mm / 0.5 deg 97 % / 90 %.
// Since the type posterior is scaled by the line-of-sight RMS (more undecided types, wider
// mixtures), over random scenes 0-199 (bench/calibration.py 200): 0.7 mm 98.9 % / 97.9 %,
// 0.5 mm 98.1 % / 97.0 %, 0.3 mm 96.2 % / 96.4 %, 0.15 mm 93.5 % / 95.6 % (all but 0.3 mm
// measured with a Vuong-test floor on the posterior since removed; at 0.3 mm it moved the
// position figure by 0.2 points). The position + axis figures above were measured while the
// position-axis covariance had the wrong sign for fits with sign -1 (world_covariance) and the
// NEES signed the axis error against the position's; with both corrected, 0.3 mm / 1 deg gives
// 96.2 % / 97.9 % (the axis floor was not tuned again).
void add_model_floor(Eigen::Matrix<double, 5, 5>& C, const MatchConfig& mc) {
  const double p2 = mc.model_floor_mm * mc.model_floor_mm;
  const double a = mc.model_floor_deg * M_PI / 180.0;
  for (int k = 0; k < 3; ++k) C(k, k) += p2;
  for (int k = 3; k < 5; ++k) C(k, k) += a * a;
}

}  // namespace

int detail::identify_reference_flags() { return g_reference; }

void detail::set_identify_reference(int flags) {
  g_reference = flags;
  detail::set_cylinder_fit_reference(flags & 16 ? 1 : 0);
}

void axis_tangent_basis(const Eigen::Vector3d& u, Eigen::Vector3d& e1, Eigen::Vector3d& e2) {
  e1 = Eigen::Vector3d::UnitZ().cross(u);
  if (e1.norm() < 1e-6) e1 = Eigen::Vector3d::UnitX();
  e1.normalize();
  e2 = u.cross(e1);
}

namespace detail {

bool compact_labels(const cv::Mat& labels, cv::Mat& compact, std::vector<int>& ids) {
  double lo = 0, hi = 0;
  cv::minMaxLoc(labels, &lo, &hi);
  if (lo < 0) throw InvalidInput("labels must be >= 0");
  if (hi <= static_cast<double>(labels.total())) return false;
  std::vector<int> all(labels.begin<int>(), labels.end<int>());
  std::sort(all.begin(), all.end());
  all.erase(std::unique(all.begin(), all.end()), all.end());
  ids.clear();
  for (int l : all)
    if (l > 0) ids.push_back(l);
  compact = cv::Mat(labels.size(), CV_32S);
  for (int v = 0; v < labels.rows; ++v)
    for (int u = 0; u < labels.cols; ++u) {
      const int l = labels.at<int>(v, u);
      compact.at<int>(v, u) = l == 0 ? 0 : static_cast<int>(std::lower_bound(ids.begin(), ids.end(), l) - ids.begin()) + 1;
    }
  return true;
}

void restore_label_ids(IdentifyResult& r, const std::vector<int>& ids, const cv::Mat&) {
  // Compact k <= K is ids[k - 1]; a label above K (a part relabelled by identify_segments) goes
  // above the largest original id.
  const int K = static_cast<int>(ids.size());
  // Ids for labels above K: above the largest original id while they fit in int32, else the
  // smallest unused ones.
  int max_k = K;
  for (const auto& d : r.detections) max_k = std::max(max_k, d.segment_label);
  if (!r.labels.empty()) {
    double hi = 0;
    cv::minMaxLoc(r.labels, nullptr, &hi);
    max_k = std::max(max_k, static_cast<int>(hi));
  }
  std::vector<int> extra;
  for (int64_t c = int64_t(ids.back()) + 1; c <= INT32_MAX && static_cast<int>(extra.size()) < max_k - K; ++c)
    extra.push_back(static_cast<int>(c));
  for (int c = 1; static_cast<int>(extra.size()) < max_k - K; ++c)
    if (!std::binary_search(ids.begin(), ids.end(), c)) extra.push_back(c);
  auto back = [&](int k) { return k <= 0 ? k : k <= K ? ids[k - 1] : extra[k - K - 1]; };
  for (auto& d : r.detections) d.segment_label = back(d.segment_label);
  for (auto& n : r.notes) {
    const std::string head = "segment ";
    const size_t at = n.rfind("unexplained part: ", 0) == 0 ? 18 : 0;
    if (n.compare(at, head.size(), head) != 0) continue;
    const size_t colon = n.find(':', at + head.size());
    if (colon == std::string::npos) continue;
    const int k = std::atoi(n.substr(at + head.size(), colon - at - head.size()).c_str());
    n = n.substr(0, at) + head + std::to_string(back(k)) + n.substr(colon);
  }
  if (!r.labels.empty()) {
    cv::Mat out(r.labels.size(), CV_32S);
    for (int v = 0; v < out.rows; ++v)
      for (int u = 0; u < out.cols; ++u) out.at<int>(v, u) = back(r.labels.at<int>(v, u));
    r.labels = out;
  }
}

}  // namespace detail

IdentifyResult fit_segments(const cv::Mat& depth, const Camera& cam, const std::vector<BodyOfRevolution>& catalog,
                            const Config& config, const cv::Mat& labels, std::vector<PartialFit>* partial) {
  const auto t0 = Clock::now();
  config.validate();
  cam.validate();
  validate_depth(depth);
  validate_catalog(catalog);
  if (depth.cols != cam.width || depth.rows != cam.height) {
    std::ostringstream s;
    s << "depth is " << depth.cols << "x" << depth.rows << " but the camera is " << cam.width << "x" << cam.height;
    throw InvalidInput(s.str());
  }
  if (labels.size() != depth.size() || labels.type() != CV_32SC1)
    throw InvalidInput("labels must be int32 and of the depth image's size");
  const MatchConfig& mc = config.match;
  g_timers = FitTimers();
  IdentifyResult out;
  out.labels = labels;
  // Gather each segment's points and its window's other points (world frame).
  {
    cv::Mat compact;
    std::vector<int> ids;
    if (detail::compact_labels(labels, compact, ids)) {
      const size_t n_partial = partial ? partial->size() : 0;
      IdentifyResult r = fit_segments(depth, cam, catalog, config, compact, partial);
      detail::restore_label_ids(r, ids, labels);
      if (partial)
        for (size_t i = n_partial; i < partial->size(); ++i) {
          Detection& d = (*partial)[i].detection;
          d.segment_label = ids[d.segment_label - 1];
          IdentifyResult tmp;
          tmp.notes.push_back((*partial)[i].note);
          detail::restore_label_ids(tmp, ids, labels);
          (*partial)[i].note = tmp.notes[0];
        }
      return r;
    }
  }
  int max_label = 0;
  for (int v = 0; v < labels.rows; ++v)
    for (int u = 0; u < labels.cols; ++u) max_label = std::max(max_label, labels.at<int>(v, u));
  std::vector<cv::Rect> box(max_label + 1, cv::Rect());
  std::vector<int> count(max_label + 1, 0);
  std::vector<char> present(max_label + 1, 0);
  for (int v = 0; v < labels.rows; ++v)
    for (int u = 0; u < labels.cols; ++u) {
      const int l = labels.at<int>(v, u);
      if (l < 0) throw InvalidInput("labels must be >= 0");
      if (l == 0) continue;
      present[l] = 1;
      if (std::isnan(depth.at<float>(v, u))) continue;
      box[l] = count[l] ? (box[l] | cv::Rect(u, v, 1, 1)) : cv::Rect(u, v, 1, 1);
      ++count[l];
    }
  out.stage_ms["backproject"] = 0.0;
  double t_fit = 0.0;
  // An empty result says why (issue 6: "empty results with reasons").
  if (max_label == 0) {
    bool any_depth = false;
    for (int v = 0; v < depth.rows && !any_depth; ++v)
      for (int u = 0; u < depth.cols && !any_depth; ++u) any_depth = !std::isnan(depth.at<float>(v, u));
    out.notes.push_back(any_depth ? "no segment: every label is 0 (segmentation found no object, or the labels given hold none)"
                                  : "no segment: the depth image has no valid pixel (all NaN)");
  }
  for (int l = 1; l <= max_label; ++l) {
    if (count[l] == 0) {
      if (present[l]) out.notes.push_back("segment " + std::to_string(l) + ": none of its pixels has depth");
      continue;
    }
    if (count[l] < mc.min_segment_px) {
      out.notes.push_back("segment " + std::to_string(l) + ": " + std::to_string(count[l]) +
                          " px, below match.min_segment_px");
      continue;
    }
    const auto tb = Clock::now();
    SegmentData sd;
    sd.label = l;
    const cv::Rect win = (box[l] + cv::Size(2 * mc.window_margin_px, 2 * mc.window_margin_px)) -
                         cv::Point(mc.window_margin_px, mc.window_margin_px);
    const cv::Rect wclip = win & cv::Rect(0, 0, depth.cols, depth.rows);
    sd.touches_border = box[l].x == 0 || box[l].y == 0 || box[l].br().x == depth.cols || box[l].br().y == depth.rows;
    // The window's world points on its pixel grid (NaN = invalid), then the segment's surface
    // normals from central differences over +-k px within the segment (for the line-complex start).
    const int W = wclip.width, H = wclip.height;
    std::vector<Eigen::Vector3d> grid(size_t(W) * H, Eigen::Vector3d::Constant(NAN));
    std::vector<char> mine(size_t(W) * H, 0);  // the pixel is the segment's, with depth
    std::vector<double> soil_z;  // world z of the window's unlabelled points (the protrusion's reference)
    for (int v = wclip.y; v < wclip.br().y; ++v)
      for (int u = wclip.x; u < wclip.br().x; ++u) {
        const float z = depth.at<float>(v, u);
        if (std::isnan(z)) continue;
        const Eigen::Vector3d X = cam.camera_to_world(cam.backproject(u, v, z));
        const size_t gi = size_t(v - wclip.y) * W + (u - wclip.x);
        grid[gi] = X;
        const int lv = labels.at<int>(v, u);
        (lv == l ? sd.seg : sd.around).push_back(X);
        if (lv == l) {
          sd.seg_u.push_back(u);
          sd.seg_v.push_back(v);
        }
        if (lv == 0) soil_z.push_back(X.z());
        mine[gi] = lv == l && !std::isnan(X.x());
      }
    const Eigen::Vector3d C = cam.center_world();
    const int k = mc.normal_half_window_px;
    auto at = [&](int u, int v) -> const Eigen::Vector3d* {
      if (u < wclip.x || v < wclip.y || u >= wclip.br().x || v >= wclip.br().y) return nullptr;
      const size_t gi = size_t(v - wclip.y) * W + (u - wclip.x);
      return mine[gi] ? &grid[gi] : nullptr;
    };
    sd.normal.reserve(sd.seg.size());
    sd.normal_wide.reserve(sd.seg.size());
    auto normal_at = [&](int u, int v, int k) {
      const Eigen::Vector3d *xl = at(u - k, v), *xr = at(u + k, v), *xu = at(u, v - k), *xd = at(u, v + k);
      Eigen::Vector3d n = Eigen::Vector3d::Zero();
      if (xl && xr && xu && xd) {
        n = (*xr - *xl).cross(*xd - *xu);
        const double nn = n.norm();
        n = nn > 0 ? Eigen::Vector3d(n / nn) : Eigen::Vector3d::Zero();
        const Eigen::Vector3d& X = grid[size_t(v - wclip.y) * W + (u - wclip.x)];
        if (n.dot(C - X) < 0) n = -n;
      }
      return n;
    };
    for (int v = wclip.y; v < wclip.br().y; ++v)
      for (int u = wclip.x; u < wclip.br().x; ++u) {
        if (labels.at<int>(v, u) != l || std::isnan(depth.at<float>(v, u))) continue;
        sd.normal.push_back(normal_at(u, v, k));
        sd.normal_wide.push_back(normal_at(u, v, 3 * k));
      }
    make_subsamples(sd, mc.refine_free_space ? kFineWindowPointsFreeSpace : kFinePoints);
    sd.eye = C;
    set_rays(sd);
    out.stage_ms["backproject"] += ms_since(tb);
    // A shell stands out of its surroundings (soil bumps under range noise would be fitted by
    // a deeply buried shell otherwise); checked before any fit, it also saves their cost: 95th percentile height of the segment above the
    // median height of the window's unlabelled points (world z up): another object beside or
    // under it (a stack) is no part of its surroundings; all other points when too few are left.
    double protrusion = 0.0, soil_ref_z = 0.0;
    if (!sd.around.empty()) {
      std::vector<double> zs, za;
      for (const auto& x : sd.seg) zs.push_back(x.z());
      if (soil_z.size() >= 30) za = std::move(soil_z);
      else
        for (const auto& x : sd.around) za.push_back(x.z());
      std::nth_element(zs.begin(), zs.begin() + (zs.size() * 95) / 100, zs.end());
      std::nth_element(za.begin(), za.begin() + za.size() / 2, za.end());
      soil_ref_z = za[za.size() / 2];
      protrusion = zs[(zs.size() * 95) / 100] - soil_ref_z;
    }
    // A partly buried shell may stand less: it passes from min_elongated_protrusion_mm when its
    // points are elongated in the horizontal plane (a strip; clods and bumps are round).
    bool low_ok = false;
    if (protrusion < mc.min_protrusion_mm && mc.min_elongated_protrusion_mm > 0 &&
        protrusion >= mc.min_elongated_protrusion_mm && !sd.seg.empty()) {
      // The shape of its upper half (a range sensor's blur widens the foot of a segment).
      const double z_half = soil_ref_z + 0.5 * protrusion;
      PlanarMoments mom;
      for (const auto& x : sd.seg)
        if (x.z() >= z_half) mom.add(x.x(), x.y());
      low_ok = mom.elongated(kElongatedMinLengthMm);
    }
    if (protrusion < mc.min_protrusion_mm && !low_ok) {
      std::ostringstream s;
      s.precision(3);
      s << "segment " << l << ": stands only " << protrusion << " mm out of its surroundings (< match.min_protrusion_mm)";
      out.notes.push_back(s.str());
      continue;
    }
    // A low strip's ends and nose lie in the soil's noise: what places its slide and nose is the
    // window's free space (a body slid or flipped stands out of the observed soil beyond the strip's
    // low end), and the slide must count the window finely (kFineWindowPointsFreeSpace's reason).
    // Paper condition 9, 75 mm, seed 1: the stack's lower shell (8.7 mm proud, noise-free) was
    // fitted nose-flipped and 66 mm off on the 1,200-point sample, 2.0 mm off on 4,800.
    if (low_ok && !mc.refine_free_space)
      subsample(sd.around, kFineWindowPointsFreeSpace, sd.fine.around, sd.fine.around_scale);
    const auto tf = Clock::now();
    std::vector<TypeFit> fits;
    if (config.axis.method == "paper") {
      for (const auto& m : catalog) fits.push_back(fit_type_paper(m, sd, mc, config.axis, cam));
    } else {
      // Every type screened, then refined where it can matter (types_to_finish); should no
      // refined type come out usable, the others are refined too.
      SharedCylinder shared;
      std::vector<Profile> profiles;
      std::vector<TypeScreen> screens;
      profiles.reserve(catalog.size());
      for (const auto& m : catalog) {
        profiles.emplace_back(m);
        screens.push_back(screen_type(m, profiles.back(), sd, mc, cam, shared));
      }
      std::vector<char> finish = types_to_finish(screens, profiles, sd, mc);
      fits.resize(catalog.size());
      bool any_ok = false;
      for (size_t k = 0; k < catalog.size(); ++k)
        if (finish[k]) {
          fits[k] = finish_type(profiles[k], sd, mc, screens[k]);
          any_ok = any_ok || fits[k].ok;
        }
      for (size_t k = 0; k < catalog.size(); ++k)
        if (!finish[k])
          fits[k] = any_ok ? screened_fit(profiles[k], sd, mc, screens[k]) : finish_type(profiles[k], sd, mc, screens[k]);
      cross_type_starts(profiles, sd, mc, finish, fits);
    }
    t_fit += ms_since(tf);
    const int best = best_fit(fits);
    if (best < 0) {
      out.notes.push_back("segment " + std::to_string(l) + ": no catalog type fits (" + fits[0].why + ")");
      continue;
    }
    const TypeFit& f = fits[best];
    const BodyOfRevolution& m = catalog[best];
    // Not every segment is a shell (soil clods, stones, roots): the best type must also explain
    // most of the segment's points within the noise band, or the segment is reported only.
    const double explained = double(f.cyl.inliers.size()) / double(sd.seg.size());
    // (The paper's method had no such test; it is not applied to it, so its errors are measured.)
    std::string partial_note;  // set: a fit that explains only part of its segment (a stack?)
    if (config.axis.method != "paper" && explained < mc.min_explained) {
      std::ostringstream s;
      s.precision(2);
      s << "segment " << l << ": not a catalog object (best type " << m.name << " explains " << explained * 100
        << " % of its points)";
      if (!partial || explained < 0.5 * mc.min_explained) {
        out.notes.push_back(s.str());
        continue;
      }
      partial_note = s.str();
    }
    // The points the body explains must themselves stand out of the surroundings: a segment can
    // pass the protrusion test on a part that its fit leaves unexplained. Random seed 24 image 30
    // (depth): a pit wall rising at the bottom border (24.5 mm) joined to a strip of level soil
    // along a shell; the fit, a 75 mm shell buried to its top, explained the strip (4 mm) and was
    // reported. The explained part of every right detection of the paper preset and random seeds
    // 23 and 24 stands at least 0.97 of its segment's protrusion. (Not for a partial fit: one shell
    // of a stack explains its own part of the segment.)
    if (config.axis.method != "paper" && partial_note.empty() && !sd.around.empty() && !f.cyl.inliers.empty()) {
      std::vector<double> zi;
      zi.reserve(f.cyl.inliers.size());
      for (int i : f.cyl.inliers) zi.push_back(sd.seg[i].z());
      const size_t q = (zi.size() * 95) / 100;
      std::nth_element(zi.begin(), zi.begin() + q, zi.end());
      const double explained_protrusion = zi[q] - soil_ref_z;
      constexpr double kExplainedProtrusionFraction = 0.5;
      if (explained_protrusion < kExplainedProtrusionFraction * protrusion && explained_protrusion < mc.min_protrusion_mm) {
        std::ostringstream s;
        s.precision(3);
        s << "segment " << l << ": stands " << protrusion << " mm out of its surroundings, but the points its best type ("
          << m.name << ") explains only " << explained_protrusion << " mm; not reported";
        out.notes.push_back(s.str());
        continue;
      }
    }
    // Type posterior. Costs are sums of squared residuals in units of match.noise_mm over
    // correlated pixels: one independent chi-square unit is correlation_px pixels, and the
    // residuals' own scale (the best fit's RMS) replaces the nominal noise, or a noisier sensor
    // than configured would make every type decision look certain.
    // (Along the line of sight, the unit the costs are in; radial where it is not known. The
    // radial RMS is smaller wherever the view is oblique to the surface, most on a nose seen
    // end-on, and made those type decisions look certain: random seed 103, 0.99 -> 0.86.)
    const double sigma =
        std::clamp(f.ray_rms_mm > 0.0 ? f.ray_rms_mm : f.cyl.rms_mm, 0.5 * mc.noise_mm, 3.0 * mc.noise_mm);
    const double chi2_per_cost = (mc.noise_mm * mc.noise_mm) / (sigma * sigma) / mc.correlation_px;
    std::vector<double> w(fits.size(), 0.0);
    double wsum = 0.0;
    for (size_t k = 0; k < fits.size(); ++k) {
      w[k] = fits[k].ok ? std::exp(-0.5 * (fits[k].cost - f.cost) * chi2_per_cost) : 0.0;
      wsum += w[k];
    }
    Detection d;
    d.obj_id = m.id;
    d.name = m.name;
    d.type_confidence = w[best] / wsum;
    for (size_t k = 0; k < fits.size(); ++k)
      if (static_cast<int>(k) != best && w[k] / wsum >= d.runner_up_confidence && fits[k].ok) {
        d.runner_up_confidence = w[k] / wsum;
        d.runner_up_obj_id = catalog[k].id;
      }
    const Eigen::Vector3d a = f.cyl.axis;
    const Eigen::Vector3d nose = f.sign * a;
    auto centre_of = [&](double delta, int sign) {
      return Eigen::Vector3d(f.cyl.point + delta * a + 0.5 * m.length_mm() * sign * a);
    };
    const Eigen::Vector3d base = f.cyl.point + f.delta * a;
    const Pose m2w = Pose::from_axis(base, nose);
    d.pose_m2c = Pose{cam.R_w2c * m2w.R, cam.R_w2c * m2w.t + cam.t_w2c};
    d.position_mm = centre_of(f.delta, f.sign);
    d.axis = nose;
    d.rms_mm = f.cyl.rms_mm;
    d.segment_label = l;
    d.pixels = count[l];
    // Covariance: the mixture over the catalog types weighted by their posterior, and over the
    // nose directions each type's fit leaves open (as its candidates below), about the reported
    // (best) pose. A runner-up type places the centre elsewhere along the axis (the types differ
    // in length), and so does the other nose direction (the body then extends the other way from
    // the end in view: random seed 74, 69 mm), so an undecided type or nose widens the ellipsoid
    // along the axis instead of leaving a confident wrong position.
    d.covariance.setZero();
    Eigen::Vector3d n1, n2;
    axis_tangent_basis(nose, n1, n2);
    for (size_t k = 0; k < fits.size(); ++k) {
      if (w[k] <= 0.0) continue;
      const TypeFit& g = fits[k];
      const double half = 0.5 * catalog[k].length_mm();
      const Eigen::Vector3d gnose = g.sign * g.cyl.axis;
      const Eigen::Vector3d gpos = g.cyl.point + g.delta * g.cyl.axis + half * gnose;
      Eigen::Matrix<double, 5, 5> Ck = world_covariance(g, (gpos - g.cyl.point).dot(g.cyl.axis));
      add_model_floor(Ck, mc);
      const Eigen::Vector3d t = gnose.dot(nose) >= 0 ? gnose : Eigen::Vector3d(-gnose);
      auto about_reported = [&](const Eigen::Vector3d& centre) {
        Eigen::Matrix<double, 5, 1> dv;
        dv << centre - d.position_mm, t.dot(n1), t.dot(n2);
        return Eigen::Matrix<double, 5, 5>(Ck + dv * dv.transpose());
      };
      const double p_other = other_nose_weight(g, chi2_per_cost);
      d.covariance += (w[k] / wsum) * (1.0 - p_other) * about_reported(gpos);
      if (p_other > 0.0)
        d.covariance += (w[k] / wsum) * p_other *
                        about_reported(g.cyl.point + g.other_sign_delta * g.cyl.axis - half * gnose);
    }
    // Observability of the slide and of the nose direction, and the candidates they imply.
    d.axial_min_mm = f.sign * (f.lo - f.delta);
    d.axial_max_mm = f.sign * (f.hi - f.delta);
    if (d.axial_min_mm > d.axial_max_mm) std::swap(d.axial_min_mm, d.axial_max_mm);
    d.observable.axial = (f.hi - f.lo) <= mc.axial_observable_mm;
    if (d.observable.axial) d.axial_min_mm = d.axial_max_mm = 0.0;
    d.observable.nose_sign = (f.other_sign_cost - f.cost) * chi2_per_cost > 4.0;
    // The candidates of every type the data leave possible (posterior >= match.type_candidate_min),
    // each with the slide and nose alternatives its own fit leaves open, weighted by the type's
    // posterior: the metal finder settles the type where the camera cannot (a nose seen alone,
    // a low strip), as it settles the slide and the nose.
    auto add_type_candidates = [&](size_t k, double w_type) {
      const TypeFit& g = fits[k];
      const BodyOfRevolution& mk = catalog[k];
      const Eigen::Vector3d ga = g.cyl.axis;
      auto push = [&](const Eigen::Vector3d& centre, int sign, double weight) {
        PoseCandidate c;
        c.position_mm = centre;
        c.axis = sign * ga;
        c.weight = w_type * weight;
        c.obj_id = mk.id;
        d.candidates.push_back(c);
      };
      // The model centre with the base at `delta` along the axis and the nose towards `sign`.
      auto centre_at = [&](double delta, int sign) {
        return Eigen::Vector3d(g.cyl.point + delta * ga + 0.5 * mk.length_mm() * sign * ga);
      };
      if (low_ok) {
        // Barely proud (see below): both ends and the middle of the body's length each way, for
        // both nose directions. The centres are those of the fitted nose direction; the other
        // direction flips the axis.
        const double half = 0.5 * mk.length_mm();
        const double lo = std::min(g.lo - g.delta, -half), hi = std::max(g.hi - g.delta, half);
        const Eigen::Vector3d centre = centre_at(g.delta, g.sign);
        for (int sign : {g.sign, -g.sign})
          for (double rel : {lo, 0.5 * (lo + hi), hi}) push(centre + rel * ga, sign, 1.0 / 6.0);
        return;
      }
      auto add = [&](double delta, int sign, double weight) { push(centre_at(delta, sign), sign, weight); };
      const double p_other = other_nose_weight(g, chi2_per_cost);
      const bool nose_obs = p_other == 0.0;
      const double p_this = 1.0 - p_other;
      if ((g.hi - g.lo) <= mc.axial_observable_mm) {
        add(g.delta, g.sign, p_this);
      } else {
        add(g.lo, g.sign, p_this / 3.0);
        add(0.5 * (g.lo + g.hi), g.sign, p_this / 3.0);
        add(g.hi, g.sign, p_this / 3.0);
      }
      if (!nose_obs) add(g.other_sign_delta, -g.sign, p_other);
    };
    d.score = d.type_confidence * std::exp(-f.cost / std::max<double>(1.0, 9.0 * sd.seg.size()));
    if (!(d.position_mm.allFinite() && d.axis.allFinite() && d.covariance.allFinite())) {
      out.notes.push_back("segment " + std::to_string(l) + ": fit produced non-finite values; not reported");
      continue;
    }
    if (low_ok) {
      // Barely proud of the soil (a strip about a centimetre high): its radius and axis line
      // rest on the strip, but its ends and nose are in the soil's noise. Neither the slide nor
      // the nose direction is claimed: the admissible slide is the body's length each way,
      // with candidates at both ends and the middle for both nose directions, for the metal
      // finder to settle.
      std::ostringstream s;
      s.precision(3);
      s << "segment " << l << ": stands only " << protrusion
        << " mm out of its surroundings; shell-shaped, fitted with slide and nose direction not observable";
      out.notes.push_back(s.str());
      const double half = 0.5 * m.length_mm();
      d.observable.axial = false;
      d.observable.nose_sign = false;
      d.axial_min_mm = std::min(d.axial_min_mm, -half);
      d.axial_max_mm = std::max(d.axial_max_mm, half);
      const double w = d.axial_max_mm - d.axial_min_mm;
      d.covariance.topLeftCorner<3, 3>() += d.axis * d.axis.transpose() * (w * w / 12.0);
      // Nor is the type settled by a strip this low (measured: a 75 mm shell on the stereo path
      // typed 90 mm at 0.96): the confidence is capped, the runner-up keeps the rest.
      constexpr double kLowTypeCap = 0.7;
      if (d.runner_up_obj_id != 0 && d.type_confidence > kLowTypeCap) {
        d.score *= kLowTypeCap / d.type_confidence;
        d.type_confidence = kLowTypeCap;
        d.runner_up_confidence = std::max(d.runner_up_confidence, 1.0 - kLowTypeCap);
      }
    }
    {
      // Type weights: the posterior (capped above for a low strip), the runner-up types keep the
      // rest in proportion; types below match.type_candidate_min are left out.
      std::vector<double> wt(fits.size(), 0.0);
      double rest = 0.0;
      for (size_t k = 0; k < fits.size(); ++k)
        if (static_cast<int>(k) != best && fits[k].ok) rest += w[k] / wsum;
      double total = 0.0;
      for (size_t k = 0; k < fits.size(); ++k) {
        const TypeFit& g = fits[k];
        if (!g.ok || (static_cast<int>(k) != best &&
                      !(g.cyl.point.allFinite() && g.cyl.axis.allFinite() && std::isfinite(g.delta) &&
                        std::isfinite(g.lo) && std::isfinite(g.hi) && std::isfinite(g.other_sign_delta))))
          continue;
        wt[k] = static_cast<int>(k) == best ? d.type_confidence
                                            : (rest > 0 ? (w[k] / wsum) / rest * (1.0 - d.type_confidence) : 0.0);
        if (static_cast<int>(k) != best && (wt[k] < mc.type_candidate_min || wt[k] <= 0.0)) wt[k] = 0.0;
        total += wt[k];
      }
      add_type_candidates(static_cast<size_t>(best), wt[best] / total);
      for (size_t k = 0; k < fits.size(); ++k)
        if (static_cast<int>(k) != best && wt[k] > 0.0) add_type_candidates(k, wt[k] / total);
    }
    if (!partial_note.empty()) {
      partial->push_back({std::move(d), partial_note});
      continue;
    }
    if (sd.touches_border) out.notes.push_back("segment " + std::to_string(l) + ": touches the image border");
    out.detections.push_back(std::move(d));
  }
  out.stage_ms["fit_and_match"] = t_fit;
  out.stage_ms["fit_cylinder"] = g_timers.cylinder;  // parts of fit_and_match
  out.stage_ms["slide"] = g_timers.slide;
  out.stage_ms["refine"] = g_timers.refine;
  out.stage_ms["total"] = ms_since(t0);
  return out;
}

IdentifyResult identify(const cv::Mat& depth_in, const Camera& camera, const std::vector<BodyOfRevolution>& catalog,
                        const Config& config, const Roi& roi) {
  config.validate();
  validate_depth(depth_in);
  const cv::Mat depth = roi.kind == Roi::Kind::None ? depth_in : apply_roi(depth_in, roi);
  const auto t0 = Clock::now();
  const cv::Mat labels = segment(depth, config.segment, Roi(), camera.fx());  // soil_window_mm at the soil's depth
  const double t_seg = ms_since(t0);
  IdentifyResult r = identify_segments(depth, camera, catalog, config, labels);
  r.stage_ms["segment"] = t_seg;
  r.stage_ms["total"] += t_seg;
  return r;
}

}  // namespace excavision
