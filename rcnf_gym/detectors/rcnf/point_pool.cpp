// RCPQNet's per-point layer, mean_n relu(x_n W^T + b + f), fused into one pass over the points.
//
// x (F, N, 2), weight (H, 2), bias (H), frame (F, H) or an empty tensor for none; contiguous,
// float32 or float64, on the CPU, H a multiple of two vectors (16 float32 with AVX). The forward
// pass keeps no activation and the backward pass recomputes each point's pre-activation, so neither
// writes an (F, N, H) tensor. point_pool.py builds this file on first use
// (torch.utils.cpp_extension) and uses its Python chunks for every other case, or without a compiler.
#include <torch/extension.h>

#include <ATen/Parallel.h>

#include <algorithm>
#include <vector>

namespace {

#ifdef __AVX__
constexpr int kVectorBytes = 32;
#else
constexpr int kVectorBytes = 16;
#endif

// GCC's vector types: eight float32 lanes with AVX, four without. The kernels take hidden units in
// blocks of two vectors, whose bias and weights stay in registers while the loop runs over the points.
template <typename T>
struct Lanes {
  typedef T V __attribute__((vector_size(kVectorBytes)));
  static constexpr int64_t kLanes = kVectorBytes / sizeof(T);
  static V load(const T* p) {
    V v;
    __builtin_memcpy(&v, p, sizeof(V));
    return v;
  }
  static void store(T* p, V v) { __builtin_memcpy(p, &v, sizeof(V)); }
  static T sum(V v) {
    T s = T(0);
    for (int64_t k = 0; k < kLanes; ++k) s += v[k];
    return s;
  }
};

// One block of two vectors of hidden units [h0, h0 + 2 lanes) for frame f: the bias plus the
// per-frame term, and the weights of both point coordinates, held in registers.
template <typename T>
struct Block {
  using L = Lanes<T>;
  using V = typename L::V;
  static constexpr int64_t kL = L::kLanes;
  V b0, b1, w00, w01, w10, w11;

