// Slanted-plane refinement of the SAD result near depth discontinuities and holes (PatchMatch
// stereo, Bleyer, Rhemann & Rother, BMVC 2011), limited to a band around them so that it costs
// little. See refine_slanted.
#include "stereo_slanted.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>

#include <opencv2/imgproc.hpp>

namespace excavision::stereo_detail {
namespace {

enum : uint8_t { kNone = 0, kFixed = 1, kActive = 2 };

/// A deterministic uniform number in [-1, 1) from a pixel, a sweep and a draw (no shared state,
/// so the result does not depend on the number of threads).
float hash_uniform(uint32_t x, uint32_t y, uint32_t it, uint32_t k) {
  uint64_t z = (static_cast<uint64_t>(x) << 40) ^ (static_cast<uint64_t>(y) << 20) ^ (static_cast<uint64_t>(it) << 8) ^ k;
  z += 0x9e3779b97f4a7c15ull;
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
  z ^= z >> 31;
  return static_cast<float>(z >> 40) / static_cast<float>(1ull << 23) - 1.f;
}

struct Plane {
  float a = 0.f, b = 0.f, c = 0.f;  ///< d(x, y) = c + a (x - px) + b (y - py) about its own pixel
};

}  // namespace

void refine_slanted(cv::Mat& disp, const cv::Mat& raw, const std::vector<SlantedPair>& pairs, const SlantedParams& P,
                    int threads, cv::Mat* rival_filled) {
  CV_Assert(disp.type() == CV_32FC1 && raw.type() == CV_8UC1 && disp.size() == raw.size());
  const int W = disp.cols, H = disp.rows, r = P.r, N = W * H;
  const int np = static_cast<int>(pairs.size());
  if (rival_filled) *rival_filled = cv::Mat::zeros(H, W, CV_8U);
  if (np == 0 || W <= 2 * r || H <= 2 * r) return;

  // Which pairs see a pixel: the kernel's rule. Bit k: pair k's window stays in its target over
  // the whole range; bit 4 + k: pair k is partial there (its window leaves the target for the far
  // disparities, and another pair takes part too), so it takes part for a plane only where its
  // window can evaluate the plane's disparity (see eval), as in the matcher.
  auto pair_mask = [&](int x, int y) {
    int m = 0, joining = 0;
    for (int k = 0; k < np; ++k) {
      const int at = pairs[k].vertical ? y : x;
      joining += at >= pairs[k].plo && at <= pairs[k].hi;
    }
    for (int k = 0; k < np; ++k) {
      const int at = pairs[k].vertical ? y : x;
      if (at >= pairs[k].lo && at <= pairs[k].hi) m |= 1 << k;
      else if (joining >= 2 && at >= pairs[k].plo && at < pairs[k].lo) m |= 16 << k;
    }
    return m;
  };

  auto matchable = [&](int x, int y) { return x >= r && x < W - r && y >= r && y < H - r && pair_mask(x, y) != 0; };

  // Discontinuities: a valid pixel next to a hole or to a neighbour more than jump_px away.
  const cv::Mat edge = disparity_edges(disp, P.jump_px, threads, matchable);
  cv::Mat band, rim;
  cv::dilate(edge, band, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(2 * r + 1, 2 * r + 1)));
  cv::dilate(band, rim, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(11, 11)));

  std::vector<uint8_t> state(N, kNone);
  std::vector<uint8_t> pmask(N, 0);
  std::vector<Plane> plane(N);
  std::vector<float> cost(N, std::numeric_limits<float>::infinity());
  std::vector<uint8_t> was_valid(N, 0);

  // Local plane fits of the SAD result on the pixel's own side of the edge (neighbours within
  // jump_px of it, 9 x 9): the first candidates of the band and the fixed planes around it.
  constexpr int rf = 4;
