// SPDX-License-Identifier: GPL-3.0-or-later
//
// One camera ray through a scene of several volumes. Each volume is a mesh in
// its own frame, placed by an affine map; the ray goes into each mesh's frame
// (the mesh never moves), keeping its world parameter t, so depths along the
// ray compare between volumes.
//
// The volumes a ray meets are sorted by where it enters their bounding boxes
// and grouped into clusters of overlapping boxes. A volume alone in its
// cluster is walked by the one-volume tracer (kernels/render_ray.h), with the
// radiance composited so far carried in, so volumes one behind the other cost
// what they cost alone. A cluster of several is walked together: each volume's
// walk yields its segments, and the ray integrates the union of their
// boundaries in depth order; where media overlap their extinctions and
// emissions add (kernels/overlap_integral.h), and every volume's isosurfaces
// are composited at their depths.
#pragma once

#include <cmath>
#include <cstdint>

#include "../common/affine.h"
#include "overlap_integral.h"
#include "render_ray.h"

namespace tetvol {

// A volume as the kernels see it: its mesh's arrays and field, how it is
// rendered, and the map from the world to the mesh's local frame.
struct InstanceView {
    MeshView mesh;
    RenderParams params;
    LocalFrame frame;
};

// Volumes one ray can pass through, and be inside at once; beyond these the
// farthest are left out of that ray and counted (RayCounters::dropped_volumes).
constexpr int32_t kMaxRayVolumes = 64;
constexpr int32_t kMaxOverlap = 8;

// A volume's bounding box along the ray, clipped to what the ray sees.
struct VolumeHit {
    int32_t slot;  // index into the candidate list
    double lo, hi;
};

// Where the world ray sees instance `v`'s box: [lo, hi] within the clip range
// (and t >= 0 for a perspective ray); false when not at all.
TETVOL_HD inline bool volume_interval(const InstanceView& v, Projection projection, const Vec3d& origin,
                                      const Vec3d& dir, double near_dist, double far_dist, double& lo, double& hi) {
    if (v.mesh.num_tets == 0 || (v.params.tf.n == 0 && v.params.iso.n == 0)) return false;
    const Vec3d o = v.frame.world_to_local.point(origin), d = v.frame.world_to_local.vector(dir);
    if (!ray_box_interval(v.mesh, o, d, lo, hi)) return false;
    const double start = projection == Projection::Perspective ? (near_dist > 0.0 ? near_dist : 0.0) : near_dist;
    lo = lo > start ? lo : start;
    hi = hi < far_dist ? hi : far_dist;
    return lo <= hi;
}

// A volume's walk inside a cluster: its tracer (for the walk, its parameters
// and counters) and the step it is on, from walk.t_in to exit x.
template <IntegrationMode Mode>
struct ClusterWalk {
    RayTracer<Mode> tracer;
    WalkExit x;
    WalkState next;
    int32_t last_iso;
    float last_iso_t;
    TfCursor cursor;  // the transfer function's interval the walk's scalar was last on
    float g_in = 0.0f, g_out = 0.0f;  // the emission field at the step's ends, with one

    // Finds the exit of the current tet; false once the walk is over.
    TETVOL_HD bool peek() {
        if (!tracer.active) return false;
        if (tracer.steps >= static_cast<uint32_t>(tracer.params->max_steps)) {
            tracer.capped = true;
            return tracer.active = false;
        }
        walk_exit<Scalar>(tracer.walk, x, next);
        tracer.degenerate += x.degenerate ? 1u : 0u;
        ++tracer.steps;
        if (tracer.params->emission.n > 0) emission_ends(*tracer.mesh, tracer.walk, x, g_in, g_out);
        return true;
    }
    TETVOL_HD bool advance() { return tracer.advance(x, next) && peek(); }
    TETVOL_HD float t_in() const { return tracer.walk.t_in; }
    TETVOL_HD float t_out() const { return x.t_out; }

    // The scalar at depth t of the current step (its end values exactly).
    TETVOL_HD float scalar_at(float t) const {
        const float t0 = tracer.walk.t_in, t1 = x.t_out;
        if (t <= t0 || !(t1 > t0)) return tracer.walk.f_in;
        if (t >= t1) return x.f_out;
        return tracer.walk.f_in + (t - t0) / (t1 - t0) * (x.f_out - tracer.walk.f_in);
    }

