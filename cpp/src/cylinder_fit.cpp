#include "excavision/cylinder_fit.hpp"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <random>

#include <Eigen/Eigenvalues>
#include <unsupported/Eigen/NonLinearOptimization>

#include "excavision/errors.hpp"
#include "excavision/small_lm.hpp"

namespace excavision {
namespace {

thread_local int g_cylinder_reference = 0;  // detail::set_cylinder_fit_reference

// Unit directions on a hemisphere (z >= 0, the sign of an axis is irrelevant): a Fibonacci
// lattice, nearly uniform for any count.
std::vector<Eigen::Vector3d> hemisphere(int n) {
  std::vector<Eigen::Vector3d> d;
  const double golden = M_PI * (3.0 - std::sqrt(5.0));
  for (int i = 0; i < n; ++i) {
    const double z = (i + 0.5) / n;
    const double r = std::sqrt(1.0 - z * z);
    d.emplace_back(r * std::cos(golden * i), r * std::sin(golden * i), z);
  }
  return d;
}

void plane_basis(const Eigen::Vector3d& a, Eigen::Vector3d& e1, Eigen::Vector3d& e2) {
  e1 = (std::abs(a.x()) < 0.9 ? Eigen::Vector3d::UnitX() : Eigen::Vector3d::UnitY()).cross(a).normalized();
  e2 = a.cross(e1);
}

struct Circle {
  Eigen::Vector2d c;
  double r;
};

// Circle through three points (free radius); false when nearly collinear.
bool circle3(const Eigen::Vector2d& a, const Eigen::Vector2d& b, const Eigen::Vector2d& c, Circle& out) {
  const double d = 2.0 * (a.x() * (b.y() - c.y()) + b.x() * (c.y() - a.y()) + c.x() * (a.y() - b.y()));
  if (std::abs(d) < 1e-12) return false;
  const double a2 = a.squaredNorm(), b2 = b.squaredNorm(), c2 = c.squaredNorm();
  out.c = {(a2 * (b.y() - c.y()) + b2 * (c.y() - a.y()) + c2 * (a.y() - b.y())) / d,
           (a2 * (c.x() - b.x()) + b2 * (a.x() - c.x()) + c2 * (b.x() - a.x())) / d};
  out.r = (a - out.c).norm();
  return std::isfinite(out.r);
}

// The two centres of circles of radius r through a and b; false when |ab| > 2r.
int circle2(const Eigen::Vector2d& a, const Eigen::Vector2d& b, double r, Eigen::Vector2d out[2]) {
  const Eigen::Vector2d m = 0.5 * (a + b), ab = b - a;
  const double half = 0.5 * ab.norm();
  if (half < 1e-9 || half > r) return 0;
  const double h = std::sqrt(r * r - half * half);
  const Eigen::Vector2d n(-ab.y() / ab.norm(), ab.x() / ab.norm());
  out[0] = m + h * n;
  out[1] = m - h * n;
  return 2;
}

struct Hypothesis {
  Eigen::Vector3d axis, point;
  double radius = 0.0;
  int inliers = -1;
  double cost = INFINITY;
};

// Best circle in the plane perpendicular to `a` for the sampled points: RANSAC on 2 (known r) or
// 3 (free r) points, scored by a truncated quadratic (MSAC) so that ties between equal inlier
// counts go to the tighter circle.
Hypothesis best_circle(const std::vector<Eigen::Vector3d>& P, int n, int iterations, const Eigen::Vector3d& a,
                       const CylinderFitOptions& o, double band, std::mt19937_64& rng) {
  Eigen::Vector3d e1, e2;
  plane_basis(a, e1, e2);
  n = std::min<int>(n, static_cast<int>(P.size()));
  std::vector<Eigen::Vector2d> q(n);
  Eigen::ArrayXd qx(n), qy(n);  // the same coordinates as arrays: the scoring runs on SIMD packets
  for (int i = 0; i < n; ++i) {
    q[i] = {P[i].dot(e1), P[i].dot(e2)};
    qx[i] = q[i].x();
    qy[i] = q[i].y();
  }
  std::uniform_int_distribution<int> pick(0, n - 1);
  Hypothesis best;
  best.axis = a;
  const double band2 = band * band;
  auto score = [&](const Eigen::Vector2d& c, double r) {
    const double inv2r = 0.5 / r, r2 = r * r;
    // d - r = (d^2 - r^2) / (d + r) ~ (d^2 - r^2) / 2r inside the band: no square root.
    const auto e2v = ((((qx - c.x()).square() + (qy - c.y()).square()) - r2) * inv2r).square();
    const double cost = e2v.min(band2).sum();  // truncated quadratic
    if (cost < best.cost) {
      best.cost = cost;
      best.inliers = static_cast<int>((e2v < band2).count());
      best.radius = r;
      best.point = c.x() * e1 + c.y() * e2;
    }
  };
  for (int it = 0; it < iterations; ++it) {
    const int i = pick(rng), j = pick(rng);
    if (i == j) continue;
    if (o.radius_mm > 0.0) {
      Eigen::Vector2d c[2];
      const int m = circle2(q[i], q[j], o.radius_mm, c);
      for (int k = 0; k < m; ++k) score(c[k], o.radius_mm);
    } else {
      const int k = pick(rng);
      Circle c;
      if (k == i || k == j || !circle3(q[i], q[j], q[k], c)) continue;
      if (c.r < o.min_radius_mm || c.r > o.max_radius_mm) continue;
      score(c.c, c.r);
    }
  }
  return best;
}

// Residuals |(x - p) x a| - r for the LM refinement; parameters: axis tilt (2) in the basis of
// the start axis, axis-point shift (2) in the plane, and the radius when free.
struct Functor {
  using Scalar = double;
  using InputType = Eigen::VectorXd;
  using ValueType = Eigen::VectorXd;
  using JacobianType = Eigen::MatrixXd;
  enum { InputsAtCompileTime = Eigen::Dynamic, ValuesAtCompileTime = Eigen::Dynamic };
  const std::vector<Eigen::Vector3d>* X;
  const std::vector<double>* w;
  Eigen::Vector3d a0, p0, e1, e2;
  double r_known;
  int n_in, n_out;
  int inputs() const { return n_in; }
  int values() const { return n_out; }
  void unpack(const Eigen::VectorXd& x, Eigen::Vector3d& a, Eigen::Vector3d& p, double& r) const {
    a = (a0 + x[0] * e1 + x[1] * e2).normalized();
    p = p0 + x[2] * e1 + x[3] * e2;
    r = r_known > 0.0 ? r_known : x[4];
  }
  int operator()(const Eigen::VectorXd& x, Eigen::VectorXd& f) const {
    Eigen::Vector3d a, p;
    double r;
    unpack(x, a, p, r);
    for (int i = 0; i < n_out; ++i) f[i] = (*w)[i] * (((*X)[i] - p).cross(a).norm() - r);
    return 0;
  }
  // Analytic Jacobian. With v = x - p, s = v.a and d = |v - s a| (distance to the axis):
  // dd/dp = -(v - s a)/d, dd/da = -s (v - s a)/d for a tilt of a within its tangent plane.
  int df(const Eigen::VectorXd& x, Eigen::MatrixXd& J) const {
    Eigen::Vector3d a, p;
    double r;
    unpack(x, a, p, r);
    for (int i = 0; i < n_out; ++i) {
      const Eigen::Vector3d v = (*X)[i] - p;
      const double s = v.dot(a);
      const Eigen::Vector3d perp = v - s * a;
      const double d = std::max(perp.norm(), 1e-12);
      const Eigen::Vector3d g = perp / d;
      const double wi = (*w)[i];
      J(i, 0) = -wi * s * g.dot(e1);
      J(i, 1) = -wi * s * g.dot(e2);
      J(i, 2) = -wi * g.dot(e1);
      J(i, 3) = -wi * g.dot(e2);
      if (n_in == 5) J(i, 4) = -wi;
    }
    return 0;
  }
};

// The same residuals and Jacobian for small_lm (N = 4: known radius, 5: free): the sum of
// squares (operator()'s residuals) and the normal equations A = J'J, g = J'f summed point by
// point from df's rows, without storing the m x N Jacobian.
template <int N>
struct SmallFunctor {
  const Functor& f;
  using Vec = Eigen::Matrix<double, N, 1>;
  void unpack(const Vec& x, Eigen::Vector3d& a, Eigen::Vector3d& p, double& r) const {
    a = (f.a0 + x[0] * f.e1 + x[1] * f.e2).normalized();
    p = f.p0 + x[2] * f.e1 + x[3] * f.e2;
    r = N == 5 ? x[N - 1] : f.r_known;
  }
  double sum_sq(const Vec& x) const {
    Eigen::Vector3d a, p;
    double r;
    unpack(x, a, p, r);
    double ss = 0.0;
    for (int i = 0; i < f.n_out; ++i) {
      const double e = (*f.w)[i] * (((*f.X)[i] - p).cross(a).norm() - r);
      ss += e * e;
    }
    return ss;
  }
  void normal_equations(const Vec& x, Eigen::Matrix<double, N, N>& A, Vec& g) const {
    Eigen::Vector3d a, p;
    double r;
    unpack(x, a, p, r);
    // The tangent-plane components of the radial unit vector g_i = perp / d (df's J rows: -w s g.e1,
    // -w s g.e2, -w g.e1, -w g.e2, -w), summed as scalars.
    constexpr int NA = N * (N + 1) / 2;
    double acc[NA] = {}, b[N] = {};
    for (int i = 0; i < f.n_out; ++i) {
      const Eigen::Vector3d v = (*f.X)[i] - p;
      const double s = v.dot(a);
      const Eigen::Vector3d perp = v - s * a;
      const double d = std::max(perp.norm(), 1e-12);
      const Eigen::Vector3d gi = perp / d;
      const double wi = (*f.w)[i];
      double J[N];
      J[0] = -wi * s * gi.dot(f.e1);
      J[1] = -wi * s * gi.dot(f.e2);
      J[2] = -wi * gi.dot(f.e1);
      J[3] = -wi * gi.dot(f.e2);
      if (N == 5) J[N - 1] = -wi;
      const double e = wi * (v.cross(a).norm() - r);  // operator()'s residual at x
      for (int j = 0, n = 0; j < N; ++j) {
        b[j] += J[j] * e;
        for (int l = j; l < N; ++l) acc[n++] += J[j] * J[l];
      }
    }
    for (int j = 0, n = 0; j < N; ++j) {
      g[j] = b[j];
      for (int l = j; l < N; ++l) A(j, l) = A(l, j) = acc[n++];
    }
  }
};

// One LM solve of the refinement from x (lmder's defaults, maxfev 200): Eigen's LM as the
// reference (detail::set_cylinder_fit_reference(1)), else small_lm on the normal equations.
// Returns lmder's iteration count.
int refine_lm(const Functor& f, Eigen::VectorXd& x) {
  constexpr int kMaxFev = 200;
  if (g_cylinder_reference & 1) {
    Functor g = f;  // Eigen's LM holds a non-const reference
    Eigen::LevenbergMarquardt<Functor> lm(g);
    lm.parameters.maxfev = kMaxFev;
    lm.minimize(x);
    return static_cast<int>(lm.iter);
  }
  detail::SmallLmParameters prm;
  prm.maxfev = kMaxFev;  // df's Jacobian counts as no evaluation (it returns 0), as in Eigen's
  if (f.n_in == 4) {
    Eigen::Matrix<double, 4, 1> y = x;
    const int it = detail::small_lm<4>(SmallFunctor<4>{f}, y, prm).iterations;
    x = y;
    return it;
  }
  Eigen::Matrix<double, 5, 1> y = x;
  const int it = detail::small_lm<5>(SmallFunctor<5>{f}, y, prm).iterations;
  x = y;
  return it;
}

}  // namespace

void detail::set_cylinder_fit_reference(int flags) { g_cylinder_reference = flags; }

Eigen::VectorXd cylinder_residuals(const Cylinder& c, const PointsXYZ& points) {
  Eigen::VectorXd r(points.rows());
  for (Eigen::Index i = 0; i < points.rows(); ++i)
    r[i] = (points.row(i).transpose() - c.point).cross(c.axis).norm() - c.radius_mm;
  return r;
}

Cylinder fit_cylinder(const PointsXYZ& points, const CylinderFitOptions& o) {
  if (!(o.radius_mm >= 0.0) || !std::isfinite(o.radius_mm)) throw InvalidInput("fit_cylinder: radius must be >= 0");
  if (!(o.inlier_mm >= 0.0) || o.directions < 10 || o.ransac_iterations < 1 || o.max_sample_points < 6 ||
      !(o.min_radius_mm > 0.0) || !(o.max_radius_mm > o.min_radius_mm))
    throw InvalidInput("fit_cylinder: invalid options");
  const Eigen::Index N = points.rows();
  if (N < 6) throw InvalidInput("fit_cylinder: needs at least 6 points, got " + std::to_string(N));
  if (!points.allFinite()) throw InvalidInput("fit_cylinder: points contain NaN or inf (filter invalid points first)");
  // Work around the centroid so that huge coordinates do not cost precision.
  const Eigen::Vector3d centroid = points.colwise().mean().transpose();
  std::vector<Eigen::Vector3d> X(N);
  for (Eigen::Index i = 0; i < N; ++i) X[i] = points.row(i).transpose() - centroid;
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  for (const auto& x : X) cov += x * x.transpose();
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(cov / double(N));
  const Eigen::Vector3d ev = es.eigenvalues();
  if (ev[2] <= 0.0 || ev[1] < 1e-12 * ev[2]) throw InvalidInput("fit_cylinder: points are (nearly) collinear or coincident");
  const double r_guess = o.radius_mm > 0.0 ? o.radius_mm : std::sqrt(ev[1]);
  const double band = o.inlier_mm > 0.0 ? o.inlier_mm : std::max(1.0, 0.03 * r_guess);

  std::mt19937_64 rng(o.seed);
  std::vector<Eigen::Vector3d> S;
  if (N > o.max_sample_points) {
    std::vector<int> idx(N);
    std::iota(idx.begin(), idx.end(), 0);
    std::shuffle(idx.begin(), idx.end(), rng);
    for (int i = 0; i < o.max_sample_points; ++i) S.push_back(X[idx[i]]);
  } else {
    S = X;
  }
  // Coarse search over axis directions (plus the PCA axes, which are right for long, well
  // exposed bodies and the cap normal of near-vertical ones), then a finer search around the
  // best few directions.
  std::vector<Eigen::Vector3d> dirs = hemisphere(o.directions);
  for (int k = 0; k < 3; ++k) dirs.push_back(es.eigenvectors().col(k));
  std::vector<Hypothesis> hyps;
  // (Scoring the coarse pass on half the sample with fewer iterations was tried: 2x faster, but
  // it lost the axis on 50 %-outlier clouds; see tests/cpp/test_cylinder_fit.cpp.)
  const int coarse_n = static_cast<int>(S.size()), coarse_it = o.ransac_iterations;
  for (const auto& d : dirs) hyps.push_back(best_circle(S, coarse_n, coarse_it, d, o, band, rng));
  std::sort(hyps.begin(), hyps.end(), [](const Hypothesis& a, const Hypothesis& b) { return a.cost < b.cost; });
  const double spacing = std::sqrt(2.0 * M_PI / o.directions);  // rad between coarse samples
  // Two refinement levels: 3x3 neighbours at half, then quarter spacing, around the best few.
  std::vector<Hypothesis> level(hyps.begin(), hyps.begin() + std::min<size_t>(4, hyps.size()));
  for (double step : {0.5 * spacing, 0.25 * spacing}) {
    std::vector<Hypothesis> next = level;
    for (const auto& h : level) {
      Eigen::Vector3d e1, e2;
      plane_basis(h.axis, e1, e2);
      for (int i = -1; i <= 1; ++i)
        for (int j = -1; j <= 1; ++j)
          if (i || j)
            next.push_back(best_circle(S, static_cast<int>(S.size()), o.ransac_iterations,
                                       (h.axis + step * (i * e1 + j * e2)).normalized(), o, band, rng));
    }
    std::sort(next.begin(), next.end(), [](const Hypothesis& a, const Hypothesis& b) { return a.cost < b.cost; });
    next.resize(std::min<size_t>(2, next.size()));
    level = next;
  }
  const Hypothesis best = level.front();
  if (best.inliers < 6) throw NumericalError("fit_cylinder: no cylinder hypothesis has enough inliers");

  // Refinement on all points: Cauchy-weighted IRLS, each step a Levenberg-Marquardt solve
  // (MINPACK's lmder on the normal equations, small_lm.hpp) over the points inside a widening band.
  Cylinder out;
  Eigen::Vector3d a = best.axis, p = best.point;
  double r = best.radius;
  int iterations = 0;
  // Every pass runs on a regular subsample of <= ~1500 points (a known-radius fit of 4
  // parameters is well over-determined by them, and the identify start it gives is refined on
  // the profile anyway); the inliers, RMS and extent below use every point. The last pass used to
  // run on all points (~11,000 on a paper-rig shell): leaving that out moved the outputs of
  // bench/identify_equality.py's 344 calls by at most 0.023 mm and 0.022 deg (no count, type,
  // flag or note changed; bench/calibration.py 200 unchanged: type 0.985, NEES inside 95 %
  // 0.966 / 0.964) and saved 10.5 M of fit_cylinder's 53.8 M instructions on paper condition 7.
  const int passes = 3;
  const size_t stride = std::max<size_t>(1, X.size() / 1500);
  // Radial residuals of every point at the current (a, p, r): computed once per pass, used by
  // the next pass's selection and by the report below.
  std::vector<double> res(X.size());
  auto residuals = [&]() {
    for (size_t ix = 0; ix < X.size(); ++ix) res[ix] = (X[ix] - p).cross(a).norm() - r;
  };
  residuals();
  for (int outer = 0; outer < passes; ++outer) {
    std::vector<Eigen::Vector3d> Xi;
    std::vector<double> w;
    const double c = outer == 0 ? band : std::max(0.5 * band, 2.0 * out.rms_mm);
    for (size_t ix = 0; ix < X.size(); ix += stride) {
      const Eigen::Vector3d& x = X[ix];
      const double e = res[ix];
      if (std::abs(e) < 3.0 * c) {
        Xi.push_back(x);
        w.push_back(1.0 / std::sqrt(1.0 + (e / c) * (e / c)));
      }
    }
    if (Xi.size() < 6) break;
    Functor f;
    f.X = &Xi;
    f.w = &w;
    f.a0 = a;
    f.p0 = p;
    plane_basis(a, f.e1, f.e2);
    f.r_known = o.radius_mm;
    f.n_in = o.radius_mm > 0.0 ? 4 : 5;
    f.n_out = static_cast<int>(Xi.size());
    Eigen::VectorXd x = Eigen::VectorXd::Zero(f.n_in);
    if (f.n_in == 5) x[4] = r;
    iterations += refine_lm(f, x);
    f.unpack(x, a, p, r);
    if (!(a.allFinite() && p.allFinite() && std::isfinite(r)) || r <= 0.0)
      throw NumericalError("fit_cylinder: refinement diverged");
    // Inliers and RMS for the next band.
    double ss = 0.0;
    int n_in = 0;
    residuals();
    for (const double e : res) {
      if (std::abs(e) < band) {
        ss += e * e;
        ++n_in;
      }
    }
    out.rms_mm = n_in ? std::sqrt(ss / n_in) : INFINITY;
  }
  // Report: axis sign fixed, point nearest the inliers' centroid, inlier list, extent.
  const int k = (std::abs(a.x()) >= std::abs(a.y()) && std::abs(a.x()) >= std::abs(a.z())) ? 0
                : (std::abs(a.y()) >= std::abs(a.z()) ? 1 : 2);
  if (a[k] < 0) a = -a;
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  double ss = 0.0;
  for (Eigen::Index i = 0; i < N; ++i) {
    const double e = res[i];  // at (a, p, r); |(x - p) x a| is the same for -a
    if (std::abs(e) < band) {
      out.inliers.push_back(static_cast<int>(i));
      mean += X[i];
      ss += e * e;
    }
  }
  if (out.inliers.size() < 6) throw NumericalError("fit_cylinder: too few inliers after refinement");
  mean /= double(out.inliers.size());
  p += a * a.dot(mean - p);
  out.rms_mm = std::sqrt(ss / out.inliers.size());
  // Extent by the 0.5 % / 99.5 % quantiles: stray outliers that fall inside the radial band
  // beyond the ends must not stretch it.
  std::vector<double> along;
  for (int i : out.inliers) along.push_back(a.dot(X[i] - p));
  std::sort(along.begin(), along.end());
  const size_t q = along.size() / 200;
  const double lo = along[q], hi = along[along.size() - 1 - q];
  out.axis = a;
  out.point = p + centroid;
  out.radius_mm = r;
  out.extent_min_mm = lo;
  out.extent_max_mm = hi;
  out.iterations = iterations;
  return out;
}

}  // namespace excavision
