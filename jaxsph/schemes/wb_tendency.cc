// The wb scheme's first-order HLL tendency without shoreline pairs, as one compiled loop. Same
// formulas, in the same order, as jaxsph.schemes.wb._wb_sums(shoreline=False) with the pair
// toolkit of jaxsph.schemes._pairs: see jaxsph/schemes/wb_kernel.py for where it runs, and
// tests/schemes/test_wb_kernel.py for the tests that check the two agree.
// Its constants come from Python as attributes of the call: gravity g and the dry depth
// (jaxsph.schemes._pairs.DRY_DEPTH) below which the velocity is 0.
//
// Inputs over the extended (ghost + interior) set of L = n + 2K particles: h, q, Z; the stored
// pair weights rw[k-1, a] = w_{a+k} psi_k[a] and lw[k-1, a] = w_a psi_k[a] (K rows of m = n + K
// pairs). Outputs at the n interior particles: dh, dq and the CFL rate. A leading axis of B
// members is taken where jaxsph.schemes.wb_kernel batches the call under vmap (see wb_tendency below).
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
// in one small buffer per thread (Tile, 162 kB in float64), so each input is read from
// memory once and each output written once.

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <memory>
#include <thread>

#include <Python.h>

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
  T total_h[kTile], total_q[kTile], total_rate[kTile];
};

