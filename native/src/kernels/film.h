// SPDX-License-Identifier: GPL-3.0-or-later
//
// The film: what becomes of each camera sample's colour and depth. A pixel
// takes n x n samples on a regular sub-pixel grid (a box filter, as rendering
// at n times the resolution and averaging would give), its depth is the
// nearest sample's first isosurface hit, measured along the ray or along the
// camera's forward axis (Blender's Z pass), and once all samples are in, a
// background colour may be composited behind the premultiplied result. The
// CPU tile loop and the CUDA kernel both run these functions.
#pragma once

#include <cstdint>

#include "../common/vec.h"
#include "camera.h"

namespace tetvol {

struct FilmParams {
    int32_t samples_per_axis = 1;    // n: n * n samples per pixel
    bool depth_along_axis = false;   // depth along the camera's forward axis, not along the ray
    bool has_background = false;
    Vec4f background{0, 0, 0, 0};    // premultiplied RGBA behind everything
};

// The sample grid is the image at n times the resolution: sample (sx, sy)
// belongs to pixel (sx / n, sy / n) and its ray passes through the centre of
// its sub-pixel.
TETVOL_HD inline void sample_ray(const CameraView& cam, const FilmParams& film, int64_t sx, int64_t sy,
                                 Vec3d& origin, Vec3d& dir) {
    const double inv = 1.0 / film.samples_per_axis;
    camera_ray_at(cam, (static_cast<double>(sx) + 0.5) * inv, (static_cast<double>(sy) + 0.5) * inv, origin, dir);
}

// The depth the film records for a hit at ray distance `t` along `dir`.
TETVOL_HD inline float film_depth(const CameraView& cam, const FilmParams& film, float t, const Vec3f& dir) {
    if (!film.depth_along_axis || !(t < INFINITY)) return t;
    return static_cast<float>(t * (dir.x * cam.forward.x + dir.y * cam.forward.y + dir.z * cam.forward.z));
}

// Adds one sample to its pixel (rgba: the pixel's 4 floats, depth: its depth),
// both cleared to 0 and +inf before the first sample.
TETVOL_HD inline void film_add(const FilmParams& film, float* rgba, float* depth, const float sample[4],
                               float sample_depth) {
    const int32_t n = film.samples_per_axis;
    if (n == 1) {
        for (int c = 0; c < 4; ++c) rgba[c] = sample[c];
    } else {
        const float w = 1.0f / static_cast<float>(n * n);
        for (int c = 0; c < 4; ++c) rgba[c] += w * sample[c];
    }
    if (depth && sample_depth < *depth) *depth = sample_depth;
}

// Once a pixel has all its samples: the background behind it.
TETVOL_HD inline void film_finish(const FilmParams& film, float* rgba) {
    if (!film.has_background) return;
    const float behind = 1.0f - rgba[3];
    rgba[0] += behind * film.background.x;
    rgba[1] += behind * film.background.y;
    rgba[2] += behind * film.background.z;
    rgba[3] += behind * film.background.w;
}

}  // namespace tetvol
