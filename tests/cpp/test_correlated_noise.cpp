// The range error's correlation over a pixel set (cpp/src/correlated_noise.hpp) against the
// closed form: the w x w box's autocorrelation is the triangle (w - |dx|)(w - |dy|) / w^2.
#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <cstdlib>
#include <random>
#include <vector>

#include "excavision/errors.hpp"
#include "../../cpp/src/correlated_noise.hpp"  // internal: identify's GLS refinement uses it

namespace {

using excavision::detail::BoxCorrelation;

Eigen::MatrixXd dense_triangle(const std::vector<int>& u, const std::vector<int>& v, int w, double white) {
  const int n = static_cast<int>(u.size());
  Eigen::MatrixXd C(n, n);
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j) {
      const int dx = std::abs(u[i] - u[j]), dy = std::abs(v[i] - v[j]);
      C(i, j) = (dx < w && dy < w ? double(w - dx) * (w - dy) / (double(w) * w) : 0.0) + (i == j ? white : 0.0);
    }
  return C;
}

// A disc with a hole and a stray pixel: the set need not be convex or connected.
void pixel_set(std::vector<int>& u, std::vector<int>& v) {
  for (int y = 0; y < 24; ++y)
    for (int x = 0; x < 30; ++x) {
      const int r2 = (x - 15) * (x - 15) + (y - 12) * (y - 12);
      if (r2 < 120 && r2 > 6) {
        u.push_back(x + 200);
        v.push_back(y + 100);
      }
    }
  u.push_back(260);
  v.push_back(100);
}

TEST(BoxCorrelation, AppliesAndSolvesTheTriangleAutocorrelation) {
  std::vector<int> u, v;
  pixel_set(u, v);
  std::mt19937 gen(7);
  std::normal_distribution<double> N;
  for (int w : {1, 4, 7, 15}) {
    const double white = 0.05;
    const BoxCorrelation C(u, v, w, white);
    const Eigen::MatrixXd D = dense_triangle(u, v, w, white);
    Eigen::VectorXd x(C.size()), y, s;
    for (int i = 0; i < C.size(); ++i) x[i] = N(gen);
    C.apply(x, y);
    EXPECT_LT((y - D * x).norm(), 1e-12 * (D * x).norm()) << "w " << w;
    const int it = C.solve(x, s, 1e-10, 5000);
    EXPECT_LE(it, 5000) << "w " << w;
    EXPECT_LT((s - D.ldlt().solve(x)).norm(), 1e-8 * s.norm()) << "w " << w;
  }
}

TEST(BoxCorrelation, RejectsBadInput) {
  const std::vector<int> u{1, 2}, v{1, 1}, one{1};
  EXPECT_THROW(BoxCorrelation(u, one, 7, 0.05), excavision::InvalidInput);
  EXPECT_THROW(BoxCorrelation({}, {}, 7, 0.05), excavision::InvalidInput);
  EXPECT_THROW(BoxCorrelation(u, v, 0, 0.05), excavision::InvalidInput);
  EXPECT_THROW(BoxCorrelation(u, v, 7, 0.0), excavision::InvalidInput);
}

}  // namespace
