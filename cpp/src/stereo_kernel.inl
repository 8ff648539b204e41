// SAD band kernel, included by stereo_kernel_baseline.cpp and stereo_kernel_avx2.cpp (one build
// per instruction set; see stereo_kernel.hpp for why it uses plain pointers only).
//
// Aggregation is the classic running-sum scheme (paper 4.1 SAD 15 x 15 without a per-pixel window
// loop): per column and disparity a vertical sum over the window rows, updated by adding the new row
// and removing the old one; per row a horizontal running sum over those column sums. Disparities are
// the innermost, contiguous axis, so every update is a straight vector loop. Okutomi & Kanade (1993,
// Section 3) sum the pairs' costs on the inverse-depth axis before the minimum: with equal scales
// (the paper's L-shaped rig, both baselines 100 mm) the per-pixel absolute differences of both pairs
// are added before aggregation ("fused"); otherwise each pair aggregates on its own integer axis
// and is resampled linearly onto the common axis before the sum.
//
// Needs: KERNEL_ENTRY defined to the entry function's name, stereo_kernel.hpp included.

namespace {

using excavision::stereo_detail::KernelBand;
using excavision::stereo_detail::KernelPair;

inline const uint8_t* target_at(const KernelPair& p, int c, int y, int W, int H) {
  return p.vertical ? p.tgt + static_cast<std::ptrdiff_t>(c) * p.tgt_step + (H - 1 - y + p.jmin)
                    : p.tgt + static_cast<std::ptrdiff_t>(y) * p.tgt_step + (W - 1 - c + p.jmin);
}

inline uint8_t absdiff(uint8_t a, uint8_t b) {
  return a > b ? static_cast<uint8_t>(a - b) : static_cast<uint8_t>(b - a);
}

/// Column sums += AD(row ya) [- AD(row yb)] for NP pairs sharing one disparity axis of length D.
template <class C, int NP, bool SUB>
void update_columns(C* __restrict hs, int ncols, int c0, int D, const KernelPair* pp, int W, int H, int ya,
                    int yb) {
  for (int i = 0; i < ncols; ++i) {
    const int c = c0 + i;
    C* __restrict h = hs + static_cast<std::ptrdiff_t>(i) * D;
    const uint8_t a0 = pp[0].ref[ya * pp[0].ref_step + c];
    const uint8_t* __restrict ta0 = target_at(pp[0], c, ya, W, H);
    if constexpr (NP == 1 && !SUB) {
      for (int k = 0; k < D; ++k) h[k] = static_cast<C>(h[k] + absdiff(a0, ta0[k]));
    } else if constexpr (NP == 1) {
      const uint8_t b0 = pp[0].ref[yb * pp[0].ref_step + c];
      const uint8_t* __restrict tb0 = target_at(pp[0], c, yb, W, H);
      for (int k = 0; k < D; ++k) h[k] = static_cast<C>(h[k] + absdiff(a0, ta0[k]) - absdiff(b0, tb0[k]));
    } else {
      const uint8_t a1 = pp[1].ref[ya * pp[1].ref_step + c];
      const uint8_t* __restrict ta1 = target_at(pp[1], c, ya, W, H);
      if constexpr (!SUB) {
        for (int k = 0; k < D; ++k)
          h[k] = static_cast<C>(h[k] + absdiff(a0, ta0[k]) + absdiff(a1, ta1[k]));
      } else {
        const uint8_t b0 = pp[0].ref[yb * pp[0].ref_step + c];
        const uint8_t* __restrict tb0 = target_at(pp[0], c, yb, W, H);
        const uint8_t b1 = pp[1].ref[yb * pp[1].ref_step + c];
        const uint8_t* __restrict tb1 = target_at(pp[1], c, yb, W, H);
        for (int k = 0; k < D; ++k)
          h[k] = static_cast<C>(h[k] + absdiff(a0, ta0[k]) + absdiff(a1, ta1[k]) - absdiff(b0, tb0[k]) -
                                absdiff(b1, tb1[k]));
      }
    }
  }
}

template <class C, int NP>
void update_rows(C* hs, int ncols, int c0, int D, const KernelPair* pp, int W, int H, int y, int y_first, int r) {
  if (y == y_first) {
    for (std::ptrdiff_t i = 0; i < static_cast<std::ptrdiff_t>(ncols) * D; ++i) hs[i] = 0;
    for (int yy = y - r; yy <= y + r; ++yy) update_columns<C, NP, false>(hs, ncols, c0, D, pp, W, H, yy, 0);
  } else {
    update_columns<C, NP, true>(hs, ncols, c0, D, pp, W, H, y + r, y - r - 1);
  }
}

/// sad = sum of the 2r+1 column sums starting at column i (initial) or slide by one column.
template <class C>
void horizontal(C* __restrict sad, const C* __restrict hs, int D, int i, int r, bool first) {
  if (first) {
    for (int k = 0; k < D; ++k) sad[k] = 0;
    for (int j = i; j <= i + 2 * r; ++j) {
      const C* __restrict h = hs + static_cast<std::ptrdiff_t>(j) * D;
      for (int k = 0; k < D; ++k) sad[k] = static_cast<C>(sad[k] + h[k]);
    }
  } else {
    const C* __restrict add = hs + static_cast<std::ptrdiff_t>(i + 2 * r) * D;
    const C* __restrict sub = hs + static_cast<std::ptrdiff_t>(i - 1) * D;
    for (int k = 0; k < D; ++k) sad[k] = static_cast<C>(sad[k] + add[k] - sub[k]);
  }
}

template <class C>
C min_of(const C* __restrict c, int D) {
#ifdef KERNEL_AVX2
  if constexpr (sizeof(C) == 2) {
    __m256i mn = _mm256_set1_epi16(-1);
    int k = 0;
    for (; k + 16 <= D; k += 16)
      mn = _mm256_min_epu16(mn, _mm256_loadu_si256(reinterpret_cast<const __m256i*>(c + k)));
    __m128i m = _mm_min_epu16(_mm256_castsi256_si128(mn), _mm256_extracti128_si256(mn, 1));
    C r = static_cast<C>(_mm_extract_epi16(_mm_minpos_epu16(m), 0));
    for (; k < D; ++k) r = c[k] < r ? c[k] : r;
    return r;
  }
#endif
  C r = c[0];
  for (int k = 1; k < D; ++k) r = c[k] < r ? c[k] : r;
  return r;
}

/// Winner-take-all: the first disparity with the minimum cost (vector minimum, then a vector search).
template <class C>
int argmin_first(const C* __restrict c, int D) {
  const C m = min_of(c, D);
#ifdef KERNEL_AVX2
  if constexpr (sizeof(C) == 2) {
    const __m256i mv = _mm256_set1_epi16(static_cast<short>(m));
    int k = 0;
    for (; k + 16 <= D; k += 16) {
      const unsigned mask = static_cast<unsigned>(_mm256_movemask_epi8(
          _mm256_cmpeq_epi16(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(c + k)), mv)));
      if (mask) return k + __builtin_ctz(mask) / 2;
    }
    for (; k < D; ++k)
      if (c[k] == m) return k;
    return 0;
  }
#endif
  for (int k = 0; k < D; ++k)
    if (c[k] == m) return k;
  return 0;
}

