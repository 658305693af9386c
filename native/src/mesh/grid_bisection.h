// SPDX-License-Identifier: GPL-3.0-or-later
//
// Adaptive, error-bounded conversion of a regular grid: the leaves of the
// longest-edge bisection of the Kuhn triangulation (Maubach's bisection),
// refined only where a tet's linear interpolant misses a grid value inside it
// by more than a tolerance.
//
// Why this hierarchy: every tet of it is a vertex-ordered simplex whose
// refinement edge is fixed by its order and a tag (Maubach 1995), the Kuhn
// cube's six tets are ordered compatibly, so any mesh of its leaves can be
// made conforming by bisecting the tets that hold a hanging vertex, and that
// closure ends after a bounded number of rounds. Every vertex is a grid node
// (bisection stops at the cells' own Kuhn tets), so the mesh interpolates the
// grid at its vertices (before the fit, grid_bisection.cpp), and its tets
// come in a bounded number of shapes, none of them slivers.
//
// Conformity is checked here, not assumed: a leaf is bisected while one of
// its edges has a mesh vertex at its midpoint, the first place a neighbour's
// finer tets put a vertex on a shared face; the render geometry then counts
// hanging faces anyway (the tests require none). The choice of scheme and
// what it measured: docs/method.md, Adaptive grid conversion.
#pragma once

#include <vector>

#include "grid_to_tets.h"

namespace tetvol {

struct GridTolerance {
    double value = 0.0;          // the main field's, in its units, > 0
    std::vector<double> extra;   // one per further field, >= 0, in that field's units
    bool fit = true;             // vertex values fitted by least squares (else the grid's)
};

// The error at a grid node is |grid value - the tet's linear interpolant|,
// for the main field and each further field against its own tolerance. With
// activity.cull_by_value the main field's error counts only where it can
// show: when the closed interval between the two values meets an open
// interval of positive extinction or holds an isovalue (GridActivity's rule);
// a further field with light intervals counts only where the interval meets
// one of them. A tet is bisected while its worst node (all grid nodes in the
// closed tet) is over its tolerance and its refinement edge has a grid node
// at its midpoint. With cull_by_value, leaves whose four vertices' range is
// not visible are dropped (their interpolant has zero extinction and no
// isosurface, so the image loses nothing). A cell mask is not supported.
// With tolerance.fit the vertex values are then the least-squares fit of the
// mesh to every grid node it holds, each node held within its tolerance
// under the same measure (fit_values in the .cpp says how and why); without
// it they are the grid's. Gradients are the full grid's (grid_node_gradients).
GridConversion adaptive_grid_to_tets(const double* values, int64_t nx, int64_t ny, int64_t nz,
                                     const double* index_to_world, const GridTolerance& tolerance,
                                     const GridActivity& activity, const std::string& field, int threads,
                                     const std::function<bool(double)>& poll, const std::vector<GridField>& extra = {});

}  // namespace tetvol
