// One-vs-one RBF-SVM labels, one row at a time (torchslam.policy.svm, the compiled inference path).
//
// The same decision as SVMClassifier._pair_sums / predict_torch (torchslam/policy/svm.py), in double:
//   K_s   = exp(-gamma * max(|x|^2 - 2 x.s + |s|^2, 0))           (libsvm's form of the RBF kernel)
//   Q[c, c'] = sum_{s in SV_c} C[s, c'] K_s                        (per-class partial sums)
//   f_ij  = Q[i, j] + Q[j, i] + B[i, j],  i < j: votes i if f_ij > 0, else j
//   label = the first class with the most votes (libsvm's tie rule).
// Per row the work is nSV * (f + k) + k(k-1)/2 and the k x k sums stay in cache, where the batched
// torch path streams (rows, k, k) tensors through memory several times.
#include <torch/extension.h>

#include <ATen/Parallel.h>

#include <cmath>
#include <vector>

namespace {

void predict_rows(const double* X, int64_t begin, int64_t end, int64_t f, const double* sv,
                  const double* sv_sq, int64_t nsv, const double* C, int64_t k, const double* B,
                  const int64_t* cls, double gamma, int64_t* out) {
  std::vector<double> Kx(nsv), Q(k * k);
  std::vector<int64_t> votes(k);
  for (int64_t r = begin; r < end; ++r) {
    const double* x = X + r * f;
    double xx = 0.0;
    for (int64_t a = 0; a < f; ++a) xx += x[a] * x[a];
    for (int64_t s = 0; s < nsv; ++s) {
      const double* v = sv + s * f;
      double dot = 0.0;
      for (int64_t a = 0; a < f; ++a) dot += x[a] * v[a];
      const double d2 = xx - 2.0 * dot + sv_sq[s];
      Kx[s] = std::exp(-gamma * (d2 > 0.0 ? d2 : 0.0));
    }
    std::fill(Q.begin(), Q.end(), 0.0);
    for (int64_t s = 0; s < nsv; ++s) {
      double* q = Q.data() + cls[s] * k;
      const double* c = C + s * k;
      const double ks = Kx[s];
      for (int64_t j = 0; j < k; ++j) q[j] += c[j] * ks;
    }
    std::fill(votes.begin(), votes.end(), 0);
    for (int64_t i = 0; i < k; ++i) {
      for (int64_t j = i + 1; j < k; ++j) {
        const double fij = Q[i * k + j] + Q[j * k + i] + B[i * k + j];
        ++votes[fij > 0.0 ? i : j];
      }
    }
    int64_t best = 0;
    for (int64_t i = 1; i < k; ++i)
      if (votes[i] > votes[best]) best = i;
    out[r] = best;
  }
}

// X (n, f) standardised features, sv (nSV, f), C (nSV, k), B (k, k), cls (nSV,) class index of each
// support vector (all double / int64, contiguous, CPU) -> (n,) int64 class indices.
torch::Tensor svm_predict(torch::Tensor X, torch::Tensor sv, torch::Tensor C, torch::Tensor B,
                          torch::Tensor cls, double gamma) {
  TORCH_CHECK(X.dtype() == torch::kFloat64 && sv.dtype() == torch::kFloat64 && C.dtype() == torch::kFloat64 &&
                  B.dtype() == torch::kFloat64,
              "svm_predict: X, sv, C, B must be float64");
  TORCH_CHECK(cls.dtype() == torch::kInt64, "svm_predict: cls must be int64");
  X = X.contiguous();
  sv = sv.contiguous();
  C = C.contiguous();
  B = B.contiguous();
  cls = cls.contiguous();
  const int64_t n = X.size(0), f = X.size(1), nsv = sv.size(0), k = C.size(1);
  TORCH_CHECK(sv.size(1) == f && C.size(0) == nsv && B.size(0) == k && B.size(1) == k && cls.size(0) == nsv,
              "svm_predict: inconsistent shapes");
  auto sv_sq = sv.square().sum(1).contiguous();
  auto out = torch::empty({n}, torch::kInt64);
  const double* Xp = X.data_ptr<double>();
  const double* svp = sv.data_ptr<double>();
  const double* sqp = sv_sq.data_ptr<double>();
  const double* Cp = C.data_ptr<double>();
  const double* Bp = B.data_ptr<double>();
  const int64_t* clsp = cls.data_ptr<int64_t>();
  int64_t* outp = out.data_ptr<int64_t>();
  at::parallel_for(0, n, 64, [&](int64_t begin, int64_t end) {
    predict_rows(Xp, begin, end, f, svp, sqp, nsv, Cp, k, Bp, clsp, gamma, outp);
  });
  return out;
}

}  // namespace

PYBIND11_MODULE(TORCH_EXTENSION_NAME, m) {
  m.def("svm_predict", &svm_predict, "One-vs-one RBF-SVM labels (class indices), libsvm's vote");
}