    // The emission field at depth t of the current step, likewise.
    TETVOL_HD float emission_at(float t) const {
        const float t0 = tracer.walk.t_in, t1 = x.t_out;
        if (t <= t0 || !(t1 > t0)) return g_in;
        if (t >= t1) return g_out;
        return g_in + (t - t0) / (t1 - t0) * (g_out - g_in);
    }
};

// The next place s in [s_from, 1], s > s_after, where a field going from fa to fb meets a control
// value of `tf` strictly inside the span (an emission field's events); value receives the control
// value. 2: none.
TETVOL_HD inline float next_control_event(const TfView& tf, float fa, float fb, float s_after, float s_from,
                                          float& value) {
    float best = 2.0f;
    const float df = fb - fa;
    if (df == 0.0f) return best;
    const float inv = 1.0f / df;
    const float lo = fa < fb ? fa : fb, hi = fa < fb ? fb : fa;
    for (int32_t i = 0; i < tf.n; ++i) {
        const float v = tf.values[i];
        if (!(lo < v && v < hi)) continue;
        const float s = (v - fa) * inv;
        if (s > s_after && s >= s_from && s < best) {
            best = s;
            value = v;
        }
    }
    return best;
}

// The next place s in [s_from, 1], s > s_after, of a span where a walk's scalar, going from fa
// to fb, meets a transfer-function control value (strictly inside the span)
// or crosses an isovalue (crosses_isovalue, the rule of every path). A piece
// ending at a control value is evaluated on its own side's interval (its
// midpoint's), so it takes the transfer function's limit from that side, as
// integrate_crossing does. iso receives the isosurface
// index, or -1 for a control value; value the scalar there. 2: none.
TETVOL_HD inline float next_span_event(const RenderParams& p, float fa, float fb, float s_after, float s_from,
                                       int32_t& iso, float& value) {
    iso = -1;
    value = fb;
    const float df = fb - fa;
    if (df == 0.0f) return 2.0f;
    const float inv = 1.0f / df;
    float best = next_control_event(p.tf, fa, fb, s_after, s_from, value);
    for (int32_t i = 0; i < p.iso.n; ++i) {
        const float c = p.iso.values[i];
        if (!crosses_isovalue<Scalar>(fa, fb, c)) continue;
        const float s = c == fb ? 1.0f : clamp01((c - fa) * inv);
        if (s > s_after && s >= s_from && (s < best || (s == best && iso < 0))) {
            best = s;
            iso = i;
            value = c;
        }
    }
    return best;
}

// Walks a cluster of volumes with overlapping boxes together (see the top of
// the file): hits[0, n) sorted by lo, their slots indexing `candidates`. acc
// and depth carry in and out; ray_steps counts the ray's steps.
template <IntegrationMode Mode>
TETVOL_HD TETVOL_NOINLINE void trace_cluster(const InstanceView* scene, const int32_t* candidates,
                                             const VolumeHit* hits, int32_t n, Projection projection,
                                             const Vec3d& origin, const Vec3d& dir, double near_dist,
                                             double far_dist, RayHint* hints, Radiance& acc, float& depth,
                                             RayCounters& counters, uint32_t& ray_steps) {
    const double shift = hits[0].lo;
    const float t_near = static_cast<float>(near_dist - shift);
    const float t_far = far_dist > 1e37 ? 3.0e38f : static_cast<float>(far_dist - shift);
    const Vec3f view_dir = to_float(dir);
    // Frame-wide settings, the same in every volume.
    const RenderParams& frame_params = scene[candidates[hits[0].slot]].params;
    const float threshold = frame_params.early_termination;
    ClusterWalk<Mode> walks[kMaxOverlap];
    int32_t slots[kMaxOverlap];  // which cluster member each walk is
    int32_t live = 0, pending = 0;
    float t_cur = 0.0f;
    bool done = false;

    auto finish_walk = [&](int32_t k) {
        walks[k].tracer.count(counters);
        ray_steps += walks[k].tracer.steps;
    };
    for (;;) {
        // Volumes whose box the ray has reached join.
        while (pending < n && static_cast<float>(hits[pending].lo - shift) <= t_cur) {
            const VolumeHit& h = hits[pending++];
            if (live == kMaxOverlap) {
                ++counters.dropped_volumes;
                continue;
            }
            const InstanceView& v = scene[candidates[h.slot]];
            ClusterWalk<Mode>& w = walks[live];
            RayHint fresh;
            RayHint& hint = hints ? hints[h.slot] : fresh;
            const bool go = w.tracer.begin(v.mesh, v.params, projection, v.frame.ray(origin, dir), view_dir,
                                           near_dist, far_dist, hint, shift);
            w.last_iso = -1;
            w.last_iso_t = 0.0f;
            w.cursor.lo = w.cursor.hi = 0.0f;  // none yet: located on first use
            if (go && w.peek()) {
                slots[live++] = h.slot;
            } else {
                w.tracer.count(counters);
                ray_steps += w.tracer.steps;
            }
        }
        if (live == 0) {
            if (pending == n) break;
            t_cur = static_cast<float>(hits[pending].lo - shift);
            continue;
        }
        float t_next = pending < n ? static_cast<float>(hits[pending].lo - shift) : 3.0e38f;
        for (int32_t k = 0; k < live; ++k) {
            const float t = walks[k].t_in() > t_cur ? walks[k].t_in() : walks[k].t_out();
            t_next = t < t_next ? t : t_next;
        }
        if (t_next < t_cur) t_next = t_cur;

        // The span [t_cur, t_next] inside the clip range, cut where any
        // covering walk's scalar meets a control value or an isovalue.
        const float t_lo = t_cur > t_near ? t_cur : t_near;
        const float t_hi = t_next < t_far ? t_next : t_far;
        if (t_hi > t_lo) {
            int32_t cover[kMaxOverlap];
            float fa[kMaxOverlap], fb[kMaxOverlap], ga[kMaxOverlap], gb[kMaxOverlap];
            int32_t nc = 0;
            bool emits = false;
            for (int32_t k = 0; k < live; ++k) {
                const ClusterWalk<Mode>& w = walks[k];
                if (w.t_in() <= t_lo && w.t_out() >= t_hi && w.t_out() > w.t_in()) {
                    cover[nc] = k;
                    fa[nc] = w.scalar_at(t_lo);
                    fb[nc] = w.scalar_at(t_hi);
                    ga[nc] = w.emission_at(t_lo);
                    gb[nc] = w.emission_at(t_hi);
                    emits = emits || w.tracer.params->emission.n > 0;
                    ++nc;
                }
            }
            // The common span: no walk's scalar meets a control value or an
            // isovalue in it (each stays on the open interval of its transfer
            // function that it is on): one piece.
            bool plain = !emits;   // an emission field takes the event loop (its own control values cut)
            MediumEnds plain_media[kMaxOverlap];
            int32_t plain_n = 0;
            for (int32_t c = 0; c < nc && plain; ++c) {
                ClusterWalk<Mode>& w = walks[cover[c]];
                const RenderParams& p = *w.tracer.params;
                for (int32_t q = 0; q < p.iso.n && plain; ++q) plain = !crosses_isovalue<Scalar>(fa[c], fb[c], p.iso.values[q]);
                if (!plain || p.tf.n == 0) continue;
                if (!(w.cursor.lo < fa[c] && fa[c] < w.cursor.hi)) w.cursor = tf_locate(p.tf, fa[c]);
                plain = w.cursor.lo < fa[c] && fb[c] > w.cursor.lo && fb[c] < w.cursor.hi;
                const Vec4f front = affine4<Scalar>(w.cursor.base, w.cursor.slope, fa[c] - w.cursor.anchor);
                const Vec4f back = affine4<Scalar>(w.cursor.base, w.cursor.slope, fb[c] - w.cursor.anchor);
                if (front.w > 0.0f || back.w > 0.0f) plain_media[plain_n++] = MediumEnds{front, back};
            }
            if (plain) {
                nc = 0;  // nothing for the event loop below
                if (plain_n == 1)
                    integrate_piece<Scalar, Mode>(frame_params.integration.psi, t_hi - t_lo, plain_media[0].front,
                                                  plain_media[0].back, acc);
                else if (plain_n > 1)
                    integrate_overlap_piece(t_hi - t_lo, plain_n, plain_media, acc);
                if (1.0f - acc.transmittance >= threshold) done = true;
            }
            // s_last[c]: the last event of walk c already handled (events of
            // several walks at one place are handled one after the other).
            float s_cur = 0.0f, f_cur[kMaxOverlap], g_cur[kMaxOverlap], s_last[kMaxOverlap];
            for (int32_t c = 0; c < nc; ++c) {
                f_cur[c] = fa[c];
                g_cur[c] = ga[c];
                s_last[c] = -1.0f;
            }
            const float span = t_hi - t_lo;
            while (nc > 0 && !done) {
                float s_ev = 1.0f, ev_value = 0.0f;
                int32_t ev_walk = -1, ev_iso = -1;
                bool ev_emission = false;   // the event is an emission control value (ev_value: g there)
                for (int32_t c = 0; c < nc; ++c) {
                    const RenderParams& p = *walks[cover[c]].tracer.params;
                    int32_t iso;
                    float value;
                    const float s = next_span_event(p, fa[c], fb[c], s_last[c], s_cur, iso, value);
                    if (s < s_ev || (s == s_ev && iso >= 0 && ev_iso < 0)) {
                        s_ev = s;
                        ev_walk = c;
                        ev_iso = iso;
                        ev_value = value;
                        ev_emission = false;
                    }
                    if (p.emission.n > 0) {
                        const float s_g = next_control_event(p.emission, ga[c], gb[c], s_last[c], s_cur, value);
                        if (s_g < s_ev) {
                            s_ev = s_g;
                            ev_walk = c;
                            ev_iso = -1;
                            ev_value = value;
                            ev_emission = true;
                        }
                    }
                }
                // The piece [s_cur, s_ev]: every covering medium is linear on it.
                MediumEnds media[kMaxOverlap];
                int32_t nm = 0;
                float f_ev[kMaxOverlap], g_ev[kMaxOverlap];
                Vec3f extra[2] = {Vec3f{0, 0, 0}, Vec3f{0, 0, 0}};
                bool any_extra = false;
                for (int32_t c = 0; c < nc; ++c) {
                    const RenderParams& p = *walks[cover[c]].tracer.params;
                    // The walk whose value ends the piece lands on it exactly.
                    const bool lands = c == ev_walk && s_ev < 2.0f;
                    const float f1 = lands && !ev_emission ? ev_value
                                                           : (s_ev == 1.0f ? fb[c] : fa[c] + s_ev * (fb[c] - fa[c]));
                    const float g1 = lands && ev_emission ? ev_value
                                                          : (s_ev == 1.0f ? gb[c] : ga[c] + s_ev * (gb[c] - ga[c]));
                    f_ev[c] = f1;
                    g_ev[c] = g1;
                    if (p.emission.n > 0) {
                        const float inside = 0.5f * (g_cur[c] + g1);
                        const int32_t idx = tf_interval_of(p.emission, inside);
                        const Vec4f ef = tf_on_interval(p.emission, idx, g_cur[c]);
                        const Vec4f eb = tf_on_interval(p.emission, idx, g1);
                        extra[0] = Vec3f{extra[0].x + ef.x, extra[0].y + ef.y, extra[0].z + ef.z};
                        extra[1] = Vec3f{extra[1].x + eb.x, extra[1].y + eb.y, extra[1].z + eb.z};
                        any_extra = any_extra || ef.x != 0.0f || ef.y != 0.0f || ef.z != 0.0f || eb.x != 0.0f ||
                                    eb.y != 0.0f || eb.z != 0.0f;
                    }
                    if (p.tf.n == 0) continue;
                    const int32_t idx = tf_interval_of(p.tf, 0.5f * (f_cur[c] + f1));
                    const Vec4f front = tf_on_interval(p.tf, idx, f_cur[c]);
                    const Vec4f back = tf_on_interval(p.tf, idx, f1);
                    if (front.w > 0.0f || back.w > 0.0f) media[nm++] = MediumEnds{front, back};
                }
                if (ev_walk >= 0) s_last[ev_walk] = s_ev;
                const float length = span * (s_ev - s_cur);
                if (any_extra) {
                    integrate_overlap_piece(length, nm, media, acc, extra);
                } else if (nm == 1) {
                    integrate_piece<Scalar, Mode>(frame_params.integration.psi, length, media[0].front,
                                                  media[0].back, acc);
                } else if (nm > 1) {
                    integrate_overlap_piece(length, nm, media, acc);
                }
                for (int32_t c = 0; c < nc; ++c) {
                    f_cur[c] = f_ev[c];
                    g_cur[c] = g_ev[c];
                }
                if (1.0f - acc.transmittance >= threshold) done = true;
                if (ev_iso >= 0 && !done) {
                    ClusterWalk<Mode>& w = walks[cover[ev_walk]];
                    const float t_hit = t_lo + s_ev * span;
                    if (!touches_again(w.last_iso, w.last_iso_t, ev_iso, t_hit, w.tracer.integ.touch)) {
                        w.last_iso = ev_iso;
                        w.last_iso_t = t_hit;
                        const RenderParams& p = *w.tracer.params;
                        const float seg = w.t_out() - w.t_in();
                        const float s_seg = seg > 0.0f ? clamp01((t_hit - w.t_in()) / seg) : 0.0f;
                        composite_surface(p.shading, p.iso.color_opacity[ev_iso],
                                          hit_normal(*w.tracer.mesh, p, w.tracer.walk, w.x, s_seg, view_dir),
                                          view_dir, acc);
                        if (depth == INFINITY) depth = static_cast<float>(t_hit + shift);
                        if (1.0f - acc.transmittance >= threshold) done = true;
                    }
                }
                s_cur = s_ev;
                if (ev_walk < 0) break;  // the span's end, with no event left there
            }
        }
        if (done || t_next >= t_far) break;

        // Walks whose step ends here take their next one.
        for (int32_t k = 0; k < live;) {
            ClusterWalk<Mode>& w = walks[k];
            bool alive = true;
            while (alive && w.t_out() <= t_next && w.t_in() <= t_next) alive = w.advance();
            if (alive) {
                ++k;
                continue;
            }
            finish_walk(k);
            --live;
            if (k != live) {
                walks[k] = walks[live];
                slots[k] = slots[live];
            }
        }
        t_cur = t_next;
    }
    for (int32_t k = 0; k < live; ++k) finish_walk(k);
}

// Traces one world ray through the scene volumes listed in `candidates`
// (indices into `scene`); hints: one per candidate (or nullptr), carried
// between neighbouring rays.
template <IntegrationMode Mode>
TETVOL_HD inline void trace_scene_ray(const InstanceView* scene, const int32_t* candidates, int32_t num_candidates,
                                      Projection projection, const Vec3d& origin, const Vec3d& dir, double near_dist,
                                      double far_dist, PixelOut& out, RayCounters& counters, RayHint* hints) {
    VolumeHit hits[kMaxRayVolumes];
    int32_t n = 0;
    for (int32_t c = 0; c < num_candidates; ++c) {
        VolumeHit h;
        h.slot = c;
        if (!volume_interval(scene[candidates[c]], projection, origin, dir, near_dist, far_dist, h.lo, h.hi))
            continue;
        if (n == kMaxRayVolumes) {  // keep the nearest
            ++counters.dropped_volumes;
            if (!(h.lo < hits[n - 1].lo)) continue;
            --n;
        }
        int32_t i = n++;
        for (; i > 0 && hits[i - 1].lo > h.lo; --i) hits[i] = hits[i - 1];
        hits[i] = h;
    }
    Radiance acc;
    float depth = INFINITY;
    uint32_t ray_steps = 0;
    for (int32_t i = 0; i < n && 1.0f - acc.transmittance < scene[candidates[hits[i].slot]].params.early_termination;) {
        int32_t j = i + 1;
        double end = hits[i].hi;
        while (j < n && hits[j].lo <= end) {
            end = hits[j].hi > end ? hits[j].hi : end;
            ++j;
        }
        if (j == i + 1) {
            const InstanceView& v = scene[candidates[hits[i].slot]];
            RayTracer<Mode> tracer;
            RayHint fresh;
            RayHint& hint = hints ? hints[hits[i].slot] : fresh;
            const bool go = tracer.begin(v.mesh, v.params, projection, v.frame.ray(origin, dir), to_float(dir),
                                         near_dist, far_dist, hint);
            tracer.integ.acc = acc;
            tracer.integ.depth = depth;
            if (go && !tracer.integ.opaque_enough())
                while (tracer.step()) {
                }
            acc = tracer.integ.acc;
            depth = tracer.integ.depth;
            tracer.count(counters);
            ray_steps += tracer.steps;
        } else {
            trace_cluster<Mode>(scene, candidates, hits + i, j - i, projection, origin, dir, near_dist, far_dist,
                                hints, acc, depth, counters, ray_steps);
        }
        i = j;
    }
    counters.max_steps = ray_steps > counters.max_steps ? ray_steps : counters.max_steps;
    pixel_out(acc, depth, out, counters);
}

}  // namespace tetvol
