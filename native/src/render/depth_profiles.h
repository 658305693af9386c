// SPDX-License-Identifier: GPL-3.0-or-later
//
// The optical depth along rays, recorded as it grows: a shadow map's columns.
// A light's transmittance to every point of a volume, one ray per point, walks
// each ray from the light to its point, most of them across the same plume
// (on smoke.vdb ~150 tet steps per point). One ray per column of a grid laid
// across the light's beam, recording the optical depth at evenly spaced
// points of its way, walks each tet about once per column instead; the points
// then read their optical depth from the columns around them
// (render/shadow_map.h; lighting.py in the Python package lays out the grid).
#pragma once

#include <cmath>
#include <cstdint>
#include <vector>

#include "renderer.h"

namespace tetvol {

// Each ray's optical depth through one volume at a time, into its row of `samples` values (at
// k dt, k = 0 .. samples - 1, dt = its length / (samples - 1)), added to what the row holds: the
// observer that the scalar tracer and the packet tracer tell every step (t_in, t_out: the part of
// the step inside the ray's clip range [0, far]; depth_out: the optical depth at its end). Inside a
// step the optical depth is interpolated linearly between its ends (the renderer's own integral at
// both); samples before a step lie in empty space and take the last value; an opaque surface (an
// infinite optical depth) makes the row infinite from where it was met.
class DepthProfiles {
public:
    // Rows of `count` rays, row p at rows + p * samples.
    DepthProfiles(int32_t samples, float* rows, int32_t count)
        : m_samples(samples), m_rows(rows), m_next(count, 0), m_depth(count, 0.0f), m_dt(count, 0.0),
          m_far(count, 0.0) {}

    // Ray p starts through a volume, its segment `far` long.
    void begin(int32_t p, double far) {
        m_next[p] = 0;
        m_depth[p] = 0.0f;
        m_far[p] = far;
        m_dt[p] = far / (m_samples - 1);
    }

    // One step of ray p from t_in to t_out (ray depths), after which its optical depth is depth_out;
    // hit: where it met its first surface (infinite: none).
    void seen(int32_t p, double t_in, double t_out, float depth_out, double hit) {
        float* row = m_rows + static_cast<int64_t>(p) * m_samples;
        int32_t k = m_next[p];
        const double dt = m_dt[p];
        const float depth_in = m_depth[p];
        const double a = t_in > 0.0 ? t_in : 0.0, b = t_out < m_far[p] ? t_out : m_far[p];
        for (; k < m_samples && k * dt < a; ++k) row[k] += depth_in;
        if (!(depth_out < INFINITY)) {
            // The volume before the surface in this step is left out of the samples in between.
            for (; k < m_samples && k * dt < hit && k * dt <= b; ++k) row[k] += depth_in;
            for (; k < m_samples && k * dt <= b; ++k) row[k] = INFINITY;
        }
        const double length = b - a;
        for (; k < m_samples && k * dt <= b; ++k) {
            const double s = length > 0.0 ? (k * dt - a) / length : 1.0;
            row[k] += static_cast<float>(depth_in + s * (depth_out - depth_in));
        }
        m_next[p] = k;
        m_depth[p] = depth_out;
    }

    // Ray p is done with this volume: the rest of its row takes its last value.
    void finish(int32_t p) {
        float* row = m_rows + static_cast<int64_t>(p) * m_samples;
        for (int32_t k = m_next[p]; k < m_samples; ++k) row[k] += m_depth[p];
        m_next[p] = m_samples;
    }

private:
    int32_t m_samples;
    float* m_rows;
    std::vector<int32_t> m_next;  // per ray, its first sample not yet written
    std::vector<float> m_depth;   // per ray, its optical depth where its last step ended
    std::vector<double> m_dt, m_far;
};

// Traces the plan's ray list (plan.camera.projection == Rays): ray r's optical depth through every
// volume of the plan (optical depths add, whatever the order: volumes are walked one by one) at
// `samples` (>= 2) points evenly spaced from its origin (k = 0) to its end (k = samples - 1), into
// out[r * samples + k] (DepthProfiles). In the packet tracer where the plan allows it and the
// processor has AVX2 (the same steps as the scalar tracer's, bit for bit), else in the scalar
// tracer. A ray that stops early (the plan's early termination, its step cap) holds its last
// value. plan.poll is called with the fraction done; a true result stops the work
// (stats.cancelled, out unspecified).
FrameStats trace_depth_profiles(FramePlan& plan, int32_t samples, float* out);

}  // namespace tetvol
