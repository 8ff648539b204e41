// Paper Section 4.3 (2): the dynamic-threshold watershed, in two formulations.
//
// Raising a water level (a distance threshold) one step at a time and following the connected
// set below the level that holds a seed visits exactly the nodes of the component tree of the
// lower level sets {depth < level} on the path from the seed's minimum to the root.
//
// dynamic_watershed_tree: the tree is built once (union-find over the pixels sorted by level with
// a counting sort, Berger et al. 2007, "Effective component tree computation"), and every seed
// climbs its own path until one step adds >= max_area_step_px pixels (an MSER-like
// area-stability rule, applied once the water is min_growth_mm below the minimum) or the next
// node would hold another seed's minimum. O(N alpha(N)).
//
// dynamic_watershed (default): the same levels flooded with one hierarchical queue, Vincent &
// Soille 1991 style (one FIFO per level), all seeds at once. Where two regions meet they keep
// growing side by side instead of both stopping (the tree cannot share a node between two
// seeds), which is what separates touching objects; on isolated objects the two agree pixel for
// pixel (tested). Only the objects and one ring of soil per object are ever visited.
#include "excavision/dynamic_watershed.hpp"

#include <opencv2/core/hal/intrin.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>

#include <cmath>
#include <cstdint>
#include <limits>
#include <map>
#include <memory>
#include <stdexcept>
#include <string>

