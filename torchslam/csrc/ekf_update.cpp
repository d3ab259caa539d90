// Fused EKF-SLAM filter kernels, one filter at a time (torchslam.ekf, backend "cpp").
//
// The same algorithm as EKFSLAM.predict / _update_sequential / _fuse / _initialise (torchslam/ekf.py),
// written per filter so that one filter's covariance (d x d, d = 3 + 2L) stays in L1 cache while its
// prediction and every visible landmark of the step are processed, in slot order. State layout
// [x, y, theta, x_1, y_1, ...], blocks Sxx (pose), Sxm (pose-map), Smm (map).
//
// Prediction (torchslam/motion.py, eqs. (5)-(9); G, V at the *prior* pose):
//   mu_x' = (x + dt cos(theta), y + dt sin(theta), wrap(theta + dth)),   u = (dt, dth)
//   G = I + [[0, 0, -dt sin(theta)], [0, 0, dt cos(theta)], [0, 0, 0]],  V = [[c, 0], [s, 0], [0, 1]]
//   M = diag((sigma_trans |dt| + floor_trans)^2, (sigma_theta |dth| + floor_theta)^2)
//   Sxx' = sym(G Sxx G^T + V M V^T),  Sxm' = G Sxm  (heading-row multiples added to the x, y rows;
//   the pose columns mirror the pose rows),  Smm untouched.  Inactive filters are left unchanged.
//
// Update, per visible slot j (state index i = 3 + 2j):
//   initialised:  h = (|m - p|, wrap(atan2(dy, dx) - theta)),  H = [Hx | 0 | Hm | 0]
//                 U = P H^T (5 nonzero columns of H),  S = sym(H U + R),  S^-1 in closed form,
//                 nu = z - h (bearing wrapped),  NIS = nu^T S^-1 nu,  gate: NIS > threshold -> skip,
//                 K = U S^-1,  mu += K nu,  P <- sym(P + K (K S - U)^T - U K^T)   (expanded Joseph)
//   otherwise:    mu_m = p + r (cos(theta + b), sin(theta + b)),  Gx, Gz of the inverse model,
//                 P_mm = sym(Gx Pxx Gx^T + Gz R Gz^T),  P_m,* = Gx P_x,*  (rows and columns)
// and finally theta <- wrap(theta). R is the sensor's unit_cov; with the proportional noise model
// (torchslam/sensor.py, range std sigma_range * r) it is scaled to D R D, D = diag(r, 1), at the predicted
// range r of the landmark in the update and at the measured range z_r in the initialisation (constant
// model: R as given). P must be symmetric on entry (every step of the filter keeps it exactly symmetric);
// the symmetrisation then reads P[k, l] for P[l, k]. Arithmetic is in the tensors' dtype (float32 or
// float64), as in torch.
//
// Entry points: sequential_update (EKFSLAM.update), predict_cov (the covariance writes of
// EKFSLAM.predict) and step (EKFSLAM.step: prediction and update of each filter in one pass).
// ATen's tensor and the operator registry only, not <torch/extension.h> (the whole C++ API and pybind11:
// three to six times the compile time); the module is a library of torch operators (torch.ops.<name>)
#include <ATen/core/Tensor.h>
#include <torch/library.h>

#include <ATen/Parallel.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <memory>
#include <optional>
#include <vector>

// the filter helpers are inlined into their callers, so that a caller compiled for another instruction
// set (leg_pass.cpp's AVX2 clone) compiles them for it too
#if defined(__GNUC__) || defined(__clang__)
#define TORCHSLAM_INLINE inline __attribute__((always_inline))
#else
#define TORCHSLAM_INLINE inline
#endif

