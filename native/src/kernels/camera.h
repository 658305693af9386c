// SPDX-License-Identifier: GPL-3.0-or-later
//
// Primary rays, one through each pixel centre; row 0 is the top of the image.
// The camera describes its image window on the plane at unit distance
// (perspective) or in world units (orthographic), so field of view, aspect
// ratio, sensor fit and lens shift all reduce to the window's four bounds.
// A ray list (Projection::Rays) is no camera: each pixel of a width x height
// image is one given ray, as queries along arbitrary rays need (the light a
// point receives: lighting/light_cache in the Python package).
#pragma once

#include <cmath>
#include <cstdint>

#include "../common/vec.h"

namespace tetvol {

// Rays: pixel (px, py) is ray py * width + px of CameraView::rays; rays see
// their whole line, as orthographic ones do, clipped to [near, far].
enum class Projection : int32_t { Perspective = 0, Orthographic = 1, Rays = 2 };

struct CameraView {
    Projection projection = Projection::Perspective;
    Vec3d eye{0, 0, 0};  // world coordinates
    Vec3d forward{0, 0, -1};
    Vec3d right{1, 0, 0};
    Vec3d up{0, 1, 0};
    double x0 = -1, x1 = 1;  // image window along right
    double y0 = -1, y1 = 1;  // image window along up (y1 is the top row)
    double near_dist = 0.0;   // clip distances along each ray
    double far_dist = 1e300;
    int32_t width = 1, height = 1;
    // Rays: 6 doubles per pixel, the ray's origin and the vector to its end
    // (a segment from a to b: b - a); the ray runs along its direction and
    // ends there (ray_far). The CPU reads it; the CUDA backend refuses ray lists.
    const double* rays = nullptr;
};

// Origin and direction (unit, but for a ray list's) of the ray through the image point (fx, fy), in
// pixels from the top-left corner of the image (a pixel's centre is at
// (px + 0.5, py + 0.5)), in double.
TETVOL_HD inline void camera_ray_at(const CameraView& c, double fx, double fy, Vec3d& origin, Vec3d& dir) {
    const double sx = c.x0 + fx * (c.x1 - c.x0) / c.width;
    const double sy = c.y1 - fy * (c.y1 - c.y0) / c.height;
    if (c.projection == Projection::Perspective) {
        origin = c.eye;
        dir = normalize(c.forward + c.right * sx + c.up * sy);
    } else if (c.projection == Projection::Rays) {
        const double* r = c.rays + 6 * (static_cast<int64_t>(fy) * c.width + static_cast<int64_t>(fx));
        origin = Vec3d{r[0], r[1], r[2]};
        dir = normalize(Vec3d{r[3], r[4], r[5]});
    } else {
        origin = c.eye + c.right * sx + c.up * sy;
        dir = c.forward;
    }
}

// Where the ray of pixel `pixel` (py * width + px) stops: a ray list's at its
// segment's end (or far_dist, if nearer), a camera's at far_dist.
TETVOL_HD inline double ray_far(const CameraView& c, int64_t pixel) {
    if (c.projection != Projection::Rays) return c.far_dist;
    const double* r = c.rays + 6 * pixel + 3;
    const double end = sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2]);
    return end < c.far_dist ? end : c.far_dist;
}

// The ray through the centre of pixel (px, py).
TETVOL_HD inline void camera_ray(const CameraView& c, int32_t px, int32_t py, Vec3d& origin, Vec3d& dir) {
    camera_ray_at(c, px + 0.5, py + 0.5, origin, dir);
}

}  // namespace tetvol
