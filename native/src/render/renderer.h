// SPDX-License-Identifier: GPL-3.0-or-later
//
// Frame rendering on the host. The image is cut into tiles that worker
// threads take from a shared counter; the calling thread only waits, reports
// progress and finished tiles through a poll callback, and stops the workers
// when the callback asks to cancel. Workers exist only during one call.
//
// Per tile, only the volumes whose screen bounds meet the tile are looked at.
// A tile that sees one volume runs the one-volume loops (the packet tracer
// where the processor has AVX2); where it sees several, each sample finds the
// volumes its ray meets: a ray that meets one joins that volume's loop, a ray
// that meets several takes the scene tracer (kernels/scene_ray.h).
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "../common/field_list.h"
#include "../kernels/camera.h"
#include "../kernels/film.h"
#include "../kernels/scene_ray.h"

namespace tetvol {

struct TileRect {
    int32_t x, y, width, height;
};

// What a frame measured, each field once (common/field_list.h): the bindings export them by name.
#define TETVOL_FRAME_STATS(X)                                                                              \
    X(int64_t, rays, 0, false)                                                                            \
    X(int64_t, tet_steps, 0, false)                                                                       \
    X(int64_t, max_steps_per_ray, 0, false)                                                               \
    X(int64_t, reentries, 0, false)                                                                       \
    X(int64_t, step_cap_hits, 0, false)                                                                   \
    X(int64_t, degenerate_steps, 0, false)                                                                \
    X(int64_t, face_tests, 0, false)                                                                      \
    X(int64_t, nan_pixels, 0, false)                                                                      \
    /* volumes left out of a ray that met too many (kernels/scene_ray.h) */                               \
    X(int64_t, dropped_volumes, 0, false)                                                                 \
    /* volumes that cannot show (no extinction, isosurface or light over their fields' ranges), left out  \
       when the frame was planned (render/frame.cpp) */                                                   \
    X(int64_t, invisible_volumes, 0, false)                                                               \
    X(int64_t, tiles_done, 0, false)                                                                      \
    X(int64_t, tiles_total, 0, false)                                                                     \
    X(bool, cancelled, false, false)                                                                      \
    X(bool, eye_inside, false, false) /* the eye lies inside some volume */                               \
    X(double, render_seconds, 0.0, false)                                                                 \
    X(double, setup_seconds, 0.0, false) /* eye location, psi table, screen bounds, uploads */            \
    X(double, kernel_seconds, 0.0, true) /* device time of the kernels (events around them) */            \
    X(int, threads, 0, false)                                                                             \
    X(bool, simd, false, false) /* the eight-wide CPU step ran (at least one packet step) */              \
    X(int64_t, packet_tet_steps, 0, false) /* of tet_steps, those taken in packets */

struct FrameStats {
    TETVOL_DECLARE_FIELDS(TETVOL_FRAME_STATS)
    TETVOL_VISIT_FIELDS(TETVOL_FRAME_STATS)
};

// Square tiles of 64 pixels: on the 1M-tet benchmark frame (512^2, two
// threads) 315 ms against 325 for 32 and 328 for 16, from longer runs of
// neighbouring rays (entry hints, cached tets) per tile; 64 tiles are still
// enough to keep both cores busy to the end, and one tile takes ~10 ms, far
// inside the cancellation budget.
constexpr int kDefaultTileSize = 64;

// Called on the calling thread about every 20 ms and once at the end with the
// fraction done and the tiles finished since the previous call; returning
// true cancels the frame.
using FramePoll = std::function<bool(double, const std::vector<TileRect>&)>;

// A frame as the loops render it: plain data, everything prepared.
struct FramePlan {
    CameraView camera;
    FilmParams film;
    IntegrationMode mode = IntegrationMode::PreIntegrated;
    std::vector<InstanceView> volumes;
    // Per volume, the pixels it may cover: [x, x + width) x [y, y + height).
    std::vector<TileRect> screen;
    int threads = 1;
    int tile_size = kDefaultTileSize;
    bool simd = true;
    float* rgba = nullptr;   // height * width * 4, premultiplied linear RGBA, cleared to 0
    float* depth = nullptr;  // height * width, cleared to +inf
    FramePoll poll;
    // Set once the frame is cancelled (render_cpu's flag): long tiles look at it between rays.
    const std::atomic<bool>* cancel = nullptr;
    bool cancelled() const { return cancel && cancel->load(std::memory_order_relaxed); }
};

// What a ray carries from one volume to the next when it meets several one
// after another (render/renderer.cpp): the radiance composited so far and its
// first hit's depth.
struct RayCarry {
    Radiance acc;
    float depth = INFINITY;
};

// The samples of one tile that one loop traces, in row order of the tile's
// sample grid (kernels/film.h): all of them, or those listed. The entry hint
// carries from ray to ray and from row to row (kernels/render_ray.h).
struct TileSamples {
    const FramePlan& plan;
    const TileRect& tile;
    const int32_t* list;  // sample indices within the tile, or nullptr: all
    int32_t count;
    // With a list: per listed sample, the radiance its ray carries in, and whether this volume is its
    // last (then the film gets it; else its carry is updated for the next volume). nullptr: rays start
    // fresh and end in the film.
    RayCarry* carry = nullptr;
    const uint8_t* last = nullptr;
    RayHint hint;
    int32_t next = 0;
    int32_t sx = 0, sy = 0;  // the current sample, in the frame's sample grid
    int64_t row = -1;

