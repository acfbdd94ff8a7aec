// The inference form of an RC-NF flow (inference.py's FoldedNLL) as one C++ loop per window.
//
// At batch 1 the folded flow is about 500 small operations; through ONNX Runtime or TorchScript
// each costs a dispatch, more than its arithmetic. Here a window is scored with no dispatch at all:
// plain loops over float32 buffers that the compiler vectorises, with vectorisable exp and tanh.
// Each function mirrors a piece of inference.py, named after it; every matrix is row-major and
// every weight an (in, out) matrix. point_pool.cpp's module binds it (bind_folded_flow) as
// FoldedFlow(dims, params).nll(x, s, tau); native.py packs the parameters.
#include <torch/extension.h>

#include <ATen/Parallel.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <stdexcept>
#include <string>
#include <vector>

namespace rcnf {

// The sizes and switches of a folded flow, in the order native.py packs them.
struct FlowDims {
  int64_t window, num_points, steps, hidden, heads, streams, n_b, n_t, state_dim, encoder_layers;
  bool robot_state, task_embedding, shape_branch, positional_branch;
  bool block_gru;  // the GRU's weights block-diagonal by stream (MultiStreamGRU keeps them so)
};

constexpr int kDims = 15;  // the length of the dims vector FoldedFlow takes

// One pre-norm Transformer block (inference.py's FoldedBlock); weights as (in, out) matrices.
struct BlockWeights {
  const float *norm1_w = nullptr, *norm1_b = nullptr;  // unused by the cross block
  float eps1 = 0, eps2 = 0;
  const float *in_w, *in_b, *out_w, *out_b, *norm2_w, *norm2_b, *fc1_w, *fc1_b, *fc2_w, *fc2_b;
};

struct StepWeights {
  // the first per-point layers: of the shape branch (2, H) and the positional one (2, H) over a
  // point's coordinates, the positional one's per-frame columns (3, H), both biases (S*H)
  const float *shape_w = nullptr, *pos_w = nullptr, *frame_w = nullptr, *point_b;
  const float *mix, *shift, *gru_wih, *gru_bih, *gru_whh, *gru_bhh;
  const float *memory_embed, *token_mix, *head_w, *head_b;
  std::vector<BlockWeights> encoder;
  BlockWeights cross;
};

class FoldedFlow {
 public:
  // `params`: every constant of the folded flow, flat, in the order native.py's `pack` writes
  // them; its length is checked against `dims` (std::invalid_argument on a mismatch).
  FoldedFlow(const std::vector<int64_t>& dims, const float* params, int64_t count);

  // -log p(x | s, tau) / (T * N * 2) of one window: x (T, N, 2), s (T, state_dim), tau (T).
  float nll(const float* x, const float* s, const float* tau) const;

  const FlowDims& dims() const { return d_; }

 private:
  // out (rows, 3SH) = in (rows, SH) @ w (SH, 3SH) + bias: a GRU's input or hidden product
  void gru_product(const float* w, const float* bias, const float* in, int64_t rows, float* out) const;