// u = q / h (0 at or below DRY_DEPTH), c = sqrt(g h), H = h + Z and |u| + c as max(u + c, c - u)
template <typename T>
void particle_values(const T* h, const T* q, const T* Z, T g, T dry, int64_t count, Tile<T>& t) {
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
void tile(const T* h, const T* q, const T* Z, const T* rw, const T* lw, double g, double dry, int64_t K,
          int64_t n, int64_t t0, int64_t size, Tile<T>& t, T* dh, T* dq, T* rate) {
  const int64_t m = n + K;
  particle_values(h + t0, q + t0, Z + t0, T(g), T(dry), size + 2 * K, t);
  for (int64_t k = 1; k <= K; ++k) row_terms(h + t0, Z + t0, T(0.5 * g), k, size + K, t);
  // the pair sums row by row (the same additions, in the same order, per particle as
  // jaxsph.space.operators.pair_sum and abs_pair_sum; rows outside so that the loops vectorise)
  for (int64_t j = 0; j < size; ++j) t.total_h[j] = t.total_q[j] = t.total_rate[j] = T(0);
  for (int64_t k = 1; k <= K; ++k) {
    // interior particle t0 + j (extended index K + t0 + j) is the left end of pair K + t0 + j
    // and the right end of pair K + t0 + j - k, tile-local pairs K + j and K + j - k
    const T* w_r = rw + (k - 1) * m + K + t0;
    const T* w_l = lw + (k - 1) * m + K + t0 - k;
    const T *mass_l = t.mass[k - 1] + K, *mass_r = t.mass[k - 1] + K - k;
    const T *mom_l = t.mom_l[k - 1] + K, *mom_r = t.mom_r[k - 1] + K - k;
    const T *lam_l = t.lam[k - 1] + K, *lam_r = t.lam[k - 1] + K - k;
    for (int64_t j = 0; j < size; ++j) {
      t.total_h[j] = t.total_h[j] + (w_r[j] * mass_l[j] - w_l[j] * mass_r[j]);
      t.total_q[j] = t.total_q[j] + (w_r[j] * mom_l[j] - w_l[j] * mom_r[j]);
      t.total_rate[j] = t.total_rate[j] + std::abs(w_r[j]) * lam_l[j];
      t.total_rate[j] = t.total_rate[j] + std::abs(w_l[j]) * lam_r[j];
    }
  }
  for (int64_t j = 0; j < size; ++j) {
    dh[t0 + j] = T(-2) * t.total_h[j];
    dq[t0 + j] = T(-2) * t.total_q[j];
    rate[t0 + j] = T(2) * t.total_rate[j];
  }
}

// items taken in chunks of kChunk from a shared counter by every worker until none is left
constexpr int64_t kChunk = 2;
// fewer items than this per thread are not split (scheduling a helper has a fixed cost that a
// few tiles' work must outweigh): two threads from 8 tiles (3 585 particles) on; measured:
// docs/lab-notes.md
constexpr int64_t kTilesPerThread = 4;

// One call's work, shared by the caller and the helpers it schedules on XLA's pool. Its items
// are (member, tile) pairs, claimed kChunk at a time from `next`; `done` counts finished items.
// The caller returns once every item is done, whether or not a helper ever started: a helper
// that starts late finds nothing left and touches only its own reference to this object (a
// shared_ptr), so the caller never waits for a pool thread to become free (no deadlock when
// every pool thread is busy, e.g. with the programs of other host devices).
template <typename T>
struct Work {
  const T *h = nullptr, *q = nullptr, *Z = nullptr, *rw = nullptr, *lw = nullptr;
  // per member, how far each input advances (0: one array shared by every member)
  int64_t h_stride = 0, q_stride = 0, Z_stride = 0, w_stride = 0;
  double g = 0, dry = 0;
  int64_t K = 0, n = 0, tiles = 0, items = 0;
  T *dh = nullptr, *dq = nullptr, *rate = nullptr;
  std::atomic<int64_t> next{0};
  std::atomic<int64_t> done{0};

  void item(int64_t i, Tile<T>& t) {
    const int64_t b = i / tiles, t0 = (i % tiles) * kTile;
    tile(h + b * h_stride, q + b * q_stride, Z + b * Z_stride, rw + b * w_stride,
         lw + b * w_stride, g, dry, K, n, t0, std::min(kTile, n - t0), t, dh + b * n, dq + b * n,
         rate + b * n);
  }

  void run() {
    std::unique_ptr<Tile<T>> t;  // allocated on the first item claimed
    for (int64_t first = next.fetch_add(kChunk); first < items; first = next.fetch_add(kChunk)) {
      if (!t) t.reset(new Tile<T>);  // not value-initialised: every entry is written before read
      const int64_t last = std::min(first + kChunk, items);
      for (int64_t i = first; i < last; ++i) item(i, *t);
      done.fetch_add(last - first, std::memory_order_release);
    }
  }
};

// The stride of a state or weight array of `rank` dimensions for `members` members: rank
// `unbatched` is shared (stride 0), one more is a leading member axis (stride `size`); -1 if the
// array does not fit
inline int64_t member_stride(size_t rank, size_t unbatched, int64_t count, int64_t size,
                             int64_t members) {
  if (rank == unbatched) return count == size ? 0 : -1;
  if (rank == unbatched + 1) return count == size * members ? size : -1;
  return -1;
}

// Inputs: h, q, Z of shape (L) or (B, L) with L = n + 2K; weights of shape (K, m) or (B, K, m).
// Outputs of shape (n) or (B, n). Unbatched inputs are shared by the B members (jaxsph.schemes.wb_kernel
// batches the call this way under vmap).
template <ffi::DataType D>
ffi::Error wb_tendency(ffi::ThreadPool pool, ffi::Buffer<D> h, ffi::Buffer<D> q, ffi::Buffer<D> Z,
                       ffi::Buffer<D> rw, ffi::Buffer<D> lw, ffi::ResultBuffer<D> dh,
                       ffi::ResultBuffer<D> dq, ffi::ResultBuffer<D> rate, double g,
                       double dry) {
  using T = ffi::NativeType<D>;
  const auto wdims = rw.dimensions(), ldims = lw.dimensions(), odims = dh->dimensions();
  if (wdims.size() < 2 || wdims.size() != ldims.size())
    return ffi::Error::InvalidArgument("jaxsph wb kernel: weights of shape (K, m) or (B, K, m)");
  for (size_t i = 0; i < wdims.size(); ++i)
    if (wdims[i] != ldims[i])
      return ffi::Error::InvalidArgument("jaxsph wb kernel: both weight arrays of one shape");
  const int64_t K = wdims[wdims.size() - 2], m = wdims[wdims.size() - 1], n = m - K,
                length = n + 2 * K;
  if (K < 1 || K > kMaxOffsets)
    return ffi::Error::InvalidArgument("jaxsph wb kernel: 1 to kMaxOffsets = 8 stencil rows");
  if (n < 1 || odims.size() < 1 || odims.size() > 2 || odims[odims.size() - 1] != n)
    return ffi::Error::InvalidArgument("jaxsph wb kernel: outputs of shape (n) or (B, n), n >= 1");
  const int64_t members = odims.size() == 2 ? odims[0] : 1;
  for (const int64_t count : {dq->element_count(), rate->element_count()})
    if (count != members * n)
      return ffi::Error::InvalidArgument("jaxsph wb kernel: outputs of one shape");
  auto work = std::make_shared<Work<T>>();
  work->h_stride = member_stride(h.dimensions().size(), 1, h.element_count(), length, members);
  work->q_stride = member_stride(q.dimensions().size(), 1, q.element_count(), length, members);
  work->Z_stride = member_stride(Z.dimensions().size(), 1, Z.element_count(), length, members);
  work->w_stride = member_stride(wdims.size(), 2, rw.element_count(), K * m, members);
  if (work->h_stride < 0 || work->q_stride < 0 || work->Z_stride < 0 || work->w_stride < 0)
    return ffi::Error::InvalidArgument("jaxsph wb kernel: h, q, Z of shape (n + 2K) or (B, n + 2K)");
  work->h = h.typed_data(), work->q = q.typed_data(), work->Z = Z.typed_data();
  work->rw = rw.typed_data(), work->lw = lw.typed_data();
  work->g = g, work->dry = dry, work->K = K, work->n = n, work->tiles = (n + kTile - 1) / kTile;
  work->items = members * work->tiles;
  work->dh = dh->typed_data(), work->dq = dq->typed_data(), work->rate = rate->typed_data();
  // XLA's intra-op pool has one thread per core jaxsph lets XLA use; the caller works too
  const int64_t helpers =
      std::max<int64_t>(0, std::min<int64_t>(pool.num_threads(), work->items / kTilesPerThread) - 1);
  for (int64_t i = 0; i < helpers; ++i) pool.Schedule([work] { work->run(); });
  work->run();
  while (work->done.load(std::memory_order_acquire) < work->items) std::this_thread::yield();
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
                                    .Attr<double>("g") \
                                    .Attr<double>("dry"));

JAXSPH_WB_HANDLER(jaxsph_wb_tendency_f64, ffi::F64)
JAXSPH_WB_HANDLER(jaxsph_wb_tendency_f32, ffi::F32)

// The SHA-256 (hex) of this file as setup.py hashed it for the build (it passes the macro);
// "" for a build that did not pass it. jaxsph.schemes.wb_kernel compares it with the hash of the
// wb_tendency.cc beside it, where that file exists, and runs XLA's code instead of a kernel built
// from another source (an edit not followed by a reinstall)
#ifndef JAXSPH_WB_SOURCE_SHA256
#define JAXSPH_WB_SOURCE_SHA256 ""
#endif

extern "C" const char* jaxsph_wb_source_sha256() { return JAXSPH_WB_SOURCE_SHA256; }

// A module object, so that `import jaxsph.schemes._wb_native` works (jaxsph.schemes.wb_kernel loads the library with
// ctypes and reads the symbols above); it holds the same hash as `source_sha256`
static PyModuleDef wb_native_module = {PyModuleDef_HEAD_INIT, "_wb_native",
                                       "jaxsph's compiled wb kernel (see jaxsph.schemes.wb_kernel)", -1,
                                       nullptr};

PyMODINIT_FUNC PyInit__wb_native() {
  PyObject* module = PyModule_Create(&wb_native_module);
  if (module != nullptr &&
      PyModule_AddStringConstant(module, "source_sha256", JAXSPH_WB_SOURCE_SHA256) < 0) {
    Py_DECREF(module);
    return nullptr;
  }
  return module;
}
