// Fused warp + composite of a multiplane image into a target view, on the CPU.
//
// The same computation as ``render_target``'s separable path in mpi.py (one batched grid_sample
// with bilinear, border-padded, align_corners=False sampling, then front-to-back compositing in
// log space), done for a tile of vectors of target pixels at a time, plane by plane, so the warped
// planes are never stored whole. For training, the forward pass keeps each sample's colour and the
// transmittance behind it (4 values per sample, written past the caches: the same amount as the
// warped planes); the backward pass reads them back a vector of target pixels at a time (or, where
// the geometry's gradients are wanted, samples the planes again for a tile of vectors, since those
// need the taps' differences), runs the compositing gradient back to front, keeping per sample only
// its weight and the gradient of its σ (the RGB gradients are the weight times the pixel's), and
// then scatters the sample gradients into the planes one plane per task (no two tasks write the
// same plane, so no atomics). The gradients of the grid and of the per-ray and per-plane factors
// (the geometry) are computed only on request.
//
// Pixels are processed in SIMD vectors (GCC/Clang vector extensions) of the target's register
// width: 64 bytes (16 floats or 8 doubles) with AVX-512, 32 bytes otherwise (wider vectors than the
// registers spill). Where the compiler targets AVX-512, the bilinear taps of a float vector usually
// lie in one 32-pixel window of two or three rows (neighbouring target pixels sample neighbouring
// source pixels): they are read with two loads per row and picked with permutes; otherwise each
// pair of horizontal neighbours is one element of a 64-bit gather. AVX2 does the same for 8 lanes
// in a 16-pixel window. Without either, the taps are lane loops. Which of these reads a vector's
// taps is decided once per vector and plane for its 4 channels (Path, Taps::on_path).
//
// The forward pass also reads planes stored pixel-major, (B, D, H, W, 4) RGBσ per pixel
// (``forward_pixel_major``, for an MPI rendered into many views): both horizontal neighbours of a tap
// are then 8 consecutive values, one load per lane and row, and 8 lanes are transposed into channels.
// It is vectorised for AVX2 without AVX-512 (where it renders faster than the planar window; the
// figures are in docs/benchmarks.md) and a lane loop elsewhere (``pixel_major_vectorised``).
//
// Shapes (B batch, D planes, HW target = source pixels, all contiguous):
//   planes rgb (B, D, 3, H, W) and sigma (B, D, 1, H, W); u, v (B, HW, 2): grid_sample
//   coordinates u + d v of plane disparity d; disparity, numer (B, D); gaps (B, D):
//   |numer[i+1] - numer[i]| (the last entry is unused, the farthest plane's delta is last_delta);
//   scale, denom (B, HW).
// Per sample: tau_i = sigma_i * gaps_i * scale_p (i < D-1), sigma_{D-1} * last_delta;
//   T_i = exp(max(-sum_{j<i} tau_j, log_t_min)); w_i = T_i - T_{i+1};
//   rgb = sum w_i c_i, opacity = 1 - T_D, depth = (sum w_i numer_i) / denom / max(opacity, eps).
// The forward pass also counts the planes whose sample lies inside the source image (pixel
// coordinates in (-1, W) x (-1, H)): every plane is in front of the target camera where this kernel
// applies, so that is the count of valid planes (``count_valid_planes`` in mpi.py).
#include <ATen/ATen.h>
#include <ATen/Parallel.h>
#include <torch/library.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <optional>
#include <tuple>
#include <type_traits>
#include <utility>
#include <vector>

#include "simd.h"
#if defined(__AVX2__)  // also defined where AVX-512 is
#include <immintrin.h>
#endif

namespace {

using mononerf::Simd;  // a vector of pixels: L lanes of scalar_t (V) and of int32 pixel offsets (I)

template <typename V>
inline V splat(typename std::remove_reference<decltype(V{}[0])>::type x) {
  return V{} + x;
}

// exp(x) for log_t_min ≤ x ≤ 0: float through simd.h (within 2 ulp of std::exp), so it
// vectorises; double through std::exp per lane.
inline Simd<float>::V exp_nonpositive(Simd<float>::V x) { return mononerf::exp(x); }
inline Simd<double>::V exp_nonpositive(Simd<double>::V x) {
  for (int l = 0; l < Simd<double>::L; ++l) x[l] = std::exp(x[l]);
  return x;
}

// (base[index], base[index + 1]) per lane: both horizontal neighbours of a tap. With AVX-512 or
// AVX2, one 64-bit gather per 8 or 4 lanes fetches each pair (half the gathered elements of two
// 32-bit gathers); elsewhere a lane loop.
inline void gather_pair(const float* base, Simd<float>::I index, Simd<float>::V& first, Simd<float>::V& second) {
#if defined(__AVX512F__)
  __m512i i;
  std::memcpy(&i, &index, sizeof i);
  const __m512 lo = _mm512_castsi512_ps(_mm512_i32gather_epi64(_mm512_castsi512_si256(i), base, sizeof(float)));
  const __m512 hi = _mm512_castsi512_ps(_mm512_i32gather_epi64(_mm512_extracti64x4_epi64(i, 1), base, sizeof(float)));
  const __m512i even = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
  const __m512 a = _mm512_permutex2var_ps(lo, even, hi), b = _mm512_permutex2var_ps(lo, _mm512_add_epi32(even, _mm512_set1_epi32(1)), hi);
  std::memcpy(&first, &a, sizeof first);
  std::memcpy(&second, &b, sizeof second);
#elif defined(__AVX2__)
  __m256i i;
  std::memcpy(&i, &index, sizeof i);
  const long long* pairs = reinterpret_cast<const long long*>(base);
  const __m256 lo = _mm256_castsi256_ps(_mm256_i32gather_epi64(pairs, _mm256_castsi256_si128(i), sizeof(float)));
  const __m256 hi = _mm256_castsi256_ps(_mm256_i32gather_epi64(pairs, _mm256_extracti128_si256(i, 1), sizeof(float)));
  // the even / odd floats come as lanes (0 1 4 5 | 2 3 6 7); a 64-bit permute puts them in order
  const __m256d a = _mm256_castps_pd(_mm256_shuffle_ps(lo, hi, _MM_SHUFFLE(2, 0, 2, 0)));
  const __m256d b = _mm256_castps_pd(_mm256_shuffle_ps(lo, hi, _MM_SHUFFLE(3, 1, 3, 1)));
  const __m256 f = _mm256_castpd_ps(_mm256_permute4x64_pd(a, _MM_SHUFFLE(3, 1, 2, 0)));
  const __m256 s = _mm256_castpd_ps(_mm256_permute4x64_pd(b, _MM_SHUFFLE(3, 1, 2, 0)));
  std::memcpy(&first, &f, sizeof first);
  std::memcpy(&second, &s, sizeof second);
#else
  for (int l = 0; l < Simd<float>::L; ++l) {
    first[l] = base[index[l]];
    second[l] = base[index[l] + 1];
  }
#endif
}
inline void gather_pair(const double* base, Simd<double>::I index, Simd<double>::V& first, Simd<double>::V& second) {
  for (int l = 0; l < Simd<double>::L; ++l) {  // double: the float64 checks only
    first[l] = base[index[l]];
    second[l] = base[index[l] + 1];
  }
}

// How a vector's taps are read (place_window): gathered, plain loads, or picked from a window of 2
// or 3 rows by permutes.
enum class Path { gather, consecutive, window, window3 };

// Bilinear taps of one plane for a vector of target pixels, as grid_sample computes them (bilinear,
// border padding, align_corners=False). A tap on the last row / column is taken as weight 1 on it
// from the one before (x0 = W − 2, wx = 1), so the four neighbours are always o, o + 1, o + W,
// o + W + 1 inside the plane (H, W ≥ 2).
template <typename scalar_t>
struct Taps {
  typedef typename Simd<scalar_t>::V V;
  typedef typename Simd<scalar_t>::I I;
  I o00, o10;  // offsets of the upper-left and lower-left neighbours
  int32_t W;
  V wx, wy;  // fractional parts
  V mx, my;  // d(pixel coordinate)/d(grid coordinate); 0 where the border clips
  V inside;  // 1 where the sample lies inside the source image (pixel coordinates in (−1, W) x (−1, H)), else 0
  I x0, y0;  // upper-left neighbour
  // The window (float with AVX-512 or AVX2, place_window): every tap of the vector lies in columns
  // x_w … x_w+2L−1 of rows y_w … y_w+2, so two loads per row and a permute replace each gather.
  // Where the lanes' upper-left neighbours are consecutive pixels of one row (o00[l] = o00[0] + l:
  // a shift of the target row, the usual case of a small camera motion), the taps are plain loads.
  Path path = Path::gather;
  I column, lower;  // x0 − x_w; y0 − y_w (0 or 1)
  int32_t window;   // offset of (x_w, y_w)

