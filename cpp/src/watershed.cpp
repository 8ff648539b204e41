// Marker-based immersion watershed: Vincent & Soille 1991 (reference [5] of the paper), in the
// priority-queue form that scikit-image uses, so that `ev.watershed` and
// `skimage.segmentation.watershed` give the same labels pixel for pixel.
//
// Why a priority queue keyed on (value, entry time): Vincent & Soille flood the image level by
// level and split each plateau by geodesic distance with a FIFO; ordering the queue by value and
// then by entry time does both at once (lowest pixels first; on a plateau the pixel that entered
// first, i.e. the one geodesically nearer to a labelled front, goes first). The cost of a pixel is
// the highest value on the path that reached it (flooding), as scikit-image >= 0.25 does.
//
// The binary heap below reproduces scikit-image's own sift-up/sift-down order: the only ties of
// the key are between markers (all enter at time 0), and with the same heap discipline those are
// broken the same way, so the agreement holds on plateaus too, not just up to tie-breaking.
#include "excavision/watershed.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

#include "excavision/errors.hpp"

namespace excavision {
namespace {

struct Item {
  double value;
  int64_t age;
  int32_t index;   // padded raster index
  int32_t source;  // padded raster index of the marker this flood started from
};

inline bool smaller(const Item& a, const Item& b) {
  if (a.value != b.value) return a.value < b.value;
  return a.age < b.age;
}

// Array binary heap, smallest first.
class Heap {
 public:
  explicit Heap(size_t reserve) { data_.reserve(reserve); }
  bool empty() const { return data_.empty(); }
  void push(const Item& it) {
    size_t child = data_.size();
    data_.push_back(it);
    while (child > 0) {
      const size_t parent = (child + 1) / 2 - 1;
      if (!smaller(data_[child], data_[parent])) break;
      std::swap(data_[child], data_[parent]);
      child = parent;
    }
  }
  Item pop() {
    const Item top = data_[0];
    const size_t n = data_.size() - 1;
    if (n == 0) {
      data_.pop_back();
      return top;
    }
    data_[0] = data_[n];
    data_.pop_back();
    size_t i = 0, best = 0;
    while (true) {
      const size_t l = 2 * i + 1, r = 2 * i + 2;
      if (l >= n) break;
      if (smaller(data_[l], data_[i])) best = l;
      if (r < n && smaller(data_[r], data_[best])) best = r;
      if (best == i) break;
      std::swap(data_[i], data_[best]);
      i = best;
    }
    return top;
  }