#pragma omp parallel for num_threads(threads) schedule(dynamic, 8)
  for (int y = 0; y < H; ++y) {
    const float* d = disp.ptr<float>(y);
    const uint8_t *bd = band.ptr<uint8_t>(y), *rm = rim.ptr<uint8_t>(y);
    for (int x = 0; x < W; ++x) {
      const int i = y * W + x;
      const bool valid = d[x] == d[x];
      was_valid[i] = valid;
      const bool inside = x >= r && x < W - r && y >= r && y < H - r;
      const int m = inside ? pair_mask(x, y) : 0;
      pmask[i] = static_cast<uint8_t>(m);
      if (bd[x] && m) state[i] = kActive;
      else if (rm[x] && valid) state[i] = kFixed;
      else continue;
      Plane pl;
      if (valid) {
        pl.c = d[x];
        PlaneMoments m;
        for (int v = std::max(0, y - rf); v <= std::min(H - 1, y + rf); ++v) {
          const float* dv = disp.ptr<float>(v);
          for (int u = std::max(0, x - rf); u <= std::min(W - 1, x + rf); ++u) {
            const float q = dv[u];
            if (!(q == q) || std::fabs(q - d[x]) > P.jump_px) continue;
            const double dx = u - x, dy = v - y, dd = q - d[x];
            m.add(dx, dy, dd);
          }
        }
        const double* s = m.s;
        if (s[0] >= 12) {
          // Normal equations of dd = c0 + a dx + b dy, solved by Cramer's rule.
          const double A[3][3] = {{s[0], s[1], s[2]}, {s[1], s[3], s[5]}, {s[2], s[5], s[4]}};
          const double rhs[3] = {s[6], s[7], s[8]};
          auto det3 = [](const double M[3][3]) {
            return M[0][0] * (M[1][1] * M[2][2] - M[1][2] * M[2][1]) - M[0][1] * (M[1][0] * M[2][2] - M[1][2] * M[2][0]) +
                   M[0][2] * (M[1][0] * M[2][1] - M[1][1] * M[2][0]);
          };
          const double det = det3(A);
          if (std::fabs(det) > 1e-9) {
            double sol[3];
            for (int k = 0; k < 3; ++k) {
              double M[3][3];
              for (int a = 0; a < 3; ++a)
                for (int b = 0; b < 3; ++b) M[a][b] = b == k ? rhs[a] : A[a][b];
              sol[k] = det3(M) / det;
            }
            pl.a = static_cast<float>(std::clamp(sol[1], -double(P.max_slope), double(P.max_slope)));
            pl.b = static_cast<float>(std::clamp(sol[2], -double(P.max_slope), double(P.max_slope)));
          }
        }
      } else {
        pl.c = P.dmin + 0.5f * (hash_uniform(x, y, 255, 0) + 1.f) * (P.dmax - P.dmin);
      }
      plane[i] = pl;
    }
  }

  // Adaptive support weights by grey-level difference to the centre (lookup by |I(q) - I(p)|).
  float wtab[256];
  for (int k = 0; k < 256; ++k) wtab[k] = P.gamma > 0.f ? std::exp(-static_cast<float>(k) / P.gamma) : 1.f;
  const int st = std::max(1, P.stride);
  const int nw = 2 * (r / st) + 1, half = r / st;

  // Cost of plane pl at pixel (x, y): per pair, the weighted mean of min(|ref - tgt(warped)|, T)
  // over the window, the target sampled linearly along the baseline at the plane's disparity of
  // each window pixel; pairs summed (or twice the smaller, per_pair_min).
  // The pairs' images as plain pointers and steps, and the per-sample constants, hoisted out of
  // the cost (cv::Mat::ptr reloads data and step through the Mat on every sample; the cost is 96 %
  // of the refinement's instructions). The arithmetic is unchanged, so are the results.
  struct Flat {
    const uint8_t* ref;
    const uint8_t* tgt;
    std::ptrdiff_t ref_step, tgt_step;
    float s;
    bool vertical;
  };
  Flat flat[2] = {};
  for (int k = 0; k < np && k < 2; ++k)
    flat[k] = Flat{pairs[k].ref.ptr<uint8_t>(0), pairs[k].tgt.ptr<uint8_t>(0), static_cast<std::ptrdiff_t>(pairs[k].ref.step),
                   static_cast<std::ptrdiff_t>(pairs[k].tgt.step), static_cast<float>(pairs[k].scale), pairs[k].vertical};
  const float xmax = static_cast<float>(W - 1) - 1e-3f, ymax = static_cast<float>(H - 1) - 1e-3f, trunc = P.truncate;
  auto sample = [&](const Flat& sp, int u, int v, float dq) {
    const float s = sp.s;
    float t;
    if (!sp.vertical) {
      float xt = static_cast<float>(u) - s * dq;
      xt = std::clamp(xt, 0.f, xmax);
      const int x0 = static_cast<int>(xt);
      const float f = xt - static_cast<float>(x0);
      const uint8_t* T = sp.tgt + v * sp.tgt_step;
      t = T[x0] + f * (static_cast<float>(T[x0 + 1]) - T[x0]);
    } else {
      float yt = static_cast<float>(v) - s * dq;
      yt = std::clamp(yt, 0.f, ymax);
      const int y0 = static_cast<int>(yt);
      const float f = yt - static_cast<float>(y0);
      const float t0 = sp.tgt[y0 * sp.tgt_step + u], t1 = sp.tgt[(y0 + 1) * sp.tgt_step + u];
      t = t0 + f * (t1 - t0);
    }
    return std::min(std::fabs(static_cast<float>(sp.ref[v * sp.ref_step + u]) - t), trunc);
  };
  // Cost functions: valid pixels the mean of the two pairs' window costs (both see the point);
  // holes (with two pairs) per window pixel the better pair (one of them is often occluded there,
  // Kang, Szeliski & Chai 2001's view selection, here per pixel).
  constexpr int kSum = 0, kPixelMin = 2;
  // The weighted window sum of cost(u, v, disparity) under plane pl, sampled every st pixels;
  // infinity as soon as before + the sum passes stop (the costs are non-negative, so the
  // candidate has lost).
  auto window_sum = [&](int x, int y, const Plane& pl, const float* w, float before, float stop, auto&& cost) {
    float a = 0.f;
    const float* wr = w;
    for (int j = -half; j <= half; ++j) {
      const int v = y + j * st;
      const float dy = static_cast<float>(j * st);
      for (int i = -half; i <= half; ++i, ++wr) {
        const int u = x + i * st;
        a += *wr * cost(u, v, pl.c + pl.a * static_cast<float>(i * st) + pl.b * dy);
      }
      if (before + a > stop) return std::numeric_limits<float>::infinity();
    }
    return a;
  };
  auto eval = [&](int x, int y, int mm, const Plane& pl, const float* w, float wsum, float bound) {
    int m = mm & 3;
    const int mode = mm >> 2 & 3;
    if (mm >> 4 & 3) {
      // A partial pair takes part where its window evaluates the plane's disparity at the centre
      // (the kernel's d <= centre - r on the pair's own axis); no pair: the plane cannot be costed.
      for (int k = 0; k < np; ++k)
        if ((mm >> (4 + k) & 1) && pairs[k].scale * pl.c <= static_cast<double>((pairs[k].vertical ? y : x) - r))
          m |= 1 << k;
      if (m == 0) return std::numeric_limits<float>::infinity();
    }
    if (mode == kPixelMin && m == 3)  // per window pixel, the better of the two pairs
      return window_sum(x, y, pl, w, 0.f, bound * wsum, [&](int u, int v, float dq) {
               return std::min(sample(flat[0], u, v, dq), sample(flat[1], u, v, dq));
             }) / wsum;
    float acc[2] = {0.f, 0.f};
    const int npm = (m & 1) + (m >> 1 & 1);
    // Early exit: the summed cost only grows, so once it passes the best so far the candidate loses.
    const float stop = bound * wsum * npm;
    float before = 0.f;
    for (int k = 0; k < np; ++k) {
      if (!(m >> k & 1)) continue;
      const Flat& sp = flat[k];
      const float a = window_sum(x, y, pl, w, before, stop, [&](int u, int v, float dq) { return sample(sp, u, v, dq); });
      if (std::isinf(a)) return a;
      before += a;
      acc[k] = a / wsum;
    }
    if (np == 2 && m == 3) return 0.5f * (acc[0] + acc[1]);
    return acc[0] + acc[1];
  };
  auto weights = [&](int x, int y, float* w) {
    const int c = raw.ptr<uint8_t>(y)[x];
    float sum = 0.f;
    for (int j = -half; j <= half; ++j) {
      const uint8_t* I = raw.ptr<uint8_t>(y + j * st);
      for (int i = -half; i <= half; ++i) {
        const float v = wtab[std::abs(static_cast<int>(I[x + i * st]) - c)];
        *w++ = v;
        sum += v;
      }
    }
    return sum;
  };
  auto admissible = [&](const Plane& pl) {
    return pl.c >= P.dmin && pl.c <= P.dmax && std::fabs(pl.a) <= P.max_slope && std::fabs(pl.b) <= P.max_slope;
  };

  // Initial costs: the fitted plane, and the SAD result's fronto-parallel one.
