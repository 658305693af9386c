// SPDX-License-Identifier: GPL-3.0-or-later
//
// The two ways the core makes a renderable mesh (a PreparedMesh), each one
// call: build_mesh from arrays (validated by TetMesh, then the render
// geometry) and convert_grid from a grid (the full split or the adaptive
// conversion, then the render geometry). The bindings convert types and call
// these; the C++ tests call them too.
#pragma once

#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "../mesh/grid_bisection.h"
#include "../mesh/grid_to_tets.h"
#include "../mesh/tet_mesh.h"
#include "prepared_mesh.h"

namespace tetvol {

// A tet mesh given as arrays (TetMesh's constructor says what each holds).
struct MeshArrays {
    std::vector<double> points;
    const int64_t* tets = nullptr;
    int64_t num_tets = 0;
    std::map<std::string, std::vector<double>> fields;
    std::map<std::string, UninitializedVector<double>> gradients;
    std::map<std::string, std::vector<double>> cell_fields;
};

// Validates the arrays into a TetMesh and builds its render geometry (Morton
// order where `reorder`). `poll` is asked about every 50 ms through both
// stages; true stops with Error(Cancelled).
std::shared_ptr<PreparedMesh> build_mesh(MeshArrays arrays, int threads, bool reorder,
                                         const std::function<bool()>& poll);

// A grid to convert (grid_to_tets.h and grid_bisection.h say what each holds).
struct GridRequest {
    const double* values = nullptr;  // nx * ny * nz, C order
    int64_t nx = 0, ny = 0, nz = 0;
    const double* index_to_world = nullptr;  // 4 x 4, row-major
    int split = 6;                           // the full split's tets per cell (5 or 6)
    GridActivity activity;
    std::string field = "value";
    std::vector<GridField> extra;
    // Non-empty: the adaptive conversion, held within tolerances[0] of the
    // main field's trilinear interpolant and tolerances[1 + i] of extra[i]'s.
    std::vector<double> tolerances;
    bool trilinear = false;  // the full split rendering each cell's trilinear interpolant
    int64_t max_bytes = 0;   // the conversion's memory budget (0: none)
    int threads = 0;
    // The fraction done (0 to 1 over both stages); true cancels.
    std::function<bool(double)> progress;
};

struct ConvertedGrid {
    std::shared_ptr<PreparedMesh> mesh;
    int64_t cells_total = 0;
    int64_t cells_kept = 0;
    int64_t trilinear_tets = 0;
    double max_node_error = 0.0;
};

ConvertedGrid convert_grid(const GridRequest& request);

}  // namespace tetvol
