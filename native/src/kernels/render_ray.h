// SPDX-License-Identifier: GPL-3.0-or-later
//
// Everything that happens to one primary ray: find where it enters the mesh,
// walk tet to tet, integrate the volume and composite isosurfaces front to
// back, leave and re-enter the mesh as often as its shape demands, and stop at
// the far clip distance, at the opacity threshold or at the step cap.
//
// Precision: all geometry is relative to the mesh's local origin (its centre),
// and each ray's origin is moved to where it enters the mesh's bounding box,
// so depths stay small numbers even for distant cameras and far-off meshes.
//
// A ray is given in the mesh's local frame with a direction of any length:
// its parameter t is then whatever the caller measures (world distance for a
// scene instance that moves, rotates or scales the mesh), and every depth,
// clip distance and segment length below is in units of t.
#pragma once

#include <cstdint>

#include "../common/affine.h"
#include "../common/vec.h"
#include "boundary_query.h"
#include "camera.h"
#include "emission_integral.h"
#include "mesh_view.h"
#include "ray_frame.h"
#include "shading.h"
#include "tet_walk.h"
#include "trilinear_segment.h"
#include "volume_integral.h"

namespace tetvol {

struct IsoView {
    int32_t n = 0;
    const float* values = nullptr;       // ascending
    const Vec4f* color_opacity = nullptr;  // r, g, b, opacity
};

enum class NormalMode : int32_t { Smooth = 0, Flat = 1 };

// An early-termination threshold no ray's opacity reaches: every ray runs to its end.
constexpr float kNoEarlyTermination = 2.0f;

struct RenderParams {
    IntegrationParams integration;
    TfView tf;  // tf.n == 0: no volume, isosurfaces only
    // An emission field's E(g) (radiance per unit length in rgbt.xyz; w unused), read from
    // MeshView::emission_verts; n == 0: none (kernels/emission_integral.h).
    TfView emission;
    IsoView iso;
    ShadingParams shading;
    NormalMode normals = NormalMode::Smooth;
    float early_termination = 1.0f;  // a ray stops once its opacity reaches this (kNoEarlyTermination: never)
    int32_t max_steps = 100000;      // per ray, over all the components it visits
    int32_t eye_tet = -1;            // perspective camera inside the mesh: the tet holding the eye
    int32_t eye_tet_verts[4] = {-1, -1, -1, -1};  // its vertices, positively oriented
    NormalMatrix normal_to_world;    // gradients in the mesh frame to world directions
};

struct RayCounters {
    uint64_t steps = 0;
    uint64_t reentries = 0;
    uint64_t cap_hits = 0;
    uint64_t degenerate = 0;
    uint64_t face_tests = 0;
    uint64_t nan_pixels = 0;
    uint64_t dropped_volumes = 0;
    uint64_t packet_steps = 0;  // ray steps the CPU packet tracer took (a packet step of k live lanes counts k)
    uint32_t max_steps = 0;
};

struct PixelOut {
    float rgba[4];
    float depth;
};

// A ray's composited radiance as a pixel sample; NaN (from input the
// validation could not rule out) becomes a counted transparent sample.
TETVOL_HD inline void pixel_out(const Radiance& acc, float depth, PixelOut& out, RayCounters& counters) {
    out.rgba[0] = acc.r;
    out.rgba[1] = acc.g;
    out.rgba[2] = acc.b;
    // Nearly transparent: from the optical depth (RadianceT::optical_depth), where 1 - T has no digits left.
    out.rgba[3] = acc.transmittance > 0.999f ? -expm1f(-acc.optical_depth) : 1.0f - acc.transmittance;
    out.depth = depth;
    for (int k = 0; k < 4; ++k)
        if (!(out.rgba[k] == out.rgba[k])) {
            out.rgba[0] = out.rgba[1] = out.rgba[2] = out.rgba[3] = 0.0f;
            ++counters.nan_pixels;
            break;
        }
}

// A world ray in a mesh's local frame: origin and direction at the ray's speed
// (so t stays the world parameter), the unit direction and the speed.
struct LocalRay {
    Vec3d origin, dir, unit;
    double speed;
    PlaneSides sides;  // the frame's (LocalFrame::sides)
};

// The map from the world into a mesh's local frame, and, when it is a
// similarity (rotation and uniform scale), the speed it gives every unit ray
// (0 otherwise). A unit ray through a similarity whose scale is a power of two
// (every mesh's own frame, a volume scaled by 2^k) keeps its direction's bits,
// so the walk is bit for bit the unscaled one.
//
// `sides`: a ray lying in a structured plane of the mesh (kernels/ray_frame.h)
// goes to the side its world normal points to when that normal's first
// component (x, then y, then z, ignoring rounding-size ones) is positive: the
// side of increasing world x_i for an axis plane of the world, whichever
// way the mesh is turned or mirrored.
struct LocalFrame {
    Affine3d world_to_local;
    double uniform_speed = 0.0;
    PlaneSides sides = 0;

