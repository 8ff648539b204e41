// Internal to the segmentation: binary images as bit rows and their pixel runs labelled in
// cv::connectedComponents' order (dynamic_watershed.cpp's smoothing, seeds.cpp's label_components).
#pragma once

#include <algorithm>
#include <cstdint>
#include <vector>

#include <opencv2/core.hpp>

namespace excavision {

// The rows of a structuring element as centred runs: half[dy + r] = w when row dy is the run
// [-w, w] (-1: empty). False when the element is not of that form.
inline bool centred_runs(const cv::Mat& kernel, std::vector<int>& half) {
  if (kernel.type() != CV_8U || kernel.rows % 2 == 0 || kernel.cols % 2 == 0) return false;
  const int kc = kernel.cols / 2;
  half.assign(kernel.rows, -1);
  for (int y = 0; y < kernel.rows; ++y) {
    const uint8_t* k = kernel.ptr<uint8_t>(y);
    int lo = kernel.cols, hi = -1;
    for (int x = 0; x < kernel.cols; ++x)
      if (k[x]) {
        lo = std::min(lo, x);
        hi = std::max(hi, x);
      }
    if (hi < 0) continue;  // an empty row
    if (lo + hi != 2 * kc) return false;  // not centred
    for (int x = lo; x <= hi; ++x)
      if (!k[x]) return false;  // not one run
    half[y] = kc - lo;
  }
  return true;
}

// Bit rows: bit i of word j of a row is pixel 64 j + i; a row is nw = ceil(w / 64) words and the
// bits past the width w are 0.
struct Run {
  int32_t y, x0, x1, id;  // row, first and last pixel, index into the union-find
};
struct RunLabels {
  std::vector<Run> runs;
  std::vector<int32_t> parent, area, order, new_label;
  std::vector<int64_t> key;
};

// The pixel runs of a bit image and their connected pieces (4- or 8-connectivity): bs.runs in
// raster order, bs.parent[id] the piece's root run, bs.area[root] its pixels, bs.order the roots
// in cv::connectedComponents' label order on the same image: by the first 2 x 2 block of the
// piece in block-raster order for 8-connectivity (its block-based scan), by the first pixel for
// 4-connectivity (as label_components, seeds.cpp).
inline void label_runs(const std::vector<uint64_t>& m, int h, int nw, int w, bool eight, RunLabels& bs) {
  bs.runs.clear();
  bs.parent.clear();
  bs.key.clear();
  auto root = [&bs](int32_t a) {
    while (bs.parent[a] != a) a = bs.parent[a] = bs.parent[bs.parent[a]];
    return a;
  };
  const int64_t block_cols = (w + 1) / 2;
  size_t prev_begin = 0, prev_end = 0;
  for (int y = 0; y < h; ++y) {
    const uint64_t* row = m.data() + static_cast<size_t>(y) * nw;
    const size_t begin = bs.runs.size();
    int j = 0;
    uint64_t v = nw > 0 ? row[0] : 0;
    while (true) {
      while (!v && ++j < nw) v = row[j];
      if (!v) break;
      const int x0 = 64 * j + __builtin_ctzll(v);
      uint64_t inv = ~row[j] & (~uint64_t{0} << (x0 & 63));
      while (!inv && ++j < nw) inv = ~row[j];
      const int x1 = std::min(w, j < nw ? 64 * j + __builtin_ctzll(inv) : 64 * nw) - 1;
      const int32_t id = static_cast<int32_t>(bs.runs.size());
      bs.runs.push_back({y, x0, x1, id});
      bs.parent.push_back(id);
      bs.key.push_back(eight ? static_cast<int64_t>(y >> 1) * block_cols + (x0 >> 1)
                             : static_cast<int64_t>(y) * w + x0);
      if (j >= nw) break;
      v = row[j] & (x1 + 1 >= 64 * (j + 1) ? 0 : ~uint64_t{0} << ((x1 + 1) & 63));
    }
    const size_t end = bs.runs.size();
    // Join each run to the overlapping runs of the row above (touching diagonally for 8).
    const int reach = eight ? 1 : 0;
    size_t p = prev_begin;
    for (size_t c = begin; c < end; ++c) {
      const Run& cr = bs.runs[c];
      while (p < prev_end && bs.runs[p].x1 + reach < cr.x0) ++p;
      for (size_t q = p; q < prev_end && bs.runs[q].x0 <= cr.x1 + reach; ++q) {
        const int32_t a = root(static_cast<int32_t>(q)), b = root(static_cast<int32_t>(c));
        if (a < b) bs.parent[b] = a;
        else if (b < a) bs.parent[a] = b;
      }
    }
    prev_begin = begin;
    prev_end = end;
  }
  const int32_t n = static_cast<int32_t>(bs.runs.size());
  bs.area.assign(n, 0);
  bs.new_label.assign(n, 0);
  bs.order.clear();
  for (int32_t i = 0; i < n; ++i) {  // parents are smaller: one pass flattens
    bs.parent[i] = bs.parent[bs.parent[i]];
    const int32_t rt = bs.parent[i];
    bs.area[rt] += bs.runs[i].x1 - bs.runs[i].x0 + 1;
    bs.key[rt] = std::min(bs.key[rt], bs.key[i]);
    if (rt == i) bs.order.push_back(i);
  }
  std::sort(bs.order.begin(), bs.order.end(), [&bs](int32_t a, int32_t b) { return bs.key[a] < bs.key[b]; });
}

}  // namespace excavision