  // At grid coordinates (ux + d vx, uy + d vy) of an H x W plane.
  Taps(V ux, V uy, V vx, V vy, scalar_t d, int64_t width, int64_t H) : W(int32_t(width)) {
    const V zero{}, xmax = splat<V>(W - 1), ymax = splat<V>(H - 1);
    V ix = ((ux + d * vx + 1) * scalar_t(W) - 1) / 2, iy = ((uy + d * vy + 1) * scalar_t(H) - 1) / 2;
    mx = (ix > zero) & (ix < xmax) ? splat<V>(scalar_t(W) / 2) : zero;
    inside = (ix > -1) & (ix < scalar_t(W)) & (iy > -1) & (iy < scalar_t(H)) ? splat<V>(1) : zero;
    my = (iy > zero) & (iy < ymax) ? splat<V>(scalar_t(H) / 2) : zero;
    ix = ix > zero ? (ix < xmax ? ix : xmax) : zero;  // a NaN coordinate (every comparison false) to 0:
    iy = iy > zero ? (iy < ymax ? iy : ymax) : zero;  // its taps stay inside the plane
    x0 = __builtin_convertvector(ix, I);  // ≥ 0: floor
    y0 = __builtin_convertvector(iy, I);
    x0 += x0 == W - 1;  // −1 on the last column (a true comparison is −1)
    y0 += y0 == int32_t(H) - 1;
    wx = ix - __builtin_convertvector(x0, V);
    wy = iy - __builtin_convertvector(y0, V);
    o00 = y0 * W + x0;
    o10 = o00 + W;
  }

  // Neighbouring target pixels sample neighbouring source pixels (x0 and y0 are monotone along a
  // target row, a homography being projective). Where the lanes' taps are consecutive, nothing else
  // is needed; otherwise the window is placed from the first and last lanes and then checked on all
  // of them, and where it does not hold, the taps are gathered.
  inline void place_window() {
#if defined(__AVX2__)
    if constexpr (std::is_same_v<scalar_t, float>) {
      constexpr int L = Simd<float>::L, span = 2 * L;  // window columns: 32 with AVX-512, 16 with AVX2
      I step;
      for (int l = 0; l < L; ++l) step[l] = l;
      if (!any_lane(o00 - step - o00[0])) {  // no row wrap: o00 + 1 is on the row (x0 ≤ W − 2)
        path = Path::consecutive;
        return;
      }
      if (W < span) return;
      const int32_t xw = std::min({x0[0], x0[L - 1], W - span}), yw = std::min(y0[0], y0[L - 1]);
      column = x0 - xw;
      lower = y0 - yw;
      if (inside_window(column, lower, span - 2)) path = any_lane(lower) ? Path::window3 : Path::window;
      window = yw * W + xw;
    }
#endif
  }

#if defined(__AVX512F__)
  // Every lane has 0 ≤ column ≤ last and 0 ≤ lower ≤ 1 (unsigned comparisons); any lane nonzero.
  static inline bool inside_window(I column, I lower, int32_t last) {
    __m512i c, r;
    std::memcpy(&c, &column, sizeof c);
    std::memcpy(&r, &lower, sizeof r);
    return (_mm512_cmple_epu32_mask(c, _mm512_set1_epi32(last)) & _mm512_cmple_epu32_mask(r, _mm512_set1_epi32(1))) == 0xFFFF;
  }
  static inline bool any_lane(I x) {
    __m512i v;
    std::memcpy(&v, &x, sizeof v);
    return _mm512_test_epi32_mask(v, v) != 0;
  }
#elif defined(__AVX2__)
  static inline bool inside_window(I column, I lower, int32_t last) {  // unsigned x ≤ m ⇔ min(x, m) == x
    __m256i c, r;
    std::memcpy(&c, &column, sizeof c);
    std::memcpy(&r, &lower, sizeof r);
    const __m256i ok = _mm256_and_si256(_mm256_cmpeq_epi32(_mm256_min_epu32(c, _mm256_set1_epi32(last)), c),
                                        _mm256_cmpeq_epi32(_mm256_min_epu32(r, _mm256_set1_epi32(1)), r));
    return _mm256_movemask_epi8(ok) == -1;
  }
  static inline bool any_lane(I x) {
    __m256i v;
    std::memcpy(&v, &x, sizeof v);
    return !_mm256_testz_si256(v, v);
  }
#endif

  // The four neighbours of each lane's tap in one channel plane. The tasks walk every channel
  // plane of every plane at once (hundreds of streams, too many for the hardware prefetcher), so
  // the three rows a vector can touch are prefetched 96 pixels (6 or 12 vectors) ahead; a prefetch
  // never faults, also past the end of the plane. `p` is the taps' path (on_path).
  template <Path p>
  inline void neighbours(const scalar_t* plane, V& a00, V& a01, V& a10, V& a11) const {
#if defined(__AVX2__)
    const char* ahead = reinterpret_cast<const char*>(plane) + sizeof(scalar_t) * (int64_t(o00[0]) + 96);
    _mm_prefetch(ahead, _MM_HINT_T0);
    _mm_prefetch(ahead + sizeof(scalar_t) * W, _MM_HINT_T0);
    _mm_prefetch(ahead + 2 * sizeof(scalar_t) * W, _MM_HINT_T0);
    if constexpr (std::is_same_v<scalar_t, float>) {
      if constexpr (p == Path::consecutive) {
        const float *top = plane + o00[0], *bottom = plane + o10[0];
        std::memcpy(&a00, top, sizeof a00);
        std::memcpy(&a01, top + 1, sizeof a01);
        std::memcpy(&a10, bottom, sizeof a10);
        std::memcpy(&a11, bottom + 1, sizeof a11);
        return;
      }
      if constexpr (p == Path::window || p == Path::window3) {
        window_neighbours<p == Path::window3>(plane, a00, a01, a10, a11);
        return;
      }
    }
#endif
    gather_pair(plane, o00, a00, a01);
    gather_pair(plane, o10, a10, a11);
  }

#if defined(__AVX512F__)
  template <bool three_rows>
  inline void window_neighbours(const float* plane, V& a00, V& a01, V& a10, V& a11) const {
    __m512i left, lane_rows;
    std::memcpy(&left, &column, sizeof left);
    std::memcpy(&lane_rows, &lower, sizeof lane_rows);
    const __m512i right = _mm512_add_epi32(left, _mm512_set1_epi32(1));
    const float* row = plane + window;
    const __m512 r0a = _mm512_loadu_ps(row), r0b = _mm512_loadu_ps(row + 16);
    const __m512 r1a = _mm512_loadu_ps(row + W), r1b = _mm512_loadu_ps(row + W + 16);
    __m512 t0 = _mm512_permutex2var_ps(r0a, left, r0b), t1 = _mm512_permutex2var_ps(r0a, right, r0b);
    __m512 b0 = _mm512_permutex2var_ps(r1a, left, r1b), b1 = _mm512_permutex2var_ps(r1a, right, r1b);
    if constexpr (three_rows) {  // lanes one row down take rows 1 and 2 of the window
      const __mmask16 down = _mm512_test_epi32_mask(lane_rows, lane_rows);
      const __m512 r2a = _mm512_loadu_ps(row + 2 * W), r2b = _mm512_loadu_ps(row + 2 * W + 16);
      t0 = _mm512_mask_mov_ps(t0, down, b0);
      t1 = _mm512_mask_mov_ps(t1, down, b1);
      b0 = _mm512_mask_blend_ps(down, b0, _mm512_permutex2var_ps(r2a, left, r2b));
      b1 = _mm512_mask_blend_ps(down, b1, _mm512_permutex2var_ps(r2a, right, r2b));
    }
    std::memcpy(&a00, &t0, sizeof a00);
    std::memcpy(&a01, &t1, sizeof a01);
    std::memcpy(&a10, &b0, sizeof a10);
    std::memcpy(&a11, &b1, sizeof a11);
  }
#elif defined(__AVX2__)
  // (a ‖ b)[index] for indices 0 … 15: both 8-wide permutes, then index bit 3 picks one.
  static inline __m256 pick(__m256 a, __m256 b, __m256i index) {
    return _mm256_blendv_ps(_mm256_permutevar8x32_ps(a, index), _mm256_permutevar8x32_ps(b, index),
                            _mm256_castsi256_ps(_mm256_slli_epi32(index, 28)));
  }
  template <bool three_rows>
  inline void window_neighbours(const float* plane, V& a00, V& a01, V& a10, V& a11) const {
    __m256i left, lane_rows;
    std::memcpy(&left, &column, sizeof left);
    std::memcpy(&lane_rows, &lower, sizeof lane_rows);
    const __m256i right = _mm256_add_epi32(left, _mm256_set1_epi32(1));
    const float* row = plane + window;
    const __m256 r0a = _mm256_loadu_ps(row), r0b = _mm256_loadu_ps(row + 8);
    const __m256 r1a = _mm256_loadu_ps(row + W), r1b = _mm256_loadu_ps(row + W + 8);
    __m256 t0 = pick(r0a, r0b, left), t1 = pick(r0a, r0b, right), b0 = pick(r1a, r1b, left), b1 = pick(r1a, r1b, right);
    if constexpr (three_rows) {  // lanes one row down take rows 1 and 2 of the window
      const __m256 down = _mm256_castsi256_ps(_mm256_cmpgt_epi32(lane_rows, _mm256_setzero_si256()));
      const __m256 r2a = _mm256_loadu_ps(row + 2 * W), r2b = _mm256_loadu_ps(row + 2 * W + 8);
      t0 = _mm256_blendv_ps(t0, b0, down);
      t1 = _mm256_blendv_ps(t1, b1, down);
      b0 = _mm256_blendv_ps(b0, pick(r2a, r2b, left), down);
      b1 = _mm256_blendv_ps(b1, pick(r2a, r2b, right), down);
    }
    std::memcpy(&a00, &t0, sizeof a00);
    std::memcpy(&a01, &t1, sizeof a01);
    std::memcpy(&a10, &b0, sizeof a10);
    std::memcpy(&a11, &b1, sizeof a11);
  }
#endif

