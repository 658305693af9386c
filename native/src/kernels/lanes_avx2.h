// SPDX-License-Identifier: GPL-3.0-or-later
//
// Eight lanes in AVX2 registers (see kernels/lanes.h): F = 8 floats, D = 8
// doubles in two registers, I = 8 int32, M = a mask of 8 lanes. Only the CPU
// translation unit built with -mavx2 includes this header, and the renderer
// uses it only when the processor reports AVX2.
//
// Every operation is the IEEE operation of the scalar code, lane by lane:
// add, sub, mul and div round the same way, rsqrt uses the same hardware
// estimate as the scalar _mm_rsqrt_ss with the same Newton step, and nothing
// is fused (no FMA). So a ray renders to the same bits in either form.
#pragma once

#if defined(__AVX2__)

#include <immintrin.h>

#include <cstdint>
#include <cstring>

#include "lanes.h"

namespace tetvol {

struct Avx2 {
    struct M {
        __m256 v;  // all ones or all zeros per 32-bit lane
    };
    struct F {
        __m256 v;
        F() = default;
        F(float x) : v(_mm256_set1_ps(x)) {}
        explicit F(__m256 x) : v(x) {}
    };
    struct I {
        __m256i v;
        I() = default;
        I(int32_t x) : v(_mm256_set1_epi32(x)) {}
        explicit I(__m256i x) : v(x) {}
    };
    struct D {
        __m256d lo, hi;  // lanes 0-3 and 4-7
        D() = default;
        D(double x) : lo(_mm256_set1_pd(x)), hi(_mm256_set1_pd(x)) {}
        D(__m256d a, __m256d b) : lo(a), hi(b) {}
    };
    struct MD {
        __m256d lo, hi;  // a mask widened to 64-bit lanes, for selecting doubles
    };
    static constexpr int width = 8;
};

using F8 = Avx2::F;
using D8 = Avx2::D;
using I8 = Avx2::I;
using M8 = Avx2::M;

// Masks.
inline M8 operator&(M8 a, M8 b) { return M8{_mm256_and_ps(a.v, b.v)}; }
inline M8 operator|(M8 a, M8 b) { return M8{_mm256_or_ps(a.v, b.v)}; }
inline M8 operator^(M8 a, M8 b) { return M8{_mm256_xor_ps(a.v, b.v)}; }
inline M8 operator!(M8 a) { return M8{_mm256_xor_ps(a.v, _mm256_castsi256_ps(_mm256_set1_epi32(-1)))}; }
inline M8 and_not(M8 a, M8 b) { return M8{_mm256_andnot_ps(b.v, a.v)}; }
inline bool any(M8 m) { return _mm256_movemask_ps(m.v) != 0; }
inline bool all(M8 m) { return _mm256_movemask_ps(m.v) == 0xff; }
inline int bits(M8 m) { return _mm256_movemask_ps(m.v); }
inline M8 select(M8 m, M8 a, M8 b) { return M8{_mm256_blendv_ps(b.v, a.v, m.v)}; }

// Floats.
inline F8 operator+(F8 a, F8 b) { return F8{_mm256_add_ps(a.v, b.v)}; }
inline F8 operator-(F8 a, F8 b) { return F8{_mm256_sub_ps(a.v, b.v)}; }
inline F8 operator*(F8 a, F8 b) { return F8{_mm256_mul_ps(a.v, b.v)}; }
inline F8 operator/(F8 a, F8 b) { return F8{_mm256_div_ps(a.v, b.v)}; }
inline F8 operator-(F8 a) { return F8{_mm256_xor_ps(a.v, _mm256_set1_ps(-0.0f))}; }
inline M8 operator<(F8 a, F8 b) { return M8{_mm256_cmp_ps(a.v, b.v, _CMP_LT_OQ)}; }
inline M8 operator<=(F8 a, F8 b) { return M8{_mm256_cmp_ps(a.v, b.v, _CMP_LE_OQ)}; }
inline M8 operator>(F8 a, F8 b) { return M8{_mm256_cmp_ps(a.v, b.v, _CMP_GT_OQ)}; }
inline M8 operator>=(F8 a, F8 b) { return M8{_mm256_cmp_ps(a.v, b.v, _CMP_GE_OQ)}; }
inline M8 operator==(F8 a, F8 b) { return M8{_mm256_cmp_ps(a.v, b.v, _CMP_EQ_OQ)}; }
inline M8 operator!=(F8 a, F8 b) { return M8{_mm256_cmp_ps(a.v, b.v, _CMP_NEQ_UQ)}; }
inline F8 select(M8 m, F8 a, F8 b) { return F8{_mm256_blendv_ps(b.v, a.v, m.v)}; }
// Same choice as the scalar a < b ? a : b (and a > b ? a : b), NaNs included.
inline F8 min_lanes(F8 a, F8 b) { return F8{_mm256_min_ps(a.v, b.v)}; }
inline F8 max_lanes(F8 a, F8 b) { return F8{_mm256_max_ps(a.v, b.v)}; }
inline F8 abs_lanes(F8 a) { return F8{_mm256_andnot_ps(_mm256_set1_ps(-0.0f), a.v)}; }
inline F8 mul_rn(F8 a, F8 b) { return a * b; }
inline F8 add_rn(F8 a, F8 b) { return a + b; }
inline F8 sub_rn(F8 a, F8 b) { return a - b; }
inline F8 sqrt_lanes(F8 x) { return F8{_mm256_sqrt_ps(x.v)}; }
inline F8 rsqrt_approx(F8 x) {
    const F8 y{_mm256_rsqrt_ps(x.v)};
    return y * (F8(1.5f) - F8(0.5f) * x * y * y);
}

// Integers.
inline I8 operator+(I8 a, I8 b) { return I8{_mm256_add_epi32(a.v, b.v)}; }
inline I8 operator-(I8 a, I8 b) { return I8{_mm256_sub_epi32(a.v, b.v)}; }
inline I8 operator*(I8 a, I8 b) { return I8{_mm256_mullo_epi32(a.v, b.v)}; }
inline I8 operator^(I8 a, I8 b) { return I8{_mm256_xor_si256(a.v, b.v)}; }
inline M8 operator==(I8 a, I8 b) { return M8{_mm256_castsi256_ps(_mm256_cmpeq_epi32(a.v, b.v))}; }
inline M8 operator>(I8 a, I8 b) { return M8{_mm256_castsi256_ps(_mm256_cmpgt_epi32(a.v, b.v))}; }
inline M8 operator<(I8 a, I8 b) { return M8{_mm256_castsi256_ps(_mm256_cmpgt_epi32(b.v, a.v))}; }
inline I8 select(M8 m, I8 a, I8 b) {
    return I8{_mm256_castps_si256(_mm256_blendv_ps(_mm256_castsi256_ps(b.v), _mm256_castsi256_ps(a.v), m.v))};
}
inline I8 min_lanes(I8 a, I8 b) { return I8{_mm256_min_epi32(a.v, b.v)}; }
inline I8 shift_right(I8 x, int s) { return I8{_mm256_srai_epi32(x.v, s)}; }
inline I8 bit_and(I8 a, I8 b) { return I8{_mm256_and_si256(a.v, b.v)}; }
inline I8 add_mask(I8 x, M8 m) { return I8{_mm256_sub_epi32(x.v, _mm256_castps_si256(m.v))}; }  // a true lane is -1
inline I8 mask_to_int(M8 m) { return I8{_mm256_and_si256(_mm256_castps_si256(m.v), _mm256_set1_epi32(1))}; }
inline I8 truncate_to_int(F8 x) { return I8{_mm256_cvttps_epi32(x.v)}; }
// x / d for 0 <= x < 2^31 and 0 < d < 2^20, exactly: (x + 1/2) / d in double
// lies at least 1/(2d) from an integer, far beyond its rounding.
inline I8 divide_index(I8 x, int32_t d) {
    const __m256d inv = _mm256_set1_pd(1.0 / d), half = _mm256_set1_pd(0.5);
    const __m128i lo = _mm256_cvttpd_epi32(
        _mm256_mul_pd(_mm256_add_pd(_mm256_cvtepi32_pd(_mm256_castsi256_si128(x.v)), half), inv));
    const __m128i hi = _mm256_cvttpd_epi32(
        _mm256_mul_pd(_mm256_add_pd(_mm256_cvtepi32_pd(_mm256_extracti128_si256(x.v, 1)), half), inv));
    return I8{_mm256_inserti128_si256(_mm256_castsi128_si256(lo), hi, 1)};
}
inline F8 to_float(I8 x) { return F8{_mm256_cvtepi32_ps(x.v)}; }
inline F8 exp2_int(I8 n) {
    return F8{_mm256_castsi256_ps(_mm256_slli_epi32(_mm256_add_epi32(n.v, _mm256_set1_epi32(127)), 23))};
}

// Doubles: lanes 0-3 in lo, 4-7 in hi. Comparisons pack the two halves' masks
// into one eight-lane mask.
inline M8 pack_mask(__m256d lo, __m256d hi) {
    const __m256 s = _mm256_shuffle_ps(_mm256_castpd_ps(lo), _mm256_castpd_ps(hi), _MM_SHUFFLE(2, 0, 2, 0));
    return M8{_mm256_castpd_ps(_mm256_permute4x64_pd(_mm256_castps_pd(s), _MM_SHUFFLE(3, 1, 2, 0)))};
}
inline __m256d mask_lo(M8 m) {
    return _mm256_castsi256_pd(_mm256_cvtepi32_epi64(_mm256_castsi256_si128(_mm256_castps_si256(m.v))));
}
inline __m256d mask_hi(M8 m) {
    return _mm256_castsi256_pd(_mm256_cvtepi32_epi64(_mm256_extracti128_si256(_mm256_castps_si256(m.v), 1)));
}
inline D8 operator+(D8 a, D8 b) { return D8{_mm256_add_pd(a.lo, b.lo), _mm256_add_pd(a.hi, b.hi)}; }
inline D8 operator-(D8 a, D8 b) { return D8{_mm256_sub_pd(a.lo, b.lo), _mm256_sub_pd(a.hi, b.hi)}; }
inline D8 operator*(D8 a, D8 b) { return D8{_mm256_mul_pd(a.lo, b.lo), _mm256_mul_pd(a.hi, b.hi)}; }
inline D8 operator-(D8 a) {
    const __m256d sign = _mm256_set1_pd(-0.0);
    return D8{_mm256_xor_pd(a.lo, sign), _mm256_xor_pd(a.hi, sign)};
}
template <int Pred>
inline M8 compare(D8 a, D8 b) {
    return pack_mask(_mm256_cmp_pd(a.lo, b.lo, Pred), _mm256_cmp_pd(a.hi, b.hi, Pred));
}
inline M8 operator<(D8 a, D8 b) { return compare<_CMP_LT_OQ>(a, b); }
inline M8 operator>(D8 a, D8 b) { return compare<_CMP_GT_OQ>(a, b); }
inline M8 operator==(D8 a, D8 b) { return compare<_CMP_EQ_OQ>(a, b); }
inline M8 operator!=(D8 a, D8 b) { return compare<_CMP_NEQ_UQ>(a, b); }
inline Avx2::MD double_mask(M8 m) { return Avx2::MD{mask_lo(m), mask_hi(m)}; }
inline D8 select(Avx2::MD m, D8 a, D8 b) { return D8{_mm256_blendv_pd(b.lo, a.lo, m.lo), _mm256_blendv_pd(b.hi, a.hi, m.hi)}; }
inline D8 select(M8 m, D8 a, D8 b) { return select(double_mask(m), a, b); }
inline D8 to_double(F8 x) {
    return D8{_mm256_cvtps_pd(_mm256_castps256_ps128(x.v)), _mm256_cvtps_pd(_mm256_extractf128_ps(x.v, 1))};
}
inline F8 to_float(D8 x) {
    return F8{_mm256_insertf128_ps(_mm256_castps128_ps256(_mm256_cvtpd_ps(x.lo)), _mm256_cvtpd_ps(x.hi), 1)};
}

// Stores the lanes of an index vector (non-negative) for scalar addressing.
// Unsigned, so that widening to a 64-bit address is free; and the empty asm
// says the array may have changed, so the compiler reads the lanes back with
// plain loads instead of extracting them from the register one at a time.
inline void spill_lanes(I8 v, uint32_t at[8]) {
    _mm256_store_si256(reinterpret_cast<__m256i*>(at), v.v);
    asm("" : "+m"(*reinterpret_cast<uint32_t(*)[8]>(at)));
}

// Row index[k] of a table of 4-wide rows (stride 4 elements) for each lane k,
// transposed so that out[c] holds column c of every lane's row: eight 16-byte
// loads and a transpose, much cheaper than four gathers on processors whose
// gathers are microcoded.
TETVOL_INLINE void load4_transposed(const float* base, I8 index, __m256 out[4]) {
    alignas(32) uint32_t at[8];
    spill_lanes(index, at);
    __m256 r[4];
    for (int k = 0; k < 4; ++k)
        r[k] = _mm256_insertf128_ps(_mm256_castps128_ps256(_mm_loadu_ps(base + 4 * static_cast<size_t>(at[k]))),
                                    _mm_loadu_ps(base + 4 * static_cast<size_t>(at[k + 4])), 1);
    const __m256 t0 = _mm256_unpacklo_ps(r[0], r[1]), t1 = _mm256_unpacklo_ps(r[2], r[3]);
    const __m256 t2 = _mm256_unpackhi_ps(r[0], r[1]), t3 = _mm256_unpackhi_ps(r[2], r[3]);
    out[0] = _mm256_shuffle_ps(t0, t1, _MM_SHUFFLE(1, 0, 1, 0));
    out[1] = _mm256_shuffle_ps(t0, t1, _MM_SHUFFLE(3, 2, 3, 2));
    out[2] = _mm256_shuffle_ps(t2, t3, _MM_SHUFFLE(1, 0, 1, 0));
    out[3] = _mm256_shuffle_ps(t2, t3, _MM_SHUFFLE(3, 2, 3, 2));
}
TETVOL_INLINE void load4(const float* base, I8 index, F8 out[4]) {
    __m256 v[4];
    load4_transposed(base, index, v);
    for (int c = 0; c < 4; ++c) out[c] = F8{v[c]};
}

// Eight bytes at p into the low half of a register (the high half zero), and
// eight bytes at p into the high half of v. Neither needs any alignment: the
// table rows and records they read are 4-byte aligned. (GCC's _mm_load_sd
// dereferences a double pointer, which is undefined for such addresses and
// which UBSan reports; _mm_loadu_si64 is the same 8-byte load, vmovq instead
// of vmovsd. The movhps of _mm_loadh_pi has no alignment requirement and the
// intrinsic is a builtin that does not dereference its pointer.)
inline __m128 load_low8(const void* p) { return _mm_castsi128_ps(_mm_loadu_si64(p)); }
inline __m128 load_high8(__m128 v, const void* p) { return _mm_loadh_pi(v, static_cast<const __m64*>(p)); }

// The pair base[2 * index[k]], base[2 * index[k] + 1] for each lane k, as
// two lane values: eight 8-byte loads and two shuffles.
inline void load_pair(const int32_t* base, I8 index, I8& first, I8& second) {
    alignas(32) uint32_t at[8];
    spill_lanes(index, at);
    auto two = [&](int i, int j) {
        return _mm_castps_pd(load_high8(load_low8(base + 2 * size_t(at[i])), base + 2 * size_t(at[j])));
    };
    // lo = (f0 s0 f1 s1 | f4 s4 f5 s5), hi = (f2 s2 f3 s3 | f6 s6 f7 s7): one
    // shuffle per output puts the lanes in order.
    const __m256 lo = _mm256_castpd_ps(_mm256_insertf128_pd(_mm256_castpd128_pd256(two(0, 1)), two(4, 5), 1));
    const __m256 hi = _mm256_castpd_ps(_mm256_insertf128_pd(_mm256_castpd128_pd256(two(2, 3)), two(6, 7), 1));
    const __m256 f = _mm256_shuffle_ps(lo, hi, _MM_SHUFFLE(2, 0, 2, 0));
    const __m256 s = _mm256_shuffle_ps(lo, hi, _MM_SHUFFLE(3, 1, 3, 1));
    first = I8{_mm256_castps_si256(f)};
    second = I8{_mm256_castps_si256(s)};
}

// base[index[k]] for each lane k: eight scalar loads inserted in place
// (hardware gathers are microcoded on the processors this targets).
TETVOL_INLINE I8 load_int(const int32_t* base, I8 index) {
    alignas(32) uint32_t at[8];
    spill_lanes(index, at);
    __m128i lo = _mm_cvtsi32_si128(base[at[0]]), hi = _mm_cvtsi32_si128(base[at[4]]);
    lo = _mm_insert_epi32(lo, base[at[1]], 1);
    hi = _mm_insert_epi32(hi, base[at[5]], 1);
    lo = _mm_insert_epi32(lo, base[at[2]], 2);
    hi = _mm_insert_epi32(hi, base[at[6]], 2);
    lo = _mm_insert_epi32(lo, base[at[3]], 3);
    hi = _mm_insert_epi32(hi, base[at[7]], 3);
    return I8{_mm256_inserti128_si256(_mm256_castsi128_si256(lo), hi, 1)};
}

// prefetch_row for each lane.
TETVOL_INLINE void prefetch_row(const void* base, I8 index, int32_t bytes) {
    alignas(32) uint32_t at[8];
    spill_lanes(index, at);
    for (int k = 0; k < 8; ++k) __builtin_prefetch(static_cast<const char*>(base) + static_cast<size_t>(bytes) * at[k]);
}

// The same for a float array: its bits loaded as integers (a load, not a conversion).
TETVOL_INLINE F8 load_float(const float* base, I8 index) {
    return F8{_mm256_castsi256_ps(load_int(reinterpret_cast<const int32_t*>(base), index).v)};
}

// Bilinear corners: per lane two 8-byte loads (one per table row) instead of
// four gathers.
inline void gather_row_pair(const float* base, const uint32_t* at, F8& left, F8& right) {
    __m128 q[4];
    for (int k = 0; k < 4; ++k) {
        q[k] = load_high8(load_low8(base + at[2 * k]), base + at[2 * k + 1]);
    }
    const __m256 lo = _mm256_insertf128_ps(_mm256_castps128_ps256(q[0]), q[2], 1);
    const __m256 hi = _mm256_insertf128_ps(_mm256_castps128_ps256(q[1]), q[3], 1);
    left = F8{_mm256_shuffle_ps(lo, hi, _MM_SHUFFLE(2, 0, 2, 0))};
    right = F8{_mm256_shuffle_ps(lo, hi, _MM_SHUFFLE(3, 1, 3, 1))};
}
inline void gather_block(const float* base, I8 index, int32_t stride, F8& t00, F8& t01, F8& t10, F8& t11) {
    alignas(32) uint32_t at[8];
    spill_lanes(index, at);
    gather_row_pair(base, at, t00, t01);
    gather_row_pair(base + stride, at, t10, t11);
}

// One lane of a lane value, for moving rays between the packet and the
// scalar code. Through memcpy: reading a vector register's bytes as float is
// an aliasing violation that optimisers do exploit.
template <class T, class V>
inline T lane_bytes(const V& v, int k) {
    T out;
    std::memcpy(&out, reinterpret_cast<const char*>(&v) + sizeof(T) * k, sizeof(T));
    return out;
}
template <class T, class V>
inline void set_lane_bytes(V& v, int k, T value) {
    std::memcpy(reinterpret_cast<char*>(&v) + sizeof(T) * k, &value, sizeof(T));
}
inline float lane(const F8& x, int k) { return lane_bytes<float>(x.v, k); }
inline int32_t lane(const I8& x, int k) { return lane_bytes<int32_t>(x.v, k); }
inline double lane(const D8& x, int k) { return k < 4 ? lane_bytes<double>(x.lo, k) : lane_bytes<double>(x.hi, k - 4); }
inline void set_lane(F8& x, int k, float value) { set_lane_bytes(x.v, k, value); }
inline void set_lane(I8& x, int k, int32_t value) { set_lane_bytes(x.v, k, value); }
inline void set_lane(M8& x, int k, bool on) { set_lane_bytes(x.v, k, on ? int32_t(-1) : int32_t(0)); }
inline void set_lane(D8& x, int k, double value) {
    if (k < 4) set_lane_bytes(x.lo, k, value);
    else set_lane_bytes(x.hi, k - 4, value);
}

}  // namespace tetvol

#endif  // __AVX2__