inline int argmin_scan(const float* c, int D) {
  int best = 0;
  for (int k = 1; k < D; ++k)
    if (c[k] < c[best]) best = k;
  return best;
}

/// Uniqueness, sub-pixel (paper 4.2 range by triangulation; equiangular fit, which does not
/// pixel-lock on SAD's V-shaped cost the way a parabola does) -> disparity, or NaN.
template <class T>
float finish(const T* c, int D, int best, const KernelBand& b, float& minc, const T* umask) {
  const T m = c[best];
  minc = static_cast<float>(m);
  // A minimum on the first or last disparity may be a slope towards one outside the range.
  if (best == 0 || best == D - 1) return __builtin_nanf("");
  if (b.uniqueness > 0) {
    // One masked pass (no short ranges with scalar tails): the best outside best +- 1.
    T second;
    if constexpr (std::is_floating_point<T>::value) {
      second = static_cast<T>(3.0e38f);
      for (int k = 0; k < D; ++k)
        if ((k < best - 1 || k > best + 1) && c[k] < second) second = c[k];
    } else {
      // best-1..best+1 OR-ed to the maximum through a sliding mask window, so the minimum stays
      // one straight vector loop (no compares, no stores into the cost vector).
      const T* __restrict mask = umask + (D - best);
      second = static_cast<T>(~T(0));
      int k = 0;
#ifdef KERNEL_AVX2
      if constexpr (sizeof(T) == 2) {
        __m256i mn = _mm256_set1_epi16(-1);
        for (; k + 16 <= D; k += 16)
          mn = _mm256_min_epu16(mn, _mm256_or_si256(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(c + k)),
                                                    _mm256_loadu_si256(reinterpret_cast<const __m256i*>(mask + k))));
        const __m128i m8 = _mm_min_epu16(_mm256_castsi256_si128(mn), _mm256_extracti128_si256(mn, 1));
        second = static_cast<T>(_mm_extract_epi16(_mm_minpos_epu16(m8), 0));
      }
#endif
      for (; k < D; ++k) {
        const T v = static_cast<T>(c[k] | mask[k]);
        second = v < second ? v : second;
      }
    }
    // StereoBM's rule: rejected when a disparity outside best +- 1 costs at most (1 + ratio/100) x best.
    if (static_cast<float>(second) * 100.f <= static_cast<float>(m) * static_cast<float>(100 + b.uniqueness))
      return __builtin_nanf("");
  }
  float delta = 0.f;
  if (b.subpixel != 0 && best > 0 && best < D - 1) {
    const float cm = static_cast<float>(c[best - 1]), c0 = static_cast<float>(m), cp = static_cast<float>(c[best + 1]);
    if (b.subpixel == 1) {
      const float den = 2.f * ((cm > cp ? cm : cp) - c0);
      if (den > 0.f) delta = (cm - cp) / den;
    } else {
      const float den = 2.f * (cm - 2.f * c0 + cp);
      if (den > 0.f) delta = (cm - cp) / den;
    }
  }
  return static_cast<float>(b.dmin + best) + delta;
}

