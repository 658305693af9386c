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

// The number of control values <= f, the interval tf_interval_of finds, from
// `guess`: taken when it holds f (a cursor carried from the last step), else
// searched.
TETVOL_HD inline int32_t tf_interval_near(const TfView& tf, float f, int32_t guess) {
    if (guess >= 0 && guess <= tf.n && (guess == 0 || tf.values[guess - 1] <= f) &&
        (guess == tf.n || f < tf.values[guess]))
        return guess;
    return tf_interval_of(tf, f);
}

// The same moved from idx, the interval of a nearby value: along a piece the
// value moves monotonically across few control values, so a walk from the
// last piece's interval is shorter than a search. Equals tf_interval_of for
// finite f from any idx in [0, n] (the values are sorted).
TETVOL_HD inline int32_t tf_interval_walk(const TfView& tf, float f, int32_t idx) {
    if (!(f == f)) return tf_interval_of(tf, f);
    while (idx < tf.n && tf.values[idx] <= f) ++idx;
    while (idx > 0 && tf.values[idx - 1] > f) --idx;
    return idx;
}

// Where the scan for control values strictly between v0 and v1 starts, given
// idx, the interval of v0: rising, the first value > v0 (idx itself); falling,
// the last value < v0.
TETVOL_HD inline int32_t first_control_index(const TfView& tf, float v0, float v1, int32_t idx) {
    if (v1 >= v0) return idx;
    int32_t j = idx - 1;
    while (j >= 0 && tf.values[j] >= v0) --j;
    return j;
}
TETVOL_HD inline int32_t first_control_index(const TfView& tf, float v0, float v1) {
    return first_control_index(tf, v0, v1, tf_interval_of(tf, v0));
}

// The next control value of `tf` strictly between v0 and v1 in the direction
// of travel after fraction `after`, as a fraction of the way from v0 to v1;
// 2 when there is none. `j` carries the scan's position between calls (start
// it with first_control_index).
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

// The cursor on interval idx at value f (tf_locate's result when idx is f's interval).
TETVOL_HD inline void tf_place(const TfView& tf, int32_t idx, float f, TfCursor& c) {
    tf_select_interval(tf, idx, c);
    c.f = f;
    c.val = affine4<Scalar>(c.base, c.slope, f - c.anchor);
}

// One piece of a glowing step: its length, and colour/extinction (c) and
// emission (e) at its front and back.
struct EmittingPiece {
    float length;
    Vec4f cf, cb, ef, eb;
};

// A step over which f goes linearly from f0 to f_end and g from g0 to g_end,
// cut wherever f crosses a control value of the transfer function or g one of
// the emission's, handed out piece by piece (so that the packet tracer can
// integrate the pieces of several rays in lanes). hint_f and hint_g: the
// intervals of f0 and g0 if known (taken where they hold them).
class EmittingPieces {
public:
    TETVOL_HD void start(const TfView& tf, const TfView& emission, float length, float f0, float f_end, float g0,
                         float g_end, int32_t hint_f, int32_t hint_g) {
        tf_ = &tf;
        em_ = &emission;
        length_ = length;
        f0_ = f0;
        f_end_ = f_end;
        g0_ = g0;
        g_end_ = g_end;
        df_ = f_end - f0;
        dg_ = g_end - g0;
        kf_ = tf_interval_near(tf, f0, hint_f);
        kg_ = tf_interval_near(emission, g0, hint_g);
        jf_ = first_control_index(tf, f0, f_end, kf_);
        jg_ = first_control_index(emission, g0, g_end, kg_);
        next_f_ = next_control_fraction(tf, f0, f_end, jf_);
        next_g_ = next_control_fraction(emission, g0, g_end, jg_);
        s_prev_ = 0.0f;
    }