  // Where the planes are stored pixel-major: out[ch] = channel ch (R, G, B, σ) of one (H, W, 4)
  // plane at the taps. With AVX2 (and not AVX-512), per lane one 8-float load per row fetches both
  // neighbours, the rows are blended, and an 8 x 8 transpose gives the channels of the left and the
  // right neighbours; the rows are prefetched 24 pixels (3 vectors) ahead.
  inline void pixel_major_values(const scalar_t* plane, V out[4]) const {
#if defined(__AVX2__) && !defined(__AVX512F__)
    if constexpr (std::is_same_v<scalar_t, float>) {
      const char* ahead = reinterpret_cast<const char*>(plane + 4 * (int64_t(o00[0]) + 24));
      _mm_prefetch(ahead, _MM_HINT_T0);
      _mm_prefetch(ahead + 4 * sizeof(float) * W, _MM_HINT_T0);
      __m256 r[8];  // lane l: (RGBσ at x0, RGBσ at x0 + 1) of the upper row blended with the lower one
      for (int l = 0; l < 8; ++l) {
        const __m256 top = _mm256_loadu_ps(plane + 4 * int64_t(o00[l])), bottom = _mm256_loadu_ps(plane + 4 * int64_t(o10[l]));
        r[l] = _mm256_fmadd_ps(_mm256_set1_ps(wy[l]), _mm256_sub_ps(bottom, top), top);
      }
      __m256 t[8], q[8];
      for (int k = 0; k < 4; ++k) {
        t[2 * k] = _mm256_unpacklo_ps(r[2 * k], r[2 * k + 1]);
        t[2 * k + 1] = _mm256_unpackhi_ps(r[2 * k], r[2 * k + 1]);
      }
      for (int h = 0; h < 2; ++h) {  // lanes 4h … 4h+3: element e of q[4h + e % 4], upper half for e ≥ 4
        q[4 * h] = _mm256_shuffle_ps(t[4 * h], t[4 * h + 2], _MM_SHUFFLE(1, 0, 1, 0));
        q[4 * h + 1] = _mm256_shuffle_ps(t[4 * h], t[4 * h + 2], _MM_SHUFFLE(3, 2, 3, 2));
        q[4 * h + 2] = _mm256_shuffle_ps(t[4 * h + 1], t[4 * h + 3], _MM_SHUFFLE(1, 0, 1, 0));
        q[4 * h + 3] = _mm256_shuffle_ps(t[4 * h + 1], t[4 * h + 3], _MM_SHUFFLE(3, 2, 3, 2));
      }
      __m256 fx;
      std::memcpy(&fx, &wx, sizeof fx);
      for (int ch = 0; ch < 4; ++ch) {
        const __m256 left = _mm256_permute2f128_ps(q[ch], q[4 + ch], 0x20), right = _mm256_permute2f128_ps(q[ch], q[4 + ch], 0x31);
        const __m256 value = _mm256_fmadd_ps(fx, _mm256_sub_ps(right, left), left);
        std::memcpy(&out[ch], &value, sizeof value);
      }
      return;
    }
#endif
    for (int l = 0; l < Simd<scalar_t>::L; ++l) {
      const scalar_t *up = plane + 4 * int64_t(o00[l]), *down = plane + 4 * int64_t(o10[l]);
      for (int ch = 0; ch < 4; ++ch) {
        const scalar_t top = up[ch] + wx[l] * (up[4 + ch] - up[ch]), bottom = down[ch] + wx[l] * (down[4 + ch] - down[ch]);
        out[ch][l] = top + wy[l] * (bottom - top);
      }
    }
  }

  // f(path) with the taps' path as a compile-time constant (std::integral_constant): the 4
  // channels sampled through the same taps then branch on it once, not once each (which made the
  // forward about a fifth slower, docs/benchmarks.md).
  template <typename F>
  inline void on_path(F&& f) const {
    switch (path) {
      case Path::consecutive: return f(std::integral_constant<Path, Path::consecutive>());
      case Path::window: return f(std::integral_constant<Path, Path::window>());
      case Path::window3: return f(std::integral_constant<Path, Path::window3>());
      case Path::gather: return f(std::integral_constant<Path, Path::gather>());
    }
  }

  // Value and its derivatives with respect to the grid coordinates.
  template <Path p>
  inline void sample(const scalar_t* plane, V& value, V& dx, V& dy) const {
    V a00, a01, a10, a11;
    neighbours<p>(plane, a00, a01, a10, a11);
    const V top = a00 + wx * (a01 - a00), bottom = a10 + wx * (a11 - a10);
    value = top + wy * (bottom - top);
    dx = mx * ((1 - wy) * (a01 - a00) + wy * (a11 - a10));
    dy = my * (bottom - top);
  }

  template <Path p>
  inline V value(const scalar_t* plane) const {  // the unused derivatives are compiled away
    V v, dx, dy;
    sample<p>(plane, v, dx, dy);
    return v;
  }
};

// Adds the bilinear shares of sample gradients into a plane's gradient acc (pixel p's 4 channels
// at acc[4p]), sample by sample, one vector update per neighbour. Consecutive samples mostly have
// the same 2 x 2 neighbours or the ones a column to the right (target pixels along a row sample
// source pixels along a row), so the last sample's neighbours are held in registers: a sample on
// the same ones adds to them, one a column further writes the left two back and reads the next two,
// any other writes all four back. Every pixel's sum takes its terms in the same order as updating
// memory sample by sample (the same result, bit for bit), but no update waits for the store of the
// one before. acc starts at zero, so pixel 0's neighbours are held (as zeros) from the start, and
// flush() writes the held neighbours back. Per vector, the lanes' channel gradients are transposed
// into one 4-channel vector each and the taps' offsets and weights put in arrays, so the lane loop
// only loads them, and the usual case (a column further) is its straight path: with GCC 12, 27
// instructions and one taken branch per sample there, against 33 and three when it extracted lanes
// from the vectors (4-8 ms faster at 256², 64 planes, batch 4 on the Zen 5 CPU).
template <typename scalar_t>
class Scatter {
  typedef typename Simd<scalar_t>::V V;
  typedef scalar_t Q __attribute__((vector_size(4 * sizeof(scalar_t))));
  static constexpr int L = Simd<scalar_t>::L;
  static Q load(const scalar_t* p) {
    Q q;
    std::memcpy(&q, p, sizeof q);
    return q;
  }
  static void store(scalar_t* p, Q q) { std::memcpy(p, &q, sizeof q); }

  // The held 2 x 2 neighbours: the upper-left one's 4 channels at `at`, the next row `row` further.
  struct Held {
    scalar_t* at;
    Q n00{}, n01{}, n10{}, n11{};
    void write_back(int64_t row) const {
      store(at, n00);
      store(at + 4, n01);
      store(at + row, n10);
      store(at + row + 4, n11);
    }
    void read(scalar_t* p, int64_t row) {
      at = p;
      n00 = load(p);
      n01 = load(p + 4);
      n10 = load(p + row);
      n11 = load(p + row + 4);
    }
  };

  scalar_t* acc_;
  int64_t row_;  // 4 W: the next row's offset in acc
  Held held_;    // pixel 0's zeros at the start

