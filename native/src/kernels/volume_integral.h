// SPDX-License-Identifier: GPL-3.0-or-later
//
// Emission–absorption along one ray segment with a piecewise-linear transfer
// function (method §4): the segment is cut at every control value its scalar
// range crosses, so colour and extinction vary linearly along each piece, and
// each piece is integrated exactly with psi (kernels/psi.h) and composited
// front to back into premultiplied colour and transmittance.
//
// Consecutive segments of a ray share their boundary scalar, so a cursor
// carries the transfer function's current interval from one segment to the
// next; a segment that stays inside the interval (the common case) costs one
// range check and one linear evaluation. Locating the interval is a binary
// search only when a ray (re)enters the mesh.
#pragma once

#include <cstdint>

#include "../common/vec.h"
#include "fast_math.h"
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

// The interval [lo, hi) of the transfer function holding the scalar f, where
// it equals base + (f - anchor) * slope, and its value at f.
struct TfCursor {
    int32_t idx;  // number of control values <= f
    float lo, hi;
    float anchor;
    Vec4f base, slope;
    float f;
    Vec4f val;
};

// Premultiplied colour and transmittance accumulated front to back.
struct Radiance {
    float r = 0.0f, g = 0.0f, b = 0.0f;
    float transmittance = 1.0f;
};

TETVOL_HD inline Vec4f affine4(Vec4f base, Vec4f slope, float t) {
    return Vec4f{base.x + t * slope.x, base.y + t * slope.y, base.z + t * slope.z, base.w + t * slope.w};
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

TETVOL_HD inline TfCursor tf_locate(const TfView& tf, float f) {
    int32_t lo = 0, hi = tf.n;  // first index with values[i] > f lies in [lo, hi]
    while (lo < hi) {
        const int32_t mid = (lo + hi) >> 1;
        if (tf.values[mid] <= f) lo = mid + 1;
        else hi = mid;
    }
    TfCursor c;
    tf_select_interval(tf, lo, c);
    c.f = f;
    c.val = affine4(c.base, c.slope, f - c.anchor);
    return c;
}

struct IntegrationParams {
    IntegrationMode mode = IntegrationMode::PreIntegrated;
    PsiTableView psi;
};

// One piece of length D whose colour and extinction go linearly from cf to cb.
template <IntegrationMode Mode>
TETVOL_HD inline void integrate_piece(const PsiTableView& table, float length, Vec4f cf, Vec4f cb, Radiance& acc) {
    float a = cf.w * length;
    float b = cb.w * length;
    if (!(a + b > 0.0f)) return;  // empty space, or a zero-length piece
    a = a < 1e30f ? a : 1e30f;
    b = b < 1e30f ? b : 1e30f;
    const float zeta = exp_nonpositive(-0.5f * (a + b));
    const float psi = Mode == IntegrationMode::Exact ? psi_exact(a, b, zeta) : psi_lookup(table, a, b);
    const float wf = 1.0f - psi;
    const float wb = psi - zeta;
    const float t = acc.transmittance;
    acc.r += t * (cf.x * wf + cb.x * wb);
    acc.g += t * (cf.y * wf + cb.y * wb);
    acc.b += t * (cf.z * wf + cb.z * wb);
    acc.transmittance = t * zeta;
}

// Integrates a stretch of `length` over which the scalar goes linearly from
// cursor.f to f_end; on return the cursor sits at f_end.
template <IntegrationMode Mode>
TETVOL_HD inline void integrate_range(const TfView& tf, const PsiTableView& table, float length, float f_end,
                                      TfCursor& cursor, Radiance& acc) {
    if (cursor.lo <= f_end && f_end < cursor.hi) {  // no control value crossed
        const Vec4f back = affine4(cursor.base, cursor.slope, f_end - cursor.anchor);
        integrate_piece<Mode>(table, length, cursor.val, back, acc);
        cursor.f = f_end;
        cursor.val = back;
        return;
    }
    const float f0 = cursor.f;
    const float df = f_end - f0;
    Vec4f front = cursor.val;
    float s_prev = 0.0f;
    int32_t j = cursor.idx;
    if (df > 0.0f) {
        const float inv = 1.0f / df;
        while (j < tf.n && tf.values[j] < f_end) {
            const float s = (tf.values[j] - f0) * inv;
            integrate_piece<Mode>(table, length * (s - s_prev), front, tf.rgbt[j], acc);
            front = tf.rgbt[j];
            s_prev = s;
            ++j;
        }
        while (j < tf.n && tf.values[j] <= f_end) ++j;
    } else {
        const float inv = 1.0f / df;
        --j;  // values[j] <= f0; control values equal to f0 lie behind the start
        while (j >= 0 && tf.values[j] >= f0) --j;
        while (j >= 0 && tf.values[j] > f_end) {
            const float s = (tf.values[j] - f0) * inv;
            integrate_piece<Mode>(table, length * (s - s_prev), front, tf.rgbt[j], acc);
            front = tf.rgbt[j];
            s_prev = s;
            --j;
        }
        ++j;  // number of control values <= f_end
    }
    tf_select_interval(tf, j, cursor);
    const Vec4f back = affine4(cursor.base, cursor.slope, f_end - cursor.anchor);
    integrate_piece<Mode>(table, length * (1.0f - s_prev), front, back, acc);
    cursor.f = f_end;
    cursor.val = back;
}

}  // namespace tetvol
