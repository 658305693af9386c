// SPDX-License-Identifier: GPL-3.0-or-later
//
// Frame rendering on the host. The image is cut into tiles that worker
// threads take from a shared counter; the calling thread only waits, reports
// progress and finished tiles through a poll callback, and stops the workers
// when the callback asks to cancel. Workers exist only during one call.
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "../kernels/camera.h"
#include "../kernels/render_ray.h"
#include "prepared_mesh.h"

namespace tetvol {

struct TileRect {
    int32_t x, y, width, height;
};

struct FrameStats {
    int64_t rays = 0;
    int64_t tet_steps = 0;
    int64_t max_steps_per_ray = 0;
    int64_t reentries = 0;
    int64_t step_cap_hits = 0;
    int64_t degenerate_steps = 0;
    int64_t face_tests = 0;
    int64_t nan_pixels = 0;
    int64_t tiles_done = 0;
    int64_t tiles_total = 0;
    bool cancelled = false;
    bool eye_inside = false;
    double render_seconds = 0.0;
    double setup_seconds = 0.0;  // eye location, psi table
    double kernel_seconds = 0.0; // device time of the kernels (CUDA backend; events around them)
    int threads = 0;
    bool simd = false;  // the eight-wide CPU step ran
};

// Square tiles of 64 pixels: on the 1M-tet benchmark frame (512^2, two
// threads) 315 ms against 325 for 32 and 328 for 16, from longer runs of
// neighbouring rays (entry hints, cached tets) per tile; 64 tiles are still
// enough to keep both cores busy to the end, and one tile takes ~10 ms, far
// inside the cancellation budget.
constexpr int kDefaultTileSize = 64;

struct FrameRequest {
    CameraView camera;          // eye relative to the mesh's local origin
    RenderParams params;        // eye_tet is filled in by render_frame
    int threads = 0;            // 0: all cores
    int tile_size = 0;          // pixels per side; 0: kDefaultTileSize
    bool simd = true;           // eight-wide CPU step where the processor has AVX2
    float* rgba = nullptr;      // height * width * 4, premultiplied linear RGBA
    float* depth = nullptr;     // height * width
    // Called on the calling thread about every 20 ms and once at the end with
    // the fraction done and the tiles finished since the previous call;
    // returning true cancels the frame.
    std::function<bool(double, const std::vector<TileRect>&)> poll;
};

// The rays of one tile in row order, with the entry hint that carries from
// ray to ray and from row to row (kernels/render_ray.h); shared by the
// scalar and the packet tile loops.
struct TileRays {
    const CameraView& cam;
    const TileRect& tile;
    RayHint hint;
    int32_t next = 0;

    TileRays(const CameraView& camera, const TileRect& rect) : cam(camera), tile(rect) {}

    // The next ray's pixel index and ray; false once the tile is done.
    bool next_ray(int64_t& pixel, Vec3d& origin, Vec3d& dir) {
        if (next >= tile.width * tile.height) return false;
        const int32_t x = tile.x + next % tile.width, y = tile.y + next / tile.width;
        ++next;
        if (x == tile.x) hint.next_row();
        camera_ray(cam, x, y, origin, dir);
        pixel = static_cast<int64_t>(y) * cam.width + x;
        return true;
    }
};

// Stores a finished ray's colour and depth.
inline void write_pixel(const FrameRequest& req, int64_t pixel, const PixelOut& out) {
    float* rgba = req.rgba + 4 * pixel;
    for (int c = 0; c < 4; ++c) rgba[c] = out.rgba[c];
    if (req.depth) req.depth[pixel] = out.depth;
}

// Finds the tet holding a perspective camera's eye and fills req.params'
// eye_tet and eye_tet_verts (-1: outside, or orthographic); true when inside.
bool locate_eye(const PreparedMesh& mesh, FrameRequest& request, int threads);

// Renders one frame. mesh_view must stay valid during the call.
FrameStats render_frame(const PreparedMesh& mesh, const MeshView& mesh_view, FrameRequest& request);

}  // namespace tetvol
