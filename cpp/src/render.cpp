#include "excavision/render.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <sstream>

#include "excavision/errors.hpp"

namespace excavision {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
// Farthest a ray is followed (mm): keeps grazing rays inside the soil slab finite.
constexpr double kFarMm = 1e7;

// ----------------------------------------------------------------------------- value noise
inline std::uint64_t mix64(std::uint64_t x) {
  x ^= x >> 33;
  x *= 0xff51afd7ed558ccdULL;
  x ^= x >> 33;
  x *= 0xc4ceb9fe1a85ec53ULL;
  x ^= x >> 33;
  return x;
}

inline double lattice(std::int64_t i, std::int64_t j, std::int64_t k, std::uint64_t seed) {
  const std::uint64_t h = mix64(seed ^ (static_cast<std::uint64_t>(i) * 0x9E3779B97F4A7C15ULL) ^
                                (static_cast<std::uint64_t>(j) * 0xC2B2AE3D27D4EB4FULL) ^
                                (static_cast<std::uint64_t>(k) * 0x165667B19E3779F9ULL));
  return static_cast<double>(h >> 11) * (2.0 / 9007199254740992.0) - 1.0;  // [-1, 1)
}

inline double fade(double t) { return t * t * t * (t * (t * 6.0 - 15.0) + 10.0); }

// Trilinear value noise with quintic fade (C2 across lattice cells), in [-1, 1].
double value_noise(double x, double y, double z, std::uint64_t seed) {
  const double fx = std::floor(x), fy = std::floor(y), fz = std::floor(z);
  const auto i = static_cast<std::int64_t>(fx), j = static_cast<std::int64_t>(fy), k = static_cast<std::int64_t>(fz);
  const double u = fade(x - fx), v = fade(y - fy), w = fade(z - fz);
  auto L = [&](int a, int b, int c) { return lattice(i + a, j + b, k + c, seed); };
  const double x00 = L(0, 0, 0) + u * (L(1, 0, 0) - L(0, 0, 0));
  const double x10 = L(0, 1, 0) + u * (L(1, 1, 0) - L(0, 1, 0));
  const double x01 = L(0, 0, 1) + u * (L(1, 0, 1) - L(0, 0, 1));
  const double x11 = L(0, 1, 1) + u * (L(1, 1, 1) - L(0, 1, 1));
  const double y0 = x00 + v * (x10 - x00), y1 = x01 + v * (x11 - x01);
  return y0 + w * (y1 - y0);
}

// ----------------------------------------------------------------------------- small solvers
// Real roots of A t^2 + B t + C = 0 (numerically stable form); returns how many (0..2).
int solve_quadratic(double A, double B, double C, double scale, double& t1, double& t2) {
  if (std::abs(A) <= 1e-14 * scale) {
    if (B == 0.0) return 0;
    t1 = -C / B;
    return 1;
  }
  const double disc = B * B - 4.0 * A * C;
  if (disc < 0.0) return 0;
  const double sq = std::sqrt(disc);
  const double q = -0.5 * (B + std::copysign(sq, B));
  if (q == 0.0) {  // B = 0 and C = 0: double root at 0
    t1 = t2 = 0.0;
    return 2;
  }
  t1 = q / A;
  t2 = C / q;
  return 2;
}


}  // namespace

// ----------------------------------------------------------------------------- height field
HeightField::HeightField(cv::Mat z, double x0, double y0, double step)
    : z_mm(std::move(z)), x0_mm(x0), y0_mm(y0), step_mm(step) {
  validate();
  cv::minMaxLoc(z_mm, &min_, &max_);
  const int nx = z_mm.cols, ny = z_mm.rows, B = kBlock;
  const int bx = (nx - 2) / B + 1, by = (ny - 2) / B + 1;  // blocks of the nx-1 x ny-1 cells
  block_max_ = cv::Mat(by, bx, CV_64FC1);
  for (int bj = 0; bj < by; ++bj)
    for (int bi = 0; bi < bx; ++bi) {
      const cv::Rect r(bi * B, bj * B, std::min(B, nx - 1 - bi * B) + 1, std::min(B, ny - 1 - bj * B) + 1);
      double lo, hi;
      cv::minMaxLoc(z_mm(r), &lo, &hi);
      block_max_.at<double>(bj, bi) = hi;
    }
}

