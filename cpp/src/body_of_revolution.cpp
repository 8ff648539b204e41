#include "excavision/body_of_revolution.hpp"

#include <algorithm>
#include <cmath>
#include <set>
#include <sstream>

#include "excavision/errors.hpp"

namespace excavision {
namespace {

[[noreturn]] void fail(const BodyOfRevolution& m, const std::string& what) {
  std::ostringstream s;
  s << "model " << m.id << " ('" << m.name << "'): " << what;
  throw InvalidInput(s.str());
}

// Tangent ogive from the body radius R down to the meplat radius r_tip over length L, sampled
// at n points (excluding the start). With s measured from the start of the ogive and the full
// (pointed) ogive length L0: r(s) = sqrt(rho^2 - s^2) + R - rho, rho = (R^2 + L0^2) / (2 R);
// L0 is chosen so that the meplat cut at s = L has radius r_tip.
void append_ogive(std::vector<ProfilePoint>& p, double z0, double R, double L, double r_tip, int n) {
  auto r_at = [R](double L0, double s) {
    const double rho = (R * R + L0 * L0) / (2.0 * R);
    return std::sqrt(std::max(0.0, rho * rho - s * s)) + R - rho;
  };
  double lo = L, hi = 4.0 * L;  // r_at(L0, L) grows with L0
  for (int i = 0; i < 100; ++i) {
    const double mid = 0.5 * (lo + hi);
    (r_at(mid, L) > r_tip ? hi : lo) = mid;
  }
  const double L0 = 0.5 * (lo + hi);
  for (int i = 1; i <= n; ++i) {
    const double s = L * i / n;
    p.push_back({z0 + s, i == n ? r_tip : r_at(L0, s)});
  }
}

BodyOfRevolution make_shell(int id, const std::string& name, double calibre, double body_end,
                            double ogive_end, double tip_end, double alpha_ax, double alpha_tr) {
  const double R = 0.5 * calibre;
  BodyOfRevolution m;
  m.id = id;
  m.name = name;
  m.calibre_mm = calibre;
  m.alpha_axial_m3 = alpha_ax;
  m.alpha_transverse_m3 = alpha_tr;
  // Base with a chamfer, cylindrical body, tangent ogive, short fuze nose.
  m.profile = {{0.0, R - 4.0}, {4.0, R}, {body_end, R}};
  const double meplat = 0.25 * R;
  append_ogive(m.profile, body_end, R, ogive_end - body_end, meplat, 8);
  m.profile.push_back({tip_end - 2.0, 0.5 * meplat});
  m.profile.push_back({tip_end, 0.0});
  return m;
}

}  // namespace

void BodyOfRevolution::validate() const {
  if (id <= 0) fail(*this, "id must be a positive integer (BOP obj_id)");
  if (name.empty()) fail(*this, "name is empty");
  if (!std::isfinite(calibre_mm) || calibre_mm <= 0.0) fail(*this, "calibre_mm must be > 0");
  if (profile.size() < 2) fail(*this, "profile needs at least 2 [z, r] points");
  if (!std::isfinite(alpha_axial_m3) || !std::isfinite(alpha_transverse_m3) || alpha_axial_m3 < 0.0 ||
      alpha_transverse_m3 < 0.0)
    fail(*this, "metal-finder polarizabilities must be finite and >= 0");
  for (size_t i = 0; i < profile.size(); ++i) {
    const auto& q = profile[i];
    std::ostringstream at;
    at << "profile point " << i << " [" << q.z_mm << ", " << q.r_mm << "]";
    if (!std::isfinite(q.z_mm) || !std::isfinite(q.r_mm)) fail(*this, at.str() + " is not finite");
    if (q.r_mm < 0.0) fail(*this, at.str() + ": r must be >= 0");
    if (i == 0 && q.z_mm != 0.0) fail(*this, at.str() + ": the profile must start at z = 0 (the base)");
    if (i > 0 && q.z_mm < profile[i - 1].z_mm) fail(*this, at.str() + ": z must be non-decreasing");
  }
  if (!(length_mm() > 0.0)) fail(*this, "profile has zero length");
  if (!(max_radius_mm() > 0.0)) fail(*this, "profile has zero radius everywhere");
  // The calibre is the body's diameter: the known-radius fits use calibre / 2, the renderer and
  // the slide use the profile, so the two must describe the same body (driving bands and
  // corrosion allow a little difference; a factor of 2 is a typo).
  const double r = max_radius_mm(), half = 0.5 * calibre_mm;
  if (std::abs(r - half) > 0.15 * half) {
    std::ostringstream m;
    m << "calibre_mm " << calibre_mm << " and the profile's largest radius " << r
      << " mm disagree by more than 15 % (the calibre is the body's diameter)";
    fail(*this, m.str());
  }
}

double BodyOfRevolution::length_mm() const { return profile.empty() ? 0.0 : profile.back().z_mm; }

double BodyOfRevolution::max_radius_mm() const {
  double r = 0.0;
  for (const auto& q : profile) r = std::max(r, q.r_mm);
  return r;
}

double BodyOfRevolution::radius_at(double z) const {
  if (profile.empty() || z < 0.0 || z > length_mm()) return 0.0;
  double best = -1.0;
  for (size_t i = 0; i + 1 < profile.size(); ++i) {
    const auto& a = profile[i];
    const auto& b = profile[i + 1];
    if (z < a.z_mm || z > b.z_mm) continue;
    if (b.z_mm == a.z_mm) {
      best = std::max(best, std::max(a.r_mm, b.r_mm));
    } else {
      const double s = (z - a.z_mm) / (b.z_mm - a.z_mm);
      best = std::max(best, a.r_mm + s * (b.r_mm - a.r_mm));
    }
  }
  return best < 0.0 ? 0.0 : best;
}

double BodyOfRevolution::slope_at(double z) const {
  for (size_t i = 0; i + 1 < profile.size(); ++i) {
    const auto& a = profile[i];
    const auto& b = profile[i + 1];
    if (z >= a.z_mm && z < b.z_mm && b.z_mm > a.z_mm) return (b.r_mm - a.r_mm) / (b.z_mm - a.z_mm);
  }
  return 0.0;
}

void BodyOfRevolution::tessellate(int segments, std::vector<Eigen::Vector3d>& V,
                                  std::vector<Eigen::Vector3i>& F) const {
  validate();
  if (segments < 3) throw InvalidInput("tessellate: segments must be >= 3");
  V.clear();
  F.clear();
  const int n = static_cast<int>(profile.size());
  // One ring per profile point; a ring of radius 0 is still a full ring (degenerate triangles
  // are skipped below) so that indexing stays regular.
  for (int i = 0; i < n; ++i) {
    for (int k = 0; k < segments; ++k) {
      const double a = 2.0 * M_PI * k / segments;
      V.emplace_back(profile[i].r_mm * std::cos(a), profile[i].r_mm * std::sin(a), profile[i].z_mm);
    }
  }
  auto idx = [segments](int ring, int k) { return ring * segments + (k % segments); };
  for (int i = 0; i + 1 < n; ++i) {
    for (int k = 0; k < segments; ++k) {
      const int a = idx(i, k), b = idx(i, k + 1), c = idx(i + 1, k + 1), d = idx(i + 1, k);
      // Outward normals: counter-clockwise seen from outside.
      if (profile[i].r_mm > 0.0) F.emplace_back(a, b, c);
      if (profile[i + 1].r_mm > 0.0) F.emplace_back(a, c, d);
    }
  }
  // Flat caps (base looks along -z, tip along +z).
  if (profile.front().r_mm > 0.0) {
    V.emplace_back(0.0, 0.0, profile.front().z_mm);
    const int c = static_cast<int>(V.size()) - 1;
    for (int k = 0; k < segments; ++k) F.emplace_back(c, idx(0, k + 1), idx(0, k));
  }
  if (profile.back().r_mm > 0.0) {
    V.emplace_back(0.0, 0.0, profile.back().z_mm);
    const int c = static_cast<int>(V.size()) - 1;
    for (int k = 0; k < segments; ++k) F.emplace_back(c, idx(n - 1, k), idx(n - 1, k + 1));
  }
}

std::vector<BodyOfRevolution> builtin_catalog() {
  // Plausible WWII-era chemical shells: 75 mm (285 mm long) and 90 mm (335 mm long). The
  // polarizabilities scale with the steel volume (induced-dipole model of issue 8).
  return {make_shell(1, "shell-75", 75.0, 185.0, 272.0, 285.0, 1.2e-2, 3.0e-3),
          make_shell(2, "shell-90", 90.0, 215.0, 320.0, 335.0, 2.1e-2, 5.2e-3)};
}

void validate_catalog(const std::vector<BodyOfRevolution>& models) {
  if (models.empty()) throw InvalidInput("catalog is empty");
  std::set<int> ids;
  std::set<std::string> names;
  for (const auto& m : models) {
    m.validate();
    if (!ids.insert(m.id).second) fail(m, "duplicate id in catalog");
    if (!names.insert(m.name).second) fail(m, "duplicate name in catalog");
  }
}

}  // namespace excavision
