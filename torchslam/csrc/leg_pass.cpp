// Whole-leg forward pass (torchslam.rollout.Simulator.leg, forward-only): one C++ loop per filter over
// the control steps of its leg, filters in parallel (at::parallel_for).
//
// The same algorithm, in the same arithmetic order, as the torch loop of Simulator.leg
// (torchslam/rollout.py); per control step of a running leg:
//   1. command from the *estimated* pose mu (torchslam/controller.py):
//      spline tracker: carrot = first sample of the path, from the previous carrot index on, within the
//        carrot window, with max(|p - mu_xy|^2, 1e-18) >= c (c: sqrt_bound(lookahead)), else the window's
//        last sample; linear interpolation to distance d between that sample and the one before;
//        e = wrap(atan2(carrot - mu_xy) - mu_theta), omega = kp e + kd wrap(e - e_prev) / dt clamped to
//        +-max_turn_rate, v = speed clamp(cos e, min_speed_fraction, 1), u = (v dt, omega dt);
//      hand controller: point turn u = (0, clamp(e, +-hand_turn_step)) while turning, then
//        u = (min(max(along, 0), step_length), 0);
//   2. true motion (torchslam/motion.py, eqs. 5-9) with the pre-drawn normals eps_m of this step:
//      u' = u + (sigma |u| + floor) eps_m,  x' = x + u'_0 cos(theta), y' = y + u'_0 sin(theta),
//      theta' = wrap(theta + u'_1);
//   3. readings of every landmark from the new true pose (torchslam/sensor.py): r = sqrt(max(q, 1e-12)),
//      b = wrap(atan2(dy, dx) - theta), z_r = r + sigma_r eps (constant) or r + (sigma_r r) eps
//      (proportional), z_b = wrap(b + sigma_b eps); visible: q <= c_hi and q >= c_lo (the sqrt bounds of
//      max_range / min_range) for the full circle, else r in [min, max] and |b| <= fov / 2 (readings of
//      slots not seen are not computed: the filter never reads them);
//   4. the filter step (ekf_update.cpp: filter_predict, filter_update);
//   5. metrics: path += |u'_0|, max_turn = max(max_turn, |u_1|), total_turn += |u_1|,
//      max_line = max(max_line, distance of the true position from the segment line_start -> goal),
//      steps += 1; the leg ends when |goal - mu_xy|^2 < goal_tolerance^2 (hand: or, driving, along <= 1e-6).
// A finished leg is held (nothing of it changes). The caller runs `leg_run` on blocks of K steps (the
// noise of those steps, drawn as the torch loop draws them) until every leg has ended or the cap is hit;
// the end-of-leg metrics (traces, determinant, SSE) are the torch functions of the returned belief.
// wrap by range reduction, not atan2(sin a, cos a) (ekf_update.cpp; it was half of the pass's libm
// time): the same angle to an ulp, as the pass's atan2 and sin/cos differ from torch's by an ulp already
#define TORCHSLAM_EKF_NO_MODULE
#define TORCHSLAM_EKF_RANGE_WRAP
#include "ekf_update.cpp"

#include <atomic>
#include <utility>

