// SPDX-License-Identifier: GPL-3.0-or-later
//
// Adaptive, error-bounded conversion of a regular grid: the leaves of the
// longest-edge bisection of the Kuhn triangulation (Maubach's bisection, as
// diamonds: grid_hierarchy.h), refined until each tet's linear interpolant is
// within a tolerance of the grid's trilinear interpolant inside it; where
// even a cell's own Kuhn tet is not, the tet renders its cell's trilinear
// interpolant (GridCells).
//
// Why this hierarchy: every tet of it is a vertex-ordered simplex whose
// refinement edge is fixed by its order and a tag (Maubach 1995), the Kuhn
// cube's six tets are ordered compatibly, so a set of split diamonds closed
// under their parents gives conforming leaves. Every vertex is a grid node
// (bisection stops at the cells' own Kuhn tets), so the mesh interpolates the
// grid at its vertices, and its tets come in a bounded number of shapes (336
// classes up to scale), none of them slivers. The choice of scheme and what
// it measured: docs/method.md, Adaptive grid conversion.
#pragma once

#include <vector>

#include "grid_to_tets.h"

namespace tetvol {

struct GridTolerance {
    double value = 0.0;          // the main field's, in its units, > 0
    std::vector<double> extra;   // one per further field, >= 0, in that field's units
};

// The measure. Inside a cell the trilinear interpolant minus a linear function
// is multilinear, so its extremes are at the cell's corners: a tet's deviation
// from the trilinear interpolant is at most the largest |grid value - L(node)|
// over the corners of every cell it has volume in (L its linear interpolant,
// extended). A tet is bisected while that bound is over the tolerance, for the
// main field and each further field against its own tolerance. With
// activity.cull_by_value an error counts only where it can show: a node whose
// closed interval between the two values meets an open interval of positive
// extinction or holds an isovalue (GridActivity's rule; a further field with
// light intervals: meets one of them) counts; a node over the tolerance whose
// interval does not counts through its cells, each that the tet has volume in
// whose corners' values and interpolant values span a visible range (the
// error inside a cell is a blend of its corners' and lies in that range).
// Isosurfaces: a tet with a nonzero deviation D whose range of grid values
// over the corners of its cells and their face neighbours, widened by D, holds
// an isovalue is bisected too (grid_bisection.cpp, iso_near, says why). A tet
// at the finest level still over any of these renders its cell's trilinear
// interpolant (its GridCells record). Tets crossing the box's boundary are
// bisected, tets outside it dropped; with cull_by_value, linear leaves whose
// four vertices' range is not visible and trilinear ones whose cell's is not
// are dropped too (their interpolant has zero extinction and no isosurface).
// A cell mask is not supported. Vertex values are the grid's; gradients the
// full grid's (grid_node_gradients, on first use). The mesh's tets come in
// brick order of their diamonds' centres, its vertices numbered by parity
// (number_by_parity), and it is built from its parts (TetMeshParts): the
// neighbours from the hierarchy's tables, conforming by construction.
// max_node_error: the largest deviation the measure counted in a tet it left
// linear (at most the tolerance).
GridConversion adaptive_grid_to_tets(const double* values, int64_t nx, int64_t ny, int64_t nz,
                                     const double* index_to_world, const GridTolerance& tolerance,
                                     const GridActivity& activity, const std::string& field, int threads,
                                     const std::function<bool(double)>& poll, const std::vector<GridField>& extra = {},
                                     int64_t max_bytes = 0);

}  // namespace tetvol
