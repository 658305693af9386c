// SPDX-License-Identifier: GPL-3.0-or-later
//
// Builds the BVH over boundary faces: median splits on the longest axis of
// the face centroids, at most kBvhLeafSize faces per leaf, nodes in
// depth-first order; then the four-wide form kernels/boundary_query.h reads.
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

// The same tree four-wide (kernels/mesh_view.h, BvhWideNode): each wide node
// holds a binary node's children, or their children where they are interior,
// so it has two to four slots; depth first, root first. Same boxes, same
// leaves, about a third of the nodes.
UninitializedVector<BvhWideNode> widen_bvh(const UninitializedVector<BvhNode>& nodes);

}  // namespace tetvol
