// SPDX-License-Identifier: GPL-3.0-or-later
//
// One frame, owned by the core: from a scene, a camera and the frame's
// settings to pixels. It checks the settings, picks the backend, prepares
// each volume's field (once per mesh and field) and tables, finds the volumes
// that hold the eye, builds the psi table, and runs the CPU loop
// (render/renderer.h) or the CUDA backend, whose film stage (samples per
// pixel, depth along the camera axis, background) is the same code.
#pragma once

#include <cstdint>
#include <memory>
#include <string>

#include "../scene/scene.h"
#include "renderer.h"

namespace tetvol {

enum class Backend : int32_t { Auto = 0, Cpu = 1, Cuda = 2 };

struct FrameSettings {
    IntegrationMode mode = IntegrationMode::PreIntegrated;
    int psi_size = 512;              // psi table of psi_size^2 entries (preint)
    bool thin_polynomial = true;     // thin segments take the fitted polynomials (kernels/psi.h)
    ShadingParams shading;
    NormalMode normals = NormalMode::Smooth;
    float early_termination = 0.999f;  // a ray stops once its opacity reaches this (kNoEarlyTermination: never)
    int64_t max_steps = 0;             // per ray and volume; 0: default_max_steps of each volume's mesh
    int threads = 0;                   // 0: all cores
    int tile_size = 0;                 // pixels per side; 0: kDefaultTileSize
    bool simd = true;                  // the eight-wide CPU step where the processor has AVX2
    Backend backend = Backend::Auto;
    FilmParams film;
};

// Per-ray step cap: generous for any sane mesh, small enough that a looping
// ray cannot hang a frame.
int32_t default_max_steps(int64_t num_tets);

// A rendered frame's account: its stats, then, each field once (common/field_list.h), what the
// frame rendered and prepared.
#define TETVOL_FRAME_RESULT(X)                                                                            \
    X(Backend, backend, Backend::Cpu, false) /* the one that ran */                                      \
    X(int32_t, volumes, 0, false)                                                                         \
    X(int64_t, num_tets, 0, false) /* over the scene's distinct meshes */                               \
    X(double, bytes_per_tet, 0.0, false) /* render data of those meshes per tet */                      \
    X(double, field_seconds, 0.0, false) /* fields prepared for this frame (0 when all were cached) */  \
    X(double, psi_table_seconds, 0.0, false)                                                              \
    X(double, upload_seconds, 0.0, true) /* fields copied to the GPU for this frame */                  \
    X(double, device_bytes_per_tet, 0.0, true)

struct FrameResult {
    FrameStats stats;
    TETVOL_DECLARE_FIELDS(TETVOL_FRAME_RESULT)
    TETVOL_VISIT_FIELDS(TETVOL_FRAME_RESULT)
};

// A frame's output: premultiplied linear RGBA (height x width x 4) and depth
// (height x width), in float, each starting on a 64-byte boundary so that no
// cache line is written by two threads' tiles.
class FrameBuffers {
public:
    // Raises Error(InvalidArgument) when the size is out of range or the
    // frame would not fit in the memory the machine has.
    FrameBuffers(int32_t width, int32_t height);

    float* rgba() const { return m_rgba.get(); }
    float* depth() const { return m_depth.get(); }
    int32_t width() const { return m_width; }
    int32_t height() const { return m_height; }

private:
    struct Free {
        void operator()(float* p) const noexcept;
    };
    std::unique_ptr<float, Free> m_rgba, m_depth;
    int32_t m_width, m_height;
};

// Renders `scene` through `camera` (eye and axes in world coordinates, width
// and height those of `out`) into `out`. Raises Error naming a bad setting,
// an unusable backend or a cancellation of the field preparation.
FrameResult render_frame(const Scene& scene, const CameraView& camera, const FrameSettings& settings,
                         FrameBuffers& out, const FramePoll& poll);

// The optical depth of `scene` along each ray of the ray list `rays` (projection Rays, width x height
// rays) at `samples` evenly spaced points of its segment, into out[ray * samples + k]
// (render/depth_profiles.h): the columns of a shadow map. The CPU traces them; the settings are a
// frame's (mode, threads, early termination, step cap). Raises Error as render_frame does.
FrameResult render_depth_profiles(const Scene& scene, const CameraView& rays, const FrameSettings& settings,
                                  int32_t samples, float* out, const FramePoll& poll);

}  // namespace tetvol