void HeightField::validate() const {
  if (z_mm.empty() || z_mm.type() != CV_64FC1)
    throw InvalidInput("height field must be a non-empty float64 grid (rows along y, columns along x)");
  if (z_mm.rows < 2 || z_mm.cols < 2) {
    std::ostringstream s;
    s << "height field needs at least 2 x 2 samples, got " << z_mm.rows << " x " << z_mm.cols;
    throw InvalidInput(s.str());
  }
  if (!cv::checkRange(z_mm)) throw InvalidInput("height field has non-finite heights");
  if (!std::isfinite(x0_mm) || !std::isfinite(y0_mm)) throw InvalidInput("height field origin must be finite");
  if (!std::isfinite(step_mm) || !(step_mm > 0.0)) throw InvalidInput("height field step_mm must be finite and > 0");
  if (!block_max_.empty() && block_max_.cols != (z_mm.cols - 2) / kBlock + 1)
    throw InvalidInput("height field was changed after construction; build a new HeightField(z, x0, y0, step)");
}

namespace {
struct Cell {
  int i, j;
  double s, r;        // fractions in the cell
  bool in_x, in_y;    // inside the grid along x / y (outside: border value continues, slope 0)
};
inline Cell locate(const HeightField& h, double x, double y) {
  const int nx = h.z_mm.cols, ny = h.z_mm.rows;
  double fx = (x - h.x0_mm) / h.step_mm, fy = (y - h.y0_mm) / h.step_mm;
  Cell c;
  c.in_x = fx >= 0.0 && fx <= nx - 1;
  c.in_y = fy >= 0.0 && fy <= ny - 1;
  fx = std::clamp(fx, 0.0, static_cast<double>(nx - 1));
  fy = std::clamp(fy, 0.0, static_cast<double>(ny - 1));
  c.i = std::min(static_cast<int>(fx), nx - 2);
  c.j = std::min(static_cast<int>(fy), ny - 2);
  c.s = fx - c.i;
  c.r = fy - c.j;
  return c;
}
}  // namespace

namespace {
// The bilinear height, inlined into the ray march (the hot loop of a depth render).
inline double bilinear(const HeightField& h, double x, double y) {
  const int nx = h.z_mm.cols, ny = h.z_mm.rows;
  const double fx = std::clamp((x - h.x0_mm) / h.step_mm, 0.0, static_cast<double>(nx - 1));
  const double fy = std::clamp((y - h.y0_mm) / h.step_mm, 0.0, static_cast<double>(ny - 1));
  const int i = std::min(static_cast<int>(fx), nx - 2), j = std::min(static_cast<int>(fy), ny - 2);
  const double s = fx - i, r = fy - j;
  const double* r0 = reinterpret_cast<const double*>(h.z_mm.data + j * h.z_mm.step[0]) + i;
  const double* r1 = reinterpret_cast<const double*>(h.z_mm.data + (j + 1) * h.z_mm.step[0]) + i;
  const double a = r0[0] + s * (r0[1] - r0[0]);
  const double b = r1[0] + s * (r1[1] - r1[0]);
  return a + r * (b - a);
}
}  // namespace

double HeightField::height_at(double x, double y) const { return bilinear(*this, x, y); }