namespace {

constexpr double kEpsSq = 1e-12;  // [m^2] the range clamp of torchslam.sensor (_EPS_SQ)

#ifndef TORCHSLAM_EKF_RANGE_WRAP
// torch's wrap_angle, atan2(sin a, cos a), in (-pi, pi]
template <typename T>
inline T wrap(T a) {
  return std::atan2(std::sin(a), std::cos(a));
}
// the bearing atan2(y, x)
template <typename T>
inline T bearing(T y, T x) {
  return std::atan2(y, x);
}
#else
// atan2(y, x) of floats, evaluated in double and rounded once (leg_pass.cpp, TORCHSLAM_EKF_RANGE_WRAP):
// r = min / max of |x|, |y| in [0, 1]; above tan(pi/12), atan r = pi/6 + atan((sqrt3 r - 1) / (r +
// sqrt3)), so that the series runs on |u| <= tan(pi/12) = 0.268, to u^21 (remainder < 1e-13 relative);
// then the octant. The result is the float nearest the true angle but within ~1e-12 relative of a
// rounding tie, as close as the C library's atanf and SLEEF's (1 ulp). Zeros, infinities and NaN go to
// std::atan2. Doubles keep std::atan2.
TORCHSLAM_INLINE float bearing(float yf, float xf) {
  const double x = xf, y = yf, ax = std::fabs(x), ay = std::fabs(y);
  if (!(ax > 0.0 && ay > 0.0 && ax <= 3.4e38 && ay <= 3.4e38)) return std::atan2(yf, xf);
  constexpr double kSqrt3 = 1.73205080756887729353, kTan15 = 0.26794919243112270647;
  constexpr double kPi = 3.14159265358979323846, kPi2 = 1.57079632679489661923, kPi6 = 0.52359877559829887308;
  const bool steep = ay > ax;
  const double r = steep ? ax / ay : ay / ax;
  const bool far = r > kTan15;
  const double u = far ? (kSqrt3 * r - 1.0) / (r + kSqrt3) : r;
  // the series' terms past u: u^3 (-1/3 + z/5 - z^2/7 + ... + z^9/21), z = u^2, in Estrin's order
  // (pairs, then powers of z^2: a short dependency chain)
  const double z = u * u, z2 = z * z, z4 = z2 * z2, z8 = z4 * z4;
  const double q0 = -1.0 / 3.0 + z * (1.0 / 5.0), q1 = -1.0 / 7.0 + z * (1.0 / 9.0);
  const double q2 = -1.0 / 11.0 + z * (1.0 / 13.0), q3 = -1.0 / 15.0 + z * (1.0 / 17.0);
  const double q4 = -1.0 / 19.0 + z * (1.0 / 21.0);
  const double p = (q0 + z2 * q1) + z4 * (q2 + z2 * q3) + z8 * q4;
  double a = u + u * (z * p);
  if (far) a += kPi6;
  if (steep) a = kPi2 - a;
  if (x < 0.0) a = kPi - a;
  return static_cast<float>(y < 0.0 ? -a : a);
}
inline double bearing(double y, double x) { return std::atan2(y, x); }

// The same wrap by range reduction (leg_pass.cpp defines TORCHSLAM_EKF_RANGE_WRAP): an angle in
// [-pi, pi] (pi rounded to T) is returned as it is, any other one less the nearest multiple of 2 pi
// (float: reduced in double; double: 2 pi in two parts). It agrees with atan2(sin a, cos a) to an ulp of
// the result, but for an angle within an ulp of +-pi, where either may return the other end (the
// torch loop's SLEEF and the C library's atan2 differ there as well); it costs a compare instead of
// sin, cos and atan2.
inline float wrap(float a) {
  constexpr float kPi = 3.14159265358979323846f;
  if (a >= -kPi && a <= kPi) return a;
  constexpr double kTwoPi = 6.28318530717958647692, kInvTwoPi = 0.15915494309189533577;
  const double x = static_cast<double>(a);
  return static_cast<float>(x - kTwoPi * std::nearbyint(x * kInvTwoPi));
}
inline double wrap(double a) {
  constexpr double kPi = 3.14159265358979323846;
  if (a >= -kPi && a <= kPi) return a;
  constexpr double kTwoPiHi = 6.28318530717958623200, kTwoPiLo = 2.44929359829470635445e-16;
  constexpr double kInvTwoPi = 0.15915494309189533577;
  const double k = std::nearbyint(a * kInvTwoPi);
  return (a - k * kTwoPiHi) - k * kTwoPiLo;
}
#endif

// Asks for the rows of one filter's covariance (d x d) that its step touches, the pose rows and those
// of initialised slots, to be brought into cache ahead of their use (a hint; the next filter's, while
// this one computes: the pass is otherwise bound by fetching each covariance).
template <typename T>
inline void prefetch_cov(const T* P, int64_t d, const bool* init, int64_t L) {
#if defined(__GNUC__) || defined(__clang__)
  const int64_t row = d * static_cast<int64_t>(sizeof(T));
  const auto rows = [&](int64_t first, int64_t n) {
    const char* p = reinterpret_cast<const char*>(P + first * d);
    for (int64_t o = 0; o < n * row; o += 64) __builtin_prefetch(p + o, 1, 3);
  };
  rows(0, 3);
  for (int64_t j = 0; j < L; ++j)
    if (init[j]) rows(3 + 2 * j, 2);
#else
  (void)P;
  (void)d;
  (void)init;
  (void)L;
#endif
}

// The state indices a filter's step can change: the pose (0, 1, 2) and both coordinates of every
// initialised slot, in slot order; returns their number. Rows and columns of the other slots are exactly
// zero (the Belief invariant), stay zero under the prediction and the update (their entries of U, K, W
// vanish) and are skipped; a slot initialised during the step is appended to the list.
inline int64_t active_indices(const bool* init, int64_t L, int64_t* idx) {
  int64_t n = 0;
  idx[n++] = 0;
  idx[n++] = 1;
  idx[n++] = 2;
  for (int64_t j = 0; j < L; ++j) {
    if (init[j]) {
      idx[n++] = 3 + 2 * j;
      idx[n++] = 4 + 2 * j;
    }
  }
  return n;
}

// Noise parameters of the odometry model (torchslam/motion.py), eqs. (5)-(6), in the filter's dtype.
template <typename T>
struct Motion {
  T sigma_trans, sigma_theta, floor_trans, floor_theta;
};

// The covariance writes of the prediction for one filter, in place on P (d x d): with the heading row
// h = P[2, 3:] (unchanged), P[0, 3:] += g02 h, P[1, 3:] += g12 h, the pose columns mirror the pose rows,
// and the pose block becomes S (3 x 3, row-major). g02, g12 are G[0, 2], G[1, 2]. Only the map indices
// idx[3..n) are visited (active_indices; elsewhere h is zero and nothing changes).
template <typename T>
TORCHSLAM_INLINE void filter_predict_cov(T* P, int64_t d, T g02, T g12, const T* S, const int64_t* idx, int64_t n) {
  T* r0 = P;
  T* r1 = P + d;
  const T* r2 = P + 2 * d;
  for (int64_t t = 3; t < n; ++t) {
    const int64_t k = idx[t];
    r0[k] += g02 * r2[k];
    r1[k] += g12 * r2[k];
    P[k * d] = r0[k];
    P[k * d + 1] = r1[k];
  }
  for (int64_t a = 0; a < 3; ++a)
    for (int64_t b = 0; b < 3; ++b) P[a * d + b] = S[a * 3 + b];
}

// EKFSLAM.predict for one active filter, in place on mu (d) and P (d x d); u = (dt, dth).
// The same products as the torch code: Q = (V M) V^T, G Pxx G^T = (G Pxx) G^T, Sxx = (A + A^T) / 2.
template <typename T>
TORCHSLAM_INLINE void filter_predict(T* mu, T* P, int64_t d, const T* u, const Motion<T>& m, const int64_t* idx,
                           int64_t n) {
  const T th = mu[2], dt = u[0], dth = u[1];
  const T c = std::cos(th), s = std::sin(th);
  // 1. Jacobians at the prior pose (MotionModel.jacobians): G = I + g02 e0 e2^T + g12 e1 e2^T
  const T g02 = -dt * s, g12 = dt * c;
  // 2. M = diag(std^2), std = sigma |u| + floor (MotionModel.noise_std, eqs. (5)-(6)); Q = V M V^T
  const T n0 = m.sigma_trans * std::abs(dt) + m.floor_trans;
  const T n1 = m.sigma_theta * std::abs(dth) + m.floor_theta;
  const T m0 = n0 * n0, m1 = n1 * n1;
  const T cm = c * m0, sm = s * m0;  // V M = [[c m0, 0], [s m0, 0], [0, m1]]
  const T Q[9] = {cm * c, cm * s, T(0), sm * c, sm * s, T(0), T(0), T(0), m1};
  // 3. A = (G Pxx) G^T + Q, Sxx = sym(A); the pose block is read before any write
  T GP[9];
  for (int64_t k = 0; k < 3; ++k) {
    GP[k] = P[k] + g02 * P[2 * d + k];
    GP[3 + k] = P[d + k] + g12 * P[2 * d + k];
    GP[6 + k] = P[2 * d + k];
  }
  T A[9];
  for (int64_t a = 0; a < 3; ++a) {
    A[3 * a] = (GP[3 * a] + GP[3 * a + 2] * g02) + Q[3 * a];
    A[3 * a + 1] = (GP[3 * a + 1] + GP[3 * a + 2] * g12) + Q[3 * a + 1];
    A[3 * a + 2] = GP[3 * a + 2] + Q[3 * a + 2];
  }
  T S[9];
  for (int64_t a = 0; a < 3; ++a)
    for (int64_t b = 0; b < 3; ++b) S[3 * a + b] = T(0.5) * (A[3 * a + b] + A[3 * b + a]);
  // 4. the mean (MotionModel.forward, eqs. (7)-(9)) and the covariance writes
  mu[0] += dt * c;
  mu[1] += dt * s;
  mu[2] = wrap(th + dth);
  filter_predict_cov(P, d, g02, g12, S, idx, n);
}

// P <- sym(P + K W^T - U K^T) for the active rows idx[0..n) of P (d x d), every column below span; the
// columns U0, U1 (U = P H^T), K0, K1 (K = U S^-1) and W0, W1 (W = K S - U) are zero at the indices that
// are not active. Entry (k, l) is 0.5 (fwd + bwd) with fwd = (P_kl + (K_k . W_l)) - (U_k . K_l) and
// bwd = (P_kl + (K_l . W_k)) - (U_l . K_k) (the transpose, which reads P_kl for P_lk: P is symmetric).
// Entry (l, k) swaps fwd and bwd and reads the same P_lk = P_kl, and + and * commute exactly, so it
// equals entry (k, l) bit for bit: each row is computed on its own (it reads and writes only itself),
// both triangles, contiguous and vectorisable; P stays exactly symmetric; inactive rows and columns stay
// zero (every product is with a zero there). The result is that of computing each pair once.
template <typename T>
TORCHSLAM_INLINE void sym_update_rows(T* __restrict P, int64_t d, const T* __restrict U0, const T* __restrict U1,
                            const T* __restrict K0, const T* __restrict K1, const T* __restrict W0,
                            const T* __restrict W1, const int64_t* idx, int64_t n, int64_t span) {
  for (int64_t t = 0; t < n; ++t) {
    const int64_t k = idx[t];
    T* __restrict row = P + k * d;
    const T ka = K0[k], kb = K1[k], wa = W0[k], wb = W1[k], ua = U0[k], ub = U1[k];
    for (int64_t l = 0; l < span; ++l) {
      const T p = row[l];
      const T fwd = (p + (ka * W0[l] + kb * W1[l])) - (ua * K0[l] + ub * K1[l]);
      const T bwd = (p + (K0[l] * wa + K1[l] * wb)) - (U0[l] * ka + U1[l] * kb);
      row[l] = T(0.5) * (fwd + bwd);
    }
  }
}

// The sequential update of one filter (EKFSLAM._update_sequential), in place on mu (d), P (d x d) and
// init (L); writes the diagnostics of the visible slots into innov (L, 2), nis, updated, initialized,
// gated (L), which the caller zero-filled. Prop: R is scaled to the range (proportional noise model; a
// template parameter, so that the constant model's loop is the one without it). scratch: 6 stride
// values; idx holds the n active indices (active_indices) and gains those of the slots initialised here.
// Loops run over the active indices, or over every index below the last active one where the entries of
// the others are exactly zero (the columns of U, K, W of inactive indices), so the result is the full
// update's.
//
// Layout. Full (Compact false, the Belief's): mu (d), P (d x d) with stride = d, slot j at 3 + 2j.
// Compact (the leg pass's working copy, leg_pass.cpp): the pose, then the initialised slots in the order
// they were initialised, at pos[j] (pos[j] < 0: not initialised; a slot initialised here takes the next
// two places, n and n + 1), P (stride x stride, stride >= d) zero outside its leading n x n block,
// idx = 0, 1, 2, ...; the loops over all indices run to n rounded up to kLanes (zeros past n). Every entry
// is computed by the same operations in both layouts: the results are equal bit for bit.
constexpr int64_t kLanes = 4;  // [-] compact loops run to a multiple of this (zeros past the active block)

inline int64_t round_lanes(int64_t n) { return (n + kLanes - 1) / kLanes * kLanes; }

template <typename T, bool Prop, bool Compact = false>
TORCHSLAM_INLINE void filter_update(T* mu, T* P, bool* init, const T* z, const bool* vis, const T* R, T gate, int64_t L,
                          T* innov, T* nis, bool* updated, bool* initialized, bool* gated, T* scratch,
                          int64_t* idx, int64_t n, int64_t stride = 0, int64_t* pos = nullptr) {
  const int64_t d = Compact ? stride : 3 + 2 * L;  // P's row stride
  T* U0 = scratch;  // columns of U = P H^T
  T* U1 = U0 + d;
  T* K0 = U1 + d;  // columns of K = U S^-1
  T* K1 = K0 + d;
  T* W0 = K1 + d;  // columns of W = K S - U
  T* W1 = W0 + d;
  const T eps = static_cast<T>(kEpsSq);
  // the active indices lie below span (full layout: idx is increasing up to here)
  int64_t span = Compact ? round_lanes(n) : idx[n - 1] + 1;
  for (int64_t j = 0; j < L; ++j) {
    if (!vis[j]) continue;
    if (Compact && !init[j]) pos[j] = n;  // a first sighting takes the next two places
    const int64_t i = Compact ? pos[j] : 3 + 2 * j;
    const T* Pp0 = P;          // pose rows of P (= pose columns, P symmetric)
    const T* Pp1 = P + d;
    const T* Pp2 = P + 2 * d;
    if (init[j]) {
      // 1. h(mu) and its Jacobians (RangeBearingSensor.forward / jacobians)
      const T dx = mu[i] - mu[0], dy = mu[i + 1] - mu[1];
      const T q = std::max(dx * dx + dy * dy, eps);
      const T r = std::sqrt(q);
      const T zr = r, zb = wrap(bearing(dy, dx) - mu[2]);
      const T hx00 = -dx / r, hx01 = -dy / r;              // Hx row 0: (-dx/r, -dy/r, 0)
      const T hx10 = dy / q, hx11 = -dx / q;               // Hx row 1: (dy/q, -dx/q, -1)
      const T hm00 = -hx00, hm01 = -hx01, hm10 = -hx10, hm11 = -hx11;  // Hm = -Hx[:, :2]
      // R at the predicted range (proportional model: D R D, D = diag(r, 1)), else R as given
      T ra = R[0], rb = R[1], rc = R[2], rd = R[3];
      if (Prop) {
        ra = R[0] * (r * r);
        rb = R[1] * r;
        rc = R[2] * r;
      }
      // 2. U = P H^T from the rows 0, 1, 2, i, i+1 of P, over every index below `span` (the entries of
      //    inactive indices are those of zero columns of P: exactly zero)
      const T* Pm0 = P + i * d;
      const T* Pm1 = Pm0 + d;
      for (int64_t k = 0; k < span; ++k) {
        U0[k] = (Pp0[k] * hx00 + Pp1[k] * hx01) + (Pm0[k] * hm00 + Pm1[k] * hm01);
        U1[k] = (Pp0[k] * hx10 + Pp1[k] * hx11 - Pp2[k]) + (Pm0[k] * hm10 + Pm1[k] * hm11);
      }
      // 3. S = sym(Hx U[:3] + Hm U[i:i+2] + R) and its closed-form inverse
      const T s00 = (hx00 * U0[0] + hx01 * U0[1]) + (hm00 * U0[i] + hm01 * U0[i + 1]) + ra;
      const T s01 = (hx00 * U1[0] + hx01 * U1[1]) + (hm00 * U1[i] + hm01 * U1[i + 1]) + rb;
      const T s10 = (hx10 * U0[0] + hx11 * U0[1] - U0[2]) + (hm10 * U0[i] + hm11 * U0[i + 1]) + rc;
      const T s11 = (hx10 * U1[0] + hx11 * U1[1] - U1[2]) + (hm10 * U1[i] + hm11 * U1[i + 1]) + rd;
      const T a = s00, b = T(0.5) * (s01 + s10), c = b, e = s11;
      const T det = a * e - b * c;
      const T i00 = e / det, i01 = -b / det, i10 = -c / det, i11 = a / det;
      // 4. innovation, NIS, gate
      const T nu0 = z[2 * j] - zr;
      const T nu1 = wrap(z[2 * j + 1] - zb);
      const T g = (nu0 * i00 + nu1 * i10) * nu0 + (nu0 * i01 + nu1 * i11) * nu1;
      if (g > gate) {  // rejected: K = 0, the belief is unchanged
        gated[j] = true;
        continue;
      }
      innov[2 * j] = nu0;
      innov[2 * j + 1] = nu1;
      nis[j] = g;
      updated[j] = true;
      // 5. K = U S^-1, mu += K nu, W = K S - U
      for (int64_t k = 0; k < span; ++k) {
        const T k0 = U0[k] * i00 + U1[k] * i10;
        const T k1 = U0[k] * i01 + U1[k] * i11;
        K0[k] = k0;
        K1[k] = k1;
        W0[k] = (k0 * a + k1 * c) - U0[k];
        W1[k] = (k0 * b + k1 * e) - U1[k];
      }
      for (int64_t t = 0; t < n; ++t) mu[idx[t]] += K0[idx[t]] * nu0 + K1[idx[t]] * nu1;
      // 6. P <- sym(P + K W^T - U K^T): sym_update_rows
      sym_update_rows(P, d, U0, U1, K0, K1, W0, W1, idx, n, span);
    } else {
      // 7. first sighting: inverse sensor model (RangeBearingSensor.inverse / inverse_jacobians)
      const T r = z[2 * j], br = z[2 * j + 1];
      const T ang = mu[2] + br;
      const T ca = std::cos(ang), sa = std::sin(ang);
      mu[i] = mu[0] + r * ca;
      mu[i + 1] = mu[1] + r * sa;
      const T g02 = -r * sa, g12 = r * ca;  // Gx = [[1, 0, g02], [0, 1, g12]]
      const T z00 = ca, z01 = -r * sa, z10 = sa, z11 = r * ca;  // Gz
      // R at the measured range (proportional model: D R D, D = diag(r, 1)), else R as given
      T ra = R[0], rb = R[1], rc = R[2], rd = R[3];
      if (Prop) {
        ra = R[0] * (r * r);
        rb = R[1] * r;
        rc = R[2] * r;
      }
      // cross-covariance rows Gx P_x,* (slot columns replaced by P_mm below)
      for (int64_t t = 0; t < n; ++t) {
        const int64_t k = idx[t];
        W0[k] = Pp0[k] + g02 * Pp2[k];
        W1[k] = Pp1[k] + g12 * Pp2[k];
      }
      // P_mm = (Gx Pxx) Gx^T + (Gz R) Gz^T, symmetrised; (Gx Pxx) rows are W0[:3], W1[:3]
      const T m00 = (W0[0] + W0[2] * g02) + ((z00 * ra + z01 * rc) * z00 + (z00 * rb + z01 * rd) * z01);
      const T m01 = (W0[1] + W0[2] * g12) + ((z00 * ra + z01 * rc) * z10 + (z00 * rb + z01 * rd) * z11);
      const T m10 = (W1[0] + W1[2] * g02) + ((z10 * ra + z11 * rc) * z00 + (z10 * rb + z11 * rd) * z01);
      const T m11 = (W1[1] + W1[2] * g12) + ((z10 * ra + z11 * rc) * z10 + (z10 * rb + z11 * rd) * z11);
      const T off = T(0.5) * (m01 + m10);
      W0[i] = m00;
      W0[i + 1] = off;
      W1[i] = off;
      W1[i + 1] = m11;
      T* r0 = P + i * d;
      T* r1 = r0 + d;
      idx[n++] = i;  // the slot joins the active indices (its other entries stay zero)
      idx[n++] = i + 1;
      span = Compact ? round_lanes(n) : std::max(span, i + 2);
      for (int64_t t = 0; t < n; ++t) {
        const int64_t k = idx[t];
        r0[k] = W0[k];
        r1[k] = W1[k];
        P[k * d + i] = W0[k];
        P[k * d + i + 1] = W1[k];
      }
      init[j] = true;
      initialized[j] = true;
    }
  }
  mu[2] = wrap(mu[2]);  // the pose heading stays wrapped
}

// R (2, 2) of the filter's dtype, row-major.
template <typename T>
inline std::array<T, 4> matrix2(const at::Tensor& R) {
  TORCH_CHECK(R.sizes() == at::IntArrayRef({2, 2}), "need R (2, 2)");
  const at::Tensor Rc = R.to(at::kCPU, c10::CppTypeToScalarType<T>::value).contiguous();
  const T* r = Rc.data_ptr<T>();
  return {r[0], r[1], r[2], r[3]};
}

// EKFSLAM.step, each filter's prediction and sequential update in one pass over its covariance: an
// active filter is predicted (filter_predict) and then updated with its visible slots (filter_update);
// an inactive one keeps its belief and updates no slot (its visible slots are masked out), only its
// heading is re-wrapped as the update does. control == nullptr: no prediction (sequential_update).
template <typename T>
void step_all(at::Tensor& mean, at::Tensor& cov, at::Tensor& init, const at::Tensor* control,
              const at::Tensor& z, const at::Tensor& visible, const bool* act, const at::Tensor& R,
              bool prop, const Motion<T>& motion, double gate, at::Tensor& innovation, at::Tensor& nis,
              at::Tensor& updated, at::Tensor& initialized, at::Tensor& gated) {
  const int64_t B = init.size(0), L = init.size(1), d = 3 + 2 * L;
  T* mu = mean.data_ptr<T>();
  T* P = cov.data_ptr<T>();
  bool* in = init.data_ptr<bool>();
  const T* u = control == nullptr ? nullptr : control->data_ptr<T>();
  const T* zz = z.data_ptr<T>();
  const bool* vis = visible.data_ptr<bool>();
  const std::array<T, 4> Rv = matrix2<T>(R);
  const T thr = static_cast<T>(gate);
  T* inn = innovation.data_ptr<T>();
  T* ni = nis.data_ptr<T>();
  bool* up = updated.data_ptr<bool>();
  bool* ini = initialized.data_ptr<bool>();
  bool* ga = gated.data_ptr<bool>();
  at::parallel_for(0, B, 256, [&](int64_t lo, int64_t hi) {
    std::vector<T> scratch(6 * d);
    std::vector<int64_t> idx(d);
    const std::unique_ptr<bool[]> hidden(new bool[std::max<int64_t>(L, 1)]());  // an inactive filter's mask
    for (int64_t b = lo; b < hi; ++b) {
      const bool on = act == nullptr || act[b];
      if (b + 1 < hi) prefetch_cov(P + (b + 1) * d * d, d, in + (b + 1) * L, L);
      const int64_t n = active_indices(in + b * L, L, idx.data());
      if (on && u != nullptr) filter_predict<T>(mu + b * d, P + b * d * d, d, u + 2 * b, motion, idx.data(), n);
      std::fill_n(inn + b * 2 * L, 2 * L, T(0));  // the diagnostics arrive unfilled (torch.empty)
      std::fill_n(ni + b * L, L, T(0));
      std::fill_n(up + b * L, L, false);
      std::fill_n(ini + b * L, L, false);
      std::fill_n(ga + b * L, L, false);
      const bool* seen = on ? vis + b * L : hidden.get();
      if (prop) {
        filter_update<T, true>(mu + b * d, P + b * d * d, in + b * L, zz + b * 2 * L, seen, Rv.data(), thr, L,
                               inn + b * 2 * L, ni + b * L, up + b * L, ini + b * L, ga + b * L, scratch.data(),
                               idx.data(), n);
      } else {
        filter_update<T, false>(mu + b * d, P + b * d * d, in + b * L, zz + b * 2 * L, seen, Rv.data(), thr, L,
                                inn + b * 2 * L, ni + b * L, up + b * L, ini + b * L, ga + b * L, scratch.data(),
                                idx.data(), n);
      }
    }
  });
}

// The shapes, devices and dtypes sequential_update and step need (see there); `name` prefixes the errors.
void check_update_args(const char* name, const at::Tensor& mean, const at::Tensor& cov,
                       const at::Tensor& init, const at::Tensor& z, const at::Tensor& visible,
                       const at::Tensor& innovation, const at::Tensor& nis, const at::Tensor& updated,
                       const at::Tensor& initialized, const at::Tensor& gated) {
  TORCH_CHECK(init.dim() == 2, name, ": need init (B, L)");
  const int64_t B = init.size(0), L = init.size(1), d = 3 + 2 * L;
  TORCH_CHECK(mean.sizes() == at::IntArrayRef({B, d}) && cov.sizes() == at::IntArrayRef({B, d, d}), name,
              ": need mean (B, 3 + 2L) and cov (B, d, d)");
  TORCH_CHECK(z.sizes() == at::IntArrayRef({B, L, 2}) && visible.sizes() == init.sizes(), name,
              ": need z (B, L, 2) and visible (B, L)");
  TORCH_CHECK(innovation.sizes() == z.sizes() && nis.sizes() == init.sizes() && updated.sizes() == init.sizes() &&
                  initialized.sizes() == init.sizes() && gated.sizes() == init.sizes(),
              name, ": need innovation (B, L, 2) and nis / updated / initialized / gated (B, L)");
  for (const auto* t : {&mean, &cov, &init, &z, &visible, &innovation, &nis, &updated, &initialized, &gated}) {
    TORCH_CHECK(t->device().is_cpu() && t->is_contiguous(), name, ": CPU contiguous tensors only");
  }
  for (const auto* t : {&init, &visible, &updated, &initialized, &gated}) {
    TORCH_CHECK(t->scalar_type() == at::kBool, name, ": bool masks");
  }
  TORCH_CHECK(cov.scalar_type() == mean.scalar_type() && z.scalar_type() == mean.scalar_type() &&
                  nis.scalar_type() == mean.scalar_type() && innovation.scalar_type() == mean.scalar_type(),
              name, ": one floating dtype");
}

// In place on mean (B, d), cov (B, d, d), init (B, L) and the outputs innovation (B, L, 2), nis (B, L),
// updated / initialized / gated (B, L) (every entry written: zeros where a slot was not updated);
// z (B, L, 2), visible (B, L), R (2, 2) (the sensor's unit_cov), proportional: R scaled to each range
// (the proportional noise model; see filter_update). All CPU, contiguous, one floating dtype (float32 or
// float64); masks bool.
void sequential_update(at::Tensor mean, at::Tensor cov, at::Tensor init, at::Tensor z,
                       at::Tensor visible, at::Tensor R, bool proportional, double gate,
                       at::Tensor innovation, at::Tensor nis, at::Tensor updated, at::Tensor initialized,
                       at::Tensor gated) {
  check_update_args("sequential_update", mean, cov, init, z, visible, innovation, nis, updated, initialized, gated);
  if (mean.scalar_type() == at::kDouble) {
    step_all<double>(mean, cov, init, nullptr, z, visible, nullptr, R, proportional, Motion<double>{}, gate,
                     innovation, nis, updated, initialized, gated);
  } else if (mean.scalar_type() == at::kFloat) {
    step_all<float>(mean, cov, init, nullptr, z, visible, nullptr, R, proportional, Motion<float>{}, gate,
                    innovation, nis, updated, initialized, gated);
  } else {
    TORCH_CHECK(false, "sequential_update: float32 or float64 only");
  }
}

// The covariance part of EKFSLAM.predict, in place on cov (B, d, d): with the heading row h = P[2, 3:]
// (read first), P[0, 3:] += g02 h, P[1, 3:] += g12 h, the pose columns mirror the pose rows, and the
// pose block becomes Sxx (B, 3, 3). g02, g12 (B,) are G[0, 2], G[1, 2] (zero for inactive filters).
template <typename T>
void predict_all(at::Tensor& cov, const at::Tensor& g02, const at::Tensor& g12, const at::Tensor& Sxx) {
  const int64_t B = cov.size(0), d = cov.size(1);
  T* P = cov.data_ptr<T>();
  const T* a = g02.data_ptr<T>();
  const T* c = g12.data_ptr<T>();
  const T* S = Sxx.data_ptr<T>();
  at::parallel_for(0, B, 256, [&](int64_t lo, int64_t hi) {
    std::vector<int64_t> all(d);  // no mask here: every index
    for (int64_t k = 0; k < d; ++k) all[k] = k;
    for (int64_t b = lo; b < hi; ++b) filter_predict_cov<T>(P + b * d * d, d, a[b], c[b], S + b * 9, all.data(), d);
  });
}

void predict_cov(at::Tensor cov, at::Tensor g02, at::Tensor g12, at::Tensor Sxx) {
  const int64_t B = cov.size(0), d = cov.size(1);
  TORCH_CHECK(cov.dim() == 3 && cov.size(2) == d && d >= 3, "predict_cov: need cov (B, d, d)");
  TORCH_CHECK(g02.numel() == B && g12.numel() == B && Sxx.numel() == 9 * B, "predict_cov: need (B,) and (B, 3, 3)");
  for (const auto* t : {&cov, &g02, &g12, &Sxx}) {
    TORCH_CHECK(t->device().is_cpu() && t->is_contiguous() && t->scalar_type() == cov.scalar_type(),
                "predict_cov: CPU contiguous tensors of one dtype only");
  }
  if (cov.scalar_type() == at::kDouble) {
    predict_all<double>(cov, g02, g12, Sxx);
  } else if (cov.scalar_type() == at::kFloat) {
    predict_all<float>(cov, g02, g12, Sxx);
  } else {
    TORCH_CHECK(false, "predict_cov: float32 or float64 only");
  }
}

// One filter step in place: the arguments of sequential_update plus control (B, 2) of the same dtype,
// active (B,) bool or None (all active), proportional (after R) as in sequential_update, and the motion
// model's sigma_trans, sigma_theta, floor_trans, floor_theta (eqs. (5)-(6), rounded to the dtype as
// MotionModel.noise_std rounds them).
void step(at::Tensor mean, at::Tensor cov, at::Tensor init, at::Tensor control, at::Tensor z,
          at::Tensor visible, std::optional<at::Tensor> active, at::Tensor R, bool proportional,
          double sigma_trans, double sigma_theta, double floor_trans, double floor_theta, double gate,
          at::Tensor innovation, at::Tensor nis, at::Tensor updated, at::Tensor initialized,
          at::Tensor gated) {
  check_update_args("step", mean, cov, init, z, visible, innovation, nis, updated, initialized, gated);
  const int64_t B = init.size(0);
  TORCH_CHECK(control.sizes() == at::IntArrayRef({B, 2}) && control.device().is_cpu() &&
                  control.is_contiguous() && control.scalar_type() == mean.scalar_type(),
              "step: need control (B, 2), CPU, contiguous, of the mean's dtype");
  const bool* act = nullptr;
  if (active.has_value()) {
    TORCH_CHECK(active->sizes() == at::IntArrayRef({B}) && active->device().is_cpu() && active->is_contiguous() &&
                    active->scalar_type() == at::kBool,
                "step: need active (B,) bool, CPU, contiguous");
    act = active->data_ptr<bool>();
  }
  if (mean.scalar_type() == at::kDouble) {
    const Motion<double> m{sigma_trans, sigma_theta, floor_trans, floor_theta};
    step_all<double>(mean, cov, init, &control, z, visible, act, R, proportional, m, gate, innovation, nis, updated,
                     initialized, gated);
  } else if (mean.scalar_type() == at::kFloat) {
    const Motion<float> m{static_cast<float>(sigma_trans), static_cast<float>(sigma_theta),
                          static_cast<float>(floor_trans), static_cast<float>(floor_theta)};
    step_all<float>(mean, cov, init, &control, z, visible, act, R, proportional, m, gate, innovation, nis, updated,
                    initialized, gated);
  } else {
    TORCH_CHECK(false, "step: float32 or float64 only");
  }
}

}  // namespace

// leg_pass.cpp includes this file for the filter functions above and defines its own module.
#ifndef TORCHSLAM_EKF_NO_MODULE
// registered as operators of the namespace TORCH_EXTENSION_NAME (the build's keyed name, so that two builds
// never share one); the extra macro level expands the name before TORCH_LIBRARY pastes it
#define TORCHSLAM_LIBRARY(ns, m) TORCH_LIBRARY(ns, m)
TORCHSLAM_LIBRARY(TORCH_EXTENSION_NAME, m) {
  m.def("sequential_update", &sequential_update);  // fused sequential EKF-SLAM update (in place)
  m.def("predict_cov", &predict_cov);  // covariance part of the EKF-SLAM prediction (in place)
  m.def("step", &step);  // fused prediction and sequential update, one pass per filter (in place)
}
#endif  // TORCHSLAM_EKF_NO_MODULE