    TETVOL_HD LocalRay ray(const Vec3d& origin, const Vec3d& dir) const {
        LocalRay r;
        r.origin = world_to_local.point(origin);
        r.dir = world_to_local.vector(dir);
        r.speed = uniform_speed > 0.0 ? uniform_speed : length(r.dir);
        r.unit = r.dir * (1.0 / r.speed);
        r.sides = sides;
        return r;
    }
};

// Whether the world normal L^T n of the local plane normal n (L: the linear
// part of world_to_local) points to decreasing x (then y, then z) in the world.
inline bool world_side_is_negative(const Affine3d& world_to_local, const double n[3]) {
    double w[3], size = 0.0;
    for (int c = 0; c < 3; ++c) {
        w[c] = n[0] * world_to_local.m[0][c] + n[1] * world_to_local.m[1][c] + n[2] * world_to_local.m[2][c];
        size = fmax(size, fabs(w[c]));
    }
    for (int c = 0; c < 3; ++c)
        if (fabs(w[c]) > 1e-9 * size) return w[c] < 0.0;
    return false;
}

inline LocalFrame make_local_frame(const Affine3d& world_to_local) {
    LocalFrame f;
    f.world_to_local = world_to_local;
    for (int i = 0; i < 3; ++i) {
        double n[3] = {0.0, 0.0, 0.0};
        n[i] = 1.0;
        if (world_side_is_negative(world_to_local, n)) f.sides |= 1u << i;
        for (int j = i + 1; j < 3; ++j)
            for (int plus = 0; plus < 2; ++plus) {
                double diag[3] = {0.0, 0.0, 0.0};
                diag[i] = 1.0;
                diag[j] = plus ? 1.0 : -1.0;
                if (world_side_is_negative(world_to_local, diag)) f.sides |= 1u << diagonal_side_bit(i, j, plus);
            }
    }
    // L L^T = s^2 I within rounding: a similarity of scale s.
    const double(*m)[4] = world_to_local.m;
    double gram[3][3];
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) gram[i][j] = m[i][0] * m[j][0] + m[i][1] * m[j][1] + m[i][2] * m[j][2];
    const double s2 = gram[0][0];
    bool similar = s2 > 0.0;
    for (int i = 0; i < 3 && similar; ++i)
        for (int j = 0; j < 3 && similar; ++j)
            similar = fabs(gram[i][j] - (i == j ? s2 : 0.0)) <= 1e-13 * s2;
    if (similar) {
        f.uniform_speed = sqrt(s2);
        int e;
        const double mantissa = frexp(f.uniform_speed, &e);
        if (fabs(mantissa - 0.5) < 1e-13) f.uniform_speed = ldexp(1.0, e - 1);
        else if (fabs(mantissa - 1.0) < 1e-13) f.uniform_speed = ldexp(1.0, e);
    }
    return f;
}

// Where the line origin + t dir (mesh frame, any speed) crosses the mesh's
// bounding box, padded by a little more than the walk's tolerances.
TETVOL_HD inline bool ray_box_interval(const MeshView& m, const Vec3d& origin, const Vec3d& dir, double& t_enter,
                                       double& t_exit) {
    const double pad = 1e-4 * m.scale;
    t_enter = -1e300;
    t_exit = 1e300;
    const double o3[3] = {origin.x, origin.y, origin.z}, d3[3] = {dir.x, dir.y, dir.z};
    const double lo3[3] = {m.bounds_lo.x - pad, m.bounds_lo.y - pad, m.bounds_lo.z - pad};
    const double hi3[3] = {m.bounds_hi.x + pad, m.bounds_hi.y + pad, m.bounds_hi.z + pad};
    for (int a = 0; a < 3; ++a) {
        if (d3[a] == 0.0) {
            if (o3[a] < lo3[a] || o3[a] > hi3[a]) return false;
            continue;
        }
        const double inv = 1.0 / d3[a];  // the box is padded: rounding here is harmless
        double t0 = (lo3[a] - o3[a]) * inv, t1 = (hi3[a] - o3[a]) * inv;
        if (t0 > t1) {
            const double tmp = t0;
            t0 = t1;
            t1 = tmp;
        }
        t_enter = t0 > t_enter ? t0 : t_enter;
        t_exit = t1 < t_exit ? t1 : t_exit;
    }
    return t_enter <= t_exit;
}

// Entry face of the tet that holds the ray origin (vertices `ids`, positively
// oriented): the face crossed inwards, with its opposite vertex.
TETVOL_HD inline bool entry_face_of_tet(const MeshView& m, const RayFrame& r, const int32_t ids[4], int32_t& apex,
                                        ProjVertex face[3], float edge[3]) {
    ProjVertex p[4];
    for (int i = 0; i < 4; ++i) p[i] = project_vertex(r, m.verts[ids[i]], ids[i]);
    for (int k = 0; k < 4; ++k) {
        bool inward = true;
        for (int i = 0; i < 3 && inward; ++i) {
            const ProjVertex& a = p[tet_face_vertex(k, i)];
            const ProjVertex& b = p[tet_face_vertex(k, i == 2 ? 0 : i + 1)];
            const EdgeTest<Scalar> test = edge_test<Scalar>(a, b);
            edge[i] = test.value;
            inward = !test.positive;
        }
        if (!inward) continue;
        apex = ids[k];
        for (int i = 0; i < 3; ++i) face[i] = p[tet_face_vertex(k, i)];
        return true;
    }
    return false;
}

