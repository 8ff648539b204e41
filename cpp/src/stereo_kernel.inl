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
    const float v = static_cast<float>(b.pairs[p].texture[y * b.pairs[p].texture_step + x]);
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
    // dd > 0: a nearer point wins that target pixel, so this one is occluded in the horizontal
    // view. Binocular, that leaves it without depth; with the vertical pair too it is one of the
    // "seen by two cameras" pixels (Okutomi-Kanade), kept. dd < 0 is a mismatch either way.
    const int dd = lr_d[xr] - best_d[i];
    const bool occluded_ok = b.lr_keep_occluded && b.np > 1;
    if ((!occluded_ok && dd > b.lr_max_diff) || -dd > b.lr_max_diff) out[b.x0 + i] = __builtin_nanf("");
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
  C* icomb = reinterpret_cast<C*>(comb);  // sizeof(C) <= sizeof(float): the same buffer
  // The partial stripe's integer combination: two identity pairs whose doubled single cost fits C
  // below its largest value (kept for "no candidate").
  const bool int_comb = !b.fused && nacc == 2 && !b.pairs[0].idx && !b.pairs[1].idx &&
                        2.0 * (2 * r + 1) * (2 * r + 1) * b.max_ad < static_cast<double>(C(~C(0)));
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
      } else if (int_comb) {
        // Two pairs on the identity axis, one or both partial: the summed cost in C (vector
        // minimum and uniqueness as in the fused case), the other pair's cost doubled where one
        // cannot evaluate a disparity, the largest value where neither can.
        int kend[2];
        for (int a = 0; a < 2; ++a) {
          const KernelPair& p = b.pairs[a];
          kend[a] = p.partial ? std::clamp((p.vertical ? y : x) - r - b.dmin + 1, 0, b.Dc) : b.Dc;
        }
        const int klo = std::min(kend[0], kend[1]), khi = std::max(kend[0], kend[1]);
        const C* __restrict s0 = sad[0];
        const C* __restrict s1 = sad[1];
        const C* __restrict so = kend[0] >= kend[1] ? s0 : s1;
        for (int k = 0; k < klo; ++k) icomb[k] = static_cast<C>(s0[k] + s1[k]);
        for (int k = klo; k < khi; ++k) icomb[k] = static_cast<C>(2 * so[k]);
        for (int k = khi; k < b.Dc; ++k) icomb[k] = static_cast<C>(~C(0));
        best = argmin_first(icomb, b.Dc);
        if (khi < b.Dc && best >= khi - 1) {
          best_c[i] = static_cast<float>(icomb[best]);
          out[x] = __builtin_nanf("");
        } else {
          out[x] = finish(icomb, b.Dc, best, b, best_c[i], umask);
        }
      } else {
        // kend[a]: the common indices [0, kend) where pair a's window is inside its target.
        int kend[2] = {b.Dc, b.Dc};
        for (int a = 0; a < nacc; ++a) {
          const KernelPair& p = b.pairs[a];
          if (!p.partial) continue;
          const int jlast = (p.vertical ? y : x) - r;  // the last own disparity it can evaluate
          if (!p.idx) {
            kend[a] = std::clamp(jlast - b.dmin + 1, 0, b.Dc);
          } else {
            int k = 0;
            while (k < b.Dc && p.jmin + p.idx[k] + 1 <= jlast) ++k;
            kend[a] = k;
          }
        }
        for (int k = 0; k < b.Dc; ++k) comb[k] = 0.f;
        for (int a = 0; a < nacc; ++a) {
          const KernelPair& p = b.pairs[a];
          const C* s = sad[a];
          if (!p.idx) {
            for (int k = 0; k < kend[a]; ++k) comb[k] += static_cast<float>(s[k]);
          } else {
            for (int k = 0; k < kend[a]; ++k)
              comb[k] += (1.f - p.w[k]) * static_cast<float>(s[p.idx[k]]) +
                         p.w[k] * static_cast<float>(s[p.idx[k] + 1]);
          }
        }
        if (nacc == 2 && (kend[0] < b.Dc || kend[1] < b.Dc)) {
          // Where one pair cannot evaluate a disparity, the other's cost twice (the mean of the
          // available pairs x 2), so the summed cost stays comparable across the range; where
          // neither can, no candidate.
          const int klo = std::min(kend[0], kend[1]), khi = std::max(kend[0], kend[1]);
          for (int k = klo; k < khi; ++k) comb[k] *= 2.f;
          for (int k = khi; k < b.Dc; ++k) comb[k] = 3.0e38f;
        }
        best = argmin_scan(comb, b.Dc);
        const int kv = std::max(kend[0], nacc == 2 ? kend[1] : 0);
        if (kv < b.Dc && best >= kv - 1) {
          // The winner on the last evaluable disparity (or none evaluable): a slope towards one the
          // window cannot reach, as a minimum on the range end.
          best_c[i] = comb[best];
          out[x] = __builtin_nanf("");
        } else {
          out[x] = finish(comb, b.Dc, best, b, best_c[i], static_cast<const float*>(nullptr));
        }
      }
      best_d[i] = b.dmin + best;
    }
    if (b.lr_pair >= 0 && b.lr_max_diff >= 0) lr_check(b, y, best_d, best_c, lr_cost, lr_d);
  }
}


