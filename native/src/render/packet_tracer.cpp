// SPDX-License-Identifier: GPL-3.0-or-later
//
// Compiled with -mavx2 on x86 (see CMakeLists.txt); elsewhere, or without the
// flag, it reports itself unavailable and the scalar renderer runs.
#include "packet_tracer.h"

#if defined(__AVX2__)

#include <cstring>

#include "../kernels/lanes_avx2.h"
#include "../kernels/lanes_pair.h"

namespace tetvol {

namespace {

// Lane k of a packet's state from one ray's (set_*) and back (get_*), field by
// field by each struct's list (TETVOL_*_FIELDS beside the structs).
#define TETVOL_SET_FIELD_(kind, name) set_##kind(lanes.name, k, one.name);
#define TETVOL_GET_FIELD_(kind, name) one.name = get_##kind(lanes.name, k);

// (kind lane: set_lane is the lanes' own.)
template <class F>
auto get_lane(const F& lanes, int k) {
    return lane(lanes, k);
}

template <class V3>
void set_vec3(V3& lanes, int k, const Vec3f& one) {
    set_lane(lanes.x, k, one.x);
    set_lane(lanes.y, k, one.y);
    set_lane(lanes.z, k, one.z);
}

template <class V4>
void set_vec4(V4& lanes, int k, const Vec4f& one) {
    set_lane(lanes.x, k, one.x);
    set_lane(lanes.y, k, one.y);
    set_lane(lanes.z, k, one.z);
    set_lane(lanes.w, k, one.w);
}

template <class V4>
Vec4f get_vec4(const V4& lanes, int k) {
    return Vec4f{lane(lanes.x, k), lane(lanes.y, k), lane(lanes.z, k), lane(lanes.w, k)};
}

// set_NAME(lanes, k, one) and get_NAME(lanes, k, one) for a struct of lanes and its one-ray form.
#define TETVOL_LANE_ACCESSORS_(NAME, LANES, ONE, LIST)             \
    template <class L>                                            \
    void set_##NAME(LANES<L>& lanes, int k, const ONE& one) {     \
        LIST(TETVOL_SET_FIELD_)                                   \
    }                                                             \
    template <class L>                                            \
    void get_##NAME(const LANES<L>& lanes, int k, ONE& one) {     \
        LIST(TETVOL_GET_FIELD_)                                   \
    }

TETVOL_LANE_ACCESSORS_(vertex, ProjVertexT, ProjVertex, TETVOL_PROJ_VERTEX_FIELDS)
// Vertices also by value (they are read in expressions).
template <class L>
ProjVertex get_vertex(const ProjVertexT<L>& lanes, int k) {
    ProjVertex one;
    get_vertex(lanes, k, one);
    return one;
}
TETVOL_LANE_ACCESSORS_(walk, WalkStateT, WalkState, TETVOL_WALK_STATE_FIELDS)
TETVOL_LANE_ACCESSORS_(frame, RayFrameT, RayFrame, TETVOL_RAY_FRAME_FIELDS)
TETVOL_LANE_ACCESSORS_(radiance, RadianceT, Radiance, TETVOL_RADIANCE_FIELDS)
// A cursor's interval in lane k (its index, bounds and the interval's affine pieces; not its value).
TETVOL_LANE_ACCESSORS_(interval, TfCursorT, TfCursor, TETVOL_TF_INTERVAL_FIELDS)
TETVOL_LANE_ACCESSORS_(moments, CornerMomentsT, CornerMoments, TETVOL_CORNER_MOMENT_FIELDS)

// Radiance also by value (it is read in expressions), as vertices are.
template <class L>
Radiance get_radiance(const RadianceT<L>& lanes, int k) {
    Radiance one;
    get_radiance(lanes, k, one);
    return one;
}