// Unit world normal at a hit at fraction s of the current step (entry to
// exit); dir: the ray's unit world direction.
TETVOL_HD inline Vec3f hit_normal(const MeshView& m, const RenderParams& p, const WalkState& w, const WalkExit& x,
                                  float s, Vec3f dir) {
    Vec3f g{0, 0, 0};
    if (p.normals == NormalMode::Smooth && m.grads != nullptr) {
        float in[4], out[4];
        int32_t ids[4];
        walk_barycentrics(w, x, in, out, ids);
        for (int k = 0; k < 4; ++k) g = g + m.grads[ids[k]] * (in[k] + s * (out[k] - in[k]));
    }
    float len2 = dot(g, g);
    if (!(len2 > 1e-30f)) {
        // Flat per-tet gradient from the walk's four vertices:
        // det g = df1 (e2 x e3) + df2 (e3 x e1) + df3 (e1 x e2), det = e1 . (e2 x e3).
        const int32_t ids[4] = {w.a.id, w.b.id, w.c.id, w.n.id};
        const Vec4f v0 = m.verts[ids[0]];
        Vec3f e[3];
        float df[3];
        for (int j = 0; j < 3; ++j) {
            const Vec4f vj = m.verts[ids[j + 1]];
            e[j] = Vec3f{vj.x - v0.x, vj.y - v0.y, vj.z - v0.z};
            df[j] = vj.w - v0.w;
        }
        g = cross(e[1], e[2]) * df[0] + cross(e[2], e[0]) * df[1] + cross(e[0], e[1]) * df[2];
        if (dot(e[0], cross(e[1], e[2])) < 0.0f) g = g * -1.0f;
        len2 = dot(g, g);
    }
    if (!p.normal_to_world.identity) {
        g = p.normal_to_world.apply(g);
        len2 = dot(g, g);
    }
    if (!(len2 > 0.0f) || !(len2 < 3.0e38f)) return dir * -1.0f;  // no usable gradient: face the viewer
    return g * (1.0f / sqrtf(len2));
}

// Composites a surface of colour and opacity co, shaded with unit normal n,
// seen along the unit direction dir, behind what acc holds.
TETVOL_HD inline void composite_surface(const ShadingParams& shading, const Vec4f& co, const Vec3f& n, Vec3f dir,
                                        Radiance& acc) {
    const Vec3f c = shade_blinn_phong(shading, Vec3f{co.x, co.y, co.z}, n, dir * -1.0f);
    const float t = acc.transmittance;
    acc.r += t * co.w * c.x;
    acc.g += t * co.w * c.y;
    acc.b += t * co.w * c.z;
    acc.transmittance = t * (1.0f - co.w);
    acc.optical_depth += -log1pf(-co.w);
}

// Whether a step whose scalar goes from f0 to f1 crosses the isovalue c: c in
// (min, max], i.e. f0 < c <= f1 rising or f1 < c <= f0 falling. The
// isosurface is thus the boundary of {f >= c}: a value met exactly at a face
// shared by two steps counts once, and a plateau at c (exactly flat, see
// face_value in kernels/tet_walk.h) counts where the ray passes between it and
// lower values, not inside it nor against higher ones. One rule for every
// path (scalar, packet, CUDA), branch-free on the direction.
template <class L>
TETVOL_HD TETVOL_INLINE typename L::M crosses_isovalue(typename L::F f0, typename L::F f1, typename L::F c) {
    const typename L::F lo = min_lanes(f0, f1), hi = max_lanes(f1, f0);
    return typename L::M((lo < c) & (c <= hi));
}

// Whether a hit of isosurface iso at t_hit is the one at last_t again: a ray
// touching a surface at one point, to within `touch` (in units of t).
TETVOL_HD TETVOL_INLINE bool touches_again(int32_t last_iso, float last_t, int32_t iso, float t_hit, float touch) {
    return iso == last_iso && t_hit - last_t <= touch;
}

// The emission field at a walk's entry: its face weights on the field's values
// (face_value, as the walk takes the first field).
TETVOL_HD inline float emission_at_entry(const MeshView& m, const WalkState& w) {
    const Vec4f* g = m.emission_verts;
    float t, f, bary[3];
    face_point(w.a, w.b, w.c, w.e_ab, w.e_bc, w.e_ca, t, f, bary);
    return face_value(g[w.a.id].w, g[w.b.id].w, g[w.c.id].w, bary[0], bary[1], bary[2]);
}

// The emission field at a step's entry and exit.
TETVOL_HD inline void emission_ends(const MeshView& m, const WalkState& w, const WalkExit& x, float& g0, float& g1) {
    const Vec4f* g = m.emission_verts;
    g0 = emission_at_entry(m, w);
    const ProjVertex* face[3] = {&w.a, &w.b, &w.c};
    const int e = x.u_index, e1 = e == 2 ? 0 : e + 1;
    g1 = face_value(g[w.n.id].w, g[face[e]->id].w, g[face[e1]->id].w, x.w_apex, x.w_u, x.w_v);
    // A degenerate exit (weights not finite) falls back to the entry, as the walk's f does.
    if (!(fabsf(x.w_apex) + fabsf(x.w_u) + fabsf(x.w_v) < 1e30f)) g1 = g0;
}

