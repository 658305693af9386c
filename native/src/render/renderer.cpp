// SPDX-License-Identifier: GPL-3.0-or-later
#include "renderer.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <exception>
#include <limits>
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
        const Vec3f view_dir = to_float(dir);
        RayTracer<Mode> tracer;
        const bool go = tracer.begin(v.mesh, v.params, cam.projection, v.frame.ray(origin, dir), view_dir,
                                     cam.near_dist, ray_far(cam, pixel), samples.hint);
        carry_in(samples, samples.position(), tracer);
        if (go)
            while (tracer.active && tracer.step()) {
            }
        finish_sample(plan, samples, samples.position(), pixel, tracer, view_dir, counters);
    }
}

void render_volume(const FramePlan& plan, const InstanceView& v, TileSamples& samples, bool packets,
                   RayCounters& counters) {
    if (packets)
        render_volume_packet(plan, v, samples, counters);
    else if (plan.mode == IntegrationMode::Exact)
        render_volume_scalar<IntegrationMode::Exact>(plan, v, samples, counters);
    else
        render_volume_scalar<IntegrationMode::PreIntegrated>(plan, v, samples, counters);
}

// Items listed per bin, in item order: bin b's are items[start[b], start[b + 1])
// (a counting sort). for_each_bin(i, visit) calls visit(b) for each bin item i
// falls in.
struct Bins {
    std::vector<int64_t> start;
    std::vector<int32_t> items;
};

template <class ForEachBin>
Bins bin_items(int32_t n_items, size_t n_bins, ForEachBin for_each_bin) {
    Bins out;
    out.start.assign(n_bins + 1, 0);
    for (int32_t i = 0; i < n_items; ++i) for_each_bin(i, [&](size_t b) { ++out.start[b + 1]; });
    for (size_t b = 1; b < out.start.size(); ++b) out.start[b] += out.start[b - 1];
    out.items.resize(static_cast<size_t>(out.start.back()));
    std::vector<int64_t> fill(out.start.begin(), out.start.end() - 1);
    for (int32_t i = 0; i < n_items; ++i)
        for_each_bin(i, [&](size_t b) { out.items[static_cast<size_t>(fill[b]++)] = i; });
    return out;
}

// visit(cell index) for each cell of a grid of `cell`-pixel squares laid over
// `area` (row-major, `columns` wide) that the pixels of `r` meet.
template <class Visit>
void cells_met(const TileRect& r, const TileRect& area, int32_t cell, int32_t columns, Visit visit) {
    const int32_t x0 = std::max(r.x, area.x) - area.x, y0 = std::max(r.y, area.y) - area.y;
    const int32_t x1 = std::min(r.x + r.width, area.x + area.width) - area.x;
    const int32_t y1 = std::min(r.y + r.height, area.y + area.height) - area.y;
    if (x1 <= x0 || y1 <= y0) return;
    for (int32_t cy = y0 / cell; cy <= (y1 - 1) / cell; ++cy)
        for (int32_t cx = x0 / cell; cx <= (x1 - 1) / cell; ++cx) visit(static_cast<size_t>(cy) * columns + cx);
}

// The volumes whose screen bounds meet each tile, in volume order. Built once
// per frame, in time linear in the volumes and the tiles each covers (a scene
// of many small instances lists each in a tile or two).
Bins volumes_per_tile(const FramePlan& plan, int ts, int tiles_x, int tiles_y) {
    const TileRect image{0, 0, plan.camera.width, plan.camera.height};
    return bin_items(static_cast<int32_t>(plan.screen.size()), static_cast<size_t>(tiles_x) * tiles_y,
                     [&](int32_t v, auto&& visit) { cells_met(plan.screen[v], image, ts, tiles_x, visit); });
}

// Beyond this many volumes in a tile, each ray looks only at those whose
// screen bounds meet its block of kBlock x kBlock pixels.
constexpr int32_t kScanAll = 8;
constexpr int32_t kBlock = 8;

