// SPDX-License-Identifier: GPL-3.0-or-later
//
// Emission–absorption along a segment of a volume with an emission field: a
// second point field g of the mesh whose own piecewise-linear function E(g)
// gives radiance per unit length, added to the transfer function's colour
// times extinction (fire: absorption from density, light from temperature).
// Extinction still comes from the transfer function on the first field f.
//
// Both fields are linear along the segment, so cutting it wherever f crosses
// a control value of the transfer function or g one of E leaves pieces on
// which colour, extinction and E all vary linearly. Each end of a piece takes
// the functions' limits from inside the piece (the interval holding the
// piece's middle, evaluated at the end), the rule of the one-field integral
// at jumps and plateaus. A piece that emits from the field is integrated by
// the Gauss–Legendre rule of kernels/overlap_integral.h (exact to float; the
// moments of the transmittance a closed form needs cancel on plateaus); one
// that does not keeps the transfer function's own closed form, so an
// emission field of zero changes nothing but the pieces' boundaries.
#pragma once

#include <cstdint>

#include "../common/vec.h"
#include "overlap_integral.h"
#include "volume_integral.h"

namespace tetvol {

// The next control value of `tf` strictly between v0 and v1 in the direction
// of travel after fraction `after`, as a fraction of the way from v0 to v1;
// 2 when there is none. `j` carries the scan's position between calls (start
// it with first_control_index).
TETVOL_HD inline int32_t first_control_index(const TfView& tf, float v0, float v1) {
    if (v1 >= v0) return tf_interval_of(tf, v0);  // rising: the first value > v0
    int32_t lo = 0, hi = tf.n;                    // falling: the last value < v0
    while (lo < hi) {
        const int32_t mid = (lo + hi) >> 1;
        if (tf.values[mid] < v0) lo = mid + 1;
        else hi = mid;
    }
    return lo - 1;
}

TETVOL_HD inline float next_control_fraction(const TfView& tf, float v0, float v1, int32_t& j) {
    const float dv = v1 - v0;
    if (dv > 0.0f) {
        if (j < tf.n && tf.values[j] < v1) {
            const float s = (tf.values[j] - v0) / dv;
            const float v = tf.values[j];
            while (j < tf.n && tf.values[j] == v) ++j;
            return s;
        }
    } else if (dv < 0.0f) {
        if (j >= 0 && tf.values[j] > v1) {
            const float s = (tf.values[j] - v0) / dv;
            const float v = tf.values[j];
            while (j >= 0 && tf.values[j] == v) --j;
            return s;
        }
    }
    return 2.0f;
}

// Integrates `length` over which f goes linearly from cursor.f to f_end and g
// from ecursor.f to g_end; on return both cursors' values are the ends (their
// intervals are not kept: every piece locates its own).
template <IntegrationMode Mode>
TETVOL_HD inline void integrate_range_emitting(const TfView& tf, const TfView& emission, const PsiParams& table,
                                               float length, float f_end, float g_end, TfCursor& cursor,
                                               TfCursor& ecursor, Radiance& acc) {
    const float f0 = cursor.f, g0 = ecursor.f;
    const float df = f_end - f0, dg = g_end - g0;
    int32_t jf = first_control_index(tf, f0, f_end), jg = first_control_index(emission, g0, g_end);
    float next_f = next_control_fraction(tf, f0, f_end, jf);
    float next_g = next_control_fraction(emission, g0, g_end, jg);
    float s_prev = 0.0f;
    while (s_prev < 1.0f) {
        float s = next_f < next_g ? next_f : next_g;
        s = s < 1.0f ? s : 1.0f;
        if (s > s_prev) {
            const float mid = 0.5f * (s_prev + s);
            const float fa = s_prev == 0.0f ? f0 : f0 + s_prev * df, fb = s == 1.0f ? f_end : f0 + s * df;
            const float ga = s_prev == 0.0f ? g0 : g0 + s_prev * dg, gb = s == 1.0f ? g_end : g0 + s * dg;
            // One interval per function for the piece: the one holding its middle.
            const TfCursor in_tf = tf_locate(tf, f0 + mid * df), in_em = tf_locate(emission, g0 + mid * dg);
            const Vec4f cf = affine4<Scalar>(in_tf.base, in_tf.slope, fa - in_tf.anchor);
            const Vec4f cb = affine4<Scalar>(in_tf.base, in_tf.slope, fb - in_tf.anchor);
            const Vec4f ef = affine4<Scalar>(in_em.base, in_em.slope, ga - in_em.anchor);
            const Vec4f eb = affine4<Scalar>(in_em.base, in_em.slope, gb - in_em.anchor);
            const float piece = length * (s - s_prev);
            if (ef.x == 0.0f && ef.y == 0.0f && ef.z == 0.0f && eb.x == 0.0f && eb.y == 0.0f && eb.z == 0.0f) {
                integrate_piece<Scalar, Mode>(table, piece, cf, cb, acc);
            } else {
                const MediumEnds medium{cf, cb};
                const Vec3f extra[2] = {Vec3f{ef.x, ef.y, ef.z}, Vec3f{eb.x, eb.y, eb.z}};
                integrate_overlap_piece(piece, 1, &medium, acc, extra);
            }
        }
        if (s == next_f) next_f = next_control_fraction(tf, f0, f_end, jf);
        if (s == next_g) next_g = next_control_fraction(emission, g0, g_end, jg);
        s_prev = s;
    }
    // Only the cursors' values are read on this path (each piece finds its own intervals).
    cursor.f = f_end;
    ecursor.f = g_end;
}

}  // namespace tetvol