  FlowDims d_;
  std::vector<float> params_;
  float scale_bound_ = 0, ln_eps_ = 0;
  double constant_ = 0, event_dim_ = 0;
  int64_t scratch_size_ = 0;
  int64_t L_max() const {  // the longest token sequence a block sees
    const int64_t memory = d_.n_b * d_.streams;
    return memory > d_.window ? memory : d_.window;
  }
  const float *embed_ = nullptr, *state_w_ = nullptr, *film_w_ = nullptr, *film_b_ = nullptr;
  const float *ln_w_ = nullptr, *ln_b_ = nullptr, *q_w_ = nullptr, *q_b_ = nullptr;
  std::vector<StepWeights> steps_;
};


namespace {

// Eight float32 lanes (GCC's vector extension: one AVX register, or two SSE ones); the loops
// below take their inner dimension eight at a time and finish with a scalar tail.
typedef float V8 __attribute__((vector_size(32)));
typedef int32_t I8 __attribute__((vector_size(32)));

inline V8 splat(float v) { return V8{} + v; }
inline V8 load(const float* p) {
  V8 v;
  std::memcpy(&v, p, sizeof(V8));
  return v;
}
inline void store(float* p, V8 v) { std::memcpy(p, &v, sizeof(V8)); }

// exp: Cody-Waite reduction and Cephes' polynomial, within 2 ulp of expf; libm's is one scalar
// call, and a window takes about 60 000 of them. tanh from it, to 1e-7 absolute (every tanh here is
// added or multiplied, never divided by).
inline V8 exp8(V8 x) {
  x = x < splat(-87.0f) ? splat(-87.0f) : x;
  x = x > splat(88.0f) ? splat(88.0f) : x;
  const float shifter = 12582912.0f;  // 1.5 * 2^23: adding it rounds to an integer
  const V8 n = (x * 1.44269504088896341f + shifter) - shifter;
  const V8 r = (x - n * 0.693359375f) + n * 2.12194440e-4f;
  V8 p = splat(1.9875691500e-4f);
  p = p * r + 1.3981999507e-3f;
  p = p * r + 8.3334519073e-3f;
  p = p * r + 4.1665795894e-2f;
  p = p * r + 1.6666665459e-1f;
  p = p * r + 5.0000001201e-1f;
  p = p * r * r + r + 1.0f;
  const I8 bits = (__builtin_convertvector(n, I8) + 127) << 23;
  V8 scale;
  std::memcpy(&scale, &bits, sizeof(V8));
  return p * scale;
}

inline V8 tanh8(V8 x) {
  x = x < splat(-9.0f) ? splat(-9.0f) : x;
  x = x > splat(9.0f) ? splat(9.0f) : x;
  return 1.0f - 2.0f / (exp8(2.0f * x) + 1.0f);
}

inline V8 sigmoid8(V8 x) { return 1.0f / (1.0f + exp8(-x)); }

inline V8 gelu8(V8 x) {  // F.gelu(approximate="tanh")
  return 0.5f * x * (1.0f + tanh8(0.7978845608028654f * (x + 0.044715f * x * x * x)));
}

// p[i] = f(p[i]) for i < n, eight at a time
template <typename F>
void map8(float* p, int64_t n, F f) {
  int64_t i = 0;
  for (; i + 8 <= n; i += 8) store(p + i, f(load(p + i)));
  if (i < n) {
    float tail[8] = {0, 0, 0, 0, 0, 0, 0, 0};
    std::memcpy(tail, p + i, (n - i) * sizeof(float));
    store(tail, f(load(tail)));
    std::memcpy(p + i, tail, (n - i) * sizeof(float));
  }
}

// R rows of c = a @ b [+ bias], 16 columns at a time: 2R accumulators in registers, each load of
// b serves R rows (at batch 1 most products are 6 or 12 rows by 32-384 columns)
template <int R>
void matmul_rows(const float* a, int64_t lda, int64_t k, const float* b, int64_t ldb, int64_t n,
                 const float* bias, float* c, int64_t ldc) {
  int64_t j = 0;
  for (; j + 16 <= n; j += 16) {
    V8 acc[R][2];
    for (int r = 0; r < R; ++r)
      for (int q = 0; q < 2; ++q) acc[r][q] = bias ? load(bias + j + 8 * q) : V8{};
    for (int64_t p = 0; p < k; ++p) {
      const V8 b0 = load(b + p * ldb + j), b1 = load(b + p * ldb + j + 8);
      for (int r = 0; r < R; ++r) {
        const float v = a[r * lda + p];
        acc[r][0] += v * b0;
        acc[r][1] += v * b1;
      }
    }
    for (int r = 0; r < R; ++r)
      for (int q = 0; q < 2; ++q) store(c + r * ldc + j + 8 * q, acc[r][q]);
  }
  for (; j + 8 <= n; j += 8) {
    V8 acc[R];
    for (int r = 0; r < R; ++r) acc[r] = bias ? load(bias + j) : V8{};
    for (int64_t p = 0; p < k; ++p) {
      const V8 bp = load(b + p * ldb + j);
      for (int r = 0; r < R; ++r) acc[r] += a[r * lda + p] * bp;
    }
    for (int r = 0; r < R; ++r) store(c + r * ldc + j, acc[r]);
  }
  for (; j < n; ++j)
    for (int r = 0; r < R; ++r) {
      float acc = bias ? bias[j] : 0.0f;
      for (int64_t p = 0; p < k; ++p) acc += a[r * lda + p] * b[p * ldb + j];
      c[r * ldc + j] = acc;
    }
}

// c (m, n) = a (m, k) @ b (k, n) [+ bias (n)], rows of a, b and c ld* apart
void matmul(const float* a, int64_t lda, int64_t m, int64_t k, const float* b, int64_t ldb, int64_t n,
            const float* bias, float* c, int64_t ldc) {
  int64_t i = 0;
  for (; i + 6 <= m; i += 6) matmul_rows<6>(a + i * lda, lda, k, b, ldb, n, bias, c + i * ldc, ldc);
  const float* ai = a + i * lda;
  float* ci = c + i * ldc;
  switch (m - i) {
    case 5: matmul_rows<5>(ai, lda, k, b, ldb, n, bias, ci, ldc); break;
    case 4: matmul_rows<4>(ai, lda, k, b, ldb, n, bias, ci, ldc); break;
    case 3: matmul_rows<3>(ai, lda, k, b, ldb, n, bias, ci, ldc); break;
    case 2: matmul_rows<2>(ai, lda, k, b, ldb, n, bias, ci, ldc); break;
    case 1: matmul_rows<1>(ai, lda, k, b, ldb, n, bias, ci, ldc); break;
    default: break;
  }
}

// c (m, n) = a (m, k) @ b (k, n) [+ bias (n)], all contiguous
void matmul(const float* a, int64_t m, int64_t k, const float* b, int64_t n, const float* bias, float* c) {
  matmul(a, k, m, k, b, n, n, bias, c, n);
}

// out[o] = mean_n relu(bias[o] + sum_c w[c][o] feat[c][n]) for c < channels (at most 7): a
// branch's first per-point layer and the pool (FoldedStep.memory), with eight outputs' weights in
// registers over the points
void pooled_relu(const float* feat, int64_t channels, int64_t points, const float* w, const float* bias,
                 int64_t width, float* out) {
  const float inv_n = 1.0f / static_cast<float>(points);
  int64_t o = 0;
  for (; o + 8 <= width; o += 8) {
    V8 wc[7];
    for (int64_t c = 0; c < channels; ++c) wc[c] = load(w + c * width + o);
    const V8 b = load(bias + o);
    V8 acc{};
    for (int64_t n = 0; n < points; ++n) {
      V8 pre = b;
      for (int64_t c = 0; c < channels; ++c) pre += wc[c] * feat[c * points + n];
      acc += pre > V8{} ? pre : V8{};
    }
    store(out + o, acc * inv_n);
  }
  for (; o < width; ++o) {
    float acc = 0;
    for (int64_t n = 0; n < points; ++n) {
      float pre = bias[o];
      for (int64_t c = 0; c < channels; ++c) pre += w[c * width + o] * feat[c * points + n];
      acc += pre > 0 ? pre : 0.0f;
    }
    out[o] = acc * inv_n;
  }
}

// F.layer_norm over the last dim (biased variance, eps inside the root), affine when w is given
void layer_norm(const float* x, int64_t rows, int64_t dim, const float* w, const float* b, float eps,
                float* out) {
  for (int64_t i = 0; i < rows; ++i) {
    const float* xi = x + i * dim;
    float* oi = out + i * dim;
    float mean = 0, var = 0;
    for (int64_t j = 0; j < dim; ++j) mean += xi[j];
    mean /= dim;
    for (int64_t j = 0; j < dim; ++j) var += (xi[j] - mean) * (xi[j] - mean);
    const float inv = 1.0f / std::sqrt(var / dim + eps);
    for (int64_t j = 0; j < dim; ++j) {
      const float v = (xi[j] - mean) * inv;
      oi[j] = w ? v * w[j] + b[j] : v;
    }
  }
}

// fused_ops.attention: softmax(q k^T / sqrt(d)) v per head; q rows of stride qs, k and v of stride kvs
void attention(const float* q, int64_t qs, int64_t lq, const float* k, const float* v, int64_t kvs,
               int64_t lk, int64_t dim, int64_t heads, float* out, float* scores) {
  const int64_t d = dim / heads;
  const float scale = 1.0f / std::sqrt(static_cast<float>(d));
  for (int64_t h = 0; h < heads; ++h) {
    for (int64_t i = 0; i < lq; ++i) {
      const float* qi = q + i * qs + h * d;
      float top = -INFINITY;
      for (int64_t j = 0; j < lk; ++j) {
        const float* kj = k + j * kvs + h * d;
        float dot = 0;
        for (int64_t e = 0; e < d; ++e) dot += qi[e] * kj[e];
        scores[j] = dot * scale;
        top = scores[j] > top ? scores[j] : top;
      }
      float total = 0;
      for (int64_t j = 0; j < lk; ++j) scores[j] -= top;
      map8(scores, lk, exp8);
      for (int64_t j = 0; j < lk; ++j) total += scores[j];
      float* oi = out + i * dim + h * d;
      for (int64_t e = 0; e < d; ++e) oi[e] = 0;
      for (int64_t j = 0; j < lk; ++j) {
        const float p = scores[j] / total;
        const float* vj = v + j * kvs + h * d;
        for (int64_t e = 0; e < d; ++e) oi[e] += p * vj[e];
      }
    }
  }
}

// One thread's working memory, taken in stack order (blocks give back what they took)
struct Scratch {
  float* base;
  int64_t size, used = 0;
  float* take(int64_t n) {
    if (used + n > size) throw std::logic_error("FoldedFlow: scratch too small");
    float* p = base + used;
    used += n;
    return p;
  }
};

// FoldedBlock.forward on x (L, H) in place: self-attention, or cross-attention of the projected
// queries q (L, H) to memory (lm, H)
void block(const BlockWeights& w, float* x, int64_t len, const float* q, const float* memory,
           int64_t lm, int64_t dim, int64_t heads, Scratch& sc) {
  const int64_t mark = sc.used;
  float* attn = sc.take(len * dim);
  float* scores = sc.take(lm > len ? lm : len);
  if (memory) {
    float* kv = sc.take(lm * 2 * dim);
    matmul(memory, lm, dim, w.in_w, 2 * dim, w.in_b, kv);
    attention(q, dim, len, kv, kv + dim, 2 * dim, lm, dim, heads, attn, scores);
  } else {
    float* normed = sc.take(len * dim);
    float* qkv = sc.take(len * 3 * dim);
    layer_norm(x, len, dim, w.norm1_w, w.norm1_b, w.eps1, normed);
    matmul(normed, len, dim, w.in_w, 3 * dim, w.in_b, qkv);
    attention(qkv, 3 * dim, len, qkv + dim, qkv + 2 * dim, 3 * dim, len, dim, heads, attn, scores);
  }
  float* total = sc.take(len * dim);
  matmul(attn, len, dim, w.out_w, dim, w.out_b, total);  // skip_layer_norm
  for (int64_t i = 0; i < len * dim; ++i) total[i] += x[i];
  float* normed2 = sc.take(len * dim);
  layer_norm(total, len, dim, w.norm2_w, w.norm2_b, w.eps2, normed2);
  float* hidden = sc.take(len * 2 * dim);
  matmul(normed2, len, dim, w.fc1_w, 2 * dim, w.fc1_b, hidden);
  map8(hidden, len * 2 * dim, gelu8);
  matmul(hidden, len, 2 * dim, w.fc2_w, dim, w.fc2_b, x);
  for (int64_t i = 0; i < len * dim; ++i) x[i] += total[i];
  sc.used = mark;
}

class Reader {
 public:
  Reader(const float* p, int64_t count) : p_(p), count_(count) {}
  const float* take(int64_t n) {
    if (at_ + n > count_)
      throw std::invalid_argument("FoldedFlow: " + std::to_string(count_) +
                                  " parameters are fewer than these dims need");
    const float* out = p_ + at_;
    at_ += n;
    return out;
  }
  float scalar() { return *take(1); }
  int64_t at() const { return at_; }