inline bool textured(const KernelBand& b, int x, int y) {
  float t = 0.f;
  for (int p = 0; p < b.np; ++p) {
    const float v = b.pairs[p].texture[y * b.pairs[p].texture_step + x];
    t = v > t ? v : t;
  }
  return t >= b.texture_threshold;
}

/// Reference-back check along the horizontal pair (as OpenCV SGBM's disp12MaxDiff): of all reference
/// pixels landing on one target pixel, the cheapest defines that target pixel's disparity; the
/// others are occluded or mismatched.
void lr_check(const KernelBand& b, int y, const int* best_d, const float* cost, float* lr_cost, int* lr_d) {
  const int n = b.x1 - b.x0;
  const double s = b.pairs[b.lr_pair].scale;
  for (int x = 0; x < b.W; ++x) {
    lr_cost[x] = 3.0e38f;
    lr_d[x] = -(1 << 30);
  }
  float* out = b.out + y * b.out_step;
  for (int i = 0; i < n; ++i) {
    if (!(out[b.x0 + i] == out[b.x0 + i])) continue;
    const int xr = b.x0 + i - (s == 1.0 ? best_d[i] : static_cast<int>(s * best_d[i] + 0.5));
    if (xr >= 0 && xr < b.W && cost[i] < lr_cost[xr]) {
      lr_cost[xr] = cost[i];
      lr_d[xr] = best_d[i];
    }
  }
  for (int i = 0; i < n; ++i) {
    if (!(out[b.x0 + i] == out[b.x0 + i])) continue;
    const int xr = b.x0 + i - (s == 1.0 ? best_d[i] : static_cast<int>(s * best_d[i] + 0.5));
    if (xr < 0 || xr >= b.W) continue;
    const int dd = lr_d[xr] - best_d[i];
    if (dd > b.lr_max_diff || -dd > b.lr_max_diff) out[b.x0 + i] = __builtin_nanf("");
  }
}