  // q[4 l + ch] = g[ch][l]: each lane's 4 channel gradients, one vector.
  static void transpose(const V* g, scalar_t* q) {
#if defined(__AVX512F__)
    if constexpr (std::is_same_v<scalar_t, float>) {
      __m512 c[4];
      std::memcpy(c, g, sizeof c);
      const __m512 t0 = _mm512_unpacklo_ps(c[0], c[1]), t1 = _mm512_unpackhi_ps(c[0], c[1]);
      const __m512 t2 = _mm512_unpacklo_ps(c[2], c[3]), t3 = _mm512_unpackhi_ps(c[2], c[3]);
      // 128-bit block i of q_k: lane 4 i + k
      const __m512 q0 = _mm512_shuffle_ps(t0, t2, 0x44), q1 = _mm512_shuffle_ps(t0, t2, 0xEE);
      const __m512 q2 = _mm512_shuffle_ps(t1, t3, 0x44), q3 = _mm512_shuffle_ps(t1, t3, 0xEE);
      const __m512 a = _mm512_shuffle_f32x4(q0, q1, 0x44), b = _mm512_shuffle_f32x4(q0, q1, 0xEE);
      const __m512 c2 = _mm512_shuffle_f32x4(q2, q3, 0x44), d = _mm512_shuffle_f32x4(q2, q3, 0xEE);
      _mm512_storeu_ps(q, _mm512_shuffle_f32x4(a, c2, 0x88));
      _mm512_storeu_ps(q + 16, _mm512_shuffle_f32x4(a, c2, 0xDD));
      _mm512_storeu_ps(q + 32, _mm512_shuffle_f32x4(b, d, 0x88));
      _mm512_storeu_ps(q + 48, _mm512_shuffle_f32x4(b, d, 0xDD));
      return;
    }
#endif
    for (int l = 0; l < L; ++l)
      for (int ch = 0; ch < 4; ++ch) q[4 * l + ch] = g[ch][l];
  }

 public:
  Scatter(scalar_t* acc, int64_t W) : acc_(acc), row_(4 * W), held_{acc} {}

  void flush() const { held_.write_back(row_); }

  // The 4 channel gradients g[ch] of the first n lanes, sampled through taps.
  void add(const Taps<scalar_t>& taps, const V* g, int n) {
    const V w01 = taps.wx * (1 - taps.wy), w00 = (1 - taps.wy) - w01, w11 = taps.wx * taps.wy, w10 = taps.wy - w11;
    alignas(64) scalar_t q[4 * L], w[4][L];
    alignas(64) int32_t o[L];
    transpose(g, q);
    std::memcpy(w[0], &w00, sizeof w00);
    std::memcpy(w[1], &w01, sizeof w01);
    std::memcpy(w[2], &w10, sizeof w10);
    std::memcpy(w[3], &w11, sizeof w11);
    std::memcpy(o, &taps.o00, sizeof o);
    Held h = held_;  // a local copy, kept in registers
    const int64_t row = row_;
    for (int l = 0; l < n; ++l) {
      scalar_t* at = acc_ + 4 * int64_t(o[l]);
      if (__builtin_expect(at == h.at + 4, 1)) {  // a column further: then W ≥ 3, at + 4 is not held
        store(h.at, h.n00);
        store(h.at + row, h.n10);
        h.n00 = h.n01;
        h.n10 = h.n11;
        h.n01 = load(at + 4);
        h.n11 = load(at + row + 4);
        h.at = at;
      } else if (at != h.at) {
        h.write_back(row);
        h.read(at, row);
      }
      const Q gl = load(q + 4 * l);
      h.n00 += gl * w[0][l];
      h.n01 += gl * w[1][l];
      h.n10 += gl * w[2][l];
      h.n11 += gl * w[3][l];
    }
    held_ = h;
  }
};

// Shuffle indices picking component `offset` (0 or 1) of L interleaved pairs from two vectors.
template <typename scalar_t>
struct Deinterleave {
  typedef typename std::conditional<sizeof(scalar_t) == 4, int32_t, int64_t>::type index_t;
  typedef index_t M __attribute__((vector_size(Simd<scalar_t>::bytes)));
  static M index(int offset) {
    M m;
    for (int l = 0; l < Simd<scalar_t>::L; ++l) m[l] = 2 * l + offset;
    return m;
  }
};

// Lanes p0 … p0+L−1 of a per-pixel array x[p·stride + offset]; past the last pixel (HW) the last
// pixel is repeated, so tail lanes compute finite values that are never stored.
template <typename scalar_t>
inline typename Simd<scalar_t>::V lanes(const scalar_t* x, int64_t p0, int64_t HW, int stride = 1, int offset = 0) {
  typedef typename Simd<scalar_t>::V V;
  constexpr int L = Simd<scalar_t>::L;
  V out;
  if (stride == 1 && p0 + L <= HW) {
    std::memcpy(&out, x + p0, sizeof out);
    return out;
  }
  if (stride == 2 && p0 + L <= HW) {  // one of two interleaved components: two loads and a shuffle
    V lo, hi;
    std::memcpy(&lo, x + 2 * p0, sizeof lo);
    std::memcpy(&hi, x + 2 * p0 + L, sizeof hi);
    return __builtin_shuffle(lo, hi, Deinterleave<scalar_t>::index(offset));
  }
  for (int l = 0; l < L; ++l) out[l] = x[std::min<int64_t>(p0 + l, HW - 1) * stride + offset];
  return out;
}

// Writes a vector past the caches where it is aligned, for what a pass writes and does not read
// again (the kept samples, the sample gradients, the planes' gradients): caching it would evict
// what the pass reads.
template <typename scalar_t>
inline void store_streaming(scalar_t* x, typename Simd<scalar_t>::V value) {
#if defined(__AVX512F__)
  if constexpr (std::is_same_v<scalar_t, float>) {
    if (reinterpret_cast<uintptr_t>(x) % 64 == 0) {
      __m512 v;
      std::memcpy(&v, &value, sizeof v);
      _mm512_stream_ps(x, v);
      return;
    }
  }
#elif defined(__AVX2__)
  if constexpr (std::is_same_v<scalar_t, float>) {
    if (reinterpret_cast<uintptr_t>(x) % 32 == 0) {
      __m256 v;
      std::memcpy(&v, &value, sizeof v);
      _mm256_stream_ps(x, v);
      return;
    }
  }
#endif
  std::memcpy(x, &value, sizeof value);
}

template <typename scalar_t>
inline void store(scalar_t* x, typename Simd<scalar_t>::V value, int n, int stride = 1, int offset = 0) {
  if (stride == 1 && n == Simd<scalar_t>::L) {
    std::memcpy(x, &value, sizeof value);
    return;
  }
  for (int l = 0; l < n; ++l) x[l * stride + offset] = value[l];
}

struct Sizes {
  int64_t B, D, H, W, HW, vectors;  // vectors: pixel vectors per image
};

template <typename scalar_t>
struct Inputs {
  const scalar_t *rgb, *sigma, *pixel_major, *u, *v, *disparity, *gaps, *scale, *numer, *denom;  // planar or pixel-major planes
  scalar_t last_delta, log_t_min, eps;
};

// The sizes, after checking the per-ray and per-plane inputs against planes of B x D x H x W.
Sizes check_inputs(int64_t B, int64_t D, int64_t H, int64_t W, at::ScalarType dtype, const at::Tensor& u, const at::Tensor& v,
                   const at::Tensor& disparity, const at::Tensor& gaps, const at::Tensor& scale, const at::Tensor& numer, const at::Tensor& denom) {
  const int64_t HW = H * W;
  TORCH_CHECK(H >= 2 && W >= 2 && HW < (int64_t(1) << 31), "warp_composite: planes must be 2 to 2^31 pixels, got ", H, "x", W);
  for (const at::Tensor* t : {&u, &v, &disparity, &gaps, &scale, &numer, &denom}) {
    TORCH_CHECK(t->device().is_cpu() && t->is_contiguous() && t->scalar_type() == dtype,
                "warp_composite: every input must be a contiguous CPU tensor of the planes' dtype");
  }
  TORCH_CHECK(u.sizes() == at::IntArrayRef({B, HW, 2}) && v.sizes() == u.sizes(), "u, v must be (B, HW, 2)");
  for (const at::Tensor* t : {&disparity, &gaps, &numer}) TORCH_CHECK(t->sizes() == at::IntArrayRef({B, D}), "per-plane inputs must be (B, D)");
  for (const at::Tensor* t : {&scale, &denom}) TORCH_CHECK(t->sizes() == at::IntArrayRef({B, HW}), "per-pixel inputs must be (B, HW)");
  const int64_t L = dtype == at::kDouble ? Simd<double>::L : Simd<float>::L;
  return {B, D, H, W, HW, (HW + L - 1) / L};
}

void check_planes(const at::Tensor& planes, const char* name) {
  TORCH_CHECK(planes.device().is_cpu() && planes.is_contiguous() && (planes.scalar_type() == at::kFloat || planes.scalar_type() == at::kDouble),
              "warp_composite: ", name, " must be a contiguous float32 or float64 CPU tensor");
}

Sizes check_inputs(const at::Tensor& rgb, const at::Tensor& sigma, const at::Tensor& u, const at::Tensor& v, const at::Tensor& disparity,
                   const at::Tensor& gaps, const at::Tensor& scale, const at::Tensor& numer, const at::Tensor& denom) {
  TORCH_CHECK(rgb.dim() == 5 && rgb.size(2) == 3, "rgb must be (B, D, 3, H, W), got ", rgb.sizes());
  const int64_t B = rgb.size(0), D = rgb.size(1), H = rgb.size(3), W = rgb.size(4);
  TORCH_CHECK(sigma.sizes() == at::IntArrayRef({B, D, 1, H, W}), "sigma must be (B, D, 1, H, W) like rgb, got ", sigma.sizes());
  check_planes(rgb, "rgb");
  check_planes(sigma, "sigma");
  TORCH_CHECK(sigma.scalar_type() == rgb.scalar_type(), "warp_composite: sigma must have rgb's dtype");
  return check_inputs(B, D, H, W, rgb.scalar_type(), u, v, disparity, gaps, scale, numer, denom);
}

template <typename scalar_t>
Inputs<scalar_t> pointers(const at::Tensor& rgb, const at::Tensor& sigma, const at::Tensor& planes, const at::Tensor& u, const at::Tensor& v,
                          const at::Tensor& disparity, const at::Tensor& gaps, const at::Tensor& scale, const at::Tensor& numer, const at::Tensor& denom,
                          double last_delta, double log_t_min, double eps) {
  const auto data = [](const at::Tensor& t) { return t.defined() ? t.data_ptr<scalar_t>() : nullptr; };
  return {data(rgb), data(sigma), data(planes), u.data_ptr<scalar_t>(), v.data_ptr<scalar_t>(), disparity.data_ptr<scalar_t>(),
          gaps.data_ptr<scalar_t>(), scale.data_ptr<scalar_t>(), numer.data_ptr<scalar_t>(), denom.data_ptr<scalar_t>(),
          scalar_t(last_delta), scalar_t(log_t_min), scalar_t(eps)};
}

// τ_j = σ_j · δ_j: δ_j of plane j of image b for a vector of per-ray factors `scale`, the plane gap
// times it, last_delta for the farthest plane.
template <typename scalar_t>
inline typename Simd<scalar_t>::V plane_delta(const Sizes& s, const Inputs<scalar_t>& in, int64_t b, int64_t j, typename Simd<scalar_t>::V scale) {
  return j == s.D - 1 ? splat<typename Simd<scalar_t>::V>(in.last_delta) : in.gaps[b * s.D + j] * scale;
}

// The vector of target pixels p0 … p0+L−1 of image b: its lanes of the per-pixel inputs, the
// bilinear taps of each plane and each plane's δ factor.
template <typename scalar_t>
struct Pixels {
  typedef typename Simd<scalar_t>::V V;
  const Sizes& s;
  const Inputs<scalar_t>& in;
  int64_t b, p0;
  int n;  // lanes inside the image
  V ux, uy, vx, vy, scale, denom;

