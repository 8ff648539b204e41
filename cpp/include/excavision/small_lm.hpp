#pragma once
// A fixed-size Levenberg-Marquardt for least-squares problems with a handful of parameters and
// many residuals (the profile refinement of identify: 5 parameters, up to 600 points).
//
// It is MINPACK's lmder (More 1977, "The Levenberg-Marquardt algorithm: implementation and
// theory"; the algorithm of Eigen's unsupported LevenbergMarquardt) with the same trust region,
// scaling (diag = running maximum of the Jacobian's column norms), Levenberg parameter search
// (lmpar: ||D p|| within 10 % of the step bound, at most 10 trials), step-bound update, ratio test
// and termination tests (ftol, xtol, gtol, maxfev and their machine-precision variants). What
// differs is the linear algebra: instead of a QR factorisation of the m x N Jacobian it works on
// the normal equations A = J'J, g = J'f, which the functor sums point by point without forming
// J, and solves the N x N systems (A + par D^2) x = g by LDLT. Every quantity lmder takes from
// the QR is a function of A and g (||R P'p||^2 = p'Ap, R'Q'f = P'g, the Newton corrections'
// ||S^-T P'q||^2 = q'(A + par D^2)^-1 q), so the iterates agree with lmder's up to rounding:
// the normal equations square the condition number, harmless for a well-posed N = 5 fit in
// double but not a general-purpose replacement for QR.
//
// The functor gives the sum of squares at each trial point and the normal equations only where
// a step is accepted (lmder's Jacobian), so the work per iteration is lmder's. The function-
// evaluation budget counts as lmder's: one per trial point, plus `jacobian_fev` per Jacobian.
#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <cmath>
#include <limits>