template <class C>
void run_band_t(const KernelBand& b) {
  const int r = b.r, c0 = b.x0 - r, ncols = b.x1 - b.x0 + 2 * r, n = b.x1 - b.x0;
  char* ws = static_cast<char*>(b.workspace);
  auto carve = [&ws](std::size_t bytes) {
    char* p = ws;
    ws += (bytes + 63) & ~std::size_t(63);
    return p;
  };
  const int nacc = b.fused ? 1 : b.np;
  C* hs[2];
  C* sad[2];
  for (int a = 0; a < nacc; ++a) {
    const int D = b.fused ? b.Dc : b.pairs[a].D;
    hs[a] = reinterpret_cast<C*>(carve(sizeof(C) * static_cast<std::size_t>(ncols) * D));
    sad[a] = reinterpret_cast<C*>(carve(sizeof(C) * D));
  }
  float* comb = reinterpret_cast<float*>(carve(sizeof(float) * b.Dc));
  int* best_d = reinterpret_cast<int*>(carve(sizeof(int) * n));
  float* best_c = reinterpret_cast<float*>(carve(sizeof(float) * n));
  float* lr_cost = reinterpret_cast<float*>(carve(sizeof(float) * b.W));
  int* lr_d = reinterpret_cast<int*>(carve(sizeof(int) * b.W));
  C* umask = reinterpret_cast<C*>(carve(sizeof(C) * (2 * b.Dc + 32)));
  for (int k = 0; k < 2 * b.Dc + 32; ++k) umask[k] = (k >= b.Dc - 1 && k <= b.Dc + 1) ? static_cast<C>(~C(0)) : C(0);

  for (int y = b.y0; y < b.y1; ++y) {
    if (b.fused) {
      if (b.np == 1) update_rows<C, 1>(hs[0], ncols, c0, b.Dc, b.pairs, b.W, b.H, y, b.y0, r);
      else update_rows<C, 2>(hs[0], ncols, c0, b.Dc, b.pairs, b.W, b.H, y, b.y0, r);
    } else {
      for (int a = 0; a < nacc; ++a)
        update_rows<C, 1>(hs[a], ncols, c0, b.pairs[a].D, &b.pairs[a], b.W, b.H, y, b.y0, r);
    }
    float* out = b.out + y * b.out_step;
    for (int i = 0; i < n; ++i) {
      const int x = b.x0 + i;
      for (int a = 0; a < nacc; ++a) horizontal(sad[a], hs[a], b.fused ? b.Dc : b.pairs[a].D, i, r, i == 0);
      best_d[i] = 0;
      best_c[i] = 0.f;
      if (!textured(b, x, y)) {
        out[x] = __builtin_nanf("");
        continue;
      }
      int best;
      if (b.fused) {
        best = argmin_first(sad[0], b.Dc);
        out[x] = finish(sad[0], b.Dc, best, b, best_c[i], umask);
      } else {
        for (int k = 0; k < b.Dc; ++k) comb[k] = 0.f;
        for (int a = 0; a < nacc; ++a) {
          const KernelPair& p = b.pairs[a];
          const C* s = sad[a];
          if (!p.idx) {
            for (int k = 0; k < b.Dc; ++k) comb[k] += static_cast<float>(s[k]);
          } else {
            for (int k = 0; k < b.Dc; ++k)
              comb[k] += (1.f - p.w[k]) * static_cast<float>(s[p.idx[k]]) +
                         p.w[k] * static_cast<float>(s[p.idx[k] + 1]);
          }
        }
        best = argmin_scan(comb, b.Dc);
        out[x] = finish(comb, b.Dc, best, b, best_c[i], static_cast<const float*>(nullptr));
      }
      best_d[i] = b.dmin + best;
    }
    if (b.lr_pair >= 0 && b.lr_max_diff >= 0) lr_check(b, y, best_d, best_c, lr_cost, lr_d);
  }
}

}  // namespace

void KERNEL_ENTRY(const KernelBand& band) {
  if (band.wide) run_band_t<uint32_t>(band);
  else run_band_t<uint16_t>(band);
}
