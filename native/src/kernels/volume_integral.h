// SPDX-License-Identifier: GPL-3.0-or-later
//
// Emission–absorption along one ray segment with a piecewise-linear transfer
// function (method §4): the segment is cut at every control value its scalar
// range crosses, so colour and extinction vary linearly along each piece, and
// each piece is integrated exactly with psi (kernels/psi.h) and composited
// front to back into premultiplied colour and transmittance.
//
// Consecutive segments of a ray share their boundary scalar, so a cursor
// carries the transfer-function interval and value from one segment to the
// next: locating the interval is a binary search only when a ray (re)enters.
#pragma once

#include <cstdint>

#include "../common/vec.h"
#include "psi.h"

namespace tetvol {

enum class IntegrationMode : int32_t { PreIntegrated = 0, Exact = 1 };

// Control points (value, r, g, b, extinction), values non-decreasing. Below
// the first and above the last value the end points hold.
struct TfView {
    int32_t n = 0;
    const float* values = nullptr;
    const Vec4f* rgbt = nullptr;      // r, g, b, extinction per control point
    const float* inv_width = nullptr;  // n - 1 entries: 1 / (values[i+1] - values[i]), 0 for a step
};

struct TfCursor {
    int32_t idx;  // number of control values <= f
    float f;
    Vec4f val;    // transfer function at f
};

// Premultiplied colour and transmittance accumulated front to back.
struct Radiance {
    float r = 0.0f, g = 0.0f, b = 0.0f;
    float transmittance = 1.0f;
};

TETVOL_HD inline Vec4f lerp4(Vec4f a, Vec4f b, float t) {
    return Vec4f{a.x + t * (b.x - a.x), a.y + t * (b.y - a.y), a.z + t * (b.z - a.z), a.w + t * (b.w - a.w)};
}

// Value of the transfer function at f, given idx = number of control values <= f.
TETVOL_HD inline Vec4f tf_value(const TfView& tf, int32_t idx, float f) {
    if (idx <= 0) return tf.rgbt[0];
    if (idx >= tf.n) return tf.rgbt[tf.n - 1];
    const float t = (f - tf.values[idx - 1]) * tf.inv_width[idx - 1];
    return lerp4(tf.rgbt[idx - 1], tf.rgbt[idx], t);
}

TETVOL_HD inline TfCursor tf_locate(const TfView& tf, float f) {
    int32_t lo = 0, hi = tf.n;  // first index with values[i] > f lies in [lo, hi]
    while (lo < hi) {
        const int32_t mid = (lo + hi) >> 1;
        if (tf.values[mid] <= f) lo = mid + 1;
        else hi = mid;
    }
    return TfCursor{lo, f, tf_value(tf, lo, f)};
}

struct IntegrationParams {
    IntegrationMode mode = IntegrationMode::PreIntegrated;
    PsiTableView psi;
};

// One piece of length D whose colour and extinction go linearly from cf to cb.
TETVOL_HD inline void integrate_piece(const IntegrationParams& p, float length, Vec4f cf, Vec4f cb, Radiance& acc) {
    float a = cf.w * length;
    float b = cb.w * length;
    if (!(a + b > 0.0f)) return;  // empty space, or a zero-length piece
    a = a < 1e30f ? a : 1e30f;
    b = b < 1e30f ? b : 1e30f;
    const float zeta = expf(-0.5f * (a + b));
    const float psi = p.mode == IntegrationMode::Exact ? psi_exact(a, b, zeta) : psi_lookup(p.psi, a, b);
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
TETVOL_HD inline void integrate_range(const TfView& tf, const IntegrationParams& p, float length, float f_end,
                                      TfCursor& cursor, Radiance& acc) {
    const float f0 = cursor.f;
    const float df = f_end - f0;
    Vec4f front = cursor.val;
    float s_prev = 0.0f;
    int32_t j = cursor.idx;
    if (df > 0.0f) {
        const float inv = 1.0f / df;
        while (j < tf.n && tf.values[j] < f_end) {
            const float s = (tf.values[j] - f0) * inv;
            integrate_piece(p, length * (s - s_prev), front, tf.rgbt[j], acc);
            front = tf.rgbt[j];
            s_prev = s;
            ++j;
        }
        while (j < tf.n && tf.values[j] <= f_end) ++j;
    } else if (df < 0.0f) {
        const float inv = 1.0f / df;
        --j;  // values[j] <= f0; control values equal to f0 lie behind the start
        while (j >= 0 && tf.values[j] >= f0) --j;
        while (j >= 0 && tf.values[j] > f_end) {
            const float s = (tf.values[j] - f0) * inv;
            integrate_piece(p, length * (s - s_prev), front, tf.rgbt[j], acc);
            front = tf.rgbt[j];
            s_prev = s;
            --j;
        }
        ++j;  // number of control values <= f_end
    }
    const Vec4f back = df == 0.0f ? front : tf_value(tf, j, f_end);
    integrate_piece(p, length * (1.0f - s_prev), front, back, acc);
    cursor.idx = j;
    cursor.f = f_end;
    cursor.val = back;
}

}  // namespace tetvol
