// Conic fitting, Kanatani family. Internally every method works in a normalised frame
// x_n = (x - c)/s (c the centroid, s the RMS distance to it) with Kanatani's scale f0 = 1:
//   ξ = (x², 2xy, y², 2x, 2y, 1),  θ = (a, b, c, d, e, f)  of  a x² + 2b xy + c y² + 2d x + 2e y + f = 0
// ([K96] eq. (2) with f0 = 1). The frame makes the results independent of units and position and
// keeps M well conditioned; the result is mapped back to A..F of the input frame at the end.
#include "excavision/conic_fit.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/QR>
#include <Eigen/SVD>

#include <algorithm>
#include <cmath>
#include <vector>

#include "excavision/errors.hpp"

namespace excavision {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
const Vector6d kE = (Vector6d() << 1, 0, 1, 0, 0, 0).finished();  // E[Δ²ξ]/σ², [K12]

struct Frame {
  double cx = 0, cy = 0, s = 1;
};

/// Points of the normalised frame with their weights; a view, no copies on the hot path.
struct Data {
  const Eigen::Ref<const PointsXY>& p;
  const double* w;  // nullptr: all ones
  Frame f;
  double inv_s = 1;
  int n = 0;        // number of points with positive weight
  double x(Eigen::Index i) const { return (p(i, 0) - f.cx) * inv_s; }
  double y(Eigen::Index i) const { return (p(i, 1) - f.cy) * inv_s; }
  double weight(Eigen::Index i) const { return w ? w[i] : 1.0; }
};

inline Vector6d xi_of(double x, double y) {
  Vector6d v;
  v << x * x, 2 * x * y, y * y, 2 * x, 2 * y, 1;
  return v;
}

// V0[ξ] = J Jᵀ with J = ∂ξ/∂(x,y) ([K96] eq. (5)), columns (2x, 2y, 0, 2, 0, 0) and
// (0, 2x, 2y, 0, 2, 0); never formed per point: (θ, V0 θ) = |Jᵀθ|² and V0 v = J (Jᵀ v).
inline double theta_v0_theta(const Vector6d& t, double x, double y) {
  const double gx = t[0] * x + t[1] * y + t[3], gy = t[1] * x + t[2] * y + t[4];
  return 4 * (gx * gx + gy * gy);
}

/// Σ c_α V0[ξ_α] is V0 of the c-weighted moments: V0 is linear in (x², xy, y², x, y, 1).
struct Moments {
  double xx = 0, xy = 0, yy = 0, x = 0, y = 0, one = 0;
  void add(double c, double px, double py) {
    xx += c * px * px, xy += c * px * py, yy += c * py * py, x += c * px, y += c * py, one += c;
  }
  Matrix6d v0() const {
    Matrix6d V = Matrix6d::Zero();
    V(0, 0) = xx, V(0, 1) = xy, V(0, 3) = x;
    V(1, 1) = xx + yy, V(1, 2) = xy, V(1, 3) = y, V(1, 4) = x;
    V(2, 2) = yy, V(2, 4) = y;
    V(3, 3) = one, V(4, 4) = one;
    V = V.selfadjointView<Eigen::Upper>();
    return 4 * V;
  }
};

/// Σ W ξξᵀ from the 15 weighted monomials of degree <= 4: about a third of the work of 100
/// rank-one 6x6 updates, which is what keeps `hyper` inside its time budget.
struct Moments4 {
  double x4 = 0, x3y = 0, x2y2 = 0, xy3 = 0, y4 = 0, x3 = 0, x2y = 0, xy2 = 0, y3 = 0, x2 = 0, xy = 0, y2 = 0, x = 0,
         y = 0, one = 0;
  void add(double W, double px, double py) {
    const double a = W * px, b = W * py, aa = a * px, ab = a * py, bb = b * py;
    one += W, x += a, y += b, x2 += aa, xy += ab, y2 += bb;
    x3 += aa * px, x2y += aa * py, xy2 += ab * py, y3 += bb * py;
    x4 += aa * px * px, x3y += aa * px * py, x2y2 += aa * py * py, xy3 += ab * py * py, y4 += bb * py * py;
  }
  Matrix6d matrix() const {  // ξ = (x², 2xy, y², 2x, 2y, 1)
    Matrix6d M;
    M << x4, 2 * x3y, x2y2, 2 * x3, 2 * x2y, x2,  //
        2 * x3y, 4 * x2y2, 2 * xy3, 4 * x2y, 4 * xy2, 2 * xy,  //
        x2y2, 2 * xy3, y4, 2 * xy2, 2 * y3, y2,  //
        2 * x3, 4 * x2y, 2 * xy2, 4 * x2, 4 * xy, 2 * x,  //
        2 * x2y, 4 * xy2, 2 * y3, 4 * xy, 4 * y2, 2 * y,  //
        x2, 2 * xy, y2, 2 * x, 2 * y, one;
    return M;
  }
};

inline double sign_aligned_distance(const Vector6d& a, const Vector6d& b) {
  return std::min((a - b).norm(), (a + b).norm());
}

/// Pseudo-inverse of P M P (P = I - θθᵀ), rank 5: the form of [K96]'s covariance. Adding θθᵀ
/// makes it invertible; subtracting it again removes the θ direction.
Matrix6d projected_pinv(const Matrix6d& M, const Vector6d& theta) {
  const Matrix6d P = Matrix6d::Identity() - theta * theta.transpose();
  const Matrix6d tt = theta * theta.transpose();
  Matrix6d A = P * M * P + tt;
  A = 0.5 * (A + A.transpose());
  return Matrix6d(A.ldlt().solve(Matrix6d::Identity())) - tt;
}

/// Pseudo-inverse of M truncated to rank 5 ([K12] M_5⁻): drop the smallest eigenvalue.
Matrix6d truncated_pinv(const Eigen::SelfAdjointEigenSolver<Matrix6d>& es) {
  Matrix6d R = Matrix6d::Zero();
  for (int i = 1; i < 6; ++i) R += es.eigenvectors().col(i) * es.eigenvectors().col(i).transpose() / es.eigenvalues()[i];
  return R;
}

/// Nθ = μMθ for the μ of largest |μ|, i.e. Mθ = λNθ for the λ nearest 0 ([K12]: N may be
/// indefinite, M is positive definite for noisy data). Cholesky reduction to a 6x6 symmetric
/// eigenproblem. Returns false if M is not numerically positive definite.
bool solve_pencil(const Matrix6d& M, const Matrix6d& N, Vector6d& theta) {
  const Eigen::LLT<Matrix6d> llt(M);
  if (llt.info() != Eigen::Success) return false;
  Matrix6d C = llt.matrixL().solve(Matrix6d(llt.matrixL().solve(N).transpose()));
  C = 0.5 * (C + C.transpose());
  const Eigen::SelfAdjointEigenSolver<Matrix6d> es(C);
  if (es.info() != Eigen::Success) return false;
  int k = 0;
  es.eigenvalues().cwiseAbs().maxCoeff(&k);
  theta = llt.matrixU().solve(es.eigenvectors().col(k));
  const double nrm = theta.norm();
  if (!(nrm > 0) || !std::isfinite(nrm)) return false;
  theta /= nrm;
  return true;
}

/// The pencil's eigenvector by Rayleigh-quotient iteration from a guess: λ = (θ,Mθ)/(θ,Nθ),
/// θ ← (M - λN)⁻¹ Nθ, cubic convergence at one 6x6 LDLT a step instead of a Cholesky reduction
/// and an eigen-decomposition. RQI may land on another eigenpair, so the answer is accepted
/// only if Sylvester's law of inertia certifies it: with M positive definite the number of
/// μ_i = 1/λ_i above c is the number of positive eigenvalues of N - cM, so for c = |μ̂|(1 + ε)
/// N - cM must be negative and N + cM positive semidefinite (no |μ_i| beyond |μ̂|). Returns
/// false (the caller falls back to solve_pencil) otherwise.
bool refine_pencil(const Matrix6d& M, const Matrix6d& N, const Vector6d& start, Vector6d& theta) {
  Vector6d t = start.normalized();
  for (int k = 0; k < 5; ++k) {
    const Vector6d Nt = N * t;
    const double tNt = t.dot(Nt);
    if (!(std::abs(tNt) > 0)) return false;
    const Matrix6d A = M - (t.dot(M * t) / tNt) * N;
    Vector6d x = A.ldlt().solve(Nt);
    const double nrm = x.norm();
    if (!(nrm > 0) || !std::isfinite(nrm)) break;  // A singular: t is already the eigenvector
    x /= nrm;
    if (x.dot(t) < 0) x = -x;
    const double moved = (x - t).norm();
    t = x;
    if (moved < 1e-10) break;  // cubic: the next step would be at rounding level
  }
  const double tNt = t.dot(N * t), tMt = t.dot(M * t);
  const double res = (M * t - (tMt / tNt) * (N * t)).norm();
  if (!std::isfinite(res) || res > 1e-10 * M.norm()) return false;
  const double c = std::abs(tNt / tMt) * (1 + 1e-8);
  const Eigen::LDLT<Matrix6d> above(N - c * M), below(N + c * M);
  if (above.info() != Eigen::Success || below.info() != Eigen::Success) return false;
  if ((above.vectorD().array() > 0).any() || (below.vectorD().array() < 0).any()) return false;
  theta = t;
  return true;
}

// ------------------------------------------------------------------ input checks and frame

Data make_data(const Eigen::Ref<const PointsXY>& pts, const double* w, Eigen::Index nw, int min_points,
               const char* what) {
  const Eigen::Index n = pts.rows();
  if (w && nw != n)
    throw InvalidInput("fit_conic: weights has " + std::to_string(nw) + " entries for " + std::to_string(n) + " points");
  double sw = 0, sx = 0, sy = 0, amax = 0;
  int npos = 0;
  for (Eigen::Index i = 0; i < n; ++i) {
    const double x = pts(i, 0), y = pts(i, 1), wi = w ? w[i] : 1.0;
    if (!std::isfinite(x) || !std::isfinite(y))
      throw InvalidInput("fit_conic: point " + std::to_string(i) + " is not finite (NaN or inf)");
    if (!std::isfinite(wi) || wi < 0)
      throw InvalidInput("fit_conic: weight " + std::to_string(i) + " is negative or not finite");
    amax = std::max({amax, std::abs(x), std::abs(y)});
    if (wi > 0) ++npos, sw += wi, sx += wi * x, sy += wi * y;
  }
  if (npos < min_points)
    throw InvalidInput(std::string("fit_conic: ") + what + " needs at least " + std::to_string(min_points) +
                       " points with positive weight, got " + std::to_string(npos));
  if (amax > 1e100) throw InvalidInput("fit_conic: coordinates beyond 1e100 (would overflow the conic coefficients)");
  Data d{pts, w, {sx / sw, sy / sw, 1.0}, 1.0, npos};
  double ss = 0, sxx = 0, sxy = 0, syy = 0;
  for (Eigen::Index i = 0; i < n; ++i) {
    const double wi = d.weight(i);
    if (wi <= 0) continue;
    const double dx = pts(i, 0) - d.f.cx, dy = pts(i, 1) - d.f.cy;
    sxx += wi * dx * dx, sxy += wi * dx * dy, syy += wi * dy * dy;
  }
  ss = (sxx + syy) / sw;
  const double s = std::sqrt(ss);
  if (!(s > 1e-10 * amax) || !(s > 0))
    throw InvalidInput("fit_conic: the points' spread is zero or below 1e-10 of their magnitude "
                       "(all points coincide, or precision is lost to the offset)");
  // Collinear: the 2x2 scatter is singular (its smaller eigenvalue vanishes relative to its trace).
  const double tr = sxx + syy, det = sxx * syy - sxy * sxy;
  if (det <= 1e-24 * tr * tr) throw InvalidInput("fit_conic: the points are collinear; no conic is determined");
  d.f.s = s;
  d.inv_s = 1.0 / s;
  return d;
}

/// Count distinct points (only called to word an error message: sorting is not on the hot path).
int count_distinct(const Data& d) {
  std::vector<std::pair<double, double>> v;
  for (Eigen::Index i = 0; i < d.p.rows(); ++i)
    if (d.weight(i) > 0) v.emplace_back(d.p(i, 0), d.p(i, 1));
  std::sort(v.begin(), v.end());
  return static_cast<int>(std::unique(v.begin(), v.end()) - v.begin());
}

/// M = (1/N) Σ W_α ξξᵀ with W_α = w_α / (θ, V0 θ) (or w_α when theta is null).
Matrix6d weighted_moment(const Data& d, const Vector6d* theta) {
  Moments4 m;
  for (Eigen::Index i = 0; i < d.p.rows(); ++i) {
    const double wi = d.weight(i);
    if (wi <= 0) continue;
    const double x = d.x(i), y = d.y(i);
    m.add(theta ? wi / theta_v0_theta(*theta, x, y) : wi, x, y);
  }
  return m.matrix() / d.n;
}

/// Exact data: the smallest right singular vector of the (weighted) N x 6 design matrix. QR then
/// a 6x6 SVD keeps the accuracy that the squared condition number of M would lose — noise-free
/// ±30° arcs need it for 1e-9 recovery.
Vector6d exact_null_vector(const Data& d) {
  Eigen::MatrixXd X = Eigen::MatrixXd::Zero(std::max(d.n, 6), 6);  // zero rows pad N = 5 to a square R
  Eigen::Index r = 0;
  for (Eigen::Index i = 0; i < d.p.rows(); ++i) {
    const double wi = d.weight(i);
    if (wi <= 0) continue;
    X.row(r++) = std::sqrt(wi) * xi_of(d.x(i), d.y(i)).transpose();
  }
  const Eigen::HouseholderQR<Eigen::MatrixXd> qr(X);
  const Matrix6d R = qr.matrixQR().topRows(6).triangularView<Eigen::Upper>();
  const Eigen::JacobiSVD<Matrix6d> svd(R, Eigen::ComputeFullV);
  return svd.matrixV().col(5).normalized();
}

/// Monomials x^p y^q ordered by degree, then q: index d(d+1)/2 + q with d = p + q (0: 1, 1: x,
/// 2: y, 3: x², ..., 27: y⁶). kMonoAdd.t[a][b] is the index of the product of monomials a and b
/// (-1 beyond degree 6).
struct MonoAdd {
  int t[28][28];
  constexpr MonoAdd() : t{} {
    int p[28] = {}, q[28] = {};
    for (int d = 0, m = 0; d <= 6; ++d)
      for (int k = 0; k <= d; ++k, ++m) p[m] = d - k, q[m] = k;
    for (int a = 0; a < 28; ++a)
      for (int b = 0; b < 28; ++b) {
        const int d = p[a] + p[b] + q[a] + q[b];
        t[a][b] = d > 6 ? -1 : d * (d + 1) / 2 + q[a] + q[b];
      }
  }
};
constexpr MonoAdd kMonoAdd{};
inline int mono_add(int a, int b) { return kMonoAdd.t[a][b]; }

struct Core {
  Vector6d theta;
  int iterations = 0;
  bool converged = true;
  bool exact = false;
};

// ------------------------------------------------------------------ algebraic methods

/// Renormalization family ([K96], [K12] procedure): W ← 1/(θ, V0θ), solve Mθ = λNθ for λ ≈ 0.
///   Taubin:           N = mean V0[ξ], one pass with W = 1
///   renormalization:  N = mean W V0[ξ], iterated
///   hyper:            N = mean W (V0 + 2S[ξeᵀ]) - (1/N²) Σ W² ((ξ,M⁻ξ) V0 + 2S[V0 M⁻ ξξᵀ]),
///                     iterated ([K12] eq. for hyper-renormalization; first pass = hyper-LS)
Core renormalization_family(const Data& d, ConicMethod method, const ConicFitOptions& o, const Vector6d& init,
                            const Eigen::SelfAdjointEigenSolver<Matrix6d>& es0) {
  // Structure-of-arrays copy of the normalised points, made once per fit: every pass is then a
  // few vectorised array expressions over contiguous columns (the hot path of `hyper`; Eigen's
  // general 6 x N x 6 product spends more time packing than multiplying at N = 100).
  using Col = Eigen::Array<double, Eigen::Dynamic, 1>;
  using Cols = Eigen::Array<double, Eigen::Dynamic, 6>;
  Col X(d.n), Y(d.n), Wt(d.n);
  for (Eigen::Index i = 0, k = 0; i < d.p.rows(); ++i)
    if (d.weight(i) > 0) X[k] = d.x(i), Y[k] = d.y(i), Wt[k] = d.weight(i), ++k;
  Cols Xi(d.n, 6);
  Xi.col(0) = X * X, Xi.col(1) = 2 * X * Y, Xi.col(2) = Y * Y, Xi.col(3) = 2 * X, Xi.col(4) = 2 * Y;
  Xi.col(5).setOnes();
  // Monomials 1, x, y, x², xy, y², x³, x²y, xy², y³, x⁴, x³y, x²y², xy³, y⁴: every sum below is a
  // weighted moment of these, which costs a third of the 6x6 outer products it replaces.
  Eigen::Array<double, Eigen::Dynamic, 15> mono(d.n, 15);
  mono.col(0).setOnes(), mono.col(1) = X, mono.col(2) = Y;
  mono.col(3) = X * X, mono.col(4) = X * Y, mono.col(5) = Y * Y;
  mono.col(6) = mono.col(3) * X, mono.col(7) = mono.col(3) * Y, mono.col(8) = mono.col(5) * X, mono.col(9) = mono.col(5) * Y;
  mono.col(10) = mono.col(6) * X, mono.col(11) = mono.col(6) * Y, mono.col(12) = mono.col(7) * Y;
  mono.col(13) = mono.col(8) * Y, mono.col(14) = mono.col(9) * Y;
  // Hyper also needs the 28 moments of degree <= 6 of one weight per pass (see below).
  const bool hyper = method == ConicMethod::Hyper;
  Eigen::Array<double, Eigen::Dynamic, 13> mono6;
  if (hyper) {
    mono6.resize(d.n, 13);
    for (int q = 0; q <= 5; ++q) mono6.col(q) = mono.col(10 + std::min(q, 4)) * (q < 5 ? X : Y);  // degree 5
    for (int q = 0; q <= 6; ++q) mono6.col(6 + q) = mono6.col(std::min(q, 5)) * (q < 6 ? X : Y);  // degree 6
  }
  auto moments = [&](const Col& w, int count, double* out) {
    for (int k = 0; k < count; ++k) out[k] = (w * mono.col(k)).sum();
  };
  // ξ_j = c_j m_{i_j}; x ξ_j = c_j m_{ix_j}; y ξ_j = c_j m_{iy_j}.
  static constexpr double xc[6] = {1, 2, 1, 2, 2, 1};
  static constexpr int xi_[6] = {3, 4, 5, 1, 2, 0}, ix[6] = {6, 7, 8, 3, 4, 1}, iy[6] = {7, 8, 9, 4, 5, 2};
  Col iq = Col::Ones(d.n), Wv(d.n);
  const double inv_n = 1.0 / d.n;

  Core c;
  c.theta = init;
  const bool iterate = method != ConicMethod::Taubin;
  Vector6d prev = Vector6d::Zero();
  c.converged = !iterate;
  for (int it = 0; it < (iterate ? o.max_iterations : 1); ++it) {
    const bool first = it == 0;
    if (!first) {  // 1/(θ, V0θ): the renormalization weights
      const Vector6d& t = c.theta;
      const Col gx = t[0] * X + t[1] * Y + t[3], gy = t[1] * X + t[2] * Y + t[4];
      if (hyper) {
        // Hyper: V0 of the weight at each point's first-order foot on the current conic,
        // p̂ = p - (ξ,θ) g / (2|g|²), not at the noisy point. With V0 at the noisy point the
        // weight is correlated with that point's own residual, E[ΔW (Δξ,θ)] = O(σ²) for every
        // point, an O(σ²) bias that [K12]'s N (derived with V0 at true positions) does not
        // remove: measured on a ±90° arc of a 37.5 mm circle at σ = 1 mm, N = 100, Hotelling
        // T² of the mean error 426 with noisy-point weights, 2.5 with foot-point weights.
        const Col k = (Xi.col(0) * t[0] + Xi.col(1) * t[1] + Xi.col(2) * t[2] + Xi.col(3) * t[3] +
                       Xi.col(4) * t[4] + t[5]) / (2 * (gx.square() + gy.square()));
        const Col xh = X - k * gx, yh = Y - k * gy;
        iq = 0.25 / ((t[0] * xh + t[1] * yh + t[3]).square() + (t[1] * xh + t[2] * yh + t[4]).square());
      } else {
        iq = 0.25 / (gx.square() + gy.square());
      }
    }
    // Heteroscedastic form: V0' = V0/w, W = w/(θ, V0θ); so W V0' = V0/(θ,V0θ) (= V0 on pass 1).
    Wv = Wt * iq;
    double w4[15], q2[6];
    moments(Wv, 15, w4);
    Moments4 mm;
    mm.one = w4[0], mm.x = w4[1], mm.y = w4[2], mm.x2 = w4[3], mm.xy = w4[4], mm.y2 = w4[5];
    mm.x3 = w4[6], mm.x2y = w4[7], mm.xy2 = w4[8], mm.y3 = w4[9];
    mm.x4 = w4[10], mm.x3y = w4[11], mm.x2y2 = w4[12], mm.xy3 = w4[13], mm.y4 = w4[14];
    const Matrix6d M = mm.matrix() * inv_n;
    moments(iq, 6, q2);
    Moments mv;
    mv.one = q2[0], mv.x = q2[1], mv.y = q2[2], mv.xx = q2[3], mv.xy = q2[4], mv.yy = q2[5];
    Matrix6d N = mv.v0() * inv_n;
    if (hyper) {
      // mean W ξ e'ᵀ with e' = e/w: Σ ξ/q, whose entries are the 1/q-weighted moments of mv.
      const Vector6d t = (Vector6d() << mv.xx, 2 * mv.xy, mv.yy, 2 * mv.x, 2 * mv.y, mv.one).finished() * inv_n;
      N += t * kE.transpose() + kE * t.transpose();
      // M_5⁻: truncated pseudo-inverse. The first pass reuses the eigen-decomposition of the
      // unweighted M; later passes project out the current θ (the same rank-5 inverse to O(σ),
      // which is the order at which it enters N, and one 6x6 LDLT instead of an eigen-solve).
      const Matrix6d Mi = first ? truncated_pinv(es0) : projected_pinv(M, c.theta);
      // The correction terms are sums over points of c_α = W_α² V0' (= w/q²) times polynomials
      // in (x, y) whose coefficients are entries of M⁻: (ξ, M⁻ξ) has degree 4 and V0[ξ] M⁻ξ
      // degree 3, and they are taken against monomials of degree <= 2 and <= 3. So all of it
      // is a linear map of the 28 c-weighted moments of degree <= 6: one pass over the points
      // instead of forming M⁻ξ_α for every point (half the work of a hyper pass at N = 100).
      const Col c2 = Wt * iq * iq;
      double Mc[28];
      moments(c2, 15, Mc);
      for (int k = 0; k < 13; ++k) Mc[15 + k] = (c2 * mono6.col(k)).sum();
      // r6[l] = Σ c (ξ, M⁻ξ) m_l = Σ_jk M⁻_jk c_j c_k Mc[ξ_j + ξ_k + m_l] (exponents add)
      double A[10], B[10], r6[6];
      for (int l = 0; l < 6; ++l) {
        double acc = 0;
        for (int j = 0; j < 6; ++j)
          for (int k = 0; k < 6; ++k) acc += Mi(j, k) * xc[j] * xc[k] * Mc[mono_add(mono_add(xi_[j], xi_[k]), l)];
        r6[l] = acc;
      }
      // a = 2c (x (M⁻ξ)_0 + y (M⁻ξ)_1 + (M⁻ξ)_3), b = 2c (x (M⁻ξ)_1 + y (M⁻ξ)_2 + (M⁻ξ)_4):
      // the two rows of Jᵀ M⁻ξ; A[m], B[m] their moments against m of degree <= 3.
      for (int m = 0; m < 10; ++m) {
        double a = 0, b = 0;
        for (int k = 0; k < 6; ++k) {
          const int e = mono_add(xi_[k], m);
          const double mx = Mc[mono_add(e, 1)], my = Mc[mono_add(e, 2)], m1 = Mc[e];
          a += xc[k] * (Mi(k, 0) * mx + Mi(k, 1) * my + Mi(k, 3) * m1);
          b += xc[k] * (Mi(k, 1) * mx + Mi(k, 2) * my + Mi(k, 4) * m1);
        }
        A[m] = 2 * a, B[m] = 2 * b;
      }
      // S = Σ v ξᵀ with v = V0 M⁻ξ = (2xa, 2(ya + xb), 2yb, 2a, 2b, 0): moments of a and b.
      Matrix6d S = Matrix6d::Zero();
      for (int j = 0; j < 6; ++j) {
        const double cj = 2 * xc[j];
        S(0, j) = cj * A[ix[j]], S(1, j) = cj * (A[iy[j]] + B[ix[j]]), S(2, j) = cj * B[iy[j]];
        S(3, j) = cj * A[xi_[j]], S(4, j) = cj * B[xi_[j]];
      }
      Moments m2;
      m2.one = r6[0], m2.x = r6[1], m2.y = r6[2], m2.xx = r6[3], m2.xy = r6[4], m2.yy = r6[5];
      N -= (m2.v0() + S + S.transpose()) * (inv_n * inv_n);
    }
    Vector6d th;
    // Start: the previous pass, or on the first pass the smallest eigenvector of M (the LS fit).
    const Vector6d start = first ? Vector6d(es0.eigenvectors().col(0)) : c.theta;
    if (!refine_pencil(M, N, start, th) && !solve_pencil(M, N, th)) {
      c.theta = exact_null_vector(d);
      c.exact = true;
      c.iterations = it + 1;
      c.converged = true;
      return c;
    }
    c.theta = th;
    c.iterations = it + 1;
    if (!first && sign_aligned_distance(th, prev) < o.tolerance) {
      c.converged = true;
      break;
    }
    prev = th;
  }
  return c;
}

/// FNS [CBH00] in the form of [K16] procedure 2.5: X = M - L with L = (1/N) Σ W² (ξ,θ)² V0',
/// θ ← unit eigenvector of X for its smallest eigenvalue; converges to the minimum of the
/// Sampson error J = (1/N) Σ W (ξ,θ)². `xi_at(i)` gives ξ (the data or [K16]'s modified ξ*),
/// `pt_at(i)` the point at which V0 is evaluated.
template <class XiAt, class PtAt>
Core fns(const Data& d, XiAt xi_at, PtAt pt_at, const Vector6d& init, const ConicFitOptions& o) {
  Core c;
  c.theta = init;
  c.converged = false;
  for (int it = 0; it < o.max_iterations; ++it) {
    Matrix6d M = Matrix6d::Zero();
    Moments L;  // (FNS also runs on [K16]'s ξ*, which is not ξ of a point: outer products here)
    for (Eigen::Index i = 0; i < d.p.rows(); ++i) {
      const double wi = d.weight(i);
      if (wi <= 0) continue;
      const Eigen::Vector2d pt = pt_at(i);
      const Vector6d xi = xi_at(i);
      const double q = theta_v0_theta(c.theta, pt.x(), pt.y()), r = xi.dot(c.theta);
      M.noalias() += (wi / q * xi) * xi.transpose();
      L.add(wi * r * r / (q * q), pt.x(), pt.y());  // W² (ξ,θ)² V0' with W = w/q, V0' = V0/w
    }
    const Matrix6d X = (M - L.v0()) / d.n;
    const Eigen::SelfAdjointEigenSolver<Matrix6d> es(X);
    const Vector6d th = es.eigenvectors().col(0);
    c.iterations = it + 1;
    const double moved = sign_aligned_distance(th, c.theta);
    c.theta = th.dot(c.theta) < 0 ? Vector6d(-th) : th;
    if (moved < o.tolerance) {
      c.converged = true;
      break;
    }
  }
  return c;
}

Core fns_data(const Data& d, const Vector6d& init, const ConicFitOptions& o) {
  return fns(
      d, [&](Eigen::Index i) { return xi_of(d.x(i), d.y(i)); },
      [&](Eigen::Index i) { return Eigen::Vector2d(d.x(i), d.y(i)); }, init, o);
}

/// Geometric distance minimisation (maximum likelihood), [K16] procedure 3.2: FNS on the
/// modified ξ* of the current foot points (x̂, ŷ) until the squared distances E stop changing.
Core geometric(const Data& d, const Vector6d& init, const ConicFitOptions& o, std::vector<double>& dist2) {
  const Eigen::Index n = d.p.rows();
  std::vector<double> xh(n), yh(n), xt(n, 0.0), yt(n, 0.0);
  for (Eigen::Index i = 0; i < n; ++i) xh[i] = d.x(i), yh[i] = d.y(i);
  Core c;
  c.theta = init;
  c.converged = false;
  double E0 = std::numeric_limits<double>::infinity();
  auto xi_star = [&](Eigen::Index i) {
    const double x = xh[i], y = yh[i], u = xt[i], v = yt[i];
    Vector6d r;
    r << x * x + 2 * x * u, 2 * (x * y + y * u + x * v), y * y + 2 * y * v, 2 * (x + u), 2 * (y + v), 1;
    return r;
  };
  auto foot = [&](Eigen::Index i) { return Eigen::Vector2d(xh[i], yh[i]); };
  for (int it = 0; it < o.max_iterations; ++it) {
    const Vector6d before = c.theta;
    const Core f = fns(d, xi_star, foot, c.theta, o);
    c.theta = f.theta;
    c.iterations += f.iterations;
    double E = 0;
    const Vector6d& t = c.theta;
    for (Eigen::Index i = 0; i < n; ++i) {
      const double x = xh[i], y = yh[i];
      const double gx = t[0] * x + t[1] * y + t[3], gy = t[1] * x + t[2] * y + t[4];
      const double k = xi_star(i).dot(t) / (2 * (gx * gx + gy * gy));  // 2(ξ*,θ)/(θ,V0θ)
      xt[i] = k * gx, yt[i] = k * gy;
      xh[i] = d.x(i) - xt[i], yh[i] = d.y(i) - yt[i];
      if (d.weight(i) > 0) E += d.weight(i) * (xt[i] * xt[i] + yt[i] * yt[i]);
    }
    if (it > 0 && (sign_aligned_distance(before, c.theta) < o.tolerance || std::abs(E - E0) <= 1e-12 * E0)) {
      c.converged = f.converged;
      break;
    }
    E0 = E;
  }
  dist2.assign(n, 0.0);
  for (Eigen::Index i = 0; i < n; ++i) dist2[i] = xt[i] * xt[i] + yt[i] * yt[i];
  return c;
}

// ------------------------------------------------------------------ circle

struct CircleFit {
  Eigen::Vector3d p;  // centre a, b and radius r in the normalised frame
  Eigen::Matrix3d H;  // Gauss-Newton normal matrix Jᵀ W J at the solution
  double cost = 0;    // Σ w (|p - c| - r)²
  int iterations = 0;
  bool converged = false;
};

/// Algebraic circle (Kåsa 1976: linear least squares of x²+y²+Dx+Ey+F) as the start, then
/// Levenberg-Marquardt on the orthogonal distances |p - c| - r (the ML circle). With a known
/// radius only the centre moves: the 2-parameter fit that the calibre makes possible.
CircleFit fit_circle(const Data& d, double known_r, const ConicFitOptions& o) {
  Eigen::Matrix3d A = Eigen::Matrix3d::Zero();
  Eigen::Vector3d b = Eigen::Vector3d::Zero();
  for (Eigen::Index i = 0; i < d.p.rows(); ++i) {
    const double wi = d.weight(i);
    if (wi <= 0) continue;
    const Eigen::Vector3d u(d.x(i), d.y(i), 1.0);
    A += wi * u * u.transpose();
    b -= wi * (u[0] * u[0] + u[1] * u[1]) * u;
  }
  const Eigen::Vector3d k = A.ldlt().solve(b);
  CircleFit c;
  c.p << -k[0] / 2, -k[1] / 2, std::sqrt(std::max(0.0, k[0] * k[0] / 4 + k[1] * k[1] / 4 - k[2]));
  const bool fixed = std::isfinite(known_r);
  if (fixed) {
    // Move the Kåsa centre along the line from the points' centroid (the normalised origin) so
    // that its radius becomes the known one: stays on the concave side of an arc.
    const double dc = c.p.head<2>().norm();
    if (dc > 1e-12) c.p.head<2>() *= std::max(0.0, dc + known_r - c.p[2]) / dc;
    c.p[2] = known_r;
  }
  const int np = fixed ? 2 : 3;
  auto evaluate = [&](const Eigen::Vector3d& p, Eigen::Matrix3d* H, Eigen::Vector3d* g) {
    double cost = 0;
    if (H) H->setZero(), g->setZero();
    for (Eigen::Index i = 0; i < d.p.rows(); ++i) {
      const double wi = d.weight(i);
      if (wi <= 0) continue;
      const double dx = d.x(i) - p[0], dy = d.y(i) - p[1], rho = std::hypot(dx, dy);
      const double res = rho - p[2];
      cost += wi * res * res;
      if (H) {
        const Eigen::Vector3d J = rho > 0 ? Eigen::Vector3d(-dx / rho, -dy / rho, -1.0) : Eigen::Vector3d(0, 0, -1);
        *H += wi * J * J.transpose();
        *g += wi * res * J;
      }
    }
    return cost;
  };
  double lambda = 1e-3;
  Eigen::Matrix3d H;
  Eigen::Vector3d g;
  c.cost = evaluate(c.p, &H, &g);
  for (int it = 0; it < o.max_iterations; ++it) {
    c.iterations = it + 1;
    Eigen::Matrix3d Hd = H.topLeftCorner(3, 3);
    for (int j = 0; j < np; ++j) Hd(j, j) *= 1 + lambda;
    Eigen::Vector3d step = Eigen::Vector3d::Zero();
    step.head(np) = -Hd.topLeftCorner(np, np).ldlt().solve(g.head(np));
    const Eigen::Vector3d trial = c.p + step;
    const double cost = evaluate(trial, nullptr, nullptr);
    if (cost <= c.cost) {
      c.p = trial;
      c.cost = cost;
      evaluate(c.p, &H, &g);
      lambda = std::max(lambda / 10, 1e-12);
      if (step.norm() < o.tolerance * (1 + c.p.norm())) {
        c.converged = true;
        break;
      }
    } else {
      lambda *= 10;
      if (lambda > 1e12) {  // no decrease possible: at the minimum to machine precision
        c.converged = true;
        break;
      }
    }
  }
  c.H = H;
  return c;
}

// ------------------------------------------------------------------ results

/// Kanatani-form θ of the normalised frame -> A..F of the input frame (multiplied by s²):
/// a(x-cx)² + 2b(x-cx)(y-cy) + c(y-cy)² + 2ds(x-cx) + 2es(y-cy) + fs².
Matrix6d to_input_frame(const Frame& f) {
  const double X = f.cx, Y = f.cy, s = f.s;
  Matrix6d T = Matrix6d::Zero();
  T(0, 0) = 1;
  T(1, 1) = 2;
  T(2, 2) = 1;
  T(3, 0) = -2 * X, T(3, 1) = -2 * Y, T(3, 3) = 2 * s;
  T(4, 1) = -2 * X, T(4, 2) = -2 * Y, T(4, 4) = 2 * s;
  T(5, 0) = X * X, T(5, 1) = 2 * X * Y, T(5, 2) = Y * Y, T(5, 3) = -2 * s * X, T(5, 4) = -2 * s * Y, T(5, 5) = s * s;
  return T;
}

/// The sign rule of Conic::coeffs.
double sign_of(const Vector6d& u) {
  const double ac = u[0] + u[2];
  if (std::abs(ac) > 1e-12 * u.norm()) return ac > 0 ? 1.0 : -1.0;
  for (int i = 0; i < 6; ++i)
    if (std::abs(u[i]) > 1e-12 * u.norm()) return u[i] > 0 ? 1.0 : -1.0;
  return 1.0;
}

/// Type and geometry from the Kanatani-form θ (unit norm) of a frame with O(1) coordinates,
/// where fixed tolerances are meaningful.
void geometry(const Vector6d& t, const Frame& f, Conic& out) {
  const double a = t[0], b = t[1], c = t[2], dd = t[3], e = t[4], ff = t[5];
  const double det2 = a * c - b * b;
  Eigen::Matrix3d Q;
  Q << a, b, dd, b, c, e, dd, e, ff;
  const double det3 = Q.determinant();
  constexpr double tol = 1e-12;
  out.is_ellipse = false;
  if (std::abs(det3) < tol) {
    out.type = ConicType::Degenerate;
    return;
  }
  if (std::abs(det2) < tol) {
    out.type = ConicType::Parabola;
    return;
  }
  const Eigen::Vector2d ctr = Eigen::Matrix2d((Eigen::Matrix2d() << a, b, b, c).finished()).inverse() * Eigen::Vector2d(-dd, -e);
  out.center = Eigen::Vector2d(ctr.x() * f.s + f.cx, ctr.y() * f.s + f.cy);
  if (det2 < 0) {
    out.type = ConicType::Hyperbola;
    return;
  }
  const double fc = ff + dd * ctr.x() + e * ctr.y();  // value at the centre
  if (fc * a >= 0) {  // imaginary ellipse: no real point
    out.type = ConicType::Degenerate;
    out.center.setConstant(kNaN);
    return;
  }
  out.type = ConicType::Ellipse;
  out.is_ellipse = true;
  // Eigenvalues of [[a, b], [b, c]]; the major axis belongs to the one of smaller magnitude.
  const double m = 0.5 * (a + c), r = std::hypot(0.5 * (a - c), b);
  const double l_big = m > 0 ? m + r : m - r, l_small = m > 0 ? m - r : m + r;
  out.axes = Eigen::Vector2d(std::sqrt(-fc / l_small), std::sqrt(-fc / l_big)) * f.s;
  if (r <= 1e-12 * std::abs(m)) {
    out.angle = 0.0;  // a circle: every direction is an axis
  } else {
    // Eigenvector of l_small: (b, l_small - a) or (l_small - c, b), whichever is better conditioned.
    Eigen::Vector2d v = std::abs(l_small - a) > std::abs(l_small - c) ? Eigen::Vector2d(b, l_small - a)
                                                                      : Eigen::Vector2d(l_small - c, b);
    double ang = std::atan2(v.y(), v.x());
    if (ang <= -M_PI / 2) ang += M_PI;
    if (ang > M_PI / 2) ang -= M_PI;
    out.angle = ang;
  }
}

/// Map the normalised-frame estimate (θ, V) to a Conic of the input frame: u = Tθ/|Tθ| with
/// covariance J V Jᵀ, J = (I - uuᵀ) T/|Tθ| (first-order propagation onto the unit sphere).
Conic finish(const Frame& f, Vector6d theta, const Matrix6d& V) {
  Conic out;
  theta.normalize();
  const Matrix6d T = to_input_frame(f);
  Vector6d u = T * theta;
  const double nrm = u.norm();
  u /= nrm;
  const double sg = sign_of(u);
  out.coeffs = sg * u;
  const Matrix6d J = (Matrix6d::Identity() - u * u.transpose()) * T / nrm;
  out.covariance = J * V * J.transpose();
  out.covariance = 0.5 * (out.covariance + out.covariance.transpose());
  geometry(sg * theta, f, out);
  return out;
}

Conic fit_impl(const Eigen::Ref<const PointsXY>& pts, const ConicFitOptions& o, const double* w, Eigen::Index nw) {
  if (o.max_iterations < 1) throw InvalidInput("fit_conic: max_iterations must be >= 1");
  if (!(o.tolerance > 0)) throw InvalidInput("fit_conic: tolerance must be > 0");
  if (!std::isnan(o.sigma) && !(o.sigma > 0 && std::isfinite(o.sigma)))
    throw InvalidInput("fit_conic: sigma must be a positive finite noise level (or unset)");
  const bool circle = o.method == ConicMethod::Circle;
  if (!circle && !std::isnan(o.radius)) throw InvalidInput("fit_conic: radius is only meaningful for method 'circle'");
  if (circle && !std::isnan(o.radius) && !(o.radius > 0 && std::isfinite(o.radius)))
    throw InvalidInput("fit_conic: radius must be a positive finite length (or unset for a free radius)");
  const Data d = make_data(pts, w, nw, circle ? 3 : 5, circle ? "a circle" : "a conic");
  const bool known_sigma = !std::isnan(o.sigma);
  const double sigma_n_known = o.sigma / d.f.s;
  // Geometry and covariance in input units, the residual noise level, the run's bookkeeping.
  auto result = [&](const Vector6d& theta, const Matrix6d& cov, double sigma2_est, int iterations, bool converged) {
    Conic out = finish(d.f, theta, cov);
    out.sigma = std::sqrt(sigma2_est) * d.f.s;
    out.iterations = iterations;
    out.converged = converged;
    out.method = o.method;
    out.num_points = d.n;
    return out;
  };

  if (circle) {
    const bool fixed = !std::isnan(o.radius);
    const CircleFit c = fit_circle(d, fixed ? o.radius / d.f.s : kNaN, o);
    const int k = fixed ? 2 : 3;
    const double s2_est = d.n > k ? c.cost / (d.n - k) : kNaN;
    const double s2 = known_sigma ? sigma_n_known * sigma_n_known : s2_est;
    Eigen::Matrix3d Vp = Eigen::Matrix3d::Zero();
    Vp.topLeftCorner(k, k) = s2 * Eigen::MatrixXd(c.H.topLeftCorner(k, k)).inverse();
    const double a = c.p[0], b = c.p[1], r = c.p[2];
    Vector6d th;
    th << 1, 0, 1, -a, -b, a * a + b * b - r * r;
    Eigen::Matrix<double, 6, 3> G = Eigen::Matrix<double, 6, 3>::Zero();  // ∂θ/∂(a, b, r)
    G(3, 0) = -1, G(5, 0) = 2 * a, G(4, 1) = -1, G(5, 1) = 2 * b, G(5, 2) = -2 * r;
    const double tn = th.norm();
    const Vector6d u = th / tn;
    const Matrix6d Jn = (Matrix6d::Identity() - u * u.transpose()) / tn;
    return result(th, Jn * G * Vp * G.transpose() * Jn.transpose(), s2_est, c.iterations, c.converged);
  }

  const Matrix6d M0 = weighted_moment(d, nullptr);
  const Eigen::SelfAdjointEigenSolver<Matrix6d> es0(M0);
  const auto& ev = es0.eigenvalues();
  const double big = ev[5];
  if (ev[1] <= 1e-15 * big) {
    const int distinct = count_distinct(d);
    if (distinct < 5)
      throw InvalidInput("fit_conic: only " + std::to_string(distinct) + " distinct points; a conic needs 5");
    throw InvalidInput("fit_conic: the points do not determine a unique conic (e.g. four or more on one line)");
  }
  Core core;
  if (ev[0] <= 1e-13 * big) {
    // Noise-free to double precision: every method's answer is the exact conic through the points.
    core.theta = exact_null_vector(d);
    core.exact = true;
  } else {
    switch (o.method) {
      case ConicMethod::LeastSquares:
        core.theta = es0.eigenvectors().col(0);
        core.iterations = 1;
        break;
      case ConicMethod::Taubin:
      case ConicMethod::Renormalization:
      case ConicMethod::Hyper:
        core = renormalization_family(d, o.method, o, Vector6d::Zero(), es0);
        break;
      case ConicMethod::FNS:
      case ConicMethod::Geometric: {
        const Core t = renormalization_family(d, ConicMethod::Taubin, o, Vector6d::Zero(), es0);
        core = fns_data(d, t.theta, o);
        core.iterations += t.iterations;
        break;
      }
      case ConicMethod::Circle:
        break;
    }
  }

  double sigma2_est = kNaN;
  std::vector<double> dist2;
  if (o.method == ConicMethod::Geometric && !core.exact) {
    const Core g = geometric(d, core.theta, o, dist2);
    core.theta = g.theta;
    core.iterations += g.iterations;
    core.converged = core.converged && g.converged;
    double E = 0;
    for (Eigen::Index i = 0; i < d.p.rows(); ++i) E += d.weight(i) * dist2[i];
    if (d.n > 5) sigma2_est = E / d.n / (1.0 - 5.0 / d.n);
  }
  // Reliability evaluation [K96]: V[θ] = σ²/N (P M P)⁻, with M at the estimate; σ² from the
  // residual J = (θ, Mθ) over the N - 5 degrees of freedom unless it was given.
  const Matrix6d M = weighted_moment(d, &core.theta);
  if (!std::isfinite(sigma2_est) && d.n > 5) sigma2_est = std::max(0.0, core.theta.dot(M * core.theta)) / (1.0 - 5.0 / d.n);
  const double s2 = known_sigma ? sigma_n_known * sigma_n_known : sigma2_est;
  const Matrix6d V = std::isfinite(s2) ? Matrix6d(s2 / d.n * projected_pinv(M, core.theta)) : Matrix6d::Constant(kNaN);
  return result(core.theta, V, sigma2_est, core.iterations, core.converged);
}

}  // namespace