#pragma omp parallel for num_threads(threads) schedule(dynamic, 4)
  for (int y = r; y < H - r; ++y) {
    std::vector<float> w(static_cast<std::size_t>(nw) * nw);
    for (int x = r; x < W - r; ++x) {
      const int i = y * W + x;
      if (state[i] != kActive) continue;
      const float ws = weights(x, y, w.data());
      Plane best = plane[i];
      float bc = eval(x, y, pmask[i] | (was_valid[i] ? kSum : kPixelMin) << 2, best, w.data(), ws, std::numeric_limits<float>::infinity());
      if (was_valid[i]) {
        const Plane fp{0.f, 0.f, best.c};
        const float c = eval(x, y, pmask[i] | (was_valid[i] ? kSum : kPixelMin) << 2, fp, w.data(), ws, bc);
        if (c < bc) {
          bc = c;
          best = fp;
        }
      }
      plane[i] = best;
      cost[i] = bc;
    }
  }

  // Red-black sweeps: a pixel takes its neighbours' planes (all at odd offsets, so of the other
  // colour, which this half-sweep does not write) and random perturbations of its own.
  static const int off[12][2] = {{-1, 0}, {1, 0}, {0, -1}, {0, 1}, {-3, 0}, {3, 0},
                                 {0, -3}, {0, 3}, {-5, 0}, {5, 0}, {0, -5}, {0, 5}};
  for (int it = 0; it < P.iterations; ++it) {
    for (int colour = 0; colour < 2; ++colour) {
#pragma omp parallel for num_threads(threads) schedule(dynamic, 4)
      for (int y = r; y < H - r; ++y) {
        std::vector<float> w(static_cast<std::size_t>(nw) * nw);
        for (int x = r + ((y + r + colour) & 1); x < W - r; x += 2) {
          const int i = y * W + x;
          if (state[i] != kActive) continue;
          const float ws = weights(x, y, w.data());
          Plane best = plane[i];
          float bc = cost[i];
          Plane tried[16];  // 12 neighbours + 3 perturbations
          int ntried = 0;
          // A candidate not tried yet at this pixel (nor the current best) replaces the best when cheaper.
          auto try_plane = [&](const Plane& cand) {
            if (!admissible(cand) || (cand.a == best.a && cand.b == best.b && cand.c == best.c)) return;
            for (int t = 0; t < ntried; ++t)
              if (tried[t].a == cand.a && tried[t].b == cand.b && tried[t].c == cand.c) return;
            tried[ntried++] = cand;
            const float c = eval(x, y, pmask[i] | (was_valid[i] ? kSum : kPixelMin) << 2, cand, w.data(), ws, bc);
            if (c < bc) {
              bc = c;
              best = cand;
            }
          };
          for (const auto& o : off) {
            const int u = x + o[0], v = y + o[1];
            if (u < 0 || u >= W || v < 0 || v >= H) continue;
            const int j = v * W + u;
            if (state[j] == kNone) continue;
            const Plane& q = plane[j];
            try_plane(Plane{q.a, q.b, q.c - q.a * o[0] - q.b * o[1]});
          }
          float dz = 1.f, dn = 0.5f;
          for (int k = 0; k < 3; ++k, dz *= 0.5f, dn *= 0.5f) {
            const float sc = std::ldexp(1.f, -it);
            Plane cand = best;
            cand.c += sc * dz * hash_uniform(x, y, it, 3 * k);
            cand.a += sc * dn * hash_uniform(x, y, it, 3 * k + 1);
            cand.b += sc * dn * hash_uniform(x, y, it, 3 * k + 2);
            try_plane(cand);
          }
          plane[i] = best;
          cost[i] = bc;
        }
      }
    }
  }

  // Holes are filled where the best plane explains the window about as well as the band's valid
  // pixels are explained (fill_factor x their median cost).
  std::vector<float> vc;
  for (int i = 0; i < N; ++i)
    if (state[i] == kActive && was_valid[i]) vc.push_back(cost[i]);
  if (np == 2) {  // the holes' cost function on the valid pixels' planes: the reference for the fill
    vc.clear();
    std::vector<float> w(static_cast<std::size_t>(nw) * nw);
    for (int y = r; y < H - r; ++y)
      for (int x = r; x < W - r; ++x) {
        const int i = y * W + x;
        if (state[i] != kActive || !was_valid[i]) continue;
        const float ws = weights(x, y, w.data());
        vc.push_back(eval(x, y, pmask[i] | kPixelMin << 2, plane[i], w.data(), ws, std::numeric_limits<float>::infinity()));
      }
  }
  float limit = -1.f, rival_limit = -1.f;
  if (!vc.empty()) {
    std::nth_element(vc.begin(), vc.begin() + vc.size() / 2, vc.end());
    limit = P.fill_factor * vc[vc.size() / 2];
    rival_limit = P.rival_fill_factor * vc[vc.size() / 2];
  }
  // A hole takes its plane only where the plane stays on one side of the discontinuity: within
  // jump_px of the nearest valid SAD pixel in at least one of the four directions, no further than
  // the window half-width (a plane bridging the gap between a near and a far surface, the usual
  // failure at occlusion edges, is within jump_px of neither).
  // With follow_slope the plane is carried to that pixel (its value there, not at the hole).
  auto supported = [&](int x, int y, const Plane& pl) {
    static const int dir[4][2] = {{-1, 0}, {1, 0}, {0, -1}, {0, 1}};
    for (const auto& o : dir) {
      for (int k = 1; k <= r; ++k) {
        const int u = x + k * o[0], v = y + k * o[1];
        if (u < 0 || u >= W || v < 0 || v >= H) break;
        if (!was_valid[v * W + u]) continue;
        const float dc =
            P.follow_slope ? pl.c + pl.a * static_cast<float>(u - x) + pl.b * static_cast<float>(v - y) : pl.c;
        if (std::fabs(disp.ptr<float>(v)[u] - dc) <= P.jump_px) return true;
        break;
      }
    }
    return false;
  };
  // A hole whose plane costs more than that limit (but at most rival_fill_factor x the median) is
  // still filled where its plane is clearly the better of the surfaces on either side of the
  // discontinuity: every rival, the plane (and the
  // fronto-parallel value) of the nearest valid SAD pixel in each of the four directions within
  // 2 r, carried to the hole, that differs from the hole's plane by more than jump_px, costs at
  // least rival_ratio x the hole's plane. The limit alone left most holes at silhouettes empty
  // (a window there straddles the edge, so even the right plane costs more than a smooth
  // surface's). On the simulator's paper scenes (18, seed 0) the sweeps had left a plane within
  // 1 px of the truth on 74 % of the holes near silhouettes (9,659 of 13,097), but the limit
  // filled few of them; over all holes of the band, 84 % of the planes whose rivals all cost
  // >= 1.4 x are within 1 px (12,483 of 14,811), 74 % of all planes (16,188 of 21,874). The
  // 1.5 and 2 are chosen so that the analytic cylinder's shell bad-1 stays below the unrefined
  // result's (the fills there are 1-2 px onto the soil beside the caps and the top limb).
  auto rivals_lose = [&](int x, int y, int i, const float* w, float ws) {
    const Plane& b = plane[i];
    const float bound = P.rival_ratio * cost[i];
    static const int dir[4][2] = {{-1, 0}, {1, 0}, {0, -1}, {0, 1}};
    for (const auto& o : dir) {
      for (int k = 1; k <= 2 * r; ++k) {
        const int u = x + k * o[0], v = y + k * o[1];
        if (u < 0 || u >= W || v < 0 || v >= H) break;
        const int j = v * W + u;
        if (!was_valid[j]) continue;
        const Plane& q = plane[j];
        const Plane cand[2] = {Plane{0.f, 0.f, disp.ptr<float>(v)[u]},
                               Plane{q.a, q.b, q.c + q.a * static_cast<float>(x - u) + q.b * static_cast<float>(y - v)}};
        for (int c = 0; c < (state[j] != kNone ? 2 : 1); ++c) {
          if (std::fabs(cand[c].c - b.c) <= P.jump_px || !admissible(cand[c])) continue;
          if (eval(x, y, pmask[i] | kPixelMin << 2, cand[c], w, ws, bound) < bound) return false;
        }
        break;
      }
    }
    return true;
  };
  std::vector<uint8_t> fill(N, 0);