// L::width rays in SoA form, and each lane's scalar tracer, which holds what
// the packet does not: parameters, clip distances, counters, isosurface state.
template <class L, IntegrationMode Mode>
struct Packet {
    static constexpr int W = L::width;
    using F = typename L::F;
    using I = typename L::I;
    using M = typename L::M;
    RayFrameT<L> frame;
    WalkStateT<L> walks[2];  // the current state and the next one, swapped each step
    int current = 0;
    RadianceT<L> acc;
    TfCursorT<L> cursor;
    // A grid's trilinear cells: the field's value where the last step ended
    // (the cursor's position, which the linear step does not need to keep),
    // and whether that step was a trilinear one, which carries it.
    F tri_f;
    M tri_carry;
    CornerMomentsT<L> tri_in;  // the entry's moments: the last step's exit's, or the scalar tracer's entry's
    // An emission field (kernels/emission_integral.h): its value at the entry, and the interval of its
    // function E holding it (the packet's own bookkeeping: the scalar tracer locates E per piece).
    F g_in;
    TfCursorT<L> ecursor;
    F g_tri;  // in a grid's trilinear cells: the emission field's trilinear value, carried as tri_f is
    F t_far;
    I steps, degenerate;
    M active;
    int64_t pixel[W];
    int32_t position[W];  // the lane's sample's place in its TileSamples (for its carry)
    RayTracer<Mode> ray[W];

    // Loads lane k from its scalar tracer ray[k].
    void insert(int k, int64_t px) {
        const RayTracer<Mode>& tracer = ray[k];
        pixel[k] = px;
        set_frame(frame, k, tracer.frame);
        const WalkState& w = tracer.walk;
        set_walk(walks[current], k, w);
        set_radiance(acc, k, tracer.integ.acc);
        const TfCursor& c = tracer.integ.cursor;
        set_interval(cursor, k, c);
        set_lane(tri_f, k, c.f);
        set_lane(tri_carry, k, tracer.integ.trilinear_carry);
        if (tracer.mesh->trilinear_tets > 0) {
            // The same weights and order as the exit that led here, so the same bits.
            float t, f, bary[3];
            face_point(w.a, w.b, w.c, w.e_ab, w.e_bc, w.e_ca, t, f, bary);
            CornerMoments in;
            in.add(w.a.id, bary[0]);
            in.add(w.b.id, bary[1]);
            in.add(w.c.id, bary[2]);
            set_moments(tri_in, k, in);
        }
        const RenderParams& p = *tracer.params;
        if (p.emission.n > 0) {
            // The value the scalar tracer's next step would take at this entry (emission_ends), and the
            // intervals holding both fields' values (its cursor's interval is not kept on this path).
            const float g0 = emission_at_entry(*tracer.mesh, w);
            set_lane(g_in, k, g0);
            // In trilinear cells the scalar tracer keeps both cursors (and carries the emission's value);
            // on linear tets it locates per piece, and the packet takes the entry's intervals.
            const bool in_cell = w.tet < tracer.mesh->trilinear_tets && tracer.integ.trilinear_carry;
            set_lane(g_tri, k, tracer.integ.ecursor.f);
            set_interval(ecursor, k, tf_locate(p.emission, in_cell ? tracer.integ.ecursor.f : g0));
            if (w.tet >= tracer.mesh->trilinear_tets) set_interval(cursor, k, tf_locate(p.tf, w.f_in));
        }
        set_lane(t_far, k, tracer.integ.t_far);
        set_lane(steps, k, static_cast<int32_t>(tracer.steps));
        set_lane(degenerate, k, static_cast<int32_t>(tracer.degenerate));
        set_lane(active, k, true);
    }

    // Writes lane k's state back into its scalar tracer and takes it out.
    RayTracer<Mode>& extract(int k) {
        RayTracer<Mode>& tracer = ray[k];
        WalkState& w = tracer.walk;
        get_walk(walks[current], k, w);
        tracer.integ.acc = get_radiance(acc, k);
        TfCursor& c = tracer.integ.cursor;
        get_interval(cursor, k, c);
        // The packet does not keep the cursor's position on a linear mesh: in
        // stride it is always the entry scalar, and the colour there follows
        // from it exactly as the scalar tracer computes it. In a grid's
        // trilinear cells it is the trilinear field's value, carried.
        const bool trilinear = tracer.mesh->trilinear_tets > 0;
        c.f = trilinear ? lane(tri_f, k) : w.f_in;
        c.val = affine4<Scalar>(c.base, c.slope, c.f - c.anchor);
        if (trilinear) tracer.integ.trilinear_carry = (bits(tri_carry) >> k) & 1;
        if (trilinear && tracer.params->emission.n > 0 && tracer.integ.trilinear_carry)
            tracer.integ.ecursor = tf_locate(tracer.params->emission, lane(g_tri, k));
        tracer.steps = static_cast<uint32_t>(lane(steps, k));
        tracer.degenerate = static_cast<uint32_t>(lane(degenerate, k));
        set_lane(active, k, false);
        return tracer;
    }
};