// A trilinear step over [s_lo, s_hi] of its length `len` (kernels/trilinear_segment.h), cut where the
// field's cubic fc (and the emission field's gc, if any) turns, so that each part is monotone, and on
// each part at every control value of the transfer function (and of the emission) and every isovalue
// its range meets; each piece takes the interval holding its middle. surface(i, s) composites
// isosurface i met at fraction s (after the volume before it) and says whether the ray is now opaque
// enough to stop. Returns false when it stopped early (surface, or the opacity threshold reached).
// The scalar tracer and the packet step (for a lane whose step meets a control value only) take this
// one rule, so their images agree bit for bit.
template <class Surface>
TETVOL_HD inline bool integrate_trilinear_cut(const TfView& tf, const TfView& em, int32_t iso_n,
                                              const float* iso_values, const Cubic& fc, const Cubic* gc, float f_end,
                                              float g_end, float len, float s_lo, float s_hi,
                                              float early_termination, Radiance& acc, Surface&& surface) {
    // Part boundaries: the clip range's ends and the turning points inside it.
    float cuts[6];
    int32_t nc = 0;
    cuts[nc++] = s_lo;
    float turns[4];
    int32_t nt = cubic_turning_points(fc, turns);
    if (gc) {
        float more[2];
        const int32_t ng = cubic_turning_points(*gc, more);
        for (int32_t i = 0; i < ng; ++i) turns[nt++] = more[i];
    }
    for (int32_t i = 1; i < nt; ++i)  // insertion sort of at most four
        for (int32_t j = i; j > 0 && turns[j - 1] > turns[j]; --j) {
            const float tmp = turns[j];
            turns[j] = turns[j - 1];
            turns[j - 1] = tmp;
        }
    for (int32_t i = 0; i < nt; ++i)
        if (turns[i] > cuts[nc - 1] && turns[i] < s_hi) cuts[nc++] = turns[i];
    cuts[nc++] = s_hi;
    auto f_at = [&](float s) { return s == 0.0f ? fc.c0 : (s == 1.0f ? f_end : fc(s)); };
    auto g_at = [&](float s) { return s == 0.0f ? gc->c0 : (s == 1.0f ? g_end : (*gc)(s)); };
    for (int32_t part = 0; part + 1 < nc; ++part) {
        const float sa = cuts[part], sb = cuts[part + 1];
        const float fa = f_at(sa), fb = f_at(sb);
        const float ga = gc ? g_at(sa) : 0.0f, gb = gc ? g_at(sb) : 0.0f;
        // The next control value of each function and the next isovalue
        // crossed, in the direction of travel (each met at most once here).
        int32_t jf = tf.n > 0 ? first_control_index(tf, fa, fb) : 0;
        int32_t jg = gc ? first_control_index(em, ga, gb) : 0;
        const bool rising = fb > fa;
        int32_t jq = 0;
        if (iso_n > 0) {  // rising: the first c > fa; falling: the last c <= fa
            jq = 0;
            while (jq < iso_n && iso_values[jq] <= fa) ++jq;
            if (!rising) --jq;
        }
        auto next_control = [&](const TfView& f, const Cubic& c, float va, float vb, int32_t& j) {
            // A control value strictly inside (va, vb) in the direction of travel: where the cubic meets it.
            if (vb > va && j < f.n && f.values[j] < vb) return cubic_root(c, f.values[j], sa, sb, va, vb);
            if (vb < va && j >= 0 && f.values[j] > vb) return cubic_root(c, f.values[j], sa, sb, va, vb);
            return 2.0f;
        };
        auto next_iso = [&]() {
            if (iso_n == 0 || fb == fa) return 2.0f;
            if (jq < 0 || jq >= iso_n) return 2.0f;
            const float c = iso_values[jq];
            if (!crosses_isovalue<Scalar>(fa, fb, c)) return 2.0f;
            return cubic_root(fc, c, sa, sb, fa, fb);
        };
        float s_f = tf.n > 0 ? next_control(tf, fc, fa, fb, jf) : 2.0f;
        float s_g = gc ? next_control(em, *gc, ga, gb, jg) : 2.0f;
        float s_q = next_iso();
        float s_cur = sa;
        for (int32_t guard = 0; guard < 4 * (tf.n + em.n + iso_n) + 8; ++guard) {
            float s_ev = s_f < s_g ? s_f : s_g;
            s_ev = s_q < s_ev ? s_q : s_ev;
            const bool last = !(s_ev <= sb);
            if (last) s_ev = sb;
            if (s_ev > s_cur && tf.n > 0) {
                // One interval per function for the piece: the one holding its middle.
                const float mid = 0.5f * (s_cur + s_ev);
                CubicPieceInput piece;
                piece.tf = function_piece(tf, tf_interval_of(tf, fc(mid)));
                piece.f = fc.shifted(s_cur);
                if (gc) {
                    piece.emits = true;
                    piece.emission = function_piece(em, tf_interval_of(em, (*gc)(mid)));
                    piece.g = gc->shifted(s_cur);
                }
                integrate_cubic_piece(piece, s_ev - s_cur, len, acc);
                if (1.0f - acc.transmittance >= early_termination) return false;
            }
            s_cur = s_ev > s_cur ? s_ev : s_cur;
            if (last) break;
            if (s_ev == s_q) {
                if (surface(jq, s_ev)) return false;
                jq += rising ? 1 : -1;
                s_q = next_iso();
            }
            if (s_ev == s_f) {
                const float v = tf.values[jf];
                if (rising) while (jf < tf.n && tf.values[jf] == v) ++jf;
                else while (jf >= 0 && tf.values[jf] == v) --jf;
                s_f = next_control(tf, fc, fa, fb, jf);
            }
            if (gc && s_ev == s_g) {
                const float v = em.values[jg];
                if (gb > ga) while (jg < em.n && em.values[jg] == v) ++jg;
                else while (jg >= 0 && em.values[jg] == v) --jg;
                s_g = next_control(em, *gc, ga, gb, jg);
            }
        }
    }
    return true;
}