 private:
  std::vector<Item> data_;
};

void check_connectivity(int connectivity) {
  if (connectivity != 1 && connectivity != 2)
    throw InvalidInput("watershed: connectivity must be 1 (4-neighbourhood) or 2 (8-neighbourhood), got " +
                       std::to_string(connectivity));
}

cv::Mat as_float64(const cv::Mat& image) {
  if (image.empty()) throw InvalidInput("watershed: image is empty");
  if (image.channels() != 1) throw InvalidInput("watershed: image must be single-channel");
  if (image.depth() == CV_16F) throw InvalidInput("watershed: float16 images are not supported");
  cv::Mat f;
  image.convertTo(f, CV_64F);
  return f;
}

cv::Mat check_mask(const cv::Mat& mask, cv::Size size) {
  if (mask.empty()) return cv::Mat(size, CV_8U, cv::Scalar(1));
  if (mask.size() != size || mask.type() != CV_8UC1)
    throw InvalidInput("watershed: mask must be a CV_8UC1 image of the same size as the image");
  return mask;
}

// Neighbour offsets on a grid padded by one pixel, in scikit-image's order (sorted by distance to
// the centre, then raster): the order decides which neighbour enters the queue first.
std::vector<int> offsets(int padded_cols, int connectivity) {
  const int w = padded_cols;
  std::vector<int> o{-w, -1, 1, w};
  if (connectivity == 2) o.insert(o.end(), {-w - 1, -w + 1, w - 1, w + 1});
  return o;
}

}  // namespace

cv::Mat regional_minima_markers(const cv::Mat& image, const cv::Mat& mask_in, int connectivity) {
  check_connectivity(connectivity);
  const cv::Mat f = as_float64(image);
  const cv::Mat mask = check_mask(mask_in, f.size());
  const int rows = f.rows, cols = f.cols;
  const int n = rows * cols;
  const double* v = f.ptr<double>(0);
  // scikit-image pads the image with its maximum before looking for minima, so a plateau at the
  // maximum (only possible for a constant image) is no minimum. Non-finite pixels are walls.
  double vmax = -INFINITY;
  for (int i = 0; i < n; ++i)
    if (std::isfinite(v[i]) && v[i] > vmax) vmax = v[i];

  const int dy4[] = {-1, 0, 0, 1, -1, -1, 1, 1}, dx4[] = {0, -1, 1, 0, -1, 1, -1, 1};
  const int nn = connectivity == 2 ? 8 : 4;
  std::vector<int32_t> plateau(n, -1);
  std::vector<int> stack, members;
  cv::Mat minima(rows, cols, CV_8U, cv::Scalar(0));
  for (int s = 0; s < n; ++s) {
    if (plateau[s] >= 0 || !std::isfinite(v[s])) continue;
    // Flood the plateau of s; it is a minimum unless some neighbour is lower.
    bool is_min = v[s] < vmax;
    members.clear();
    stack.assign(1, s);
    plateau[s] = s;
    while (!stack.empty()) {
      const int p = stack.back();
      stack.pop_back();
      members.push_back(p);
      const int y = p / cols, x = p % cols;
      for (int k = 0; k < nn; ++k) {
        const int yy = y + dy4[k], xx = x + dx4[k];
        if (yy < 0 || yy >= rows || xx < 0 || xx >= cols) continue;
        const int q = yy * cols + xx;
        if (!std::isfinite(v[q])) continue;
        if (v[q] < v[s]) is_min = false;
        else if (v[q] == v[s] && plateau[q] < 0) {
          plateau[q] = s;
          stack.push_back(q);
        }
      }
    }
    if (is_min)
      for (int p : members) minima.data[p] = mask.data[p] ? 1 : 0;
  }
  // Label the (masked) minima in raster order of their first pixel, as scipy.ndimage.label does.
  cv::Mat labels(rows, cols, CV_32S, cv::Scalar(0));
  int32_t* lab = labels.ptr<int32_t>(0);
  int32_t next = 0;
  for (int s = 0; s < n; ++s) {
    if (!minima.data[s] || lab[s]) continue;
    lab[s] = ++next;
    stack.assign(1, s);
    while (!stack.empty()) {
      const int p = stack.back();
      stack.pop_back();
      const int y = p / cols, x = p % cols;
      for (int k = 0; k < nn; ++k) {
        const int yy = y + dy4[k], xx = x + dx4[k];
        if (yy < 0 || yy >= rows || xx < 0 || xx >= cols) continue;
        const int q = yy * cols + xx;
        if (minima.data[q] && !lab[q]) {
          lab[q] = next;
          stack.push_back(q);
        }
      }
    }
  }
  return labels;
}

cv::Mat flood_levels(const cv::Mat& relief_in, const cv::Mat& markers_in, double step, int connectivity) {
  if (relief_in.empty() || relief_in.type() != CV_32FC1)
    throw InvalidInput("flood_levels: relief must be a non-empty CV_32FC1 image");
  if (markers_in.size() != relief_in.size() || markers_in.type() != CV_32SC1)
    throw InvalidInput("flood_levels: markers must be CV_32SC1 of the relief's size");
  if (!(std::isfinite(step) && step > 0)) throw InvalidInput("flood_levels: step must be finite and > 0");
  if (connectivity != 4 && connectivity != 8) throw InvalidInput("flood_levels: connectivity must be 4 or 8");
  cv::Mat out = markers_in.clone();
  flood_levels_in_place(relief_in, out, step, connectivity);
  return out;
}

void flood_levels_in_place(const cv::Mat& relief_in, cv::Mat& out, double step, int connectivity) {
  if (relief_in.empty() || relief_in.type() != CV_32FC1)
    throw InvalidInput("flood_levels: relief must be a non-empty CV_32FC1 image");
  if (out.size() != relief_in.size() || out.type() != CV_32SC1 || !out.isContinuous())
    throw InvalidInput("flood_levels: markers must be continuous CV_32SC1 of the relief's size");
  if (!(std::isfinite(step) && step > 0)) throw InvalidInput("flood_levels: step must be finite and > 0");
  if (connectivity != 4 && connectivity != 8) throw InvalidInput("flood_levels: connectivity must be 4 or 8");
  const cv::Mat relief = relief_in.isContinuous() ? relief_in : relief_in.clone();
  const int rows = relief.rows, cols = relief.cols;
  const int n = rows * cols;
  const float* z = relief.ptr<float>(0);
  int32_t* lab = out.ptr<int32_t>(0);
  float lo = INFINITY, hi = -INFINITY;
  for (int i = 0; i < n; ++i) {
    const float v = z[i];
    if (v == v) {  // NaN: never labelled, also not as a marker
      lo = v < lo ? v : lo;
      hi = v > hi ? v : hi;
    } else {
      lab[i] = 0;
    }
  }
  if (!(lo <= hi)) return;
  const double inv = 1.0 / step;
  if ((static_cast<double>(hi) - lo) * inv >= double(1 << 24))
    throw InvalidInput("flood_levels: relief range / step needs more than 2^24 levels");
  const int n_levels = static_cast<int>((static_cast<double>(hi) - lo) * inv) + 1;
  auto level = [&](int i) { return std::min(n_levels - 1, static_cast<int>((static_cast<double>(z[i]) - lo) * inv)); };
  const int dx[8] = {0, -1, 1, 0, -1, 1, -1, 1}, dy[8] = {-1, 0, 0, 1, -1, -1, 1, 1};
  const int nn = connectivity;
  std::vector<std::vector<int32_t>> bucket(n_levels);
  auto free_px = [&](int y, int x) {
    if (y < 0 || y >= rows || x < 0 || x >= cols) return false;
    const int q = y * cols + x;
    return lab[q] == 0 && z[q] == z[q];
  };
  // Marker pixels on the front (touching a free pixel), in raster order: found from the free
  // pixels, which are few when a background marker holds the soil.
  std::vector<int32_t> front;
  for (int y = 0; y < rows; ++y) {
    const int32_t* lr = lab + static_cast<size_t>(y) * cols;
    const float* zr = z + static_cast<size_t>(y) * cols;
    for (int x = 0; x < cols; ++x) {
      if (lr[x] != 0 || zr[x] != zr[x]) continue;
      for (int j = 0; j < nn; ++j) {
        const int yy = y + dy[j], xx = x + dx[j];
        if (yy < 0 || yy >= rows || xx < 0 || xx >= cols) continue;
        const int q = yy * cols + xx;
        if (lab[q] != 0) front.push_back(q);
      }
    }
  }
  std::sort(front.begin(), front.end());
  front.erase(std::unique(front.begin(), front.end()), front.end());
  for (int p : front) bucket[level(p)].push_back(p);
  for (int b = 0; b < n_levels; ++b) {
    std::vector<int32_t>& q = bucket[b];
    for (size_t i = 0; i < q.size(); ++i) {  // grows while it is read: same-level pixels join the FIFO
      const int p = q[i];
      const int y = p / cols, x = p - y * cols;
      const int32_t l = lab[p];
      for (int j = 0; j < nn; ++j) {
        const int yy = y + dy[j], xx = x + dx[j];
        if (!free_px(yy, xx)) continue;
        const int r = yy * cols + xx;
        lab[r] = l;  // labelled on entry: nothing can reach it at a lower level later
        const int lr = level(r);
        bucket[lr > b ? lr : b].push_back(r);
      }
    }
    std::vector<int32_t>().swap(q);
  }
}

cv::Mat watershed(const cv::Mat& image, const cv::Mat& markers_in, const cv::Mat& mask_in, int connectivity,
                  bool watershed_line) {
  check_connectivity(connectivity);
  const cv::Mat f = as_float64(image);
  const cv::Mat mask = check_mask(mask_in, f.size());
  cv::Mat markers;
  if (markers_in.empty()) {
    markers = regional_minima_markers(f, mask, connectivity);
  } else {
    if (markers_in.size() != f.size() || markers_in.type() != CV_32SC1)
      throw InvalidInput("watershed: markers must be a CV_32SC1 image of the same size as the image");
    markers = markers_in;
  }
  const int rows = f.rows, cols = f.cols;
  if (static_cast<int64_t>(rows + 2) * (cols + 2) > INT32_MAX)
    throw InvalidInput("watershed: image too large");
  for (int y = 0; y < rows; ++y) {
    const double* fr = f.ptr<double>(y);
    const uint8_t* mr = mask.ptr<uint8_t>(y);
    for (int x = 0; x < cols; ++x)
      if (mr[x] && !std::isfinite(fr[x]))
        throw InvalidInput("watershed: image has a non-finite value at (x=" + std::to_string(x) +
                           ", y=" + std::to_string(y) + ") inside the mask");
  }

  // Pad by one pixel with mask 0: the queue never needs a bounds check.
  const int pc = cols + 2, pr = rows + 2;
  std::vector<double> val(static_cast<size_t>(pr) * pc, 0.0);
  std::vector<int8_t> inside(val.size(), 0);
  std::vector<int32_t> out(val.size(), 0);
  for (int y = 0; y < rows; ++y) {
    const double* fr = f.ptr<double>(y);
    const uint8_t* mr = mask.ptr<uint8_t>(y);
    const int32_t* kr = markers.ptr<int32_t>(y);
    for (int x = 0; x < cols; ++x) {
      const size_t i = static_cast<size_t>(y + 1) * pc + x + 1;
      val[i] = fr[x];
      inside[i] = mr[x] ? 1 : 0;
      out[i] = mr[x] ? kr[x] : 0;  // markers outside the mask are dropped (markers * mask)
    }
  }
  const std::vector<int> nb = offsets(pc, connectivity);

  Heap heap(val.size() / 4 + 16);
  for (size_t i = 0; i < out.size(); ++i)
    if (out[i]) heap.push({val[i], 0, static_cast<int32_t>(i), static_cast<int32_t>(i)});

  int64_t age = 1;
  while (!heap.empty()) {
    const Item e = heap.pop();
    if (watershed_line) {
      // With lines, a pixel is labelled when it leaves the queue: only then are all of its
      // earlier-flooded neighbours known. A pixel touching another label becomes line (mask 0).
      if (out[e.index] && e.index != e.source) continue;
      const int32_t label = out[e.source];
      bool line = !inside[e.index];
      if (!line) {
        for (int o : nb) {
          const int q = e.index + o;
          if (inside[q] && out[q] && out[q] != label) {
            inside[e.index] = 0;
            line = true;
            break;
          }
        }
      }
      if (!line) out[e.index] = label;
    }
    for (int o : nb) {
      const int q = e.index + o;
      if (!inside[q] || out[q]) continue;
      ++age;
      // Without lines a pixel can be labelled when it enters the queue: nothing can reach it
      // at a lower cost later (the queue pops in cost order).
      if (!watershed_line) out[q] = out[e.index];
      const double cost = val[q] < e.value ? e.value : val[q];
      heap.push({cost, age, q, e.source});
    }
  }

  cv::Mat labels(rows, cols, CV_32S);
  for (int y = 0; y < rows; ++y) {
    int32_t* lr = labels.ptr<int32_t>(y);
    const int32_t* src = out.data() + static_cast<size_t>(y + 1) * pc + 1;
    std::copy(src, src + cols, lr);
  }
  return labels;
}

}  // namespace excavision
