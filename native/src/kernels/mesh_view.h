// SPDX-License-Identifier: GPL-3.0-or-later
//
// The render-time mesh as plain arrays, read by every backend. The host owner
// (render/prepared_mesh.h) builds them once per mesh (geometry) and once per
// field (vertex records, gradients); kernels take a MeshView by value.
//
// Memory per tet: one TetRecord (32 B: four vertex indices and four neighbour
// references, so one step of the walk touches one 32-byte record), plus per
// vertex a Vec4f (position relative to the mesh centre, scalar: 16 B) and a
// Green–Gauss gradient (12 B), read only at isosurface hits. Barycentric data
// is not stored: the walk gets barycentric coordinates at entry and exit from
// the 2D orientation tests it already computes (kernels/ray_frame.h), which
// saves the 36 B/tet of a per-tet inverse matrix (method §2.3).
#pragma once

#include <cstdint>

#include "../common/vec.h"

namespace tetvol {

struct alignas(32) TetRecord {
    int32_t v[4];   // vertex indices, positive orientation
    int32_t nb[4];  // neighbour across face k (opposite v[k]) as (tet << 2) | face, or -1
};

// A boundary face: its vertices in outward order (the ray enters the mesh
// through it when they project clockwise), and the tet face it belongs to.
struct BoundaryFace {
    int32_t v[3];
    int32_t face_ref;  // (tet << 2) | face
};

// Bounding-volume hierarchy node over boundary faces, depth-first layout: an
// interior node's first child follows it, `index` is the second child; a leaf
// (count > 0) holds faces [index, index + count).
struct alignas(32) BvhNode {
    float lo[3];
    int32_t index;
    float hi[3];
    int32_t count;  // > 0: leaf; <= 0: interior, split axis = -count
};

struct MeshView {
    const TetRecord* tets = nullptr;
    int32_t num_tets = 0;
    const Vec4f* verts = nullptr;          // x, y, z (local), scalar
    const Vec3f* grads = nullptr;          // Green–Gauss vertex gradients (local frame = world axes)
    int32_t num_verts = 0;
    const BoundaryFace* faces = nullptr;   // in BVH leaf order
    int32_t num_faces = 0;
    const BvhNode* nodes = nullptr;
    int32_t num_nodes = 0;
    Vec3f bounds_lo{0, 0, 0};              // local bounding box of the used vertices
    Vec3f bounds_hi{0, 0, 0};
    float scale = 1.0f;                    // bounding-box diagonal, for relative tolerances
    bool convex = false;                   // every boundary face is final: a line enters at most once
};

}  // namespace tetvol