// Front-to-back compositing along one ray: volume pieces and surface hits.
template <IntegrationMode Mode>
struct RayIntegrator {
    const MeshView* mesh = nullptr;
    const RenderParams* params = nullptr;
    Vec3f dir;            // unit world direction, for shading
    float t_near, t_far;  // clip distances in the shifted frame
    float t_shift;        // shifted frame depth + t_shift = depth from the camera
    Radiance acc;
    float depth = INFINITY;
    bool done = false;
    bool cursor_valid = false;
    TfCursor cursor{};
    TfCursor ecursor{};    // the emission field's, with an emission field
    int32_t last_iso = -1;
    float last_iso_t = 0.0f;
    float touch = 0.0f;   // "one point" for a ray touching a surface, in t (see surface)
    // The cursors' values are the grid's trilinear field where the last step
    // ended (segment_trilinear), to be carried into the next step.
    bool trilinear_carry = false;

    TETVOL_HD void reset(const MeshView& m, const RenderParams& p, Vec3f d, float tn, float tf, float ts) {
        mesh = &m;
        params = &p;
        dir = d;
        t_near = tn;
        t_far = tf;
        t_shift = ts;
        acc = Radiance{};
        depth = INFINITY;
        done = false;
        cursor_valid = false;
        last_iso = -1;
        last_iso_t = 0.0f;
        trilinear_carry = false;
    }

    TETVOL_HD void integrate_to(float length, float f_end, float g_end) {
        const RenderParams& p = *params;
        if (p.tf.n == 0) return;
        if (p.emission.n > 0)
            integrate_range_emitting<Mode>(p.tf, p.emission, p.integration.psi, length, f_end, g_end, cursor, ecursor,
                                           acc);
        else
            integrate_range<Mode>(p.tf, p.integration.psi, length, f_end, cursor, acc);
    }


    TETVOL_HD void surface(const WalkState& w, const WalkExit& x, int32_t iso, float s, float t_hit) {
        // A ray touching the surface at one point (rising to the isovalue at a face, edge or vertex
        // and falling from it after) meets it once. "One point" within 2^-20 of the mesh size: the
        // steps through the tets around an edge or vertex there have zero length, up to rounding.
        if (touches_again(last_iso, last_iso_t, iso, t_hit, touch)) return;
        last_iso = iso;
        last_iso_t = t_hit;
        const RenderParams& p = *params;
        composite_surface(p.shading, p.iso.color_opacity[iso], hit_normal(*mesh, p, w, x, s, dir), dir, acc);
        if (depth == INFINITY) depth = t_hit + t_shift;
    }

    TETVOL_HD TETVOL_INLINE bool opaque_enough() const { return 1.0f - acc.transmittance >= params->early_termination; }

    // The part of the step from depth t0 to t1 inside the clip range, as fractions [s_lo, s_hi] of it.
    TETVOL_HD void clip_fractions(float t0, float t1, float& s_lo, float& s_hi) const {
        const float len = t1 - t0;
        s_lo = 0.0f;
        s_hi = 1.0f;
        if (t0 < t_near) s_lo = len > 0.0f ? (t_near - t0) / len : 1.0f;
        if (t1 > t_far) s_hi = len > 0.0f ? (t_far - t0) / len : 0.0f;
    }

    // Whether the step from f0 to f1 crosses any isovalue (crosses_isovalue).
    TETVOL_HD TETVOL_INLINE bool any_crossing(float f0, float f1) const {
        const RenderParams& p = *params;
        bool any = false;
        for (int32_t q = 0; q < p.iso.n; ++q) any |= crosses_isovalue<Scalar>(f0, f1, p.iso.values[q]);
        return any;
    }

    // The step from w's entry to exit x.
    TETVOL_HD TETVOL_INLINE void segment(const WalkState& w, const WalkExit& x) {
        const RenderParams& p = *params;
        if (w.tet < mesh->trilinear_tets) {
            segment_trilinear(w, x);
            return;
        }
        // A cell field is constant per tet and jumps at its faces, and a linear
        // tet beside a grid's trilinear cell may start off its field: the
        // cursor moves to this tet's value.
        if ((mesh->cell_values || mesh->trilinear_tets > 0) && cursor_valid && p.tf.n > 0 && w.f_in != cursor.f)
            cursor = tf_jump(p.tf, cursor, w.f_in);
        trilinear_carry = false;
        if (p.emission.n > 0) {
            segment_general(w, x);
            return;
        }
        const float t0 = w.t_in, t1 = x.t_out, f1 = x.f_out;
        if (cursor_valid && t0 >= t_near && t1 <= t_far && !any_crossing(w.f_in, f1)) {  // the common case
            if (p.tf.n > 0) {
                integrate_range<Mode>(p.tf, p.integration.psi, t1 - t0, f1, cursor, acc);
                done = opaque_enough();
            }
            return;
        }
        segment_general(w, x);
    }