Eigen::Vector3d HeightField::normal_at(double x, double y) const {
  const Cell c = locate(*this, x, y);
  const double* r0 = z_mm.ptr<double>(c.j);
  const double* r1 = z_mm.ptr<double>(c.j + 1);
  const double z00 = r0[c.i], z10 = r0[c.i + 1], z01 = r1[c.i], z11 = r1[c.i + 1];
  const double dhdx = c.in_x ? ((1.0 - c.r) * (z10 - z00) + c.r * (z11 - z01)) / step_mm : 0.0;
  const double dhdy = c.in_y ? ((1.0 - c.s) * (z01 - z00) + c.s * (z11 - z10)) / step_mm : 0.0;
  return Eigen::Vector3d(-dhdx, -dhdy, 1.0).normalized();
}

void RenderScene::validate() const {
  if (has_soil) {
    soil.validate();
    if (soil.max_mm() < soil.min_mm() || !soil.has_blocks())
      throw InvalidInput("scene soil is not initialised: construct it with HeightField(z, x0, y0, step)");
  }
  for (size_t k = 0; k < bodies.size(); ++k) {
    bodies[k].model.validate();
    try {
      bodies[k].model_to_world.validate();
    } catch (const InvalidInput& e) {
      std::ostringstream s;
      s << "body " << k << " ('" << bodies[k].model.name << "'): model-to-world " << e.what();
      throw InvalidInput(s.str());
    }
  }
}

// ----------------------------------------------------------------------------- ray vs. body
bool intersect_body_model(const BodyOfRevolution& model, const Eigen::Vector3d& o, const Eigen::Vector3d& d,
                          double t_min, double& t_out, Eigen::Vector3d& n_out) {
  const auto& P = model.profile;
  if (P.size() < 2) return false;
  const double L = P.back().z_mm;
  const double dd = d.squaredNorm();
  // Bounding sphere around the axis segment: most rays leave here.
  {
    double rmax = 0.0;
    for (const auto& q : P) rmax = std::max(rmax, q.r_mm);
    const Eigen::Vector3d oc = o - Eigen::Vector3d(0.0, 0.0, 0.5 * L);
    const double R2 = 0.25 * L * L + rmax * rmax;
    const double b = oc.dot(d), c = oc.squaredNorm() - R2 * (1.0 + 1e-9) - 1e-6;
    const double disc = b * b - dd * c;
    if (disc < 0.0) return false;
    if ((-b + std::sqrt(disc)) / dd <= t_min) return false;
  }
  double best = kInf;
  Eigen::Vector3d n_best = Eigen::Vector3d::UnitZ();
  auto try_disk = [&](double z0, double r_lo, double r_hi, double nz) {
    if (d.z() == 0.0) return;
    const double tt = (z0 - o.z()) / d.z();
    if (!(tt > t_min) || !(tt < best)) return;
    const double x = o.x() + tt * d.x(), y = o.y() + tt * d.y();
    const double rho2 = x * x + y * y;
    if (rho2 < r_lo * r_lo || rho2 > r_hi * r_hi) return;
    best = tt;
    n_best = Eigen::Vector3d(0.0, 0.0, nz);
  };
  for (size_t i = 0; i + 1 < P.size(); ++i) {
    const double za = P[i].z_mm, zb = P[i + 1].z_mm, ra = P[i].r_mm, rb = P[i + 1].r_mm;
    if (zb == za) {  // a step in the profile: a flat annulus facing away from the larger side
      if (ra != rb) try_disk(za, std::min(ra, rb), std::max(ra, rb), ra < rb ? -1.0 : 1.0);
      continue;
    }
    // Frustum: x^2 + y^2 = w(z)^2, w(z) = ra + k (z - za), z in [za, zb]; along the ray
    // w = w0 + w1 t.
    const double k = (rb - ra) / (zb - za);
    const double w0 = ra + k * (o.z() - za), w1 = k * d.z();
    const double A = d.x() * d.x() + d.y() * d.y() - w1 * w1;
    const double B = 2.0 * (o.x() * d.x() + o.y() * d.y() - w0 * w1);
    const double C = o.x() * o.x() + o.y() * o.y() - w0 * w0;
    double r1 = 0.0, r2 = 0.0;
    const int nr = solve_quadratic(A, B, C, dd, r1, r2);
    for (int q = 0; q < nr; ++q) {
      const double tt = q == 0 ? r1 : r2;
      if (!(tt > t_min) || !(tt < best)) continue;
      const double z = o.z() + tt * d.z();
      if (z < za || z > zb) continue;
      const double w = w0 + w1 * tt;
      if (w < 0.0) continue;  // the other nappe of the cone
      const double x = o.x() + tt * d.x(), y = o.y() + tt * d.y();
      Eigen::Vector3d n(x, y, -w * k);
      const double nn = n.norm();
      best = tt;
      n_best = nn > 0.0 ? Eigen::Vector3d(n / nn) : Eigen::Vector3d(0.0, 0.0, k < 0.0 ? 1.0 : -1.0);
    }
  }
  if (P.front().r_mm > 0.0) try_disk(P.front().z_mm, 0.0, P.front().r_mm, -1.0);
  if (P.back().r_mm > 0.0) try_disk(L, 0.0, P.back().r_mm, 1.0);
  if (best == kInf) return false;
  t_out = best;
  n_out = n_best;
  return true;
}

