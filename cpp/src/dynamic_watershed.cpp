// Paper Section 4.3 (2): the dynamic-threshold watershed, in two exact formulations.
//
// Raising a water level (a distance threshold) one step at a time and following the connected
// set below the level that holds a seed visits exactly the nodes of the component tree of the
// lower level sets {depth < level} on the path from the seed's minimum to the root.
//
// dynamic_watershed_tree: the tree is built once (union-find over the pixels sorted by level with
// a counting sort, Berger et al. 2007, "Effective component tree computation"), and every seed
// climbs its own path until one step adds >= max_area_step_px pixels (an MSER-like
// area-stability rule) or the next node would hold another seed's minimum. O(N alpha(N)).
//
// dynamic_watershed (default): the same levels flooded with one hierarchical queue, Vincent &
// Soille 1991 style (one FIFO per level), all seeds at once. Where two regions meet they keep
// growing side by side instead of both stopping (the tree cannot share a node between two
// seeds), which is what separates touching objects; on isolated objects the two agree pixel for
// pixel (tested). Only the objects and one ring of soil per object are ever visited.
#include "excavision/dynamic_watershed.hpp"

#include <opencv2/imgproc.hpp>

#include <cmath>
#include <cstdint>
#include <map>
#include <string>

#include "excavision/errors.hpp"

