// exp and expm1 of a float SIMD vector (GCC/Clang vector extensions): range reduction x = n ln2 + r,
// |r| ≤ ln2 / 2, and the Cephes expf polynomial, exp(r) − 1 = r + r² P(r). Within 2 ulp of
// std::exp / std::expm1 for −87 ≤ x ≤ 0 (callers clamp; 2^n is built from its exponent bits).
#pragma once

#include <cstring>

namespace mononerf {

// expm1(r) for the reduced argument, and 2^n: exp(x) = 2^n (q + 1), expm1(x) = 2^n q + (2^n − 1).
template <typename V, typename I>
inline V exp_reduced(V x, V& two_n) {
  const V t = x * 1.44269504088896341f + 0.5f;
  I n = __builtin_convertvector(t, I);     // truncation toward 0 ...
  n += __builtin_convertvector(n, V) > t;  // ... to floor (a true comparison is −1)
  const V nf = __builtin_convertvector(n, V);
  const V r = x - nf * 0.693359375f + nf * 2.12194440e-4f;
  V p = r * 1.9875691500e-4f + 1.3981999507e-3f;
  p = p * r + 8.3334519073e-3f;
  p = p * r + 4.1665795894e-2f;
  p = p * r + 1.6666665459e-1f;
  p = p * r + 5.0000001201e-1f;
  const I bits = (n + 127) << 23;
  std::memcpy(&two_n, &bits, sizeof two_n);
  return p * r * r + r;
}

template <typename V, typename I>
inline V exp(V x) {
  V two_n;
  const V q = exp_reduced<V, I>(x, two_n);
  return (q + 1.0f) * two_n;
}

// expm1 without the cancellation of exp(x) − 1 near 0 (relative error ≤ 2 ulp there too).
template <typename V, typename I>
inline V expm1(V x) {
  V two_n;
  const V q = exp_reduced<V, I>(x, two_n);
  return two_n * q + (two_n - 1.0f);
}

}  // namespace mononerf