#pragma omp parallel for num_threads(threads) schedule(dynamic, 4)
  for (int y = r; y < H - r; ++y) {
    std::vector<float> w(static_cast<std::size_t>(nw) * nw);
    for (int x = r; x < W - r; ++x) {
      const int i = y * W + x;
      if (state[i] != kActive || was_valid[i] || !(cost[i] < std::numeric_limits<float>::infinity()) ||
          !supported(x, y, plane[i]))
        continue;
      if (cost[i] <= limit) {
        fill[i] = 1;
        continue;
      }
      if (P.rival_ratio > 0.f && cost[i] <= rival_limit && rivals_lose(x, y, i, w.data(), weights(x, y, w.data()))) fill[i] = 2;
    }
  }
  // Proposed values: the plane's where the pixel is filled or moved, the SAD value elsewhere.
  // A valid pixel keeps its SAD value unless the plane moves it by more than keep_px (the SAD
  // window's fattening errors are pixels; the plane's sub-pixel differences on smooth surfaces are
  // mostly its own noise).
  std::vector<float> prop(N);
  std::vector<uint8_t> change(N, 0);
#pragma omp parallel for num_threads(threads) schedule(static)
  for (int y = 0; y < H; ++y) {
    const float* d = disp.ptr<float>(y);
    for (int x = 0; x < W; ++x) {
      const int i = y * W + x;
      prop[i] = d[x];
      if (state[i] == kActive && (fill[i] || (was_valid[i] && std::fabs(plane[i].c - d[x]) > P.keep_px))) {
        prop[i] = plane[i].c;
        change[i] = 1;
      }
    }
  }
  // A change is written only where its plane is the surface of its neighbourhood: at least
  // support_min of the 8 neighbours' proposed values within support_px of the plane. A plane that
  // lifts one pixel, or a one-pixel run along the propagation, off the surface around it (on a
  // crease, a pit wall at the image frame, a textureless patch: 5-10 mm at 700 mm) is not; a
  // corrected fattening band or a filled hole moves with its neighbours and is.