#ifdef KERNEL_AVX2
// ---------------------------------------------------------------------------------------------
// AVX2 fast path (the default case: every pair on the identity axis, prefiltered images, window
// costs below 2^15). The scheme of StereoBM, with both pairs fused:
//  - the per-row absolute differences of all pairs (summed, <= 127) go into a ring of the 2r+1
//    window rows, so leaving a row costs one load instead of recomputing its differences, and
//    new - old fits an int8 lane: the column sums take one sign-extended add per 16 disparities;
//  - the horizontal running sum, the winner-take-all (first minimum), the uniqueness test and the
//    sub-pixel fit work on the window costs of one pixel held in NV registers, never stored as a
//    cost volume. Disparities are padded to a multiple of 16; the padded lanes are masked to the
//    largest cost before every minimum.
inline __m256i absdiff_u8(__m256i a, __m256i b) {
  return _mm256_or_si256(_mm256_subs_epu8(a, b), _mm256_subs_epu8(b, a));
}
inline __m128i absdiff_u8(__m128i a, __m128i b) { return _mm_or_si128(_mm_subs_epu8(a, b), _mm_subs_epu8(b, a)); }

inline int hmin_epi16_nonneg(__m256i v) {
  const __m128i m = _mm_min_epu16(_mm256_castsi256_si128(v), _mm256_extracti128_si256(v, 1));
  return _mm_extract_epi16(_mm_minpos_epu16(m), 0);
}

/// AD of row y (all NP pairs summed) into `row` (ring slot, ncols x DV bytes); the column sums get
/// + AD (init) or + (AD - old) where old is the slot's previous content (row y - 2r - 1).
template <int NP, int NV, bool INIT>
void fast_row(uint16_t* __restrict hs, uint8_t* __restrict row, int ncols, int c0, const KernelPair* pp, int W,
              int H, int y) {
  constexpr int DV = 16 * NV;
  const uint8_t* ref0 = pp[0].ref + y * pp[0].ref_step;
  const uint8_t* ref1 = NP > 1 ? pp[1].ref + y * pp[1].ref_step : nullptr;
  for (int i = 0; i < ncols; ++i) {
    const int c = c0 + i;
    const uint8_t* __restrict t0 = target_at(pp[0], c, y, W, H);
    const uint8_t* __restrict t1 = NP > 1 ? target_at(pp[1], c, y, W, H) : nullptr;
    const __m256i a0 = _mm256_set1_epi8(static_cast<char>(ref0[c]));
    const __m256i a1 = NP > 1 ? _mm256_set1_epi8(static_cast<char>(ref1[c])) : _mm256_setzero_si256();
    uint8_t* __restrict rw = row + static_cast<std::ptrdiff_t>(i) * DV;
    uint16_t* __restrict h = hs + static_cast<std::ptrdiff_t>(i) * DV;
    int k = 0;
    for (; k + 32 <= DV; k += 32) {
      __m256i ad = absdiff_u8(a0, _mm256_loadu_si256(reinterpret_cast<const __m256i*>(t0 + k)));
      if constexpr (NP > 1)
        ad = _mm256_add_epi8(ad, absdiff_u8(a1, _mm256_loadu_si256(reinterpret_cast<const __m256i*>(t1 + k))));
      __m256i delta;
      if constexpr (INIT) {
        delta = ad;  // <= 127: the sign extension below is exact
      } else {
        delta = _mm256_sub_epi8(ad, _mm256_loadu_si256(reinterpret_cast<const __m256i*>(rw + k)));
      }
      _mm256_storeu_si256(reinterpret_cast<__m256i*>(rw + k), ad);
      __m256i* hv = reinterpret_cast<__m256i*>(h + k);
      hv[0] = _mm256_add_epi16(hv[0], _mm256_cvtepi8_epi16(_mm256_castsi256_si128(delta)));
      hv[1] = _mm256_add_epi16(hv[1], _mm256_cvtepi8_epi16(_mm256_extracti128_si256(delta, 1)));
    }
    if (k < DV) {  // NV odd: one 16-disparity tail
      __m128i ad = absdiff_u8(_mm256_castsi256_si128(a0), _mm_loadu_si128(reinterpret_cast<const __m128i*>(t0 + k)));
      if constexpr (NP > 1)
        ad = _mm_add_epi8(ad, absdiff_u8(_mm256_castsi256_si128(a1),
                                         _mm_loadu_si128(reinterpret_cast<const __m128i*>(t1 + k))));
      __m128i delta;
      if constexpr (INIT) delta = ad;
      else delta = _mm_sub_epi8(ad, _mm_loadu_si128(reinterpret_cast<const __m128i*>(rw + k)));
      _mm_storeu_si128(reinterpret_cast<__m128i*>(rw + k), ad);
      __m256i* hv = reinterpret_cast<__m256i*>(h + k);
      hv[0] = _mm256_add_epi16(hv[0], _mm256_cvtepi8_epi16(delta));
    }
  }
}