    // The next piece of positive length, or false when the step is done.
    TETVOL_HD bool next(EmittingPiece& out) {
        while (s_prev_ < 1.0f) {
            float s = next_f_ < next_g_ ? next_f_ : next_g_;
            s = s < 1.0f ? s : 1.0f;
            const bool emit = s > s_prev_;
            if (emit) {
                const float mid = 0.5f * (s_prev_ + s);
                const float fa = s_prev_ == 0.0f ? f0_ : f0_ + s_prev_ * df_, fb = s == 1.0f ? f_end_ : f0_ + s * df_;
                const float ga = s_prev_ == 0.0f ? g0_ : g0_ + s_prev_ * dg_, gb = s == 1.0f ? g_end_ : g0_ + s * dg_;
                // One interval per function for the piece: the one holding its middle.
                kf_ = tf_interval_walk(*tf_, f0_ + mid * df_, kf_);
                kg_ = tf_interval_walk(*em_, g0_ + mid * dg_, kg_);
                TfCursor in_tf, in_em;
                tf_select_interval(*tf_, kf_, in_tf);
                tf_select_interval(*em_, kg_, in_em);
                out.cf = affine4<Scalar>(in_tf.base, in_tf.slope, fa - in_tf.anchor);
                out.cb = affine4<Scalar>(in_tf.base, in_tf.slope, fb - in_tf.anchor);
                out.ef = affine4<Scalar>(in_em.base, in_em.slope, ga - in_em.anchor);
                out.eb = affine4<Scalar>(in_em.base, in_em.slope, gb - in_em.anchor);
                out.length = length_ * (s - s_prev_);
            }
            if (s == next_f_) next_f_ = next_control_fraction(*tf_, f0_, f_end_, jf_);
            if (s == next_g_) next_g_ = next_control_fraction(*em_, g0_, g_end_, jg_);
            s_prev_ = s;
            if (emit) return true;
        }
        return false;
    }

    // Both cursors as tf_locate gives them at the step's end values.
    TETVOL_HD void finish(TfCursor& cursor, TfCursor& ecursor) const {
        tf_place(*tf_, tf_interval_walk(*tf_, f_end_, kf_), f_end_, cursor);
        tf_place(*em_, tf_interval_walk(*em_, g_end_, kg_), g_end_, ecursor);
    }

private:
    // Set by start() (not on construction: the packet tracer keeps one per lane on the stack).
    const TfView* tf_;
    const TfView* em_;
    float length_, f0_, f_end_, g0_, g_end_, df_, dg_;
    int32_t kf_, kg_, jf_, jg_;
    float next_f_, next_g_, s_prev_;
};

// Composites one piece per lane where `on`: a thin one (optical depth at most
// 1/2, nearly every piece on a fine mesh) in closed form (integrate_emitting_thin:
// without light from the field it is integrate_piece's thin form, so an emission
// field of zero changes nothing but the pieces' boundaries), a thick one that
// emits nothing from the field by integrate_piece. Returns the thick glowing
// lanes, left for the caller to integrate by integrate_overlap_piece one at a time.
template <class L, IntegrationMode Mode>
TETVOL_HD TETVOL_INLINE typename L::M integrate_emitting_piece(const PsiParams& table, typename L::F length,
                                                               const Vec4T<L>& cf, const Vec4T<L>& cb,
                                                               const Vec4T<L>& ef, const Vec4T<L>& eb,
                                                               RadianceT<L>& acc, typename L::M on) {
    using F = typename L::F;
    const typename L::M thick = and_not(on, integrate_emitting_thin<L>(length, cf, cb, ef, eb, acc, on));
    if (!any(thick)) return thick;
    const F zero(0.0f);
    const typename L::M dark =
        (ef.x == zero) & (ef.y == zero) & (ef.z == zero) & (eb.x == zero) & (eb.y == zero) & (eb.z == zero);
    integrate_piece<L, Mode>(table, select(thick & dark, length, zero), cf, cb, acc);
    return and_not(thick, dark);
}

// integrate_overlap_piece for one medium and the emission of `piece`.
TETVOL_HD inline void integrate_emitting_thick(const EmittingPiece& piece, Radiance& acc) {
    const MediumEnds medium{piece.cf, piece.cb};
    const Vec3f extra[2] = {Vec3f{piece.ef.x, piece.ef.y, piece.ef.z}, Vec3f{piece.eb.x, piece.eb.y, piece.eb.z}};
    integrate_overlap_piece(piece.length, 1, &medium, acc, extra);
}

// Integrates `length` over which f goes linearly from cursor.f to f_end and g
// from ecursor.f to g_end; on return each cursor is what tf_locate gives at its
// end value. The cursors' intervals on entry are hints only (used where they
// hold the start values).
template <IntegrationMode Mode>
TETVOL_HD inline void integrate_range_emitting(const TfView& tf, const TfView& emission, const PsiParams& table,
                                               float length, float f_end, float g_end, TfCursor& cursor,
                                               TfCursor& ecursor, Radiance& acc) {
    EmittingPieces pieces;
    pieces.start(tf, emission, length, cursor.f, f_end, ecursor.f, g_end, cursor.idx, ecursor.idx);
    EmittingPiece piece{};
    while (pieces.next(piece)) {
        if (integrate_emitting_piece<Scalar, Mode>(table, piece.length, piece.cf, piece.cb, piece.ef, piece.eb, acc,
                                                   true))
            integrate_emitting_thick(piece, acc);
    }
    pieces.finish(cursor, ecursor);
}

}  // namespace tetvol