  Pixels(const Sizes& sizes, const Inputs<scalar_t>& inputs, int64_t image, int64_t first)
      : s(sizes), in(inputs), b(image), p0(first), n(int(std::min<int64_t>(Simd<scalar_t>::L, sizes.HW - first))) {
    const scalar_t *u = in.u + b * s.HW * 2, *v = in.v + b * s.HW * 2;
    ux = lanes(u, p0, s.HW, 2, 0);
    uy = lanes(u, p0, s.HW, 2, 1);
    vx = lanes(v, p0, s.HW, 2, 0);
    vy = lanes(v, p0, s.HW, 2, 1);
    scale = lanes(in.scale + b * s.HW, p0, s.HW);
    denom = lanes(in.denom + b * s.HW, p0, s.HW);
  }

  Taps<scalar_t> taps(int64_t j) const { return Taps<scalar_t>(ux, uy, vx, vy, in.disparity[b * s.D + j], s.W, s.H); }
  Taps<scalar_t> sampling_taps(int64_t j) const {  // with the window (the scatter does not use it)
    Taps<scalar_t> t = taps(j);
    t.place_window();
    return t;
  }
  // channel ch (R, G, B, σ) of planar plane j; pixel-major plane j, (H, W, 4)
  const scalar_t* channel(int64_t j, int ch) const {
    return ch < 3 ? in.rgb + ((b * s.D + j) * 3 + ch) * s.HW : in.sigma + (b * s.D + j) * s.HW;
  }
  const scalar_t* pixel_major_plane(int64_t j) const { return in.pixel_major + (b * s.D + j) * 4 * s.HW; }
  // τ_j = σ_j · δ_j (plane_delta)
  V delta(int64_t j) const { return plane_delta(s, in, b, j, scale); }
  V transmittance(V log_t) const { return exp_nonpositive(log_t < in.log_t_min ? splat<V>(in.log_t_min) : log_t); }
};

// Vectors of target pixels per task of the passes that sample the planes (the forward and the
// backward's first), which walk the planes once for all of them: each channel plane's rows are
// then read for a run of vectors instead of 1 (the 256 streams of 64 planes are more than the
// caches and prefetchers follow well). At 256², 64 planes, batch 4, forward: 61.8 ms with 1 vector
// and 43.1 ms with 4 on the AVX-512 Zen 4 CPU; 74 ms with 4 and 59 ms with 32 on the AVX2 Zen 3.
// The backward that samples again (for the geometry's gradients) keeps 6 values per sample of its
// tile (T, dT, the samples) and 8 grid derivatives: with 32 vectors they outgrow the L2 cache.
constexpr int64_t kForwardTile = 32, kBackwardTile = 4;
template <int64_t kTile>
inline int64_t tiles_per_image(const Sizes& s) { return (s.vectors + kTile - 1) / kTile; }

// Pixels of vectors v0 … v0+kTile−1 of image b; past the image's last vector, the last again (never stored).
template <typename scalar_t, size_t... k>
std::array<Pixels<scalar_t>, sizeof...(k)> pixel_tile(const Sizes& s, const Inputs<scalar_t>& in, int64_t b, int64_t v0, std::index_sequence<k...>) {
  return {Pixels<scalar_t>(s, in, b, std::min<int64_t>(v0 + k, s.vectors - 1) * Simd<scalar_t>::L)...};
}

// One task of the tiled passes (0 ≤ task < B · tiles_per_image): image b, its vectors v0 … v0+count−1
// and their Pixels (px has kTile entries; those from count on repeat the last vector).
template <typename scalar_t, int64_t kTile>
struct Tile {
  int64_t b, v0, count;
  std::array<Pixels<scalar_t>, kTile> px;