    // A step through a tet cut from a grid cell, along the cell's trilinear
    // interpolant, a cubic in the step's fraction s (kernels/trilinear_segment.h).
    TETVOL_HD TETVOL_NOINLINE void segment_trilinear(const WalkState& w, const WalkExit& x) {
        const MeshView& m = *mesh;
        const RenderParams& p = *params;
        const float t0 = w.t_in, t1 = x.t_out;
        const float len = t1 - t0;
        // Corner moments at the entry (over A, B, C) and the exit (over N, U, V:
        // the next step's entry in the same order, so a step inside one cell
        // starts where the last one ended, bit for bit).
        float t_entry, f_entry, bary[3];
        face_point(w.a, w.b, w.c, w.e_ab, w.e_bc, w.e_ca, t_entry, f_entry, bary);
        const ProjVertex* face[3] = {&w.a, &w.b, &w.c};
        const int e = x.u_index, e1 = e == 2 ? 0 : e + 1;
        CornerMoments in, out;
        in.add(w.a.id, bary[0]);
        in.add(w.b.id, bary[1]);
        in.add(w.c.id, bary[2]);
        if (fabsf(x.w_apex) + fabsf(x.w_u) + fabsf(x.w_v) < 1e30f) {
            out.add(w.n.id, x.w_apex);
            out.add(face[e]->id, x.w_u);
            out.add(face[e1]->id, x.w_v);
        } else {
            out = in;  // a degenerate exit falls back to the entry, as the walk's f does
        }
        const int32_t cell = m.tet_cell ? m.tet_cell[w.tet] : divide_index(w.tet, m.tets_per_cell);
        const Vec4f d = m.cell_bubble[cell];
        const bool carried = trilinear_carry && cursor_valid;
        const float f_start = carried ? cursor.f : w.f_in + bubble_at<Scalar>(d, in);
        const float f_end = x.f_out + bubble_at<Scalar>(d, out);
        const Cubic fc = step_cubic<Scalar>(d, in, out, w.f_in, x.f_out, f_start, f_end);
        const bool emits = p.emission.n > 0;
        Cubic gc;
        float g_end = 0.0f;
        if (emits) {
            float g0, g1;
            emission_ends(m, w, x, g0, g1);
            const Vec4f dg = m.emission_cell_bubble[cell];
            const float g_start = carried ? ecursor.f : g0 + bubble_at<Scalar>(dg, in);
            g_end = g1 + bubble_at<Scalar>(dg, out);
            gc = step_cubic<Scalar>(dg, in, out, g0, g1, g_start, g_end);
        }
        // Entering from a linear stretch (or the mesh's boundary) the cursors
        // sit on the linear field's value: move them onto the trilinear one.
        // (The linear emission path keeps only the emission cursor's value: locate its interval.)
        if (cursor_valid && !carried && p.tf.n > 0) {
            cursor = tf_jump(p.tf, cursor, f_start);
            if (emits) ecursor = tf_locate(p.emission, gc.c0);
        }
        // The common case: inside the clip range, and the cubic's bounds stay on
        // the cursors' intervals and meet no isovalue.
        if (cursor_valid && t0 >= t_near && t1 <= t_far) {
            float lo, hi;
            fc.bounds01(lo, hi);
            auto stays = [&](float l, float h) {
                bool on = p.tf.n == 0 || (cursor.lo <= l && h < cursor.hi);
                for (int32_t q = 0; q < p.iso.n && on; ++q) on = !(l <= p.iso.values[q] && p.iso.values[q] <= h);
                return on;
            };
            bool plain = stays(lo, hi);
            if (!plain) {  // the hull is wide: the cubic's own range (the packet step's rule too)
                cubic_range01<Scalar>(fc, f_end, lo, hi);
                plain = stays(lo, hi);
            }
            if (plain && emits) {
                float glo, ghi;
                gc.bounds01(glo, ghi);
                plain = ecursor.lo <= glo && ghi < ecursor.hi;
            }
            if (plain) {
                if (p.tf.n > 0) {
                    CubicPieceInput piece;
                    piece.tf = function_piece(cursor);
                    piece.f = fc;
                    piece.emits = emits;
                    if (emits) {
                        piece.emission = function_piece(ecursor);
                        piece.g = gc;
                    }
                    integrate_cubic_piece(piece, 1.0f, len, acc);
                    cursor.val = affine4<Scalar>(cursor.base, cursor.slope, f_end - cursor.anchor);
                }
                cursor.f = f_end;
                ecursor.f = g_end;
                trilinear_carry = true;
                done = opaque_enough();
                return;
            }
        }
        trilinear_general(w, x, fc, emits ? &gc : nullptr, f_end, g_end);
    }

    // A trilinear step that is clipped, turns across a control value or an
    // isovalue, or starts a component: cut at the cubics' turning points, then
    // on each monotone part at every control value and isovalue met.
    TETVOL_HD TETVOL_NOINLINE void trilinear_general(const WalkState& w, const WalkExit& x, const Cubic& fc,
                                                     const Cubic* gc, float f_end, float g_end) {
        const RenderParams& p = *params;
        const float t0 = w.t_in, t1 = x.t_out;
        const float len = t1 - t0;
        float s_lo, s_hi;
        clip_fractions(t0, t1, s_lo, s_hi);
        if (!(s_lo < s_hi) && !(s_lo == 0.0f && s_hi == 1.0f)) {
            cursor_valid = false;
            trilinear_carry = false;
            return;
        }
        const bool stopped = !integrate_trilinear_cut(
            p.tf, p.emission, p.iso.n, p.iso.values, fc, gc, f_end, g_end, len, s_lo, s_hi, p.early_termination,
            acc, [&](int32_t iso, float s) {
                surface(w, x, iso, s, s == 1.0f ? t1 : t0 + s * len);
                return opaque_enough();
            });
        if (stopped) {
            done = true;
            return;
        }
        const TfView& tf = p.tf;
        const TfView& em = p.emission;
        const float f_hi = s_hi == 1.0f ? f_end : fc(s_hi);
        if (tf.n > 0) {
            cursor = tf_locate(tf, f_hi);
            if (gc) ecursor = tf_locate(em, s_hi == 1.0f ? g_end : (*gc)(s_hi));
        } else {
            cursor.f = f_hi;
            if (gc) ecursor.f = s_hi == 1.0f ? g_end : (*gc)(s_hi);
        }
        cursor_valid = s_hi == 1.0f;
        trilinear_carry = cursor_valid;
        done = opaque_enough();
    }