#include "excavision/errors.hpp"
#include "bit_runs.hpp"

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
  bool too_large(int64_t added, int64_t level, int64_t first_level) const {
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

// The level grid is absolute: level l holds depths in [l, l + 1) * level_step_mm. (The flood then
// needs no pass over the whole image to anchor it.)
inline int64_t grid_level(float z, double inv_step) {
  const double v = static_cast<double>(z) * inv_step;
  if (!(std::abs(v) < 4.0e18)) throw InvalidInput("dynamic_watershed: level_step_mm too small for these depths");
  const int64_t t = static_cast<int64_t>(v);  // floor without a libm call
  return t - (v < static_cast<double>(t));
}

void check_seeds(const cv::Mat& depth, const std::vector<cv::Point>& seeds) {
  for (size_t k = 0; k < seeds.size(); ++k) {
    const cv::Point s = seeds[k];
    if (s.x < 0 || s.y < 0 || s.x >= depth.cols || s.y >= depth.rows)
      throw InvalidInput("dynamic_watershed: seed " + std::to_string(k) + " at (x=" + std::to_string(s.x) +
                         ", y=" + std::to_string(s.y) + ") is outside the image");
    if (!std::isfinite(depth.at<float>(s)))
      throw InvalidInput("dynamic_watershed: seed " + std::to_string(k) + " at (x=" + std::to_string(s.x) +
                         ", y=" + std::to_string(s.y) + ") is on an invalid (NaN) depth pixel");
  }
}

void init_result(DynamicWatershedResult& res, cv::Size size, const std::vector<cv::Point>& seeds,
                 cv::Mat* grown_buffer = nullptr) {
  if (grown_buffer) {
    grown_buffer->create(size, CV_32S);  // kept when the size matches
    grown_buffer->setTo(0);
    res.grown = *grown_buffer;
  } else {
    res.grown = cv::Mat(size, CV_32S, cv::Scalar(0));
  }
  res.minima = seeds;
  res.kept.assign(seeds.size(), false);
  res.level_mm.assign(seeds.size(), std::numeric_limits<double>::quiet_NaN());
  res.grown_area_px.assign(seeds.size(), 0);
}

struct Prepared {
  int rows = 0, cols = 0, n = 0, n_valid = 0;
  int64_t base = 0;              // grid level of the nearest valid depth
  double step = 1, inv_step = 1;
  int32_t n_levels = 0;
  cv::Mat depth;                 // continuous CV_32F
  cv::Mat valid;                 // CV_8U 0/1
  std::vector<int32_t> level;    // relative to base, -1 = invalid (only when asked for)
  int32_t level_of(float z) const {
    return static_cast<int32_t>(std::min<int64_t>(n_levels - 1, grid_level(z, inv_step) - base));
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
  check_seeds(P.depth, seeds);
  init_result(res, depth.size(), seeds);
  const float* z = P.depth.ptr<float>(0);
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
  P.step = cfg.level_step_mm;
  P.inv_step = 1.0 / P.step;
  P.base = grid_level(dmin, P.inv_step);
  const int64_t span = grid_level(dmax, P.inv_step) - P.base;
  if (span >= kMaxLevels)
    throw InvalidInput("dynamic_watershed: depth range " + std::to_string(dmax - dmin) + " mm / level_step_mm " +
                       std::to_string(P.step) + " needs more than 2^20 levels");
  P.n_levels = static_cast<int32_t>(span) + 1;
  if (with_levels)
    for (int i = 0; i < P.n; ++i)
      if (valid[i]) P.level[i] = P.level_of(z[i]);
  return P;
}

// Paper: "descend to the local minimum" -- steepest descent in distance from the seed.
int32_t descend(const cv::Mat& depth, cv::Point seed, int nn) {
  const float* z = depth.ptr<float>(0);
  const int rows = depth.rows, cols = depth.cols;
  int32_t p = seed.y * cols + seed.x;
  while (true) {
    const int y = p / cols, x = p % cols;
    int32_t best = p;
    for (int j = 0; j < nn; ++j) {
      const int yy = y + kDy[j], xx = x + kDx[j];
      if (yy < 0 || yy >= rows || xx < 0 || xx >= cols) continue;
      const int32_t q = yy * cols + xx;
      if (std::isfinite(z[q]) && z[q] < z[best]) best = q;
    }
    if (best == p) return p;
    p = best;
  }
}

// The smoothing and labelling of each region on bit rows (bit_runs.hpp).
struct BitScratch {
  std::vector<int> half;  // the disc's rows as centred runs (half width per row, -1 empty)
  std::vector<uint64_t> mask, m, t, src, rows;
  RunLabels lab;
};
__attribute__((noinline)) BitScratch& bit_scratch() {
  thread_local BitScratch s;
  return s;
}

// The rows of a MORPH_ELLIPSE element as centred runs (bit_runs.hpp): half[dy + r] = w when row
// dy is [-w, w].
void disc_rows(const cv::Mat& disc, std::vector<int>& half) {
  if (!centred_runs(disc, half)) throw std::logic_error("smooth_and_filter: the disc's rows are not centred runs");
}

// dst = erosion (min) or dilation (max) of the bit image src (h rows of nw words, w pixels wide)
// by the element with rows `half`, anchored at its centre, everything outside the image neutral
// (1 for the erosion, 0 for the dilation: OpenCV's default constant border of morphologyEx).
// Per row, the horizontal extremes for every half width (each from the previous one), then the
// extreme over the element's rows.
void bit_morphology(const std::vector<uint64_t>& src_in, std::vector<uint64_t>& dst, int h, int nw, int w,
                    const std::vector<int>& half, bool erode, BitScratch& bs) {
  const uint64_t fill = erode ? ~uint64_t{0} : 0;
  const uint64_t tail = w % 64 ? ~uint64_t{0} << (w % 64) : 0;  // the bits past the width
  const int r = static_cast<int>(half.size()) / 2;
  int wmax = 0;
  for (int v : half) wmax = std::max(wmax, v);
  const size_t plane = static_cast<size_t>(h) * nw;
  std::vector<uint64_t>& src = bs.src;
  src.assign(src_in.begin(), src_in.end());
  if (erode && tail)
    for (int y = 0; y < h; ++y) src[static_cast<size_t>(y) * nw + nw - 1] |= tail;
  std::vector<uint64_t>& rows = bs.rows;  // rows[(v * h + y) * nw + j]: extreme over [x - v, x + v]
  rows.resize(static_cast<size_t>(wmax + 1) * plane);
  std::copy(src.begin(), src.end(), rows.begin());
  for (int y = 0; y < h; ++y) {
    const uint64_t* s = src.data() + static_cast<size_t>(y) * nw;
    auto get = [&](int j) { return j < 0 || j >= nw ? fill : s[j]; };
    for (int v = 1; v <= wmax; ++v) {
      const uint64_t* prev = rows.data() + (static_cast<size_t>(v - 1) * h + y) * nw;
      uint64_t* cur = rows.data() + (static_cast<size_t>(v) * h + y) * nw;
      const int q = v / 64, b = v % 64;
      for (int j = 0; j < nw; ++j) {
        // pixel x + v (right neighbour v away) and x - v at bit x
        const uint64_t right = b ? (get(j + q) >> b) | (get(j + q + 1) << (64 - b)) : get(j + q);
        const uint64_t left = b ? (get(j - q) << b) | (get(j - q - 1) >> (64 - b)) : get(j - q);
        cur[j] = erode ? prev[j] & right & left : prev[j] | right | left;
      }
    }
  }
  dst.resize(plane);
  for (int y = 0; y < h; ++y) {
    uint64_t* o = dst.data() + static_cast<size_t>(y) * nw;
    std::fill(o, o + nw, fill);
    for (int dy = -r; dy <= r; ++dy) {
      const int v = half[dy + r];
      if (v < 0 || y + dy < 0 || y + dy >= h) continue;  // outside: neutral
      const uint64_t* hr = rows.data() + (static_cast<size_t>(v) * h + y + dy) * nw;
      if (erode)
        for (int j = 0; j < nw; ++j) o[j] &= hr[j];
      else
        for (int j = 0; j < nw; ++j) o[j] |= hr[j];
    }
    o[nw - 1] &= ~tail;
  }
}

// Paper 4.3 (2), after growing: per region an opening then a closing with a disc (never onto
// invalid pixels or another region), then each connected piece is a label, small ones dropped.
// `regions` is CV_32S, read by rows (members > 0; a value <= 0 is no region); `valid(i)` says
// whether raster pixel i has depth.
// `known` (optional): a bounding box (x0, y0, x1, y1) per label that holds all its pixels.
template <typename Valid>
cv::Mat smooth_and_filter(const cv::Mat& regions, Valid valid, const SegmentConfig& cfg,
                          const std::map<int32_t, cv::Vec4i>* known = nullptr) {
  const int rows = regions.rows, cols = regions.cols;
  const cv::Rect image_rect(0, 0, cols, rows);
  // Bounding boxes per label: (x0, y0, x1, y1) collected in one pass unless known.
  std::map<int32_t, cv::Vec4i> extent;
  if (known) extent = *known;
  int32_t last = 0;
  cv::Vec4i* last_box = nullptr;
  for (int y = 0; y < (known ? 0 : rows); ++y) {
    const int32_t* r = regions.ptr<int32_t>(y);
    for (int x = 0; x < cols; ++x) {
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
  const int rad = cfg.smoothing_radius_px;
  const int pad = 2 * rad + 1;
  BitScratch& bs = bit_scratch();
  if (rad > 0) {
    const cv::Mat disc = cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(2 * rad + 1, 2 * rad + 1));
    disc_rows(disc, bs.half);
  }
  const bool eight = cfg.connectivity == 8;
  cv::Mat out(regions.size(), CV_32S, cv::Scalar(0));
  int32_t next = 0;
  for (const auto& [k, e] : extent) {
    cv::Rect box(e[0], e[1], e[2] - e[0] + 1, e[3] - e[1] + 1);
    if (rad > 0) box = cv::Rect(box.x - pad, box.y - pad, box.width + 2 * pad, box.height + 2 * pad) & image_rect;
    const int bw = box.width, bh = box.height, nw = (bw + 63) / 64;
    // The region's mask as bit rows (regions(box) == k).
    bs.mask.assign(static_cast<size_t>(bh) * nw, 0);
    for (int y = 0; y < bh; ++y) {
      const int32_t* rr = regions.ptr<int32_t>(box.y + y) + box.x;
      uint64_t* mr = bs.mask.data() + static_cast<size_t>(y) * nw;
      int x = 0;
#if CV_SIMD128
      const cv::v_int32x4 vk = cv::v_setall_s32(k);
      for (; x + 4 <= bw; x += 4)
        mr[x >> 6] |= static_cast<uint64_t>(cv::v_signmask(cv::v_load(rr + x) == vk)) << (x & 63);
#endif
      for (; x < bw; ++x)
        if (rr[x] == k) mr[x >> 6] |= uint64_t{1} << (x & 63);
    }
    if (rad > 0) {
      // Opening removes spurs and one-pixel bridges, closing fills notches (cv::morphologyEx with
      // the disc, outside the box neutral: the same image); the closing may take only free valid
      // pixels.
      bit_morphology(bs.mask, bs.m, bh, nw, bw, bs.half, true, bs);   // open: erode,
      bit_morphology(bs.m, bs.t, bh, nw, bw, bs.half, false, bs);     // then dilate
      bit_morphology(bs.t, bs.m, bh, nw, bw, bs.half, false, bs);     // close: dilate,
      bit_morphology(bs.m, bs.t, bh, nw, bw, bs.half, true, bs);      // then erode
      for (int y = 0; y < bh; ++y) {
        uint64_t* mr = bs.t.data() + static_cast<size_t>(y) * nw;
        const uint64_t* kr = bs.mask.data() + static_cast<size_t>(y) * nw;
        const int32_t* rr = regions.ptr<int32_t>(box.y + y) + box.x;
        const int32_t* orow = out.ptr<int32_t>(box.y + y) + box.x;
        for (int j = 0; j < nw; ++j)
          for (uint64_t added = mr[j] & ~kr[j]; added; added &= added - 1) {
            const int x = 64 * j + __builtin_ctzll(added);
            const bool free = rr[x] <= 0 && orow[x] == 0 && valid((box.y + y) * cols + box.x + x);
            if (!free) mr[j] &= ~(uint64_t{1} << (x & 63));
          }
      }
    }
    const std::vector<uint64_t>& m = rad > 0 ? bs.t : bs.mask;
    // Labelling and the area filter: each connected piece of a region is its own label, numbered
    // in cv::connectedComponents' order on the box (see label_runs).
    RunLabels& lab = bs.lab;
    label_runs(m, bh, nw, bw, eight, lab);
    for (size_t c = 0; c < lab.order.size(); ++c) {
      const int32_t root = lab.order[c];
      lab.new_label[root] = lab.area[root] >= cfg.min_region_area_px ? ++next : 0;
    }
    for (const Run& r : lab.runs) {
      const int32_t label = lab.new_label[lab.parent[r.id]];
      if (!label) continue;
      int32_t* orow = out.ptr<int32_t>(box.y + r.y) + box.x;
      std::fill(orow + r.x0, orow + r.x1 + 1, label);
    }
  }
  return out;
}


// The flood's queue entry and per-thread memory (see dynamic_watershed).
constexpr int32_t kBlocked = std::numeric_limits<int32_t>::min();  // invalid pixel or border
struct QEntry {
  int32_t pixel;   // padded index
  int32_t region;  // < 0: the start of region -region - 1 (its minimum)
  int32_t seq;     // push order (all levels)
};
// One level's FIFO is a chain of fixed-size chunks; a flooded level's chunks go back to a free
// list and are handed to the next levels opened, so the queue's memory stays the size of the front
// (and in cache), and an entry is never copied (growing a std::vector per level copied about
// 0.75 MB per Kinect call, and each push was an out-of-line call).
constexpr int kChunkEntries = 256;
struct Chunk {
  Chunk* next;
  int32_t n;  // entries used
  QEntry e[kChunkEntries];
};
struct FloodScratch {
  std::vector<int32_t> state;  // padded (rows + 2) x (cols + 2)
  std::vector<Chunk*> head, tail;  // per level: the FIFO's first and last chunk, null when empty
  std::vector<std::unique_ptr<Chunk>> chunks;  // all chunks ever made (owners)
  std::vector<Chunk*> free_chunks;
  std::vector<int32_t> released;
  std::vector<std::pair<int32_t, int32_t>> pending, merge_buffer;  // (push order, pixel)
  std::vector<size_t> pending_runs;
  void recycle(size_t b) {  // level b's chunks back to the free list
    for (Chunk* c = head[b]; c;) {
      Chunk* next = c->next;
      free_chunks.push_back(c);
      c = next;
    }
    head[b] = tail[b] = nullptr;
  }
  Chunk* new_chunk() {
    if (free_chunks.empty()) {
      chunks.emplace_back(new Chunk);
      free_chunks.push_back(chunks.back().get());
    }
    Chunk* c = free_chunks.back();
    free_chunks.pop_back();
    c->next = nullptr;
    c->n = 0;
    return c;
  }
};

// v: sorted runs [runs[i], runs[i + 1]) (runs.back() = v.size(), or v empty) merged in place into
// one sorted sequence, pairwise (std::merge, stable), with `buffer` as scratch.
// (Out of line: it is rare, and inside the flood's freeze it made the pixel loop's code worse.)
__attribute__((noinline)) void merge_runs(std::vector<std::pair<int32_t, int32_t>>& v, std::vector<size_t>& runs,
                                          std::vector<std::pair<int32_t, int32_t>>& buffer) {
  while (runs.size() > 2) {
    buffer.resize(v.size());
    size_t kept = 0;
    for (size_t i = 0; i + 1 < runs.size(); i += 2) {
      const size_t a = runs[i], m = runs[i + 1], e = i + 2 < runs.size() ? runs[i + 2] : m;
      std::merge(v.begin() + a, v.begin() + m, v.begin() + m, v.begin() + e, buffer.begin() + a);
      runs[kept++] = a;
    }
    runs[kept++] = v.size();
    runs.resize(kept);
    v.swap(buffer);
  }
}

// This thread's flood memory, reached once per call: a thread_local named in the loop is looked up
// again (__tls_get_addr in a shared library) at every use, some 200,000 times per Kinect image.
__attribute__((noinline)) FloodScratch& flood_scratch() {
  thread_local FloodScratch s;
  return s;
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
    const int32_t p = descend(P.depth, seeds[k], nn);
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
    int32_t node = start[k], stop = -1;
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
    res.level_mm[k] = stop < 0 ? INFINITY : (P.base + stop) * P.step;
    res.grown_area_px[k] = area[node];
  }
  // Every node below a region's top node belongs to it (parents are visited before children).
  for (int i = n_valid - 1; i >= 0; --i) {
    const int32_t p = order[i];
    if (is_node(p) && label[p] == 0 && parent[p] != p) label[p] = label[parent[p]];
  }
  int32_t* g = res.grown.ptr<int32_t>(0);
  for (int32_t p : order) g[p] = label[node_of(p)];

  const uint8_t* vd = P.valid.data;
  res.labels = smooth_and_filter(res.grown, [vd](int i) { return vd[i] != 0; }, cfg);
  return res;
}

DynamicWatershedResult dynamic_watershed(const cv::Mat& depth_in, const std::vector<cv::Point>& seeds,
                                         const SegmentConfig& cfg) {
  return dynamic_watershed(depth_in, seeds, cfg, nullptr);
}

namespace {

// dynamic_watershed; with make_grown false, res.grown stays empty and the smoothing reads the
// regions from the flood's own state image: once the queue is empty it holds k + 1 for the
// members, 0 for free and given-back pixels and kBlocked (< 0) for invalid ones, so the same
// masks and the same free pixels as the region image (an invalid pixel is never free).
DynamicWatershedResult flood_regions(const cv::Mat& depth_in, const std::vector<cv::Point>& seeds,
                                     const SegmentConfig& cfg, cv::Mat* grown_buffer, bool make_grown) {
  if (depth_in.empty() || depth_in.type() != CV_32FC1)
    throw InvalidInput("dynamic_watershed: depth must be a non-empty CV_32FC1 image (mm, NaN invalid)");
  check_config(cfg);
  if (static_cast<int64_t>(depth_in.rows + 2) * (depth_in.cols + 2) > INT32_MAX)
    throw InvalidInput("dynamic_watershed: image too large");
  const cv::Mat depth = depth_in.isContinuous() ? depth_in : depth_in.clone();
  check_seeds(depth, seeds);
  DynamicWatershedResult res;
  res.minima = seeds;
  res.kept.assign(seeds.size(), false);
  res.level_mm.assign(seeds.size(), std::numeric_limits<double>::quiet_NaN());
  res.grown_area_px.assign(seeds.size(), 0);
  const int rows = depth.rows, cols = depth.cols;
  const float* z = depth.ptr<float>(0);
  const double inv_step = 1.0 / cfg.level_step_mm;
  const int nn = cfg.connectivity == 8 ? 8 : 4;
  const int K = static_cast<int>(seeds.size());
  const StopRule rule(cfg);

  // The flood's memory is kept per thread (written before it is read in every call).
  FloodScratch& S = flood_scratch();
  // One state per pixel, in an image padded by one pixel on every side: 0 free, k + 1 in region
  // k, -(k + 1) queued for region k, kBlocked for an invalid (NaN) pixel or the border. A
  // neighbour is then one load and one test, without bounds checks or a look at its depth.
  const int W = cols + 2;
  S.state.resize(static_cast<size_t>(rows + 2) * W);
  int32_t* const state = S.state.data();
  std::fill(state, state + W, kBlocked);
  std::fill(state + static_cast<size_t>(rows + 1) * W, state + S.state.size(), kBlocked);
  {
    const uint32_t* zb = reinterpret_cast<const uint32_t*>(z);
    for (int y = 0; y < rows; ++y) {
      int32_t* s = state + static_cast<size_t>(y + 1) * W;
      const uint32_t* zr = zb + static_cast<size_t>(y) * cols;
      s[0] = kBlocked;
      s[cols + 1] = kBlocked;
      // isfinite from the bits: the exponent is not all ones.
      int x = 0;
#if CV_SIMD128
      const cv::v_uint32x4 exponent = cv::v_setall_u32(0x7f800000u);
      const cv::v_int32x4 blocked = cv::v_setall_s32(kBlocked);
      for (; x + 4 <= cols; x += 4)
        cv::v_store(s + x + 1, cv::v_reinterpret_as_s32((cv::v_load(zr + x) & exponent) == exponent) & blocked);
#endif
      for (; x < cols; ++x) s[x + 1] = (zr[x] & 0x7f800000u) == 0x7f800000u ? kBlocked : 0;
    }
  }
  auto padded = [W](int x, int y) { return (y + 1) * W + x + 1; };

  // The hierarchical queue (Vincent & Soille 1991): one FIFO per level, so a level shared by two
  // fronts is split by geodesic distance. A pixel is queued at its own level, or at the current
  // level when it is lower (it was reached over a pass). Levels are counted from the lowest seed
  // minimum: nothing is ever queued below it, and a level once flooded is never pushed to again.
  // A flooded level's chunks are handed on to the next levels opened (FloodScratch).
  for (size_t b = 0; b < S.head.size(); ++b)  // left over only by an exception
    if (S.head[b]) S.recycle(b);
  int32_t seq = 0;
  int64_t n_buckets = 0;
  int64_t base = std::numeric_limits<int64_t>::max();
  std::vector<int32_t> minimum(K, -1);
  std::map<int32_t, int> first_at;
  for (int k = 0; k < K; ++k) {
    const int32_t p = descend(depth, seeds[k], nn);
    res.minima[k] = cv::Point(p % cols, p / cols);
    if (!first_at.emplace(p, k).second) continue;  // same minimum as an earlier seed
    minimum[k] = p;
    base = std::min(base, grid_level(z[p], inv_step));
  }
  // (Inlined: as a call it cost some 10 instructions per queued pixel.)
  auto push = [&](int64_t level, int32_t pp, int32_t region) __attribute__((always_inline)) {
    const int64_t b = level - base;
    if (b >= n_buckets) {
      if (b >= kMaxLevels)
        throw InvalidInput("dynamic_watershed: the flood spans more than 2^20 levels of level_step_mm");
      if (static_cast<int64_t>(S.head.size()) <= b) {
        S.head.resize(static_cast<size_t>(b) + 1, nullptr);
        S.tail.resize(static_cast<size_t>(b) + 1, nullptr);
      }
      n_buckets = b + 1;
    }
    Chunk* t = S.tail[b];
    if (!t || t->n == kChunkEntries) {
      Chunk* c = S.new_chunk();
      if (t) t->next = c;
      else S.head[b] = c;
      S.tail[b] = t = c;
    }
    t->e[t->n++] = QEntry{pp, region, seq++};
  };

  for (int k = 0; k < K; ++k)
    if (minimum[k] >= 0) {
      const int x = minimum[k] % cols, y = minimum[k] / cols;
      push(grid_level(z[minimum[k]], inv_step), padded(x, y), -k - 1);
    }

  int32_t offset[8];
  for (int j = 0; j < 8; ++j) offset[j] = kDy[j] * W + kDx[j];
  std::vector<uint8_t> active(K, 0);
  std::vector<int64_t> first_level(K, 0), stop_level(K, -1);
  std::vector<int32_t> area(K, 0);
  // Per region: pixels added at the current level, and the count at which this level's step is
  // too large (INT32_MAX while the rule does not apply yet).
  std::vector<int32_t> added(K, 0), limit(K, INT32_MAX);
  // Holds every member ever added, as (x0, y0, -x1, -y1).
  std::vector<cv::Vec4i> extent(K, cv::Vec4i(cols, rows, 1, 1));

  // The raster index of padded pixel pp in raster row y is pp - W - 1 - 2 y.
  auto claim = [&](int32_t q, int k, int64_t cur, int y) {
    state[q] = -(k + 1);
    push(std::max(grid_level(z[q - W - 1 - 2 * y], inv_step), cur), q, k);
  };
  // The padded row of a padded index, pp / W, as the high half of pp * ceil(2^64 / W): exact for
  // every pp < 2^64 / W (an entry is 12 bytes instead of carrying x and y along).
  const uint64_t inv_w = ~uint64_t{0} / static_cast<uint64_t>(W) + 1;
  auto padded_row = [inv_w](int32_t pp) {
    return static_cast<int32_t>((static_cast<unsigned __int128>(static_cast<uint64_t>(pp)) * inv_w) >> 64);
  };
  // A pixel given back by a frozen region goes to the first neighbouring active region, if any.
  auto reoffer = [&](int32_t p, int64_t level) {
    unsigned owned = (1u << nn) - 1;  // the neighbours, in neighbour order, that belong to a region
#if CV_SIMD128
    {
      const int32_t *s = state + p, *up = s - W, *down = s + W;
      const cv::v_int32x4 zero = cv::v_setzero_s32();
      const cv::v_int32x4 a(s[1], s[-1], down[0], up[0]), c(down[1], up[-1], up[1], down[-1]);
      owned &= static_cast<unsigned>(cv::v_signmask(a > zero)) | static_cast<unsigned>(cv::v_signmask(c > zero)) << 4;
    }
#endif
    for (; owned; owned &= owned - 1) {
      const int j = __builtin_ctz(owned);
      const int32_t owner = state[p + offset[j]];
      if (owner > 0 && active[owner - 1]) {
        claim(p, owner - 1, level, p / W - 1);
        return;
      }
    }
  };
  // Paper 4.3 (2): this level's step has added >= max_area_step_px pixels, so the water reached
  // the soil: the region is frozen at the previous level and gives back what it took in this step
  // (at once: the outcome cannot change, and the soil is never flooded further).
  // A pixel is queued at most once for a region, so the queue itself says what to give back: the
  // pixels the region added at this level are its entries in this level's FIFO up to entry `at`
  // that it holds, in flooding order; the ones it still has queued are its entries, at this level
  // after `at` or at a later level, that are still marked queued for it, in queueing order.
  // (Why the step is flooded before it is judged: what a region takes at a level depends on the
  // other fronts in the same FIFO, on pixels other regions give back during the level, and the
  // moment of the freeze decides which pixels the others could not take meanwhile and where the
  // offers below land in the later FIFOs; a count of the level's candidate area ahead only bounds
  // the step from above. Measured on Kinect learn33, paper pipeline: 5 freezes per call, 6.5k
  // pixels flooded and given back of 47.8k, 5.5k queued and given back of 53.3k pushes, about
  // 1.8 M of the call's 20.7 M instructions.)
  std::vector<int32_t>& released = S.released;
  std::vector<std::pair<int32_t, int32_t>>& pending = S.pending;
  // `at`: the entry (chunk, index) of level b being flooded.
  // (Inlined: called out of line, it took the pixel loop's locals it captures into memory, about
  // 1 M instructions more per Kinect call.)
  auto freeze = [&](int k, int64_t b, const Chunk* at_chunk, int at) __attribute__((always_inline)) {
    active[k] = 0;
    added[k] = 0;
    stop_level[k] = base + b;
    released.clear();
    pending.clear();
    const int32_t member = k + 1, queued = -(k + 1);
    for (const Chunk* c = S.head[b];; c = c->next) {
      const int end = c == at_chunk ? at + 1 : c->n;
      for (int i = 0; i < end; ++i) {
        const QEntry& e = c->e[i];
        if ((e.region == k || e.region == queued) && state[e.pixel] == member) released.push_back(e.pixel);
      }
      if (c == at_chunk) break;
    }
    // In push order: a level's FIFO is in push order, so `pending` is a run per level, each
    // sorted; merged, they are what sorting all of them by push order gives (orders are unique).
    std::vector<size_t>& runs = S.pending_runs;  // where each level's run starts
    runs.clear();
    runs.push_back(0);
    for (int i = at + 1; i < at_chunk->n; ++i) {
      const QEntry& e = at_chunk->e[i];
      if (e.region == k && state[e.pixel] == queued) pending.emplace_back(e.seq, e.pixel);
    }
    for (const Chunk* c = at_chunk->next; c; c = c->next)
      for (int i = 0; i < c->n; ++i)
        if (c->e[i].region == k && state[c->e[i].pixel] == queued) pending.emplace_back(c->e[i].seq, c->e[i].pixel);
    for (int64_t l = b + 1; l < n_buckets; ++l) {
      if (pending.size() > runs.back()) runs.push_back(pending.size());
      for (const Chunk* c = S.head[l]; c; c = c->next)
        for (int i = 0; i < c->n; ++i)
          if (c->e[i].region == k && state[c->e[i].pixel] == queued)
            pending.emplace_back(c->e[i].seq, c->e[i].pixel);
    }
    if (pending.size() > runs.back()) runs.push_back(pending.size());
    merge_runs(pending, runs, S.merge_buffer);
    for (int32_t p : released) state[p] = 0;
    for (const auto& sp : pending) {
      state[sp.second] = 0;
      released.push_back(sp.second);
    }
    for (int32_t p : released)
      if (state[p] == 0) reoffer(p, base + b + 1);
  };


  for (int64_t b = 0; b < n_buckets; ++b) {
    const int64_t cur = base + b;
    for (int k = 0; k < K; ++k)
      limit[k] = active[k] && cur > first_level[k] && cur - first_level[k] >= rule.wait_levels
                     ? static_cast<int32_t>(std::min<int64_t>(rule.max_step_px, INT32_MAX))
                     : INT32_MAX;
    // The level's FIFO in order; entries pushed to this level meanwhile are appended to its last
    // chunk (c->n and c->next are read again after every entry).
    for (Chunk* c = S.head[b]; c; c = c->next)
    for (int i = 0; i < c->n; ++i) {
      const QEntry e = c->e[i];
      int k = e.region;
      if (k < 0) {
        k = -k - 1;
        if (state[e.pixel] != 0) continue;  // another region flooded this minimum first: a duplicate
        active[k] = 1;
        res.kept[k] = true;
        first_level[k] = cur;
      } else if (state[e.pixel] != -(k + 1)) {
        continue;  // stale: re-owned, or given back by its frozen region
      }
      state[e.pixel] = k + 1;
      if (++added[k] >= limit[k]) {
        freeze(k, b, c, i);
        continue;
      }
      const int yp = padded_row(e.pixel);
      const int y = yp - 1, x = e.pixel - yp * W - 1;
#if CV_SIMD128
      {  // (x0, y0, -x1, -y1): one 4-lane minimum
        int32_t* box = &extent[k][0];
        cv::v_store(box, cv::v_min(cv::v_load(box), cv::v_int32x4(x, y, -x, -y)));
      }
#else
      extent[k][0] = std::min(extent[k][0], x);
      extent[k][1] = std::min(extent[k][1], y);
      extent[k][2] = std::min(extent[k][2], -x);
      extent[k][3] = std::min(extent[k][3], -y);
#endif
      // The free neighbours as a bit mask first (no branch per neighbour: which ones are free is
      // not predictable), then one claim per set bit in neighbour order. (A 4-lane test of the
      // three rows took fewer instructions but more time: its loads overlap the neighbours'
      // states stored moments before, which defeats store-to-load forwarding.)
      if (nn == 8) {
        const int32_t* s = state + e.pixel;
        const int32_t* up = s - W;
        const int32_t* down = s + W;
        unsigned free;
#if CV_SIMD128
        // Eight scalar loads gathered into two 4-lane compares (scalar loads forward from the
        // stores of the claims just before; a 16-byte load over them would not), lanes in
        // neighbour order (kDx, kDy).
        {
          const cv::v_int32x4 zero = cv::v_setzero_s32();
          const cv::v_int32x4 a(s[1], s[-1], down[0], up[0]), c(down[1], up[-1], up[1], down[-1]);
          free = static_cast<unsigned>(cv::v_signmask(a == zero)) |
                 static_cast<unsigned>(cv::v_signmask(c == zero)) << 4;
        }
#else
        free = 0;
        for (int j = 0; j < 8; ++j) free |= static_cast<unsigned>(s[offset[j]] == 0) << j;
#endif
        for (; free; free &= free - 1) {
          const int j = __builtin_ctz(free);
          claim(e.pixel + offset[j], k, cur, y + kDy[j]);  // regions do not merge
        }
      } else {
        for (int j = 0; j < 4; ++j)
          if (state[e.pixel + offset[j]] == 0) claim(e.pixel + offset[j], k, cur, y + kDy[j]);
      }
    }
    for (int k = 0; k < K; ++k) {
      area[k] += added[k];
      added[k] = 0;
    }
    S.recycle(static_cast<size_t>(b));
  }
  for (cv::Vec4i& e : extent) e = cv::Vec4i(e[0], e[1], -e[2], -e[3]);  // (x0, y0, x1, y1)

  // The region image: members keep k + 1; free, queued and invalid pixels are 0.
  if (make_grown) {
    if (grown_buffer) {
      grown_buffer->create(depth.size(), CV_32S);  // kept when the size matches
      res.grown = *grown_buffer;
    } else {
      res.grown = cv::Mat(depth.size(), CV_32S);
    }
    for (int y = 0; y < rows; ++y) {
      const int32_t* s = state + static_cast<size_t>(y + 1) * W + 1;
      int32_t* g = res.grown.ptr<int32_t>(y);
      int x = 0;
#if CV_SIMD128
      const cv::v_int32x4 zero = cv::v_setzero_s32();
      for (; x + 4 <= cols; x += 4) cv::v_store(g + x, cv::v_max(cv::v_load(s + x), zero));
#endif
      for (; x < cols; ++x) g[x] = s[x] > 0 ? s[x] : 0;
    }
  }

  for (int k = 0; k < K; ++k) {
    if (!res.kept[k]) continue;
    res.grown_area_px[k] = area[k];
    res.level_mm[k] = stop_level[k] >= 0 ? stop_level[k] * cfg.level_step_mm : INFINITY;
  }
  std::map<int32_t, cv::Vec4i> boxes;
  for (int k = 0; k < K; ++k)
    if (extent[k][2] >= 0) boxes.emplace(k + 1, extent[k]);
  // (The state image without its padding: a view, rows W apart.)
  const cv::Mat regions = make_grown ? res.grown
                                     : cv::Mat(rows, cols, CV_32S, state + W + 1, static_cast<size_t>(W) * sizeof(int32_t));
  res.labels = smooth_and_filter(regions, [z](int i) { return std::isfinite(z[i]); }, cfg, &boxes);
  return res;
}

}  // namespace

DynamicWatershedResult dynamic_watershed(const cv::Mat& depth_in, const std::vector<cv::Point>& seeds,
                                         const SegmentConfig& cfg, cv::Mat* grown_buffer) {
  return flood_regions(depth_in, seeds, cfg, grown_buffer, true);
}

cv::Mat dynamic_watershed_labels(const cv::Mat& depth_mm, const std::vector<cv::Point>& seeds,
                                 const SegmentConfig& cfg) {
  return flood_regions(depth_mm, seeds, cfg, nullptr, false).labels;
}

cv::Mat smooth_and_filter_regions(const cv::Mat& regions, const cv::Mat& valid, const SegmentConfig& cfg) {
  check_config(cfg);
  if (regions.empty() || regions.type() != CV_32SC1)
    throw InvalidInput("smooth_and_filter_regions: regions must be a non-empty CV_32SC1 image");
  if (valid.size() != regions.size() || valid.type() != CV_8UC1)
    throw InvalidInput("smooth_and_filter_regions: valid must be CV_8UC1 of the same size as regions");
  const cv::Mat r = regions.isContinuous() ? regions : regions.clone();
  const cv::Mat v = valid.isContinuous() ? valid : valid.clone();
  const uint8_t* vd = v.data;
  return smooth_and_filter(r, [vd](int i) { return vd[i] != 0; }, cfg);
}

}  // namespace excavision
