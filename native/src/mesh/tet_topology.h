// SPDX-License-Identifier: GPL-3.0-or-later
//
// Vertex and face numbering of one tetrahedron, written down once.
//
// Vertices follow VTK_TETRA: 0, 1, 2 counter-clockwise seen from vertex 3, so a
// tet with positive orientation has det[v1-v0, v2-v0, v3-v0] > 0. Face k is the
// face opposite vertex k; kTetFace[k] lists its vertices in the order whose
// right-hand normal points out of a positively oriented tet.
//
// A neighbour reference packs a tet index and one of its faces into one int32:
// (tet << 2) | face, or a negative value on the mesh boundary: kNoNeighbor in
// the mesh, and in the render records also kBoundaryFinal for a boundary face
// whose plane has every vertex of the mesh behind it, so that a ray leaving
// through it can never come back.
#pragma once

#include <cstdint>

#include "../common/host_device.h"

namespace tetvol {

constexpr int32_t kNoNeighbor = -1;
constexpr int32_t kBoundaryFinal = -2;

TETVOL_HD inline int32_t tet_face_vertex(int face, int i) {
    // Rows: faces 0..3; outward order for a positively oriented tet.
    constexpr int8_t table[4][3] = {{1, 2, 3}, {0, 3, 2}, {0, 1, 3}, {0, 2, 1}};
    return table[face][i];
}

TETVOL_HD inline int32_t pack_face_ref(int32_t tet, int face) { return (tet << 2) | face; }
TETVOL_HD inline int32_t face_ref_tet(int32_t ref) { return ref >> 2; }
TETVOL_HD inline int face_ref_face(int32_t ref) { return ref & 3; }

// Rank of ids[k] among the four distinct vertex indices of a tet: the slot of
// face k in a render record (kernels/mesh_view.h).
TETVOL_HD inline int vertex_rank(const int32_t ids[4], int k) {
    return (ids[k] > ids[0]) + (ids[k] > ids[1]) + (ids[k] > ids[2]) + (ids[k] > ids[3]);
}

// The XOR of a tet's four vertex indices (its render record: with three of
// them known, the fourth).
TETVOL_HD inline int32_t vertex_xor(const int32_t ids[4]) { return ids[0] ^ ids[1] ^ ids[2] ^ ids[3]; }

// A tet's row of the render topology (kernels/mesh_view.h) from the tet
// beyond each face k (kNoNeighbor where there is none): beyond[k] at slot
// vertex_rank(ids, k).
TETVOL_HD inline void render_row(const int32_t ids[4], const int32_t beyond[4], int32_t row[4]) {
    for (int k = 0; k < 4; ++k) row[vertex_rank(ids, k)] = beyond[k];
}

// Largest tet count whose face references fit in an int32.
constexpr int64_t kMaxTets = (int64_t(1) << 29) - 1;

}  // namespace tetvol
