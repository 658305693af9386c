// SPDX-License-Identifier: GPL-3.0-or-later
//
// Regular grid to tetrahedra, built from the grid's structure: grid nodes
// become shared vertices, each kept cell 6 tets (Kuhn split along its main
// diagonal, the same cut the hexahedron splitter makes on a structured grid)
// or 5 tets (a central tet and four corners, mirrored on alternate cells so
// shared faces agree). Only kept cells become tets and only their nodes
// vertices, compactly numbered.
//
// Nothing is searched or validated after the fact: the tets are positively
// oriented by construction, their neighbours come from template tables (the
// tet across each face, in this cell or the next), the boundary is the faces
// whose neighbour cell is not kept, components are those of the kept cells,
// and the work runs in parallel. Cells are numbered in bricks of 8^3 in
// Morton order (bricks in Morton order too) and vertices by first use along
// them, so neighbouring rays and consecutive steps touch nearby memory
// without a sort.
//
// Vertex gradients are the Green–Gauss (volume-weighted) mean over the tets of
// every grid cell around the node, kept or not, so shading does not change
// when culling drops the cells next to a surface: with every cell kept they
// equal the mesh's own Green–Gauss gradients.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "tet_mesh.h"

namespace tetvol {

struct GridActivity {
    const uint8_t* mask = nullptr;  // (nx-1)(ny-1)(nz-1) cells, C order; nonzero keeps the cell
    // Or cull by value: a cell is kept when its value range [lo, hi] meets an
    // open interval where the extinction is positive, or contains an isovalue.
    bool cull_by_value = false;
    std::vector<double> support_lo, support_hi;  // open intervals (lo, hi); infinities allowed
    std::vector<double> isovalues;
};

// A further field sampled on the same nodes (a fire's heat beside its density):
// stored under `name`; with cull_by_value, a cell is kept too where its range
// meets one of the open intervals (lo, hi) (where the field gives light).
struct GridField {
    std::string name;
    const double* values = nullptr;
    std::vector<double> support_lo, support_hi;
};

struct GridConversion {
    std::unique_ptr<TetMesh> mesh;  // the field under `field`, its full-grid gradients given
    int64_t cells_total = 0;
    int64_t cells_kept = 0;
};

// values: nx * ny * nz node values in C order (x slowest). index_to_world: 4x4
// row-major affine matrix applied to (i, j, k, 1), finite and invertible.
// poll(fraction) is called now and then; returning true stops with
// Error(Cancelled).
GridConversion grid_to_tets(const double* values, int64_t nx, int64_t ny, int64_t nz, const double* index_to_world,
                            int split, const GridActivity& activity, const std::string& field, int threads,
                            const std::function<bool(double)>& poll, const std::vector<GridField>& extra = {});

}  // namespace tetvol
