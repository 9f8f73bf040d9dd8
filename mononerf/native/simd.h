// What the C++ CPU operators share: SIMD vector types of the register width (GCC/Clang vector
// extensions) and the vectorised exp / expm1 of float vectors.
#pragma once

#include <cstdint>
#include <cstring>

namespace mononerf {

// Simd<scalar_t>::L lanes of scalar_t (V) and of int32 (I, e.g. pixel offsets): 64 bytes with
// AVX-512 (16 floats or 8 doubles), 32 bytes otherwise (wider vectors than the registers spill).
template <typename scalar_t>
struct Simd {
#if defined(__AVX512F__)
  static constexpr int bytes = 64;
#else
  static constexpr int bytes = 32;
#endif
  static constexpr int L = bytes / sizeof(scalar_t);
  typedef scalar_t V __attribute__((vector_size(bytes)));
  typedef int32_t I __attribute__((vector_size(4 * L)));
};

// exp and expm1 of a float vector by range reduction, x = n ln2 + r with |r| ≤ ln2 / 2, and the
// Cephes expf polynomial, exp(r) − 1 = r + r² P(r). Within 2 ulp of std::exp / std::expm1 for
// −87 ≤ x ≤ 0 (callers clamp; 2^n is built from its exponent bits).
typedef Simd<float>::V FloatV;

// expm1(r) of the reduced argument, and 2^n: exp(x) = 2^n (q + 1), expm1(x) = 2^n q + (2^n − 1).
inline FloatV exp_reduced(FloatV x, FloatV& two_n) {
  typedef Simd<float>::I I;
  const FloatV t = x * 1.44269504088896341f + 0.5f;
  I n = __builtin_convertvector(t, I);          // truncation toward 0 ...
  n += __builtin_convertvector(n, FloatV) > t;  // ... to floor (a true comparison is −1)
  const FloatV nf = __builtin_convertvector(n, FloatV);
  const FloatV r = x - nf * 0.693359375f + nf * 2.12194440e-4f;
  FloatV p = r * 1.9875691500e-4f + 1.3981999507e-3f;
  p = p * r + 8.3334519073e-3f;
  p = p * r + 4.1665795894e-2f;
  p = p * r + 1.6666665459e-1f;
  p = p * r + 5.0000001201e-1f;
  const I bits = (n + 127) << 23;
  std::memcpy(&two_n, &bits, sizeof two_n);
  return p * r * r + r;
}

inline FloatV exp(FloatV x) {
  FloatV two_n;
  const FloatV q = exp_reduced(x, two_n);
  return (q + 1.0f) * two_n;
}

// expm1 without the cancellation of exp(x) − 1 near 0 (relative error ≤ 2 ulp there too).
inline FloatV expm1(FloatV x) {
  FloatV two_n;
  const FloatV q = exp_reduced(x, two_n);
  return two_n * q + (two_n - 1.0f);
}

}  // namespace mononerf
