// SPDX-License-Identifier: GPL-3.0-or-later
//
// The longest-edge bisection of the Kuhn triangulation (Maubach's bisection
// in three dimensions) as a hierarchy of diamonds, the form in which the
// adaptive grid conversion (grid_bisection.cpp) stores and walks it.
//
// A tet of the hierarchy is an ordered simplex (v0, v1, v2, v3) with a tag k:
// its refinement edge is v0 -- vk, bisected at its midpoint z into
// (v0 .. v(k-1), z, v(k+1) .. v3) and (v1 .. vk, z, v(k+1) .. v3), tag k - 1
// (3 after 1). The roots are the Kuhn split of a cube of 2^L cells along its
// diagonal from node (0, 0, 0), tag 3; the cells' own Kuhn tets (mirrored
// cell by cell) are the finest level, 3L.
//
// Diamonds. The tets of one level that share a refinement edge are bisected
// together in any conforming mesh (Maubach's ordering is compatible), and
// that edge's midpoint identifies them: a diamond. In doubled coordinates (a
// grid node (i, j, k) is (2i, 2j, 2k), a cell's centre (2i+1, 2j+1, 2k+1))
// every diamond's centre p is an integer point whose smallest power of two
// h = 2^m (m the fewest trailing zero bits among its coordinates) is the
// diamond's scale: where all three coordinates are odd multiples of h it is
// the centre of a cube of side 2h (6 tets around its diagonal, level
// 3(L - m)), two odd: a face's centre (4 tets around a face diagonal, one
// level finer), one odd: an edge's midpoint (8 tets around it, two levels
// finer). Cells are the cube diamonds of m = 0; nodes carry every other. The
// shape of a diamond depends on its type and the next bit (m + 1) of its
// coordinates only (where its cubes sit in their parents), a key of 56
// values, and its tets' vertices are p + h o with offsets o in {-1, 0, 1}^3:
// 336 tet classes in all, whatever the scale. A tet is its diamond's centre
// and its class; its children, and its twin across each face (the tet of its
// level beyond it), are its centre moved by a fixed offset and a class, all
// in tables. The tables come from bisecting a cube of 2^3 cells down to its
// cells and reading off every tet (hierarchy_tables), and checking that each
// class gives one answer everywhere.
#pragma once

#include <cstdint>
#include <vector>

namespace tetvol {

// The nine directions u whose half-spaces u . x <= c bound every tet of the hierarchy (its faces lie
// in planes x_a = c and x_a +- x_b = c, and its edges run along axes, face and cube diagonals).
constexpr int kDirections = 9;
constexpr int kDirection[kDirections][3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}, {1, 1, 0}, {1, -1, 0},
                                            {0, 1, 1}, {0, 1, -1}, {1, 0, 1}, {1, 0, -1}};

struct HierarchyClass {
    int32_t off[4][3];     // vertices in Maubach order: centre + h * off (doubled coordinates)
    int8_t ext_lo[kDirections], ext_hi[kDirections];  // extent of u . off over the vertices
    int8_t tag;            // refinement edge v0 -- v[tag]
    int8_t newest;         // the vertex its parent's bisection made (the parent's centre)
    int8_t type;           // 0: cube diamond (6 tets), 1: face (4), 2: edge (8)
    int8_t positive;       // the offsets' determinant is positive
    // Face f's slot in the stored vertex order, [mirrored][f]: positively oriented in the world, the
    // tet keeps its order (mirrored: the index-to-world map's determinant negative) or swaps its
    // vertices 2 and 3.
    int8_t slot[2][4];
    int16_t key;           // its diamond's key
    int8_t pos;            // its place among its diamond's tets
    // Children (bisect's first and second): centre + (h / 2) * child_delta, class child_class, scale
    // m + child_dm (0 or -1).
    int8_t child_delta[2][3];
    int16_t child_class[2];
    int8_t child_dm[2];
    // The twin across face f (opposite vertex f): centre + h * twin_delta, class twin_class, the
    // shared face its face twin_face.
    int8_t twin_delta[4][3];
    int16_t twin_class[4];
    int8_t twin_face[4];
    // Inverse of the edge matrix in offset units (rows off[r + 1] - off[0]): the linear
    // interpolant's gradient is inverse * (f1 - f0, f2 - f0, f3 - f0) / (h / 2) in node units.
    double inverse[3][3];
    // Cube classes (type 0; at scale 0 the cells' own tets): a vertex's corner of the cube (bit 2 x,
    // bit 1 y, bit 0 z), and at each corner q the departure of each monomial xy, yz, xz, xyz (of
    // the corner's cube coordinates) from the tet's linear interpolant of it (an integer: the tet
    // is unimodular): a trilinear field's departure from the tet's interpolant at corner q is the
    // sum over the monomials of its coefficient times residual[q][m].
    int8_t corner[4];
    double residual[8][4];
    int8_t other[4];       // the cube's corners that are not its vertices
};

struct HierarchyTables {
    std::vector<HierarchyClass> classes;
    int16_t first[64] = {};  // a key's classes are [first, first + count), by pos
    int8_t count[64] = {};
};

// Built once, on first use (thread-safe), from a bisected cube; raises Error(Internal) if a class
// gives two answers.
const HierarchyTables& hierarchy_tables();

// The key and scale m of a diamond centre p (doubled coordinates, not all zero): the set of
// coordinates that are odd multiples of 2^m (bits 0..2) and their bits m + 1 (bits 3..5).
inline int diamond_key(const int32_t p[3], int& m) {
    const uint32_t all = static_cast<uint32_t>(p[0] | p[1] | p[2]);
    m = __builtin_ctz(all);
    int odd = 0, next = 0;
    for (int a = 0; a < 3; ++a) {
        odd |= ((p[a] >> m) & 1) << a;
        next |= ((p[a] >> (m + 1)) & 1) << a;
    }
    return odd | next << 3;
}

}  // namespace tetvol
