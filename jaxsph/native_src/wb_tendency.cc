// The wb scheme's first-order HLL tendency without shoreline pairs, as one compiled loop
// (issue 11). Same formulas, in the same order, as jaxsph.schemes._wb_sums(shoreline=False):
// see jaxsph/native.py for what it replaces and how it is checked.
//
// Inputs over the extended (ghost + interior) set of L = n + 2K particles: h, q, Z; the stored
// pair weights rw[k-1, a] = w_{a+k} psi_k[a] and lw[k-1, a] = w_a psi_k[a] (K rows of m = n + K
// pairs). Outputs at the n interior particles: dh, dq and the CFL rate. Leading dimensions are
// not taken: under vmap JAX calls the kernel once per member.
//
// Per pair (a, a + k), in the pair's frame z_ref = min(Z_L, Z_R):
//   H' = H - z_ref, X' = h / H' (0 where H' <= 0),
//   s_L = min(u_L - c_L, u_R - c_R, 0), s_R = max(u_L + c_L, u_R + c_R, 0),
//   F^h = H'_L u_L + s_L (s_R (H'_R - H'_L) - (H'_R u_R - H'_L u_L)) / (s_R - s_L),
//   F^mom - P_L = a_L + s_L (s_R (q'_R - q'_L) - ((a_R + dp) - a_L)) / (s_R - s_L),
//   dp = g/2 (H'_R - H'_L)(H'_R + H'_L), a = H' u^2, x = X' upwind in F^h,
// and dh_i = -2 sum_j w_j x F^h Psi_ij, dq_i = -2 sum_j w_j x T_ij Psi_ij with T = F^mom - P_L
// seen from the left end and F^mom - P_R = (F^mom - P_L) - dp from the right end,
// rate_i = 2 sum_j w_j |Psi_ij| max(|u_L| + c_L, |u_R| + c_R).
//
// Particles are taken in tiles of kTile: the per-particle and per-pair values of a tile live
// in small arrays on the stack, so each input is read from memory once.

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <memory>
#include <thread>

#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