#pragma omp parallel for num_threads(threads) schedule(static)
  for (int y = r; y < H - r; ++y) {
    float* d = disp.ptr<float>(y);
    for (int x = r; x < W - r; ++x) {
      const int i = y * W + x;
      if (!change[i]) continue;
      const Plane& pl = plane[i];
      // With follow_slope the tolerance grows with the plane's slope (its neighbours' planes
      // differ from it by more on a steep limb: a slope error times the offset).
      const float tol =
          P.follow_slope ? P.support_px * (1.f + std::max(std::fabs(pl.a), std::fabs(pl.b))) : P.support_px;
      int agree = 0;
      for (int v = -1; v <= 1; ++v)
        for (int u = -1; u <= 1; ++u) {
          if (u == 0 && v == 0) continue;
          const float q = prop[i + v * W + u];  // r >= 1: the neighbours are inside the image
          const float on_plane = pl.c + pl.a * static_cast<float>(u) + pl.b * static_cast<float>(v);
          if (std::fabs(q - on_plane) <= tol) ++agree;  // NaN compares false
        }
      if (agree >= P.support_min) {
        d[x] = pl.c;
        if (rival_filled && fill[i] == 2) rival_filled->ptr<uint8_t>(y)[x] = 1;
      }
    }
  }
}

}  // namespace excavision::stereo_detail