template <int NP, int NV>
void run_band_fast(const KernelBand& b) {
  constexpr int DV = 16 * NV;
  const int r = b.r, win = 2 * r + 1, c0 = b.x0 - r, ncols = b.x1 - b.x0 + 2 * r, n = b.x1 - b.x0, D = b.Dc;
  char* ws = static_cast<char*>(b.workspace);
  auto carve = [&ws](std::size_t bytes) {
    char* p = ws;
    ws += (bytes + 63) & ~std::size_t(63);
    return p;
  };
  uint16_t* hs = reinterpret_cast<uint16_t*>(carve(sizeof(uint16_t) * static_cast<std::size_t>(ncols) * DV));
  uint8_t* ring = reinterpret_cast<uint8_t*>(carve(static_cast<std::size_t>(win) * ncols * DV));
  int* best_d = reinterpret_cast<int*>(carve(sizeof(int) * n));
  float* best_c = reinterpret_cast<float*>(carve(sizeof(float) * n));
  float* lr_cost = reinterpret_cast<float*>(carve(sizeof(float) * b.W));
  int* lr_d = reinterpret_cast<int*>(carve(sizeof(int) * b.W));
  // umask + (DV - best): 0x7fff on best-1..best+1 (excluded from the second best), INT16_MIN elsewhere.
  int16_t* umask = reinterpret_cast<int16_t*>(carve(sizeof(int16_t) * (2 * DV + 32)));
  for (int k = 0; k < 2 * DV + 32; ++k) umask[k] = (k >= DV - 1 && k <= DV + 1) ? int16_t(0x7fff) : int16_t(-32768);
  alignas(32) int16_t padm[16];
  for (int l = 0; l < 16; ++l) padm[l] = (16 * (NV - 1) + l >= D) ? int16_t(0x7fff) : int16_t(-32768);
  const __m256i pad = _mm256_load_si256(reinterpret_cast<const __m256i*>(padm));
  const __m256i iota = _mm256_setr_epi16(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
  const __m256i sixteen = _mm256_set1_epi16(16), ones = _mm256_set1_epi16(-1);
  auto slot = [&](int yy) { return ring + static_cast<std::ptrdiff_t>(((yy % win) + win) % win) * ncols * DV; };

  for (std::ptrdiff_t k = 0; k < static_cast<std::ptrdiff_t>(ncols) * DV; ++k) hs[k] = 0;
  for (int yy = b.y0 - r; yy <= b.y0 + r; ++yy) fast_row<NP, NV, true>(hs, slot(yy), ncols, c0, b.pairs, b.W, b.H, yy);

  alignas(32) int16_t sbuf[DV];
  for (int y = b.y0; y < b.y1; ++y) {
    if (y > b.y0) fast_row<NP, NV, false>(hs, slot(y + r), ncols, c0, b.pairs, b.W, b.H, y + r);
    float* out = b.out + y * b.out_step;
    __m256i s[NV];
    for (int v = 0; v < NV; ++v) s[v] = _mm256_setzero_si256();
    for (int j = 0; j < win; ++j)
      for (int v = 0; v < NV; ++v)
        s[v] = _mm256_add_epi16(s[v], _mm256_load_si256(reinterpret_cast<const __m256i*>(hs + j * DV + 16 * v)));
    for (int i = 0; i < n; ++i) {
      const int x = b.x0 + i;
      if (i > 0) {
        const uint16_t* add = hs + static_cast<std::ptrdiff_t>(i + 2 * r) * DV;
        const uint16_t* sub = hs + static_cast<std::ptrdiff_t>(i - 1) * DV;
        for (int v = 0; v < NV; ++v)
          s[v] = _mm256_sub_epi16(_mm256_add_epi16(s[v], _mm256_load_si256(reinterpret_cast<const __m256i*>(add + 16 * v))),
                                  _mm256_load_si256(reinterpret_cast<const __m256i*>(sub + 16 * v)));
      }
      best_d[i] = 0;
      best_c[i] = 0.f;
      if (!textured(b, x, y)) {
        out[x] = __builtin_nanf("");
        continue;
      }
      // First minimum: per lane (strict <, so the earliest disparity of a lane wins), then the
      // smallest index among the lanes holding the global minimum.
      __m256i e[NV];
      for (int v = 0; v < NV; ++v) e[v] = s[v];
      e[NV - 1] = _mm256_max_epi16(e[NV - 1], pad);
      __m256i mn = e[0], bid = iota, idx = iota;
      for (int v = 1; v < NV; ++v) {
        idx = _mm256_add_epi16(idx, sixteen);
        const __m256i lt = _mm256_cmpgt_epi16(mn, e[v]);
        mn = _mm256_min_epi16(mn, e[v]);
        bid = _mm256_blendv_epi8(bid, idx, lt);
      }
      const int m = hmin_epi16_nonneg(mn);
      const __m256i cand = _mm256_or_si256(bid, _mm256_andnot_si256(_mm256_cmpeq_epi16(mn, _mm256_set1_epi16(static_cast<short>(m))), ones));
      const int best = hmin_epi16_nonneg(_mm256_and_si256(cand, _mm256_set1_epi16(0x7fff)));
      best_c[i] = static_cast<float>(m);
      best_d[i] = b.dmin + best;
      if (best == 0 || best == D - 1) {
        out[x] = __builtin_nanf("");
        continue;
      }
      if (b.uniqueness > 0) {
        const int16_t* um = umask + (DV - best);
        __m256i sec = _mm256_max_epi16(e[0], _mm256_loadu_si256(reinterpret_cast<const __m256i*>(um)));
        for (int v = 1; v < NV; ++v)
          sec = _mm256_min_epi16(sec, _mm256_max_epi16(e[v], _mm256_loadu_si256(reinterpret_cast<const __m256i*>(um + 16 * v))));
        const int second = hmin_epi16_nonneg(sec);
        if (static_cast<float>(second) * 100.f <= static_cast<float>(m) * static_cast<float>(100 + b.uniqueness)) {
          out[x] = __builtin_nanf("");
          continue;
        }
      }
      float delta = 0.f;
      if (b.subpixel != 0) {
        for (int v = 0; v < NV; ++v) _mm256_store_si256(reinterpret_cast<__m256i*>(sbuf + 16 * v), s[v]);
        const float cm = static_cast<float>(static_cast<uint16_t>(sbuf[best - 1])), c0f = static_cast<float>(m),
                    cp = static_cast<float>(static_cast<uint16_t>(sbuf[best + 1]));
        if (b.subpixel == 1) {
          const float den = 2.f * ((cm > cp ? cm : cp) - c0f);
          if (den > 0.f) delta = (cm - cp) / den;
        } else {
          const float den = 2.f * (cm - 2.f * c0f + cp);
          if (den > 0.f) delta = (cm - cp) / den;
        }
      }
      out[x] = static_cast<float>(b.dmin + best) + delta;
    }
    if (b.lr_pair >= 0 && b.lr_max_diff >= 0) lr_check(b, y, best_d, best_c, lr_cost, lr_d);
  }
}

/// The partial stripes (KernelPair::partial) on AVX2: two pairs on the identity axis, one or both
/// partial, so not fused. Each pair's differences go into its own ring and column sums
/// (fast_row<1>), and per pixel the costs are combined in registers as the generic kernel's integer
/// combination does: both pairs summed for the disparities both can evaluate, twice the other
/// pair's cost where only one can, the largest cost where neither can (which also masks the
/// padded lanes). Winner, range-end rule, uniqueness and sub-pixel fit as in run_band_fast on the
/// combined cost: the output is bit-identical to the generic kernel (run_fast checks that the
/// largest cost 0x7fff, here the "no candidate" value, cannot change a uniqueness decision).
template <int NV>
void run_band_fast_partial(const KernelBand& b) {
  constexpr int DV = 16 * NV;
  const int r = b.r, win = 2 * r + 1, c0 = b.x0 - r, ncols = b.x1 - b.x0 + 2 * r, n = b.x1 - b.x0, D = b.Dc;
  char* ws = static_cast<char*>(b.workspace);
  auto carve = [&ws](std::size_t bytes) {
    char* p = ws;
    ws += (bytes + 63) & ~std::size_t(63);
    return p;
  };
  uint16_t* hs[2];
  uint8_t* ring[2];
  for (int a = 0; a < 2; ++a) {
    hs[a] = reinterpret_cast<uint16_t*>(carve(sizeof(uint16_t) * static_cast<std::size_t>(ncols) * DV));
    ring[a] = reinterpret_cast<uint8_t*>(carve(static_cast<std::size_t>(win) * ncols * DV));
  }
  int* best_d = reinterpret_cast<int*>(carve(sizeof(int) * n));
  float* best_c = reinterpret_cast<float*>(carve(sizeof(float) * n));
  float* lr_cost = reinterpret_cast<float*>(carve(sizeof(float) * b.W));
  int* lr_d = reinterpret_cast<int*>(carve(sizeof(int) * b.W));
  int16_t* umask = reinterpret_cast<int16_t*>(carve(sizeof(int16_t) * (2 * DV + 32)));
  for (int k = 0; k < 2 * DV + 32; ++k) umask[k] = (k >= DV - 1 && k <= DV + 1) ? int16_t(0x7fff) : int16_t(-32768);
  const __m256i iota = _mm256_setr_epi16(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
  const __m256i sixteen = _mm256_set1_epi16(16), ones = _mm256_set1_epi16(-1), none = _mm256_set1_epi16(0x7fff);
  auto slot = [&](int a, int yy) {
    return ring[a] + static_cast<std::ptrdiff_t>(((yy % win) + win) % win) * ncols * DV;
  };
  // kend(a): the common indices [0, kend) pair a can evaluate at centre (x, y) (the generic rule).
  auto kend = [&](int a, int x, int y) {
    const KernelPair& p = b.pairs[a];
    if (!p.partial) return D;
    const int k = (p.vertical ? y : x) - r - b.dmin + 1;
    return k < 0 ? 0 : k > D ? D : k;
  };

  for (int a = 0; a < 2; ++a) {
    for (std::ptrdiff_t k = 0; k < static_cast<std::ptrdiff_t>(ncols) * DV; ++k) hs[a][k] = 0;
    for (int yy = b.y0 - r; yy <= b.y0 + r; ++yy)
      fast_row<1, NV, true>(hs[a], slot(a, yy), ncols, c0, &b.pairs[a], b.W, b.H, yy);
  }

  alignas(32) int16_t sbuf[DV];
  for (int y = b.y0; y < b.y1; ++y) {
    if (y > b.y0)
      for (int a = 0; a < 2; ++a) fast_row<1, NV, false>(hs[a], slot(a, y + r), ncols, c0, &b.pairs[a], b.W, b.H, y + r);
    float* out = b.out + y * b.out_step;
    __m256i s0[NV], s1[NV];
    for (int v = 0; v < NV; ++v) s0[v] = s1[v] = _mm256_setzero_si256();
    for (int j = 0; j < win; ++j)
      for (int v = 0; v < NV; ++v) {
        s0[v] = _mm256_add_epi16(s0[v], _mm256_load_si256(reinterpret_cast<const __m256i*>(hs[0] + j * DV + 16 * v)));
        s1[v] = _mm256_add_epi16(s1[v], _mm256_load_si256(reinterpret_cast<const __m256i*>(hs[1] + j * DV + 16 * v)));
      }
    for (int i = 0; i < n; ++i) {
      const int x = b.x0 + i;
      if (i > 0) {
        const std::ptrdiff_t ia = static_cast<std::ptrdiff_t>(i + 2 * r) * DV, is = static_cast<std::ptrdiff_t>(i - 1) * DV;
        for (int v = 0; v < NV; ++v) {
          s0[v] = _mm256_sub_epi16(_mm256_add_epi16(s0[v], _mm256_load_si256(reinterpret_cast<const __m256i*>(hs[0] + ia + 16 * v))),
                                   _mm256_load_si256(reinterpret_cast<const __m256i*>(hs[0] + is + 16 * v)));
          s1[v] = _mm256_sub_epi16(_mm256_add_epi16(s1[v], _mm256_load_si256(reinterpret_cast<const __m256i*>(hs[1] + ia + 16 * v))),
                                   _mm256_load_si256(reinterpret_cast<const __m256i*>(hs[1] + is + 16 * v)));
        }
      }
      best_d[i] = 0;
      best_c[i] = 0.f;
      if (!textured(b, x, y)) {
        out[x] = __builtin_nanf("");
        continue;
      }
      const int k0 = kend(0, x, y), k1 = kend(1, x, y);
      const int klo = k0 < k1 ? k0 : k1, khi = k0 < k1 ? k1 : k0;
      const __m256i vlo = _mm256_set1_epi16(static_cast<short>(klo)), vhi = _mm256_set1_epi16(static_cast<short>(khi));
      const __m256i pick0 = _mm256_set1_epi16(k0 >= k1 ? -1 : 0);  // the pair evaluating more: 0 or 1
      __m256i e[NV];
      __m256i idx = iota;
      for (int v = 0; v < NV; ++v) {
        if (v > 0) idx = _mm256_add_epi16(idx, sixteen);
        const __m256i both = _mm256_add_epi16(s0[v], s1[v]);
        const __m256i so = _mm256_blendv_epi8(s1[v], s0[v], pick0);
        const __m256i twice = _mm256_add_epi16(so, so);
        e[v] = _mm256_blendv_epi8(none, twice, _mm256_cmpgt_epi16(vhi, idx));
        e[v] = _mm256_blendv_epi8(e[v], both, _mm256_cmpgt_epi16(vlo, idx));
      }
      __m256i mn = e[0], bid = iota;
      idx = iota;
      for (int v = 1; v < NV; ++v) {
        idx = _mm256_add_epi16(idx, sixteen);
        const __m256i lt = _mm256_cmpgt_epi16(mn, e[v]);
        mn = _mm256_min_epi16(mn, e[v]);
        bid = _mm256_blendv_epi8(bid, idx, lt);
      }
      const int m = hmin_epi16_nonneg(mn);
      const __m256i cand = _mm256_or_si256(bid, _mm256_andnot_si256(_mm256_cmpeq_epi16(mn, _mm256_set1_epi16(static_cast<short>(m))), ones));
      const int best = hmin_epi16_nonneg(_mm256_and_si256(cand, _mm256_set1_epi16(0x7fff)));
      best_c[i] = static_cast<float>(m);
      best_d[i] = b.dmin + best;
      // The range end, or the last disparity some pair can evaluate (a slope towards one the
      // window cannot reach; also no candidate at all, khi = 0).
      if (best == 0 || best == D - 1 || (khi < D && best >= khi - 1)) {
        out[x] = __builtin_nanf("");
        continue;
      }
      if (b.uniqueness > 0) {
        const int16_t* um = umask + (DV - best);
        __m256i sec = _mm256_max_epi16(e[0], _mm256_loadu_si256(reinterpret_cast<const __m256i*>(um)));
        for (int v = 1; v < NV; ++v)
          sec = _mm256_min_epi16(sec, _mm256_max_epi16(e[v], _mm256_loadu_si256(reinterpret_cast<const __m256i*>(um + 16 * v))));
        const int second = hmin_epi16_nonneg(sec);
        if (static_cast<float>(second) * 100.f <= static_cast<float>(m) * static_cast<float>(100 + b.uniqueness)) {
          out[x] = __builtin_nanf("");
          continue;
        }
      }
      float delta = 0.f;
      if (b.subpixel != 0) {
        for (int v = 0; v < NV; ++v) _mm256_store_si256(reinterpret_cast<__m256i*>(sbuf + 16 * v), e[v]);
        const float cm = static_cast<float>(sbuf[best - 1]), c0f = static_cast<float>(m),
                    cp = static_cast<float>(sbuf[best + 1]);
        if (b.subpixel == 1) {
          const float den = 2.f * ((cm > cp ? cm : cp) - c0f);
          if (den > 0.f) delta = (cm - cp) / den;
        } else {
          const float den = 2.f * (cm - 2.f * c0f + cp);
          if (den > 0.f) delta = (cm - cp) / den;
        }
      }
      out[x] = static_cast<float>(b.dmin + best) + delta;
    }
    if (b.lr_pair >= 0 && b.lr_max_diff >= 0) lr_check(b, y, best_d, best_c, lr_cost, lr_d);
  }
}

template <int NP>
bool run_fast_nv(const KernelBand& b) {
  switch ((b.Dc + 15) / 16) {
    case 1: run_band_fast<NP, 1>(b); return true;
    case 2: run_band_fast<NP, 2>(b); return true;
    case 3: run_band_fast<NP, 3>(b); return true;
    case 4: run_band_fast<NP, 4>(b); return true;
    case 5: run_band_fast<NP, 5>(b); return true;
    case 6: run_band_fast<NP, 6>(b); return true;
    case 7: run_band_fast<NP, 7>(b); return true;
    case 8: run_band_fast<NP, 8>(b); return true;
    default: return false;
  }
}

bool run_fast_partial(const KernelBand& b) {
  switch ((b.Dc + 15) / 16) {
    case 1: run_band_fast_partial<1>(b); return true;
    case 2: run_band_fast_partial<2>(b); return true;
    case 3: run_band_fast_partial<3>(b); return true;
    case 4: run_band_fast_partial<4>(b); return true;
    case 5: run_band_fast_partial<5>(b); return true;
    case 6: run_band_fast_partial<6>(b); return true;
    case 7: run_band_fast_partial<7>(b); return true;
    case 8: run_band_fast_partial<8>(b); return true;
    default: return false;
  }
}

/// The fast path when it applies (see above); false = use the generic kernel.
bool run_fast(const KernelBand& b) {
  const long long win = 2LL * b.r + 1;
  if (!b.fused) {
    // The partial stripes: two identity pairs, one or both partial (else the band would be fused).
    if (b.np != 2 || b.pairs[0].idx || b.pairs[1].idx || !(b.pairs[0].partial || b.pairs[1].partial)) return false;
    if (b.Dc < 3 || b.max_ad > 127) return false;
    const long long top = win * win * 2 * b.max_ad;  // the largest combined cost (both summed, or one doubled)
    if (top > 32767) return false;
    // Where no disparity outside best +- 1 can be evaluated, the second best is "no candidate":
    // 0x7fff here, the cost type's largest value in the generic kernel. Neither may reject a cost.
    if (b.uniqueness > 0 && 32767.0 * 100.0 <= static_cast<double>(top) * (100 + b.uniqueness)) return false;
    return run_fast_partial(b);
  }
  if (b.np < 1 || b.np > 2 || b.Dc < 3) return false;
  if (static_cast<long long>(b.np) * b.max_ad > 127) return false;
  if (win * win * b.np * b.max_ad > 32767) return false;
  return b.np == 1 ? run_fast_nv<1>(b) : run_fast_nv<2>(b);
}
#endif
}  // namespace

void KERNEL_ENTRY(const KernelBand& band) {
#ifdef KERNEL_AVX2
  if (!band.wide && run_fast(band)) return;
#endif
  if (band.wide) run_band_t<uint32_t>(band);
  else run_band_t<uint16_t>(band);
}