  Tile(const Sizes& s, const Inputs<scalar_t>& in, int64_t task)
      : b(task / tiles_per_image<kTile>(s)),
        v0(task % tiles_per_image<kTile>(s) * kTile),
        count(std::min(kTile, s.vectors - v0)),
        px(pixel_tile<scalar_t>(s, in, b, v0, std::make_index_sequence<kTile>())) {}
};

// Offset of (image b, vector of target pixels, plane j) in the samples the forward keeps for the
// backward, (B, vectors, D, 4, L), where a vector's planes are contiguous (the order both passes
// walk them in): the R, G, B samples and T_{j+1}, the transmittance behind the plane, negated where
// the log-transmittance is clamped at log_t_min, there its gradient being 0.
template <typename scalar_t>
inline int64_t kept_offset(const Sizes& s, int64_t b, int64_t vector, int64_t j) {
  return ((b * s.vectors + vector) * s.D + j) * 4 * Simd<scalar_t>::L;
}

// Offset of (image b, vector of target pixels, plane j) in the backward's sample gradients,
// (B, D, vectors, 2, L): the weight w and dL/dσ, a plane's contiguous, since the scatter pass reads
// them plane by plane.
template <typename scalar_t>
inline int64_t gradient_offset(const Sizes& s, int64_t b, int64_t vector, int64_t j) {
  return ((b * s.D + j) * s.vectors + vector) * 2 * Simd<scalar_t>::L;
}

// kept: null, or the (B, vectors, D, 4, L) buffer the samples are written to (kept_offset).
template <typename scalar_t, bool pixel_major>
void forward_kernel(const Sizes& s, const Inputs<scalar_t>& in, scalar_t* rgb, scalar_t* depth, scalar_t* opacity, scalar_t* valid,
                    scalar_t* kept) {
  typedef typename Simd<scalar_t>::V V;
  constexpr int L = Simd<scalar_t>::L;
  constexpr int64_t kTile = kForwardTile;
  struct Sums {  // of one vector, over the planes so far
    V log_t{}, t_prev, r{}, g{}, bl{}, weighted_numer{}, planes_inside{};
  };
  at::parallel_for(0, s.B * tiles_per_image<kTile>(s), 1, [&](int64_t begin, int64_t end) {
    for (int64_t task = begin; task < end; ++task) {
      const Tile<scalar_t, kTile> tile(s, in, task);
      const int64_t b = tile.b;
      Sums sums[kTile];
      for (Sums& q : sums) q.t_prev = splat<V>(1);
      for (int64_t j = 0; j < s.D; ++j) {
        for (int64_t k = 0; k < tile.count; ++k) {
          const Pixels<scalar_t>& px = tile.px[k];
          Sums& q = sums[k];
          V c[4];  // the samples of R, G, B, σ
          const Taps<scalar_t> taps = pixel_major ? px.taps(j) : px.sampling_taps(j);
          if constexpr (pixel_major) {
            taps.pixel_major_values(px.pixel_major_plane(j), c);
          } else {  // σ first: its transmittance is on the critical path
            taps.on_path([&](auto path) {
              constexpr Path p = decltype(path)::value;
              c[3] = taps.template value<p>(px.channel(j, 3));
              for (int ch = 0; ch < 3; ++ch) c[ch] = taps.template value<p>(px.channel(j, ch));
            });
          }
          q.planes_inside += taps.inside;
          q.log_t -= c[3] * px.delta(j);
          const V t_next = px.transmittance(q.log_t);
          if (kept) {
            scalar_t* block = kept + kept_offset<scalar_t>(s, b, tile.v0 + k, j);
            for (int ch = 0; ch < 3; ++ch) store_streaming(block + ch * L, c[ch]);
            store_streaming(block + 3 * L, q.log_t < in.log_t_min ? -t_next : t_next);
          }
          const V w = q.t_prev - t_next;
          q.t_prev = t_next;
          q.r += w * c[0];
          q.g += w * c[1];
          q.bl += w * c[2];
          q.weighted_numer += w * in.numer[b * s.D + j];
        }
      }
      for (int64_t k = 0; k < tile.count; ++k) {
        const Pixels<scalar_t>& px = tile.px[k];
        const Sums& q = sums[k];
        const int64_t p0 = px.p0;
        const V op = 1 - q.t_prev, op_c = op < in.eps ? splat<V>(in.eps) : op;
        store(rgb + b * 3 * s.HW + p0, q.r, px.n);
        store(rgb + (b * 3 + 1) * s.HW + p0, q.g, px.n);
        store(rgb + (b * 3 + 2) * s.HW + p0, q.bl, px.n);
        store(opacity + b * s.HW + p0, op, px.n);
        store(valid + b * s.HW + p0, q.planes_inside, px.n);
        store(depth + b * s.HW + p0, q.weighted_numer / px.denom / op_c, px.n);
      }
    }
#if defined(__AVX2__)
    if (kept) _mm_sfence();  // the streaming stores are visible to the backward's threads
#endif
  });
}

// The image (B, 3, HW), depth, opacity and the number of planes whose sample lies inside the source
// image (B, HW) of planar (rgb, sigma) or pixel-major planes (the other undefined), the rest of the
// inputs checked into s; with `keep` (planar planes only), also the samples for the backward
// (kept_offset), else an undefined tensor.
using Rendered = std::tuple<at::Tensor, at::Tensor, at::Tensor, at::Tensor, at::Tensor>;
Rendered render(const Sizes& s, const at::Tensor& rgb, const at::Tensor& sigma, const at::Tensor& planes, const at::Tensor& u,
                const at::Tensor& v, const at::Tensor& disparity, const at::Tensor& gaps, const at::Tensor& scale, const at::Tensor& numer,
                const at::Tensor& denom, double last_delta, double log_t_min, double eps, bool keep) {
  const bool pixel_major = planes.defined();
  const at::TensorOptions options = u.options();
  at::Tensor image = at::empty({s.B, 3, s.HW}, options), depth = at::empty({s.B, s.HW}, options), opacity = at::empty({s.B, s.HW}, options);
  at::Tensor valid = at::empty({s.B, s.HW}, options);
  const int64_t L = u.scalar_type() == at::kDouble ? Simd<double>::L : Simd<float>::L;
  at::Tensor kept = keep && !pixel_major ? at::empty({s.B, s.vectors, s.D, 4, L}, options) : at::Tensor();
  AT_DISPATCH_FLOATING_TYPES(u.scalar_type(), "warp_composite_forward", [&] {
    const Inputs<scalar_t> in = pointers<scalar_t>(rgb, sigma, planes, u, v, disparity, gaps, scale, numer, denom, last_delta, log_t_min, eps);
    scalar_t *out_image = image.data_ptr<scalar_t>(), *out_depth = depth.data_ptr<scalar_t>(), *out_opacity = opacity.data_ptr<scalar_t>();
    if (pixel_major) {
      forward_kernel<scalar_t, true>(s, in, out_image, out_depth, out_opacity, valid.data_ptr<scalar_t>(), nullptr);
    } else {
      scalar_t* out_kept = kept.defined() ? kept.data_ptr<scalar_t>() : nullptr;
      forward_kernel<scalar_t, false>(s, in, out_image, out_depth, out_opacity, valid.data_ptr<scalar_t>(), out_kept);
    }
  });
  return {image, depth, opacity, valid, kept};
}

// keep: also return the samples for `backward` (4 values per sample), else an undefined tensor.
Rendered forward(const at::Tensor& rgb, const at::Tensor& sigma, const at::Tensor& u, const at::Tensor& v, const at::Tensor& disparity,
                 const at::Tensor& gaps, const at::Tensor& scale, const at::Tensor& numer, const at::Tensor& denom, double last_delta,
                 double log_t_min, double eps, bool keep) {
  const Sizes s = check_inputs(rgb, sigma, u, v, disparity, gaps, scale, numer, denom);
  return render(s, rgb, sigma, at::Tensor(), u, v, disparity, gaps, scale, numer, denom, last_delta, log_t_min, eps, keep);
}

// forward for planes (B, D, H, W, 4) stored pixel-major (no backward: for rendering without autograd).
std::tuple<at::Tensor, at::Tensor, at::Tensor, at::Tensor> forward_pixel_major(
    const at::Tensor& planes, const at::Tensor& u, const at::Tensor& v, const at::Tensor& disparity, const at::Tensor& gaps,
    const at::Tensor& scale, const at::Tensor& numer, const at::Tensor& denom, double last_delta, double log_t_min, double eps) {
  TORCH_CHECK(planes.dim() == 5 && planes.size(4) == 4, "pixel-major planes must be (B, D, H, W, 4), got ", planes.sizes());
  check_planes(planes, "planes");
  const Sizes s = check_inputs(planes.size(0), planes.size(1), planes.size(2), planes.size(3), planes.scalar_type(), u, v, disparity, gaps,
                               scale, numer, denom);
  const auto [image, depth, opacity, valid, kept] =
      render(s, at::Tensor(), at::Tensor(), planes, u, v, disparity, gaps, scale, numer, denom, last_delta, log_t_min, eps, false);
  return {image, depth, opacity, valid};
}

// Whether forward_pixel_major is vectorised for float32 in this build (AVX2 without AVX-512).
bool pixel_major_vectorised() {
#if defined(__AVX2__) && !defined(__AVX512F__)
  return true;
#else
  return false;
#endif
}

template <typename scalar_t>
struct Grads {
  const scalar_t *rgb, *depth, *opacity;                 // incoming: (B, 3, HW), (B, HW), (B, HW)
  scalar_t *plane_rgb, *plane_sigma, *u, *v, *scale, *denom, *plane_partials;  // outgoing (u … null without geometry)
  scalar_t* samples;  // scratch: the weight w and dL/dσ of every sample (gradient_offset)
  const scalar_t* kept;  // the forward's samples (kept_offset); null with geometry, which samples again
};

// The compositing gradient of one vector of target pixels, plane by plane far to near. With
// e_i = g_rgb · c_i + numer_i · dL/d(Σ w numer) and G = dL/dopacity: dL/dT_i = e_i − e_{i−1},
// dL/dT_D = −e_{D−1} − G, and dL/dτ_j = −Σ_{i>j} dL/dT_i · dT_i/dlogT_i.
template <typename scalar_t>
struct CompositingGradient {
  typedef typename Simd<scalar_t>::V V;
  V gr_r, gr_g, gr_b, g_depth, depth, g_wn, g_op, suffix{}, e_next{};

  // T_D the transmittance behind the farthest plane, weighted_numer Σ w numer of the vector.
  CompositingGradient(const Sizes& s, const Inputs<scalar_t>& in, const Grads<scalar_t>& gr, int64_t b, int64_t p0, V denom, V T_D,
                      V weighted_numer) {
    const int64_t HW = s.HW;
    gr_r = lanes(gr.rgb + b * 3 * HW, p0, HW);
    gr_g = lanes(gr.rgb + (b * 3 + 1) * HW, p0, HW);
    gr_b = lanes(gr.rgb + (b * 3 + 2) * HW, p0, HW);
    g_depth = lanes(gr.depth + b * HW, p0, HW);
    const V op = 1 - T_D, op_c = op < in.eps ? splat<V>(in.eps) : op;
    depth = weighted_numer / denom / op_c;
    g_wn = g_depth / (denom * op_c);  // dL/d(Σ w numer)
    g_op = lanes(gr.opacity + b * HW, p0, HW) + (op > in.eps ? -g_depth * depth / op_c : V{});
  }