  Block(const T* wt, const T* bias, const T* frame, int64_t f, int64_t h0, int64_t H)
      : b0(L::load(bias + h0)),
        b1(L::load(bias + h0 + kL)),
        w00(L::load(wt + h0)),
        w01(L::load(wt + h0 + kL)),
        w10(L::load(wt + H + h0)),
        w11(L::load(wt + H + h0 + kL)) {
    if (frame) {
      b0 += L::load(frame + f * H + h0);
      b1 += L::load(frame + f * H + h0 + kL);
    }
  }
  // The pre-activation of the point (x0, x1) on both vectors.
  void pre(T x0, T x1, V& p0, V& p1) const {
    p0 = b0 + x0 * w00 + x1 * w10;
    p1 = b1 + x0 * w01 + x1 * w11;
  }
};

template <typename T>
void forward_fast(const T* x, const T* wt, const T* bias, const T* frame, T* out, int64_t begin,
                  int64_t end, int64_t N, int64_t H) {
  using L = Lanes<T>;
  using V = typename L::V;
  constexpr int64_t kL = L::kLanes;
  const V zero = {};
  const T inv_n = T(1) / T(N);
  for (int64_t f = begin; f < end; ++f) {
    const T* xf = x + f * N * 2;
    for (int64_t h0 = 0; h0 < H; h0 += 2 * kL) {
      const Block<T> block(wt, bias, frame, f, h0, H);
      V a0 = zero, a1 = zero;
      for (int64_t n = 0; n < N; ++n) {
        V p0, p1;
        block.pre(xf[2 * n], xf[2 * n + 1], p0, p1);
        a0 += p0 > zero ? p0 : zero;
        a1 += p1 > zero ? p1 : zero;
      }
      L::store(out + f * H + h0, a0 * inv_n);
      L::store(out + f * H + h0 + kL, a1 * inv_n);
    }
  }
}

// scratch: 2 N vectors. grad_wt (2, H) is added to; grad_x and grad_frame rows are written.
template <typename T>
void backward_fast(const T* x, const T* wt, const T* bias, const T* frame, const T* grad_out,
                   T* grad_x, T* grad_frame, T* grad_wt, int64_t begin, int64_t end, int64_t N,
                   int64_t H, typename Lanes<T>::V* scratch) {
  using L = Lanes<T>;
  using V = typename L::V;
  constexpr int64_t kL = L::kLanes;
  const V zero = {};
  const T inv_n = T(1) / T(N);
  for (int64_t f = begin; f < end; ++f) {
    const T* xf = x + f * N * 2;
    for (int64_t i = 0; i < 2 * N; ++i) scratch[i] = zero;
    for (int64_t h0 = 0; h0 < H; h0 += 2 * kL) {
      const Block<T> block(wt, bias, frame, f, h0, H);
      const V g0 = L::load(grad_out + f * H + h0) * inv_n;
      const V g1 = L::load(grad_out + f * H + h0 + kL) * inv_n;
      V gf0 = zero, gf1 = zero, gw00 = zero, gw01 = zero, gw10 = zero, gw11 = zero;
      for (int64_t n = 0; n < N; ++n) {
        const T x0 = xf[2 * n], x1 = xf[2 * n + 1];
        V p0, p1;
        block.pre(x0, x1, p0, p1);
        // relu's backward: the pooled gradient where the pre-activation is positive
        const V m0 = p0 > zero ? g0 : zero, m1 = p1 > zero ? g1 : zero;
        gf0 += m0;
        gf1 += m1;
        gw00 += x0 * m0;
        gw01 += x0 * m1;
        gw10 += x1 * m0;
        gw11 += x1 * m1;
        scratch[2 * n] += m0 * block.w00 + m1 * block.w01;
        scratch[2 * n + 1] += m0 * block.w10 + m1 * block.w11;
      }
      L::store(grad_frame + f * H + h0, gf0);
      L::store(grad_frame + f * H + h0 + kL, gf1);
      L::store(grad_wt + h0, L::load(grad_wt + h0) + gw00);
      L::store(grad_wt + h0 + kL, L::load(grad_wt + h0 + kL) + gw01);
      L::store(grad_wt + H + h0, L::load(grad_wt + H + h0) + gw10);
      L::store(grad_wt + H + h0 + kL, L::load(grad_wt + H + h0 + kL) + gw11);
    }
    if (grad_x) {
      for (int64_t i = 0; i < 2 * N; ++i) grad_x[f * N * 2 + i] = L::sum(scratch[i]);
    }
  }
}

void check(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias,
           const torch::Tensor& frame) {
  TORCH_CHECK(x.dim() == 3 && x.size(2) == 2 && weight.dim() == 2 && weight.size(1) == 2 &&
                  bias.dim() == 1 && bias.size(0) == weight.size(0),
              "pooled_relu_linear kernel: expected x (F, N, 2), weight (H, 2), bias (H); got ",
              x.sizes(), ", ", weight.sizes(), ", ", bias.sizes());
  TORCH_CHECK(frame.numel() == 0 || (frame.dim() == 2 && frame.size(0) == x.size(0) &&
                                     frame.size(1) == weight.size(0)),
              "pooled_relu_linear kernel: expected frame (F, H) = (", x.size(0), ", ",
              weight.size(0), ") or empty; got ", frame.sizes());
  TORCH_CHECK(x.scalar_type() == at::kFloat || x.scalar_type() == at::kDouble,
              "pooled_relu_linear kernel: expected float32 or float64, got ", x.scalar_type());
  for (const auto* t : {&x, &weight, &bias, &frame}) {
    TORCH_CHECK(t->device().is_cpu() && t->is_contiguous() && t->scalar_type() == x.scalar_type(),
                "pooled_relu_linear kernel: every tensor must be contiguous, on the CPU, of x's dtype");
  }
}

// The width the kernel takes for a dtype: a multiple of this (two vectors).
int64_t width_multiple(bool is_double) {
  return 2 * (is_double ? Lanes<double>::kLanes : Lanes<float>::kLanes);
}

// Blocks of frames, one per thread at most, each with at least `grain` frames.
std::vector<int64_t> blocks(int64_t frames, int64_t grain) {
  const int64_t threads = std::max<int64_t>(1, at::get_num_threads());
  const int64_t count = std::max<int64_t>(1, std::min(threads, frames / grain));
  std::vector<int64_t> edges(count + 1);
  for (int64_t i = 0; i <= count; ++i) edges[i] = frames * i / count;
  return edges;
}

}  // namespace