// ------------------------------------------------------------------ public API

ConicMethod parse_conic_method(const std::string& name) {
  if (name == "ls") return ConicMethod::LeastSquares;
  if (name == "taubin") return ConicMethod::Taubin;
  if (name == "renormalization") return ConicMethod::Renormalization;
  if (name == "hyper") return ConicMethod::Hyper;
  if (name == "fns") return ConicMethod::FNS;
  if (name == "geometric") return ConicMethod::Geometric;
  if (name == "circle") return ConicMethod::Circle;
  throw InvalidInput("fit_conic: unknown method '" + name +
                     "' (expected ls, taubin, renormalization, hyper, fns, geometric, circle)");
}

std::string to_string(ConicMethod m) {
  switch (m) {
    case ConicMethod::LeastSquares: return "ls";
    case ConicMethod::Taubin: return "taubin";
    case ConicMethod::Renormalization: return "renormalization";
    case ConicMethod::Hyper: return "hyper";
    case ConicMethod::FNS: return "fns";
    case ConicMethod::Geometric: return "geometric";
    case ConicMethod::Circle: return "circle";
  }
  return "?";
}

std::string to_string(ConicType t) {
  switch (t) {
    case ConicType::Ellipse: return "ellipse";
    case ConicType::Hyperbola: return "hyperbola";
    case ConicType::Parabola: return "parabola";
    case ConicType::Degenerate: return "degenerate";
  }
  return "?";
}

