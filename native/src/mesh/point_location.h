// SPDX-License-Identifier: GPL-3.0-or-later
//
// Locating many points in a tet mesh (probing a field at given places): for
// each point the tet that holds it and its barycentric weights there.
#pragma once

#include <cstdint>
#include <vector>

#include "../common/cancel.h"
#include "tet_mesh.h"

namespace tetvol {

struct PointLocation {
    std::vector<int32_t> tet;      // per point: the mesh tet holding it, or -1 outside the mesh
    std::vector<double> weights;   // 4 per point: its barycentric weights of that tet's vertices (0 outside)
};

// The tets are bucketed by their bounding boxes in a uniform grid of about
// one bucket per tet over the mesh's box; a point tests the tets of its bucket.
// A point on a face shared by tets takes the most interior one (the largest
// smallest weight), as TetMesh::locate does; within 1e-9 of the boundary
// (relative weight) counts as inside. Flat tets hold nothing.
PointLocation locate_points(const TetMesh& mesh, const double* points, int64_t count, int threads,
                            Canceller& cancel);

}  // namespace tetvol
