// SPDX-License-Identifier: GPL-3.0-or-later
//
// Emission–absorption along one ray segment with a piecewise-linear transfer
// function (docs/method.md, "The volume integral"): the segment is cut at every control value its scalar
// range crosses, so colour and extinction vary linearly along each piece, and
// each piece is integrated exactly with psi (kernels/psi.h) and composited
// front to back into premultiplied colour and transmittance.
//
// Consecutive segments of a ray share their boundary scalar (but for a cell
// field, which jumps at faces: tf_jump), so a cursor carries the transfer
// function's current interval from one segment to the next; a segment that stays inside the interval (the common case) costs one
// range check and one linear evaluation. Locating the interval is a binary
// search only when a ray (re)enters the mesh.
#pragma once

#include <cstdint>

#include "../common/vec.h"
#include "fast_math.h"
#include "lanes.h"
#include "psi.h"

namespace tetvol {

enum class IntegrationMode : int32_t { PreIntegrated = 0, Exact = 1 };

// Control points (value, r, g, b, extinction), values non-decreasing. Below
// the first and above the last value the end points hold.
struct TfView {
    int32_t n = 0;
    const float* values = nullptr;
    const Vec4f* rgbt = nullptr;       // r, g, b, extinction per control point
    const float* inv_width = nullptr;  // n - 1 entries: 1 / (values[i+1] - values[i]), 0 for a step
};

template <class L>
struct LaneVec4 {
    struct type {
        typename L::F x, y, z, w;
    };
};
template <>
struct LaneVec4<Scalar> {
    using type = Vec4f;
};
template <class L>
using Vec4T = typename LaneVec4<L>::type;

// Premultiplied colour and transmittance accumulated front to back.
template <class L>
struct RadianceT {
    typename L::F r{0.0f}, g{0.0f}, b{0.0f};
    typename L::F transmittance{1.0f};
    // The optical depth so far (an isosurface adds -log(1 - opacity)): a nearly transparent ray's
    // alpha comes from it, as -expm1(-depth), which a float transmittance near 1 cannot give
    // (an alpha of 1e-7 is 0 or 1.2e-7 as 1 - T).
    typename L::F optical_depth{0.0f};
};
using Radiance = RadianceT<Scalar>;
// Its fields (kernels/ray_frame.h, TETVOL_PROJ_VERTEX_FIELDS).
#define TETVOL_RADIANCE_FIELDS(X) X(lane, r) X(lane, g) X(lane, b) X(lane, transmittance) X(lane, optical_depth)

// The interval [lo, hi) of the transfer function holding the scalar f, where
// it equals base + (f - anchor) * slope, and its value at f.
template <class L>
struct TfCursorT {
    typename L::I idx;  // number of control values <= f
    typename L::F lo, hi;
    typename L::F anchor;
    Vec4T<L> base, slope;
    typename L::F f;
    Vec4T<L> val;
};
using TfCursor = TfCursorT<Scalar>;
// The fields of its interval, without its value (f, val), which a packet keeps in its own way.
#define TETVOL_TF_INTERVAL_FIELDS(X) X(lane, idx) X(lane, lo) X(lane, hi) X(lane, anchor) X(vec4, base) X(vec4, slope)

template <class L>
TETVOL_HD TETVOL_INLINE Vec4T<L> affine4(const Vec4T<L>& base, const Vec4T<L>& slope, typename L::F t) {
    return Vec4T<L>{base.x + t * slope.x, base.y + t * slope.y, base.z + t * slope.z, base.w + t * slope.w};
}

// Sets the cursor's interval to number `idx` (count of control values <= f).
TETVOL_HD inline void tf_select_interval(const TfView& tf, int32_t idx, TfCursor& c) {
    c.idx = idx;
    if (idx <= 0 || idx >= tf.n) {
        const int32_t end = idx <= 0 ? 0 : tf.n - 1;
        c.lo = idx <= 0 ? -INFINITY : tf.values[tf.n - 1];
        c.hi = idx <= 0 ? tf.values[0] : INFINITY;
        c.anchor = tf.values[end];
        c.base = tf.rgbt[end];
        c.slope = Vec4f{0, 0, 0, 0};
        return;
    }
    const float w = tf.inv_width[idx - 1];
    const Vec4f a = tf.rgbt[idx - 1], b = tf.rgbt[idx];
    c.lo = tf.values[idx - 1];
    c.hi = tf.values[idx];
    c.anchor = c.lo;
    c.base = a;
    c.slope = Vec4f{(b.x - a.x) * w, (b.y - a.y) * w, (b.z - a.z) * w, (b.w - a.w) * w};
}

// The transfer function at a control value tf.values[j], approached from
// below: the first control point with that value. At a jump (several points
// sharing a value) that is the value before the jump; the function's own
// value there, which tf_locate and a plateau at the jump value take, is the
// one after it (intervals [values[i], values[i + 1])). A piece of a segment
// whose scalar rises to a control value, or falls from one, lies below it
// and takes this limit at that end (docs/method.md, The volume integral).
TETVOL_HD inline Vec4f tf_left_limit(const TfView& tf, int32_t j) {
    const float v = tf.values[j];
    while (j > 0 && tf.values[j - 1] == v) --j;
    return tf.rgbt[j];
}

// The number of control values <= f: the interval holding f.
TETVOL_HD inline int32_t tf_interval_of(const TfView& tf, float f) {
    int32_t lo = 0, hi = tf.n;  // first index with values[i] > f lies in [lo, hi]
    while (lo < hi) {
        const int32_t mid = (lo + hi) >> 1;
        if (tf.values[mid] <= f) lo = mid + 1;
        else hi = mid;
    }
    return lo;
}

// Colour and extinction of a transfer function at f, on the interval number
// idx (count of control values <= the piece's interior), clamped at the ends.
TETVOL_HD inline Vec4f tf_on_interval(const TfView& tf, int32_t idx, float f) {
    TfCursor c;
    tf_select_interval(tf, idx, c);
    return affine4<Scalar>(c.base, c.slope, f - c.anchor);
}

TETVOL_HD inline TfCursor tf_locate(const TfView& tf, float f) {
    TfCursor c;
    tf_select_interval(tf, tf_interval_of(tf, f), c);
    c.f = f;
    c.val = affine4<Scalar>(c.base, c.slope, f - c.anchor);
    return c;
}

// The cursor moved to f with nothing integrated: the field jumped there (a
// cell field at a face). Bit for bit tf_locate(tf, f), without its search
// when f stays on the cursor's interval.
TETVOL_HD inline TfCursor tf_jump(const TfView& tf, const TfCursor& c, float f) {
    if (!(c.lo <= f && f < c.hi)) return tf_locate(tf, f);
    TfCursor out = c;
    out.f = f;
    out.val = affine4<Scalar>(c.base, c.slope, f - c.anchor);
    return out;
}

struct IntegrationParams {
    IntegrationMode mode = IntegrationMode::PreIntegrated;
    PsiParams psi;
};

// A thin piece's transmittance zeta and emission weights 1 - psi (front) and
// psi - zeta (back), from the polynomials for 1 - psi and 1 - zeta, so that
// neither weight is a difference of numbers near 1: for a piece of depth
// 1e-8, 1 - zeta in float is 0, and an extinction of 1e-8 with a colour of
// 1e6 emitted nothing. psi - zeta = (1 - zeta) - (1 - psi) loses at most a
// factor 5 (a/6 from a/2 - a/3 as b -> 0), not the factor 1/depth of
// psi - zeta. As many operations as the forms it replaces.
template <class F>
TETVOL_HD TETVOL_INLINE void thin_weights(const F& a, const F& b, const F& half, F& zeta, F& front, F& back) {
    const F opacity = one_minus_exp_thin(half);
    front = one_minus_psi_thin(a, b);
    zeta = F(1.0f) - opacity;
    back = opacity - front;
}

// The thin lanes of a packet that also holds thicker ones (out of line: the
// thick path's code stays as compact as without the polynomials; measured
// slightly faster in both cases).
template <class L>
TETVOL_HD TETVOL_NOINLINE void blend_thin(float thin_depth, const typename L::F& a, const typename L::F& b,
                                          typename L::F& zeta, typename L::F& front, typename L::F& back) {
    using F = typename L::F;
    const F depth = a + b;
    const auto thin = depth <= F(thin_depth);
    F thin_zeta, thin_front, thin_back;
    thin_weights<F>(a, b, F(-0.5f) * depth, thin_zeta, thin_front, thin_back);
    zeta = select(thin, thin_zeta, zeta);
    front = select(thin, thin_front, front);
    back = select(thin, thin_back, back);
}

// One piece of length D whose colour and extinction go linearly from cf to cb.
template <class L, IntegrationMode Mode>
TETVOL_HD TETVOL_INLINE void integrate_piece(const PsiParams& table, typename L::F length, const Vec4T<L>& cf,
                                             const Vec4T<L>& cb, RadianceT<L>& acc) {
    using F = typename L::F;
    F a = cf.w * length;
    F b = cb.w * length;
    const auto on = a + b > F(0.0f);  // else empty space, or a zero-length piece
    if (!any(on)) return;
    a = min_lanes(a, F(1e30f));
    b = min_lanes(b, F(1e30f));
    // Thin segments (most steps on a fine mesh) take the short polynomials;
    // a lane's result never depends on its neighbours.
    const F depth = a + b;
    const F half = F(-0.5f) * depth;
    const auto thin = depth <= F(table.thin_depth);
    F zeta, wf, wb;  // transmittance, front and back emission weights
    if (all(thin)) {
        thin_weights<F>(a, b, half, zeta, wf, wb);
    } else {
        const bool mixed = any(thin);
        zeta = exp_nonpositive(half);
        const F psi = Mode == IntegrationMode::Exact ? psi_exact<L>(a, b, zeta) : psi_lookup<L>(table, a, b);
        wf = F(1.0f) - psi;
        wb = psi - zeta;
        if (mixed) blend_thin<L>(table.thin_depth, a, b, zeta, wf, wb);
    }
    const F t = acc.transmittance;
    acc.r = select(on, acc.r + t * (cf.x * wf + cb.x * wb), acc.r);
    acc.g = select(on, acc.g + t * (cf.y * wf + cb.y * wb), acc.g);
    acc.b = select(on, acc.b + t * (cf.z * wf + cb.z * wb), acc.b);
    acc.transmittance = select(on, t * zeta, t);
    acc.optical_depth = select(on, acc.optical_depth - half, acc.optical_depth);
}

// The part of integrate_range that crosses control values (not inlined: it
// is the rare case).
template <IntegrationMode Mode>
TETVOL_HD TETVOL_NOINLINE void integrate_crossing(const TfView& tf, const PsiParams& table, float length,
                                                  float f_end, TfCursor& cursor, Radiance& acc) {
    const float f0 = cursor.f;
    const float df = f_end - f0;
    Vec4f front = cursor.val;
    float s_prev = 0.0f;
    int32_t j = cursor.idx;
    // The last piece's back end: the value at f_end, or the limit from below
    // where the scalar rises to a control value.
    bool back_from_below = false;
    int32_t below_index = 0;
    if (df > 0.0f) {
        const float inv = 1.0f / df;
        while (j < tf.n && tf.values[j] < f_end) {
            const float s = (tf.values[j] - f0) * inv;
            integrate_piece<Scalar, Mode>(table, length * (s - s_prev), front, tf.rgbt[j], acc);
            front = tf.rgbt[j];
            s_prev = s;
            ++j;
        }
        back_from_below = j < tf.n && tf.values[j] == f_end;
        below_index = j;
        while (j < tf.n && tf.values[j] <= f_end) ++j;
    } else {
        const float inv = 1.0f / df;
        --j;  // values[j] <= f0; control values equal to f0 lie behind the start
        if (j >= 0 && tf.values[j] == f0) front = tf_left_limit(tf, j);  // falling from a control value
        while (j >= 0 && tf.values[j] >= f0) --j;
        while (j >= 0 && tf.values[j] > f_end) {
            const float s = (tf.values[j] - f0) * inv;
            integrate_piece<Scalar, Mode>(table, length * (s - s_prev), front, tf.rgbt[j], acc);
            front = tf.rgbt[j];
            s_prev = s;
            --j;
        }
        ++j;  // number of control values <= f_end
    }
    tf_select_interval(tf, j, cursor);
    const Vec4f back = affine4<Scalar>(cursor.base, cursor.slope, f_end - cursor.anchor);
    integrate_piece<Scalar, Mode>(table, length * (1.0f - s_prev), front,
                                  back_from_below ? tf.rgbt[below_index] : back, acc);
    cursor.f = f_end;
    cursor.val = back;
}

// Integrates a stretch of `length` over which the scalar goes linearly from
// cursor.f to f_end; on return the cursor sits at f_end.
template <IntegrationMode Mode>
TETVOL_HD TETVOL_INLINE void integrate_range(const TfView& tf, const PsiParams& table, float length, float f_end,
                                             TfCursor& cursor, Radiance& acc) {
    if (cursor.lo <= f_end && f_end < cursor.hi) {  // no control value crossed
        const Vec4f back = affine4<Scalar>(cursor.base, cursor.slope, f_end - cursor.anchor);
        integrate_piece<Scalar, Mode>(table, length, cursor.val, back, acc);
        cursor.f = f_end;
        cursor.val = back;
        return;
    }
    integrate_crossing<Mode>(tf, table, length, f_end, cursor, acc);
}

}  // namespace tetvol