namespace excavision {
namespace {

constexpr int64_t kMaxLevels = int64_t{1} << 20;  // one FIFO per level
// 4-neighbours first, then the diagonals: the order only fixes ties in the steepest descent.
constexpr int kDx[8] = {1, -1, 0, 0, 1, -1, 1, -1};
constexpr int kDy[8] = {0, 0, 1, -1, 1, -1, -1, 1};

void check_config(const SegmentConfig& cfg) {
  if (!(std::isfinite(cfg.level_step_mm) && cfg.level_step_mm > 0.0))
    throw InvalidInput("segment.level_step_mm must be finite and > 0");
  if (cfg.max_area_step_px < 1) throw InvalidInput("segment.max_area_step_px must be >= 1");
  if (!(std::isfinite(cfg.min_growth_mm) && cfg.min_growth_mm >= 0.0))
    throw InvalidInput("segment.min_growth_mm must be finite and >= 0");
  if (cfg.connectivity != 4 && cfg.connectivity != 8) throw InvalidInput("segment.connectivity must be 4 or 8");
  if (cfg.smoothing_radius_px < 0) throw InvalidInput("segment.smoothing_radius_px must be >= 0");
  if (cfg.min_region_area_px < 1) throw InvalidInput("segment.min_region_area_px must be >= 1");
}

// Paper 4.3 (2): one level step that adds >= max_area_step_px pixels means the water reached the
// soil -- once the water is min_growth_mm below the region's minimum (0 = literal rule).
struct StopRule {
  int64_t wait_levels;  // levels below the minimum before the rule applies
  int64_t max_step_px;
  explicit StopRule(const SegmentConfig& cfg)
      : wait_levels(static_cast<int64_t>(std::ceil(cfg.min_growth_mm / cfg.level_step_mm - 1e-9))),
        max_step_px(cfg.max_area_step_px) {}
  bool too_large(int64_t added, int32_t level, int32_t first_level) const {
    return level > first_level && level - first_level >= wait_levels && added >= max_step_px;
  }
};

inline int32_t find_root(std::vector<int32_t>& zpar, int32_t p) {
  while (zpar[p] != p) {
    zpar[p] = zpar[zpar[p]];  // path halving
    p = zpar[p];
  }
  return p;
}

struct Prepared {
  int rows = 0, cols = 0, n = 0, n_valid = 0;
  float dmin = 0;
  double step = 1;
  int32_t n_levels = 0;
  cv::Mat depth;                 // continuous CV_32F
  cv::Mat valid;                 // CV_8U 0/1
  std::vector<int32_t> level;    // -1 = invalid (only when asked for)
  float inv_step = 1;
  int32_t level_of(float z) const {
    return std::min<int32_t>(n_levels - 1, static_cast<int32_t>((z - dmin) * inv_step));
  }
};

Prepared prepare(const cv::Mat& depth, const std::vector<cv::Point>& seeds, const SegmentConfig& cfg,
                 DynamicWatershedResult& res, bool with_levels) {
  if (depth.empty() || depth.type() != CV_32FC1)
    throw InvalidInput("dynamic_watershed: depth must be a non-empty CV_32FC1 image (mm, NaN invalid)");
  check_config(cfg);
  Prepared P;
  P.rows = depth.rows;
  P.cols = depth.cols;
  if (static_cast<int64_t>(P.rows) * P.cols > INT32_MAX) throw InvalidInput("dynamic_watershed: image too large");
  P.n = P.rows * P.cols;
  P.depth = depth.isContinuous() ? depth : depth.clone();
  const float* z = P.depth.ptr<float>(0);
  res.grown = cv::Mat(P.rows, P.cols, CV_32S, cv::Scalar(0));
  res.minima = seeds;
  res.kept.assign(seeds.size(), false);
  res.level_mm.assign(seeds.size(), std::nan(""));
  res.grown_area_px.assign(seeds.size(), 0);
  for (size_t k = 0; k < seeds.size(); ++k) {
    const cv::Point s = seeds[k];
    if (s.x < 0 || s.y < 0 || s.x >= P.cols || s.y >= P.rows)
      throw InvalidInput("dynamic_watershed: seed " + std::to_string(k) + " at (x=" + std::to_string(s.x) +
                         ", y=" + std::to_string(s.y) + ") is outside the image");
    if (!std::isfinite(z[s.y * P.cols + s.x]))
      throw InvalidInput("dynamic_watershed: seed " + std::to_string(k) + " at (x=" + std::to_string(s.x) +
                         ", y=" + std::to_string(s.y) + ") is on an invalid (NaN) depth pixel");
  }
  P.valid = cv::Mat(P.rows, P.cols, CV_8U);
  uint8_t* valid = P.valid.data;
  const int n = P.n;
  float dmin = INFINITY, dmax = -INFINITY;
  int n_valid = 0;
  for (int i = 0; i < n; ++i) {
    const float zi = z[i];
    const bool ok = std::isfinite(zi);
    valid[i] = ok ? 1 : 0;
    if (!ok) continue;
    ++n_valid;
    dmin = zi < dmin ? zi : dmin;
    dmax = zi > dmax ? zi : dmax;
  }
  P.n_valid = n_valid;
  if (with_levels) P.level.assign(P.n, -1);
  if (P.n_valid == 0) return P;
  P.dmin = dmin;
  P.step = cfg.level_step_mm;
  const double span = (static_cast<double>(dmax) - dmin) / P.step;
  if (span >= static_cast<double>(kMaxLevels))
    throw InvalidInput("dynamic_watershed: depth range " + std::to_string(dmax - dmin) + " mm / level_step_mm " +
                       std::to_string(P.step) + " needs more than 2^20 levels");
  P.n_levels = static_cast<int32_t>(span) + 1;
  P.inv_step = static_cast<float>(1.0 / P.step);
  if (with_levels)
    for (int i = 0; i < P.n; ++i)
      if (P.valid.data[i]) P.level[i] = P.level_of(z[i]);
  return P;
}

// Paper: "descend to the local minimum" -- steepest descent in distance from the seed.
int32_t descend(const Prepared& P, cv::Point seed, int nn) {
  const float* z = P.depth.ptr<float>(0);
  int32_t p = seed.y * P.cols + seed.x;
  while (true) {
    const int y = p / P.cols, x = p % P.cols;
    int32_t best = p;
    for (int j = 0; j < nn; ++j) {
      const int yy = y + kDy[j], xx = x + kDx[j];
      if (yy < 0 || yy >= P.rows || xx < 0 || xx >= P.cols) continue;
      const int32_t q = yy * P.cols + xx;
      if (P.valid.data[q] && z[q] < z[best]) best = q;
    }
    if (best == p) return p;
    p = best;
  }
}

}  // namespace

DynamicWatershedResult dynamic_watershed_tree(const cv::Mat& depth, const std::vector<cv::Point>& seeds,
                                              const SegmentConfig& cfg) {
  DynamicWatershedResult res;
  const Prepared P = prepare(depth, seeds, cfg, res, true);
  if (P.n_valid == 0) {
    res.labels = res.grown.clone();
    return res;
  }
  const int rows = P.rows, cols = P.cols, n = P.n, n_valid = P.n_valid;
  const std::vector<int32_t>& level = P.level;
  std::vector<int32_t> order(n_valid);
  {  // valid pixels sorted by level (counting sort, stable in raster order)
    std::vector<int32_t> start(static_cast<size_t>(P.n_levels) + 1, 0);
    for (int i = 0; i < n; ++i)
      if (level[i] >= 0) ++start[level[i] + 1];
    for (int32_t l = 0; l < P.n_levels; ++l) start[l + 1] += start[l];
    for (int i = 0; i < n; ++i)
      if (level[i] >= 0) order[start[level[i]]++] = i;
  }

  const int nn = cfg.connectivity == 8 ? 8 : 4;
  // Union-find: `parent` keeps the tree (a parent is always processed later), `zpar` is the
  // compressed forest used only to find the current root of a neighbour's component.
  std::vector<int32_t> parent(n, -1), zpar(n, -1), area(n, 0);
  for (int32_t p : order) {
    parent[p] = p;
    zpar[p] = p;
    const int y = p / cols, x = p % cols;
    for (int k = 0; k < nn; ++k) {
      const int yy = y + kDy[k], xx = x + kDx[k];
      if (yy < 0 || yy >= rows || xx < 0 || xx >= cols) continue;
      const int32_t q = yy * cols + xx;
      if (parent[q] < 0) continue;  // invalid or not yet flooded
      const int32_t r = find_root(zpar, q);
      if (r != p) {
        parent[r] = p;
        zpar[r] = p;
      }
    }
  }
  for (int32_t p : order) {
    ++area[p];
    if (parent[p] != p) area[parent[p]] += area[p];
  }
  // Canonical form: every pixel points to the representative of its node (the last pixel of its
  // level flooded in that component), and a representative to its parent node.
  for (int i = n_valid - 1; i >= 0; --i) {
    const int32_t p = order[i], q = parent[p];
    if (level[parent[q]] == level[q]) parent[p] = parent[q];
  }
  auto is_node = [&](int32_t p) { return parent[p] == p || level[parent[p]] != level[p]; };
  auto node_of = [&](int32_t p) { return is_node(p) ? p : parent[p]; };

  std::vector<int32_t> start(seeds.size(), -1);
  std::map<int32_t, size_t> first_at;
  for (size_t k = 0; k < seeds.size(); ++k) {
    const int32_t p = descend(P, seeds[k], nn);
    res.minima[k] = cv::Point(p % cols, p / cols);
    start[k] = node_of(p);
    if (first_at.emplace(start[k], k).second) res.kept[k] = true;  // else: same component as an earlier seed
  }

  // How many seed minima each node holds (children are processed before their parents).
  std::vector<int32_t> held(n, 0);
  auto count_held = [&]() {
    std::fill(held.begin(), held.end(), 0);
    for (size_t k = 0; k < seeds.size(); ++k)
      if (res.kept[k]) held[start[k]] = 1;
    for (int32_t p : order)
      if (is_node(p) && parent[p] != p) held[parent[p]] += held[p];
  };
  count_held();
  for (size_t k = 0; k < seeds.size(); ++k)
    if (res.kept[k] && held[start[k]] > 1) res.kept[k] = false;  // starts on a saddle above other minima
  count_held();

  // Climb: raise the level while one step adds < max_area_step_px and no other seed is reached.
  const StopRule rule(cfg);
  std::vector<int32_t> label(n, 0);
  for (size_t k = 0; k < seeds.size(); ++k) {
    if (!res.kept[k]) continue;
    int32_t node = start[k], stop = P.n_levels;
    while (true) {
      const int32_t up = parent[node];
      if (up == node) break;  // the whole connected valid set
      if (held[up] > 1 || rule.too_large(area[up] - area[node], level[up], level[start[k]])) {
        stop = level[up];     // regions do not merge / the water reached the soil
        break;
      }
      node = up;
    }
    label[node] = static_cast<int32_t>(k) + 1;
    res.level_mm[k] = P.dmin + stop * P.step;
    res.grown_area_px[k] = area[node];
  }
  // Every node below a region's top node belongs to it (parents are visited before children).
  for (int i = n_valid - 1; i >= 0; --i) {
    const int32_t p = order[i];
    if (is_node(p) && label[p] == 0 && parent[p] != p) label[p] = label[parent[p]];
  }
  int32_t* g = res.grown.ptr<int32_t>(0);
  for (int32_t p : order) g[p] = label[node_of(p)];

  res.labels = smooth_and_filter_regions(res.grown, P.valid, cfg);
  return res;
}

DynamicWatershedResult dynamic_watershed(const cv::Mat& depth, const std::vector<cv::Point>& seeds,
                                         const SegmentConfig& cfg) {
  DynamicWatershedResult res;
  const Prepared P = prepare(depth, seeds, cfg, res, false);
  if (P.n_valid == 0) {
    res.labels = res.grown.clone();
    return res;
  }
  const int rows = P.rows, cols = P.cols;
  // Levels are computed where the flood goes (objects and a ring of soil), not for every pixel.
  const float* z = P.depth.ptr<float>(0);
  auto level = [&](int32_t p) { return P.level_of(z[p]); };
  const int nn = cfg.connectivity == 8 ? 8 : 4;
  const int K = static_cast<int>(seeds.size());

  // The hierarchical queue: one FIFO per level (Vincent & Soille 1991), so a level shared by two
  // fronts is split by geodesic distance. A pixel is queued in the bucket of its own level, or of
  // the current level when it is lower (it was reached over a pass).
  struct Entry {
    int32_t pixel;
    int32_t region;  // < 0: the start of region -region - 1 (its minimum)
  };
  std::vector<std::vector<Entry>> bucket(P.n_levels);

  std::vector<int32_t> owner(P.n, 0);  // region + 1 that claimed the pixel (member or queued)
  std::vector<uint8_t> member(P.n, 0); // the pixel is in its owner's region
  std::vector<uint8_t> active(K, 0);
  std::vector<int32_t> first_level(K, -1), area(K, 0), stop_level(K, -1);
  std::vector<std::vector<int32_t>> added(K), claimed(K);

  const StopRule rule(cfg);
  std::map<int32_t, int> first_at;
  for (int k = 0; k < K; ++k) {
    const int32_t p = descend(P, seeds[k], nn);
    res.minima[k] = cv::Point(p % cols, p / cols);
    if (!first_at.emplace(p, k).second) continue;  // same minimum as an earlier seed
    bucket[level(p)].push_back({p, -k - 1});
  }

  auto claim = [&](int32_t q, int k, int32_t cur) {
    const int32_t b = std::max(level(q), cur);
    if (b >= P.n_levels) return;
    owner[q] = k + 1;
    claimed[k].push_back(q);
    bucket[b].push_back({q, k});
  };
  // A pixel given back by a frozen region goes to the first neighbouring active region, if any.
  auto reoffer = [&](int32_t p, int32_t b) {
    const int y = p / cols, x = p % cols;
    for (int j = 0; j < nn; ++j) {
      const int yy = y + kDy[j], xx = x + kDx[j];
      if (yy < 0 || yy >= rows || xx < 0 || xx >= cols) continue;
      const int32_t q = yy * cols + xx;
      if (member[q] && active[owner[q] - 1]) {
        claim(p, owner[q] - 1, b);
        return;
      }
    }
  };
  // Paper 4.3 (2): this level's step has added >= max_area_step_px pixels, so the water reached
  // the soil: the region is frozen at the previous level and gives back what it took in this step
  // (at once: the outcome cannot change, and the soil is never flooded further).
  auto freeze = [&](int k, int32_t cur) {
    active[k] = 0;
    stop_level[k] = cur;
    std::vector<int32_t> released;
    for (int32_t p : added[k]) {
      member[p] = 0;
      owner[p] = 0;
      released.push_back(p);
    }
    for (int32_t p : claimed[k])
      if (owner[p] == k + 1 && !member[p]) {
        owner[p] = 0;
        released.push_back(p);
      }
    added[k].clear();
    claimed[k].clear();
    for (int32_t p : released)
      if (owner[p] == 0) reoffer(p, cur + 1);
  };

  for (int32_t cur = 0; cur < P.n_levels; ++cur) {
    for (size_t i = 0; i < bucket[cur].size(); ++i) {
      const Entry e = bucket[cur][i];
      int k = e.region;
      if (k < 0) {
        k = -k - 1;
        if (owner[e.pixel] != 0) continue;  // another region flooded this minimum first: a duplicate
        owner[e.pixel] = k + 1;
        active[k] = 1;
        res.kept[k] = true;
        first_level[k] = cur;
      } else if (!active[k] || owner[e.pixel] != k + 1 || member[e.pixel]) {
        continue;  // stale: frozen region, re-owned or already in
      }
      member[e.pixel] = 1;
      added[k].push_back(e.pixel);
      if (rule.too_large(static_cast<int64_t>(added[k].size()), cur, first_level[k])) {
        freeze(k, cur);
        continue;
      }
      const int y = e.pixel / cols, x = e.pixel % cols;
      for (int j = 0; j < nn; ++j) {
        const int yy = y + kDy[j], xx = x + kDx[j];
        if (yy < 0 || yy >= rows || xx < 0 || xx >= cols) continue;
        const int32_t q = yy * cols + xx;
        if (P.valid.data[q] && owner[q] == 0) claim(q, k, cur);  // regions do not merge
      }
    }
    std::vector<Entry>().swap(bucket[cur]);
    for (int k = 0; k < K; ++k) {
      area[k] += static_cast<int32_t>(added[k].size());
      added[k].clear();
    }
  }

  int32_t* g = res.grown.ptr<int32_t>(0);
  for (int i = 0; i < P.n; ++i)
    if (member[i]) g[i] = owner[i];
  for (int k = 0; k < K; ++k) {
    if (!res.kept[k]) continue;
    res.grown_area_px[k] = area[k];
    const int32_t top = stop_level[k] >= 0 ? stop_level[k] : P.n_levels;
    res.level_mm[k] = P.dmin + top * P.step;
  }
  res.labels = smooth_and_filter_regions(res.grown, P.valid, cfg);
  return res;
}

cv::Mat smooth_and_filter_regions(const cv::Mat& regions, const cv::Mat& valid, const SegmentConfig& cfg) {
  check_config(cfg);
  if (regions.empty() || regions.type() != CV_32SC1)
    throw InvalidInput("smooth_and_filter_regions: regions must be a non-empty CV_32SC1 image");
  if (valid.size() != regions.size() || valid.type() != CV_8UC1)
    throw InvalidInput("smooth_and_filter_regions: valid must be CV_8UC1 of the same size as regions");
  const cv::Rect image_rect(0, 0, regions.cols, regions.rows);
  // Bounding boxes per label: (x0, y0, x1, y1) collected in one pass.
  std::map<int32_t, cv::Vec4i> extent;
  int32_t last = 0;
  cv::Vec4i* last_box = nullptr;
  for (int y = 0; y < regions.rows; ++y) {
    const int32_t* r = regions.ptr<int32_t>(y);
    for (int x = 0; x < regions.cols; ++x) {
      if (r[x] <= 0) continue;
      if (r[x] != last || !last_box) {
        last = r[x];
        auto it = extent.find(last);
        if (it == extent.end()) it = extent.emplace(last, cv::Vec4i(x, y, x, y)).first;
        last_box = &it->second;
      }
      cv::Vec4i& b = *last_box;
      b[0] = std::min(b[0], x);
      b[1] = std::min(b[1], y);
      b[2] = std::max(b[2], x);
      b[3] = std::max(b[3], y);
    }
  }
  std::map<int32_t, cv::Rect> boxes;
  for (const auto& [k, b] : extent) boxes.emplace(k, cv::Rect(b[0], b[1], b[2] - b[0] + 1, b[3] - b[1] + 1));
  cv::Mat work = cv::max(regions, 0);
  const int rad = cfg.smoothing_radius_px;
  const int pad = 2 * rad + 1;
  if (rad > 0) {
    // Opening removes spurs and one-pixel bridges, closing fills notches (paper 4.3 (2): the
    // regions are smoothed before labelling). Closing never takes a pixel of another region.
    const cv::Mat disc = cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(2 * rad + 1, 2 * rad + 1));
    for (auto& [k, box] : boxes) {
      box = cv::Rect(box.x - pad, box.y - pad, box.width + 2 * pad, box.height + 2 * pad) & image_rect;
      cv::Mat w = work(box);
      cv::Mat m = (w == k), sm;
      cv::morphologyEx(m, sm, cv::MORPH_OPEN, disc);
      cv::morphologyEx(sm, sm, cv::MORPH_CLOSE, disc);
      const cv::Mat v = valid(box);
      for (int y = 0; y < w.rows; ++y) {
        int32_t* wr = w.ptr<int32_t>(y);
        const uint8_t* sr = sm.ptr<uint8_t>(y);
        const uint8_t* vr = v.ptr<uint8_t>(y);
        for (int x = 0; x < w.cols; ++x) {
          if (wr[x] == k && !sr[x]) wr[x] = 0;
          else if (sr[x] && wr[x] == 0 && vr[x]) wr[x] = k;
        }
      }
    }
  }
  // Labelling and the area filter: each connected piece of a region is its own label.
  cv::Mat out(regions.size(), CV_32S, cv::Scalar(0));
  int32_t next = 0;
  const int conn = cfg.connectivity == 8 ? 8 : 4;
  for (const auto& [k, box_in] : boxes) {
    const cv::Rect box = rad > 0 ? box_in : (box_in & image_rect);
    const cv::Mat m = (work(box) == k);
    cv::Mat cc, stats, centroids;
    const int nc = cv::connectedComponentsWithStats(m, cc, stats, centroids, conn, CV_32S);
    std::vector<int32_t> new_label(nc, 0);
    for (int c = 1; c < nc; ++c)
      if (stats.at<int>(c, cv::CC_STAT_AREA) >= cfg.min_region_area_px) new_label[c] = ++next;
    cv::Mat o = out(box);
    for (int y = 0; y < box.height; ++y) {
      const int32_t* cr = cc.ptr<int32_t>(y);
      int32_t* orow = o.ptr<int32_t>(y);
      for (int x = 0; x < box.width; ++x)
        if (cr[x] > 0 && new_label[cr[x]]) orow[x] = new_label[cr[x]];
    }
  }
  return out;
}

}  // namespace excavision