namespace excavision {
namespace detail {

enum class SmallLmStatus {
  Running,
  RelativeReductionTooSmall,  ///< ftol
  RelativeErrorTooSmall,      ///< xtol
  RelativeErrorAndReductionTooSmall,
  CosinusTooSmall,  ///< gtol
  TooManyFunctionEvaluation,
  FtolTooSmall,
  XtolTooSmall,
  GtolTooSmall,
  NotFinite,  ///< the sum of squares at the start is not finite: x is left as it was
};

struct SmallLmParameters {
  double factor = 100.0;  ///< initial step bound = factor * ||D x0|| (factor when x0 = 0)
  int maxfev = 400;
  double ftol = std::sqrt(std::numeric_limits<double>::epsilon());
  double xtol = std::sqrt(std::numeric_limits<double>::epsilon());
  double gtol = 0.0;
  int jacobian_fev = 0;  ///< function evaluations a Jacobian counts for (lmder: 0, it counts njev)
};

struct SmallLmInfo {
  SmallLmStatus status = SmallLmStatus::Running;
  int iterations = 0;  ///< accepted steps + 1, as lmder's iter
  int nfev = 0;
  double fnorm = 0.0;  ///< ||f|| at the returned x
};

/// Minimises ||f(x)||^2 from x. `F` has
///   double sum_sq(const Eigen::Matrix<double, N, 1>& x) const;  // sum f_i^2
///   void normal_equations(const Eigen::Matrix<double, N, 1>& x, Eigen::Matrix<double, N, N>& A,
///                         Eigen::Matrix<double, N, 1>& g) const;  // A = J'J (full), g = J'f
template <int N, class F>
SmallLmInfo small_lm(const F& f, Eigen::Matrix<double, N, 1>& x, const SmallLmParameters& prm = SmallLmParameters()) {
  using Vec = Eigen::Matrix<double, N, 1>;
  using Mat = Eigen::Matrix<double, N, N>;
  using std::abs;
  using std::sqrt;
  constexpr double eps = std::numeric_limits<double>::epsilon();
  constexpr double dwarf = std::numeric_limits<double>::min();
  SmallLmInfo info;
  Mat A;
  Vec g;
  const double fsq = f.sum_sq(x);
  info.nfev = 1;
  if (!std::isfinite(fsq)) {
    info.status = SmallLmStatus::NotFinite;
    return info;
  }
  double fnorm = sqrt(fsq), par = 0.0, delta = 0.0, xnorm = 0.0;
  Vec diag;
  int iter = 1;
  Eigen::LDLT<Mat> ldlt;
  // lmpar: the Levenberg parameter `par` (updated in place) and the step x solving
  // min ||J x - f||^2 + par ||D x||^2 with ||D x|| ~ delta; the step taken is -x.
  const auto lmpar = [&](Vec& out) {
    // Gauss-Newton direction (par = 0): least squares, zero components on null pivots.
    ldlt.compute(A);
    out = ldlt.solve(g);
    const auto& D = ldlt.vectorD();
    const double dmax = D.cwiseAbs().maxCoeff();
    bool full_rank = ldlt.info() == Eigen::Success;
    for (int j = 0; j < N; ++j) full_rank = full_rank && D[j] > N * eps * dmax;
    if (!out.allFinite()) {  // singular beyond LDLT's pseudo-inverse: no Gauss-Newton step
      out.setZero();
      full_rank = false;
    }
    Vec dx = diag.cwiseProduct(out);
    double dxnorm = dx.norm(), fp = dxnorm - delta;
    if (fp <= 0.1 * delta) {
      par = 0.0;
      return;
    }
    double parl = 0.0;
    if (full_rank) {
      const Vec q = diag.cwiseProduct(dx) / dxnorm;
      const double t2 = q.dot(ldlt.solve(q));
      parl = fp / delta / t2;
    }
    const double gnorm = g.cwiseQuotient(diag).norm();
    double paru = gnorm / delta;
    if (paru == 0.0) paru = dwarf / std::min(delta, 0.1);
    par = std::max(par, parl);
    par = std::min(par, paru);
    if (par == 0.0) par = gnorm / dxnorm;
    Eigen::LLT<Mat> llt;
    for (int it = 1;; ++it) {
      if (par == 0.0) par = std::max(dwarf, 0.001 * paru);
      Mat M = A;
      M.diagonal() += par * diag.cwiseAbs2();
      llt.compute(M);
      out = llt.solve(g);
      dx = diag.cwiseProduct(out);
      dxnorm = dx.norm();
      const double temp = fp;
      fp = dxnorm - delta;
      if (abs(fp) <= 0.1 * delta || (parl == 0.0 && fp <= temp && temp < 0.0) || it == 10) break;
      // Newton correction of par.
      const Vec q = diag.cwiseProduct(dx) / dxnorm;
      const double t2 = q.dot(llt.solve(q));
      const double parc = fp / delta / t2;
      if (fp > 0.0) parl = std::max(parl, par);
      if (fp < 0.0) paru = std::min(paru, par);
      par = std::max(parl, par + parc);
    }
  };
  for (;;) {
    // One outer iteration (lmder's minimizeOneStep) at x, whose ||f|| is fnorm.
    f.normal_equations(x, A, g);
    info.nfev += prm.jacobian_fev;
    Vec col = A.diagonal().cwiseMax(0.0).cwiseSqrt();
    if (iter == 1) {
      diag = (col.array() == 0.0).select(Vec::Ones(), col);
      xnorm = diag.cwiseProduct(x).norm();
      delta = prm.factor * xnorm;
      if (delta == 0.0) delta = prm.factor;
    }
    double gnorm = 0.0;
    if (fnorm != 0.0)
      for (int j = 0; j < N; ++j)
        if (col[j] != 0.0) gnorm = std::max(gnorm, abs(g[j] / fnorm / col[j]));
    if (gnorm <= prm.gtol) {
      info.status = SmallLmStatus::CosinusTooSmall;
      break;
    }
    diag = diag.cwiseMax(col);
    double ratio = 0.0;
    do {
      Vec p;
      lmpar(p);
      p = -p;
      const Vec x1 = x + p;
      const double pnorm = diag.cwiseProduct(p).norm();
      if (iter == 1) delta = std::min(delta, pnorm);
      const double fsq1 = f.sum_sq(x1);
      ++info.nfev;
      const double fnorm1 = std::isfinite(fsq1) ? sqrt(fsq1) : INFINITY;
      double actred = -1.0;
      if (0.1 * fnorm1 < fnorm) actred = 1.0 - (fnorm1 / fnorm) * (fnorm1 / fnorm);
      const double temp1 = p.dot(A * p) / (fnorm * fnorm);
      const double temp2 = par * pnorm * pnorm / (fnorm * fnorm);
      const double prered = temp1 + temp2 / 0.5, dirder = -(temp1 + temp2);
      ratio = prered != 0.0 ? actred / prered : 0.0;
      if (ratio <= 0.25) {
        double temp = actred >= 0.0 ? 0.5 : 0.5 * dirder / (dirder + 0.5 * actred);
        if (0.1 * fnorm1 >= fnorm || temp < 0.1) temp = 0.1;
        delta = temp * std::min(delta, pnorm / 0.1);
        par /= temp;
      } else if (!(par != 0.0 && ratio < 0.75)) {
        delta = pnorm / 0.5;
        par = 0.5 * par;
      }
      if (ratio >= 1e-4) {  // successful: move to x1
        x = x1;
        xnorm = diag.cwiseProduct(x).norm();
        fnorm = fnorm1;
        ++iter;
      }
      const bool fconv = abs(actred) <= prm.ftol && prered <= prm.ftol && 0.5 * ratio <= 1.0;
      const bool xconv = delta <= prm.xtol * xnorm;
      if (fconv || xconv) {
        info.status = fconv && xconv ? SmallLmStatus::RelativeErrorAndReductionTooSmall
                      : fconv        ? SmallLmStatus::RelativeReductionTooSmall
                                     : SmallLmStatus::RelativeErrorTooSmall;
        break;
      }
      if (info.nfev >= prm.maxfev) {
        info.status = SmallLmStatus::TooManyFunctionEvaluation;
        break;
      }
      if (abs(actred) <= eps && prered <= eps && 0.5 * ratio <= 1.0) {
        info.status = SmallLmStatus::FtolTooSmall;
        break;
      }
      if (delta <= eps * xnorm) {
        info.status = SmallLmStatus::XtolTooSmall;
        break;
      }
      if (gnorm <= eps) {
        info.status = SmallLmStatus::GtolTooSmall;
        break;
      }
    } while (ratio < 1e-4);
    if (info.status != SmallLmStatus::Running) break;
  }
  info.iterations = iter;
  info.fnorm = fnorm;
  return info;
}

}  // namespace detail
}  // namespace excavision
