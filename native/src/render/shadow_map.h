// SPDX-License-Identifier: GPL-3.0-or-later
//
// How points read a shadow map: the optical depth from a light through a
// scene on a grid of (column, column, depth) laid across the light's beam,
// whose columns render/depth_profiles.h traces (lighting.py in the Python
// package lays the grid out: parallel columns for a sun, columns fanning out
// from a point light).
#pragma once

#include <cstdint>

#include "../common/vec.h"

namespace tetvol {

struct ShadowMapView {
    const float* depth = nullptr;  // n[0] x n[1] x n[2] optical depths, row-major (the depth index fastest)
    int32_t n[3] = {0, 0, 0};      // each >= 2
    // A world point x has local coordinates (u, v, w) = axes (x - origin); a point light's map
    // divides u and v by w (its columns are slopes). Its grid coordinates are (local - lo) / step.
    Vec3d origin{0, 0, 0};
    Vec3d axes[3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
    Vec3d lo{0, 0, 0}, step{1, 1, 1};
    bool point = false;
};

// For each of n world points (3 doubles each): its transmittance exp(-optical depth), trilinear in
// the grid, counting across the four columns around it only those whose optical depth grows over
// its depth cell (they pass through the medium there) wherever one does (a column beside the
// medium's side has none of the optical depth a point in the medium gets); and its bend, the
// largest second difference of the grid's transmittances along any axis at its cell's eight
// corners (0 on the grid's faces along that axis): where the interpolation may be off. Off the
// grid: 1 and 0. Optical depths are capped at 80 (an opaque isosurface's is infinite).
void sample_shadow_map(const ShadowMapView& map, const double* points, int64_t n, int threads, float* transmittance,
                       float* bend);

}  // namespace tetvol