 private:
  const float* p_;
  int64_t count_, at_ = 0;
};

BlockWeights read_block(Reader& r, int64_t dim, bool cross) {
  BlockWeights w;
  if (!cross) {
    w.norm1_w = r.take(dim);
    w.norm1_b = r.take(dim);
    w.eps1 = r.scalar();
  }
  const int64_t in = cross ? 2 * dim : 3 * dim;
  w.in_w = r.take(dim * in);
  w.in_b = r.take(in);
  w.out_w = r.take(dim * dim);
  w.out_b = r.take(dim);
  w.norm2_w = r.take(dim);
  w.norm2_b = r.take(dim);
  w.eps2 = r.scalar();
  w.fc1_w = r.take(dim * 2 * dim);
  w.fc1_b = r.take(2 * dim);
  w.fc2_w = r.take(2 * dim * dim);
  w.fc2_b = r.take(dim);
  return w;
}

}  // namespace

FoldedFlow::FoldedFlow(const std::vector<int64_t>& dims, const float* params, int64_t count)
    : params_(params, params + count) {
  if (static_cast<int>(dims.size()) != kDims)
    throw std::invalid_argument("FoldedFlow: expected " + std::to_string(kDims) + " dims, got " +
                                std::to_string(dims.size()));
  d_ = FlowDims{dims[0], dims[1], dims[2], dims[3], dims[4],  dims[5],  dims[6],
                dims[7], dims[8], dims[9], dims[10] != 0, dims[11] != 0, dims[12] != 0,
                dims[13] != 0, dims[14] != 0};
  const int64_t T = d_.window, K = d_.steps, H = d_.hidden, SH = d_.streams * H;
  const int64_t N = d_.num_points;
  Reader r(params_.data(), count);
  scale_bound_ = r.scalar();
  constant_ = r.scalar();
  event_dim_ = static_cast<double>(T * N * 2);
  embed_ = r.take(T * K * H);
  if (d_.robot_state) state_w_ = r.take(d_.state_dim * K * H);
  if (d_.task_embedding) {
    film_w_ = r.take(T * 2 * K * H);
    film_b_ = r.take(2 * K * H);
  }
  ln_w_ = r.take(K * H);
  ln_b_ = r.take(K * H);
  ln_eps_ = r.scalar();
  q_w_ = r.take(K * H * H);
  q_b_ = r.take(K * H);
  for (int64_t k = 0; k < K; ++k) {
    StepWeights s;
    s.mix = r.take(T * T);
    s.shift = r.take(T);
    if (d_.shape_branch) s.shape_w = r.take(2 * H);
    if (d_.positional_branch) {
      s.pos_w = r.take(2 * H);
      s.frame_w = r.take(3 * H);
    }
    s.point_b = r.take(SH);
    s.gru_wih = r.take(SH * 3 * SH);
    s.gru_bih = r.take(3 * SH);
    s.gru_whh = r.take(SH * 3 * SH);
    s.gru_bhh = r.take(3 * SH);
    s.memory_embed = r.take(d_.n_b * SH);
    for (int64_t l = 0; l < d_.encoder_layers; ++l) s.encoder.push_back(read_block(r, H, false));
    s.cross = read_block(r, H, true);
    s.token_mix = r.take(d_.n_t * T);
    s.head_w = r.take(H * 4 * N);
    s.head_b = r.take(d_.n_t * 4 * N);  // (n_t, 4N): the token mix's bias folded in
    steps_.push_back(std::move(s));
  }
  const int64_t len = L_max(), KH = K * H, P = 2 * N;
  scratch_size_ = 4 * T * KH + 2 * KH + T * H + 2 * T * P + 2 * N + H + d_.n_b * 5 * SH + 5 * SH + T * H + d_.n_t * (H + 4 * N) + len * (8 * H + 1);
  if (r.at() != count)
    throw std::invalid_argument("FoldedFlow: " + std::to_string(count) + " parameters, but these dims use " +
                                std::to_string(r.at()));
}

void FoldedFlow::gru_product(const float* w, const float* bias, const float* in, int64_t rows,
                             float* out) const {
  const int64_t H = d_.hidden, SH = d_.streams * H;
  if (!d_.block_gru) return matmul(in, rows, SH, w, 3 * SH, bias, out);
  for (int64_t st = 0; st < d_.streams; ++st)  // stream st's inputs feed only its block of each gate
    for (int64_t g = 0; g < 3; ++g) {
      const int64_t col = g * SH + st * H;
      matmul(in + st * H, SH, rows, H, w + st * H * 3 * SH + col, 3 * SH, H, bias + col, out + col, 3 * SH);
    }
}

float FoldedFlow::nll(const float* x, const float* s, const float* tau) const {
  const int64_t T = d_.window, N = d_.num_points, K = d_.steps, H = d_.hidden, P = 2 * N;
  const int64_t S = d_.streams, SH = S * H, nb = d_.n_b, nt = d_.n_t, L = nb * S;
  const int64_t KH = K * H;
  thread_local std::vector<float> buffer;
  if (static_cast<int64_t>(buffer.size()) < scratch_size_) buffer.resize(scratch_size_);
  Scratch sc{buffer.data(), scratch_size_};

  // Queries.forward: every step's query tokens and their projections
  float* q = sc.take(T * KH);
  if (d_.robot_state)
    matmul(s, T, d_.state_dim, state_w_, KH, nullptr, q);
  else
    std::memset(q, 0, T * KH * sizeof(float));
  for (int64_t i = 0; i < T * KH; ++i) q[i] += embed_[i];
  if (d_.task_embedding) {
    float* film = sc.take(2 * KH);
    matmul(tau, 1, T, film_w_, 2 * KH, film_b_, film);
    for (int64_t t = 0; t < T; ++t)
      for (int64_t j = 0; j < KH; ++j) q[t * KH + j] = q[t * KH + j] * film[j] + film[KH + j];
  }
  float* normed = sc.take(T * KH);  // row (t, k) normalised over H
  layer_norm(q, T * K, H, nullptr, nullptr, ln_eps_, normed);
  float* proj = sc.take(T * KH);  // step k's projection at proj + k * T * H, (T, H)
  float* query = sc.take(T * KH);  // step k's tokens at query + k * T * H, (T, H)
  for (int64_t k = 0; k < K; ++k) {
    float* nk = sc.take(T * H);
    for (int64_t t = 0; t < T; ++t)
      for (int64_t h = 0; h < H; ++h) {
        nk[t * H + h] = normed[t * KH + k * H + h] * ln_w_[k * H + h] + ln_b_[k * H + h];
        query[k * T * H + t * H + h] = q[t * KH + k * H + h];
      }
    matmul(nk, T, H, q_w_ + k * H * H, H, q_b_ + k * H, proj + k * T * H);
    sc.used -= T * H;
  }

  // z (T, 2N): time-major, coordinates before points
  float* z = sc.take(T * P);
  float* shifted = sc.take(T * P);
  for (int64_t t = 0; t < T; ++t)
    for (int64_t n = 0; n < N; ++n)
      for (int64_t c = 0; c < 2; ++c) z[t * P + c * N + n] = x[(t * N + n) * 2 + c];
  double logdet = 0;
  const float inv_n = 1.0f / static_cast<float>(N);
  for (int64_t k = 0; k < K; ++k) {
    const StepWeights& w = steps_[k];
    const int64_t mark = sc.used;
    for (int64_t t = 0; t < T; ++t)
      for (int64_t j = 0; j < P; ++j) shifted[t * P + j] = z[t * P + j] + w.shift[t];
    matmul(w.mix, T, T, shifted, P, nullptr, z);  // z rows: x_b (n_b), then x_t (n_t)

    // FoldedStep.memory: each branch's pooled per-point features of every conditioning frame
    // (the positional branch's per-frame columns are one term per frame, added to its bias)
    float* rel = sc.take(2 * N);
    float* frame_bias = sc.take(H);
    float* pooled = sc.take(nb * SH);
    for (int64_t f = 0; f < nb; ++f) {
      const float* pts = z + f * P;  // (2, N): coordinates first
      float centre[2] = {0, 0};
      for (int64_t c = 0; c < 2; ++c) {
        for (int64_t n = 0; n < N; ++n) centre[c] += pts[c * N + n];
        centre[c] *= inv_n;
      }
      float var = 0;
      for (int64_t c = 0; c < 2; ++c)
        for (int64_t n = 0; n < N; ++n) var += (pts[c * N + n] - centre[c]) * (pts[c * N + n] - centre[c]);
      var = var / static_cast<float>(P) + 1e-6f;
      float* out = pooled + f * SH;
      if (d_.shape_branch) {
        const float inv_r = 1.0f / std::sqrt(var);
        for (int64_t c = 0; c < 2; ++c)
          for (int64_t n = 0; n < N; ++n) rel[c * N + n] = (pts[c * N + n] - centre[c]) * inv_r;
        pooled_relu(rel, 2, N, w.shape_w, w.point_b, H, out);
        out += H;
      }
      if (d_.positional_branch) {
        const float frame[3] = {centre[0], centre[1], std::log(var)};
        const float* b = w.point_b + (d_.shape_branch ? H : 0);
        for (int64_t o = 0; o < H; ++o)
          frame_bias[o] = b[o] + frame[0] * w.frame_w[o] + frame[1] * w.frame_w[H + o] + frame[2] * w.frame_w[2 * H + o];
        pooled_relu(pts, 2, N, w.pos_w, frame_bias, H, out);
      }
    }
    float* gi = sc.take(nb * 3 * SH);
    gru_product(w.gru_wih, w.gru_bih, pooled, nb, gi);
    float* memory = sc.take(L * H);
    float* hid = sc.take(SH);
    float* gh = sc.take(3 * SH);
    std::memset(hid, 0, SH * sizeof(float));
    for (int64_t f = 0; f < nb; ++f) {  // torch.nn.GRU: gates r, z, n
      gru_product(w.gru_whh, w.gru_bhh, hid, 1, gh);
      const float* g = gi + f * 3 * SH;
      for (int64_t o = 0; o < 2 * SH; ++o) gh[o] += g[o];
      map8(gh, 2 * SH, sigmoid8);  // reset and update gates
      for (int64_t o = 0; o < SH; ++o) gh[2 * SH + o] = g[2 * SH + o] + gh[o] * gh[2 * SH + o];
      map8(gh + 2 * SH, SH, tanh8);  // the candidate
      for (int64_t o = 0; o < SH; ++o) hid[o] = (1.0f - gh[SH + o]) * gh[2 * SH + o] + gh[SH + o] * hid[o];
      for (int64_t o = 0; o < SH; ++o)  // tokens in (frame, stream) order
        memory[f * SH + o] = hid[o] + w.memory_embed[f * SH + o];
    }
    for (const BlockWeights& e : w.encoder) block(e, memory, L, nullptr, nullptr, 0, H, d_.heads, sc);
    float* h = sc.take(T * H);
    std::memcpy(h, query + k * T * H, T * H * sizeof(float));
    block(w.cross, h, T, proj + k * T * H, memory, L, H, d_.heads, sc);

    // token mix, head, and the affine coupling of x_t
    float* mixed = sc.take(nt * H);
    matmul(w.token_mix, nt, T, h, H, nullptr, mixed);
    float* head = sc.take(nt * 4 * N);
    matmul(mixed, nt, H, w.head_w, 4 * N, nullptr, head);
    for (int64_t i = 0; i < nt * 4 * N; ++i) head[i] += w.head_b[i];
    float* xt = shifted;  // z's next rows: x_t coupled, then x_b
    float step_logdet = 0;
    for (int64_t t = 0; t < nt; ++t) {
      float* raw = head + t * 4 * N;  // log-scale columns (over the bound), then the shifts
      const float* beta = raw + P;
      const float* zt = z + (nb + t) * P;
      map8(raw, P, tanh8);
      for (int64_t j = 0; j < P; ++j) step_logdet += raw[j];
      map8(raw, P, [this](V8 v) { return exp8(scale_bound_ * v); });
      for (int64_t j = 0; j < P; ++j) xt[t * P + j] = zt[j] * raw[j] + beta[j];
    }
    std::memcpy(xt + nt * P, z, nb * P * sizeof(float));
    std::memcpy(z, xt, T * P * sizeof(float));
    logdet += static_cast<double>(scale_bound_) * step_logdet;
    sc.used = mark;
  }
  double sq = 0;
  for (int64_t t = 0; t < T; ++t) {
    const float mu = d_.task_embedding ? tau[t] : 0.0f;
    for (int64_t j = 0; j < P; ++j) {
      const double v = z[t * P + j] - mu;
      sq += v * v;
    }
  }
  return static_cast<float>((0.5 * sq - logdet - constant_) / event_dim_);
}

namespace {

// FoldedFlow over torch tensors: windows in a batch are scored in parallel (at::parallel_for)
class TorchFoldedFlow {
 public:
  TorchFoldedFlow(const std::vector<int64_t>& dims, const torch::Tensor& params)
      : flow_(dims, checked(params, "params").data_ptr<float>(), params.numel()) {}