// ----------------------------------------------------------------------------- ray vs. soil
bool intersect_soil(const HeightField& h, const Eigen::Vector3d& o, const Eigen::Vector3d& d, double t_min,
                    double t_max, double& t_out) {
  // The slab [min, max] of the field, padded so that the entry point is strictly above the
  // surface and the exit point strictly below (a flat plane is then found in one secant step).
  const double pad = 1e-6 * (1.0 + std::abs(h.max_mm()) + std::abs(h.min_mm()));
  const double hi = h.max_mm() + pad, lo = h.min_mm() - pad;
  double t0 = t_min, t1 = std::min(t_max, kFarMm);
  if (d.z() != 0.0) {
    const double ta = (hi - o.z()) / d.z(), tb = (lo - o.z()) / d.z();
    t0 = std::max(t0, std::min(ta, tb));
    t1 = std::min(t1, std::max(ta, tb));
  } else if (o.z() > hi || o.z() < lo) {
    return false;
  }
  if (!(t0 <= t1)) return false;
  auto f = [&](double t) { return o.z() + t * d.z() - bilinear(h, o.x() + t * d.x(), o.y() + t * d.y()); };
  // Illinois (modified regula falsi) on [a, b] with f(a) > 0 >= f(b).
  auto refine = [&](double a, double fa_, double b, double fb) {
    double best = b;
    int side = 0;
    // 1e-8 mm: far below the float32 depth resolution (6e-5 mm at 700 mm).
    for (int it = 0; it < 80 && b - a > 1e-8; ++it) {
      const double c = (a * fb - b * fa_) / (fb - fa_);
      const double fc = f(c);
      best = c;
      if (std::abs(fc) < 1e-8) break;
      if (fc < 0.0) {
        b = c;
        fb = fc;
        if (side == -1) fa_ *= 0.5;
        side = -1;
      } else {
        a = c;
        fa_ = fc;
        if (side == +1) fb *= 0.5;
        side = +1;
      }
      best = b;
    }
    return best;
  };
  // Outside the grid (border values continue) the ray is marched in half-cell steps with a sign
  // test and refined; inside it, cell by cell, exactly: along the ray a bilinear patch is a
  // quadratic in t, so each cell is one closed-form root.
  const double hl = std::sqrt(d.x() * d.x() + d.y() * d.y());
  const double dt = hl > 0.0 ? std::max(0.5 * h.step_mm / hl, 1e-9 * (1.0 + t1)) : (t1 - t0);
  const int nx = h.z_mm.cols, ny = h.z_mm.rows, B = HeightField::kBlock;
  const double inv_step = 1.0 / h.step_mm;
  double ta = t0;
  for (int guard = 0; guard < 10000000; ++guard) {
    if (ta > t1) return false;
    const double pz = o.z() + ta * d.z();
    const double gx = (o.x() + ta * d.x() - h.x0_mm) * inv_step, gy = (o.y() + ta * d.y() - h.y0_mm) * inv_step;
    if (!(gx >= 0.0 && gy >= 0.0 && gx < nx - 1 && gy < ny - 1)) {
      const double fa = f(ta);
      if (fa <= 0.0) {
        t_out = ta;
        return true;
      }
      const double tb = std::min(ta + dt, t1);
      const double fb = f(tb);
      if (fb <= 0.0) {
        t_out = refine(ta, fa, tb, fb);
        return true;
      }
      if (tb >= t1) return false;
      ta = tb;
      continue;
    }
    const int i = static_cast<int>(gx), j = static_cast<int>(gy);
    // Empty-space skipping: above the highest sample of the block under it, the ray cannot meet
    // the soil before it leaves the block's x-y box or descends to that height.
    const int bi = i / B, bj = j / B;
    const double bm = h.block_max(bi, bj) + pad;
    auto box_exit = [&](int i0, int i1, int j0, int j1) {
      double te = t1;
      if (d.x() > 0.0) te = std::min(te, (h.x0_mm + i1 * h.step_mm - o.x()) / d.x());
      if (d.x() < 0.0) te = std::min(te, (h.x0_mm + i0 * h.step_mm - o.x()) / d.x());
      if (d.y() > 0.0) te = std::min(te, (h.y0_mm + j1 * h.step_mm - o.y()) / d.y());
      if (d.y() < 0.0) te = std::min(te, (h.y0_mm + j0 * h.step_mm - o.y()) / d.y());
      return te;
    };
    if (pz > bm) {
      double ts = box_exit(bi * B, std::min((bi + 1) * B, nx - 1), bj * B, std::min((bj + 1) * B, ny - 1));
      if (d.z() < 0.0) ts = std::min(ts, (bm - o.z()) / d.z());
      if (ts >= t1) return false;
      ta = std::max(ts, ta) + 1e-9 * (1.0 + ts);
      continue;
    }
    // One cell: g(s) = z(ta + s) - h(ta + s) = c0 + c1 s + c2 s^2 for s in [0, te - ta].
    const double te = std::max(ta, box_exit(i, i + 1, j, j + 1));
    const double* r0 = reinterpret_cast<const double*>(h.z_mm.data + j * h.z_mm.step[0]) + i;
    const double* r1 = reinterpret_cast<const double*>(h.z_mm.data + (j + 1) * h.z_mm.step[0]) + i;
    const double z00 = r0[0], z10 = r0[1], z01 = r1[0], z11 = r1[1];
    const double A1 = z10 - z00, A2 = z01 - z00, A3 = z00 - z10 - z01 + z11;
    const double s0 = gx - i, q0 = gy - j, ds = d.x() * inv_step, dq = d.y() * inv_step;
    const double c0 = pz - (z00 + A1 * s0 + A2 * q0 + A3 * s0 * q0);
    if (c0 <= 0.0) {
      t_out = ta;
      return true;
    }
    const double c1 = d.z() - (A1 * ds + A2 * dq + A3 * (s0 * dq + q0 * ds));
    const double c2 = -A3 * ds * dq;
    const double len = te - ta;
    double root = kInf;
    double r1_ = 0.0, r2_ = 0.0;
    const int nr = solve_quadratic(c2, c1, c0, std::abs(c1) + std::abs(c0) + 1.0, r1_, r2_);
    if (nr >= 1 && r1_ >= 0.0 && r1_ <= len) root = r1_;
    if (nr == 2 && r2_ >= 0.0 && r2_ <= len) root = std::min(root, r2_);
    if (root < kInf) {
      t_out = ta + root;
      return true;
    }
    if (te >= t1) return false;
    ta = te + 1e-9 * (1.0 + te);
  }
  return false;
}