    // The place in the list of the sample next_ray gave last.
    int32_t position() const { return next - 1; }

    TileSamples(const FramePlan& p, const TileRect& t, const int32_t* indices = nullptr, int32_t n = -1);

    // The next sample's pixel index and world ray; false once done.
    bool next_ray(int64_t& pixel, Vec3d& origin, Vec3d& dir) {
        if (next >= count) return false;
        const int32_t n = plan.film.samples_per_axis;
        if (list) {
            const int32_t columns = tile.width * n;
            const int32_t i = list[next];
            sx = tile.x * n + i % columns;
            sy = tile.y * n + i / columns;
        } else if (next > 0 && ++sx == (tile.x + tile.width) * n) {  // row order, no division per ray
            sx = tile.x * n;
            ++sy;
        }
        ++next;
        if (sy != row) {
            hint.next_row();
            row = sy;
        }
        sample_ray(plan.camera, plan.film, sx, sy, origin, dir);
        pixel = n == 1 ? static_cast<int64_t>(sy) * plan.camera.width + sx
                       : static_cast<int64_t>(sy / n) * plan.camera.width + sx / n;
        return true;
    }
};

// Adds a finished sample to its pixel (film stage).
inline void write_sample(const FramePlan& plan, int64_t pixel, const PixelOut& out, const Vec3f& dir) {
    film_add(plan.film, plan.rgba + 4 * pixel, plan.depth ? plan.depth + pixel : nullptr, out.rgba,
             film_depth(plan.camera, plan.film, out.depth, dir));
}

// A tracer just begun takes on what its ray carries in from the volumes before
// (as the scene tracer does): a ray already opaque enough takes no step.
template <IntegrationMode Mode>
inline void carry_in(const TileSamples& samples, int32_t position, RayTracer<Mode>& tracer) {
    if (!samples.carry) return;
    tracer.integ.acc = samples.carry[position].acc;
    tracer.integ.depth = samples.carry[position].depth;
    if (tracer.integ.opaque_enough()) tracer.active = false;
}

// A sample whose ray is done with this volume: to the film, or into its carry when a volume follows.
template <IntegrationMode Mode>
inline void finish_sample(const FramePlan& plan, const TileSamples& samples, int32_t position, int64_t pixel,
                          const RayTracer<Mode>& tracer, const Vec3f& dir, RayCounters& counters) {
    if (samples.carry && !samples.last[position]) {
        tracer.count(counters);
        samples.carry[position] = RayCarry{tracer.integ.acc, tracer.integ.depth};
        return;
    }
    PixelOut out;
    tracer.finish(out, counters);
    write_sample(plan, pixel, out, dir);
}

// The pixels of every volume's screen bounds (conservative: the whole image
// when a box corner is behind the eye).
std::vector<TileRect> screen_bounds(const std::vector<InstanceView>& volumes, const CameraView& camera);

// Adds the threads' counters to the stats (steps, re-entries, ..., and whether packets ran).
void add_counters(FrameStats& stats, const std::vector<RayCounters>& counters);

// Renders the plan on the CPU.
FrameStats render_cpu(FramePlan& plan);

}  // namespace tetvol
