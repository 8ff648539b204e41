// detail::small_lm (MINPACK's LM on the normal equations) against closed forms and against
// Eigen's unsupported LevenbergMarquardt (MINPACK's lmder on a QR of the Jacobian) as the oracle:
// the same algorithm, so the same minimum, the same iteration count and, under a small budget of
// function evaluations, the same intermediate iterate.
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

#include <unsupported/Eigen/NonLinearOptimization>

#include "excavision/small_lm.hpp"

namespace {

using excavision::detail::small_lm;
using excavision::detail::SmallLmInfo;
using excavision::detail::SmallLmParameters;
using excavision::detail::SmallLmStatus;

// A least-squares problem given by its residuals f(x) and Jacobian rows, adapted to both solvers.
template <int N, class Problem>
struct ForSmallLm {
  const Problem& p;
  double sum_sq(const Eigen::Matrix<double, N, 1>& x) const {
    double s = 0.0;
    for (int i = 0; i < p.m(); ++i) {
      const double r = p.residual(i, x);
      s += r * r;
    }
    return s;
  }
  void normal_equations(const Eigen::Matrix<double, N, 1>& x, Eigen::Matrix<double, N, N>& A,
                        Eigen::Matrix<double, N, 1>& g) const {
    A.setZero();
    g.setZero();
    for (int i = 0; i < p.m(); ++i) {
      const Eigen::Matrix<double, N, 1> J = p.gradient(i, x);
      A += J * J.transpose();
      g += J * p.residual(i, x);
    }
  }
};

template <int N, class Problem>
struct ForEigenLm {
  using Scalar = double;
  using InputType = Eigen::VectorXd;
  using ValueType = Eigen::VectorXd;
  using JacobianType = Eigen::MatrixXd;
  enum { InputsAtCompileTime = Eigen::Dynamic, ValuesAtCompileTime = Eigen::Dynamic };
  const Problem& p;
  int df_ret = 0;  // > 0: the Jacobian counts as df_ret function evaluations (lmder's nfev)
  int inputs() const { return N; }
  int values() const { return p.m(); }
  int operator()(const Eigen::VectorXd& x, Eigen::VectorXd& f) const {
    const Eigen::Matrix<double, N, 1> y = x;
    for (int i = 0; i < p.m(); ++i) f[i] = p.residual(i, y);
    return 0;
  }
  int df(const Eigen::VectorXd& x, Eigen::MatrixXd& J) const {
    const Eigen::Matrix<double, N, 1> y = x;
    for (int i = 0; i < p.m(); ++i) J.row(i) = p.gradient(i, y).transpose();
    return df_ret;
  }
};

// Circle in the plane, x = (cx, cy, r): f_i = |q_i - c| - r. Noisy points on an arc (a partly
// seen circle makes the problem curved enough for LM to damp its first steps).
struct Circle {
  std::vector<Eigen::Vector2d> q;
  int m() const { return static_cast<int>(q.size()); }
  double residual(int i, const Eigen::Vector3d& x) const { return (q[i] - x.head<2>()).norm() - x[2]; }
  Eigen::Vector3d gradient(int i, const Eigen::Vector3d& x) const {
    const Eigen::Vector2d d = q[i] - x.head<2>();
    const double n = d.norm();
    return Eigen::Vector3d(-d.x() / n, -d.y() / n, -1.0);
  }
};

Circle arc(int n, double noise, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> e(0.0, noise);
  Circle c;
  for (int i = 0; i < n; ++i) {
    const double t = 0.2 + 1.4 * i / (n - 1);  // 80 degrees of arc
    c.q.emplace_back(3.0 + 5.0 * std::cos(t) + e(rng), -2.0 + 5.0 * std::sin(t) + e(rng));
  }
  return c;
}

// Rosenbrock as least squares: f = (10 (x2 - x1^2), 1 - x1), minimum (1, 1) with f = 0.
struct Rosenbrock {
  int m() const { return 2; }
  double residual(int i, const Eigen::Vector2d& x) const { return i == 0 ? 10.0 * (x[1] - x[0] * x[0]) : 1.0 - x[0]; }
  Eigen::Vector2d gradient(int i, const Eigen::Vector2d& x) const {
    return i == 0 ? Eigen::Vector2d(-20.0 * x[0], 10.0) : Eigen::Vector2d(-1.0, 0.0);
  }
};

// Linear: f = B x - y, the closed form x = argmin |B x - y| (QR).
struct Linear {
  Eigen::Matrix<double, Eigen::Dynamic, 5> B;
  Eigen::VectorXd y;
  int m() const { return static_cast<int>(B.rows()); }
  double residual(int i, const Eigen::Matrix<double, 5, 1>& x) const { return B.row(i).dot(x) - y[i]; }
  Eigen::Matrix<double, 5, 1> gradient(int i, const Eigen::Matrix<double, 5, 1>&) const { return B.row(i).transpose(); }
};

template <int N, class Problem>
Eigen::VectorXd eigen_lm(const Problem& p, Eigen::VectorXd x, int maxfev, int* iterations = nullptr, int df_ret = 0,
                         int* nfev = nullptr) {
  ForEigenLm<N, Problem> f{p, df_ret};
  Eigen::LevenbergMarquardt<ForEigenLm<N, Problem>> lm(f);
  lm.parameters.maxfev = maxfev;
  lm.minimize(x);
  if (iterations) *iterations = static_cast<int>(lm.iter);
  if (nfev) *nfev = static_cast<int>(lm.nfev);
  return x;
}

template <int N, class Problem>
SmallLmInfo ours(const Problem& p, Eigen::Matrix<double, N, 1>& x, int maxfev) {
  SmallLmParameters prm;
  prm.maxfev = maxfev;
  return small_lm<N>(ForSmallLm<N, Problem>{p}, x, prm);
}

TEST(SmallLm, LinearLeastSquaresMatchesTheClosedForm) {
  std::mt19937 rng(7);
  std::normal_distribution<double> e(0.0, 1.0);
  Linear p;
  p.B.resize(40, 5);
  p.y.resize(40);
  for (int i = 0; i < 40; ++i) {
    for (int j = 0; j < 5; ++j) p.B(i, j) = e(rng) * (j + 1);
    p.y[i] = e(rng) * 3.0;
  }
  const Eigen::Matrix<double, 5, 1> truth = p.B.colPivHouseholderQr().solve(p.y);
  Eigen::Matrix<double, 5, 1> x(10.0, -4.0, 2.0, 0.5, -7.0);
  const SmallLmInfo info = ours<5>(p, x, 400);
  EXPECT_NE(info.status, SmallLmStatus::TooManyFunctionEvaluation);
  EXPECT_LT((x - truth).norm(), 1e-9 * truth.norm());
  EXPECT_NEAR(info.fnorm, (p.B * truth - p.y).norm(), 1e-9);
}

TEST(SmallLm, RosenbrockFollowsEigensLmStepByStep) {
  // From (-1.2, 1), MINPACK's classic start, LM needs ~20 damped steps along the curved valley:
  // under every budget of function evaluations both solvers stop at the same iterate, so the
  // trust region, the Levenberg parameter search and the step acceptance are lmder's.
  const Eigen::Vector2d start(-1.2, 1.0);
  for (int maxfev = 1; maxfev <= 21; ++maxfev) {
    int eigen_iter = 0, eigen_nfev = 0;
    const Eigen::VectorXd xe = eigen_lm<2>(Rosenbrock{}, Eigen::VectorXd(start), maxfev, &eigen_iter, 0, &eigen_nfev);
    Eigen::Vector2d x = start;
    const SmallLmInfo info = ours<2>(Rosenbrock{}, x, maxfev);
    EXPECT_EQ(info.status, SmallLmStatus::TooManyFunctionEvaluation) << maxfev;
    EXPECT_EQ(info.nfev, eigen_nfev) << maxfev;
    EXPECT_EQ(info.iterations, eigen_iter) << maxfev;
    EXPECT_LT((x - Eigen::Vector2d(xe)).norm(), 1e-10) << maxfev;
  }
  Eigen::Vector2d x = start;
  const SmallLmInfo info = ours<2>(Rosenbrock{}, x, 400);
  EXPECT_NEAR(x[0], 1.0, 1e-12);
  EXPECT_NEAR(x[1], 1.0, 1e-12);
  // Eigen stops after 16 iterations at exactly (1, 1) (f = 0, gnorm = 0); the normal equations'
  // rounding leaves this one 3e-16 away, so it takes one more step.
  EXPECT_LE(info.iterations, 17);
}

TEST(SmallLm, CircleFitAgreesWithEigensLmAtTheMinimumAndUnderABudget) {
  for (unsigned seed = 0; seed < 5; ++seed) {
    const Circle c = arc(60, 0.05, seed);
    const Eigen::Vector3d start(0.0, 0.0, 1.0);
    int eigen_iter = 0;
    const Eigen::VectorXd xe = eigen_lm<3>(c, Eigen::VectorXd(start), 400, &eigen_iter);
    Eigen::Vector3d x = start;
    const SmallLmInfo info = ours<3>(c, x, 400);
    EXPECT_LT((x - Eigen::Vector3d(xe)).norm(), 1e-7) << seed;
    EXPECT_NEAR(x[2], 5.0, 0.5) << seed;  // and the minimum is the circle (noisy 80 deg arc)
    EXPECT_NEAR(info.iterations, eigen_iter, 1) << seed;
    // Stopped after a few function evaluations, both are at the same intermediate iterate: the
    // trust region, the Levenberg parameter and the step acceptance follow lmder.
    for (const int maxfev : {2, 3, 4}) {
      const Eigen::VectorXd ye = eigen_lm<3>(c, Eigen::VectorXd(start), maxfev);
      Eigen::Vector3d y = start;
      const SmallLmInfo short_info = ours<3>(c, y, maxfev);
      EXPECT_EQ(short_info.status, SmallLmStatus::TooManyFunctionEvaluation) << seed << " " << maxfev;
      EXPECT_EQ(short_info.nfev, maxfev) << seed;
      EXPECT_LT((y - Eigen::Vector3d(ye)).norm(), 1e-8 * (1.0 + ye.norm())) << seed << " " << maxfev;
      EXPECT_GT((y - x).norm(), 1e-6) << "the budget did not stop the fit early: " << seed << " " << maxfev;
    }
  }
}

TEST(SmallLm, JacobianEvaluationsCountTowardsTheBudgetAsInEigensLm) {
  // identify's refinement counts each analytic Jacobian as 6 evaluations (what forward
  // differences cost) so that maxfev stops it where it did: both solvers must stop alike.
  for (unsigned seed = 0; seed < 3; ++seed) {
    const Circle c = arc(60, 0.05, seed);
    const Eigen::Vector3d start(0.0, 0.0, 1.0);
    for (const int maxfev : {10, 20, 30}) {
      int eigen_iter = 0, eigen_nfev = 0;
      const Eigen::VectorXd xe = eigen_lm<3>(c, Eigen::VectorXd(start), maxfev, &eigen_iter, 6, &eigen_nfev);
      Eigen::Vector3d x = start;
      SmallLmParameters prm;
      prm.maxfev = maxfev;
      prm.jacobian_fev = 6;
      const SmallLmInfo info = small_lm<3>(ForSmallLm<3, Circle>{c}, x, prm);
      EXPECT_EQ(info.nfev, eigen_nfev) << seed << " " << maxfev;
      EXPECT_EQ(info.iterations, eigen_iter) << seed << " " << maxfev;
      EXPECT_LT((x - Eigen::Vector3d(xe)).norm(), 1e-8 * (1.0 + xe.norm())) << seed << " " << maxfev;
    }
  }
}

TEST(SmallLm, NonFiniteStartLeavesXUnchanged) {
  Circle c = arc(10, 0.0, 0);
  c.q[3] = Eigen::Vector2d(NAN, 0.0);
  Eigen::Vector3d x(0.0, 0.0, 1.0);
  const SmallLmInfo info = ours<3>(c, x, 400);
  EXPECT_EQ(info.status, SmallLmStatus::NotFinite);
  EXPECT_EQ(x, Eigen::Vector3d(0.0, 0.0, 1.0));
}

TEST(SmallLm, ZeroColumnIsLeftAlone) {
  // The third parameter does not enter the residuals (the refinement's slide on a segment that
  // lies wholly on the cylinder part): lmder leaves it where it is, and so must small_lm.
  struct Flat {
    Circle c;
    int m() const { return c.m(); }
    double residual(int i, const Eigen::Vector3d& x) const { return c.residual(i, Eigen::Vector3d(x[0], x[1], 5.0)); }
    Eigen::Vector3d gradient(int i, const Eigen::Vector3d& x) const {
      Eigen::Vector3d g = c.gradient(i, Eigen::Vector3d(x[0], x[1], 5.0));
      g[2] = 0.0;
      return g;
    }
  } p{arc(40, 0.0, 2)};
  Eigen::Vector3d x(1.0, 1.0, 42.0);
  ours<3>(p, x, 400);
  EXPECT_NEAR(x[0], 3.0, 1e-8);
  EXPECT_NEAR(x[1], -2.0, 1e-8);
  EXPECT_EQ(x[2], 42.0);
}

}  // namespace
