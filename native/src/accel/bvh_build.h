// SPDX-License-Identifier: GPL-3.0-or-later
//
// Builds the BVH over boundary faces that kernels/boundary_query.h traverses:
// median splits on the longest axis of the face centroids, at most
// kBvhLeafSize faces per leaf, nodes in depth-first order.
#pragma once

#include <vector>

#include "../common/uninitialized_vector.h"
#include "../kernels/mesh_view.h"

namespace tetvol {

constexpr int kBvhLeafSize = 4;

// Reorders `faces` into leaf order and returns the nodes. positions: local
// vertex positions. Boxes are padded by `pad` so the float slab test stays
// conservative. The result does not depend on `threads`.
UninitializedVector<BvhNode> build_face_bvh(UninitializedVector<BoundaryFace>& faces, const Vec3f* positions,
                                            float pad, int threads);

}  // namespace tetvol