// A tile where several volumes may show: each sample's ray traces the
// volumes it meets, one after another in their loops (its packets and entry
// hints running over neighbouring rays) where their boxes do not overlap along
// it, else through the scene tracer.
// Returns false when the frame was cancelled before the tile was done.
template <IntegrationMode Mode>
bool render_tile_volumes(const FramePlan& plan, const TileRect& tile, const int32_t* candidates, int32_t nc,
                         bool packets, RayCounters& counters) {
    const CameraView& cam = plan.camera;
    // Candidates by pixel block (positions in `candidates`, ascending), when there are many.
    const bool blocked = nc > kScanAll;
    const int32_t blocks_x = (tile.width + kBlock - 1) / kBlock, blocks_y = (tile.height + kBlock - 1) / kBlock;
    Bins blocks;  // candidates (positions in `candidates`) by pixel block of the tile
    if (blocked)
        blocks = bin_items(nc, static_cast<size_t>(blocks_x) * blocks_y, [&](int32_t c, auto&& visit) {
            cells_met(plan.screen[candidates[c]], tile, kBlock, blocks_x, visit);
        });
    std::vector<RayHint> hints(static_cast<size_t>(nc));
    struct Met {
        double lo, hi;
        int32_t c;  // position in `candidates`
    };
    std::vector<Met> met, by_depth;
    std::vector<int32_t> met_volumes;
    std::vector<RayHint> met_hints;
    // Rays that meet volumes none of whose boxes overlap along them (one volume, or several one after
    // another): a sequence of volumes in depth order (positions in `candidates`, order[first, first +
    // count)), traced one volume at a time in that volume's loops (its packets) with the radiance
    // carried between, as the scene tracer would trace them one after another, but in lanes.
    struct Sequence {
        int32_t index, first, count;
    };
    std::vector<Sequence> sequences;
    std::vector<int32_t> order;
    TileSamples all(plan, tile);
    const int32_t n = plan.film.samples_per_axis;
    int64_t pixel;
    Vec3d origin, dir;
    int32_t index = -1;
    while (all.next_ray(pixel, origin, dir)) {
        if (++index % 64 == 0 && plan.cancelled()) return false;
        const double far = ray_far(cam, pixel);
        const int32_t* list = candidates;
        int32_t count = nc;
        bool positions = false;  // list holds positions in `candidates`, not the positions themselves
        if (blocked) {
            const int32_t b = ((all.sy / n - tile.y) / kBlock) * blocks_x + (all.sx / n - tile.x) / kBlock;
            list = blocks.items.data() + blocks.start[b];
            count = static_cast<int32_t>(blocks.start[b + 1] - blocks.start[b]);
            positions = true;
        }
        met.clear();
        for (int32_t k = 0; k < count; ++k) {
            const int32_t c = positions ? list[k] : k;
            double lo, hi;
            if (volume_interval(plan.volumes[candidates[c]], cam.projection, origin, dir, cam.near_dist, far,
                                lo, hi))
                met.push_back(Met{lo, hi, c});
        }
        if (met.empty()) continue;
        // Disjoint along the ray (each box ends before the next begins: the scene tracer's clusters of one),
        // and no more than the scene tracer walks: a sequence.
        by_depth.assign(met.begin(), met.end());
        std::stable_sort(by_depth.begin(), by_depth.end(), [](const Met& x, const Met& y) { return x.lo < y.lo; });
        bool disjoint = by_depth.size() <= static_cast<size_t>(kMaxRayVolumes);
        for (size_t k = 1; k < by_depth.size() && disjoint; ++k) disjoint = by_depth[k - 1].hi < by_depth[k].lo;
        if (disjoint) {
            sequences.push_back(Sequence{index, static_cast<int32_t>(order.size()), static_cast<int32_t>(met.size())});
            for (const Met& m : by_depth) order.push_back(m.c);
            continue;
        }
        // The scene tracer over the volumes met, with their hints (carried between rays).
        met_volumes.clear();
        met_hints.clear();
        for (const Met& m : met) {
            met_volumes.push_back(candidates[m.c]);
            met_hints.push_back(hints[m.c]);
        }
        PixelOut out;
        trace_scene_ray<Mode>(plan.volumes.data(), met_volumes.data(), static_cast<int32_t>(met.size()), cam.projection,
                              origin, dir, cam.near_dist, far, out, counters, met_hints.data());
        for (size_t k = 0; k < met.size(); ++k) hints[met[k].c] = met_hints[k];
        write_sample(plan, pixel, out, to_float(dir));
    }
    // The sequences, a depth at a time: the k-th volume of every sequence that has one, per volume.
    std::vector<int32_t> samples_of;
    std::vector<RayCarry> carried(sequences.size());
    std::vector<std::pair<int32_t, int32_t>> at_depth;  // (candidate, sequence)
    std::vector<RayCarry> carry_of;
    std::vector<uint8_t> last_of;
    for (int32_t k = 0;; ++k) {
        at_depth.clear();
        for (int32_t q = 0; q < static_cast<int32_t>(sequences.size()); ++q)
            if (k < sequences[q].count) at_depth.emplace_back(order[sequences[q].first + k], q);
        if (at_depth.empty()) break;
        std::sort(at_depth.begin(), at_depth.end());  // by volume, then in sample order (sequences are)
        for (size_t i = 0; i < at_depth.size();) {
            const int32_t c = at_depth[i].first;
            const size_t run = i;
            samples_of.clear();
            carry_of.clear();
            last_of.clear();
            for (; i < at_depth.size() && at_depth[i].first == c; ++i) {
                const Sequence& q = sequences[at_depth[i].second];
                samples_of.push_back(q.index);
                carry_of.push_back(carried[at_depth[i].second]);
                last_of.push_back(k + 1 == q.count);
            }
            if (plan.cancelled()) return false;
            TileSamples samples(plan, tile, samples_of.data(), static_cast<int32_t>(samples_of.size()));
            samples.carry = carry_of.data();
            samples.last = last_of.data();
            render_volume(plan, plan.volumes[candidates[c]], samples, packets, counters);
            for (size_t j = run; j < i; ++j) carried[at_depth[j].second] = carry_of[j - run];
        }
    }
    return true;
}

