// SPDX-License-Identifier: GPL-3.0-or-later
//
// Regular grid to tetrahedra (method §1): grid nodes become shared vertices,
// each cell becomes 6 tets (Kuhn split along its main diagonal, the same cut
// the hexahedron splitter makes on a structured grid) or 5 tets (a central
// tet and four corners, mirrored on alternate cells so shared faces agree).
// Only active cells are kept and only their vertices, with compact indices.
//
// Vertex gradients are the Green–Gauss (volume-weighted) mean over the tets of
// every grid cell around the node, kept or not, so shading does not change
// when culling drops the cells next to a surface: with every cell kept they
// equal the mesh's own Green–Gauss gradients.
#pragma once

#include <cstdint>
#include <functional>
#include <vector>

namespace tetvol {

struct GridActivity {
    const uint8_t* mask = nullptr;  // (nx-1)(ny-1)(nz-1) cells, C order; nonzero keeps the cell
    // Or cull by value: a cell is kept when its value range [lo, hi] meets an
    // open interval where the extinction is positive, or contains an isovalue.
    bool cull_by_value = false;
    std::vector<double> support_lo, support_hi;  // open intervals (lo, hi); infinities allowed
    std::vector<double> isovalues;
};

struct GridTets {
    std::vector<double> points;     // n * 3, world coordinates
    std::vector<int64_t> tets;      // m * 4
    std::vector<double> values;     // n
    std::vector<double> gradients;  // n * 3: Green–Gauss over the whole grid (see below)
    int64_t cells_total = 0;
    int64_t cells_kept = 0;
};

// values: nx * ny * nz node values in C order (x slowest). index_to_world: 4x4
// row-major matrix applied to (i, j, k, 1). poll(fraction) is called about
// every million cells; returning true stops with Error(Cancelled).
GridTets grid_to_tets(const double* values, int64_t nx, int64_t ny, int64_t nz, const double* index_to_world,
                      int split, const GridActivity& activity, const std::function<bool(double)>& poll);

}  // namespace tetvol
