// Axis estimation, the paper's method (paper Section 4.4). See axis_paper.hpp for the steps.
// The implementation is deliberately literal: no robust loss, no known-radius circle, no outlier
// test on the ellipse centres — the paper has none, and issue 6 wants its failures reproduced.
#include "excavision/axis_paper.hpp"

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>

#include "excavision/errors.hpp"

namespace excavision {

std::string to_string(SliceStatus status) {
  switch (status) {
    case SliceStatus::Ellipse: return "ellipse";
    case SliceStatus::NotEllipse: return "not_ellipse";
    case SliceStatus::TooFewPoints: return "too_few_points";
    case SliceStatus::FitFailed: return "fit_failed";
  }
  return "unknown";
}

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
// A conic has 5 degrees of freedom: fewer points cannot determine one (issue 5's fit_conic
// rejects them too; checking first keeps that expected case out of the exception path).
constexpr int kMinConicPoints = 5;
constexpr long long kMaxSlices = 1000000;

struct Pca {
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  Eigen::Vector3d major = Eigen::Vector3d::UnitX();
  Eigen::Vector3d eigenvalues = Eigen::Vector3d::Zero();  // descending
};

// Inertial axis (paper 4.4: "the principal axis of inertia"): mean and the eigenvector of the
// largest eigenvalue of the scatter matrix.
Pca pca(const std::vector<Eigen::Vector3d>& p) {
  Pca out;
  for (const auto& x : p) out.mean += x;
  out.mean /= static_cast<double>(p.size());
  Eigen::Matrix3d c = Eigen::Matrix3d::Zero();
  for (const auto& x : p) {
    const Eigen::Vector3d d = x - out.mean;
    c.noalias() += d * d.transpose();
  }
  c /= static_cast<double>(p.size());
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(c);
  out.eigenvalues = es.eigenvalues().reverse();
  out.major = es.eigenvectors().col(2).normalized();
  return out;
}

// A deterministic sign for an undirected axis: the largest-magnitude component positive.
Eigen::Vector3d canonical_sign(const Eigen::Vector3d& a) {
  Eigen::Index i = 0;
  a.cwiseAbs().maxCoeff(&i);
  return a[i] < 0 ? Eigen::Vector3d(-a) : a;
}

void check_input(const std::vector<Eigen::Vector3d>& points, const Eigen::Vector3d& camera, double radius,
                 const AxisConfig& cfg) {
  if (points.empty()) throw InvalidInput("paper_axis: no points");
  for (std::size_t i = 0; i < points.size(); ++i)
    if (!points[i].allFinite()) {
      std::ostringstream s;
      s << "paper_axis: point " << i << " is not finite";
      throw InvalidInput(s.str());
    }
  if (!camera.allFinite()) throw InvalidInput("paper_axis: camera centre is not finite");
  if (!std::isfinite(radius) || radius <= 0.0)
    throw InvalidInput("paper_axis: radius_mm must be finite and > 0, got " + std::to_string(radius));
  if (!std::isfinite(cfg.slice_step_mm) || cfg.slice_step_mm <= 0.0)
    throw InvalidInput("paper_axis: axis.slice_step_mm must be finite and > 0, got " +
                       std::to_string(cfg.slice_step_mm));
  if (!std::isfinite(cfg.slice_half_width_mm) || cfg.slice_half_width_mm <= 0.0)
    throw InvalidInput("paper_axis: axis.slice_half_width_mm must be finite and > 0, got " +
                       std::to_string(cfg.slice_half_width_mm));
}

}  // namespace

