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
    int64_t cells_kept = 0;          // by the full split's rule (GridActivity), adaptive or not
    // Adaptive conversions (grid_bisection.h): the largest deviation from the
    // grid's trilinear interpolant the measure counted in a tet it left linear
    // (its bound over the corners of the tet's cells), in the values' units.
    double max_node_error = 0.0;
    int64_t trilinear_tets = 0;      // tets rendering their cell's trilinear interpolant
};

// values: nx * ny * nz node values in C order (x slowest). index_to_world: 4x4
// row-major affine matrix applied to (i, j, k, 1), finite and invertible.
// poll(fraction) is called now and then; returning true stops with
// Error(Cancelled). trilinear: the mesh renders the grid's own trilinear
// interpolant inside each cell (TetMesh::grid_cells), else the tets' linear one.
// max_bytes > 0: the memory budget (check_grid_budget), checked once the kept
// cells are counted, before the tets are made.
GridConversion grid_to_tets(const double* values, int64_t nx, int64_t ny, int64_t nz, const double* index_to_world,
                            int split, const GridActivity& activity, const std::string& field, int threads,
                            const std::function<bool(double)>& poll, const std::vector<GridField>& extra = {},
                            bool trilinear = false, int64_t max_bytes = 0);

// The memory a conversion is estimated to hold at its peak, from what it keeps: a tet's share of the mesh
// and its render data (measured: 51-56 bytes a tet on a dense 97^3 grid and on smoke.vdb culled, with
// the tets' vertex records, neighbours, boundary and the render geometry) and a grid node's (the copy
// kept for gradients on first use: a double and an index). The grid given is the caller's and not counted.
constexpr int64_t kGridBytesPerTet = 56;
constexpr int64_t kGridBytesPerNode = 12;
// Fails with Error(OverBudget) where a grid of nx * ny * nz nodes making `tets` tets from `kept` cells
// would take more than max_bytes (> 0; 0: no budget), naming the grid, the estimate and the budget.
void check_grid_budget(int64_t nx, int64_t ny, int64_t nz, int64_t kept, int64_t tets, int64_t max_bytes);
// The shared parts of the grid conversions' reports: the box of nv points (x, y, z each in
// `points`; zeros for none), and the quality of a tet whose corners are index-space offsets mapped
// by index_to_world's 3x3 part (6 sqrt 2 |volume| over the longest edge cubed: 1 for a regular tet).
void set_point_bounds(const std::vector<double>& points, int64_t nv, int threads, MeshReport& report);
double grid_tet_quality(const double* index_to_world, const double off[4][3]);
// The cells the full split keeps (grid_cell_kept), counted in parallel.
int64_t count_kept_cells(const double* values, int64_t nx, int64_t ny, int64_t nz, const GridActivity& activity,
                         const std::vector<GridField>& extra, int threads);

// Checks a grid before any conversion: at least 2 nodes per axis, a finite
// index_to_world as checked_affine checks it, distinct field names, finite
// values (the first offender named). Returns index_to_world's
// relative_determinant (common/affine.h): its sign is the map's orientation.
double check_grid(const double* values, int64_t nx, int64_t ny, int64_t nz, const double* index_to_world,
                  const std::string& field, int threads, const std::vector<GridField>& extra);

// GridActivity's rule for a value range [lo, hi] of the main field: it meets
// an open interval where the extinction is positive, or holds an isovalue.
bool value_range_visible(double lo, double hi, const GridActivity& activity);
// A further field's range meets one of its open intervals (where it gives light).
bool field_range_glows(double lo, double hi, const GridField& f);
// The rules above over a set of nodes (a cell's corners, a tet's vertices):
// range_of(grid, lo, hi) gives a grid's range over them.
template <typename RangeOf>
bool nodes_seen(const double* values, const GridActivity& activity, const std::vector<GridField>& extra,
                RangeOf&& range_of) {
    double lo, hi;
    range_of(values, lo, hi);
    if (value_range_visible(lo, hi, activity)) return true;
    for (const GridField& f : extra) {  // a further field keeps where it gives light
        if (f.support_lo.empty()) continue;
        range_of(f.values, lo, hi);
        if (field_range_glows(lo, hi, f)) return true;
    }
    return false;
}

// Whether the full split keeps cell (i, j, k): the mask, else the rules above
// over the cell's eight corners, else every cell.
bool grid_cell_kept(const double* values, int64_t nx, int64_t ny, int64_t nz, const GridActivity& activity,
                    const std::vector<GridField>& extra, int64_t i, int64_t j, int64_t k);

// Renumbers vertices by grid parity: vertex_node (each vertex's C-order node, in the order to keep)
// becomes 8 times each vertex's rank among the vertices of its parity ((i & 1) << 2 | (j & 1) << 1 |
// (k & 1)) plus that parity, with copies of vertex 0's node where a parity has fewer vertices (used
// by no tet), and vertex[node] each listed node's new index (GridCells: a kernel reads a vertex's
// corner in its cell from its index alone).
void number_by_parity(UninitializedVector<int64_t>& vertex_node, UninitializedVector<int32_t>& vertex, int64_t ny,
                      int64_t nz, int threads);

// World-space Green–Gauss gradients of the 6-split (Kuhn) interpolant of the
// whole grid at the given nodes (C-order node indices): the mean over the
// Kuhn tets of every cell around each node, what grid_to_tets gives its
// vertices with split 6 (to rounding: summed in another order).
UninitializedVector<double> grid_node_gradients(const double* values, int64_t nx, int64_t ny, int64_t nz,
                                                const double* index_to_world, const int64_t* nodes, int64_t count,
                                                int threads);

}  // namespace tetvol