// What one packet step left for the tile loop to do, per lane.
template <class L>
struct StepOutcome {
    typename L::M finished;  // the ray is done: write its pixel
    typename L::M handover;  // the lane's scalar tracer must take the next step
    typename L::M reenter;   // the ray left the mesh and needs a re-entry query
};

// Glowing steps that cross a control value of either function, or are thick: the scalar rule's pieces
// (EmittingPieces), taken one per lane at a time and integrated in lanes, the thick ones lane by lane;
// each lane's cursors end where the scalar rule leaves them.
template <class L, IntegrationMode Mode>
TETVOL_NOINLINE void integrate_emitting_lanes(const RenderParams& p, typename L::F len, typename L::F f0,
                                              typename L::F f1, typename L::F g0, typename L::F g1,
                                              typename L::M lanes, Packet<L, Mode>& pk) {
    using F = typename L::F;
    EmittingPieces pieces[L::width];
    const int all = bits(lanes);
    for (int rest = all; rest; rest &= rest - 1) {
        const int k = __builtin_ctz(rest);
        pieces[k].start(p.tf, p.emission, lane(len, k), lane(f0, k), lane(f1, k), lane(g0, k), lane(g1, k),
                        lane(pk.cursor.idx, k), lane(pk.ecursor.idx, k));
    }
    EmittingPiece one[L::width];
    for (int live = all; live;) {
        F length(0.0f), flag(0.0f);
        Vec4T<L> cf{flag, flag, flag, flag}, cb = cf, ef = cf, eb = cf;
        for (int rest = live; rest; rest &= rest - 1) {
            const int k = __builtin_ctz(rest);
            if (!pieces[k].next(one[k])) {
                live &= ~(1 << k);
                continue;
            }
            set_lane(flag, k, 1.0f);
            set_lane(length, k, one[k].length);
            set_vec4(cf, k, one[k].cf);
            set_vec4(cb, k, one[k].cb);
            set_vec4(ef, k, one[k].ef);
            set_vec4(eb, k, one[k].eb);
        }
        if (!live) break;
        const typename L::M thick =
            integrate_emitting_piece<L, Mode>(p.integration.psi, length, cf, cb, ef, eb, pk.acc, flag > F(0.0f));
        for (int rest = bits(thick); rest; rest &= rest - 1) {
            const int k = __builtin_ctz(rest);
            Radiance r = get_radiance(pk.acc, k);
            integrate_emitting_thick(one[k], r);
            set_radiance(pk.acc, k, r);
        }
    }
    for (int rest = all; rest; rest &= rest - 1) {
        const int k = __builtin_ctz(rest);
        TfCursor c, e;
        pieces[k].finish(c, e);
        set_interval(pk.cursor, k, c);
        set_interval(pk.ecursor, k, e);
    }
}

