// Second SAD pass with shiftable windows near the first pass's depth discontinuities and holes
// (Bobick & Intille 1999; Fusiello, Roberto & Trucco 1997's multiple windows; Hirschmueller,
// Innocent & Garibaldi 2002). See refine_shiftable.
#include "stereo_shiftable.hpp"
#include "stereo_slanted.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <limits>
#include <vector>

#include <opencv2/imgproc.hpp>

namespace excavision::stereo_detail {
namespace {

struct BandPixel {
  int x = 0, y = 0;
  int lo = 0, hi = 0;      ///< candidate disparities [lo, hi] on the common axis
  std::size_t base = 0;    ///< first cost of this pixel in the pools
  int mask = 0;            ///< pairs that see the pixel (bit k = pair k)
};

constexpr int kTile = 32;

}  // namespace

int refine_shiftable(cv::Mat& disp, const std::vector<ShiftablePair>& pairs, const ShiftableParams& P, int threads,
                     cv::Mat* changed) {
  CV_Assert(disp.type() == CV_32FC1);
  const int W = disp.cols, H = disp.rows, r = P.r, np = static_cast<int>(pairs.size());
  if (changed) *changed = cv::Mat::zeros(H, W, CV_8U);
  if (np < 1 || np > 2 || W <= 2 * r || H <= 2 * r || P.Dc < 3) return 0;
  const int step = std::max(1, P.shift_step), ns = std::max(0, P.shift) / step;
  const float inf = std::numeric_limits<float>::infinity();
  const int dlo_all = P.dmin, dhi_all = P.dmin + P.Dc - 1;

  // Which pairs see a window centre: the matcher's rule (its window in the target over the range).
  auto pair_mask = [&](int x, int y) {
    if (x < r || x >= W - r || y < r || y >= H - r) return 0;
    int m = 0;
    for (int k = 0; k < np; ++k) {
      const int at = pairs[k].vertical ? y : x;
      if (at >= pairs[k].lo && at <= pairs[k].hi) m |= 1 << k;
    }
    return m;
  };

  // Discontinuities of the first pass: a valid pixel next to a hole some pair could match, or to
  // a 4-neighbour more than jump_px away; the band is every pixel whose centred window holds one.
  const cv::Mat edge = disparity_edges(disp, P.jump_px, threads, [&](int x, int y) { return pair_mask(x, y) != 0; });
  const cv::Mat win = cv::getStructuringElement(cv::MORPH_RECT, cv::Size(2 * r + 1, 2 * r + 1));
  cv::Mat band, dlo, dhi;
  cv::dilate(edge, band, win);
  // The first pass's disparity range over the pixel's centred window (both sides of the edge).
  {
    cv::Mat a(H, W, CV_32F), b(H, W, CV_32F);  // NaN -> +-1e30 (a NaN would win every minimum)
    for (int y = 0; y < H; ++y) {
      const float* d = disp.ptr<float>(y);
      float *pa = a.ptr<float>(y), *pb = b.ptr<float>(y);
      for (int x = 0; x < W; ++x) {
        pa[x] = d[x] == d[x] ? d[x] : 1e30f;
        pb[x] = d[x] == d[x] ? d[x] : -1e30f;
      }
    }
    cv::erode(a, dlo, win, cv::Point(-1, -1), 1, cv::BORDER_CONSTANT, cv::Scalar(1e30));
    cv::dilate(b, dhi, win, cv::Point(-1, -1), 1, cv::BORDER_CONSTANT, cv::Scalar(-1e30));
  }

  const int ntx = (W + kTile - 1) / kTile, nty = (H + kTile - 1) / kTile;
  std::vector<std::vector<int>> tile_px(static_cast<std::size_t>(ntx) * nty);
  std::vector<BandPixel> px;
  std::size_t pool = 0;
  for (int y = r; y < H - r; ++y) {
    const uint8_t* bd = band.ptr<uint8_t>(y);
    const float *lo = dlo.ptr<float>(y), *hi = dhi.ptr<float>(y), *d = disp.ptr<float>(y);
    for (int x = r; x < W - r; ++x) {
      if (!bd[x] || !(lo[x] < 1e29f)) continue;
      if (!P.fill_holes && !(d[x] == d[x])) continue;
      const int m = pair_mask(x, y);
      if (!m) continue;
      BandPixel b;
      b.x = x;
      b.y = y;
      b.mask = m;
      b.lo = std::max(dlo_all, static_cast<int>(std::floor(lo[x])) - P.margin);
      b.hi = std::min(dhi_all, static_cast<int>(std::ceil(hi[x])) + P.margin);
      if (b.hi - b.lo < 3) continue;
      b.base = pool;
      pool += static_cast<std::size_t>(b.hi - b.lo + 1);
      tile_px[static_cast<std::size_t>(y / kTile) * ntx + x / kTile].push_back(static_cast<int>(px.size()));
      px.push_back(b);
    }
  }
  if (px.empty()) return 0;
  std::vector<float> cost(pool, inf);
  std::vector<int16_t> offx(pool, 0), offy(pool, 0);

  // Absolute difference of pair k at reference pixel (u, v) and common disparity d: on the pair's
  // own integer axis, linearly between its two nearest own disparities (as the matcher resamples
  // its window costs). Target coordinates are clamped; they matter only where the pair sees the
  // window, which never needs the clamp.
  struct Flat {
    const uint8_t *ref, *tgt;
    std::ptrdiff_t ref_step, tgt_step;
    bool vertical;
    double scale;
    int jmin, D;
  };
  Flat flat[2] = {};
  for (int k = 0; k < np; ++k)
    flat[k] = Flat{pairs[k].ref.ptr<uint8_t>(0), pairs[k].tgt.ptr<uint8_t>(0),
                   static_cast<std::ptrdiff_t>(pairs[k].ref.step), static_cast<std::ptrdiff_t>(pairs[k].tgt.step),
                   pairs[k].vertical, pairs[k].scale, pairs[k].jmin, pairs[k].D};
  auto own = [&](const Flat& f, int d, int& j0, float& w) {
    if (f.scale == 1.0) {
      j0 = d;
      w = 0.f;
      return;
    }
    const double j = f.scale * d - f.jmin;
    const int i0 = std::clamp(static_cast<int>(std::floor(j)), 0, f.D - 2);
    j0 = f.jmin + i0;
    w = static_cast<float>(j - i0);
  };
  // Row of absolute differences of pair k at disparity d: out[u - u0] for u in [u0, u1), row v.
  auto ad_row = [&](const Flat& f, int v, int u0, int u1, int j0, float w, float* out) {
    const uint8_t* R = f.ref + v * f.ref_step;
    if (!f.vertical) {
      const uint8_t* T = f.tgt + v * f.tgt_step;
      for (int u = u0; u < u1; ++u) {
        const int a = R[u];
        const int t0 = T[std::clamp(u - j0, 0, W - 1)];
        float c = static_cast<float>(std::abs(a - t0));
        if (w != 0.f) c = (1.f - w) * c + w * static_cast<float>(std::abs(a - T[std::clamp(u - j0 - 1, 0, W - 1)]));
        out[u - u0] = c;
      }
    } else {
      const uint8_t* T0 = f.tgt + std::clamp(v - j0, 0, H - 1) * f.tgt_step;
      const uint8_t* T1 = f.tgt + std::clamp(v - j0 - 1, 0, H - 1) * f.tgt_step;
      for (int u = u0; u < u1; ++u) {
        const int a = R[u];
        float c = static_cast<float>(std::abs(a - T0[u]));
        if (w != 0.f) c = (1.f - w) * c + w * static_cast<float>(std::abs(a - T1[u]));
        out[u - u0] = c;
      }
    }
  };
  // The window cost at centre (x, y), disparity d, pairs in m (direct sum, for the chosen window).
  auto window_cost = [&](int x, int y, int hr, int d, int m) {
    float s = 0.f, per[2] = {0.f, 0.f};
    float row[256];
    const int n = 2 * hr + 1;
    for (int k = 0; k < np; ++k) {
      if (!(m >> k & 1)) continue;
      int j0;
      float w;
      own(flat[k], d, j0, w);
      for (int v = y - hr; v <= y + hr; ++v) {
        if (n <= 256) {
          ad_row(flat[k], v, x - hr, x + hr + 1, j0, w, row);
          for (int i = 0; i < n; ++i) per[k] += row[i];
        } else {
          for (int u = x - hr; u <= x + hr; ++u) {
            ad_row(flat[k], v, u, u + 1, j0, w, row);
            per[k] += row[0];
          }
        }
      }
    }
    s = (m == 3 && P.pair_min) ? 2.f * std::min(per[0], per[1]) : per[0] + per[1];
    return s;
  };
  const int swh = (2 * r + 1) / 3 / 2, sws = (2 * r + 1) / 3;
  // Multiple windows: the centre sub-window plus the chosen ones (bit k of the eight, row-major
  // without the centre).
  auto mw_cost = [&](int x, int y, int d, int m, int chosen) {
    float s = window_cost(x, y, swh, d, m);
    int k = 0;
    for (int j = -1; j <= 1; ++j)
      for (int i = -1; i <= 1; ++i) {
        if (!i && !j) continue;
        if (chosen >> k & 1) s += window_cost(x + i * sws, y + j * sws, swh, d, m);
        ++k;
      }
    return s;
  };

  // Offsets by increasing |offset|: on a tie the less shifted window wins.
  std::vector<int> offs{0};
  for (int i = 1; i <= ns; ++i) {
    offs.push_back(-i * step);
    offs.push_back(i * step);
  }
  // Multiple windows: 3 x 3 sub-windows of a third of the window; the centre one and the best
  // mw_best of the other eight.
  const bool mw = P.mode == 1;
  const int sw = (2 * r + 1) / 3, hb = mw ? sw / 2 : r;
  const int S = mw ? sw : ns * step;

  std::vector<int> tiles;
  for (std::size_t t = 0; t < tile_px.size(); ++t)
    if (!tile_px[t].empty()) tiles.push_back(static_cast<int>(t));
  const int ntiles = static_cast<int>(tiles.size());
#pragma omp parallel for num_threads(threads) schedule(dynamic, 1)
  for (int ti = 0; ti < ntiles; ++ti) {
    const int t = tiles[ti];
    const std::vector<int>& list = tile_px[t];
    const int tx0 = (t % ntx) * kTile, ty0 = (t / ntx) * kTile;
    const int tx1 = std::min(tx0 + kTile, W), ty1 = std::min(ty0 + kTile, H);
    int Dlo = dhi_all, Dhi = dlo_all, masks = 0;
    for (int b : list) {
      Dlo = std::min(Dlo, px[b].lo);
      Dhi = std::max(Dhi, px[b].hi);
      masks |= 1 << px[b].mask;
    }
    // Window centres within S of the tile, and the pixels of their windows.
    const int cx0 = std::max(tx0 - S, hb), cx1 = std::min(tx1 + S, W - hb);
    const int cy0 = std::max(ty0 - S, hb), cy1 = std::min(ty1 + S, H - hb);
    const int wx0 = cx0 - hb, wx1 = cx1 + hb, wy0 = cy0 - hb, wy1 = cy1 + hb;
    const int ncx = cx1 - cx0, ncy = cy1 - cy0, nwx = wx1 - wx0, nwy = wy1 - wy0, ntw = tx1 - tx0;
    std::vector<uint8_t> cm(static_cast<std::size_t>(ncx) * ncy);
    for (int y = cy0; y < cy1; ++y)
      for (int x = cx0; x < cx1; ++x) cm[static_cast<std::size_t>(y - cy0) * ncx + (x - cx0)] = static_cast<uint8_t>(pair_mask(x, y));
    int used = 0;
    for (int m = 1; m < 4; ++m)
      if (masks >> m & 1) used |= m;
    cv::Mat ad[2], sad[2];
    for (int k = 0; k < np; ++k) ad[k].create(nwy, nwx, CV_32F);
    std::vector<float> C(static_cast<std::size_t>(ncx) * ncy), M(static_cast<std::size_t>(ncy) * ntw);
    std::vector<int16_t> Mo(static_cast<std::size_t>(ncy) * ntw);
    for (int d = Dlo; d <= Dhi; ++d) {
      for (int k = 0; k < np; ++k) {
        if (!(used >> k & 1)) continue;
        int j0;
        float w;
        own(flat[k], d, j0, w);
        for (int v = wy0; v < wy1; ++v) ad_row(flat[k], v, wx0, wx1, j0, w, ad[k].ptr<float>(v - wy0));
        cv::boxFilter(ad[k], sad[k], CV_32F, cv::Size(2 * hb + 1, 2 * hb + 1), cv::Point(-1, -1), false,
                      cv::BORDER_CONSTANT);
      }
      for (int m = 1; m < 4; ++m) {
        if (!(masks >> m & 1)) continue;
        bool any = false;
        for (int b : list)
          if (px[b].mask == m && d >= px[b].lo && d <= px[b].hi) {
            any = true;
            break;
          }
        if (!any) continue;
        for (int yc = 0; yc < ncy; ++yc) {
          const float* s0 = (m & 1) ? sad[0].ptr<float>(yc + hb) + hb : nullptr;
          const float* s1 = (m & 2) ? sad[1].ptr<float>(yc + hb) + hb : nullptr;
          float* c = C.data() + static_cast<std::size_t>(yc) * ncx;
          const uint8_t* mm = cm.data() + static_cast<std::size_t>(yc) * ncx;
          for (int xc = 0; xc < ncx; ++xc)
            c[xc] = (!mw && mm[xc] != m) ? inf
                    : (s0 && s1) ? (P.pair_min ? 2.f * std::min(s0[xc], s1[xc]) : s0[xc] + s1[xc])
                                 : (s0 ? s0[xc] : 0.f) + (s1 ? s1[xc] : 0.f);
        }
        if (mw) {  // sub-windows lie inside the pixel's own window: the pixel's pairs see them all
          for (int b : list) {
            const BandPixel& q = px[b];
            if (q.mask != m || d < q.lo || d > q.hi) continue;
            auto at = [&](int i, int j) {
              return C[static_cast<std::size_t>(q.y + j * sw - cy0) * ncx + (q.x + i * sw - cx0)];
            };
            float v[8];
            int n = 0;
            for (int j = -1; j <= 1; ++j)
              for (int i = -1; i <= 1; ++i)
                if (i || j) v[n++] = at(i, j);
            // The best mw_best of the eight: a partial selection sort, remembering which.
            int chosen = 0;
            float sum = at(0, 0);
            for (int t = 0; t < P.mw_best; ++t) {
              int bi = -1;
              for (int k = 0; k < 8; ++k)
                if (!(chosen >> k & 1) && (bi < 0 || v[k] < v[bi])) bi = k;
              chosen |= 1 << bi;
              sum += v[bi];
            }
            const std::size_t a = q.base + static_cast<std::size_t>(d - q.lo);
            cost[a] = sum;
            offx[a] = static_cast<int16_t>(chosen);
            offy[a] = 0;
          }
          continue;
        }
        // Separable minimum over the offsets: along x for every centre row, then along y.
        for (int yc = 0; yc < ncy; ++yc) {
          const float* c = C.data() + static_cast<std::size_t>(yc) * ncx;
          float* mo = M.data() + static_cast<std::size_t>(yc) * ntw;
          int16_t* oo = Mo.data() + static_cast<std::size_t>(yc) * ntw;
          for (int x = tx0; x < tx1; ++x) {
            float best = inf;
            int bo = 0;
            for (int o : offs) {
              const int xc = x + o - cx0;
              if (xc < 0 || xc >= ncx) continue;
              if (c[xc] < best) {
                best = c[xc];
                bo = o;
              }
            }
            mo[x - tx0] = best;
            oo[x - tx0] = static_cast<int16_t>(bo);
          }
        }
        for (int b : list) {
          const BandPixel& q = px[b];
          if (q.mask != m || d < q.lo || d > q.hi) continue;
          float best = inf;
          int bx = 0, by = 0;
          for (int o : offs) {
            const int yc = q.y + o - cy0;
            if (yc < 0 || yc >= ncy) continue;
            const std::size_t at = static_cast<std::size_t>(yc) * ntw + (q.x - tx0);
            if (M[at] < best) {
              best = M[at];
              bx = Mo[at];
              by = o;
            }
          }
          const std::size_t at = q.base + static_cast<std::size_t>(d - q.lo);
          cost[at] = best;
          offx[at] = static_cast<int16_t>(bx);
          offy[at] = static_cast<int16_t>(by);
        }
      }
    }
  }

  // Winner-take-all on the shiftable cost, validated as the first pass: no minimum at the ends of
  // the candidate range, StereoBM's uniqueness over it, texture and sub-pixel on the chosen window.
  const int npx = static_cast<int>(px.size());
  std::vector<float> result(npx, std::numeric_limits<float>::quiet_NaN());
#pragma omp parallel for num_threads(threads) schedule(dynamic, 64)
  for (int i = 0; i < npx; ++i) {
    const BandPixel& q = px[i];
    const int n = q.hi - q.lo + 1;
    const float* c = cost.data() + q.base;
    int best = 0;
    for (int k = 1; k < n; ++k)
      if (c[k] < c[best]) best = k;
    const float m = c[best];
    if (!(m < inf) || best == 0 || best == n - 1) continue;
    if (P.uniqueness > 0) {
      float second = inf;
      for (int k = 0; k < n; ++k)
        if ((k < best - 1 || k > best + 1) && c[k] < second) second = c[k];
      if (second * 100.f <= m * static_cast<float>(100 + P.uniqueness)) continue;
    }
    const int xq = mw ? q.x : q.x + offx[q.base + best], yq = mw ? q.y : q.y + offy[q.base + best];
    float tex = 0.f;
    for (int k = 0; k < np; ++k)
      if (q.mask >> k & 1) tex = std::max(tex, static_cast<float>(pairs[k].texture.ptr<uint16_t>(yq)[xq]));
    if (tex < P.texture_threshold) continue;
    const int d = q.lo + best;
    float delta = 0.f;
    if (P.subpixel != 0) {
      float cm, c0, cp;
      if (mw) {
        const int chosen = offx[q.base + best];
        cm = mw_cost(q.x, q.y, d - 1, q.mask, chosen);
        c0 = mw_cost(q.x, q.y, d, q.mask, chosen);
        cp = mw_cost(q.x, q.y, d + 1, q.mask, chosen);
      } else {
        cm = window_cost(xq, yq, r, d - 1, q.mask);
        c0 = window_cost(xq, yq, r, d, q.mask);
        cp = window_cost(xq, yq, r, d + 1, q.mask);
      }
      if (P.subpixel == 1) {
        const float den = 2.f * (std::max(cm, cp) - c0);
        if (den > 0.f) delta = (cm - cp) / den;
      } else {
        const float den = 2.f * (cm - 2.f * c0 + cp);
        if (den > 0.f) delta = (cm - cp) / den;
      }
      delta = std::clamp(delta, -0.5f, 0.5f);
    }
    float value = static_cast<float>(d) + delta;
    // The chosen window measures the disparity about its own centre (xq, yq); on a slanted
    // surface (a shell's limb: up to ~0.5 px/px) the pixel's own differs by the slope times the
    // offset. The slope: a least-squares plane through the first pass's valid pixels of that
    // window within plane_tol_px of its value (its own surface).
    if (P.slope_correction && (xq != q.x || yq != q.y)) {
      PlaneMoments m;
      for (int v = yq - r; v <= yq + r; ++v) {
        const float* dv = disp.ptr<float>(v);
        for (int u = xq - r; u <= xq + r; ++u) {
          const float dd = dv[u] - value;
          if (!(std::fabs(dd) <= P.plane_tol_px)) continue;  // NaN too
          const double dx = u - xq, dy = v - yq;
          m.add(dx, dy, dd);
        }
      }
      const double* s = m.s;
      if (s[0] < P.plane_min_px) continue;
      // Slope only (the window's value stays the plane's level at its centre): centred moments.
      const double n = s[0], mx = s[1] / n, my = s[2] / n, md = s[6] / n;
      const double sxx = s[3] - n * mx * mx, syy = s[4] - n * my * my, sxy = s[5] - n * mx * my;
      const double sxd = s[7] - n * mx * md, syd = s[8] - n * my * md;
      const double det = sxx * syy - sxy * sxy;
      if (!(det > 1e-9)) continue;
      const double a = std::clamp((syy * sxd - sxy * syd) / det, -3.0, 3.0);
      const double b = std::clamp((sxx * syd - sxy * sxd) / det, -3.0, 3.0);
      value += static_cast<float>(a * (q.x - xq) + b * (q.y - yq));
    }
    result[i] = value;
  }
  int n_changed = 0;
  for (int i = 0; i < npx; ++i) {
    const float v = result[i];
    if (!(v == v)) continue;
    float& o = disp.ptr<float>(px[i].y)[px[i].x];
    if (o == o && std::fabs(v - o) <= P.keep_px) continue;
    o = v;
    ++n_changed;
    if (changed) changed->ptr<uint8_t>(px[i].y)[px[i].x] = 1;
  }
  return n_changed;
}

}  // namespace excavision::stereo_detail