namespace {
// cast_ray, testing only the bodies whose `active` flag is set (all when active is null).
RayHit cast_ray_masked(const RenderScene& scene, const Eigen::Vector3d& o, const Eigen::Vector3d& d, double t_min,
                       bool with_normal, const char* active) {
  RayHit hit;
  double best = kInf;
  for (size_t k = 0; k < scene.bodies.size(); ++k) {
    if (active && !active[k]) continue;
    const Pose& T = scene.bodies[k].model_to_world;
    const Eigen::Vector3d om = T.R.transpose() * (o - T.t), dm = T.R.transpose() * d;
    double t;
    Eigen::Vector3d n;
    if (intersect_body_model(scene.bodies[k].model, om, dm, t_min, t, n) && t < best) {
      best = t;
      hit.label = static_cast<int>(k) + 1;
      hit.point_model = om + t * dm;
      hit.normal_world = T.R * n;
    }
  }
  if (scene.has_soil) {
    double t;
    if (intersect_soil(scene.soil, o, d, t_min, best, t) && t < best) {
      best = t;
      hit.label = 0;
      hit.point_model = Eigen::Vector3d::Zero();
    }
  }
  if (hit.label < 0) return hit;
  hit.t = best;
  hit.point_world = o + best * d;
  if (hit.label == 0 && with_normal) hit.normal_world = scene.soil.normal_at(hit.point_world.x(), hit.point_world.y());
  return hit;
}
}  // namespace

