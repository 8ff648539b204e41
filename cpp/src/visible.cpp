// Visible pixels of the fitted bodies, and the second pass of identify on what they leave
// unexplained (stacks). See visible.hpp.
#include "excavision/visible.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <limits>
#include <stdexcept>
#include <string>

#include "excavision/errors.hpp"
#include "excavision/identify.hpp"
#include "excavision/render.hpp"
#include "excavision/segment.hpp"

namespace excavision {
namespace {

constexpr int kRingInnerPx = 5;   // the soil ring starts this far from the segment (its own edge blur)
constexpr int kRingOuterPx = 25;  // ... and ends here (about 35 mm at 700 mm: the soil next to it)
constexpr int kMinRingPx = 30;    // fewer soil pixels: no soil plane
constexpr int kMinResidualPx = 1000;  // smallest unexplained part fitted again
constexpr int kNearPx = 20;       // bodies are rendered this far around their segment (28 mm at 700 mm)
constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();

const BodyOfRevolution& model_of(const std::vector<BodyOfRevolution>& catalog, int obj_id) {
  for (const auto& m : catalog)
    if (m.id == obj_id) return m;
  throw InvalidInput("visible_labels: detection obj_id " + std::to_string(obj_id) + " is not in the catalog");
}

// A body point at depth t on pixel (u, v)'s line of sight lies behind the soil plane (1/z = a x +
// b y + c, as soil_ring_plane; zero = none): buried, not visible.
bool behind_soil(const cv::Vec3d& plane, const Camera& cam, int u, int v, double t) {
  const double inv = plane[0] * (u - cam.cx()) + plane[1] * (v - cam.cy()) + plane[2];
  return inv > 0 && t >= 1.0 / inv;
}

// Trimmed least squares of 1/z = a x + b y + c (x = u - cx, y = v - cy) on the valid unlabelled
// pixels kRingInnerPx..kRingOuterPx around segment `label`; zero when too few.
cv::Vec3d soil_ring_plane(const cv::Mat& depth, const cv::Mat& segments, int label, cv::Rect box, const Camera& cam) {
  if (box.area() == 0) return cv::Vec3d(0, 0, 0);
  const int pad = kRingOuterPx + 1;
  box = cv::Rect(box.x - pad, box.y - pad, box.width + 2 * pad, box.height + 2 * pad) &
        cv::Rect(0, 0, depth.cols, depth.rows);
  cv::Mat outside = segments(box) != label, dist;
  cv::distanceTransform(outside, dist, cv::DIST_L2, cv::DIST_MASK_5);
  std::vector<double> xs, ys, zs;
  for (int y = 0; y < box.height; ++y) {
    const float* dr = dist.ptr<float>(y);
    const float* z = depth.ptr<float>(box.y + y) + box.x;
    const int32_t* s = segments.ptr<int32_t>(box.y + y) + box.x;
    for (int x = 0; x < box.width; ++x)
      if (dr[x] > kRingInnerPx && dr[x] <= kRingOuterPx && s[x] == 0 && std::isfinite(z[x])) {
        xs.push_back(box.x + x - cam.cx());
        ys.push_back(box.y + y - cam.cy());
        zs.push_back(z[x]);
      }
  }
  const size_t n = zs.size();
  if (n < static_cast<size_t>(kMinRingPx)) return cv::Vec3d(0, 0, 0);
  std::vector<uint8_t> keep(n, 1);
  std::vector<double> absr;
  cv::Vec3d p(0, 0, 0);
  for (int it = 0; it < 5; ++it) {
    cv::Matx33d A = cv::Matx33d::zeros();
    cv::Vec3d b(0, 0, 0);
    size_t m = 0;
    // A += a a^T, b += a / z for a = (x, y, 1): the upper triangle formed as cv::Matx forms
    // a * a.t() (0 + a_i a_j), mirrored.
    double a00 = 0, a01 = 0, a02 = 0, a11 = 0, a12 = 0, a22 = 0;
    for (size_t i = 0; i < n; ++i) {
      if (!keep[i]) continue;
      const double x = xs[i], y = ys[i], iz = 1.0 / zs[i];
      a00 += 0.0 + x * x;
      a01 += 0.0 + x * y;
      a02 += 0.0 + x * 1.0;
      a11 += 0.0 + y * y;
      a12 += 0.0 + y * 1.0;
      a22 += 0.0 + 1.0 * 1.0;
      b[0] += x * iz;
      b[1] += y * iz;
      b[2] += 1.0 * iz;
      ++m;
    }
    A = cv::Matx33d(a00, a01, a02, a01, a11, a12, a02, a12, a22);
    if (m < static_cast<size_t>(kMinRingPx) || !cv::solve(A, b, p, cv::DECOMP_CHOLESKY)) return cv::Vec3d(0, 0, 0);
    absr.clear();
    std::vector<double> res(n);
    for (size_t i = 0; i < n; ++i) {
      const double inv = p[0] * xs[i] + p[1] * ys[i] + p[2];
      res[i] = inv > 0 ? 1.0 / inv - zs[i] : INFINITY;
      if (keep[i] && std::isfinite(res[i])) absr.push_back(std::fabs(res[i]));
    }
    if (absr.empty()) return cv::Vec3d(0, 0, 0);
    std::nth_element(absr.begin(), absr.begin() + absr.size() / 2, absr.end());
    const double band = std::max(3.0 * 1.4826 * absr[absr.size() / 2], 1.0);
    for (size_t i = 0; i < n; ++i) keep[i] = std::fabs(res[i]) < band;
  }
  return p;
}

// Pixel box that holds the projection of the body's bounding box; the whole image when a corner
// is not in front of the camera.
cv::Rect body_box(const BodyOfRevolution& model, const Pose& m2c, const Camera& cam) {
  const cv::Rect image(0, 0, cam.width, cam.height);
  const double r = model.max_radius_mm(), L = model.length_mm();
  double u0 = INFINITY, v0 = INFINITY, u1 = -INFINITY, v1 = -INFINITY;
  for (int c = 0; c < 8; ++c) {
    const Eigen::Vector3d pm((c & 1) ? r : -r, (c & 2) ? r : -r, (c & 4) ? L : 0.0);
    const Eigen::Vector3d pc = m2c.apply(pm);
    if (!(pc.z() > 1.0)) return image;
    const Eigen::Vector2d uv = cam.project(pc);
    u0 = std::min(u0, uv.x());
    v0 = std::min(v0, uv.y());
    u1 = std::max(u1, uv.x());
    v1 = std::max(v1, uv.y());
  }
  if (!(std::isfinite(u0) && std::isfinite(v0) && std::isfinite(u1) && std::isfinite(v1))) return image;
  const auto lo = [](double a) { return static_cast<int>(std::floor(std::max(a, -1e6))) - 1; };
  const auto hi = [](double a) { return static_cast<int>(std::ceil(std::min(a, 1e6))) + 2; };
  return cv::Rect(cv::Point(lo(u0), lo(v0)), cv::Point(hi(u1), hi(v1))) & image;
}

// The body's first hit along a ray, through its widest cylindrical section first. The body lies
// inside the infinite cylinder of its largest radius, between z = 0 and its length: a ray that
// misses that cylinder, or is inside it only beyond the ends, misses the body, and a ray that
// enters it within the section of that radius enters the body there. Every other ray (ends, ogive) goes to the exact intersect_body_model. Most
// rays of a shell take one quadratic instead of one per profile segment.
struct WidestCylinder {
  double r = 0, z0 = 0, z1 = -1;  // radius and its section [z0, z1]; z1 < z0: none
  double length = 0;
  explicit WidestCylinder(const BodyOfRevolution& m) : r(m.max_radius_mm()), length(m.length_mm()) {
    const auto& P = m.profile;
    for (size_t i = 0; i + 1 < P.size(); ++i)
      if (P[i].r_mm == r && P[i + 1].r_mm == r && P[i + 1].z_mm - P[i].z_mm > z1 - z0) {
        z0 = P[i].z_mm;
        z1 = P[i + 1].z_mm;
      }
  }
  bool hit(const Eigen::Vector3d& o, const Eigen::Vector3d& d, const BodyOfRevolution& m, double& t) const {
    const double a = d.x() * d.x() + d.y() * d.y();
    const double b = o.x() * d.x() + o.y() * d.y();
    const double c = o.x() * o.x() + o.y() * o.y() - r * r;
    if (a > 1e-12) {
      const double disc = b * b - a * c;
      if (disc < 0) return false;  // outside the widest cylinder: no hit
      const double q = std::sqrt(disc);
      const double te = (-b - q) / a, tx = (-b + q) / a;
      const double ze = o.z() + te * d.z(), zx = o.z() + tx * d.z();
      if (te > 1e-6 && c > 0 && ze >= z0 && ze <= z1) {
        t = te;
        return true;
      }
      if (std::max(ze, zx) < 0.0 || std::min(ze, zx) > length) return false;  // inside it beyond the ends only
    }
    Eigen::Vector3d n;
    return intersect_body_model(m, o, d, 1e-6, t, n);
  }
};

// Rays of pixels (u, v) into one detection's body: the camera centre and R_c2m K^-1 (u, v, 1) in
// the model frame (z-depth as the ray parameter: K's last row is 0 0 1), cast against its widest
// cylinder first. `hit` gives the z-depth of the body's first surface along the pixel's ray.
struct BodyCaster {
  const BodyOfRevolution& model;
  WidestCylinder cyl;
  Eigen::Vector3d o;
  Eigen::Matrix3d M;
  BodyCaster(const BodyOfRevolution& m, const Pose& m2c, const Camera& cam) : model(m), cyl(m) {
    const Pose c2m = m2c.inverse();
    o = c2m.t;
    M = c2m.R * cam.K.inverse();
  }
  bool hit(double u, double v, double& t) const { return cyl.hit(o, M * Eigen::Vector3d(u, v, 1.0), model, t); }
};

// Fraction of segment `label`'s valid pixels standing more than min_height_mm above the soil
// plane (all of them without a plane) that one of the visible labels in `mine` holds.
double covered_fraction(const cv::Mat& depth, const Camera& cam, const cv::Mat& segments, int label,
                        const cv::Mat& visible, const std::vector<int32_t>& mine, const cv::Vec3d& plane,
                        double min_height_mm) {
  int64_t n = 0, covered = 0;
  for (int v = 0; v < depth.rows; ++v) {
    const int32_t* sl = segments.ptr<int32_t>(v);
    const int32_t* vl = visible.ptr<int32_t>(v);
    const float* z = depth.ptr<float>(v);
    for (int u = 0; u < depth.cols; ++u) {
      if (sl[u] != label || !std::isfinite(z[u])) continue;
      if (plane[2] != 0.0) {
        const double inv = plane[0] * (u - cam.cx()) + plane[1] * (v - cam.cy()) + plane[2];
        if (inv > 0 && 1.0 / inv - z[u] <= min_height_mm) continue;  // on the soil
      }
      ++n;
      covered += std::find(mine.begin(), mine.end(), vl[u]) != mine.end();
    }
  }
  return n > 0 ? static_cast<double>(covered) / static_cast<double>(n) : 0.0;
}

// Bounding box of every label > 0 in one pass (empty rectangles for absent labels).
std::vector<cv::Rect> label_boxes(const cv::Mat& segments) {
  std::vector<cv::Vec4i> e;  // x0, y0, x1, y1
  for (int v = 0; v < segments.rows; ++v) {
    const int32_t* s = segments.ptr<int32_t>(v);
    for (int u = 0; u < segments.cols; ++u) {
      const int32_t l = s[u];
      if (l <= 0) continue;
      if (static_cast<size_t>(l) >= e.size()) e.resize(l + 1, cv::Vec4i(INT32_MAX, INT32_MAX, -1, -1));
      cv::Vec4i& b = e[l];
      b[0] = std::min(b[0], u);
      b[1] = std::min(b[1], v);
      b[2] = std::max(b[2], u);
      b[3] = std::max(b[3], v);
    }
  }
  std::vector<cv::Rect> out(e.size());
  for (size_t l = 0; l < e.size(); ++l)
    if (e[l][2] >= 0) out[l] = cv::Rect(e[l][0], e[l][1], e[l][2] - e[l][0] + 1, e[l][3] - e[l][1] + 1);
  return out;
}

cv::Rect box_of(const std::vector<cv::Rect>& boxes, int label) {
  return label > 0 && static_cast<size_t>(label) < boxes.size() ? boxes[label] : cv::Rect();
}


// Do the bodies of detections a and b interpenetrate? Solid bodies cannot: two such fits are
// two views of one object (a stereo range splits a steep shell into fragments where it is
// invalid, and each fragment fits a shell of its own, 100-400 mm off). Points every 5 mm along
// both axes; interpenetrating when two of them are closer than kOverlapFraction of the sum of
// the profile radii there (touching bodies, side by side or stacked, are at about 1.0).
constexpr double kOverlapFraction = 0.6;
bool interpenetrate(const Detection& a, const BodyOfRevolution& ma, const Detection& b, const BodyOfRevolution& mb) {
  const double la = ma.length_mm(), lb = mb.length_mm();
  if ((a.position_mm - b.position_mm).norm() > 0.5 * (la + lb) + ma.max_radius_mm() + mb.max_radius_mm()) return false;
  const int na = std::max(2, static_cast<int>(std::ceil(la / 5.0))), nb = std::max(2, static_cast<int>(std::ceil(lb / 5.0)));
  for (int i = 0; i <= na; ++i) {
    const double za = la * i / na;
    const double ra = ma.radius_at(za);
    if (ra <= 0.0) continue;
    const Eigen::Vector3d pa = a.position_mm + a.axis * (za - 0.5 * la);
    for (int j = 0; j <= nb; ++j) {
      const double zb = lb * j / nb;
      const double rb = mb.radius_at(zb);
      if (rb <= 0.0) continue;
      const Eigen::Vector3d pb = b.position_mm + b.axis * (zb - 0.5 * lb);
      if ((pa - pb).norm() < kOverlapFraction * (ra + rb)) return true;
    }
  }
  return false;
}

// Line-of-sight free space (match.free_space_gate). The fit's own free-space term counts the
// observed points inside the model's volume; a body placed in front of an observed surface, that
// surface behind it, costs it nothing. The camera sees through no solid body: a pixel where the
// observed range lies more than kSeeThroughMm behind the body's first hit contradicts the body.
// A body is dropped when the camera sees behind it on more pixels than it sees it (and on more
// than kSeeThroughMinPx). Random seed 24 image 29 (depth): a 366 px sliver beside an inclined
// shell was fitted as a second 90 mm shell lying over it; the range lay more than 20 mm behind
// that body on 970 px and on it on 4. Right detections, depth path (paper preset, random seeds
// 23 and 24, 225): at most 114 px behind, 0.048 of the pixels on the body; stereo path (seeds 23
// and 24, 165): at most 0.36 (seed 23 image 6: a standing shell, 765 px behind, 2,144 on, that
// a quarter as the bound dropped).
constexpr double kSeeThroughMm = 20.0;
constexpr int kSeeThroughMinPx = 100;
constexpr double kSeeThroughFraction = 1.0;
struct SightCounts {
  int through = 0;  ///< pixels observed more than kSeeThroughMm behind the body's surface
  int on = 0;       ///< pixels observed on it, within max(3 mm, 4 x the detection's RMS)
};
// The casts of visible_labels_in's last call, per detection, for sight_counts: the same body at
// the same pose (bit for bit) casts the same rays to the same hits, so a pixel already cast there
// is not cast again. Over the body's box (body_box); per pixel 0 = not cast, 1 = missed, 2 = hit
// at `t`. (Paper condition 7: sight_counts cast 25,000 px per body, most of them cast already.)
struct CastCache {
  struct Entry {
    const BodyOfRevolution* model = nullptr;
    Pose pose;
    cv::Rect box;
    std::vector<uint8_t> state;
    std::vector<double> t;
    void set(int u, int v, bool hit, double tv) {
      const size_t i = size_t(v - box.y) * box.width + (u - box.x);
      state[i] = hit ? 2 : 1;
      t[i] = tv;
    }
  };
  std::vector<Entry> entries;
  static bool same(const Pose& a, const Pose& b) {
    return std::memcmp(a.R.data(), b.R.data(), sizeof(double) * 9) == 0 &&
           std::memcmp(a.t.data(), b.t.data(), sizeof(double) * 3) == 0;
  }
  const Entry* find(const BodyOfRevolution& model, const Pose& pose) const {
    for (const auto& e : entries)
      if (e.model == &model && same(e.pose, pose)) return &e;
    return nullptr;
  }
};

SightCounts sight_counts(const cv::Mat& depth, const Camera& cam, const Detection& d, const BodyOfRevolution& model,
                         const CastCache* cache = nullptr) {
  SightCounts c;
  const cv::Rect box = body_box(model, d.pose_m2c, cam);
  if (box.area() == 0) return c;
  const double tol = std::max(3.0, 4.0 * d.rms_mm);
  const BodyCaster body(model, d.pose_m2c, cam);
  const CastCache::Entry* cast = cache ? cache->find(model, d.pose_m2c) : nullptr;
  if (cast && cast->box != box) cast = nullptr;  // (the same pose gives the same box)
  const bool verify = detail::identify_reference_flags() & 64;
  for (int v = box.y; v < box.y + box.height; ++v) {
    const float* z = depth.ptr<float>(v);
    const uint8_t* cs = cast ? cast->state.data() + size_t(v - box.y) * box.width - box.x : nullptr;
    const double* ct = cast ? cast->t.data() + size_t(v - box.y) * box.width - box.x : nullptr;
    for (int u = box.x; u < box.x + box.width; ++u) {
      if (!std::isfinite(z[u])) continue;
      double t = 0;
      if (cs && cs[u]) {
        if (verify) {  // the reference: cast again, and the cached cast must be the same
          double t2 = 0;
          const bool h2 = body.hit(u, v, t2);
          if (h2 != (cs[u] == 2) || (h2 && std::memcmp(&t2, &ct[u], sizeof t2) != 0))
            throw std::logic_error("sight_counts: cached cast differs at pixel (" + std::to_string(u) + ", " +
                                   std::to_string(v) + ")");
        }
        if (cs[u] != 2) continue;
        t = ct[u];
      } else if (!body.hit(u, v, t)) {
        continue;
      }
      if (z[u] > t + kSeeThroughMm) ++c.through;
      else if (std::fabs(z[u] - t) <= tol) ++c.on;
    }
  }
  return c;
}

// Fraction of the body's silhouette (its pinhole projection, the image plane extended without
// bound) that lies inside the image, sampled on a grid of at most about 250,000 rays; 1 when a
// corner of the body's box is not in front of the camera (no bounded silhouette to compare).
// Random seed 24 image 30 (depth): a 258 px patch of a pit wall rising at the bottom border was
// fitted as a 90 mm shell inclined out of the image, 2.6 % of it in view; no pixel beyond the
// border can contradict such a fit. Right detections of the paper preset and random seeds 23
// and 24 had at least 42 % of their silhouette in view.
double in_view_fraction(const Detection& d, const BodyOfRevolution& model, const Camera& cam) {
  const double r = model.max_radius_mm(), L = model.length_mm();
  double u0 = INFINITY, v0 = INFINITY, u1 = -INFINITY, v1 = -INFINITY;
  for (int c = 0; c < 8; ++c) {
    const Eigen::Vector3d pc = d.pose_m2c.apply(Eigen::Vector3d((c & 1) ? r : -r, (c & 2) ? r : -r, (c & 4) ? L : 0.0));
    if (!(pc.z() > 1.0)) return 1.0;
    const Eigen::Vector2d uv = cam.project(pc);
    if (!uv.allFinite()) return 1.0;
    u0 = std::min(u0, uv.x());
    v0 = std::min(v0, uv.y());
    u1 = std::max(u1, uv.x());
    v1 = std::max(v1, uv.y());
  }
  // Every sample below lies in [floor(u0), u1] x [floor(v0), v1]: when that is inside the image,
  // every sample that hits is in view and the fraction is 1 (as it is when none hits), so the
  // rays need not be cast. (Paper condition 7: these casts were 18.3 M of identify_segments'
  // 369.7 M instructions, for two bodies wholly in view.)
  if (std::floor(u0) >= -0.5 && std::floor(v0) >= -0.5 && u1 < cam.width - 0.5 && v1 < cam.height - 0.5) return 1.0;
  const double area = (u1 - u0 + 1.0) * (v1 - v0 + 1.0);
  const double step = std::max(1.0, std::ceil(std::sqrt(area / 250000.0)));
  const BodyCaster body(model, d.pose_m2c, cam);
  int64_t all = 0, in = 0;
  for (double v = std::floor(v0); v <= v1; v += step)
    for (double u = std::floor(u0); u <= u1; u += step) {
      double t = 0;
      if (!body.hit(u, v, t)) continue;
      ++all;
      in += u >= -0.5 && v >= -0.5 && u < cam.width - 0.5 && v < cam.height - 0.5;
    }
  return all > 0 ? static_cast<double>(in) / static_cast<double>(all) : 1.0;
}

// Fraction of segment `label`'s valid pixels that detection d's body explains as visible_labels
// labels its own: the body is hit, in front of the soil plane (when there is one) and within
// max(3 mm, 4 x its RMS) of the observed range. (match.join_pieces.)
constexpr double kPieceExplained = 0.5;  // a piece is a body's when it explains at least this of it
double explained_fraction(const cv::Mat& depth, const Camera& cam, const cv::Mat& segments, int label, cv::Rect box,
                          const Detection& d, const BodyOfRevolution& model, const cv::Vec3d& plane) {
  int64_t n = 0, on = 0;
  const cv::Rect hit_box = box & body_box(model, d.pose_m2c, cam);
  const bool has_plane = plane[2] != 0.0;
  const double tol = std::max(3.0, 4.0 * d.rms_mm);
  const BodyCaster body(model, d.pose_m2c, cam);
  for (int v = box.y; v < box.y + box.height; ++v) {
    const float* z = depth.ptr<float>(v);
    const int32_t* s = segments.ptr<int32_t>(v);
    for (int u = box.x; u < box.x + box.width; ++u) {
      if (s[u] != label || !std::isfinite(z[u])) continue;
      ++n;
      if (!hit_box.contains(cv::Point(u, v))) continue;
      double t = 0;
      if (!body.hit(u, v, t) || std::fabs(z[u] - t) > tol) continue;
      if (has_plane && behind_soil(plane, cam, u, v, t)) continue;  // buried
      ++on;
    }
  }
  return n > 0 ? static_cast<double>(on) / static_cast<double>(n) : 0.0;
}

// visible_labels with the segments' label_boxes given (identify_segments has them).
VisibleLabels visible_labels_in(const cv::Mat& depth, const Camera& cam, const cv::Mat& segments,
                                const std::vector<Detection>& detections, const std::vector<BodyOfRevolution>& catalog,
                                const std::vector<cv::Rect>& boxes, CastCache* cache = nullptr) {
  if (cache) cache->entries.clear();
  VisibleLabels out;
  out.labels = cv::Mat(depth.size(), CV_32S, cv::Scalar(0));
  out.model_depth_mm = cv::Mat(depth.size(), CV_32F, cv::Scalar(kNaN));
  for (size_t k = 0; k < detections.size(); ++k) {
    const Detection& d = detections[k];
    const BodyOfRevolution& model = model_of(catalog, d.obj_id);
    const cv::Rect seg_box = box_of(boxes, d.segment_label);
    const cv::Vec3d plane = soil_ring_plane(depth, segments, d.segment_label, seg_box, cam);
    out.soil_plane.push_back(plane);
    const bool has_plane = plane[2] != 0.0;
    const double tol = std::max(3.0, 4.0 * d.rms_mm);
    const BodyCaster body(model, d.pose_m2c, cam);
    // Only pixels within kNearPx of the segment are cast: the body's visible part is the
    // segment plus the band along the soil line that height could not tell from the soil.
    const cv::Rect whole = body_box(model, d.pose_m2c, cam);
    cv::Rect box = whole & cv::Rect(seg_box.x - kNearPx, seg_box.y - kNearPx, seg_box.width + 2 * kNearPx,
                                    seg_box.height + 2 * kNearPx);
    if (box.area() == 0) continue;
    CastCache::Entry* cast = nullptr;
    if (cache) {
      cache->entries.emplace_back();
      cast = &cache->entries.back();
      cast->model = &model;
      cast->pose = d.pose_m2c;
      cast->box = whole;
      cast->state.assign(size_t(whole.area()), 0);
      cast->t.assign(size_t(whole.area()), 0.0);
    }
    cv::Mat near;
    cv::dilate(segments(box) == d.segment_label, near, cv::Mat::ones(2 * kNearPx + 1, 2 * kNearPx + 1, CV_8U),
               cv::Point(-1, -1), 1, cv::BORDER_CONSTANT, cv::Scalar(0));
    for (int v = box.y; v < box.y + box.height; ++v) {
      const float* z = depth.ptr<float>(v);
      float* zm = out.model_depth_mm.ptr<float>(v);
      int32_t* lab = out.labels.ptr<int32_t>(v);
      const uint8_t* nr = near.ptr<uint8_t>(v - box.y) - box.x;
      for (int u = box.x; u < box.x + box.width; ++u) {
        if (!nr[u]) continue;
        double t = 0;
        const bool hit = body.hit(u, v, t);
        if (cast) cast->set(u, v, hit, t);
        if (!hit) continue;
        if (has_plane && behind_soil(plane, cam, u, v, t)) continue;  // buried
        if (std::isfinite(z[u])) {
          if (std::fabs(z[u] - t) > tol) continue;  // an occluder in front, or nothing there
        } else if (!has_plane) {
          continue;  // a dropout, and no soil to tell buried from visible
        }
        if (!(t < zm[u])) {
          if (std::isfinite(zm[u])) continue;  // a nearer body holds the pixel
        }
        zm[u] = static_cast<float>(t);
        lab[u] = static_cast<int32_t>(k) + 1;
      }
    }
  }
  return out;
}

}  // namespace

VisibleLabels visible_labels(const cv::Mat& depth, const Camera& cam, const cv::Mat& segments,
                             const std::vector<Detection>& detections, const std::vector<BodyOfRevolution>& catalog) {
  if (depth.empty() || depth.type() != CV_32FC1) throw InvalidInput("visible_labels: depth must be CV_32FC1");
  if (depth.cols != cam.width || depth.rows != cam.height)
    throw InvalidInput("visible_labels: depth and camera sizes differ");
  if (segments.size() != depth.size() || segments.type() != CV_32SC1)
    throw InvalidInput("visible_labels: segments must be CV_32SC1 of the depth image's size");
  return visible_labels_in(depth, cam, segments, detections, catalog, label_boxes(segments));
}

// Fit the segments, then fit again what the fitted bodies leave unexplained in a segment that
// produced a detection (one segment over a stack of shells: the first fit explains the nearer
// shell, the rest is the other one), and label the visible pixels of every body.
IdentifyResult identify_segments(const cv::Mat& depth, const Camera& cam, const std::vector<BodyOfRevolution>& catalog,
                                 const Config& config, const cv::Mat& labels) {
  {
    cv::Mat compact;
    std::vector<int> ids;
    if (labels.type() == CV_32SC1 && detail::compact_labels(labels, compact, ids)) {
      IdentifyResult r = identify_segments(depth, cam, catalog, config, compact);
      detail::restore_label_ids(r, ids, labels);
      return r;
    }
  }
  const bool refit = config.match.refit_residual;
  std::vector<PartialFit> partial;
  IdentifyResult out = fit_segments(depth, cam, catalog, config, labels, refit ? &partial : nullptr);
  auto t0 = std::chrono::steady_clock::now();
  double vis_ms = 0;
  auto lap = [&]() {
    const auto now = std::chrono::steady_clock::now();
    vis_ms += std::chrono::duration<double, std::milli>(now - t0).count();
    t0 = now;
  };
  // fit_segments on one region (mask != 0) as a segment of its own, its time in the fit stages
  // (not in "visible"); the detection when exactly one came out, labelled `label`.
  auto fit_as_one = [&](const cv::Mat& mask, int label, Detection& d) {
    lap();
    cv::Mat alone(depth.size(), CV_32S, cv::Scalar(0));
    alone.setTo(1, mask);
    IdentifyResult again = fit_segments(depth, cam, catalog, config, alone);
    for (auto& [stage, ms] : again.stage_ms) out.stage_ms[stage] += ms;
    t0 = std::chrono::steady_clock::now();
    if (again.detections.size() != 1) return false;
    d = std::move(again.detections[0]);
    d.segment_label = label;
    return true;
  };
  out.labels = labels.clone();
  // The first fits: accepted ones, then the partial ones.
  const size_t n_ok = out.detections.size();
  std::vector<Detection> first = out.detections;
  for (const auto& p : partial) first.push_back(p.detection);
  // (out.labels is the checked input: visible_labels' own checks hold.)
  const std::vector<cv::Rect> seg_boxes = label_boxes(out.labels);
  CastCache casts;  // the casts of the latest `vis`, for the free-space gate (sight_counts)
  VisibleLabels vis = visible_labels_in(depth, cam, out.labels, first, catalog, seg_boxes, &casts);
  // `vis` again (visible_labels' result) after the detections or labels changed.
  auto visible_again = [&]() {
    return visible_labels_in(depth, cam, out.labels, out.detections, catalog, label_boxes(out.labels), &casts);
  };
  std::vector<char> partial_ok(partial.size(), 0);
  if (refit && !first.empty()) {
    // The unexplained part: segment pixels with depth, not visible pixels of a body, and more than
    // 3 px from them (the edge of a fit).
    cv::Mat explained;
    cv::dilate(vis.labels > 0, explained, cv::Mat::ones(7, 7, CV_8U));
    cv::Mat residual_labels(depth.size(), CV_32S, cv::Scalar(0));
    std::vector<size_t> source;  // residual label - max_label - 1 -> index in `first`
    // The largest label (labels are >= 0: fit_segments checked): the last box's, from the same pass.
    const double max_label = seg_boxes.empty() ? 0.0 : double(seg_boxes.size() - 1);
    int32_t next = static_cast<int32_t>(max_label);
    for (size_t k = 0; k < first.size(); ++k) {
      const int l = first[k].segment_label;
      const cv::Vec3d plane = vis.soil_plane[k];
      if (plane[2] == 0.0) continue;  // no soil around: nothing tells what stands out
      const cv::Rect sb = box_of(seg_boxes, l);
      if (sb.area() == 0) continue;
      const cv::Mat rest = (out.labels(sb) == l) & (explained(sb) == 0) & (depth(sb) == depth(sb));
      cv::Mat cc_box, stats, centroids;
      const int nc = cv::connectedComponentsWithStats(rest, cc_box, stats, centroids, 8, CV_32S);
      if (nc < 2) continue;
      cv::Mat cc(depth.size(), CV_32S, cv::Scalar(0));  // component ids in image coordinates
      cc_box.copyTo(cc(sb));
      for (int c = 1; c < nc; ++c) {
        stats.at<int>(c, cv::CC_STAT_LEFT) += sb.x;
        stats.at<int>(c, cv::CC_STAT_TOP) += sb.y;
      }
      for (int c = 1; c < nc; ++c) {
        // A shell's second view must be a sizeable piece: the smallest view of a shell with 20 %
        // exposure at 700 mm (an upright one's top) is about 2,400 px; fragments along the
        // first body's edge are not (one of 253 px fitted a shell 82 mm under the soil).
        if (stats.at<int>(c, cv::CC_STAT_AREA) < std::max(config.match.min_segment_px, kMinResidualPx)) continue;
        // It must stand out of the soil as an object does (segment.min_object_height_mm, or
        // min_elongated_height_mm when shell-shaped).
        const cv::Rect b(stats.at<int>(c, cv::CC_STAT_LEFT), stats.at<int>(c, cv::CC_STAT_TOP),
                         stats.at<int>(c, cv::CC_STAT_WIDTH), stats.at<int>(c, cv::CC_STAT_HEIGHT));
        double top = -INFINITY;
        PlanarMoments mom;
        for (int v = b.y; v < b.y + b.height; ++v)
          for (int u = b.x; u < b.x + b.width; ++u) {
            if (cc.at<int32_t>(v, u) != c) continue;
            const double inv = plane[0] * (u - cam.cx()) + plane[1] * (v - cam.cy()) + plane[2];
            if (inv > 0) top = std::max(top, 1.0 / inv - depth.at<float>(v, u));
            mom.add(u, v);
          }
        const SegmentConfig& sc = config.segment;
        const bool tall = top >= sc.min_object_height_mm;
        const bool shell_like = sc.min_elongated_height_mm > 0 && top >= sc.min_elongated_height_mm &&
                                mom.elongated(kElongatedMinLengthPx);
        if (!tall && !shell_like) continue;
        residual_labels(sb).setTo(++next, cc_box == c);
        source.push_back(k);
      }
    }
    std::vector<Detection> second;
    if (next > max_label) {
      lap();
      IdentifyResult more = fit_segments(depth, cam, catalog, config, residual_labels);
      for (auto& [stage, ms] : more.stage_ms) out.stage_ms[stage] += ms;
      t0 = std::chrono::steady_clock::now();
      second = std::move(more.detections);
      for (auto& n : more.notes) out.notes.push_back("unexplained part: " + n);
    }
    // A partial first fit stands when a second fit explains more of its segment and both
    // together explain match.min_explained of it.
    std::vector<char> keep_second(second.size(), 0);
    for (size_t j = 0; j < second.size(); ++j) keep_second[j] = source[second[j].segment_label - max_label - 1] < n_ok;
    if (!partial.empty() && !second.empty()) {
      // The partial first fit was made on the whole segment, the second body's pixels included:
      // on a range image that blurs the step between stacked shells (stereo) they pull it off
      // the nearer shell (condition 9: 63 mm off, at 1.56 mm RMS). Fit it again on the segment
      // without what the well-fitted second bodies explain (and 3 px around), as a segment of
      // its own: it must then explain match.min_explained of that part.
      std::vector<Detection> good_second;
      std::vector<size_t> good_src;
      for (size_t j = 0; j < second.size(); ++j)
        if (second[j].rms_mm < config.match.noise_mm) {
          good_second.push_back(second[j]);
          good_src.push_back(source[second[j].segment_label - max_label - 1]);
        }
      if (!good_second.empty()) {
        cv::Mat second_labels = out.labels.clone();
        residual_labels.copyTo(second_labels, residual_labels > 0);
        const VisibleLabels sv = visible_labels(depth, cam, second_labels, good_second, catalog);
        for (size_t p = 0; p < partial.size(); ++p) {
          const size_t k = n_ok + p;
          cv::Mat others(depth.size(), CV_8U, cv::Scalar(0));  // pixels of k's second bodies
          for (size_t j = 0; j < good_second.size(); ++j)
            if (good_src[j] == k) others.setTo(255, sv.labels == static_cast<int32_t>(j) + 1);
          if (cv::countNonZero(others) == 0) continue;
          cv::dilate(others, others, cv::Mat::ones(7, 7, CV_8U));
          const int l = first[k].segment_label;
          Detection d;
          if (!fit_as_one((out.labels == l) & (others == 0), l, d)) continue;  // kept as it was: the tests below decide
          d.pixels = first[k].pixels;
          first[k] = d;
          partial[p].detection = std::move(d);
        }
      }
      std::vector<Detection> trial(first);
      for (const auto& d : second) trial.push_back(d);
      cv::Mat trial_labels = out.labels.clone();  // the second fits' segments are the residual parts
      residual_labels.copyTo(trial_labels, residual_labels > 0);
      const VisibleLabels tv = visible_labels(depth, cam, trial_labels, trial, catalog);
      for (size_t p = 0; p < partial.size(); ++p) {
        const size_t k = n_ok + p;
        std::vector<int32_t> mine{static_cast<int32_t>(k) + 1};  // visible labels of k and its second fits
        for (size_t j = 0; j < second.size(); ++j)
          if (source[second[j].segment_label - max_label - 1] == k && second[j].rms_mm < config.match.noise_mm)
            mine.push_back(static_cast<int32_t>(first.size() + j) + 1);
        if (mine.size() < 2 || !(first[k].rms_mm < config.match.noise_mm)) continue;
        if (covered_fraction(depth, cam, out.labels, first[k].segment_label, tv.labels, mine, vis.soil_plane[k],
                             config.segment.min_seed_height_mm) < config.match.min_explained)
          continue;
        partial_ok[p] = 1;
        for (size_t j = 0; j < second.size(); ++j)
          if (source[second[j].segment_label - max_label - 1] == k && second[j].rms_mm < config.match.noise_mm)
            keep_second[j] = 1;
      }
    }
    // A partial fit with no second body: it stands when it explains min_explained of the part
    // of its segment that stands out of the soil (a blurred range image widens a segment's
    // foot onto the soil around it, which no body explains), and its residuals are at the
    // noise level (match.noise_mm): a wide foot of exact soil pulls a wrong type's fit to
    // 1.5 mm RMS where the right one has 0.1 mm (measured on a synthetic 70 px foot).
    for (size_t p = 0; p < partial.size(); ++p) {
      if (partial_ok[p] || !(partial[p].detection.rms_mm < config.match.noise_mm)) continue;
      const size_t k = n_ok + p;
      const std::vector<int32_t> mine{static_cast<int32_t>(k) + 1};
      if (covered_fraction(depth, cam, out.labels, first[k].segment_label, vis.labels, mine, vis.soil_plane[k],
                           config.segment.min_seed_height_mm) >= config.match.min_explained)
        partial_ok[p] = 1;
    }
    std::vector<Detection> final_dets(first.begin(), first.begin() + static_cast<std::ptrdiff_t>(n_ok));
    for (size_t p = 0; p < partial.size(); ++p)
      if (partial_ok[p]) final_dets.push_back(partial[p].detection);
    for (size_t j = 0; j < second.size(); ++j) {
      if (!keep_second[j]) continue;
      out.labels.setTo(second[j].segment_label, residual_labels == second[j].segment_label);
      final_dets.push_back(std::move(second[j]));
    }
    const bool changed = final_dets.size() != n_ok;  // else: the accepted first fits alone, as computed
    out.detections = std::move(final_dets);
    if (changed || !partial.empty()) vis = visible_again();
  }
  for (size_t p = 0; p < partial.size(); ++p)
    if (!partial_ok[p]) out.notes.push_back(partial[p].note);
  // Pieces of one body on both sides of an occluder (match.join_pieces): a segment that gave no
  // detection, most of whose valid pixels a detection's fitted body explains (visible there, on
  // the observed range), is that body's, and the two segments are fitted again as one. Paper
  // condition 9, 90 mm, seed 1: the upper shell's nose lies across the middle of the lower one,
  // which the segmentation cut in two; the 996 px piece stood 12 mm out of its surroundings and
  // was dropped, and the other piece alone was fitted as a 75 mm shell 26 mm off. The fit of that
  // piece explains 668 of the dropped piece's 969 px; both together fit the 90 mm shell.
  if (config.match.join_pieces && !out.detections.empty()) {
    const std::vector<cv::Rect> boxes = label_boxes(out.labels);
    std::vector<char> fitted(boxes.size(), 0);
    for (const auto& d : out.detections)
      if (d.segment_label > 0 && static_cast<size_t>(d.segment_label) < fitted.size()) fitted[d.segment_label] = 1;
    std::vector<std::vector<int>> pieces(out.detections.size());  // per detection, the segments it explains
    for (size_t l = 1; l < boxes.size(); ++l) {
      if (fitted[l] || boxes[l].area() == 0) continue;
      int best = -1;
      double best_fraction = kPieceExplained;
      for (size_t k = 0; k < out.detections.size(); ++k) {
        const double f = explained_fraction(depth, cam, out.labels, static_cast<int>(l), boxes[l], out.detections[k],
                                            model_of(catalog, out.detections[k].obj_id), vis.soil_plane[k]);
        if (f >= best_fraction) best = static_cast<int>(k), best_fraction = f;
      }
      if (best >= 0) pieces[best].push_back(static_cast<int>(l));
    }
    bool joined = false;
    for (size_t k = 0; k < out.detections.size(); ++k) {
      if (pieces[k].empty()) continue;
      const int l = out.detections[k].segment_label;
      cv::Mat uni = out.labels == l;
      std::string ids;
      for (int p : pieces[k]) {
        uni.setTo(255, out.labels == p);
        ids += (ids.empty() ? "" : ", ") + std::to_string(p);
      }
      Detection d;
      if (!fit_as_one(uni, l, d)) continue;
      out.labels.setTo(l, uni);
      out.notes.push_back("segment " + std::to_string(l) + ": its fitted body explains segment" +
                          (pieces[k].size() > 1 ? "s " : " ") + ids + "; fitted again with " +
                          (pieces[k].size() > 1 ? "them" : "it") + " as one segment");
      out.detections[k] = std::move(d);
      joined = true;
    }
    if (joined) vis = visible_labels(depth, cam, out.labels, out.detections, catalog);
  }
  // Interpenetrating detections are one object: the groups (connected through pairs) are fitted
  // again as one segment, the union of theirs. When that fit explains it (match.min_explained),
  // it replaces the group, labelled as the largest segment of it; otherwise the group stays as
  // it is, with a note.
  const size_t nd = out.detections.size();
  std::vector<int> group(nd);
  for (size_t k = 0; k < nd; ++k) group[k] = static_cast<int>(k);
  auto root = [&](int k) {
    while (group[k] != k) k = group[k] = group[group[k]];
    return k;
  };
  bool any_overlap = false;
  for (size_t i = 0; i < nd; ++i)
    for (size_t j = i + 1; j < nd; ++j)
      if (interpenetrate(out.detections[i], model_of(catalog, out.detections[i].obj_id), out.detections[j],
                         model_of(catalog, out.detections[j].obj_id))) {
        group[root(static_cast<int>(j))] = root(static_cast<int>(i));
        any_overlap = true;
      }
  if (any_overlap) {
    std::vector<Detection> kept;
    std::vector<char> done(nd, 0);
    for (size_t i = 0; i < nd; ++i) {
      if (done[i]) continue;
      std::vector<size_t> members;
      for (size_t j = i; j < nd; ++j)
        if (root(static_cast<int>(j)) == root(static_cast<int>(i))) members.push_back(j), done[j] = 1;
      if (members.size() == 1) {
        kept.push_back(std::move(out.detections[i]));
        continue;
      }
      cv::Mat uni(depth.size(), CV_8U, cv::Scalar(0));
      size_t largest = members[0];
      std::string ids;
      for (size_t j : members) {
        uni.setTo(255, out.labels == out.detections[j].segment_label);
        if (out.detections[j].pixels > out.detections[largest].pixels) largest = j;
        ids += (ids.empty() ? "" : ", ") + std::to_string(out.detections[j].segment_label);
      }
      const int l = out.detections[largest].segment_label;
      Detection d;
      if (fit_as_one(uni, l, d)) {
        for (size_t j : members) out.labels.setTo(l, out.labels == out.detections[j].segment_label);
        out.notes.push_back("segments " + ids + ": their fits interpenetrate; fitted again as one segment");
        kept.push_back(std::move(d));
      } else {
        // Kept as they are: the union explains no single body. (The simulator can place two
        // bodies that interpenetrate, random seed 120, and both fits are then right to 0.5 mm.)
        out.notes.push_back("segments " + ids + ": their fits interpenetrate and do not fit as one; kept as they are");
        for (size_t j : members) kept.push_back(std::move(out.detections[j]));
      }
    }
    out.detections = std::move(kept);
    vis = visible_again();
  }
  // A detection fitted again without the pixels of its segment that its fitted body does not
  // show (match.refit_visible). The segment is a guess at the object's pixels; the fitted body
  // is a better one. On the stereo range the segmentation takes blurred soil beside a shell into
  // its segment (paper condition 4: 1,299 soil px of 6,625, which pulled the fit 7 mm / 3.7 deg
  // off). Done when those pixels are kRefitVisibleDiff of the segment; the new fit replaces the
  // old one when its RMS is below kRefitVisibleRms of the old one's, and the same is tried once
  // more with the new fit's body. Soil in a fit raises its RMS far above the noise: leaving it
  // out took the RMS to 0.52-0.69 of before (paper preset, stereo: conditions 2 and 4). Leaving
  // out a fit's worst-explained pixels lowers the RMS anyway: by 0.89-0.94 on the upright noses
  // of condition 6 (depth path), whose axes then moved within their noise (over 80 noise draws
  // the axis RMS and the types were unchanged), so those fits are kept.
  // Pixels the body shows outside the segment are not added: that mask is the winning type's
  // silhouette, and fitting it again favours that type (condition 6, 80 noise draws: types
  // right 69 -> 66, although the axis RMS improved by 5-12 %).
  if (config.match.refit_visible && !out.detections.empty()) {
    constexpr double kRefitVisibleDiff = 0.15, kRefitVisibleRms = 0.8;
    std::vector<char> redo(out.detections.size(), 1);
    const cv::Mat valid = depth == depth;
    for (int pass = 0; pass < 2; ++pass) {
      bool changed = false;
      for (size_t k = 0; k < out.detections.size(); ++k) {
        if (!redo[k]) continue;
        redo[k] = 0;
        Detection& d = out.detections[k];
        const cv::Mat seg = (out.labels == d.segment_label) & valid;
        const cv::Mat mine = seg & (vis.labels == static_cast<int32_t>(k) + 1);
        const int nseg = cv::countNonZero(seg), nmine = cv::countNonZero(mine);
        if (pass == 0 && (nseg == 0 || nseg - nmine < kRefitVisibleDiff * nseg)) continue;
        Detection r;
        if (!fit_as_one(mine, d.segment_label, r)) continue;
        if (!(r.rms_mm < kRefitVisibleRms * d.rms_mm)) continue;
        r.pixels = d.pixels;
        d = std::move(r);
        redo[k] = 1;
        changed = true;
      }
      if (!changed) break;
      vis = visible_again();
    }
  }
  // Plausibility of each final detection: the camera cannot see through it, and enough of it
  // lies in the image for the range there to contradict it if it were wrong.
  if ((config.match.free_space_gate || config.match.min_in_view_fraction > 0.0) && !out.detections.empty()) {
    std::vector<Detection> kept;
    for (auto& d : out.detections) {
      const BodyOfRevolution& model = model_of(catalog, d.obj_id);
      if (config.match.min_in_view_fraction > 0.0) {
        const double f = in_view_fraction(d, model, cam);
        if (f < config.match.min_in_view_fraction) {
          out.notes.push_back("segment " + std::to_string(d.segment_label) + ": only " +
                              std::to_string(static_cast<int>(std::lround(100.0 * f))) + " % of its fitted " + d.name +
                              " lies in the image (< match.min_in_view_fraction); not reported");
          continue;
        }
      }
      if (!config.match.free_space_gate) {
        kept.push_back(std::move(d));
        continue;
      }
      const SightCounts c = sight_counts(depth, cam, d, model, &casts);
      if (c.through > std::max(static_cast<double>(kSeeThroughMinPx), kSeeThroughFraction * c.on)) {
        out.notes.push_back("segment " + std::to_string(d.segment_label) + ": its fitted " + d.name + " would hide " +
                            std::to_string(c.through) + " px of the observed range, seen more than 20 mm behind it (it lies on " +
                            std::to_string(c.on) + " px); not reported (match.free_space_gate)");
        continue;
      }
      kept.push_back(std::move(d));
    }
    const bool dropped = kept.size() != out.detections.size();
    out.detections = std::move(kept);  // (every detection was moved into `kept`)
    if (dropped) vis = visible_labels(depth, cam, out.labels, out.detections, catalog);
  }
  out.object_labels = vis.labels;
  lap();
  out.stage_ms["visible"] = vis_ms;  // the second fit's time is in the fit stages
  out.stage_ms["total"] += vis_ms;
  return out;
}

}  // namespace excavision
