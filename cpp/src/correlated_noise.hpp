#pragma once
// The correlation of a range image's error over a set of pixels, for a generalised least-squares
// fit (identify's match.gls_max_px). A stereo matcher's error (and the simulator's range noise,
// ev.sim.apply_range_noise) is white noise averaged over a w x w window, so two pixels (dx, dy)
// apart correlate by the window's autocorrelation, a 2-D triangle:
//     rho(dx, dy) = (w - |dx|)(w - |dy|) / w^2   (|dx|, |dy| < w; 0 beyond),
// and R = K K' / w^2 with K the w x w box sum. The box's transfer function has zeros (at multiples
// of 1/w cycles per px), where R alone would be singular; `white` adds a white floor (the range
// gradation's rounding, and a margin for a real matcher whose error has no exact zeros):
//     C = R + white I   (unit per-pixel correlated variance; scale it by sigma^2 outside).
// C is applied with two box sums over the pixels' bounding grid (O(pixels) each) and solved by
// conjugate gradients (C is symmetric positive definite, its condition number at most
// (w^2 + white) / white).
#include <Eigen/Core>
#include <vector>

namespace excavision {
namespace detail {

class BoxCorrelation {
 public:
  /// Pixels (u[i], v[i]) (distinct), window w >= 1 (odd or even), white > 0.
  BoxCorrelation(const std::vector<int>& u, const std::vector<int>& v, int w, double white);
  int size() const { return static_cast<int>(u_.size()); }
  /// y = C x.
  void apply(const Eigen::VectorXd& x, Eigen::VectorXd& y) const;
  /// x = C^-1 b by conjugate gradients to a relative residual of `tol` (at most `max_it`
  /// iterations); returns the iterations used (max_it + 1 when it did not converge).
  int solve(const Eigen::VectorXd& b, Eigen::VectorXd& x, double tol = 1e-6, int max_it = 1000) const;

 private:
  void box_sum(std::vector<double>& img, std::vector<double>& tmp) const;  // in place, w x w, zero outside
  std::vector<int> u_, v_, idx_;  // idx_: grid index of each pixel
  int w_, gw_, gh_, lo_;  // grid size; lo_: the box's reach before a pixel ((w - 1) / 2)
  double white_;
};

}  // namespace detail
}  // namespace excavision