RayHit cast_ray(const RenderScene& scene, const Eigen::Vector3d& o, const Eigen::Vector3d& d, double t_min,
                bool with_normal) {
  return cast_ray_masked(scene, o, d, t_min, with_normal, nullptr);
}

void cast_rays(const RenderScene& scene, const PointsXYZ& O, const PointsXYZ& D, Eigen::VectorXd& t,
               Eigen::VectorXi& label) {
  if (O.rows() != D.rows()) throw InvalidInput("cast_rays: origins and directions must have the same number of rows");
  if (!O.allFinite() || !D.allFinite()) throw InvalidInput("cast_rays: non-finite origins or directions");
  scene.validate();
  const Eigen::Index n = O.rows();
  t.resize(n);
  label.resize(n);
#pragma omp parallel for schedule(static)
  for (Eigen::Index i = 0; i < n; ++i) {
    const RayHit h = cast_ray(scene, O.row(i).transpose(), D.row(i).transpose(), 1e-9, false);
    t[i] = h.label >= 0 ? h.t : std::numeric_limits<double>::quiet_NaN();
    label[i] = h.label;
  }
}

// ----------------------------------------------------------------------------- images
namespace {

void check_camera_above_soil(const Camera& camera, const RenderScene& scene) {
  camera.validate();
  scene.validate();
  if (scene.has_soil) {
    const Eigen::Vector3d c = camera.center_world();
    const double h = scene.soil.height_at(c.x(), c.y());
    if (!(c.z() > h)) {
      std::ostringstream s;
      s << "camera centre (" << c.x() << ", " << c.y() << ", " << c.z() << ") mm is not above the soil (h = " << h
        << " mm there)";
      throw InvalidInput(s.str());
    }
  }
}

// Image rectangle [u0, u1] x [v0, v1] that holds the body's projection: the bounding box of its
// projected model-frame bounding-box corners (exact cover when all corners are in front of the
// camera; otherwise the whole image).
std::array<int, 4> screen_rect(const Camera& camera, const PlacedBody& b) {
  const double r = b.model.max_radius_mm(), L = b.model.length_mm();
  double u0 = kInf, u1 = -kInf, v0 = kInf, v1 = -kInf;
  for (int c = 0; c < 8; ++c) {
    const Eigen::Vector3d pm((c & 1) ? r : -r, (c & 2) ? r : -r, (c & 4) ? L : 0.0);
    const Eigen::Vector3d pc = camera.world_to_camera(b.model_to_world.apply(pm));
    if (!(pc.z() > 1e-6)) return {0, camera.width - 1, 0, camera.height - 1};
    const Eigen::Vector2d uv = camera.project(pc);
    u0 = std::min(u0, uv.x());
    u1 = std::max(u1, uv.x());
    v0 = std::min(v0, uv.y());
    v1 = std::max(v1, uv.y());
  }
  auto clampi = [](double x, int hi) { return static_cast<int>(std::clamp(x, -1.0, static_cast<double>(hi))); };
  return {clampi(std::floor(u0) - 1, camera.width), clampi(std::ceil(u1) + 1, camera.width),
          clampi(std::floor(v0) - 1, camera.height), clampi(std::ceil(v1) + 1, camera.height)};
}

// Calls fn(v, u, hit) for every pixel centre, OpenMP over rows; returns the number of hits.
template <typename Fn>
long cast_all(const Camera& camera, const RenderScene& scene, bool with_normal, Fn fn) {
  const Eigen::Vector3d o = camera.center_world();
  const Eigen::Matrix3d Rt = camera.R_w2c.transpose();
  const size_t nb = scene.bodies.size();
  std::vector<std::array<int, 4>> rects(nb);
  for (size_t k = 0; k < nb; ++k) rects[k] = screen_rect(camera, scene.bodies[k]);
  long hits = 0;
#pragma omp parallel for schedule(dynamic, 4) reduction(+ : hits)
  for (int v = 0; v < camera.height; ++v) {
    std::vector<char> active(nb + 1, 0);
    for (int u = 0; u < camera.width; ++u) {
      for (size_t k = 0; k < nb; ++k)
        active[k] = u >= rects[k][0] && u <= rects[k][1] && v >= rects[k][2] && v <= rects[k][3];
      // Camera-frame direction with z = 1: the ray parameter is the z-depth itself.
      const Eigen::Vector3d d = Rt * camera.backproject(u, v, 1.0);
      const RayHit hit = cast_ray_masked(scene, o, d, 1e-9, with_normal, active.data());
      if (hit.label >= 0) ++hits;
      fn(v, u, hit);
    }
  }
  return hits;
}

[[noreturn]] void looks_away(const Camera& camera) {
  const Eigen::Vector3d axis = camera.R_w2c.transpose() * Eigen::Vector3d::UnitZ();
  std::ostringstream s;
  s << "no pixel of the camera sees the soil or a body: the camera looks away from the scene (optical axis in "
       "the world = ["
    << axis.x() << ", " << axis.y() << ", " << axis.z() << "])";
  throw InvalidInput(s.str());
}

}  // namespace

