#include "correlated_noise.hpp"

#include <algorithm>
#include <cmath>

#include "excavision/errors.hpp"

namespace excavision {
namespace detail {

BoxCorrelation::BoxCorrelation(const std::vector<int>& u, const std::vector<int>& v, int w, double white)
    : u_(u), v_(v), w_(w), white_(white) {
  if (u.size() != v.size() || u.empty()) throw InvalidInput("BoxCorrelation: needs as many u as v, at least one");
  if (w < 1) throw InvalidInput("BoxCorrelation: the window must be >= 1 px");
  if (!(std::isfinite(white) && white > 0.0)) throw InvalidInput("BoxCorrelation: the white floor must be > 0");
  const auto [u0, u1] = std::minmax_element(u.begin(), u.end());
  const auto [v0, v1] = std::minmax_element(v.begin(), v.end());
  // The intermediate K' x reaches w - 1 px beyond the pixels: pad by w.
  gw_ = *u1 - *u0 + 1 + 2 * w;
  gh_ = *v1 - *v0 + 1 + 2 * w;
  lo_ = (w - 1) / 2;
  idx_.resize(u.size());
  for (size_t i = 0; i < u.size(); ++i) idx_[i] = (v[i] - *v0 + w) * gw_ + (u[i] - *u0 + w);
}

// One pass of K then one of K' (for an even w the box is not centred: K' is its mirror), each
// separable: a running sum along the rows, then along the columns.
void BoxCorrelation::box_sum(std::vector<double>& img, std::vector<double>& tmp) const {
  const int hi = w_ - 1 - lo_;
  for (int pass = 0; pass < 2; ++pass) {
    const int a = pass == 0 ? -lo_ : -hi, b = pass == 0 ? hi : lo_;  // out(x) = sum in(x + k), k in [a, b]
    for (int y = 0; y < gh_; ++y) {
      const double* in = img.data() + size_t(y) * gw_;
      double* out = tmp.data() + size_t(y) * gw_;
      double s = 0.0;
      for (int k = a; k <= b; ++k)
        if (k >= 0 && k < gw_) s += in[k];
      for (int x = 0; x < gw_; ++x) {
        out[x] = s;
        const int add = x + 1 + b, sub = x + a;
        if (add < gw_) s += in[add];
        if (sub >= 0) s -= in[sub];
      }
    }
    for (int x = 0; x < gw_; ++x) {
      double s = 0.0;
      for (int k = a; k <= b; ++k)
        if (k >= 0 && k < gh_) s += tmp[size_t(k) * gw_ + x];
      for (int y = 0; y < gh_; ++y) {
        img[size_t(y) * gw_ + x] = s;
        const int add = y + 1 + b, sub = y + a;
        if (add < gh_) s += tmp[size_t(add) * gw_ + x];
        if (sub >= 0) s -= tmp[size_t(sub) * gw_ + x];
      }
    }
  }
}

void BoxCorrelation::apply(const Eigen::VectorXd& x, Eigen::VectorXd& y) const {
  std::vector<double> img(size_t(gw_) * gh_, 0.0), tmp(img.size());
  for (size_t i = 0; i < idx_.size(); ++i) img[idx_[i]] = x[static_cast<Eigen::Index>(i)];
  box_sum(img, tmp);
  const double inv = 1.0 / (double(w_) * w_);
  y.resize(x.size());
  for (size_t i = 0; i < idx_.size(); ++i) {
    const auto k = static_cast<Eigen::Index>(i);
    y[k] = img[idx_[i]] * inv + white_ * x[k];
  }
}

int BoxCorrelation::solve(const Eigen::VectorXd& b, Eigen::VectorXd& x, double tol, int max_it) const {
  // Conjugate gradients; the diagonal of C is constant (1 + white), so no preconditioner.
  x = Eigen::VectorXd::Zero(b.size());
  Eigen::VectorXd r = b, p = b, q;
  double rr = r.squaredNorm();
  const double stop = tol * tol * rr;
  if (rr == 0.0) return 0;
  for (int it = 1; it <= max_it; ++it) {
    apply(p, q);
    const double alpha = rr / p.dot(q);
    x += alpha * p;
    r -= alpha * q;
    const double rr_new = r.squaredNorm();
    if (rr_new <= stop) return it;
    p = r + (rr_new / rr) * p;
    rr = rr_new;
  }
  return max_it + 1;
}

}  // namespace detail
}  // namespace excavision
