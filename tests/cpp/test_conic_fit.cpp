// Conic fitting (issue 5): exact recovery, the KCR bound against Monte-Carlo scatter, unbiased
// hyper-renormalization, non-ellipses reported, degenerate input rejected. Ground truth is the
// closed-form ellipse written here.
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cmath>
#include <random>

#include "excavision/conic_fit.hpp"
#include "excavision/errors.hpp"

using namespace excavision;

namespace {

struct Ellipse {
  double cx, cy, a, b, phi;
};

PointsXY points_on(const Ellipse& e, double t0, double t1, int n, bool closed = false) {
  PointsXY p(n, 2);
  const double c = std::cos(e.phi), s = std::sin(e.phi);
  for (int i = 0; i < n; ++i) {
    const double t = closed ? t0 + 2 * M_PI * i / n : t0 + (t1 - t0) * i / (n - 1);
    const double x = e.a * std::cos(t), y = e.b * std::sin(t);
    p(i, 0) = e.cx + c * x - s * y;
    p(i, 1) = e.cy + s * x + c * y;
  }
  return p;
}

Vector6d coeffs_of(const Ellipse& e) {
  const double c = std::cos(e.phi), s = std::sin(e.phi);
  const double A = c * c / (e.a * e.a) + s * s / (e.b * e.b), B = 2 * c * s * (1 / (e.a * e.a) - 1 / (e.b * e.b)),
               C = s * s / (e.a * e.a) + c * c / (e.b * e.b);
  Vector6d v;
  v << A, B, C, -2 * A * e.cx - B * e.cy, -B * e.cx - 2 * C * e.cy,
      A * e.cx * e.cx + B * e.cx * e.cy + C * e.cy * e.cy - 1;
  v.normalize();
  return v[0] + v[2] > 0 ? v : Vector6d(-v);
}

const ConicMethod kAll[] = {ConicMethod::LeastSquares, ConicMethod::Taubin, ConicMethod::Renormalization,
                            ConicMethod::Hyper,        ConicMethod::FNS,    ConicMethod::Geometric};

ConicFitOptions with(ConicMethod m) {
  ConicFitOptions o;
  o.method = m;
  return o;
}

}  // namespace

TEST(ConicFit, ExactRecoveryAnySizePositionOrientation) {
  const Ellipse cases[] = {{0, 0, 37.5, 37.5, 0}, {1e4, -3e3, 37.5, 37.5, 0}, {-2e-3, 5e-3, 3e-3, 1e-3, 0.7},
                           {120, 80, 5000, 900, -1.2}, {5, -3, 50, 37.5, 0.4}};
  for (const auto& e : cases)
    for (double span : {M_PI / 6, M_PI / 2, M_PI}) {  // ±30°, ±90°, full
      const PointsXY p = points_on(e, 0.3 - span, 0.3 + span, 40, span == M_PI);
      for (ConicMethod m : kAll) {
        const Conic c = fit_conic(p, with(m));
        EXPECT_LT((c.coeffs - coeffs_of(e)).norm(), 1e-9) << to_string(m) << " a=" << e.a << " span=" << span;
        ASSERT_TRUE(c.is_ellipse);
        EXPECT_NEAR(c.center.x(), e.cx, 1e-9 * std::max({e.a, std::abs(e.cx), std::abs(e.cy)}));
        EXPECT_NEAR(c.center.y(), e.cy, 1e-9 * std::max({e.a, std::abs(e.cx), std::abs(e.cy)}));
        EXPECT_NEAR(c.axes.x(), e.a, 1e-9 * e.a);
        EXPECT_NEAR(c.axes.y(), e.b, 1e-9 * e.a);
      }
    }
}

TEST(ConicFit, CircleFreeAndKnownRadiusExact) {
  const Ellipse e{12, -7, 37.5, 37.5, 0};
  const PointsXY p = points_on(e, -M_PI / 6, M_PI / 6, 25);
  ConicFitOptions o = with(ConicMethod::Circle);
  for (double r : {std::numeric_limits<double>::quiet_NaN(), 37.5}) {
    o.radius = r;
    const Conic c = fit_conic(p, o);
    EXPECT_NEAR(c.center.x(), 12, 1e-9 * 37.5);
    EXPECT_NEAR(c.center.y(), -7, 1e-9 * 37.5);
    EXPECT_NEAR(c.axes.x(), 37.5, 1e-9 * 37.5);
    EXPECT_TRUE(c.converged);
  }
}

