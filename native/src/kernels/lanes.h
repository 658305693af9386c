// SPDX-License-Identifier: GPL-3.0-or-later
//
// Lane types: the per-step kernels (projection, exact orientation, tet walk,
// psi, volume integral) are written once as templates over a lane type L and
// instantiated for
//   * Scalar: one ray. The CUDA backend runs one per thread; the CPU uses it
//     for everything outside the common step (entry, re-entry, isosurface
//     hits, clipping);
//   * Avx2 (kernels/lanes_avx2.h, x86 hosts only): eight rays side by side
//     in 256-bit registers, for the CPU's common step.
// A lane type provides F (float), D (double), I (int32) and M (mask) lanes
// with the usual arithmetic operators, and the free functions below. Kernels
// branch only on scalar-uniform conditions; per-lane choices are select().
// Each lane performs exactly the scalar operations in the scalar order
// (nothing fused), so a ray gives bit-identical results in either form.
#pragma once

#include <cmath>
#include <cstdint>
#include <cstring>

#include "../common/host_device.h"

#if !TETVOL_DEVICE_PASS && (defined(__SSE__) || defined(__x86_64__) || defined(_M_X64))
#include <xmmintrin.h>
#define TETVOL_HAVE_SSE_RSQRT 1
#endif

namespace tetvol {

struct Scalar {
    using F = float;
    using D = double;
    using I = int32_t;
    using M = bool;
    using MD = bool;  // a mask laid out for selecting doubles
    static constexpr int width = 1;
};

TETVOL_HD TETVOL_INLINE float select(bool m, float a, float b) { return m ? a : b; }
TETVOL_HD TETVOL_INLINE double select(bool m, double a, double b) { return m ? a : b; }
TETVOL_HD TETVOL_INLINE int32_t select(bool m, int32_t a, int32_t b) { return m ? a : b; }
TETVOL_HD TETVOL_INLINE bool select(bool m, bool a, bool b) { return m ? a : b; }
TETVOL_HD TETVOL_INLINE bool double_mask(bool m) { return m; }
TETVOL_HD TETVOL_INLINE bool any(bool m) { return m; }
TETVOL_HD TETVOL_INLINE bool all(bool m) { return m; }
TETVOL_HD TETVOL_INLINE bool and_not(bool a, bool b) { return a && !b; }  // a & ~b
TETVOL_HD TETVOL_INLINE double to_double(float x) { return static_cast<double>(x); }
TETVOL_HD TETVOL_INLINE float to_float(double x) { return static_cast<float>(x); }
TETVOL_HD TETVOL_INLINE float to_float(int32_t x) { return static_cast<float>(x); }
TETVOL_HD TETVOL_INLINE int32_t truncate_to_int(float x) { return static_cast<int32_t>(x); }
TETVOL_HD TETVOL_INLINE float abs_lanes(float a) { return fabsf(a); }
TETVOL_HD TETVOL_INLINE float min_lanes(float a, float b) { return a < b ? a : b; }
TETVOL_HD TETVOL_INLINE float max_lanes(float a, float b) { return a > b ? a : b; }
TETVOL_HD TETVOL_INLINE int32_t min_lanes(int32_t a, int32_t b) { return a < b ? a : b; }
TETVOL_HD TETVOL_INLINE int32_t mask_to_int(bool m) { return m ? 1 : 0; }
TETVOL_HD TETVOL_INLINE int32_t shift_right(int32_t x, int s) { return x >> s; }
TETVOL_HD TETVOL_INLINE int32_t bit_and(int32_t x, int32_t y) { return x & y; }
TETVOL_HD TETVOL_INLINE int32_t add_mask(int32_t x, bool m) { return x + (m ? 1 : 0); }  // x + 1 where m
// x / d for 0 <= x < 2^31 and 0 < d < 2^20 (a tet's grid cell from its index).
TETVOL_HD TETVOL_INLINE int32_t divide_index(int32_t x, int32_t d) { return x / d; }

// 2^n for integer n in [-126, 127].
TETVOL_HD TETVOL_INLINE float exp2_int(int32_t n) {
    const uint32_t bits = static_cast<uint32_t>(n + 127) << 23;
#if TETVOL_DEVICE_PASS
    return __uint_as_float(bits);
#else
    float out;
    std::memcpy(&out, &bits, sizeof(out));
    return out;
#endif
}

// 1 / sqrt(x) for x > 0: the hardware estimate refined by one Newton step on
// the host (relative error about 2e-7), rsqrtf on the device.
TETVOL_HD TETVOL_INLINE float rsqrt_approx(float x) {
#if TETVOL_DEVICE_PASS
    return rsqrtf(x);
#elif defined(TETVOL_HAVE_SSE_RSQRT)
    const float y = _mm_cvtss_f32(_mm_rsqrt_ss(_mm_set_ss(x)));
    return y * (1.5f - 0.5f * x * y * y);
#else
    return 1.0f / sqrtf(x);
#endif
}

TETVOL_HD TETVOL_INLINE float sqrt_lanes(float x) { return sqrtf(x); }

// The 2 x 2 block base[index + {0, 1}] and base[index + stride + {0, 1}]: the
// four corners of a bilinear lookup in a row-major table.
TETVOL_HD TETVOL_INLINE void gather_block(const float* base, int32_t index, int32_t stride, float& t00, float& t01,
                                          float& t10, float& t11) {
    const float* p = base + index;
    t00 = p[0];
    t01 = p[1];
    t10 = p[stride];
    t11 = p[stride + 1];
}

// The pair base[2 * index], base[2 * index + 1].
TETVOL_HD TETVOL_INLINE void load_pair(const int32_t* base, int32_t index, int32_t& first, int32_t& second) {
    const int32_t* pair = base + 2 * static_cast<int64_t>(index);
    first = pair[0];
    second = pair[1];
}

// base[index] (one entry of a tet's topology; the scalar form of a gather).
TETVOL_HD TETVOL_INLINE int32_t load_int(const int32_t* base, int32_t index) { return base[index]; }
// base[index] of a float array (a tet's cell value).
TETVOL_HD TETVOL_INLINE float load_float(const float* base, int32_t index) { return base[index]; }

// Asks the cache for the row of `bytes`-byte records at base + bytes * index
// (a hint; nothing is read). On the device a no-op.
TETVOL_HD TETVOL_INLINE void prefetch_row(const void* base, int32_t index, int32_t bytes) {
#if !defined(__CUDA_ARCH__)
    __builtin_prefetch(static_cast<const char*>(base) + static_cast<int64_t>(bytes) * index);
#else
    (void)base, (void)index, (void)bytes;
#endif
}

// A 4-float block at base + 4 * index: one row of a table of float4 records
// (the scalar form of a gather-and-transpose).
TETVOL_HD TETVOL_INLINE void load4(const float* base, int32_t index, float out[4]) {
    const float* row = base + 4 * static_cast<int64_t>(index);
    out[0] = row[0];
    out[1] = row[1];
    out[2] = row[2];
    out[3] = row[3];
}

}  // namespace tetvol
