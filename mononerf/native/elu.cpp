// In-place ELU (alpha 1) of a float32 or bfloat16 CPU tensor: x for x > 0, expm1(x) otherwise.
//
// The MPI decoder applies it after every convolution. ATen's elu_ computes expm1 through its
// vector library, whose AVX-512 code runs at about 6 ns per element on 2 threads of an AMD Zen 4
// (1.2 ns with its AVX2 code): about 40 % of the decoder's forward pass there; on bfloat16 (bf16
// autocast) about 5 ns per element on 2 threads of an AMD Zen 5, two thirds of the bf16 decoder's
// forward. This loop computes it with simd.h in one pass (0.4–0.6 ns per float32 element, 0.2 ns
// per bfloat16 one), within 2 ulp of std::expm1. bfloat16 elements are widened to float32 (exact)
// and the result is rounded to the nearest bfloat16, ties to even, as ATen rounds its float32
// result (by hand: ATen's vectorised converters belong to its per-instruction-set kernels, not to
// its extension API). NaN stays NaN, −0 stays −0, and x < −87 gives −1 (the float nearest to
// expm1(x)). The gradient stays ATen's elu_backward (layers.py), which runs at the memory's pace.
#include <ATen/ATen.h>
#include <ATen/Parallel.h>
#include <torch/library.h>

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <type_traits>

#include "simd.h"

namespace {

constexpr int L = mononerf::Simd<float>::L;
typedef mononerf::Simd<float>::V V;
typedef uint32_t Bits __attribute__((vector_size(4 * L)));      // the float32 lanes' bits
typedef uint16_t Bf16Bits __attribute__((vector_size(2 * L)));  // L bfloat16 values' bits

inline V elu(V x) {
  const V lowest = V{} - 87.0f, zero{};
  const V negative = mononerf::expm1(x < lowest ? lowest : (x > zero ? zero : x));
  return x >= zero || x != x ? x : negative;  // x itself for x ≥ 0 (−0 included) and NaN
}

// bfloat16 is the upper half of a float32: widening is exact; narrowing rounds to nearest, ties to
// even (the values here are finite or NaN passed through, whose lower half is 0: no carry).
inline V widen(Bf16Bits h) {
  const Bits bits = __builtin_convertvector(h, Bits) << 16;
  V v;
  std::memcpy(&v, &bits, sizeof v);
  return v;
}
inline Bf16Bits narrow(V v) {
  Bits bits;
  std::memcpy(&bits, &v, sizeof bits);
  bits += 0x7FFFu + ((bits >> 16) & 1u);
  return __builtin_convertvector(bits >> 16, Bf16Bits);
}

// ELU of the n elements from data in place, element type float or bfloat16 (as its bits, uint16_t).
template <typename element_t>
void elu_in_place(element_t* data, int64_t n) {
  typedef typename std::conditional<std::is_same_v<element_t, float>, V, Bf16Bits>::type Stored;
  at::parallel_for(0, (n + L - 1) / L, 4096, [&](int64_t begin, int64_t end) {
    for (int64_t vector = begin; vector < end; ++vector) {
      element_t* p = data + vector * L;
      const size_t size = sizeof(element_t) * std::min<int64_t>(L, n - vector * L);
      Stored stored{};
      std::memcpy(&stored, p, size);
      if constexpr (std::is_same_v<element_t, float>) {
        stored = elu(stored);
      } else {
        stored = narrow(elu(widen(stored)));
      }
      std::memcpy(p, &stored, size);
    }
  });
}

// Applies ELU to every element of a dense tensor in place (any memory format: a dense tensor's
// elements fill numel() consecutive elements from its data pointer).
at::Tensor elu_(at::Tensor x) {
  const bool bf16 = x.scalar_type() == at::kBFloat16;
  TORCH_CHECK(x.device().is_cpu() && (x.scalar_type() == at::kFloat || bf16) && x.is_non_overlapping_and_dense(),
              "mononerf_nn::elu_: expects a dense float32 or bfloat16 CPU tensor, got ", x.scalar_type(), " on ", x.device(),
              " with strides ", x.strides());
  if (bf16) {
    elu_in_place(reinterpret_cast<uint16_t*>(x.data_ptr<at::BFloat16>()), x.numel());
  } else {
    elu_in_place(x.data_ptr<float>(), x.numel());
  }
  return x;
}

}  // namespace

TORCH_LIBRARY(mononerf_nn, m) { m.def("elu_(Tensor(a!) x) -> Tensor(a!)", &elu_); }
