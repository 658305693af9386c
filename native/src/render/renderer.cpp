// SPDX-License-Identifier: GPL-3.0-or-later
#include "renderer.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <exception>
#include <mutex>
#include <thread>
#include <vector>

#include "../common/parallel.h"
#include "packet_tracer.h"

namespace tetvol {

namespace {

using Clock = std::chrono::steady_clock;

// One volume's rays of a tile, one at a time. Rays in flight per thread,
// measured on the 1M-tet scene: 87.5 ns per step with 1, 89.1 with 2, 90.5
// with 4 (the step is bound by instruction throughput, not by the latency of
// its dependency chain), so 1.
template <IntegrationMode Mode>
void render_volume_scalar(const FramePlan& plan, const InstanceView& v, TileSamples& samples, RayCounters& counters) {
    const CameraView& cam = plan.camera;
    int64_t pixel;
    Vec3d origin, dir;
    while (samples.next_ray(pixel, origin, dir)) {
        PixelOut out;
        const Vec3f view_dir = to_float(dir);
        trace_ray<Mode>(v.mesh, v.params, cam.projection, v.frame.ray(origin, dir), view_dir, cam.near_dist,
                        cam.far_dist, out, counters, samples.hint);
        write_sample(plan, pixel, out, view_dir);
    }
}

void render_volume(const FramePlan& plan, const InstanceView& v, TileSamples& samples, bool packets,
                   RayCounters& counters) {
    if (packets && v.params.emission.n == 0)   // an emission field renders on the scalar path
        render_volume_packet(plan, v, samples, counters);
    else if (plan.mode == IntegrationMode::Exact)
        render_volume_scalar<IntegrationMode::Exact>(plan, v, samples, counters);
    else
        render_volume_scalar<IntegrationMode::PreIntegrated>(plan, v, samples, counters);
}

bool overlaps(const TileRect& a, const TileRect& b) {
    return a.x < b.x + b.width && b.x < a.x + a.width && a.y < b.y + b.height && b.y < a.y + a.height;
}

// A tile where several volumes may show: each sample goes to the one volume
// its ray meets, or through the scene tracer when it meets several.
template <IntegrationMode Mode>
void render_tile_volumes(const FramePlan& plan, const TileRect& tile, const std::vector<int32_t>& candidates,
                         bool packets, RayCounters& counters) {
    const CameraView& cam = plan.camera;
    const int32_t nc = static_cast<int32_t>(candidates.size());
    std::vector<std::vector<int32_t>> alone(static_cast<size_t>(nc));
    std::vector<RayHint> hints(static_cast<size_t>(nc));
    TileSamples all(plan, tile);
    int64_t pixel;
    Vec3d origin, dir;
    int32_t index = -1;
    while (all.next_ray(pixel, origin, dir)) {
        ++index;
        int32_t met = -1, count = 0;
        for (int32_t c = 0; c < nc && count < 2; ++c) {
            double lo, hi;
            if (volume_interval(plan.volumes[candidates[c]], cam.projection, origin, dir, cam.near_dist, cam.far_dist,
                                lo, hi)) {
                met = c;
                ++count;
            }
        }
        if (count == 1) {
            alone[met].push_back(index);
        } else if (count > 1) {
            PixelOut out;
            trace_scene_ray<Mode>(plan.volumes.data(), candidates.data(), nc, cam.projection, origin, dir,
                                  cam.near_dist, cam.far_dist, out, counters, hints.data());
            write_sample(plan, pixel, out, to_float(dir));
        }
    }
    for (int32_t c = 0; c < nc; ++c) {
        if (alone[c].empty()) continue;
        TileSamples samples(plan, tile, alone[c].data(), static_cast<int32_t>(alone[c].size()));
        render_volume(plan, plan.volumes[candidates[c]], samples, packets, counters);
    }
}

void render_tile(const FramePlan& plan, const TileRect& tile, bool packets, std::vector<int32_t>& candidates,
                 RayCounters& counters) {
    candidates.clear();
    for (int32_t v = 0; v < static_cast<int32_t>(plan.volumes.size()); ++v)
        if (overlaps(plan.screen[v], tile)) candidates.push_back(v);
    if (candidates.size() == 1) {
        TileSamples samples(plan, tile);
        render_volume(plan, plan.volumes[candidates[0]], samples, packets, counters);
    } else if (candidates.size() > 1) {
        if (plan.mode == IntegrationMode::Exact)
            render_tile_volumes<IntegrationMode::Exact>(plan, tile, candidates, packets, counters);
        else
            render_tile_volumes<IntegrationMode::PreIntegrated>(plan, tile, candidates, packets, counters);
    }
    if (plan.film.has_background)
        for (int32_t y = tile.y; y < tile.y + tile.height; ++y)
            for (int32_t x = tile.x; x < tile.x + tile.width; ++x)
                film_finish(plan.film, plan.rgba + 4 * (static_cast<int64_t>(y) * plan.camera.width + x));
}

}  // namespace

TileSamples::TileSamples(const FramePlan& p, const TileRect& t, const int32_t* indices, int32_t n)
    : plan(p), tile(t), list(indices) {
    const int32_t per_axis = p.film.samples_per_axis;
    count = indices ? n : t.width * per_axis * t.height * per_axis;
    sx = tile.x * per_axis;
    sy = tile.y * per_axis;
}

std::vector<TileRect> screen_bounds(const std::vector<InstanceView>& volumes, const CameraView& cam) {
    std::vector<TileRect> out;
    const TileRect whole{0, 0, cam.width, cam.height};
    for (const InstanceView& v : volumes) {
        const Affine3d to_world = inverse(v.frame.world_to_local);
        const double pad = 1e-4 * v.mesh.scale;  // ray_box_interval's padding
        const Vec3f lo = v.mesh.bounds_lo, hi = v.mesh.bounds_hi;
        double x_min = INFINITY, x_max = -INFINITY, y_min = INFINITY, y_max = -INFINITY;
        bool behind = false;
        for (int corner = 0; corner < 8 && !behind; ++corner) {
            const Vec3d local{(corner & 1 ? hi.x + pad : lo.x - pad), (corner & 2 ? hi.y + pad : lo.y - pad),
                              (corner & 4 ? hi.z + pad : lo.z - pad)};
            const Vec3d q = to_world.point(local) - cam.eye;
            double x = dot(q, cam.right), y = dot(q, cam.up);
            if (cam.projection == Projection::Perspective) {
                const double z = dot(q, cam.forward);
                if (!(z > 1e-9 * length(q))) {
                    behind = true;
                    break;
                }
                x /= z;
                y /= z;
            }
            x_min = std::min(x_min, x);
            x_max = std::max(x_max, x);
            y_min = std::min(y_min, y);
            y_max = std::max(y_max, y);
        }
        if (behind || v.mesh.num_tets == 0) {
            out.push_back(v.mesh.num_tets == 0 ? TileRect{0, 0, 0, 0} : whole);
            continue;
        }
        // Window coordinates to pixels, one pixel of margin for rounding.
        const double px0 = (x_min - cam.x0) / (cam.x1 - cam.x0) * cam.width - 1.0;
        const double px1 = (x_max - cam.x0) / (cam.x1 - cam.x0) * cam.width + 1.0;
        const double py0 = (cam.y1 - y_max) / (cam.y1 - cam.y0) * cam.height - 1.0;
        const double py1 = (cam.y1 - y_min) / (cam.y1 - cam.y0) * cam.height + 1.0;
        const int32_t x0 = static_cast<int32_t>(std::max(0.0, std::floor(px0)));
        const int32_t y0 = static_cast<int32_t>(std::max(0.0, std::floor(py0)));
        const int32_t x1 = static_cast<int32_t>(std::min<double>(cam.width, std::ceil(px1)));
        const int32_t y1 = static_cast<int32_t>(std::min<double>(cam.height, std::ceil(py1)));
        out.push_back(x1 > x0 && y1 > y0 ? TileRect{x0, y0, x1 - x0, y1 - y0} : TileRect{0, 0, 0, 0});
    }
    return out;
}

FrameStats render_cpu(FramePlan& plan) {
    FrameStats stats;
    const CameraView& cam = plan.camera;
    const int threads = resolve_thread_count(plan.threads);
    stats.threads = threads;
    // The packet tracer's gathers index with int32 element offsets.
    bool packets = plan.simd && packet_tracer_available();
    for (const InstanceView& v : plan.volumes)
        packets = packets && v.mesh.num_tets < (1 << 28) && v.mesh.num_verts < (1 << 29);
    stats.simd = packets;

    const int ts = plan.tile_size > 0 ? plan.tile_size : kDefaultTileSize;
    const int tiles_x = (cam.width + ts - 1) / ts;
    const int tiles_y = (cam.height + ts - 1) / ts;
    const int64_t tiles_total = static_cast<int64_t>(tiles_x) * tiles_y;
    stats.tiles_total = tiles_total;
    // Tiles from the image centre outwards: the subject, and so the costly
    // tiles, are usually central, and cheap edge tiles last leave the cores
    // less uneven work at the end of the frame (as Cycles orders its tiles).
    std::vector<int32_t> tile_order(static_cast<size_t>(tiles_total));
    {
        std::vector<std::pair<int64_t, int32_t>> keyed(tile_order.size());
        for (int32_t t = 0; t < static_cast<int32_t>(tiles_total); ++t) {
            const int64_t dx = 2 * static_cast<int64_t>(t % tiles_x) - (tiles_x - 1);
            const int64_t dy = 2 * static_cast<int64_t>(t / tiles_x) - (tiles_y - 1);
            keyed[t] = {dx * dx + dy * dy, t};
        }
        std::sort(keyed.begin(), keyed.end());
        for (size_t i = 0; i < keyed.size(); ++i) tile_order[i] = keyed[i].second;
    }
    const int64_t n = plan.film.samples_per_axis;
    stats.rays = static_cast<int64_t>(cam.width) * cam.height * n * n;

    std::atomic<int64_t> next_tile{0};
    std::atomic<bool> cancel{false};
    std::mutex mutex;
    std::condition_variable wake;
    std::vector<TileRect> finished;
    int64_t tiles_done = 0;
    int workers_left = threads;
    std::vector<RayCounters> counters(static_cast<size_t>(threads));
    std::exception_ptr failure;

    auto worker = [&](int index) {
        // Counted on the worker's own stack and merged at the end, so that
        // threads do not write to shared cache lines once per ray.
        RayCounters local;
        std::vector<int32_t> candidates;
        try {
            for (;;) {
                if (cancel.load(std::memory_order_relaxed)) break;
                const int64_t k = next_tile.fetch_add(1, std::memory_order_relaxed);
                if (k >= tiles_total) break;
                const int64_t t = tile_order[static_cast<size_t>(k)];
                const int tx = static_cast<int>(t % tiles_x), ty = static_cast<int>(t / tiles_x);
                const TileRect tile{tx * ts, ty * ts, std::min(ts, cam.width - tx * ts),
                                    std::min(ts, cam.height - ty * ts)};
                render_tile(plan, tile, packets, candidates, local);
                std::lock_guard<std::mutex> lock(mutex);
                finished.push_back(tile);
                ++tiles_done;
            }
        } catch (...) {
            std::lock_guard<std::mutex> lock(mutex);
            if (!failure) failure = std::current_exception();
            cancel = true;
        }
        std::lock_guard<std::mutex> lock(mutex);
        counters[index] = local;
        --workers_left;
        wake.notify_all();
    };

    const auto render_start = Clock::now();
    std::vector<std::thread> pool;
    pool.reserve(threads);
    for (int i = 0; i < threads; ++i) {
        try {
            pool.emplace_back(worker, i);
        } catch (...) {
            std::lock_guard<std::mutex> lock(mutex);
            workers_left -= threads - i;  // the threads that could not start
            break;
        }
    }
    if (pool.empty()) {
        // Not even one thread could start: render on the calling thread.
        workers_left = 1;
        worker(0);
    }

    // The calling thread reports progress until every worker has stopped.
    std::exception_ptr poll_failure;
    for (;;) {
        std::vector<TileRect> batch;
        bool all_stopped;
        double fraction;
        {
            std::unique_lock<std::mutex> lock(mutex);
            wake.wait_for(lock, std::chrono::milliseconds(20), [&] { return workers_left == 0; });
            all_stopped = workers_left == 0;
            batch.swap(finished);
            fraction = tiles_total > 0 ? static_cast<double>(tiles_done) / tiles_total : 1.0;
        }
        if (plan.poll && !poll_failure) {
            try {
                if (plan.poll(fraction, batch)) cancel = true;
            } catch (...) {
                poll_failure = std::current_exception();
                cancel = true;
            }
        }
        if (all_stopped) break;
    }
    for (auto& thread : pool) thread.join();
    stats.render_seconds = std::chrono::duration<double>(Clock::now() - render_start).count();

    stats.tiles_done = tiles_done;
    stats.cancelled = cancel.load() && tiles_done < tiles_total;
    for (const RayCounters& c : counters) {
        stats.tet_steps += static_cast<int64_t>(c.steps);
        stats.reentries += static_cast<int64_t>(c.reentries);
        stats.step_cap_hits += static_cast<int64_t>(c.cap_hits);
        stats.degenerate_steps += static_cast<int64_t>(c.degenerate);
        stats.face_tests += static_cast<int64_t>(c.face_tests);
        stats.nan_pixels += static_cast<int64_t>(c.nan_pixels);
        stats.dropped_volumes += static_cast<int64_t>(c.dropped_volumes);
        stats.max_steps_per_ray = std::max<int64_t>(stats.max_steps_per_ray, c.max_steps);
    }
    if (failure) std::rethrow_exception(failure);
    if (poll_failure) std::rethrow_exception(poll_failure);
    return stats;
}

}  // namespace tetvol