// Emits: the volume has an emission field (a separate instantiation: the emission lanes cost the
// other volumes' steps registers even where their branches are not taken, 6 % on the smoke frame).
template <class L, IntegrationMode Mode, bool Emits>
StepOutcome<L> packet_step(Packet<L, Mode>& pk, const MeshView& m, const RenderParams& p) {
    using F = typename L::F;
    using I = typename L::I;
    using M = typename L::M;
    WalkStateT<L>& s = pk.walks[pk.current];
    WalkStateT<L>& next = pk.walks[pk.current ^ 1];
    WalkExitT<L> x;
    walk_exit<L>(s, x, next);
    const M act = pk.active;
    const M no_lanes = F(0.0f) != F(0.0f);
    const M degenerate = act & x.degenerate;
    if (any(degenerate)) pk.degenerate = pk.degenerate + select(degenerate, I(1), I(0));
    // An emission field's value at the exit, as the scalar tracer's emission_ends takes it (the entry's
    // is the last exit's, the same weights in the same order).
    constexpr bool emits = Emits;
    F g_out(0.0f);
    if (emits) {
        const float* g = reinterpret_cast<const float*>(m.emission_verts) + 3;
        const F gn = load_float(g, s.n.id * I(4)), gu = load_float(g, next.b.id * I(4));
        const F gv = load_float(g, next.c.id * I(4));
        const M proper = abs_lanes(x.w_apex) + abs_lanes(x.w_u) + abs_lanes(x.w_v) < F(1e30f);
        g_out = select(proper, face_value(gn, gu, gv, x.w_apex, x.w_u, x.w_v), pk.g_in);
    }
    // Steps the packet does not take: clipped at the far distance, at the step
    // cap, or crossing an isovalue.
    M event = (x.t_out >= pk.t_far) | !(pk.steps < I(p.max_steps));
    for (int32_t q = 0; q < p.iso.n; ++q) event = event | crosses_isovalue<L>(s.f_in, x.f_out, F(p.iso.values[q]));
    // A grid's trilinear cells (kernels/trilinear_segment.h): the step's cubic;
    // a lane whose bounds leave the cursor's interval or hold an isovalue, or
    // that enters a trilinear cell from a linear tet or the other way round,
    // is the scalar tracer's.
    const bool trilinear_mesh = m.trilinear_tets > 0;
    M tri = no_lanes;
    CubicT<L> cubic;
    CornerMomentsT<L> tri_out;  // the exit's moments, the next step's entry's
    M tri_crossing = no_lanes;
    F f_end(0.0f), g_end(0.0f);
    CubicT<L> gcubic;  // the emission field's, with one
    if (trilinear_mesh) {
        tri = act & (s.tet < I(m.trilinear_tets));
        const CornerMomentsT<L>& in = pk.tri_in;
        CornerMomentsT<L> out;
        out.add(s.n.id, x.w_apex);
        out.add(next.b.id, x.w_u);
        out.add(next.c.id, x.w_v);
        const M proper_out = abs_lanes(x.w_apex) + abs_lanes(x.w_u) + abs_lanes(x.w_v) < F(1e30f);
        out.x = select(proper_out, out.x, in.x);
        out.y = select(proper_out, out.y, in.y);
        out.z = select(proper_out, out.z, in.z);
        out.xy = select(proper_out, out.xy, in.xy);
        out.yz = select(proper_out, out.yz, in.yz);
        out.xz = select(proper_out, out.xz, in.xz);
        out.xyz = select(proper_out, out.xyz, in.xyz);
        tri_out = out;
        const I cell = m.tet_cell ? load_int(m.tet_cell, select(tri, s.tet, I(0)))
                                  : divide_index(select(tri, s.tet, I(0)), m.tets_per_cell);
        F d4[4];
        load4(reinterpret_cast<const float*>(m.cell_bubble), cell, d4);
        const Vec4T<L> d{d4[0], d4[1], d4[2], d4[3]};
        f_end = x.f_out + bubble_at<L>(d, out);
        // The field's value where the step starts: carried from the last trilinear step, else (the
        // ray's first step in this volume, or its first after a linear tet) the cell's own there,
        // which must then lie on the cursor's interval (the scalar tracer's tf_jump keeps it so).
        const F f_start = select(pk.tri_carry, pk.tri_f, s.f_in + bubble_at<L>(d, in));
        const M jumps = p.tf.n > 0 ? M(and_not(tri, pk.tri_carry) & !((pk.cursor.lo <= f_start) &
                                                                      (f_start < pk.cursor.hi)))
                                   : no_lanes;
        cubic = step_cubic<L>(d, in, out, s.f_in, x.f_out, f_start, f_end);
        // Whether the step's range stays on the cursor's interval, and whether it holds an isovalue.
        auto on_interval = [&](const F& lo, const F& hi) {
            return p.tf.n > 0 ? M((pk.cursor.lo <= lo) & (hi < pk.cursor.hi)) : act;
        };
        auto holds_isovalue = [&](const F& lo, const F& hi) {
            M in = no_lanes;
            for (int32_t q = 0; q < p.iso.n; ++q) {
                const F c(p.iso.values[q]);
                in = in | ((lo <= c) & (c <= hi));
            }
            return in;
        };
        F lo, hi;
        cubic.bounds01(lo, hi);
        M stays = on_interval(lo, hi), iso_in = holds_isovalue(lo, hi);
        if (any(tri & (iso_in | !stays))) {  // where the hull is wide, the cubic's own range (as the scalar tracer)
            cubic_range01<L>(cubic, f_end, lo, hi);
            const M hull_plain = stays & !iso_in;
            stays = select(hull_plain, stays, on_interval(lo, hi));
            iso_in = select(hull_plain, iso_in, holds_isovalue(lo, hi));
        }
        if (emits) {
            // The emission field's cubic, as the scalar tracer's segment_trilinear makes it; its hull must stay
            // on the emission's interval too. A lane's first step into trilinear cells is the scalar tracer's.
            F e4[4];
            load4(reinterpret_cast<const float*>(m.emission_cell_bubble), cell, e4);
            const Vec4T<L> dg{e4[0], e4[1], e4[2], e4[3]};
            const F g_start = select(pk.tri_carry, pk.g_tri, pk.g_in + bubble_at<L>(dg, in));
            g_end = g_out + bubble_at<L>(dg, out);
            gcubic = step_cubic<L>(dg, in, out, pk.g_in, g_out, g_start, g_end);
            F glo, ghi;
            gcubic.bounds01(glo, ghi);
            stays = stays & (pk.ecursor.lo <= glo) & (ghi < pk.ecursor.hi);
            event = event | and_not(tri, pk.tri_carry);
        }
        tri_crossing = tri & !stays & !iso_in;  // cut at control values inside the packet, by the scalar rule
        event = event | (tri & iso_in) | jumps | and_not(act & (pk.tri_f != s.f_in), tri);
    }
    event = event & act;
    const M go = and_not(act, event);
    // Lanes the scalar tracer takes over leave now, with their state as it was
    // before this step; the advance below does not preserve it.
    for (int lanes = bits(event); lanes; lanes &= lanes - 1) pk.extract(__builtin_ctz(lanes));
    if (p.tf.n > 0) {
        TfCursorT<L>& cur = pk.cursor;
        const F len = x.t_out - s.t_in;
        // (A cell field has f_in = f_out, so this also says its jump at the entry face stays on the interval.)
        M inside = (cur.lo <= x.f_out) & (x.f_out < cur.hi);
        // The colour and extinction at entry are recomputed rather than
        // carried: the same bits the scalar tracer keeps in its cursor, and
        // four loads, stores and selects fewer per step.
        const Vec4T<L> front = affine4<L>(cur.base, cur.slope, s.f_in - cur.anchor);
        const Vec4T<L> back = affine4<L>(cur.base, cur.slope, x.f_out - cur.anchor);
        M thick_glowing = no_lanes;
        if (emits) {
            // Both fields on one interval each: the step is one piece of the scalar tracer's rule
            // (integrate_emitting_piece), thin ones in lanes; a thick glowing one, and any step that crosses
            // a control value of either function, goes through the rule's pieces below.
            // (Skipped where every lane is in a trilinear cell, as on a grid's Final mesh: the masked
            // call changes nothing there.)
            TfCursorT<L>& ec = pk.ecursor;
            inside = inside & (ec.lo <= g_out) & (g_out < ec.hi);
            const M linear = and_not(go & inside, tri);
            if (any(linear)) {
                const Vec4T<L> ef = affine4<L>(ec.base, ec.slope, pk.g_in - ec.anchor);
                const Vec4T<L> eb = affine4<L>(ec.base, ec.slope, g_out - ec.anchor);
                thick_glowing = integrate_emitting_piece<L, Mode>(p.integration.psi, len, front, back, ef, eb, pk.acc,
                                                                  linear);
            }
        } else {
            const M linear = and_not(go & inside, tri);
            if (any(linear))
                integrate_piece<L, Mode>(p.integration.psi, select(linear, len, F(0.0f)), front, back, pk.acc);
        }
        if (trilinear_mesh) {
            // Trilinear steps: thin ones in lanes, the others through the scalar rule, lane by lane.
            const FunctionPieceT<L> piece = function_piece<L>(cur);
            F t[4];
            const F total = cubic_extinction<L>(piece, cubic, F(1.0f), len, t);
            const M on = and_not(go & tri & (len > F(0.0f)), tri_crossing);
            const M thin = total <= F(0.25f);
            if constexpr (emits) {
                const FunctionPieceT<L> light = function_piece<L>(pk.ecursor);
                integrate_thin_cubic<L>(piece, cubic, t, F(1.0f), len, total, pk.acc, on & thin, &light, &gcubic);
            } else {
                integrate_thin_cubic<L>(piece, cubic, t, F(1.0f), len, total, pk.acc, on & thin);
            }
            for (int crossing = bits(go & tri_crossing); crossing; crossing &= crossing - 1) {
                const int k = __builtin_ctz(crossing);
                const Cubic fc{lane(cubic.c0, k), lane(cubic.c1, k), lane(cubic.c2, k), lane(cubic.c3, k)};
                const float end = lane(f_end, k), g = lane(g_end, k);
                const Cubic gc{lane(gcubic.c0, k), lane(gcubic.c1, k), lane(gcubic.c2, k), lane(gcubic.c3, k)};
                Radiance r = get_radiance(pk.acc, k);
                integrate_trilinear_cut(p.tf, p.emission, 0, nullptr, fc, emits ? &gc : nullptr, end, g, lane(len, k),
                                        0.0f, 1.0f, p.early_termination, r, [](int32_t, float) { return false; });
                set_interval(cur, k, tf_locate(p.tf, end));
                if (emits) set_interval(pk.ecursor, k, tf_locate(p.emission, g));
                set_radiance(pk.acc, k, r);
            }
            M thick_lanes = and_not(on, thin);
            if (emits && any(thick_lanes)) {  // glowing steps of one sub-piece in lanes (integrate_cubic_emitting)
                const FunctionPieceT<L> light = function_piece<L>(pk.ecursor);
                thick_lanes = and_not(thick_lanes, integrate_cubic_emitting<L>(piece, cubic, light, gcubic, len,
                                                                               pk.acc, thick_lanes));
            }
            for (int thick = bits(thick_lanes); thick; thick &= thick - 1) {
                const int k = __builtin_ctz(thick);
                CubicPieceInput one;
                one.tf = FunctionPiece{get_vec4(piece.base, k), get_vec4(piece.slope, k), lane(piece.anchor, k)};
                one.f = Cubic{lane(cubic.c0, k), lane(cubic.c1, k), lane(cubic.c2, k), lane(cubic.c3, k)};
                if (emits) {
                    one.emits = true;
                    one.emission = FunctionPiece{get_vec4(pk.ecursor.base, k), get_vec4(pk.ecursor.slope, k),
                                                 lane(pk.ecursor.anchor, k)};
                    one.g = Cubic{lane(gcubic.c0, k), lane(gcubic.c1, k), lane(gcubic.c2, k), lane(gcubic.c3, k)};
                }
                Radiance r = get_radiance(pk.acc, k);
                integrate_cubic_piece(one, 1.0f, lane(len, k), r);
                set_radiance(pk.acc, k, r);
            }
        }
        // With an emission field, steps that cross a control value of either function or are thick and
        // glow: the scalar tracer's rule, its pieces in lanes, which leaves both fields' intervals at the exit.
        if (emits) {
            const M slow_lanes = and_not(and_not(go, inside), tri) | thick_glowing;
            if (any(slow_lanes))
                integrate_emitting_lanes<L, Mode>(p, len, s.f_in, x.f_out, pk.g_in, g_out, slow_lanes, pk);
        }
        // Lanes whose scalar crosses a control value: the scalar piece loop.
        int crossing = emits ? 0 : bits(and_not(and_not(go, inside), tri));
        while (crossing) {
            const int k = __builtin_ctz(crossing);
            crossing &= crossing - 1;
            // integrate_crossing starts from the cursor's index, value and
            // colour and sets the whole interval anew.
            TfCursor c;
            Radiance r = get_radiance(pk.acc, k);
            if (m.cell_values) {
                // A cell field jumped to another interval at the entry face (tf_jump, as the scalar tracer).
                c = tf_locate(p.tf, lane(s.f_in, k));
                integrate_range<Mode>(p.tf, p.integration.psi, lane(len, k), lane(x.f_out, k), c, r);
            } else {
                c.idx = lane(cur.idx, k);
                c.f = lane(s.f_in, k);
                c.val = get_vec4(front, k);
                integrate_crossing<Mode>(p.tf, p.integration.psi, lane(len, k), lane(x.f_out, k), c, r);
            }
            set_interval(cur, k, c);
            set_radiance(pk.acc, k, r);
        }
    }
    if (emits) {
        pk.g_in = select(go, g_out, pk.g_in);
        if (trilinear_mesh) pk.g_tri = select(go & tri, g_end, pk.g_tri);
    }
    if (trilinear_mesh) {
        pk.tri_f = select(go, select(tri, f_end, x.f_out), pk.tri_f);
        pk.tri_carry = select(go, tri, pk.tri_carry);
        pk.tri_in = tri_out;
    }
    const M done = go & ((F(1.0f) - pk.acc.transmittance) >= F(p.early_termination));
    const M move = and_not(go, done);
    const AdvanceResultT<L> adv = walk_advance<L>(m, pk.frame, x, s, next, move);
    pk.current ^= 1;
    pk.steps = add_mask(pk.steps, go);
    StepOutcome<L> out;
    out.finished = done | (adv.left & adv.final_exit);
    out.handover = event;
    out.reenter = and_not(adv.left, adv.final_exit);
    return out;
}