  // dL/dτ_j of plane j (called for j = D − 1 … 0) from its R, G, B samples c and dT_{j+1}/dlogT
  // (T_{j+1}, 0 where the log-transmittance is clamped).
  V tau(bool last, const V* c, scalar_t numer, V T_grad) {
    const V e = gr_r * c[0] + gr_g * c[1] + gr_b * c[2] + g_wn * numer;
    suffix += T_grad * (last ? -e - g_op : e_next - e);  // += dL/dT_{j+1} · dT_{j+1}/dlogT
    e_next = e;
    return -suffix;
  }
};

// 1. Without the geometry's gradients (training's default), one vector of target pixels per task:
// the transmittances near to far for Σ w numer (read from what the forward kept, summed as the
// forward did), then the compositing gradient far to near, into gr.samples. A vector's kept samples
// are 16 KB in a row at 64 planes; the next vector's are prefetched a plane at a time (without it,
// this pass took about half as long again on the Zen 5 CPU, docs/benchmarks.md).
template <typename scalar_t>
void compositing_gradient_from_kept(const Sizes& s, const Inputs<scalar_t>& in, const Grads<scalar_t>& gr) {
  typedef typename Simd<scalar_t>::V V;
  constexpr int L = Simd<scalar_t>::L;
  const int64_t D = s.D, HW = s.HW;
  at::parallel_for(0, s.B * s.vectors, 1, [&](int64_t begin, int64_t end) {
    for (int64_t task = begin; task < end; ++task) {
      const int64_t b = task / s.vectors, vector = task % s.vectors, p0 = vector * L;
      const scalar_t* kept = gr.kept + kept_offset<scalar_t>(s, b, vector, 0);
      const auto behind = [&](int64_t j) {  // T_{j+1}, negated where clamped
        V t;
        std::memcpy(&t, kept + (4 * j + 3) * L, sizeof t);
        return t;
      };
      const auto magnitude = [](V t) { return t < 0 ? -t : t; };
      V weighted_numer{}, T = splat<V>(1);
      for (int64_t j = 0; j < D; ++j) {
        const V T_next = magnitude(behind(j));
        weighted_numer += (T - T_next) * in.numer[b * D + j];
        T = T_next;
      }
      const V scale = lanes(in.scale + b * HW, p0, HW);
      CompositingGradient<scalar_t> grad(s, in, gr, b, p0, lanes(in.denom + b * HW, p0, HW), T, weighted_numer);
      for (int64_t j = D - 1; j >= 0; --j) {
        const scalar_t* block = kept + 4 * j * L;
#if defined(__AVX2__)
        for (int64_t line = 0; line < int64_t(4 * L * sizeof(scalar_t)); line += 64) {
          _mm_prefetch(reinterpret_cast<const char*>(block + 4 * L * D) + line, _MM_HINT_T0);  // never faults
        }
#endif
        V c[3];
        std::memcpy(c, block, sizeof c);
        const V t = behind(j), T_front = j ? magnitude(behind(j - 1)) : splat<V>(1);
        const bool last = j == D - 1;
        const V g_tau = grad.tau(last, c, in.numer[b * D + j], t < 0 ? V{} : t);
        scalar_t* out = gr.samples + gradient_offset<scalar_t>(s, b, vector, j);
        store_streaming(out, T_front - magnitude(t));
        store_streaming(out + L, g_tau * plane_delta(s, in, b, j, scale));
      }
    }
#if defined(__AVX2__)
    _mm_sfence();  // the streaming stores are visible to the scatter pass's threads
#endif
  });
}

// 1. With the geometry's gradients, per tile of target-pixel vectors (kBackwardTile): the samples
// and their grid derivatives near to far (sampling the planes again: those need the taps'
// differences), then per vector the compositing gradient far to near, into gr.samples, the
// per-pixel gradients and per-vector partial sums of the per-plane ones.
template <typename scalar_t>
void compositing_gradient_resampled(const Sizes& s, const Inputs<scalar_t>& in, const Grads<scalar_t>& gr) {
  typedef typename Simd<scalar_t>::V V;
  constexpr int L = Simd<scalar_t>::L;
  const int64_t D = s.D, HW = s.HW;
  constexpr int64_t kTile = kBackwardTile;
  at::parallel_for(0, s.B * tiles_per_image<kTile>(s), 1, [&](int64_t begin, int64_t end) {
    // per vector of the tile and plane: T_{j+1}, dT_{j+1}/dlogT (0 where clamped), the 4 samples and their grid derivatives
    std::vector<V> T_tile(kTile * (D + 1)), T_grad_tile(kTile * (D + 1)), c_tile(kTile * 4 * D), cx_tile(kTile * 4 * D), cy_tile(kTile * 4 * D);
    for (int64_t task = begin; task < end; ++task) {
      const Tile<scalar_t, kTile> tile(s, in, task);
      const int64_t b = tile.b;
      V log_t[kTile] = {}, weighted_numer[kTile] = {};
      for (int64_t k = 0; k < tile.count; ++k) T_tile[k * (D + 1)] = splat<V>(1);
      for (int64_t j = 0; j < D; ++j) {  // the samples, plane by plane for the whole tile
        for (int64_t k = 0; k < tile.count; ++k) {
          const Pixels<scalar_t>& px = tile.px[k];
          V *T = &T_tile[k * (D + 1)], *T_grad = &T_grad_tile[k * (D + 1)], *c = &c_tile[k * 4 * D];
          const Taps<scalar_t> taps = px.sampling_taps(j);
          taps.on_path([&](auto path) {
            for (int ch = 0; ch < 4; ++ch) {
              taps.template sample<decltype(path)::value>(px.channel(j, ch), c[4 * j + ch], cx_tile[k * 4 * D + 4 * j + ch],
                                                          cy_tile[k * 4 * D + 4 * j + ch]);
            }
          });
          log_t[k] -= c[4 * j + 3] * px.delta(j);
          T[j + 1] = px.transmittance(log_t[k]);
          T_grad[j + 1] = log_t[k] < in.log_t_min ? V{} : T[j + 1];
          weighted_numer[k] += (T[j] - T[j + 1]) * in.numer[b * D + j];
        }
      }
      for (int64_t k = 0; k < tile.count; ++k) {  // then the compositing gradient, vector by vector
        const Pixels<scalar_t>& px = tile.px[k];
        const int64_t p0 = px.p0;
        const int n = px.n;
        const V scale = px.scale, denom = px.denom;
        const V *T = &T_tile[k * (D + 1)], *T_grad = &T_grad_tile[k * (D + 1)], *c = &c_tile[k * 4 * D];
        const V *cx = &cx_tile[k * 4 * D], *cy = &cy_tile[k * 4 * D];
        V valid{};
        for (int l = 0; l < n; ++l) valid[l] = 1;
        CompositingGradient<scalar_t> grad(s, in, gr, b, p0, denom, T[D], weighted_numer[k]);
        store(gr.denom + b * HW + p0, -grad.g_depth * grad.depth / denom, n);

        scalar_t* partial = gr.plane_partials + (b * s.vectors + tile.v0 + k) * 2 * D;  // dL/dgaps, then dL/dnumer
        V g_scale{}, gux{}, guy{}, gvx{}, gvy{};
        for (int64_t j = D - 1; j >= 0; --j) {
          const bool last = j == D - 1;
          const scalar_t d = in.disparity[b * D + j], gap = last ? 0 : in.gaps[b * D + j];
          const V* cj = &c[4 * j];
          const V g_tau = grad.tau(last, cj, in.numer[b * D + j], T_grad[j + 1]), w = T[j] - T[j + 1];
          const V g_sample[4] = {w * grad.gr_r, w * grad.gr_g, w * grad.gr_b, g_tau * px.delta(j)};
          scalar_t* block = gr.samples + gradient_offset<scalar_t>(s, b, p0 / L, j);
          store_streaming(block, w);
          store_streaming(block + L, g_sample[3]);
          scalar_t g_gap = 0, g_numer = 0;
          const V g_gap_lanes = valid * g_tau * cj[3] * scale, g_numer_lanes = valid * w * grad.g_wn;
          for (int l = 0; l < L; ++l) {
            g_gap += g_gap_lanes[l];
            g_numer += g_numer_lanes[l];
          }
          partial[j] = last ? 0 : g_gap;
          partial[D + j] = g_numer;
          g_scale += g_tau * cj[3] * gap;
          V gx{}, gy{};
          for (int ch = 0; ch < 4; ++ch) {
            gx += g_sample[ch] * cx[4 * j + ch];
            gy += g_sample[ch] * cy[4 * j + ch];
          }
          gux += gx;
          guy += gy;
          gvx += d * gx;
          gvy += d * gy;
        }
        store(gr.scale + b * HW + p0, g_scale, n);
        store(gr.u + (b * HW + p0) * 2, gux, n, 2, 0);
        store(gr.u + (b * HW + p0) * 2, guy, n, 2, 1);
        store(gr.v + (b * HW + p0) * 2, gvx, n, 2, 0);
        store(gr.v + (b * HW + p0) * 2, gvy, n, 2, 1);
      }
    }
#if defined(__AVX2__)
    _mm_sfence();  // the streaming stores are visible to the scatter pass's threads
#endif
  });
}

// A plane's gradient from acc (pixel p's 4 channels at acc[4p]) into its planar R, G, B planes (rgb,
// 3 x HW) and σ plane, past the caches where it can (this pass does not read them again; cached
// stores were 4–8 ms slower at 256², 64 planes, batch 4 on the Zen 5 CPU). With AVX-512 (float),
// 16 pixels at a time are transposed by permutes.
template <typename scalar_t>
void write_planar(const scalar_t* acc, int64_t HW, scalar_t* rgb, scalar_t* sigma) {
  int64_t p = 0;
#if defined(__AVX512F__)
  if constexpr (std::is_same_v<scalar_t, float>) {
    const __m512i even = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
    const __m512i odd = _mm512_add_epi32(even, _mm512_set1_epi32(1));
    const auto out = [](float* x, __m512 value) {
      Simd<float>::V v;
      std::memcpy(&v, &value, sizeof v);
      store_streaming(x, v);
    };
    for (; p + 16 <= HW; p += 16) {
      const float* a = acc + 4 * p;
      const __m512 q0 = _mm512_loadu_ps(a), q1 = _mm512_loadu_ps(a + 16), q2 = _mm512_loadu_ps(a + 32), q3 = _mm512_loadu_ps(a + 48);
      const __m512 rb0 = _mm512_permutex2var_ps(q0, even, q1), gs0 = _mm512_permutex2var_ps(q0, odd, q1);  // R B … and G σ … of pixels 0-7
      const __m512 rb1 = _mm512_permutex2var_ps(q2, even, q3), gs1 = _mm512_permutex2var_ps(q2, odd, q3);  // of pixels 8-15
      out(rgb + p, _mm512_permutex2var_ps(rb0, even, rb1));
      out(rgb + HW + p, _mm512_permutex2var_ps(gs0, even, gs1));
      out(rgb + 2 * HW + p, _mm512_permutex2var_ps(rb0, odd, rb1));
      out(sigma + p, _mm512_permutex2var_ps(gs0, odd, gs1));
    }
  }
#endif
  for (; p < HW; ++p) {
    for (int ch = 0; ch < 3; ++ch) rgb[ch * HW + p] = acc[4 * p + ch];
    sigma[p] = acc[4 * p + 3];
  }
}

// 2. One plane per task: the planes' gradients, scattering the sample gradients (read in order,
// gradient_offset) through the bilinear taps.
template <typename scalar_t>
void plane_gradients(const Sizes& s, const Inputs<scalar_t>& in, const Grads<scalar_t>& gr) {
  typedef typename Simd<scalar_t>::V V;
  constexpr int L = Simd<scalar_t>::L;
  const int64_t D = s.D, HW = s.HW;
  at::parallel_for(0, s.B * D, 1, [&](int64_t begin, int64_t end) {
    std::vector<scalar_t> acc(4 * HW);  // the plane's gradient, channels interleaved
    for (int64_t task = begin; task < end; ++task) {
      const int64_t b = task / D, j = task % D;
      const scalar_t* g_rgb_image = gr.rgb + b * 3 * HW;
      std::fill(acc.begin(), acc.end(), scalar_t(0));
      Scatter<scalar_t> scatter(acc.data(), s.W);
      for (int64_t p0 = 0; p0 < HW; p0 += L) {
        const Pixels<scalar_t> px(s, in, b, p0);
        const scalar_t* block = gr.samples + gradient_offset<scalar_t>(s, b, p0 / L, j);
        V w, g_sigma;
        std::memcpy(&w, block, sizeof w);
        std::memcpy(&g_sigma, block + L, sizeof g_sigma);
        const V g[4] = {w * lanes(g_rgb_image, p0, HW), w * lanes(g_rgb_image + HW, p0, HW), w * lanes(g_rgb_image + 2 * HW, p0, HW), g_sigma};
        scatter.add(px.taps(j), g, px.n);
      }
      scatter.flush();
      write_planar(acc.data(), HW, gr.plane_rgb + task * 3 * HW, gr.plane_sigma + task * HW);
    }
#if defined(__AVX2__)
    _mm_sfence();  // the streaming stores are visible to the threads that read the gradients
#endif
  });
}

std::vector<at::Tensor> backward(
    const at::Tensor& rgb, const at::Tensor& sigma, const at::Tensor& u, const at::Tensor& v, const at::Tensor& disparity,
    const at::Tensor& gaps, const at::Tensor& scale, const at::Tensor& numer, const at::Tensor& denom, const at::Tensor& g_image,
    const at::Tensor& g_depth, const at::Tensor& g_opacity, const std::optional<at::Tensor>& kept, double last_delta, double log_t_min,
    double eps, bool geometry) {
  const Sizes s = check_inputs(rgb, sigma, u, v, disparity, gaps, scale, numer, denom);
  TORCH_CHECK(g_image.is_contiguous() && g_depth.is_contiguous() && g_opacity.is_contiguous(), "gradients must be contiguous");
  if (!geometry) {
    TORCH_CHECK(kept.has_value() && kept->defined(),
                "warp_composite backward: without the geometry's gradients it reads the samples of forward(..., keep=true)");
    const int64_t L = rgb.scalar_type() == at::kDouble ? Simd<double>::L : Simd<float>::L;
    TORCH_CHECK(kept->sizes() == at::IntArrayRef({s.B, s.vectors, s.D, 4, L}) && kept->scalar_type() == rgb.scalar_type() && kept->is_contiguous(),
                "warp_composite backward: the kept samples must be the forward's (", s.B, ", ", s.vectors, ", ", s.D, ", 4, ", L,
                ") tensor of the planes' dtype, got ", kept->sizes());
  }
  at::Tensor g_rgb = at::empty_like(rgb), g_sigma = at::empty_like(sigma);
  const auto per_ray = [&](const at::Tensor& x) { return geometry ? at::empty_like(x) : at::Tensor(); };
  at::Tensor g_u = per_ray(u), g_v = per_ray(v), g_scale = per_ray(scale), g_denom = per_ray(denom);
  at::Tensor partials = geometry ? at::empty({s.B, s.vectors, 2, s.D}, rgb.options()) : at::Tensor();
  AT_DISPATCH_FLOATING_TYPES(rgb.scalar_type(), "warp_composite_backward", [&] {
    const auto ptr = [](const at::Tensor& x) { return x.defined() ? x.data_ptr<scalar_t>() : nullptr; };
    const at::Tensor g_samples = at::empty({s.B, s.D, s.vectors, 2, Simd<scalar_t>::L}, rgb.options());  // gradient_offset
    const Grads<scalar_t> grads{g_image.data_ptr<scalar_t>(), g_depth.data_ptr<scalar_t>(), g_opacity.data_ptr<scalar_t>(),
                                g_rgb.data_ptr<scalar_t>(), g_sigma.data_ptr<scalar_t>(), ptr(g_u), ptr(g_v), ptr(g_scale),
                                ptr(g_denom), ptr(partials), g_samples.data_ptr<scalar_t>(),
                                geometry ? nullptr : kept->data_ptr<scalar_t>()};
    const Inputs<scalar_t> in = pointers<scalar_t>(rgb, sigma, at::Tensor(), u, v, disparity, gaps, scale, numer, denom, last_delta, log_t_min, eps);
    // Gradients of sum(g_rgb * rgb) + sum(g_depth * depth) + sum(g_opacity * opacity); without
    // `geometry` only the planes' (the grid derivatives of the samples, the per-pixel and the
    // per-plane gradients are skipped, and their outputs are not written).
    if (geometry) {
      compositing_gradient_resampled(s, in, grads);
    } else {
      compositing_gradient_from_kept(s, in, grads);
    }
    plane_gradients(s, in, grads);
  });
  if (!geometry) return {g_rgb, g_sigma};
  const at::Tensor per_plane = partials.sum(1);  // (B, 2, D)
  return {g_rgb, g_sigma, g_u, g_v, per_plane.select(1, 0).contiguous(), g_scale, per_plane.select(1, 1).contiguous(), g_denom};
}

}  // namespace

TORCH_LIBRARY(mononerf_render, m) {
  m.def("forward", &forward);
  m.def("backward", &backward);
  m.def("forward_pixel_major", &forward_pixel_major);
  m.def("pixel_major_vectorised", &pixel_major_vectorised);
}