RenderOutput render(const Camera& camera, const RenderScene& scene, bool with_geometry) {
  check_camera_above_soil(camera, scene);
  RenderOutput out;
  const float nan = std::numeric_limits<float>::quiet_NaN();
  out.depth_mm = cv::Mat(camera.height, camera.width, CV_32FC1, cv::Scalar(nan));
  out.labels = cv::Mat::zeros(camera.height, camera.width, CV_32SC1);
  if (with_geometry) {
    out.points_world = cv::Mat(camera.height, camera.width, CV_32FC3, cv::Scalar(nan, nan, nan));
    out.normals_world = cv::Mat(camera.height, camera.width, CV_32FC3, cv::Scalar(nan, nan, nan));
  }
  const long hits = cast_all(camera, scene, with_geometry, [&](int v, int u, const RayHit& hit) {
    if (hit.label < 0) return;
    out.depth_mm.at<float>(v, u) = static_cast<float>(hit.t);
    out.labels.at<int>(v, u) = hit.label;
    if (with_geometry) {
      out.points_world.at<cv::Vec3f>(v, u) = cv::Vec3f(static_cast<float>(hit.point_world.x()),
                                                       static_cast<float>(hit.point_world.y()),
                                                       static_cast<float>(hit.point_world.z()));
      out.normals_world.at<cv::Vec3f>(v, u) = cv::Vec3f(static_cast<float>(hit.normal_world.x()),
                                                        static_cast<float>(hit.normal_world.y()),
                                                        static_cast<float>(hit.normal_world.z()));
    }
  });
  if (hits == 0) looks_away(camera);
  return out;
}

