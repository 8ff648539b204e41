// Conic fitting (paper Section 4.4): Kanatani's optimal conic fit and its family, with
// Kanatani's reliability evaluation (parameter covariance) and the KCR lower bound.
//
// References
//  [K96]  Y. Kanazawa, K. Kanatani, "Optimal conic fitting and reliability evaluation",
//         IEICE Trans. Inf. & Syst. E79-D(9), 1996.
//  [K12]  K. Kanatani, A. Al-Sharadqah, N. Chernov, Y. Sugaya, "Renormalization returns:
//         hyper-renormalization and its applications", ECCV 2012; and IPSJ TCVA 6, 2014.
//  [K16]  K. Kanatani, Y. Sugaya, Y. Kanazawa, "Ellipse fitting for computer vision:
//         implementation and applications", Morgan & Claypool 2016 (procedures 2.x, 3.x).
//  [CBH00] W. Chojnacki et al., "On the fitting of surfaces to data with covariances" (FNS).
#pragma once
#include <Eigen/Core>

#include <limits>
#include <string>

namespace excavision {

using Vector6d = Eigen::Matrix<double, 6, 1>;
using Matrix6d = Eigen::Matrix<double, 6, 6>;
/// N x 2 points (x, y), row-major so that a C-contiguous numpy array maps without a copy.
using PointsXY = Eigen::Matrix<double, Eigen::Dynamic, 2, Eigen::RowMajor>;

enum class ConicMethod {
  LeastSquares,     ///< "ls": algebraic least squares, min (ξ,θ)² on |θ| = 1
  Taubin,           ///< "taubin": Taubin 1991, Mθ = λNθ with N = mean V0[ξ]
  Renormalization,  ///< "renormalization": Kanatani 1993/[K96], iterated Mθ = λNθ
  Hyper,            ///< "hyper": hyper-renormalization [K12]
  FNS,              ///< "fns": fundamental numerical scheme [CBH00], minimises the Sampson error
  Geometric,        ///< "geometric": orthogonal-distance (ML) fit, [K16] procedure 3.2
  Circle,           ///< "circle": circle, free or known radius (Kåsa init + Gauss-Newton/LM)
};

enum class ConicType { Ellipse, Hyperbola, Parabola, Degenerate };

/// "ls", "taubin", "renormalization", "hyper", "fns", "geometric", "circle"; else InvalidInput.
ConicMethod parse_conic_method(const std::string& name);
std::string to_string(ConicMethod method);
std::string to_string(ConicType type);

struct ConicFitOptions {
  ConicMethod method = ConicMethod::Hyper;
  /// Known noise level (input units, isotropic, per coordinate). NaN: estimated from residuals.
  /// Used for the covariance and the hyper-accurate correction.
  double sigma = std::numeric_limits<double>::quiet_NaN();
  /// Circle only: known radius (input units). NaN: radius is fitted.
  double radius = std::numeric_limits<double>::quiet_NaN();
  int max_iterations = 100;
  /// Convergence when the unit parameter vector moves less than this between iterations. The
  /// iterations contract by a factor O(σ²) per pass, so the distance to the fixed point is far
  /// below this; 1e-6 is three orders under the statistical error of any realistic fit.
  double tolerance = 1e-6;
};

/// A fitted conic A x² + B xy + C y² + D x + E y + F = 0 in the input's units.
struct Conic {
  /// (A, B, C, D, E, F), unit norm; sign fixed so that A + C > 0 (for A + C = 0: the first
  /// non-zero coefficient is positive).
  Vector6d coeffs = Vector6d::Zero();
  ConicType type = ConicType::Degenerate;
  bool is_ellipse = false;
  /// Ellipse/hyperbola centre; NaN for a parabola or degenerate conic.
  Eigen::Vector2d center{std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::quiet_NaN()};
  /// Ellipse semi-axes (semi-major, semi-minor); NaN unless an ellipse.
  Eigen::Vector2d axes{std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::quiet_NaN()};
  /// Angle of the major axis from +x, radians in (-pi/2, pi/2]; 0 for a circle; NaN unless an ellipse.
  double angle = std::numeric_limits<double>::quiet_NaN();
  /// Estimated noise level (input units): sqrt of the residual energy over N - dof [K96].
  double sigma = std::numeric_limits<double>::quiet_NaN();
  /// Covariance of `coeffs` (6 x 6, rank 5: it lives in the tangent plane of the unit sphere
  /// at `coeffs`), Kanatani's reliability evaluation V = sigma²/N (P M P)⁻ [K96]; uses the
  /// known sigma when one was given, else the estimate. For "circle" it is the propagated
  /// covariance of the 3 (or 2) circle parameters.
  Matrix6d covariance = Matrix6d::Zero();
  int iterations = 0;
  /// False when the iteration hit max_iterations (the last iterate is returned). Happens on
  /// ill-posed data — e.g. arcs of ±15° with noise — where renormalization, FNS and ML can
  /// oscillate; on ±90° arcs of shell slices at σ <= 1 mm they converge in 3-9 passes.
  bool converged = false;
  ConicMethod method = ConicMethod::Hyper;
  int num_points = 0;
};

/// Fit a conic to N x 2 points. `weights` (optional, size N, >= 0, not all 0) scale each
/// point's information (inverse relative variance). Throws InvalidInput on degenerate input
/// (fewer than 5 points with positive weight — 3 for a circle —,
/// NaN/inf, collinear points, fewer than 5 distinct points, coordinates beyond 1e100, a spread
/// below 1e-10 of the coordinates' magnitude). A fit that is not an ellipse is returned as such.
Conic fit_conic(const Eigen::Ref<const PointsXY>& points, const ConicFitOptions& options = {});
Conic fit_conic(const Eigen::Ref<const PointsXY>& points, const ConicFitOptions& options,
                const Eigen::Ref<const Eigen::VectorXd>& weights);

/// KCR lower bound [K96, K12] on the covariance of any unbiased estimate of the conic
/// `true_coeffs` (A..F, any scale or sign) from the noise-free points `true_points` with
/// isotropic Gaussian noise `sigma`: sigma²/N (M̄)⁻ with M̄ = mean ξξᵀ/(θ, V0[ξ]θ), in the
/// parametrisation of Conic::coeffs (unit norm, same sign rule), 6 x 6 of rank 5.
Matrix6d kcr_bound(const Vector6d& true_coeffs, const Eigen::Ref<const PointsXY>& true_points, double sigma);

/// Geometry (type, centre, axes, angle) of A..F coefficients, returned as a Conic with
/// coeffs normalised and no fit statistics. Throws InvalidInput on a zero or non-finite vector.
Conic describe_conic(const Vector6d& coeffs);

}  // namespace excavision
