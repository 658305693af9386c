// SPDX-License-Identifier: GPL-3.0-or-later
#include "renderer.h"

#include <algorithm>
#include <atomic>
#include <chrono>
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

// Rays in flight per thread, stepped in turn. Measured on the 1M-tet scene:
// 87.5 ns per step with 1, 89.1 with 2, 90.5 with 4 (the step is bound by
// instruction throughput, not by the latency of its dependency chain), so 1.
template <IntegrationMode Mode>
void render_tile(const MeshView& view, const FrameRequest& req, const TileRect& tile, RayCounters& counters) {
    const CameraView& cam = req.camera;
    TileRays rays(cam, tile);
    int64_t pixel;
    Vec3d origin, dir;
    while (rays.next_ray(pixel, origin, dir)) {
        PixelOut out;
        trace_ray<Mode>(view, req.params, cam.projection, origin, dir, cam.near_dist, cam.far_dist, out, counters,
                        rays.hint);
        write_pixel(req, pixel, out);
    }
}

}  // namespace

bool locate_eye(const PreparedMesh& mesh, FrameRequest& req, int threads) {
    // A perspective eye inside the mesh starts every ray in the eye's tet (the
    // near clip then trims what lies in front of it).
    const CameraView& cam = req.camera;
    req.params.eye_tet = cam.projection == Projection::Perspective ? mesh.locate(cam.eye + mesh.origin(), threads) : -1;
    if (req.params.eye_tet >= 0) mesh.tet_vertices(req.params.eye_tet, req.params.eye_tet_verts);
    return req.params.eye_tet >= 0;
}

FrameStats render_frame(const PreparedMesh& mesh, const MeshView& view, FrameRequest& req) {
    FrameStats stats;
    const auto setup_start = Clock::now();
    const CameraView& cam = req.camera;
    const int threads = resolve_thread_count(req.threads);
    stats.threads = threads;
    stats.eye_inside = locate_eye(mesh, req, threads);
    // The packet tracer's gathers index with int32 element offsets.
    const bool packets = req.simd && packet_tracer_available() && view.num_tets < (1 << 28) &&
                         view.num_verts < (1 << 29);
    stats.simd = packets;
    stats.setup_seconds = std::chrono::duration<double>(Clock::now() - setup_start).count();

    const int ts = req.tile_size > 0 ? req.tile_size : kDefaultTileSize;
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
    stats.rays = static_cast<int64_t>(cam.width) * cam.height;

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
        try {
            for (;;) {
                if (cancel.load(std::memory_order_relaxed)) break;
                const int64_t n = next_tile.fetch_add(1, std::memory_order_relaxed);
                if (n >= tiles_total) break;
                const int64_t t = tile_order[static_cast<size_t>(n)];
                const int tx = static_cast<int>(t % tiles_x), ty = static_cast<int>(t / tiles_x);
                TileRect tile{tx * ts, ty * ts, std::min(ts, cam.width - tx * ts), std::min(ts, cam.height - ty * ts)};
                if (packets)
                    render_tile_packet(view, req, tile, local);
                else if (req.params.integration.mode == IntegrationMode::Exact)
                    render_tile<IntegrationMode::Exact>(view, req, tile, local);
                else
                    render_tile<IntegrationMode::PreIntegrated>(view, req, tile, local);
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
        if (req.poll && !poll_failure) {
            try {
                if (req.poll(fraction, batch)) cancel = true;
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
        stats.max_steps_per_ray = std::max<int64_t>(stats.max_steps_per_ray, c.max_steps);
    }
    if (failure) std::rethrow_exception(failure);
    if (poll_failure) std::rethrow_exception(poll_failure);
    return stats;
}

}  // namespace tetvol
