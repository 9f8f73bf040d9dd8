// In-place ELU (alpha 1) of a float32 CPU tensor: x for x > 0, expm1(x) otherwise.
//
// The MPI decoder applies it after every convolution. ATen's elu_ computes expm1 through its
// vector library, whose AVX-512 code runs at about 6 ns per element on 2 threads of an AMD Zen 4
// (1.2 ns with its AVX2 code): about 40 % of the decoder's forward pass there. This loop computes
// it with simd.h in one pass (0.4–0.6 ns per element), within 2 ulp of std::expm1. NaN stays
// NaN, −0 stays −0, and x < −87 gives −1 (the float nearest to expm1(x)). The gradient stays ATen's
// elu_backward (layers.py), which runs at the memory's pace.
#include <ATen/ATen.h>
#include <ATen/Parallel.h>
#include <torch/library.h>

#include <algorithm>
#include <cstdint>
#include <cstring>

#include "simd.h"

namespace {

constexpr int L = mononerf::Simd<float>::L;
typedef mononerf::Simd<float>::V V;

inline V elu(V x) {
  const V lowest = V{} - 87.0f, zero{};
  const V negative = mononerf::expm1(x < lowest ? lowest : (x > zero ? zero : x));
  return x >= zero || x != x ? x : negative;  // x itself for x ≥ 0 (−0 included) and NaN
}

// Applies ELU to every element of a dense tensor in place (any memory format: a dense tensor's
// elements fill numel() consecutive floats from its data pointer).
at::Tensor elu_(at::Tensor x) {
  TORCH_CHECK(x.device().is_cpu() && x.scalar_type() == at::kFloat && x.is_non_overlapping_and_dense(),
              "mononerf_nn::elu_: expects a dense float32 CPU tensor, got ", x.scalar_type(), " on ", x.device(), " with strides ", x.strides());
  float* data = x.data_ptr<float>();
  const int64_t n = x.numel();
  at::parallel_for(0, (n + L - 1) / L, 4096, [&](int64_t begin, int64_t end) {
    for (int64_t vector = begin; vector < end; ++vector) {
      float* p = data + vector * L;
      const size_t size = sizeof(float) * std::min<int64_t>(L, n - vector * L);
      V v{};
      std::memcpy(&v, p, size);
      v = elu(v);
      std::memcpy(p, &v, size);
    }
  });
  return x;
}

}  // namespace

TORCH_LIBRARY(mononerf_nn, m) { m.def("elu_(Tensor(a!) x) -> Tensor(a!)", &elu_); }
