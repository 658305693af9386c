// SPDX-License-Identifier: GPL-3.0-or-later
#include "cell_split.h"

#include <algorithm>

#include "../common/errors.h"
#include "tet_mesh.h"

namespace tetvol {

namespace {

const char* type_name(CellType type) {
    switch (type) {
        case CellType::Tetra: return "tetra";
        case CellType::Tetra10: return "tetra10";
        case CellType::Pyramid: return "pyramid";
        case CellType::Wedge: return "wedge";
        case CellType::Hexahedron: return "hexahedron";
    }
    return "?";
}

struct TetSink {
    std::vector<int64_t>& out;
    void add(int64_t a, int64_t b, int64_t c, int64_t d) {
        out.push_back(a);
        out.push_back(b);
        out.push_back(c);
        out.push_back(d);
    }
};

// Cuts quad (q0, q1, q2, q3) along the diagonal through its lowest index and
// emits the two triangles as tets with apex `apex`.
void quad_pyramid(TetSink& sink, int64_t apex, int64_t q0, int64_t q1, int64_t q2, int64_t q3) {
    const int64_t lowest = std::min({q0, q1, q2, q3});
    if (lowest == q0 || lowest == q2) {
        sink.add(q0, q1, q2, apex);
        sink.add(q0, q2, q3, apex);
    } else {
        sink.add(q1, q2, q3, apex);
        sink.add(q1, q3, q0, apex);
    }
}

void split_hexahedron(TetSink& sink, const int64_t* c) {
    constexpr int faces[6][4] = {{0, 1, 2, 3}, {4, 5, 6, 7}, {0, 1, 5, 4}, {1, 2, 6, 5}, {2, 3, 7, 6}, {3, 0, 4, 7}};
    int low = 0;
    for (int i = 1; i < 8; ++i)
        if (c[i] < c[low]) low = i;
    for (const auto& f : faces) {
        if (f[0] == low || f[1] == low || f[2] == low || f[3] == low) continue;
        quad_pyramid(sink, c[low], c[f[0]], c[f[1]], c[f[2]], c[f[3]]);
    }
}

void split_wedge(TetSink& sink, const int64_t* c) {
    // Relabellings that bring each vertex to position 0 and keep the wedge's
    // structure: bottom (0, 1, 2), top (3, 4, 5), vertical edges i -- i + 3.
    constexpr int perms[6][6] = {{0, 1, 2, 3, 4, 5}, {1, 2, 0, 4, 5, 3}, {2, 0, 1, 5, 3, 4},
                                 {3, 4, 5, 0, 1, 2}, {4, 5, 3, 1, 2, 0}, {5, 3, 4, 2, 0, 1}};
    int low = 0;
    for (int i = 1; i < 6; ++i)
        if (c[i] < c[low]) low = i;
    int64_t w[6];
    for (int i = 0; i < 6; ++i) w[i] = c[perms[low][i]];
    sink.add(w[0], w[3], w[4], w[5]);
    quad_pyramid(sink, w[0], w[1], w[2], w[5], w[4]);
}

double dist2(const double* points, int64_t a, int64_t b) {
    const double dx = points[3 * a] - points[3 * b];
    const double dy = points[3 * a + 1] - points[3 * b + 1];
    const double dz = points[3 * a + 2] - points[3 * b + 2];
    return dx * dx + dy * dy + dz * dz;
}

void split_tetra10(TetSink& sink, const int64_t* c, const double* points) {
    // VTK order: corners 0-3, then mid-edges (01), (12), (02), (03), (13), (23).
    const int64_t c0 = c[0], c1 = c[1], c2 = c[2], c3 = c[3];
    const int64_t m01 = c[4], m12 = c[5], m02 = c[6], m03 = c[7], m13 = c[8], m23 = c[9];
    sink.add(c0, m01, m02, m03);
    sink.add(m01, c1, m12, m13);
    sink.add(m02, m12, c2, m23);
    sink.add(m03, m13, m23, c3);
    // Inner octahedron: one of three diagonals, with the four other nodes in
    // cyclic order around it.
    const double d0 = dist2(points, m01, m23), d1 = dist2(points, m02, m13), d2 = dist2(points, m03, m12);
    int64_t a, b, ring[4];
    if (d0 <= d1 && d0 <= d2) {
        a = m01, b = m23;
        ring[0] = m02, ring[1] = m12, ring[2] = m13, ring[3] = m03;
    } else if (d1 <= d2) {
        a = m02, b = m13;
        ring[0] = m01, ring[1] = m12, ring[2] = m23, ring[3] = m03;
    } else {
        a = m03, b = m12;
        ring[0] = m01, ring[1] = m02, ring[2] = m23, ring[3] = m13;
    }
    for (int i = 0; i < 4; ++i) sink.add(a, b, ring[i], ring[(i + 1) % 4]);
}

}  // namespace

int nodes_per_cell(CellType type) {
    switch (type) {
        case CellType::Tetra: return 4;
        case CellType::Tetra10: return 10;
        case CellType::Pyramid: return 5;
        case CellType::Wedge: return 6;
        case CellType::Hexahedron: return 8;
    }
    return 0;
}

int tets_per_cell(CellType type) {
    switch (type) {
        case CellType::Tetra: return 1;
        case CellType::Tetra10: return 8;
        case CellType::Pyramid: return 2;
        case CellType::Wedge: return 3;
        case CellType::Hexahedron: return 6;
    }
    return 0;
}

void split_cells(CellType type, const int64_t* cells, int64_t count, const double* points, int64_t num_points,
                 std::vector<int64_t>& tets) {
    const int nodes = nodes_per_cell(type);
    for (int64_t i = 0; i < count * nodes; ++i)
        if (cells[i] < 0 || cells[i] >= num_points)
            fail(ErrorKind::IndexOutOfRange, type_name(type), " cell ", i / nodes, " refers to point ", cells[i],
                 ", out of range for ", num_points, " points");
    const size_t first = tets.size();
    tets.reserve(first + static_cast<size_t>(4 * tets_per_cell(type) * count));
    TetSink sink{tets};
    for (int64_t i = 0; i < count; ++i) {
        const int64_t* c = cells + i * nodes;
        switch (type) {
            case CellType::Tetra: sink.add(c[0], c[1], c[2], c[3]); break;
            case CellType::Tetra10: split_tetra10(sink, c, points); break;
            case CellType::Pyramid: quad_pyramid(sink, c[4], c[0], c[1], c[2], c[3]); break;
            case CellType::Wedge: split_wedge(sink, c); break;
            case CellType::Hexahedron: split_hexahedron(sink, c); break;
        }
    }
    // The templates fix which vertices form each tet, not its orientation:
    // orient every new tet positively, so the mesh report's count of inverted
    // tets speaks about the input only.
    for (size_t t = first; t < tets.size(); t += 4) {
        const double* p[4];
        for (int i = 0; i < 4; ++i) p[i] = points + 3 * tets[t + i];
        if (type != CellType::Tetra && tet_det(p[0], p[1], p[2], p[3]) < 0) std::swap(tets[t + 2], tets[t + 3]);
    }
}

}  // namespace tetvol