torch::Tensor pooled_forward(torch::Tensor x, torch::Tensor weight, torch::Tensor bias,
                             torch::Tensor frame) {
  check(x, weight, bias, frame);
  const int64_t F = x.size(0), N = x.size(1), H = weight.size(0);
  TORCH_CHECK(H % width_multiple(x.scalar_type() == at::kDouble) == 0,
              "pooled_relu_linear kernel: width ", H, " is not a multiple of ",
              width_multiple(x.scalar_type() == at::kDouble));
  auto out = torch::empty({F, H}, x.options());
  auto wt = weight.t().contiguous();
  AT_DISPATCH_FLOATING_TYPES(x.scalar_type(), "pooled_forward", [&] {
    const scalar_t* fr = frame.numel() ? frame.data_ptr<scalar_t>() : nullptr;
    at::parallel_for(0, F, 16, [&](int64_t begin, int64_t end) {
      forward_fast<scalar_t>(x.data_ptr<scalar_t>(), wt.data_ptr<scalar_t>(),
                             bias.data_ptr<scalar_t>(), fr, out.data_ptr<scalar_t>(), begin, end, N,
                             H);
    });
  });
  return out;
}

// Returns grad_x (empty unless need_x), grad_weight (H, 2), grad_bias (H) and grad_frame (F, H).
std::vector<torch::Tensor> pooled_backward(torch::Tensor grad_out, torch::Tensor x,
                                           torch::Tensor weight, torch::Tensor bias,
                                           torch::Tensor frame, bool need_x) {
  check(x, weight, bias, frame);
  grad_out = grad_out.contiguous();
  const int64_t F = x.size(0), N = x.size(1), H = weight.size(0);
  TORCH_CHECK(grad_out.sizes() == torch::IntArrayRef({F, H}) &&
                  grad_out.scalar_type() == x.scalar_type(),
              "pooled_relu_linear kernel: expected grad_out (", F, ", ", H, "); got ",
              grad_out.sizes());
  TORCH_CHECK(H % width_multiple(x.scalar_type() == at::kDouble) == 0,
              "pooled_relu_linear kernel: width ", H, " is not a multiple of ",
              width_multiple(x.scalar_type() == at::kDouble));
  auto grad_x = need_x ? torch::empty_like(x) : torch::empty({0}, x.options());
  auto grad_frame = torch::empty({F, H}, x.options());
  const auto edges = blocks(F, 16);
  const int64_t count = static_cast<int64_t>(edges.size()) - 1;
  auto partial_wt = torch::zeros({count, 2, H}, x.options());  // one (2, H) share per block
  auto wt = weight.t().contiguous();
  AT_DISPATCH_FLOATING_TYPES(x.scalar_type(), "pooled_backward", [&] {
    const scalar_t* fr = frame.numel() ? frame.data_ptr<scalar_t>() : nullptr;
    scalar_t* gx = need_x ? grad_x.data_ptr<scalar_t>() : nullptr;
    at::parallel_for(0, count, 1, [&](int64_t first, int64_t last) {
      std::vector<typename Lanes<scalar_t>::V> scratch(2 * N);
      for (int64_t i = first; i < last; ++i) {
        backward_fast<scalar_t>(x.data_ptr<scalar_t>(), wt.data_ptr<scalar_t>(),
                                bias.data_ptr<scalar_t>(), fr, grad_out.data_ptr<scalar_t>(), gx,
                                grad_frame.data_ptr<scalar_t>(),
                                partial_wt.data_ptr<scalar_t>() + i * 2 * H, edges[i], edges[i + 1],
                                N, H, scratch.data());
      }
    });
  });
  auto grad_weight = partial_wt.sum(0).t().contiguous();
  return {grad_x, grad_weight, grad_frame.sum(0), grad_frame};
}

void bind_folded_flow(pybind11::module_& m);  // folded_flow.cpp

PYBIND11_MODULE(TORCH_EXTENSION_NAME, m) {
  bind_folded_flow(m);
  m.def("forward", &pooled_forward, "mean over points of relu(x W^T + b + f)");
  m.def("backward", &pooled_backward, "its gradients, recomputing the activation");
  m.def("width_multiple", &width_multiple, "the width the kernel takes is a multiple of this");
}