// Returns false when the frame was cancelled inside the tile: its pixels are
// cleared again, as those of tiles not reached.
bool render_tile(const FramePlan& plan, const TileRect& tile, bool packets, const int32_t* candidates, int32_t nc,
                 RayCounters& counters) {
    if (nc == 1) {
        TileSamples samples(plan, tile);
        render_volume(plan, plan.volumes[candidates[0]], samples, packets, counters);
    } else if (nc > 1) {
        const bool done = plan.mode == IntegrationMode::Exact
                              ? render_tile_volumes<IntegrationMode::Exact>(plan, tile, candidates, nc, packets, counters)
                              : render_tile_volumes<IntegrationMode::PreIntegrated>(plan, tile, candidates, nc, packets,
                                                                                    counters);
        if (!done) {
            for (int32_t y = tile.y; y < tile.y + tile.height; ++y) {
                const int64_t row = static_cast<int64_t>(y) * plan.camera.width;
                std::fill(plan.rgba + 4 * (row + tile.x), plan.rgba + 4 * (row + tile.x + tile.width), 0.0f);
                if (plan.depth)
                    std::fill(plan.depth + row + tile.x, plan.depth + row + tile.x + tile.width,
                              std::numeric_limits<float>::infinity());
            }
            return false;
        }
    }
    if (plan.film.has_background)
        for (int32_t y = tile.y; y < tile.y + tile.height; ++y)
            for (int32_t x = tile.x; x < tile.x + tile.width; ++x)
                film_finish(plan.film, plan.rgba + 4 * (static_cast<int64_t>(y) * plan.camera.width + x));
    return true;
}

}  // namespace

TileSamples::TileSamples(const FramePlan& p, const TileRect& t, const int32_t* indices, int32_t n)
    : plan(p), tile(t), list(indices) {
    const int32_t per_axis = p.film.samples_per_axis;
    count = indices ? n : t.width * per_axis * t.height * per_axis;
    sx = tile.x * per_axis;
    sy = tile.y * per_axis;
}

void add_counters(FrameStats& stats, const std::vector<RayCounters>& counters) {
    for (const RayCounters& c : counters) {
        stats.tet_steps += static_cast<int64_t>(c.steps);
        stats.reentries += static_cast<int64_t>(c.reentries);
        stats.step_cap_hits += static_cast<int64_t>(c.cap_hits);
        stats.degenerate_steps += static_cast<int64_t>(c.degenerate);
        stats.face_tests += static_cast<int64_t>(c.face_tests);
        stats.nan_pixels += static_cast<int64_t>(c.nan_pixels);
        stats.dropped_volumes += static_cast<int64_t>(c.dropped_volumes);
        stats.packet_tet_steps += static_cast<int64_t>(c.packet_steps);
        stats.max_steps_per_ray = std::max<int64_t>(stats.max_steps_per_ray, c.max_steps);
    }
    stats.simd = stats.packet_tet_steps > 0;  // what ran, not what could have
}

std::vector<TileRect> screen_bounds(const std::vector<InstanceView>& volumes, const CameraView& cam) {
    std::vector<TileRect> out;
    const TileRect whole{0, 0, cam.width, cam.height};
    for (const InstanceView& v : volumes) {
        const Affine3d to_world = inverse(v.frame.world_to_local);
        const double pad = 1e-4 * v.mesh.scale;  // ray_box_interval's padding
        const Vec3f lo = v.mesh.bounds_lo, hi = v.mesh.bounds_hi;
        double x_min = INFINITY, x_max = -INFINITY, y_min = INFINITY, y_max = -INFINITY;
        bool behind = cam.projection == Projection::Rays;  // a ray list's rays go anywhere: every tile may meet it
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
    const Bins tile_volumes = volumes_per_tile(plan, ts, tiles_x, tiles_y);
    const int64_t n = plan.film.samples_per_axis;
    stats.rays = static_cast<int64_t>(cam.width) * cam.height * n * n;

    std::atomic<int64_t> next_tile{0};
    std::atomic<bool> cancel{false};
    plan.cancel = &cancel;
    struct Forget {  // the flag lives only as long as this loop
        FramePlan& plan;
        ~Forget() { plan.cancel = nullptr; }
    } forget{plan};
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
                const int64_t k = next_tile.fetch_add(1, std::memory_order_relaxed);
                if (k >= tiles_total) break;
                const int64_t t = tile_order[static_cast<size_t>(k)];
                const int tx = static_cast<int>(t % tiles_x), ty = static_cast<int>(t / tiles_x);
                const TileRect tile{tx * ts, ty * ts, std::min(ts, cam.width - tx * ts),
                                    std::min(ts, cam.height - ty * ts)};
                const int64_t first = tile_volumes.start[static_cast<size_t>(t)];
                if (!render_tile(plan, tile, packets, tile_volumes.items.data() + first,
                                 static_cast<int32_t>(tile_volumes.start[static_cast<size_t>(t) + 1] - first), local))
                    break;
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
    add_counters(stats, counters);
    if (failure) std::rethrow_exception(failure);
    if (poll_failure) std::rethrow_exception(poll_failure);
    return stats;
}

}  // namespace tetvol