    // A step that is clipped, crosses an isovalue or starts a component.
    TETVOL_HD TETVOL_NOINLINE void segment_general(const WalkState& w, const WalkExit& x) {
        const RenderParams& p = *params;
        const float t0 = w.t_in, t1 = x.t_out, f0 = w.f_in, f1 = x.f_out;
        const float len = t1 - t0;
        const float df = f1 - f0;
        float g0 = 0.0f, g1 = 0.0f;
        if (p.emission.n > 0) emission_ends(*mesh, w, x, g0, g1);
        const float dg = g1 - g0;
        float s_lo, s_hi;
        clip_fractions(t0, t1, s_lo, s_hi);
        if (!(s_lo < s_hi) && !(s_lo == 0.0f && s_hi == 1.0f)) {
            cursor_valid = false;
            return;
        }
        if (p.tf.n > 0) {
            if (s_lo > 0.0f) cursor = tf_locate(p.tf, f0 + s_lo * df);
            else if (!cursor_valid) cursor = tf_locate(p.tf, f0);
            if (p.emission.n > 0) ecursor.f = s_lo > 0.0f ? g0 + s_lo * dg : g0;   // its value is all it carries
        }
        cursor_valid = true;
        float s_cur = s_lo;
        if (p.iso.n > 0 && df != 0.0f) {
            // Crossings in the order the ray meets them (crosses_isovalue).
            const bool rising = df > 0.0f;
            const int32_t n = p.iso.n;
            for (int32_t q = 0; q < n; ++q) {
                const int32_t i = rising ? q : n - 1 - q;
                const float c = p.iso.values[i];
                if (!crosses_isovalue<Scalar>(f0, f1, c)) continue;
                const float s = c == f1 ? 1.0f : clamp01((c - f0) / df);
                if (s < s_lo || s > s_hi) continue;
                integrate_to(len * (s - s_cur), c, s == 1.0f ? g1 : g0 + s * dg);
                const float t_hit = s == 1.0f ? t1 : t0 + s * len;
                surface(w, x, i, s, t_hit);
                s_cur = s;
                if (opaque_enough()) {
                    done = true;
                    return;
                }
            }
        }
        const float f_hi = s_hi == 1.0f ? f1 : f0 + s_hi * df;
        integrate_to(len * (s_hi - s_cur), f_hi, s_hi == 1.0f ? g1 : g0 + s_hi * dg);
        if (s_hi < 1.0f) cursor_valid = false;
        done = opaque_enough();
    }
};

// Per-thread memory between consecutive rays of a tile, taken in rows: the
// boundary face the previous ray entered through, a good first guess for
// its neighbour, and for the start of a row the face the row above started
// with (the previous ray is then at the other end of the tile).
struct RayHint {
    int32_t entry_face = -1;
    int32_t above_face = -1;  // first entry of the previous row
    int32_t row_face = -1;    // first entry of this row so far

    TETVOL_HD void next_row() {
        if (row_face >= 0) above_face = row_face;
        row_face = -1;
    }
    TETVOL_HD int32_t guess() const { return row_face < 0 && above_face >= 0 ? above_face : entry_face; }
    TETVOL_HD void entered(int32_t face) {
        entry_face = face;
        if (row_face < 0) row_face = face;
    }
};

// One primary ray as a small state machine: begin() finds where it enters
// the mesh, step() advances it by one tet (or re-enters the mesh), finish()
// writes the pixel. A GPU thread runs one tracer to completion; a CPU thread
// keeps several in flight and steps them in turn, so the long dependency chain
// of one ray's step (loads, projection, exact tests, next tet) overlaps with
// the others' instead of idling the core.
// RayTracer::step's observer when nobody looks.
struct IgnoreSegment {
    TETVOL_HD TETVOL_INLINE void operator()(float, float) const {}
};

template <IntegrationMode Mode>
struct RayTracer {
    const MeshView* mesh = nullptr;
    const RenderParams* params = nullptr;
    RayFrame frame;
    WalkState walk;
    RayIntegrator<Mode> integ;
    float slack = 0.0f;
    float component_entry = 0.0f;
    uint32_t steps = 0, degenerate = 0, face_tests = 0;
    uint64_t reentries = 0;
    bool capped = false;
    bool active = false;