// Where a ray's walk goes: into the film (a frame), or into depth profiles (render/depth_profiles.h),
// which are told every step.
struct FilmSink {
    static constexpr bool records = false;
    const FramePlan& plan;
    TileSamples& rays;
    RayCounters& counters;
    void begin(int32_t, double) {}
    void seen(int32_t, double, double, float, double) {}
    template <class Tracer>
    void finish(int32_t position, int64_t pixel, const Tracer& tracer) {
        finish_sample(plan, rays, position, pixel, tracer, tracer.integ.dir, counters);
    }
};

struct ProfileSink {
    static constexpr bool records = true;
    DepthProfiles& profiles;
    RayCounters& counters;
    void begin(int32_t position, double far) { profiles.begin(position, far); }
    void seen(int32_t position, double t_in, double t_out, float depth_out, double hit) {
        profiles.seen(position, t_in, t_out, depth_out, hit);
    }
    template <class Tracer>
    void finish(int32_t position, int64_t, const Tracer& tracer) {
        profiles.finish(position);
        tracer.count(counters);
    }
};

template <class L, IntegrationMode Mode, bool Emits, class Sink>
void render_volume_impl(const FramePlan& plan, const InstanceView& volume, TileSamples& rays, RayCounters& counters,
                        Sink& sink) {
    constexpr int W = L::width;
    const CameraView& cam = plan.camera;
    const MeshView& view = volume.mesh;
    const RenderParams& params = volume.params;
    Packet<L, Mode> pk;
    // Idle lanes still run the step's loads: give them a valid tet.
    std::memset(static_cast<void*>(pk.walks), 0, sizeof(pk.walks));
    pk.active = typename L::F(0.0f) != typename L::F(0.0f);
    auto write = [&](int k, int64_t pixel, const RayTracer<Mode>& tracer) { sink.finish(pk.position[k], pixel, tracer); };
    // One step of lane k's ray in its scalar tracer, told to the sink.
    auto scalar_step = [&](int k) {
        RayTracer<Mode>& tracer = pk.ray[k];
        if constexpr (Sink::records) {
            const double shift = tracer.integ.t_shift;
            const int32_t position = pk.position[k];
            return tracer.step([&](float t_in, float t_out) {
                sink.seen(position, t_in + shift, t_out + shift, tracer.integ.acc.optical_depth, tracer.integ.depth);
            });
        } else {
            return tracer.step();
        }
    };
    // Runs lane k's ray in its scalar tracer until it is in stride (then it
    // joins the packet) or done. Tracers stay in place: a copy of one is a
    // few hundred bytes, once per ray and per hand-over.
    auto settle = [&](int k, int64_t pixel) {
        RayTracer<Mode>& tracer = pk.ray[k];
        while (tracer.active && !tracer.in_stride() && scalar_step(k)) {
        }
        if (tracer.in_stride()) {
            pk.insert(k, pixel);
            return true;
        }
        write(k, pixel, tracer);
        return false;
    };
    auto fill = [&](int k) {
        int64_t pixel;
        Vec3d origin, dir;
        while (rays.next_ray(pixel, origin, dir)) {
            pk.ray[k].begin(view, params, cam.projection, volume.frame.ray(origin, dir), to_float(dir), cam.near_dist,
                            ray_far(cam, pixel), rays.hint);
            pk.position[k] = rays.position();
            sink.begin(pk.position[k], ray_far(cam, pixel));
            carry_in(rays, pk.position[k], pk.ray[k]);
            if (settle(k, pixel)) return;
        }
    };
    for (int k = 0; k < W; ++k) fill(k);
    while (any(pk.active)) {
        const int live_lanes = bits(pk.active);
        const int live = __builtin_popcount(live_lanes);
        const StepOutcome<L> out = packet_step<L, Mode, Emits>(pk, view, params);
        counters.packet_steps += static_cast<uint64_t>(live - __builtin_popcount(bits(out.handover)));  // lanes that stepped
        if constexpr (Sink::records) {
            // The lanes that stepped (not handed over): from the state before the step to its exit.
            const WalkStateT<L>& before = pk.walks[pk.current ^ 1];
            const WalkStateT<L>& after = pk.walks[pk.current];
            for (int stepped = live_lanes & ~bits(out.handover); stepped; stepped &= stepped - 1) {
                const int k = __builtin_ctz(stepped);
                const double shift = pk.ray[k].integ.t_shift;
                sink.seen(pk.position[k], lane(before.t_in, k) + shift, lane(after.t_in, k) + shift,
                          lane(pk.acc.optical_depth, k), INFINITY);
            }
        }
        int finished = bits(out.finished);
        while (finished) {
            const int k = __builtin_ctz(finished);
            finished &= finished - 1;
            RayTracer<Mode>& tracer = pk.extract(k);
            tracer.active = false;
            write(k, pk.pixel[k], tracer);
            fill(k);
        }
        int handover = bits(out.handover | out.reenter);
        const int reenter = bits(out.reenter);
        while (handover) {
            const int k = __builtin_ctz(handover);
            handover &= handover - 1;
            const int64_t pixel = pk.pixel[k];
            const bool reentering = (reenter >> k) & 1;
            // Event lanes were taken out during the step, re-entering ones are now.
            RayTracer<Mode>& tracer = reentering ? pk.extract(k) : pk.ray[k];
            const bool go_on = reentering ? tracer.reenter(tracer.walk.t_in) : scalar_step(k);
            if (!go_on) tracer.active = false;
            if (!settle(k, pixel)) fill(k);
        }
    }
}