void ShadingParams::validate() const {
  auto bad = [](double x) { return !std::isfinite(x) || x < 0.0; };
  if (!light_dir_world.allFinite() || !(light_dir_world.norm() > 0.0))
    throw InvalidInput("shading: light_dir_world must be finite and non-zero");
  if (bad(ambient) || bad(diffuse) || bad(soil_albedo) || bad(soil_contrast) || bad(steel_albedo) ||
      bad(rust_albedo) || bad(metal_contrast) || bad(background))
    throw InvalidInput("shading: albedos, contrasts, ambient, diffuse and background must be finite and >= 0");
  if (!std::isfinite(texture_scale_mm) || !(texture_scale_mm > 0.0) || !std::isfinite(rust_scale_mm) ||
      !(rust_scale_mm > 0.0))
    throw InvalidInput("shading: texture_scale_mm and rust_scale_mm must be > 0");
  if (octaves < 1 || octaves > 12) throw InvalidInput("shading: octaves must be in [1, 12]");
}

double fbm_noise(const Eigen::Vector3d& p, double scale_mm, int octaves, std::uint64_t seed) {
  double sum = 0.0, s = scale_mm;
  for (int o = 0; o < octaves; ++o, s *= 2.0) {
    // Offsets per octave keep the lattices from sharing the origin.
    sum += value_noise(p.x() / s + 0.37 * o, p.y() / s + 0.61 * o, p.z() / s + 0.13 * o, mix64(seed + o));
  }
  // Independent octaves of equal weight: normalise the spread, keep the range.
  return std::clamp(sum / std::sqrt(static_cast<double>(octaves)), -1.0, 1.0);
}

cv::Mat render_gray(const Camera& camera, const RenderScene& scene, const ShadingParams& sh) {
  check_camera_above_soil(camera, scene);
  sh.validate();
  const Eigen::Vector3d light = sh.light_dir_world.normalized();
  cv::Mat gray(camera.height, camera.width, CV_32FC1, cv::Scalar(sh.background));
  const long hits = cast_all(camera, scene, true, [&](int v, int u, const RayHit& hit) {
    if (hit.label < 0) return;
    double albedo;
    if (hit.label == 0) {
      albedo = sh.soil_albedo * (1.0 + sh.soil_contrast * fbm_noise(hit.point_world, sh.texture_scale_mm, sh.octaves,
                                                                    sh.seed));
    } else {
      const std::uint64_t s = mix64(sh.seed ^ (0x51ed27ULL * static_cast<std::uint64_t>(hit.label)));
      const double patch = fbm_noise(hit.point_model, sh.rust_scale_mm, 2, s + 101);
      const double rust = std::clamp((patch + 0.15) / 0.4, 0.0, 1.0);  // rust where the patch noise is high
      const double base = sh.steel_albedo + rust * (sh.rust_albedo - sh.steel_albedo);
      albedo = base * (1.0 + sh.metal_contrast * fbm_noise(hit.point_model, sh.texture_scale_mm, sh.octaves, s));
    }
    const double lambert = sh.ambient + sh.diffuse * std::max(0.0, hit.normal_world.dot(light));
    gray.at<float>(v, u) = static_cast<float>(std::clamp(255.0 * albedo * lambert, 0.0, 255.0));
  });
  if (hits == 0) looks_away(camera);
  return gray;
}

}  // namespace excavision
