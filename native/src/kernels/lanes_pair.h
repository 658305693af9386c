// SPDX-License-Identifier: GPL-3.0-or-later
//
// Two packets of a lane type B side by side (kernels/lanes.h): every
// operation is applied to the low and the high half in turn, so the
// instruction stream interleaves two independent groups of rays.
//
// Why: one eight-wide step of the walk is bound by the latency of its
// dependency chain (the exit test feeds the next tet's loads, which feed the
// next projection), not by the core's throughput. Measured on the 1M-tet
// benchmark frame (one core of the benchmark machine): 60 cycles of extra
// dependent latency on the chain cost 117 cycles per step, 40 extra
// independent additions almost nothing. A second, independent chain in the
// same instruction window fills that idle time.
//
// Each half behaves exactly like B, so a ray renders to the same bits in
// either form.
#pragma once

#include <cstdint>

#include "lanes.h"

namespace tetvol {

template <class B>
struct PairM {
    typename B::M lo, hi;
};
template <class B>
struct PairMD {
    typename B::MD lo, hi;
};
template <class B>
struct PairF {
    typename B::F lo, hi;
    PairF() = default;
    PairF(float x) : lo(x), hi(x) {}
    PairF(typename B::F a, typename B::F b) : lo(a), hi(b) {}
};
template <class B>
struct PairI {
    typename B::I lo, hi;
    PairI() = default;
    PairI(int32_t x) : lo(x), hi(x) {}
    PairI(typename B::I a, typename B::I b) : lo(a), hi(b) {}
};
template <class B>
struct PairD {
    typename B::D lo, hi;
    PairD() = default;
    PairD(double x) : lo(x), hi(x) {}
    PairD(typename B::D a, typename B::D b) : lo(a), hi(b) {}
};

template <class B>
struct LanePair {
    using M = PairM<B>;
    using MD = PairMD<B>;
    using F = PairF<B>;
    using I = PairI<B>;
    using D = PairD<B>;
    static constexpr int width = 2 * B::width;
};

// Masks.
template <class B> inline PairM<B> operator&(PairM<B> a, PairM<B> b) { return {a.lo & b.lo, a.hi & b.hi}; }
template <class B> inline PairM<B> operator|(PairM<B> a, PairM<B> b) { return {a.lo | b.lo, a.hi | b.hi}; }
template <class B> inline PairM<B> operator^(PairM<B> a, PairM<B> b) { return {a.lo ^ b.lo, a.hi ^ b.hi}; }
template <class B> inline PairM<B> operator!(PairM<B> a) { return {!a.lo, !a.hi}; }
template <class B> inline PairM<B> and_not(PairM<B> a, PairM<B> b) { return {and_not(a.lo, b.lo), and_not(a.hi, b.hi)}; }
template <class B> inline bool any(PairM<B> m) { return any(m.lo | m.hi); }
template <class B> inline bool all(PairM<B> m) { return all(m.lo & m.hi); }
template <class B> inline int bits(PairM<B> m) { return bits(m.lo) | bits(m.hi) << B::width; }
template <class B> inline PairM<B> select(PairM<B> m, PairM<B> a, PairM<B> b) {
    return {select(m.lo, a.lo, b.lo), select(m.hi, a.hi, b.hi)};
}
template <class B> inline PairMD<B> double_mask(PairM<B> m) { return {double_mask(m.lo), double_mask(m.hi)}; }

// Floats.
template <class B> inline PairF<B> operator+(PairF<B> a, PairF<B> b) { return {a.lo + b.lo, a.hi + b.hi}; }
template <class B> inline PairF<B> operator-(PairF<B> a, PairF<B> b) { return {a.lo - b.lo, a.hi - b.hi}; }
template <class B> inline PairF<B> operator*(PairF<B> a, PairF<B> b) { return {a.lo * b.lo, a.hi * b.hi}; }
template <class B> inline PairF<B> operator/(PairF<B> a, PairF<B> b) { return {a.lo / b.lo, a.hi / b.hi}; }
template <class B> inline PairF<B> operator-(PairF<B> a) { return {-a.lo, -a.hi}; }
template <class B> inline PairM<B> operator<(PairF<B> a, PairF<B> b) { return {a.lo < b.lo, a.hi < b.hi}; }
template <class B> inline PairM<B> operator<=(PairF<B> a, PairF<B> b) { return {a.lo <= b.lo, a.hi <= b.hi}; }
template <class B> inline PairM<B> operator>(PairF<B> a, PairF<B> b) { return {a.lo > b.lo, a.hi > b.hi}; }
template <class B> inline PairM<B> operator>=(PairF<B> a, PairF<B> b) { return {a.lo >= b.lo, a.hi >= b.hi}; }
template <class B> inline PairM<B> operator==(PairF<B> a, PairF<B> b) { return {a.lo == b.lo, a.hi == b.hi}; }
template <class B> inline PairM<B> operator!=(PairF<B> a, PairF<B> b) { return {a.lo != b.lo, a.hi != b.hi}; }
template <class B> inline PairF<B> select(PairM<B> m, PairF<B> a, PairF<B> b) {
    return {select(m.lo, a.lo, b.lo), select(m.hi, a.hi, b.hi)};
}
template <class B> inline PairF<B> min_lanes(PairF<B> a, PairF<B> b) { return {min_lanes(a.lo, b.lo), min_lanes(a.hi, b.hi)}; }
template <class B> inline PairF<B> max_lanes(PairF<B> a, PairF<B> b) { return {max_lanes(a.lo, b.lo), max_lanes(a.hi, b.hi)}; }
template <class B> inline PairF<B> abs_lanes(PairF<B> a) { return {abs_lanes(a.lo), abs_lanes(a.hi)}; }
template <class B> inline PairF<B> mul_rn(PairF<B> a, PairF<B> b) { return {mul_rn(a.lo, b.lo), mul_rn(a.hi, b.hi)}; }
template <class B> inline PairF<B> add_rn(PairF<B> a, PairF<B> b) { return {add_rn(a.lo, b.lo), add_rn(a.hi, b.hi)}; }
template <class B> inline PairF<B> sub_rn(PairF<B> a, PairF<B> b) { return {sub_rn(a.lo, b.lo), sub_rn(a.hi, b.hi)}; }
template <class B> inline PairF<B> sqrt_lanes(PairF<B> a) { return {sqrt_lanes(a.lo), sqrt_lanes(a.hi)}; }
template <class B> inline PairF<B> rsqrt_approx(PairF<B> a) { return {rsqrt_approx(a.lo), rsqrt_approx(a.hi)}; }

// Integers.
template <class B> inline PairI<B> operator+(PairI<B> a, PairI<B> b) { return {a.lo + b.lo, a.hi + b.hi}; }
template <class B> inline PairI<B> operator-(PairI<B> a, PairI<B> b) { return {a.lo - b.lo, a.hi - b.hi}; }
template <class B> inline PairI<B> operator*(PairI<B> a, PairI<B> b) { return {a.lo * b.lo, a.hi * b.hi}; }
template <class B> inline PairI<B> operator^(PairI<B> a, PairI<B> b) { return {a.lo ^ b.lo, a.hi ^ b.hi}; }
template <class B> inline PairM<B> operator==(PairI<B> a, PairI<B> b) { return {a.lo == b.lo, a.hi == b.hi}; }
template <class B> inline PairM<B> operator>(PairI<B> a, PairI<B> b) { return {a.lo > b.lo, a.hi > b.hi}; }
template <class B> inline PairM<B> operator<(PairI<B> a, PairI<B> b) { return {a.lo < b.lo, a.hi < b.hi}; }
template <class B> inline PairI<B> select(PairM<B> m, PairI<B> a, PairI<B> b) {
    return {select(m.lo, a.lo, b.lo), select(m.hi, a.hi, b.hi)};
}
template <class B> inline PairI<B> min_lanes(PairI<B> a, PairI<B> b) { return {min_lanes(a.lo, b.lo), min_lanes(a.hi, b.hi)}; }
template <class B> inline PairI<B> shift_right(PairI<B> x, int s) { return {shift_right(x.lo, s), shift_right(x.hi, s)}; }
template <class B> inline PairI<B> bit_and(PairI<B> a, PairI<B> b) { return {bit_and(a.lo, b.lo), bit_and(a.hi, b.hi)}; }
template <class B> inline PairI<B> add_mask(PairI<B> x, PairM<B> m) { return {add_mask(x.lo, m.lo), add_mask(x.hi, m.hi)}; }
template <class B> inline PairI<B> mask_to_int(PairM<B> m) { return {mask_to_int(m.lo), mask_to_int(m.hi)}; }
template <class B> inline PairI<B> truncate_to_int(PairF<B> x) { return {truncate_to_int(x.lo), truncate_to_int(x.hi)}; }
template <class B> inline PairI<B> divide_index(PairI<B> x, int32_t d) { return {divide_index(x.lo, d), divide_index(x.hi, d)}; }
template <class B> inline PairF<B> to_float(PairI<B> x) { return {to_float(x.lo), to_float(x.hi)}; }
template <class B> inline PairF<B> exp2_int(PairI<B> n) { return {exp2_int(n.lo), exp2_int(n.hi)}; }

// Doubles.
template <class B> inline PairD<B> operator+(PairD<B> a, PairD<B> b) { return {a.lo + b.lo, a.hi + b.hi}; }
template <class B> inline PairD<B> operator-(PairD<B> a, PairD<B> b) { return {a.lo - b.lo, a.hi - b.hi}; }
template <class B> inline PairD<B> operator*(PairD<B> a, PairD<B> b) { return {a.lo * b.lo, a.hi * b.hi}; }
template <class B> inline PairD<B> operator-(PairD<B> a) { return {-a.lo, -a.hi}; }
template <class B> inline PairM<B> operator<(PairD<B> a, PairD<B> b) { return {a.lo < b.lo, a.hi < b.hi}; }
template <class B> inline PairM<B> operator>(PairD<B> a, PairD<B> b) { return {a.lo > b.lo, a.hi > b.hi}; }
template <class B> inline PairM<B> operator==(PairD<B> a, PairD<B> b) { return {a.lo == b.lo, a.hi == b.hi}; }
template <class B> inline PairM<B> operator!=(PairD<B> a, PairD<B> b) { return {a.lo != b.lo, a.hi != b.hi}; }
template <class B> inline PairD<B> select(PairMD<B> m, PairD<B> a, PairD<B> b) {
    return {select(m.lo, a.lo, b.lo), select(m.hi, a.hi, b.hi)};
}
template <class B> inline PairD<B> select(PairM<B> m, PairD<B> a, PairD<B> b) {
    return {select(m.lo, a.lo, b.lo), select(m.hi, a.hi, b.hi)};
}
template <class B> inline PairD<B> to_double(PairF<B> x) { return {to_double(x.lo), to_double(x.hi)}; }
template <class B> inline PairF<B> to_float(PairD<B> x) { return {to_float(x.lo), to_float(x.hi)}; }

// Loads, per half.
template <class B>
TETVOL_INLINE void load4(const float* base, PairI<B> index, PairF<B> out[4]) {
    typename B::F lo[4], hi[4];
    load4(base, index.lo, lo);
    load4(base, index.hi, hi);
    for (int c = 0; c < 4; ++c) out[c] = PairF<B>{lo[c], hi[c]};
}
template <class B>
inline void load_pair(const int32_t* base, PairI<B> index, PairI<B>& first, PairI<B>& second) {
    load_pair(base, index.lo, first.lo, second.lo);
    load_pair(base, index.hi, first.hi, second.hi);
}
template <class B>
TETVOL_INLINE void prefetch_row(const void* base, PairI<B> index, int32_t bytes) {
    prefetch_row(base, index.lo, bytes);
    prefetch_row(base, index.hi, bytes);
}
template <class B>
TETVOL_INLINE PairI<B> load_int(const int32_t* base, PairI<B> index) {
    return PairI<B>{load_int(base, index.lo), load_int(base, index.hi)};
}
template <class B>
TETVOL_INLINE PairF<B> load_float(const float* base, PairI<B> index) {
    return PairF<B>{load_float(base, index.lo), load_float(base, index.hi)};
}
template <class B>
inline void gather_block(const float* base, PairI<B> index, int32_t stride, PairF<B>& t00, PairF<B>& t01,
                         PairF<B>& t10, PairF<B>& t11) {
    gather_block(base, index.lo, stride, t00.lo, t01.lo, t10.lo, t11.lo);
    gather_block(base, index.hi, stride, t00.hi, t01.hi, t10.hi, t11.hi);
}

// One lane, for moving rays in and out.
template <class B> inline float lane(const PairF<B>& x, int k) { return k < B::width ? lane(x.lo, k) : lane(x.hi, k - B::width); }
template <class B> inline int32_t lane(const PairI<B>& x, int k) { return k < B::width ? lane(x.lo, k) : lane(x.hi, k - B::width); }
template <class B> inline void set_lane(PairF<B>& x, int k, float v) {
    if (k < B::width) set_lane(x.lo, k, v);
    else set_lane(x.hi, k - B::width, v);
}
template <class B> inline void set_lane(PairI<B>& x, int k, int32_t v) {
    if (k < B::width) set_lane(x.lo, k, v);
    else set_lane(x.hi, k - B::width, v);
}
template <class B> inline void set_lane(PairM<B>& x, int k, bool v) {
    if (k < B::width) set_lane(x.lo, k, v);
    else set_lane(x.hi, k - B::width, v);
}

}  // namespace tetvol