  torch::Tensor nll(const torch::Tensor& x, const torch::Tensor& s, const torch::Tensor& tau) const {
    const FlowDims& d = flow_.dims();
    const int64_t B = x.dim() ? x.size(0) : 0;
    TORCH_CHECK(x.sizes() == torch::IntArrayRef({B, d.window, d.num_points, 2}), "FoldedFlow.nll: x must be (B, ",
                d.window, ", ", d.num_points, ", 2); got ", x.sizes());
    TORCH_CHECK(s.sizes() == torch::IntArrayRef({B, d.window, d.state_dim}), "FoldedFlow.nll: s must be (",
                B, ", ", d.window, ", ", d.state_dim, "); got ", s.sizes());
    TORCH_CHECK(tau.sizes() == torch::IntArrayRef({B, d.window}), "FoldedFlow.nll: tau must be (", B, ", ",
                d.window, "); got ", tau.sizes());
    const torch::Tensor xc = checked(x, "x"), sc = checked(s, "s"), tc = checked(tau, "tau");
    torch::Tensor out = torch::empty({B}, x.options());
    const float *xp = xc.data_ptr<float>(), *sp = sc.data_ptr<float>(), *tp = tc.data_ptr<float>();
    float* op = out.data_ptr<float>();
    const int64_t xs = d.window * d.num_points * 2, ss = d.window * d.state_dim, ts = d.window;
    at::parallel_for(0, B, 1, [&](int64_t first, int64_t last) {
      for (int64_t b = first; b < last; ++b) op[b] = flow_.nll(xp + b * xs, sp + b * ss, tp + b * ts);
    });
    return out;
  }

 private:
  static torch::Tensor checked(const torch::Tensor& t, const char* name) {
    TORCH_CHECK(t.device().is_cpu() && t.scalar_type() == at::kFloat, "FoldedFlow: ", name,
                " must be a float32 CPU tensor; got ", t.scalar_type(), " on ", t.device());
    return t.contiguous();
  }
  FoldedFlow flow_;
};

}  // namespace

}  // namespace rcnf

void bind_folded_flow(pybind11::module_& m) {
  pybind11::class_<rcnf::TorchFoldedFlow>(m, "FoldedFlow")
      .def(pybind11::init<const std::vector<int64_t>&, const torch::Tensor&>(), "a folded flow from dims and params")
      .def("nll", &rcnf::TorchFoldedFlow::nll, "negative log-likelihood per number of each window");
}
