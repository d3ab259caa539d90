// One-vs-one RBF-SVM labels, one row at a time (torchslam.policy.svm, the compiled inference path).
//
// The same decision as SVMClassifier._pair_sums / predict_torch (torchslam/policy/svm.py), in double:
//   K_s   = exp(-gamma * max(|x|^2 - 2 x.s + |s|^2, 0))           (libsvm's form of the RBF kernel)
//   Q[c, c'] = sum_{s in SV_c} C[s, c'] K_s                        (per-class partial sums)
//   f_ij  = Q[i, j] + Q[j, i] + B[i, j],  i < j: votes i if f_ij > 0, else j
//   label = the first class with the most votes (libsvm's tie rule).
// Per row the work is nSV * (f + k) + k(k-1)/2; rows are taken in blocks of kRows (predict_block), so
// that the coefficients are read once per block, where one row at a time streamed all of C (nSV x k)
// from memory for every row, and the batched torch path streams (rows, k, k) tensors several times.
// ATen's tensor and the operator registry only, not <torch/extension.h> (the whole C++ API and pybind11:
// three to six times the compile time); the module is a library of torch operators (torch.ops.<name>)
#include <ATen/core/Tensor.h>
#include <ATen/ops/empty.h>
#include <torch/library.h>

#include <ATen/Parallel.h>

#include <algorithm>
#include <cmath>
#include <vector>