// Monte-Carlo on a half-arc of a 37.5 mm circle: hyper-renormalization's RMS error is at the KCR
// bound and its mean error is zero within the sampling error; ls is visibly biased.
TEST(ConicFit, HyperReachesKcrBoundWithoutBias) {
  const Ellipse e{0, 0, 37.5, 37.5, 0};
  const int n = 100, trials = 1500;
  const double sigma = 0.5;
  const PointsXY truth = points_on(e, 0, M_PI, n);
  // Work in the Kanatani frame of the true points (centre 0, RMS radius 37.5): well scaled.
  const double s = 37.5;
  auto to_frame = [&](const Vector6d& u) {  // A..F -> (a, b, c, d, e, f) of x/s, unit norm
    Vector6d k;
    k << u[0] * s * s, u[1] / 2 * s * s, u[2] * s * s, u[3] / 2 * s, u[4] / 2 * s, u[5];
    return Vector6d(k.normalized());
  };
  const Vector6d u = coeffs_of(e), uk = to_frame(u);
  Matrix6d J;  // Jacobian of to_frame at u
  {
    Matrix6d T = Matrix6d::Zero();
    T.diagonal() << s * s, s * s / 2, s * s, s / 2, s / 2, 1;
    const Vector6d k = T * u;
    J = (Matrix6d::Identity() - uk * uk.transpose()) * T / k.norm();
  }
  const double kcr = std::sqrt((J * kcr_bound(u, truth, sigma) * J.transpose()).trace());
  const Matrix6d P = Matrix6d::Identity() - uk * uk.transpose();
  std::mt19937_64 rng(42);
  std::normal_distribution<double> noise(0, sigma);
  struct Acc {
    Vector6d sum = Vector6d::Zero();
    Matrix6d sq = Matrix6d::Zero();
  } hyper, ls;
  for (int k = 0; k < trials; ++k) {
    PointsXY q = truth;
    for (int i = 0; i < n; ++i) q(i, 0) += noise(rng), q(i, 1) += noise(rng);
    for (auto [m, acc] : {std::pair{ConicMethod::Hyper, &hyper}, std::pair{ConicMethod::LeastSquares, &ls}}) {
      Vector6d th = to_frame(fit_conic(q, with(m)).coeffs);
      if (th.dot(uk) < 0) th = -th;
      const Vector6d d = P * (th - uk);
      acc->sum += d;
      acc->sq += d * d.transpose();
    }
  }
  auto stats = [&](const Acc& a) {
    const Vector6d mean = a.sum / trials;
    const Matrix6d cov = a.sq / trials - mean * mean.transpose();
    const double rms = std::sqrt(a.sq.trace() / trials);
    // Hotelling T² of the mean error in the 5-dim tangent space (pseudo-inverse, rank 5).
    Eigen::SelfAdjointEigenSolver<Matrix6d> es(cov);
    double t2 = 0;
    for (int i = 0; i < 6; ++i)
      if (es.eigenvalues()[i] > 1e-12 * es.eigenvalues()[5])
        t2 += trials * std::pow(es.eigenvectors().col(i).dot(mean), 2) / es.eigenvalues()[i];
    return std::pair{rms / kcr, t2};
  };
  const auto [hyper_ratio, hyper_t2] = stats(hyper);
  const auto [ls_ratio, ls_t2] = stats(ls);
  EXPECT_GT(hyper_ratio, 0.95);
  EXPECT_LT(hyper_ratio, 1.05);
  EXPECT_LT(hyper_t2, 20.52);  // chi-square(5) 0.999 quantile
  EXPECT_GT(ls_t2, 200.0);
  EXPECT_GT(ls_ratio, hyper_ratio);
}

TEST(ConicFit, NonEllipsesAreReportedAsSuch) {
  PointsXY h(30, 2), par(20, 2);
  for (int i = 0; i < 30; ++i) {
    const double t = -1.5 + 3.0 * i / 29;
    h(i, 0) = 3 * std::cosh(t) + 2, h(i, 1) = 2 * std::sinh(t) - 1;
  }
  for (int i = 0; i < 20; ++i) {
    const double x = -2 + 5.0 * i / 19;
    par(i, 0) = x, par(i, 1) = 0.5 * x * x - x;
  }
  for (ConicMethod m : kAll) {
    const Conic c = fit_conic(h, with(m));
    EXPECT_EQ(c.type, ConicType::Hyperbola) << to_string(m);
    EXPECT_FALSE(c.is_ellipse);
    EXPECT_NEAR(c.center.x(), 2, 1e-9);
    EXPECT_TRUE(std::isnan(c.axes.x()));
  }
  EXPECT_EQ(fit_conic(par).type, ConicType::Parabola);
}

TEST(ConicFit, DegenerateInputThrows) {
  const PointsXY ok = points_on({0, 0, 3, 2, 0.1}, 0, 3, 12);
  EXPECT_THROW(fit_conic(ok.topRows(4)), InvalidInput);
  PointsXY line(10, 2), dup(20, 2), nan = ok, huge = ok * 1e200, same = PointsXY::Constant(8, 2, 5.0);
  for (int i = 0; i < 10; ++i) line(i, 0) = i, line(i, 1) = 2 * i + 1;
  for (int i = 0; i < 20; ++i) dup.row(i) = ok.row(i % 4);
  nan(3, 1) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW(fit_conic(line), InvalidInput);
  EXPECT_THROW(fit_conic(dup), InvalidInput);
  EXPECT_THROW(fit_conic(nan), InvalidInput);
  EXPECT_THROW(fit_conic(huge), InvalidInput);
  EXPECT_THROW(fit_conic(same), InvalidInput);
  EXPECT_THROW(parse_conic_method("direct"), InvalidInput);
  ConicFitOptions bad = with(ConicMethod::Circle);
  bad.radius = -1;
  EXPECT_THROW(fit_conic(ok, bad), InvalidInput);
  EXPECT_THROW(fit_conic(ok, {}, Eigen::VectorXd::Constant(3, 1.0)), InvalidInput);
}

TEST(ConicFit, UnitAndPositionIndependent) {
  std::mt19937_64 rng(3);
  std::normal_distribution<double> noise(0, 0.4);
  PointsXY p = points_on({1, 2, 40, 30, 0.3}, 0, M_PI, 80);
  for (int i = 0; i < p.rows(); ++i) p(i, 0) += noise(rng), p(i, 1) += noise(rng);
  PointsXY q = p * 1000.0;
  q.col(0).array() += 5e4;
  for (ConicMethod m : kAll) {
    const Conic a = fit_conic(p, with(m)), b = fit_conic(q, with(m));
    EXPECT_NEAR(b.center.x(), a.center.x() * 1000 + 5e4, 1e-6 * 5e4) << to_string(m);
    EXPECT_NEAR(b.axes.x(), a.axes.x() * 1000, 1e-8 * b.axes.x()) << to_string(m);
    EXPECT_NEAR(b.sigma, a.sigma * 1000, 1e-6 * b.sigma) << to_string(m);
  }
}
