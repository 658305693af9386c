// SPDX-License-Identifier: GPL-3.0-or-later
#include "depth_profiles.h"

#include <algorithm>
#include <chrono>
#include <vector>

#include "../common/parallel.h"
#include "packet_tracer.h"

namespace tetvol {

namespace {

// One volume's rays of a chunk, one at a time.
template <IntegrationMode Mode>
void profile_volume_scalar(const FramePlan& plan, const InstanceView& v, TileSamples& samples,
                           DepthProfiles& profiles, RayCounters& counters) {
    const CameraView& cam = plan.camera;
    int64_t pixel;
    Vec3d origin, dir;
    while (samples.next_ray(pixel, origin, dir)) {
        const int32_t p = samples.position();
        RayTracer<Mode> tracer;
        const bool go = tracer.begin(v.mesh, v.params, cam.projection, v.frame.ray(origin, dir), to_float(dir),
                                     cam.near_dist, ray_far(cam, pixel), samples.hint);
        profiles.begin(p, ray_far(cam, pixel));
        const double shift = tracer.integ.t_shift;
        auto seen = [&](float t_in, float t_out) {
            profiles.seen(p, t_in + shift, t_out + shift, tracer.integ.acc.optical_depth, tracer.integ.depth);
        };
        if (go)
            while (tracer.active && tracer.step(seen)) {
            }
        profiles.finish(p);
        tracer.count(counters);
    }
}

}  // namespace

FrameStats trace_depth_profiles(FramePlan& plan, int32_t samples, float* out) {
    const auto start = std::chrono::steady_clock::now();
    FrameStats stats;
    const int64_t n = static_cast<int64_t>(plan.camera.width) * plan.camera.height;
    stats.rays = n;
    stats.threads = plan.threads;
    const bool packets = plan.simd && packet_tracer_available();
    // An emission field plays no part in the optical depth: the volumes are walked without it.
    for (InstanceView& v : plan.volumes) v.params.emission.n = 0;
    std::vector<RayCounters> counters(static_cast<size_t>(plan.threads));
    // Chunks of neighbouring columns, one row of a ray list's image at most: the entry hints carry
    // along them, and a chunk is one packet tile.
    const int64_t grain = std::max<int32_t>(1, std::min<int32_t>(plan.camera.width, 256));
    const bool finished = parallel_for_polled(
        n, plan.threads, grain,
        [&](int thread, int64_t begin, int64_t end) {
            const int64_t row = begin / plan.camera.width;
            const TileRect tile{static_cast<int32_t>(begin - row * plan.camera.width), static_cast<int32_t>(row),
                                static_cast<int32_t>(end - begin), 1};
            float* rows = out + begin * samples;
            std::fill(rows, rows + (end - begin) * samples, 0.0f);
            DepthProfiles profiles(samples, rows, tile.width);
            RayCounters& c = counters[static_cast<size_t>(thread)];
            for (const InstanceView& v : plan.volumes) {
                TileSamples rays(plan, tile);
                if (packets)
                    profile_volume_packet(plan, v, rays, profiles, c);
                else if (plan.mode == IntegrationMode::Exact)
                    profile_volume_scalar<IntegrationMode::Exact>(plan, v, rays, profiles, c);
                else
                    profile_volume_scalar<IntegrationMode::PreIntegrated>(plan, v, rays, profiles, c);
            }
        },
        [&](double fraction) { return plan.poll ? plan.poll(fraction, {}) : false; });
    stats.cancelled = !finished;
    add_counters(stats, counters);
    stats.render_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    return stats;
}

}  // namespace tetvol