// Two interleaved groups of eight: 710 against 736 ms for one group on the
// 1M-tet benchmark frame (one core), see kernels/lanes_pair.h.
using PacketLanes = LanePair<Avx2>;

}  // namespace

bool packet_tracer_available() { return __builtin_cpu_supports("avx2"); }

template <class Sink>
void trace_volume_packet(const FramePlan& plan, const InstanceView& v, TileSamples& samples, RayCounters& counters,
                         Sink& sink) {
    if (plan.mode == IntegrationMode::Exact)
        v.params.emission.n > 0
            ? render_volume_impl<PacketLanes, IntegrationMode::Exact, true>(plan, v, samples, counters, sink)
            : render_volume_impl<PacketLanes, IntegrationMode::Exact, false>(plan, v, samples, counters, sink);
    else if (v.params.emission.n > 0)
        render_volume_impl<PacketLanes, IntegrationMode::PreIntegrated, true>(plan, v, samples, counters, sink);
    else
        render_volume_impl<PacketLanes, IntegrationMode::PreIntegrated, false>(plan, v, samples, counters, sink);
}

void render_volume_packet(const FramePlan& plan, const InstanceView& v, TileSamples& samples, RayCounters& counters) {
    FilmSink sink{plan, samples, counters};
    trace_volume_packet(plan, v, samples, counters, sink);
}

void profile_volume_packet(const FramePlan& plan, const InstanceView& v, TileSamples& samples,
                           DepthProfiles& profiles, RayCounters& counters) {
    ProfileSink sink{profiles, counters};
    trace_volume_packet(plan, v, samples, counters, sink);
}

}  // namespace tetvol

#else  // no AVX2 at compile time

namespace tetvol {

bool packet_tracer_available() { return false; }

void render_volume_packet(const FramePlan&, const InstanceView&, TileSamples&, RayCounters&) {}

void profile_volume_packet(const FramePlan&, const InstanceView&, TileSamples&, DepthProfiles&, RayCounters&) {}

}  // namespace tetvol

#endif
