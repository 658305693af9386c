// SPDX-License-Identifier: GPL-3.0-or-later
//
// Conforming splits of linear cells into tetrahedra, and of quadratic
// tetrahedra into eight linear ones. Node order is VTK's for every type.
//
// Conformity comes from one rule applied by every cell: a quadrilateral face
// is cut along the diagonal through its lowest global vertex index. Two cells
// sharing a quad therefore cut it the same way, whatever their types.
//  * pyramid: its base by the rule -> 2 tets;
//  * wedge: the lowest vertex V with the opposite triangle, plus the pyramid
//    from V over the remaining quad, cut by the rule -> 3 tets;
//  * hexahedron: the lowest vertex V with each of the three faces not
//    touching V, each cut by the rule -> 6 tets (on a structured grid, where V
//    is always the cell's first corner, this is the Kuhn split);
//  * tetra10: four corner tets and the inner octahedron cut along its shortest
//    diagonal -> 8 tets; faces split through their mid-edge nodes, so
//    neighbours agree.
// Orientation is left to TetMesh, which re-orients inverted tets.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace tetvol {

enum class CellType { Tetra, Tetra10, Pyramid, Wedge, Hexahedron };

int nodes_per_cell(CellType type);
int tets_per_cell(CellType type);

// cells: count * nodes_per_cell(type) global vertex indices. points (n*3) are
// needed only for tetra10 (shortest diagonal). Appends tets (4 indices each).
void split_cells(CellType type, const int64_t* cells, int64_t count, const double* points, int64_t num_points,
                 std::vector<int64_t>& tets);

}  // namespace tetvol
