// SPDX-License-Identifier: GPL-3.0-or-later
//
// Face adjacency of a tetrahedral mesh in linear time: every face is filed under
// its smallest vertex index (a counting sort), and faces with the same vertex
// triple are matched inside each small bucket.
#pragma once

#include <cstdint>
#include <vector>

#include "../common/uninitialized_vector.h"

namespace tetvol {

class Canceller;

// tets: m*4 vertex indices in [0, num_points). Writes neighbors (m*4 face
// references, kNoNeighbor on the boundary) and the sorted list of boundary face
// references. Throws Error(NonManifold) naming the face and its tets when more
// than two tets share a face; Error(Cancelled) when `cancel` says stop.
void compute_adjacency(const int32_t* tets, int64_t num_tets, int64_t num_points, int threads,
                       UninitializedVector<int32_t>& neighbors, std::vector<int32_t>& boundary,
                       Canceller* cancel = nullptr);

}  // namespace tetvol