    // Sets up the ray (in the mesh's local frame, in double; the walk runs in
    // float) and finds its first tet. view_dir is the ray's unit direction in
    // the world, for shading. shift: where along the ray (in t) its origin
    // moves for the walk; NaN: to where it meets the bounding box (several
    // volumes walked together share one, so their depths compare). Returns
    // whether there is anything to walk.
    TETVOL_HD bool begin(const MeshView& m, const RenderParams& p, Projection projection, const LocalRay& ray,
                         Vec3f view_dir, double near_dist, double far_dist, RayHint& hint, double shift = NAN) {
        mesh = &m;
        params = &p;
        steps = degenerate = face_tests = 0;
        reentries = 0;
        capped = false;
        active = false;
        integ.reset(m, p, view_dir, 0.0f, 0.0f, 0.0f);
        if (m.num_tets == 0 || (p.tf.n == 0 && p.iso.n == 0)) return false;

        double t_enter, t_exit;
        if (!ray_box_interval(m, ray.origin, ray.dir, t_enter, t_exit) || t_exit < near_dist || t_enter > far_dist)
            return false;

        // Perspective rays start at the eye (t >= 0); orthographic rays see the
        // whole line, since the image plane may cut the mesh.
        const bool eye_inside = projection == Projection::Perspective && p.eye_tet >= 0;
        const double t_start = projection == Projection::Perspective ? 0.0 : -1e300;
        const double t_shift = shift == shift ? shift : (eye_inside ? 0.0 : (t_enter > t_start ? t_enter : t_start));
        const Vec3d o_shifted = ray.origin + ray.dir * t_shift;
        const float speed = static_cast<float>(ray.speed);
        frame = make_ray_frame(to_float(o_shifted), to_float(ray.unit), speed, ray.sides);
        const float t_min = projection == Projection::Perspective ? static_cast<float>(-t_shift) : -3.0e38f;
        slack = 4e-6f * m.scale / speed;
        integ.touch = 0x1p-20f * m.scale / speed;
        const float near_s = static_cast<float>(near_dist - t_shift);
        const float far_s = far_dist > 1e37 ? 3.0e38f : static_cast<float>(far_dist - t_shift);
        integ.reset(m, p, view_dir, near_s, far_s, static_cast<float>(t_shift));

        if (eye_inside) {
            int32_t apex;
            ProjVertex face[3];
            float edge[3];
            if (entry_face_of_tet(m, frame, p.eye_tet_verts, apex, face, edge)) {
                walk_begin(m, frame, p.eye_tet, apex, face, edge, walk);
                active = true;
            }
        }
        if (!active) {
            // An eye exactly on a face, edge or vertex of its tet may not see
            // this ray pass through that tet: walk in from the line's first
            // entry instead (the segments behind the eye are clipped away).
            const float first = eye_inside ? -3.0e38f : t_min;
            EntryHit hit;
            if (find_entry(m, frame, first, -3.0e38f, slack, hint.guess(), hit, face_tests)) {
                walk_begin_at_boundary(m, frame, hit, walk);
                hint.entered(hit.face);
                active = true;
            }
        }
        component_entry = walk.t_in;
        if (active && p.tf.n > 0 && walk.t_in >= integ.t_near) {
            integ.cursor = tf_locate(p.tf, walk.f_in);
            integ.cursor_valid = true;
        }
        return active;
    }

    // One tet; returns whether the ray goes on.
    TETVOL_HD TETVOL_INLINE bool step() { return step(IgnoreSegment{}); }

    // One tet, telling `seen(t_in, t_out)` (shifted depths) once the segment is integrated: the
    // optical depth along a ray, recorded at every tet exit, is what a shadow map holds
    // (render/depth_profiles.h).
    template <class Seen>
    TETVOL_HD TETVOL_INLINE bool step(Seen&& seen) {
        if (steps >= static_cast<uint32_t>(params->max_steps)) {
            capped = true;
            return active = false;
        }
        WalkExit x;
        WalkState next;
        walk_exit<Scalar>(walk, x, next);
        degenerate += x.degenerate ? 1u : 0u;
        ++steps;
        integ.segment(walk, x);
        seen(walk.t_in, x.t_out);
        if (integ.done || x.t_out >= integ.t_far) return active = false;
        return advance(x, next);
    }

    // Moves into the tet beyond exit x (whose entry face walk_exit wrote into
    // next), leaving and re-entering the mesh as needed; returns whether the
    // ray goes on.
    TETVOL_HD TETVOL_INLINE bool advance(const WalkExit& x, WalkState& next) {
        const AdvanceResultT<Scalar> result = walk_advance<Scalar>(*mesh, frame, x, walk, next, true);
        walk = next;
        if (!result.left) return true;
        if (result.final_exit) return active = false;
        return reenter(x.t_out);
    }

    // After leaving the mesh at depth t_exit: the next inward boundary face, if any.
    TETVOL_HD bool reenter(float t_exit) {
        const MeshView& m = *mesh;
        EntryHit hit;
        if (!find_entry(m, frame, t_exit - slack, component_entry, slack, -1, hit, face_tests)) return active = false;
        walk_begin_at_boundary(m, frame, hit, walk);
        component_entry = walk.t_in;
        // The field may jump between components: locate the cursor afresh.
        integ.trilinear_carry = false;
        integ.cursor_valid = params->tf.n > 0 && walk.t_in >= integ.t_near;
        if (integ.cursor_valid) integ.cursor = tf_locate(params->tf, walk.f_in);
        ++reentries;
        return true;
    }

    // Whether the ray is in the plain middle of its walk: past the near clip
    // with a valid transfer-function cursor (what the CPU's eight-wide step
    // takes over; everything else stays with this scalar tracer).
    TETVOL_HD bool in_stride() const {
        return active && !integ.done && walk.t_in >= integ.t_near && (integ.cursor_valid || params->tf.n == 0);
    }

    // Adds this ray's walk to the counters (max_steps: this walk's steps).
    TETVOL_HD void count(RayCounters& counters) const {
        counters.steps += steps;
        counters.max_steps = steps > counters.max_steps ? steps : counters.max_steps;
        counters.reentries += reentries;
        counters.degenerate += degenerate;
        counters.face_tests += face_tests;
        counters.cap_hits += capped ? 1 : 0;
    }

    TETVOL_HD void finish(PixelOut& out, RayCounters& counters) const {
        count(counters);
        pixel_out(integ.acc, integ.depth, out, counters);
    }
};

}  // namespace tetvol
