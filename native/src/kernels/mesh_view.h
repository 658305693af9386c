// SPDX-License-Identifier: GPL-3.0-or-later
//
// The render-time mesh as plain arrays, read by every backend. The host owner
// (render/prepared_mesh.h) builds them once per mesh (geometry) and once per
// field (vertex records, gradients); kernels take a MeshView by value.
//
// Memory per tet: 20 B of topology (the tet across each face, and the XOR of
// its four vertex indices), plus per vertex a Vec4f (position in the local
// frame, scalar: 16 B) and a Green–Gauss gradient (12 B), read only at
// isosurface hits; a cell field adds 4 B per tet. Barycentric data is not stored: the walk gets barycentric
// coordinates at entry and exit from the 2D orientation tests it already
// computes (kernels/ray_frame.h), which saves the 36 B/tet of a per-tet
// inverse matrix.
#pragma once

#include <cstdint>

#include "../common/vec.h"

namespace tetvol {

// A tet as the walk needs it: for each face, the tet beyond it, and one word
// from which the vertex a ray meets there follows.
//   next[4 t + k]: the tet across face k of tet t, or kNoNeighbor /
//       kBoundaryFinal (mesh/tet_topology.h). Faces are numbered by the rank
//       of their opposite vertex among the tet's four vertex indices (slot 0:
//       opposite the smallest index); the walk holds all four indices (they
//       are in its state), so the slot of its exit face costs three integer
//       comparisons.
//   vertex_xor[t]: the XOR of tet t's four vertex indices. Crossing face
//       (N, U, V) into tet t', the new vertex is vertex_xor[t'] ^ N ^ U ^ V;
//       on a boundary face, vertex_xor[t] ^ N ^ U ^ V is this tet's own
//       vertex opposite the face (what a ray entering the mesh there meets),
//       so eight lanes can load a valid vertex without checking which of
//       them are still inside.
// A step reads one neighbour and one XOR word, 20 bytes of topology per tet
// where a record of (next tet, new vertex) per face takes 32.
// A boundary face: its vertices in outward order (the ray enters the mesh
// through it when they project clockwise), and (tet << 2) | slot, slot being
// the face's rank-ordered number (its slot) in the tet's topology.
struct BoundaryFace {
    int32_t v[3];
    int32_t face_ref;
};

// Bounding-volume hierarchy node over boundary faces, depth-first layout: an
// interior node's first child follows it, `index` is the second child; a leaf
// (count > 0) holds faces [index, index + count). The build's form
// (accel/bvh_build.h); the renderer reads the wide form below.
struct alignas(32) BvhNode {
    float lo[3];
    int32_t index;
    float hi[3];
    int32_t count;  // > 0: leaf; <= 0: interior, split axis = -count
};

// The boundary BVH four-wide: the binary tree two levels at a time, a node's
// (up to) four child boxes side by side, so that its four slab tests run
// together. Slot i: count[i] > 0 a leaf, faces [child[i], child[i] + count[i]);
// count[i] == 0 the wide node child[i]; count[i] < 0 empty.
struct alignas(32) BvhWideNode {
    float lo[3][4];
    float hi[3][4];
    int32_t child[4];
    int32_t count[4];
};

struct MeshView {
    const int32_t* next = nullptr;         // 4 per tet, by slot
    const int32_t* vertex_xor = nullptr;   // 1 per tet
    int32_t num_tets = 0;
    const Vec4f* verts = nullptr;          // x, y, z (local), scalar
    const Vec3f* grads = nullptr;          // Green–Gauss vertex gradients (local frame = world axes)
    // A cell field (one value per tet, constant inside it): per render tet,
    // else null. The walk then gives all four vertices of the tet it enters
    // that value (kernels/tet_walk.h), so a segment is constant and a face
    // between tets is the jump it is; the vertex scalars are not read.
    const float* cell_values = nullptr;
    // An emission field (a second point field, kernels/emission_integral.h): its value per
    // render vertex in w (the records the frame builds for that field), else null.
    const Vec4f* emission_verts = nullptr;
    // A grid's own trilinear interpolant (kernels/trilinear_segment.h): tets
    // [0, trilinear_tets) take their field from a cell's record in
    // cell_bubble, its coefficients of xy, yz, xz, xyz in the cell's parity
    // frame (emission_cell_bubble: the emission field's), the record of tet t
    // being tet_cell[t], or t / tets_per_cell where tet_cell is null (the
    // full split's runs); a tet in no trilinear cell has a record of zeros. A
    // vertex's index & 7 is its grid parity. 16 B per cell, and 4 B per tet
    // with tet_cell; trilinear_tets 0: every tet is linear.
    const Vec4f* cell_bubble = nullptr;
    const Vec4f* emission_cell_bubble = nullptr;
    const int32_t* tet_cell = nullptr;
    int32_t trilinear_tets = 0;
    int32_t tets_per_cell = 0;
    int32_t num_verts = 0;
    const BoundaryFace* faces = nullptr;   // in BVH leaf order
    const int32_t* face_adjacent = nullptr;  // 3 per face: the boundary face across edge (v[j], v[j+1]), or -1
    int32_t num_faces = 0;
    const BvhWideNode* nodes = nullptr;     // the boundary BVH, root first
    int32_t num_nodes = 0;
    Vec3f bounds_lo{0, 0, 0};              // local bounding box of the used vertices
    Vec3f bounds_hi{0, 0, 0};
    float scale = 1.0f;                    // bounding-box diagonal, for relative tolerances
    bool convex = false;                   // every boundary face is final: a line enters at most once
};

}  // namespace tetvol