PaperAxisResult paper_axis(const std::vector<Eigen::Vector3d>& points_world, const Eigen::Vector3d& camera_centre_world,
                           double radius_mm, const AxisConfig& cfg) {
  check_input(points_world, camera_centre_world, radius_mm, cfg);
  ConicFitOptions opts;
  opts.method = parse_conic_method(cfg.conic_method);  // InvalidInput on an unknown name
  if (opts.method == ConicMethod::Circle) opts.radius = radius_mm;  // "circle": the known radius

  PaperAxisResult res;
  res.num_points = static_cast<int>(points_world.size());

  // 1. Inertial axis (paper 4.4). Its bias on inclined one-sided surfaces is the paper's weakness.
  const Pca inertial = pca(points_world);
  const double extent2 = inertial.eigenvalues[0];
  const double scale = std::max(1.0, inertial.mean.norm());
  if (!(extent2 > 1e-20 * scale * scale))
    throw InvalidInput("paper_axis: all points coincide; the inertial axis is undefined");
  const Eigen::Vector3d a = canonical_sign(inertial.major);
  res.inertial_point = inertial.mean;
  res.inertial_direction = a;
  res.inertial_eigenvalues = inertial.eigenvalues;

  // Slice-plane basis (u, v, a) right-handed, v towards the camera: then the camera-facing arc of
  // a lying object is "up" in the 2-D slice figures. The paper does not say; any basis gives the
  // same ellipse centres.
  Eigen::Vector3d view = camera_centre_world - inertial.mean;
  Eigen::Vector3d v = view - view.dot(a) * a;
  if (v.norm() <= 1e-9 * std::max(1.0, view.norm())) {  // looking along the axis: any perpendicular
    Eigen::Index i = 0;
    a.cwiseAbs().minCoeff(&i);
    v = a.cross(Eigen::Vector3d::Unit(i));
  }
  v.normalize();
  const Eigen::Vector3d u = v.cross(a).normalized();
  res.plane_u = u;
  res.plane_v = v;

  // 2. Planes at k * step from the centroid along the axis; a slab of +-half_width around each.
  const double step = cfg.slice_step_mm, hw = cfg.slice_half_width_mm;
  std::vector<double> s(points_world.size());
  double smin = std::numeric_limits<double>::infinity(), smax = -smin;
  for (std::size_t i = 0; i < points_world.size(); ++i) {
    s[i] = (points_world[i] - inertial.mean).dot(a);
    smin = std::min(smin, s[i]);
    smax = std::max(smax, s[i]);
  }
  const long long k0 = static_cast<long long>(std::ceil((smin - hw) / step));
  const long long k1 = static_cast<long long>(std::floor((smax + hw) / step));
  if (k1 - k0 + 1 > kMaxSlices)
    throw InvalidInput("paper_axis: axis.slice_step_mm " + std::to_string(step) + " gives more than 1e6 slices over " +
                       std::to_string(smax - smin) + " mm");
  std::vector<std::vector<int>> slab(static_cast<std::size_t>(std::max(0LL, k1 - k0 + 1)));
  for (std::size_t i = 0; i < s.size(); ++i) {
    const long long lo = std::max(k0, static_cast<long long>(std::ceil((s[i] - hw) / step)));
    const long long hi = std::min(k1, static_cast<long long>(std::floor((s[i] + hw) / step)));
    for (long long k = lo; k <= hi; ++k) slab[static_cast<std::size_t>(k - k0)].push_back(static_cast<int>(i));
  }

  std::vector<Eigen::Vector3d> centres;
  PointsXY xy;
  for (std::size_t j = 0; j < slab.size(); ++j) {
    const std::vector<int>& idx = slab[j];
    if (idx.empty()) continue;  // a gap in the points: no slice there
    PaperAxisSlice sl;
    sl.position_mm = static_cast<double>(k0 + static_cast<long long>(j)) * step;
    sl.num_slab_points = static_cast<int>(idx.size());
    const Eigen::Vector3d o = inertial.mean + sl.position_mm * a;  // the plane's point on the axis

    // 3. The paper's point selection: the point nearest the camera, and the points within the
    //    object radius of it in the slice plane (this discards soil and neighbours that the
    //    segment may hold beside the object).
    int nearest = idx.front();
    double best = std::numeric_limits<double>::infinity();
    for (int i : idx) {
      const double d2 = (points_world[i] - camera_centre_world).squaredNorm();
      if (d2 < best) best = d2, nearest = i;
    }
    sl.nearest_point = points_world[nearest];
    const Eigen::Vector2d q((points_world[nearest] - o).dot(u), (points_world[nearest] - o).dot(v));
    xy.resize(static_cast<Eigen::Index>(idx.size()), 2);
    Eigen::Index n = 0;
    for (int i : idx) {
      const Eigen::Vector3d d = points_world[i] - o;
      const Eigen::Vector2d p(d.dot(u), d.dot(v));  // projected onto the plane
      if ((p - q).squaredNorm() <= radius_mm * radius_mm) xy.row(n++) = p.transpose();
    }
    sl.num_selected_points = static_cast<int>(n);

    // 4. Conic fit (issue 5; Kanatani renormalization by default), non-ellipses dropped.
    if (n < kMinConicPoints) {
      sl.status = SliceStatus::TooFewPoints;
    } else {
      try {
        const Conic c = fit_conic(xy.topRows(n), opts);
        sl.conic_type = c.type;
        sl.is_ellipse = c.is_ellipse;
        sl.converged = c.converged;
        if (c.is_ellipse) {
          sl.status = SliceStatus::Ellipse;
          sl.center_2d = c.center;
          sl.center_world = o + c.center.x() * u + c.center.y() * v;
          sl.semi_axes = c.axes;
          sl.angle = c.angle;
          centres.push_back(sl.center_world);
        } else {
          sl.status = SliceStatus::NotEllipse;
        }
      } catch (const InvalidInput&) {
        // Valid object points whose slice is degenerate for a conic (collinear, < 5 distinct):
        // a dropped slice, like a non-ellipse; the input as a whole was valid.
        sl.status = SliceStatus::FitFailed;
      } catch (const NumericalError&) {
        sl.status = SliceStatus::FitFailed;
      }
    }
    res.slices.push_back(sl);
  }
  res.num_slices_used = static_cast<int>(centres.size());

  // 5. PCA of the ellipse centres: the principal axis (paper 4.4). Two centres define a line.
  if (centres.size() < 2) {
    std::ostringstream m;
    m << "no axis: " << centres.size() << " ellipse slice(s) of " << res.slices.size() << " (need 2)";
    res.reason = m.str();
    return res;
  }
  const Pca axis = pca(centres);
  if (!(axis.eigenvalues[0] > 1e-20 * std::max(1.0, axis.mean.squaredNorm()))) {
    res.reason = "no axis: the ellipse centres coincide";
    return res;
  }
  res.found = true;
  res.point = axis.mean;
  res.direction = axis.major.dot(a) < 0 ? Eigen::Vector3d(-axis.major) : axis.major;
  return res;
}

}  // namespace excavision