namespace {

constexpr int64_t kTile = 512;
constexpr int64_t kMaxOffsets = 8;

// minimum/maximum as jaxsph._minmax takes them: a compare and a select
template <typename T>
inline T select_min(T a, T b) { return b < a ? b : a; }
template <typename T>
inline T select_max(T a, T b) { return b > a ? b : a; }

template <typename T>
struct Tile {
  T H[kTile + 2 * kMaxOffsets], u[kTile + 2 * kMaxOffsets], c[kTile + 2 * kMaxOffsets],
      speed[kTile + 2 * kMaxOffsets];
  T mass[kMaxOffsets][kTile + kMaxOffsets], mom_l[kMaxOffsets][kTile + kMaxOffsets],
      mom_r[kMaxOffsets][kTile + kMaxOffsets], lam[kMaxOffsets][kTile + kMaxOffsets];
};

// u = q / h (0 at or below DRY_DEPTH), c = sqrt(g h), H = h + Z and |u| + c as max(u + c, c - u)
template <typename T>
void particle_values(const T* h, const T* q, const T* Z, T g, int64_t count, Tile<T>& t) {
  const T dry = T(1e-10);
  for (int64_t j = 0; j < count; ++j) {
    const T hj = h[j];
    t.H[j] = hj + Z[j];
    const bool wet = hj > dry;
    const T u = wet ? q[j] / (wet ? hj : T(1)) : T(0);
    const T gh = g * hj;
    const bool positive = gh > 0;
    const T c = positive ? std::sqrt(positive ? gh : T(1)) : T(0);
    t.u[j] = u;
    t.c[j] = c;
    t.speed[j] = select_max(u + c, c - u);
  }
}

// the pair terms of row k for pairs (j, j + k), j < count, tile-local indices
template <typename T>
void row_terms(const T* h, const T* Z, T half_g, int64_t k, int64_t count, Tile<T>& t) {
  T* mass = t.mass[k - 1];
  T* mom_l = t.mom_l[k - 1];
  T* mom_r = t.mom_r[k - 1];
  T* lam = t.lam[k - 1];
  for (int64_t j = 0; j < count; ++j) {
    const int64_t r = j + k;
    const T z_ref = select_min(Z[j], Z[r]);
    const T p_l = t.H[j] - z_ref, p_r = t.H[r] - z_ref;
    const bool ok_l = p_l > 0, ok_r = p_r > 0;
    const T x_l = ok_l ? h[j] / (ok_l ? p_l : T(1)) : T(0);
    const T x_r = ok_r ? h[r] / (ok_r ? p_r : T(1)) : T(0);
    const T u_l = t.u[j], u_r = t.u[r], c_l = t.c[j], c_r = t.c[r];
    const T s_l = select_min(select_min(u_l - c_l, u_r - c_r), T(0));
    const T s_r = select_max(select_max(u_l + c_l, u_r + c_r), T(0));
    const T hu_l = p_l * u_l, hu_r = p_r * u_r;
    const T a_l = hu_l * u_l, a_r = hu_r * u_r;
    const T dp = half_g * (p_r - p_l) * (p_r + p_l);
    const T spread = s_r - s_l;
    const bool separated = spread > 0;
    const T inv = T(1) / (separated ? spread : T(1));
    const T f_h = hu_l + (separated ? s_l * (s_r * (p_r - p_l) - (hu_r - hu_l)) * inv : T(0));
    const T f_mom = a_l + (separated ? s_l * (s_r * (hu_r - hu_l) - ((a_r + dp) - a_l)) * inv : T(0));
    const T x = f_h > 0 ? x_l : (f_h < 0 ? x_r : T(0.5) * (x_l + x_r));
    mass[j] = x * f_h;
    mom_l[j] = x * f_mom;
    mom_r[j] = x * (f_mom - dp);
    lam[j] = select_max(t.speed[j], t.speed[r]);
  }
}

// dh, dq and rate at the interior particles [t0, t0 + size) (size <= kTile)
template <typename T>
void tile(const T* h, const T* q, const T* Z, const T* rw, const T* lw, double g, int64_t K,
          int64_t n, int64_t t0, int64_t size, Tile<T>& t, T* dh, T* dq, T* rate) {
  const int64_t m = n + K;
  particle_values(h + t0, q + t0, Z + t0, T(g), size + 2 * K, t);
  for (int64_t k = 1; k <= K; ++k) row_terms(h + t0, Z + t0, T(0.5 * g), k, size + K, t);
  for (int64_t j = 0; j < size; ++j) {
    const int64_t p = t0 + j;  // interior particle, extended index K + p
    T total_h = T(0), total_q = T(0), total_rate = T(0);
    for (int64_t k = 1; k <= K; ++k) {
      const T w_r = rw[(k - 1) * m + K + p], w_l = lw[(k - 1) * m + K + p - k];
      const int64_t as_left = K + j, as_right = K + j - k;
      total_h = total_h + (w_r * t.mass[k - 1][as_left] - w_l * t.mass[k - 1][as_right]);
      total_q = total_q + (w_r * t.mom_l[k - 1][as_left] - w_l * t.mom_r[k - 1][as_right]);
      total_rate = total_rate + std::abs(w_r) * t.lam[k - 1][as_left];
      total_rate = total_rate + std::abs(w_l) * t.lam[k - 1][as_right];
    }
    dh[p] = T(-2) * total_h;
    dq[p] = T(-2) * total_q;
    rate[p] = T(2) * total_rate;
  }
}

// tiles taken in chunks of kChunk from a shared counter by every worker until none is left
constexpr int64_t kChunk = 2;
// fewer tiles than this per thread are not split (scheduling a helper costs a few microseconds):
// two threads from 8 tiles (3 585 particles) on; at N = 1e4 the kernel ran 1.5x faster on two
constexpr int64_t kTilesPerThread = 4;

template <typename T>
struct Work {
  const T *h, *q, *Z, *rw, *lw;
  double g;
  int64_t K, n, tiles;
  T *dh, *dq, *rate;
  std::atomic<int64_t> next{0};