Conic fit_conic(const Eigen::Ref<const PointsXY>& points, const ConicFitOptions& options) {
  return fit_impl(points, options, nullptr, 0);
}

Conic fit_conic(const Eigen::Ref<const PointsXY>& points, const ConicFitOptions& options,
                const Eigen::Ref<const Eigen::VectorXd>& weights) {
  return fit_impl(points, options, weights.data(), weights.size());
}

Matrix6d kcr_bound(const Vector6d& true_coeffs, const Eigen::Ref<const PointsXY>& true_points, double sigma) {
  if (!true_coeffs.allFinite() || !(true_coeffs.norm() > 0)) throw InvalidInput("kcr_bound: coefficients must be finite and non-zero");
  if (!(sigma >= 0 && std::isfinite(sigma))) throw InvalidInput("kcr_bound: sigma must be finite and >= 0");
  const Data d = make_data(true_points, nullptr, 0, 5, "the KCR bound");
  // The bound transforms covariantly (CRB), so evaluate it in the normalised frame and map it.
  const Matrix6d T = to_input_frame(d.f);
  const Vector6d theta = T.partialPivLu().solve(true_coeffs).normalized();
  const Matrix6d M = weighted_moment(d, &theta);
  const double s2 = (sigma / d.f.s) * (sigma / d.f.s);
  return finish(d.f, theta, s2 / d.n * projected_pinv(M, theta)).covariance;
}

Conic describe_conic(const Vector6d& coeffs) {
  if (!coeffs.allFinite() || !(coeffs.norm() > 0)) throw InvalidInput("describe_conic: coefficients must be finite and non-zero");
  // A..F are the Kanatani form of the frame (0, 0, s) with s chosen so that the conic's
  // coefficients are balanced: the geometry tolerances then work for any size.
  const double s = std::sqrt(std::max(std::abs(coeffs[5]), 1e-300) / std::max(std::abs(coeffs[0]) + std::abs(coeffs[2]), 1e-300));
  const double sc = (std::isfinite(s) && s > 1e-100 && s < 1e100 && coeffs[5] != 0) ? s : 1.0;
  Frame f{0, 0, sc};
  Vector6d t;
  t << coeffs[0] * sc * sc, coeffs[1] / 2 * sc * sc, coeffs[2] * sc * sc, coeffs[3] / 2 * sc, coeffs[4] / 2 * sc, coeffs[5];
  return finish(f, t, Matrix6d::Zero());
}

}  // namespace excavision