namespace {

// Parameters of the pass, in the order of the `params` vector of leg_run (all rounded to the dtype).
enum Param : int64_t {
  kSpeed,
  kDt,
  kMaxTurnRate,
  kLookahead,
  kKp,
  kKd,
  kGoalTolSq,
  kMinSpeedFraction,
  kCarrotBound,  // sqrt_bound(lookahead, dtype, upper=False)
  kEps18,        // 1e-18 in the dtype (the carrot search's clamp)
  kHandTurnStep,
  kStepLength,
  kSigmaTrans,
  kSigmaTheta,
  kFloorTrans,
  kFloorTheta,
  kSigmaRange,
  kSigmaBearing,
  kMaxRange,
  kMinRange,
  kHalfFov,
  kRangeHi,  // sqrt_bound(max_range, upper=True)
  kRangeLo,  // sqrt_bound(min_range, upper=False)
  kGate,
  kNumParams
};

template <typename T>
struct LegParams {
  T speed, dt, max_turn_rate, lookahead, kp, kd, goal_tol_sq, min_speed_fraction, carrot_bound, eps18;
  T hand_turn_step, step_length, sigma_range, sigma_bearing, max_range, min_range, half_fov, range_hi,
      range_lo, gate;
  Motion<T> motion;
  int64_t window;
  bool hand, proportional, full_fov, none_visible, skip_lo;
};

template <typename T>
inline T clamp(T x, T lo, T hi) {
  return std::min(std::max(x, lo), hi);
}

// A thread's work space for leg_filter: the filter's compact working copy (ekf_update.cpp, filter_update,
// "Compact"): mean mc (D) and covariance Pc (D x D, D = d rounded up to kLanes), the compact place of
// each slot and the scratch of the update.
template <typename T>
struct Work {
  int64_t L, d, D;
  std::vector<T> mc, Pc, scratch, z, diag;
  std::vector<int64_t> idx, pos, full;
  std::unique_ptr<bool[]> flags;
  explicit Work(int64_t L_)
      : L(L_),
        d(3 + 2 * L_),
        D(round_lanes(3 + 2 * L_)),
        mc(D),
        Pc(D * D),
        scratch(6 * D),
        z(2 * L_ + 1),
        diag(3 * L_ + 1),
        idx(D),
        pos(L_ + 1),
        full(D),
        flags(new bool[4 * std::max<int64_t>(L_, 1)]()) {
    for (int64_t a = 0; a < D; ++a) idx[a] = a;
  }
  // the filter's belief (mu (d), P (d x d), init (L)) into the compact copy; returns n
  int64_t gather(const T* mu, const T* P, const bool* init) {
    int64_t n = 3;
    full[0] = 0;
    full[1] = 1;
    full[2] = 2;
    for (int64_t j = 0; j < L; ++j) {
      pos[j] = -1;
      if (init[j]) {
        pos[j] = n;
        full[n++] = 3 + 2 * j;
        full[n++] = 4 + 2 * j;
      }
    }
    std::fill(Pc.begin(), Pc.end(), T(0));
    std::fill(mc.begin(), mc.end(), T(0));
    for (int64_t a = 0; a < n; ++a) {
      mc[a] = mu[full[a]];
      const T* row = P + full[a] * d;
      T* out = Pc.data() + a * D;
      for (int64_t b = 0; b < n; ++b) out[b] = row[full[b]];
    }
    return n;
  }
  // the compact copy back into the filter's belief (entries of slots never initialised stay zero)
  void scatter(T* mu, T* P) {
    int64_t n = 3;
    for (int64_t j = 0; j < L; ++j) {
      if (pos[j] >= 0) {
        full[pos[j]] = 3 + 2 * j;
        full[pos[j] + 1] = 4 + 2 * j;
        n += 2;
      }
    }
    for (int64_t a = 0; a < n; ++a) {
      mu[full[a]] = mc[a];
      T* row = P + full[a] * d;
      const T* in = Pc.data() + a * D;
      for (int64_t b = 0; b < n; ++b) row[full[b]] = in[b];
    }
  }
};

// Sample s of the leg's spline, ((a t + b) t + c) t + d at t = ts[s] (torchslam/spline.py, spline_eval:
// the same operations, so the same point bit for bit as the torch path's samples); coef (4, 2): a, b, c, d.
template <typename T>
inline void spline_point(const T* coef, const T* ts, int64_t s, T& x, T& y) {
  const T t = ts[s];
  x = ((coef[0] * t + coef[2]) * t + coef[4]) * t + coef[6];
  y = ((coef[1] * t + coef[3]) * t + coef[5]) * t + coef[7];
}

// One leg of one filter for up to K steps; see the file comment. Pointers are this filter's rows. The
// filter runs on the compact copy of w (gathered here, scattered back when the leg ends or the block is
// over): the same arithmetic as on the full belief, over the active block only.
template <typename T, bool Prop>
TORCHSLAM_INLINE void leg_filter(const LegParams<T>& p, int64_t L, int64_t N, int64_t K, int64_t G, int64_t group, T* pose,
                T* mu_full, T* P_full, bool* init, const T* lms, const T* goal, const T* line_start, const T* coef,
                const T* ts, int64_t* ti, T* prev_error, bool* first, bool* turning, bool* active, T* path_len,
                T* max_turn, T* total_turn, int64_t* steps, T* max_line, const T* eps, const std::array<T, 4>& R,
                Work<T>& w) {
  const int64_t E = 2 + 2 * L, D = w.D;
  T* mu = w.mc.data();
  T* P = w.Pc.data();
  T* scratch = w.scratch.data();
  T* z = w.z.data();           // 2 L readings
  T* innov = w.diag.data();    // 2 L diagnostics (unused)
  T* nis = innov + 2 * L;      // L
  bool* vis = w.flags.get();   // L
  bool* updated = vis + L;     // L (unused)
  bool* initialized = updated + L;
  bool* gated = initialized + L;
  const T eps12 = static_cast<T>(kEpsSq);
  const T one = T(1), zero = T(0);
  int64_t n = w.gather(mu_full, P_full, init);
  for (int64_t k = 0; k < K; ++k) {
    if (!*active) break;
    // 1. command from the estimate
    T u0, u1;
    const T mx = mu[0], my = mu[1], mth = mu[2];
    if (!p.hand) {
      const int64_t W = std::min(N, p.window);
      const int64_t start = std::min(*ti, N - W);
      int64_t hi = start + W - 1;  // the window's last sample is "far" by definition
      for (int64_t s = std::max<int64_t>(*ti - start, 0); s < W - 1; ++s) {
        T px, py;
        spline_point(coef, ts, start + s, px, py);
        const T dx = px - mx, dy = py - my;
        if (std::max(dx * dx + dy * dy, p.eps18) >= p.carrot_bound) {
          hi = start + s;
          break;
        }
      }
      const int64_t lo = std::max<int64_t>(hi - 1, 0);
      T hx, hy, lx, ly;
      spline_point(coef, ts, hi, hx, hy);
      spline_point(coef, ts, lo, lx, ly);
      const T ehx = hx - mx, ehy = hy - my, elx = lx - mx, ely = ly - my;
      const T d_hi = std::sqrt(std::max(ehx * ehx + ehy * ehy, p.eps18));
      const T d_lo = std::sqrt(std::max(elx * elx + ely * ely, p.eps18));
      T wt = clamp((p.lookahead - d_lo) / std::max(d_hi - d_lo, static_cast<T>(1e-12)), zero, one);
      if (!(hi > lo)) wt = one;
      const T tx = lx + wt * (hx - lx), ty = ly + wt * (hy - ly);
      const T err = wrap(bearing(ty - my, tx - mx) - mth);
      const T prev = *first ? err : *prev_error;
      T omega = p.kp * err + p.kd * wrap(err - prev) / p.dt;
      omega = clamp(omega, -p.max_turn_rate, p.max_turn_rate);
      const T v = p.speed * clamp(std::cos(err), p.min_speed_fraction, one);
      u0 = v * p.dt;
      u1 = omega * p.dt;
      *ti = hi;
      *prev_error = err;
      *first = false;
    } else {
      const T dx = goal[0] - mx, dy = goal[1] - my;
      const T err = wrap(bearing(dy, dx) - mth);
      const T along = dx * std::cos(mth) + dy * std::sin(mth);
      const T turn = clamp(err, -p.hand_turn_step, p.hand_turn_step);
      const T drive = std::min(std::max(along, zero), p.step_length);
      if (*turning) {
        u0 = zero;
        u1 = turn;
      } else {
        u0 = drive;
        u1 = zero;
      }
      *turning = *turning && (std::abs(err) > p.hand_turn_step);
    }
    // 2. true motion with this step's draws (eps row: motion (2), then (range, bearing) per slot)
    const T* e = eps + (k * G + group) * E;
    const T r0 = u0 + (p.motion.sigma_trans * std::abs(u0) + p.motion.floor_trans) * e[0];
    const T r1 = u1 + (p.motion.sigma_theta * std::abs(u1) + p.motion.floor_theta) * e[1];
    const T th = pose[2];
    pose[0] = pose[0] + r0 * std::cos(th);
    pose[1] = pose[1] + r0 * std::sin(th);
    pose[2] = wrap(th + r1);
    // 3. readings and visibility from the new true pose
    for (int64_t j = 0; j < L; ++j) {
      const T dx = lms[2 * j] - pose[0], dy = lms[2 * j + 1] - pose[1];
      const T q = dx * dx + dy * dy;
      bool v = p.full_fov && !p.none_visible && q <= p.range_hi && (p.skip_lo || q >= p.range_lo);
      vis[j] = v;
      if (p.full_fov && !v) continue;  // a slot not seen: its reading is never read (nor drawn apart)
      T r = std::sqrt(std::max(q, eps12));
      const T b = wrap(bearing(dy, dx) - pose[2]);
      if (!p.full_fov) {
        v = r <= p.max_range && r >= p.min_range && std::abs(b) <= p.half_fov;
        vis[j] = v;
        if (!v) continue;
      }
      if (Prop) {
        r = r + (p.sigma_range * r) * e[2 + 2 * j];
      } else {
        r = r + p.sigma_range * e[2 + 2 * j];
      }
      z[2 * j] = r;
      z[2 * j + 1] = wrap(b + p.sigma_bearing * e[3 + 2 * j]);
    }
    // 4. the filter on the compact copy: prediction, then the sequential update (ekf_update.cpp)
    const T uc[2] = {u0, u1};
    filter_predict<T>(mu, P, D, uc, p.motion, w.idx.data(), n);
    std::fill_n(innov, 3 * L, zero);
    std::fill_n(updated, 3 * L, false);
    filter_update<T, Prop, true>(mu, P, init, z, vis, R.data(), p.gate, L, innov, nis, updated, initialized, gated,
                                 scratch, w.idx.data(), n, D, w.pos.data());
    n = 3;
    for (int64_t j = 0; j < L; ++j) n += init[j] ? 2 : 0;
    // 5. metrics
    *path_len = *path_len + std::abs(r0);
    *max_turn = std::max(*max_turn, std::abs(u1));
    *total_turn = *total_turn + std::abs(u1);
    {
      const T abx = goal[0] - line_start[0], aby = goal[1] - line_start[1];
      const T apx = pose[0] - line_start[0], apy = pose[1] - line_start[1];
      const T lam =
          clamp((apx * abx + apy * aby) / std::max(abx * abx + aby * aby, static_cast<T>(1e-18)), zero, one);
      const T ex = apx - lam * abx, ey = apy - lam * aby;
      *max_line = std::max(*max_line, std::sqrt(std::max(ex * ex + ey * ey, static_cast<T>(1e-18))));
    }
    *steps += 1;
    const T gx = goal[0] - mu[0], gy = goal[1] - mu[1];
    bool done = gx * gx + gy * gy < p.goal_tol_sq;
    if (p.hand && !done && !*turning) {
      const T along = gx * std::cos(mu[2]) + gy * std::sin(mu[2]);
      done = along <= static_cast<T>(1e-6);
    }
    *active = !done;
  }
  w.scatter(mu_full, P_full);
}

// leg_filter compiled for the baseline instruction set and for AVX2 (chosen at run time): the same
// operations lane by lane (no FMA contraction: the AVX2 target does not include FMA), so the same bits;
// the wider vectors speed up the covariance update's loops.
template <typename T, bool Prop, typename... A>
void leg_filter_base(A&&... a) {
  leg_filter<T, Prop>(std::forward<A>(a)...);
}
#if (defined(__GNUC__) || defined(__clang__)) && (defined(__x86_64__) || defined(__i386__))
template <typename T, bool Prop, typename... A>
__attribute__((target("avx2"))) void leg_filter_avx2(A&&... a) {
  leg_filter<T, Prop>(std::forward<A>(a)...);
}
inline bool use_avx2() {
  static const bool has = __builtin_cpu_supports("avx2");
  return has;
}
#else
template <typename T, bool Prop, typename... A>
void leg_filter_avx2(A&&... a) {
  leg_filter<T, Prop>(std::forward<A>(a)...);
}
inline bool use_avx2() { return false; }
#endif

template <typename T, bool Prop, typename... A>
inline void leg_filter_any(bool avx2, A&&... a) {
  if (avx2) {
    leg_filter_avx2<T, Prop>(std::forward<A>(a)...);
  } else {
    leg_filter_base<T, Prop>(std::forward<A>(a)...);
  }
}

template <typename T>
void leg_all(const std::vector<double>& params, int64_t window, bool hand, bool proportional, bool full_fov,
             bool none_visible, bool skip_lo, at::Tensor& true_pose, at::Tensor& mean, at::Tensor& cov,
             const at::Tensor& mean_src, const at::Tensor& cov_src, at::Tensor& init, const at::Tensor& landmarks, const at::Tensor& goal,
             const at::Tensor& line_start, const at::Tensor& coef, const at::Tensor& ts,
             at::Tensor& target_index,
             at::Tensor& prev_error, at::Tensor& first, at::Tensor& turning, at::Tensor& active,
             at::Tensor& path_len, at::Tensor& max_turn, at::Tensor& total_turn, at::Tensor& steps,
             at::Tensor& max_line, const at::Tensor& eps, const at::Tensor& groups, const at::Tensor& R) {
  const int64_t B = init.size(0), L = init.size(1), d = 3 + 2 * L;
  const int64_t K = eps.size(0), G = eps.size(1), N = hand ? 0 : ts.size(0);
  const auto c = [&](Param i) { return static_cast<T>(params[i]); };
  LegParams<T> p{c(kSpeed),      c(kDt),          c(kMaxTurnRate), c(kLookahead), c(kKp),
                 c(kKd),         c(kGoalTolSq),   c(kMinSpeedFraction), c(kCarrotBound), c(kEps18),
                 c(kHandTurnStep), c(kStepLength), c(kSigmaRange), c(kSigmaBearing), c(kMaxRange),
                 c(kMinRange),   c(kHalfFov),     c(kRangeHi),     c(kRangeLo),   c(kGate),
                 Motion<T>{c(kSigmaTrans), c(kSigmaTheta), c(kFloorTrans), c(kFloorTheta)},
                 window,         hand,            proportional,    full_fov,      none_visible,
                 skip_lo};
  const std::array<T, 4> Rv = matrix2<T>(R);
  T* pose = true_pose.data_ptr<T>();
  T* mu = mean.data_ptr<T>();
  T* P = cov.data_ptr<T>();
  const T* mu_src = mean_src.data_ptr<T>();
  const T* P_src = cov_src.data_ptr<T>();
  const bool copy = P_src != P;
  bool* in = init.data_ptr<bool>();
  const T* lm = landmarks.data_ptr<T>();
  const T* gl = goal.data_ptr<T>();
  const T* ls = line_start.data_ptr<T>();
  const T* co = hand ? nullptr : coef.data_ptr<T>();
  const T* tv = hand ? nullptr : ts.data_ptr<T>();
  int64_t* ti = target_index.data_ptr<int64_t>();
  T* pe = prev_error.data_ptr<T>();
  bool* fi = first.data_ptr<bool>();
  bool* tu = turning.data_ptr<bool>();
  bool* ac = active.data_ptr<bool>();
  T* pl = path_len.data_ptr<T>();
  T* mt = max_turn.data_ptr<T>();
  T* tt = total_turn.data_ptr<T>();
  int64_t* st = steps.data_ptr<int64_t>();
  T* ml = max_line.data_ptr<T>();
  const T* ep = eps.data_ptr<T>();
  const int64_t* gr = groups.data_ptr<int64_t>();
  const bool avx2 = use_avx2();
  // Legs differ in length, so the work of a block of filters is uneven and a static split (ATen's
  // parallel_for gives each thread one contiguous range) leaves a thread idle: each thread takes the next
  // block of kBlock filters from a shared counter instead (results do not depend on who runs a filter).
  // 16 filters per block: each control step writes a filter's outputs (steps, path length, ...: 8 or 4
  // bytes), so blocks of 4 put two threads on one cache line (false sharing: 1.66x at 2 threads in a
  // four-step PSDP run's kernel time against 1.82x with 16, and 1.77x against 1.85x on bench_leg_pass).
  constexpr int64_t kBlock = 16;
  const int64_t blocks = (B + kBlock - 1) / kBlock;
  std::atomic<int64_t> next{0};
  at::parallel_for(0, std::min<int64_t>(at::get_num_threads(), blocks), 1, [&](int64_t, int64_t) {
    Work<T> work(L);
    for (int64_t k = next.fetch_add(1); k < blocks; k = next.fetch_add(1)) {
      const int64_t lo = k * kBlock, hi = std::min(B, lo + kBlock);
      for (int64_t b = lo; b < hi; ++b) {
        if (copy) {  // the first block: the caller's belief into the output, filter by filter (cache-hot)
          std::copy_n(mu_src + b * d, d, mu + b * d);
          std::copy_n(P_src + b * d * d, d * d, P + b * d * d);
        }
        if (!ac[b]) continue;
        const T* cb = hand ? nullptr : co + b * 8;
        if (proportional) {
          leg_filter_any<T, true>(avx2, p, L, N, K, G, gr[b], pose + 3 * b, mu + b * d, P + b * d * d, in + b * L, lm + b * 2 * L,
                              gl + 2 * b, ls + 2 * b, cb, tv, ti + b, pe + b, fi + b, tu + b, ac + b, pl + b, mt + b,
                              tt + b, st + b, ml + b, ep, Rv, work);
        } else {
          leg_filter_any<T, false>(avx2, p, L, N, K, G, gr[b], pose + 3 * b, mu + b * d, P + b * d * d, in + b * L, lm + b * 2 * L,
                               gl + 2 * b, ls + 2 * b, cb, tv, ti + b, pe + b, fi + b, tu + b, ac + b, pl + b, mt + b,
                               tt + b, st + b, ml + b, ep, Rv, work);
        }
      }
    }
  });
}

// Up to K = eps.size(0) control steps of every running leg, in place. Shapes (B filters, L slots,
// d = 3 + 2L, N path samples, G noise groups): true_pose (B, 3), mean (B, d), cov (B, d, d) (the output
// belief; mean_src, cov_src: where it is read from: the caller's belief on the first block, copied into
// mean, cov filter by filter, else mean, cov themselves), init (B, L)
// bool, landmarks (B, L, 2), goal and line_start (B, 2), coef (B, 4, 2) the leg splines' coefficients
// and ts (N,) the path's sample parameters (spline tracker: sample s of leg b is spline_point(coef[b],
// ts, s); both ignored for the hand controller), target_index (B,) int64, prev_error (B,), first and turning (B,) bool, active (B,)
// bool, path_len / max_turn / total_turn / max_line (B,), steps (B,) int64, eps (K, G, 2 + 2L) the
// standard normals of each step and group (motion, then range and bearing per slot), groups (B,) int64 in
// [0, G), R (2, 2) the sensor's unit_cov. params: the Param values in order. One floating dtype (float32
// or float64), CPU, contiguous.
void leg_run(std::vector<double> params, int64_t window, bool hand, bool proportional, bool full_fov,
             bool none_visible, bool skip_lo, at::Tensor true_pose, at::Tensor mean, at::Tensor cov,
             at::Tensor mean_src, at::Tensor cov_src, at::Tensor init, at::Tensor landmarks, at::Tensor goal, at::Tensor line_start,
             at::Tensor coef, at::Tensor ts, at::Tensor target_index, at::Tensor prev_error,
             at::Tensor first,
             at::Tensor turning, at::Tensor active, at::Tensor path_len, at::Tensor max_turn,
             at::Tensor total_turn, at::Tensor steps, at::Tensor max_line, at::Tensor eps,
             at::Tensor groups, at::Tensor R) {
  TORCH_CHECK(static_cast<int64_t>(params.size()) == kNumParams, "leg_run: need ", kNumParams, " params");
  TORCH_CHECK(init.dim() == 2, "leg_run: need init (B, L)");
  const int64_t B = init.size(0), L = init.size(1), d = 3 + 2 * L;
  const auto shape = [](const at::Tensor& t, std::initializer_list<int64_t> s) {
    return t.sizes() == at::IntArrayRef(s);
  };
  TORCH_CHECK(shape(true_pose, {B, 3}) && shape(mean, {B, d}) && shape(cov, {B, d, d}) && shape(mean_src, {B, d}) &&
                  shape(cov_src, {B, d, d}) &&
                  shape(landmarks, {B, L, 2}) && shape(goal, {B, 2}) && shape(line_start, {B, 2}),
              "leg_run: need true_pose (B, 3), mean (B, d), cov (B, d, d), landmarks (B, L, 2), goal, line_start (B, 2)");
  TORCH_CHECK(hand || (shape(coef, {B, 4, 2}) && ts.dim() == 1 && ts.size(0) >= 2),
              "leg_run: need coef (B, 4, 2) and ts (N,), N >= 2");
  TORCH_CHECK(eps.dim() == 3 && eps.size(2) == 2 + 2 * L, "leg_run: need eps (K, G, 2 + 2L)");
  for (const auto* t : {&target_index, &prev_error, &first, &turning, &active, &path_len, &max_turn, &total_turn,
                        &steps, &max_line, &groups}) {
    TORCH_CHECK(shape(*t, {B}), "leg_run: need the per-leg tensors (B,)");
  }
  const auto dt = mean.scalar_type();
  for (const auto* t : {&true_pose, &mean, &cov, &mean_src, &cov_src, &landmarks, &goal, &line_start, &prev_error,
                        &path_len, &max_turn, &total_turn, &max_line, &eps, &init, &first, &turning, &active, &target_index, &steps,
                        &groups}) {
    TORCH_CHECK(t->device().is_cpu() && t->is_contiguous(), "leg_run: CPU contiguous tensors only");
  }
  for (const auto* t : {&true_pose, &cov, &mean_src, &cov_src, &landmarks, &goal, &line_start, &prev_error,
                        &path_len, &max_turn, &total_turn, &max_line, &eps}) {
    TORCH_CHECK(t->scalar_type() == dt, "leg_run: one floating dtype");
  }
  if (!hand) {
    for (const auto* t : {&coef, &ts}) {
      TORCH_CHECK(t->device().is_cpu() && t->is_contiguous() && t->scalar_type() == dt,
                  "leg_run: coef and ts CPU, contiguous, of the dtype");
    }
  }
  for (const auto* t : {&init, &first, &turning, &active}) {
    TORCH_CHECK(t->scalar_type() == at::kBool, "leg_run: bool masks");
  }
  for (const auto* t : {&target_index, &steps, &groups}) {
    TORCH_CHECK(t->scalar_type() == at::kLong, "leg_run: int64 indices");
  }
  if (groups.numel() > 0) {
    const int64_t gmin = groups.min().item<int64_t>(), gmax = groups.max().item<int64_t>();
    TORCH_CHECK(gmin >= 0 && gmax < eps.size(1), "leg_run: groups must lie in [0, G)");
  }
  if (dt == at::kDouble) {
    leg_all<double>(params, window, hand, proportional, full_fov, none_visible, skip_lo, true_pose, mean, cov,
                    mean_src, cov_src, init,
                    landmarks, goal, line_start, coef, ts, target_index, prev_error, first, turning, active, path_len,
                    max_turn, total_turn, steps, max_line, eps, groups, R);
  } else if (dt == at::kFloat) {
    leg_all<float>(params, window, hand, proportional, full_fov, none_visible, skip_lo, true_pose, mean, cov,
                    mean_src, cov_src, init,
                   landmarks, goal, line_start, coef, ts, target_index, prev_error, first, turning, active, path_len,
                   max_turn, total_turn, steps, max_line, eps, groups, R);
  } else {
    TORCH_CHECK(false, "leg_run: float32 or float64 only");
  }
}

}  // namespace

// operators of the namespace TORCH_EXTENSION_NAME, as in ekf_update.cpp
#define TORCHSLAM_LIBRARY(ns, m) TORCH_LIBRARY(ns, m)
TORCHSLAM_LIBRARY(TORCH_EXTENSION_NAME, m) {
  m.def("leg_run", &leg_run);  // whole-leg forward pass: up to K control steps of every running leg (in place)
}