  void run() {
    auto t = std::make_unique<Tile<T>>();
    for (int64_t first = next.fetch_add(kChunk); first < tiles; first = next.fetch_add(kChunk)) {
      for (int64_t i = first; i < std::min(first + kChunk, tiles); ++i) {
        const int64_t t0 = i * kTile;
        tile(h, q, Z, rw, lw, g, K, n, t0, std::min(kTile, n - t0), *t, dh, dq, rate);
      }
    }
  }
};

template <ffi::DataType D>
ffi::Error wb_tendency(ffi::ThreadPool pool, ffi::Buffer<D> h, ffi::Buffer<D> q, ffi::Buffer<D> Z,
                       ffi::Buffer<D> rw, ffi::Buffer<D> lw, ffi::ResultBuffer<D> dh,
                       ffi::ResultBuffer<D> dq, ffi::ResultBuffer<D> rate, double g) {
  using T = ffi::NativeType<D>;
  const auto wdims = rw.dimensions();
  if (wdims.size() != 2 || h.dimensions().size() != 1)
    return ffi::Error::InvalidArgument("jaxsph wb kernel: one member, weights of shape (K, m)");
  const int64_t K = wdims[0], m = wdims[1], n = m - K;
  if (K < 1 || K > kMaxOffsets)
    return ffi::Error::InvalidArgument("jaxsph wb kernel: 1 to 8 stencil rows supported");
  if (n < 1 || static_cast<int64_t>(h.element_count()) != n + 2 * K)
    return ffi::Error::InvalidArgument("jaxsph wb kernel: state and weights do not match");
  Work<T> work{h.typed_data(), q.typed_data(), Z.typed_data(), rw.typed_data(), lw.typed_data(),
               g, K, n, (n + kTile - 1) / kTile, dh->typed_data(), dq->typed_data(),
               rate->typed_data()};
  // XLA's intra-op pool (one thread per core jaxsph lets XLA use): the caller works too, and
  // waits for the helpers it scheduled to finish (one that starts late finds no tile left)
  const int64_t helpers =
      std::max<int64_t>(0, std::min<int64_t>(pool.num_threads(), work.tiles / kTilesPerThread) - 1);
  std::atomic<int64_t> finished{0};
  for (int64_t i = 0; i < helpers; ++i) {
    pool.Schedule([&work, &finished] {
      work.run();
      finished.fetch_add(1, std::memory_order_release);
    });
  }
  work.run();
  while (finished.load(std::memory_order_acquire) < helpers) std::this_thread::yield();
  return ffi::Error::Success();
}

}  // namespace

#define JAXSPH_WB_HANDLER(name, D)                      \
  XLA_FFI_DEFINE_HANDLER_SYMBOL(name, wb_tendency<D>,   \
                                ffi::Ffi::Bind()        \
                                    .Ctx<ffi::ThreadPool>() \
                                    .Arg<ffi::Buffer<D>>() \
                                    .Arg<ffi::Buffer<D>>() \
                                    .Arg<ffi::Buffer<D>>() \
                                    .Arg<ffi::Buffer<D>>() \
                                    .Arg<ffi::Buffer<D>>() \
                                    .Ret<ffi::Buffer<D>>() \
                                    .Ret<ffi::Buffer<D>>() \
                                    .Ret<ffi::Buffer<D>>() \
                                    .Attr<double>("g"));

JAXSPH_WB_HANDLER(jaxsph_wb_tendency_f64, ffi::F64)
JAXSPH_WB_HANDLER(jaxsph_wb_tendency_f32, ffi::F32)