namespace {

constexpr int64_t kRows = 64;  // [rows] per block: the block's kernel values stay in cache for every pair

// The labels of rows r0 .. r0 + R - 1 (R <= kRows) in one block. Per row the same operations in the same
// order as one row at a time: K_s from the row's dot products; for each pair (i, j), i < j,
// f_ij = (sum_{s in SV_i, ascending} C[s, j] K_s) + (sum_{s in SV_j, ascending} C[s, i] K_s) + B[i, j]
// (the old per-row kernel's Q[i, j] + Q[j, i] + B[i, j], bit for bit: its Q[i, j] started at 0 and
// added the same terms in the same order). Blocked by rows, every coefficient C[s, j] is read once per
// block rather than once per row, and the inner loops run over the block's rows (contiguous, fixed
// length: vectorised). Kt (nsv x kRows): the block's kernel values, transposed; votes (kRows x k).
// start (k + 1): the support vectors of class c are start[c] .. start[c + 1] - 1.
inline __attribute__((always_inline)) void predict_block(const double* X, int64_t r0, int64_t R, int64_t f,
                                                         const double* sv, const double* sv_sq, int64_t nsv,
                                                         const double* C, int64_t k, const double* B,
                                                         const int64_t* start, double gamma, int64_t* out,
                                                         double* Kt, int64_t* votes) {
  for (int64_t r = 0; r < kRows; ++r) {
    if (r >= R) {  // rows past the block's end: zeros (their votes are not read)
      for (int64_t s = 0; s < nsv; ++s) Kt[s * kRows + r] = 0.0;
      continue;
    }
    const double* x = X + (r0 + r) * f;
    double xx = 0.0;
    for (int64_t a = 0; a < f; ++a) xx += x[a] * x[a];
    for (int64_t s = 0; s < nsv; ++s) {
      const double* v = sv + s * f;
      double dot = 0.0;
      for (int64_t a = 0; a < f; ++a) dot += x[a] * v[a];
      const double d2 = xx - 2.0 * dot + sv_sq[s];
      Kt[s * kRows + r] = std::exp(-gamma * (d2 > 0.0 ? d2 : 0.0));
    }
  }
  std::fill_n(votes, kRows * k, int64_t(0));
  // per pair, rows in groups of kGroup whose two sums stay in registers while the support vectors of the
  // two classes stream past
  constexpr int64_t kGroup = 16;
  for (int64_t i = 0; i < k; ++i) {
    const int64_t ib = start[i], ie = start[i + 1];  // locals: the vote counts (int64) could alias start
    for (int64_t j = i + 1; j < k; ++j) {
      const int64_t jb = start[j], je = start[j + 1];
      const double b = B[i * k + j];
      for (int64_t g = 0; g < R; g += kGroup) {
        double qa[kGroup] = {}, qb[kGroup] = {};
        for (int64_t s = ib; s < ie; ++s) {
          const double c = C[s * k + j];
          const double* ks = Kt + s * kRows + g;
#pragma GCC unroll 16
          for (int64_t u = 0; u < kGroup; ++u) qa[u] += c * ks[u];
        }
        for (int64_t s = jb; s < je; ++s) {
          const double c = C[s * k + i];
          const double* ks = Kt + s * kRows + g;
#pragma GCC unroll 16
          for (int64_t u = 0; u < kGroup; ++u) qb[u] += c * ks[u];
        }
        const int64_t m = std::min(kGroup, R - g);
        for (int64_t u = 0; u < m; ++u) {
          const double fij = qa[u] + qb[u] + b;
          ++votes[(g + u) * k + (fij > 0.0 ? i : j)];
        }
      }
    }
  }
  for (int64_t r = 0; r < R; ++r) {
    const int64_t* v = votes + r * k;
    int64_t best = 0;
    for (int64_t i = 1; i < k; ++i)
      if (v[i] > v[best]) best = i;
    out[r0 + r] = best;
  }
}

// predict_block for the baseline instruction set and for AVX2 (no FMA: the same operations lane by
// lane, the same bits), chosen at run time.
void predict_block_base(const double* X, int64_t r0, int64_t R, int64_t f, const double* sv, const double* sv_sq,
                        int64_t nsv, const double* C, int64_t k, const double* B, const int64_t* start,
                        double gamma, int64_t* out, double* Kt, int64_t* votes) {
  predict_block(X, r0, R, f, sv, sv_sq, nsv, C, k, B, start, gamma, out, Kt, votes);
}
#if (defined(__GNUC__) || defined(__clang__)) && (defined(__x86_64__) || defined(__i386__))
__attribute__((target("avx2"))) void predict_block_avx2(const double* X, int64_t r0, int64_t R, int64_t f,
                                                        const double* sv, const double* sv_sq, int64_t nsv,
                                                        const double* C, int64_t k, const double* B,
                                                        const int64_t* start, double gamma, int64_t* out,
                                                        double* Kt, int64_t* votes) {
  predict_block(X, r0, R, f, sv, sv_sq, nsv, C, k, B, start, gamma, out, Kt, votes);
}
bool use_avx2() {
  static const bool has = __builtin_cpu_supports("avx2");
  return has;
}
#else
void predict_block_avx2(const double* X, int64_t r0, int64_t R, int64_t f, const double* sv, const double* sv_sq,
                        int64_t nsv, const double* C, int64_t k, const double* B, const int64_t* start,
                        double gamma, int64_t* out, double* Kt, int64_t* votes) {
  predict_block(X, r0, R, f, sv, sv_sq, nsv, C, k, B, start, gamma, out, Kt, votes);
}
bool use_avx2() { return false; }
#endif

// X (n, f) standardised features, sv (nSV, f), C (nSV, k), B (k, k), cls (nSV,) class index of each
// support vector (all double / int64, contiguous, CPU) -> (n,) int64 class indices.
at::Tensor svm_predict(at::Tensor X, at::Tensor sv, at::Tensor C, at::Tensor B,
                          at::Tensor cls, double gamma) {
  TORCH_CHECK(X.dtype() == at::kDouble && sv.dtype() == at::kDouble && C.dtype() == at::kDouble &&
                  B.dtype() == at::kDouble,
              "svm_predict: X, sv, C, B must be float64");
  TORCH_CHECK(cls.dtype() == at::kLong, "svm_predict: cls must be int64");
  X = X.contiguous();
  sv = sv.contiguous();
  C = C.contiguous();
  B = B.contiguous();
  cls = cls.contiguous();
  const int64_t n = X.size(0), f = X.size(1), nsv = sv.size(0), k = C.size(1);
  TORCH_CHECK(sv.size(1) == f && C.size(0) == nsv && B.size(0) == k && B.size(1) == k && cls.size(0) == nsv,
              "svm_predict: inconsistent shapes");
  auto sv_sq = sv.square().sum(1).contiguous();
  auto out = at::empty({n}, at::kLong);
  const double* Xp = X.data_ptr<double>();
  const double* svp = sv.data_ptr<double>();
  const double* sqp = sv_sq.data_ptr<double>();
  const double* Cp = C.data_ptr<double>();
  const double* Bp = B.data_ptr<double>();
  const int64_t* clsp = cls.data_ptr<int64_t>();
  int64_t* outp = out.data_ptr<int64_t>();
  // the support vectors of each class are contiguous, in class order (libsvm's layout)
  std::vector<int64_t> start(k + 1, 0);
  for (int64_t s = 0; s < nsv; ++s) {
    TORCH_CHECK(clsp[s] >= 0 && clsp[s] < k && (s == 0 || clsp[s] >= clsp[s - 1]),
                "svm_predict: cls must be class indices in [0, k), non-decreasing");
    ++start[clsp[s] + 1];
  }
  for (int64_t c = 0; c < k; ++c) start[c + 1] += start[c];
  const bool avx2 = use_avx2();
  const int64_t blocks = (n + kRows - 1) / kRows;
  at::parallel_for(0, blocks, 1, [&](int64_t b0, int64_t b1) {
    std::vector<double> Kt(std::max<int64_t>(nsv, 1) * kRows);
    std::vector<int64_t> votes(kRows * std::max<int64_t>(k, 1));
    for (int64_t blk = b0; blk < b1; ++blk) {
      const int64_t r0 = blk * kRows, R = std::min(kRows, n - r0);
      (avx2 ? predict_block_avx2 : predict_block_base)(Xp, r0, R, f, svp, sqp, nsv, Cp, k, Bp, start.data(), gamma,
                                                       outp, Kt.data(), votes.data());
    }
  });
  return out;
}

}  // namespace

// operators of the namespace TORCH_EXTENSION_NAME, as in ekf_update.cpp
#define TORCHSLAM_LIBRARY(ns, m) TORCH_LIBRARY(ns, m)
TORCHSLAM_LIBRARY(TORCH_EXTENSION_NAME, m) {
  m.def("svm_predict", &svm_predict);  // one-vs-one RBF-SVM labels (class indices), libsvm's vote
}
