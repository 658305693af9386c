// SPDX-License-Identifier: GPL-3.0-or-later
#include "grid_to_tets.h"

#include <algorithm>
#include <array>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <limits>

#include "../common/affine.h"
#include "../common/errors.h"
#include "../common/morton.h"
#include "../common/parallel.h"
#include "../common/uninitialized_vector.h"
#include "../common/union_find.h"
#include "tet_topology.h"

namespace tetvol {

namespace {

// Corner c of a cell, c = 4 di + 2 dj + dk: bit 2 is the x offset, bit 0 the z one.
constexpr int corner(int di, int dj, int dk) { return 4 * di + 2 * dj + dk; }
constexpr int corner_bit(int axis) { return 1 << (2 - axis); }

// Kuhn split: for each order of the three axes, the path from corner 000 to
// 111 that steps along them in that order.
constexpr int kKuhn[6][4] = {
    {corner(0, 0, 0), corner(1, 0, 0), corner(1, 1, 0), corner(1, 1, 1)},
    {corner(0, 0, 0), corner(1, 0, 0), corner(1, 0, 1), corner(1, 1, 1)},
    {corner(0, 0, 0), corner(0, 1, 0), corner(1, 1, 0), corner(1, 1, 1)},
    {corner(0, 0, 0), corner(0, 1, 0), corner(0, 1, 1), corner(1, 1, 1)},
    {corner(0, 0, 0), corner(0, 0, 1), corner(1, 0, 1), corner(1, 1, 1)},
    {corner(0, 0, 0), corner(0, 0, 1), corner(0, 1, 1), corner(1, 1, 1)},
};

// Five-tet split; the odd cells use the mirror image so faces conform.
constexpr int kFiveEven[5][4] = {
    {corner(0, 0, 0), corner(1, 1, 0), corner(1, 0, 1), corner(0, 1, 1)},
    {corner(1, 0, 0), corner(0, 0, 0), corner(1, 1, 0), corner(1, 0, 1)},
    {corner(0, 1, 0), corner(0, 0, 0), corner(1, 1, 0), corner(0, 1, 1)},
    {corner(0, 0, 1), corner(0, 0, 0), corner(1, 0, 1), corner(0, 1, 1)},
    {corner(1, 1, 1), corner(1, 1, 0), corner(1, 0, 1), corner(0, 1, 1)},
};
constexpr int kFiveOdd[5][4] = {
    {corner(1, 0, 0), corner(0, 1, 0), corner(0, 0, 1), corner(1, 1, 1)},
    {corner(0, 0, 0), corner(1, 0, 0), corner(0, 1, 0), corner(0, 0, 1)},
    {corner(1, 1, 0), corner(1, 0, 0), corner(0, 1, 0), corner(1, 1, 1)},
    {corner(1, 0, 1), corner(1, 0, 0), corner(0, 0, 1), corner(1, 1, 1)},
    {corner(0, 1, 1), corner(0, 1, 0), corner(0, 0, 1), corner(1, 1, 1)},
};

Vec3d corner_offset(int c) { return Vec3d{double(c >> 2), double((c >> 1) & 1), double(c & 1)}; }

// How many of a cell's Kuhn tets hold each corner: the diagonal's two ends are
// in all six, every other corner in two.
constexpr double kKuhnTetsAtCorner[8] = {6, 2, 2, 2, 2, 2, 2, 6};

// The axis of the cell edge between corners a and b.
constexpr int step_axis(int a, int b) { return (a ^ b) == 4 ? 0 : ((a ^ b) == 2 ? 1 : 2); }

// The tets of a cell of one parity (Kuhn cells have one), positively
// oriented in the world, and across each face the tet beyond it: in this
// cell (dir < 0) or in the neighbour cell along axis dir / 2, on the + side
// when dir is odd.
struct Templates {
    int count = 0;
    int tets[2][6][4];  // [parity][template][vertex] corner indices
    struct Across {
        int8_t dir, tet, face;
    } across[2][6][4];  // [parity][template][face]
    // The same as the cell it is in (dir, or 6 for this cell) and the face
    // reference's offset from that cell's first tet's.
    int8_t cell[2][6][4];
    int32_t offset[2][6][4];
};

Templates make_templates(int split, double det_m) {
    Templates t;
    t.count = split == 6 ? 6 : 5;
    for (int parity = 0; parity < 2; ++parity)
        for (int q = 0; q < t.count; ++q) {
            const int* src = split == 6 ? kKuhn[q] : (parity ? kFiveOdd[q] : kFiveEven[q]);
            double p[4][3];
            for (int i = 0; i < 4; ++i) {
                const Vec3d o = corner_offset(src[i]);
                p[i][0] = o.x;
                p[i][1] = o.y;
                p[i][2] = o.z;
            }
            // Orientation in the world: in index space times the sign of the map.
            const bool keep = tet_det(p[0], p[1], p[2], p[3]) * det_m > 0;
            for (int i = 0; i < 4; ++i) t.tets[parity][q][i] = src[i];
            if (!keep) std::swap(t.tets[parity][q][2], t.tets[parity][q][3]);
        }
    auto holds = [&](int parity, int q, const int face[3]) {
        for (int i = 0; i < 3; ++i)
            if (std::find(t.tets[parity][q], t.tets[parity][q] + 4, face[i]) == t.tets[parity][q] + 4) return -1;
        for (int j = 0; j < 4; ++j)  // the vertex off the face: its face index
            if (t.tets[parity][q][j] != face[0] && t.tets[parity][q][j] != face[1] && t.tets[parity][q][j] != face[2])
                return j;
        return -1;
    };
    for (int parity = 0; parity < 2; ++parity)
        for (int q = 0; q < t.count; ++q)
            for (int k = 0; k < 4; ++k) {
                int face[3];
                for (int i = 0; i < 3; ++i) face[i] = t.tets[parity][q][tet_face_vertex(k, i)];
                Templates::Across a{-1, -1, -1};
                for (int other = 0; other < t.count && a.tet < 0; ++other) {
                    if (other == q) continue;
                    const int j = holds(parity, other, face);
                    if (j >= 0) a = Templates::Across{-1, int8_t(other), int8_t(j)};
                }
                for (int axis = 0; axis < 3 && a.tet < 0; ++axis) {
                    const int bit = corner_bit(axis);
                    const int side = face[0] & bit;
                    if ((face[1] & bit) != side || (face[2] & bit) != side) continue;
                    const int moved[3] = {face[0] ^ bit, face[1] ^ bit, face[2] ^ bit};
                    const int neighbour_parity = split == 6 ? parity : parity ^ 1;
                    for (int other = 0; other < t.count && a.tet < 0; ++other) {
                        const int j = holds(neighbour_parity, other, moved);
                        if (j >= 0) a = Templates::Across{int8_t(2 * axis + (side ? 1 : 0)), int8_t(other), int8_t(j)};
                    }
                }
                if (a.tet < 0) fail(ErrorKind::Internal, "grid split: no tet across a template face");
                t.across[parity][q][k] = a;
                t.cell[parity][q][k] = a.dir < 0 ? 6 : a.dir;
                t.offset[parity][q][k] = pack_face_ref(a.tet, a.face);
            }
    return t;
}

// Gradient in index space of the linear interpolant on a template tet, times
// its volume in index space (a cell has volume 1).
struct TemplateGradient {
    double inv[3][3];  // inverse of the edge matrix (rows: corner_k - corner_0)
    double volume;
};

TemplateGradient template_gradient(const int (&t)[4]) {
    double e[3][3];
    for (int r = 0; r < 3; ++r) {
        const Vec3d d = corner_offset(t[r + 1]) - corner_offset(t[0]);
        e[r][0] = d.x;
        e[r][1] = d.y;
        e[r][2] = d.z;
    }
    const double det = e[0][0] * (e[1][1] * e[2][2] - e[1][2] * e[2][1]) -
                       e[0][1] * (e[1][0] * e[2][2] - e[1][2] * e[2][0]) +
                       e[0][2] * (e[1][0] * e[2][1] - e[1][1] * e[2][0]);
    TemplateGradient g;
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) {
            // inverse = adjugate / det; adj[r][c] = cofactor[c][r]
            const int r1 = (c + 1) % 3, r2 = (c + 2) % 3, c1 = (r + 1) % 3, c2 = (r + 2) % 3;
            g.inv[r][c] = (e[r1][c1] * e[r2][c2] - e[r1][c2] * e[r2][c1]) / det;
        }
    g.volume = std::abs(det) / 6.0;
    return g;
}

constexpr int kBrick = 8;  // cells per brick side

// A grid's cells in bricks of 8^3, bricks in Morton order and cells within a brick in Morton order:
// the order cells are ranked in (so consecutive ranks are near in space) and the order the gradient
// scatter visits them.
struct Bricks {
    int64_t cx, cy, cz, bx, by, bz;
    std::vector<std::pair<uint64_t, int64_t>> order;  // (Morton code, brick id) in Morton order
    int local[kBrick * kBrick * kBrick][3];

    Bricks(int64_t cells_x, int64_t cells_y, int64_t cells_z)
        : cx(cells_x), cy(cells_y), cz(cells_z), bx((cx + kBrick - 1) / kBrick), by((cy + kBrick - 1) / kBrick),
          bz((cz + kBrick - 1) / kBrick), order(static_cast<size_t>(bx * by * bz)) {
        for (int64_t b = 0; b < bx * by * bz; ++b) {
            const int64_t i = b / (by * bz), j = (b / bz) % by, k = b % bz;
            order[b] = {morton3(i, j, k), b};
        }
        std::sort(order.begin(), order.end());
        for (int code = 0; code < kBrick * kBrick * kBrick; ++code) {
            int c[3] = {0, 0, 0};
            for (int bit = 0; bit < 3; ++bit)
                for (int axis = 0; axis < 3; ++axis) c[axis] |= ((code >> (3 * bit + axis)) & 1) << bit;
            local[code][0] = c[0];
            local[code][1] = c[1];
            local[code][2] = c[2];
        }
    }
    int64_t size() const { return static_cast<int64_t>(order.size()); }
    // Calls body(i, j, k) for the cells of the brick at `position` in Morton order, in their order.
    template <class Body>
    void for_cells(int64_t position, Body&& body) const {
        const int64_t b = order[position].second;
        const int64_t i0 = (b / (by * bz)) * kBrick, j0 = ((b / bz) % by) * kBrick, k0 = (b % bz) * kBrick;
        for (const auto& l : local) {
            const int64_t i = i0 + l[0], j = j0 + l[1], k = k0 + l[2];
            if (i < cx && j < cy && k < cz) body(i, j, k);
        }
    }
};

// Green–Gauss vertex gradients (world units, 3 per vertex) of the 5- or 6-split's interpolant over
// every cell of the grid, kept or not, so that culling never changes the shading: scattered from
// each cell's tets to its used corners (vertex[node] >= 0), brick by brick in the cells' order (so
// the corners' vertices are near in memory), bricks in eight colours of the parities of their
// coordinates, one colour at a time, so that no two threads add to one node.
UninitializedVector<double> scatter_gradients(const double* values, int64_t nx, int64_t ny, int64_t nz,
                                              const double* m, double det_m, int split, const int32_t* vertex,
                                              int64_t nv, int threads) {
    const int64_t cx = nx - 1, cy = ny - 1, cz = nz - 1;
    const int nt = split == 6 ? 6 : 5;
    const Bricks bricks(cx, cy, cz);
    auto corner_node = [&](int64_t i, int64_t j, int64_t k, int c) {
        return ((i + (c >> 2)) * ny + j + ((c >> 1) & 1)) * nz + k + (c & 1);
    };
    const Templates templates = make_templates(split, det_m);
    TemplateGradient tg[2][6];
    for (int parity = 0; parity < 2; ++parity)
        for (int q = 0; q < nt; ++q) tg[parity][q] = template_gradient(templates.tets[parity][q]);
    UninitializedVector<double> acc(static_cast<size_t>(4 * nv));
    parallel_for(4 * nv, threads, 1 << 16,
                 [&](int64_t a0, int64_t a1) { std::fill(acc.data() + a0, acc.data() + a1, 0.0); });
    std::vector<int64_t> of_colour[8];
    for (int64_t b = 0; b < bricks.size(); ++b) {
        const int64_t id = bricks.order[b].second, by = bricks.by, bz = bricks.bz;
        of_colour[((id / (by * bz)) & 1) * 4 + (((id / bz) % by) & 1) * 2 + ((id % bz) & 1)].push_back(b);
    }
    for (const std::vector<int64_t>& colour : of_colour) {
        parallel_for(static_cast<int64_t>(colour.size()), threads, 1, [&](int64_t c0, int64_t c1) {
            for (int64_t c = c0; c < c1; ++c)
                bricks.for_cells(colour[c], [&](int64_t i, int64_t j, int64_t k) {
                    int32_t ids[8];
                    double f[8];
                    bool any = false;
                    for (int c = 0; c < 8; ++c) {
                        const int64_t nd = corner_node(i, j, k, c);
                        ids[c] = vertex[nd];
                        f[c] = values[nd];
                        any = any || ids[c] >= 0;
                    }
                    if (!any) return;
                    if (split == 6) {
                        // Kuhn tets have equal volumes, and in index space each
                        // gradient component is one difference along its path;
                        // summed per corner here, one addition per used corner.
                        double sum[8][3] = {};
                        for (int q = 0; q < 6; ++q) {
                            const int* c = kKuhn[q];
                            double gi[3];
                            for (int step = 0; step < 3; ++step)
                                gi[step_axis(c[step], c[step + 1])] = f[c[step + 1]] - f[c[step]];
                            for (int v = 0; v < 4; ++v)
                                for (int r = 0; r < 3; ++r) sum[c[v]][r] += gi[r];
                        }
                        for (int c = 0; c < 8; ++c) {
                            if (ids[c] < 0) continue;
                            double* a = &acc[4 * static_cast<size_t>(ids[c])];
                            a[0] += sum[c][0];
                            a[1] += sum[c][1];
                            a[2] += sum[c][2];
                            a[3] += kKuhnTetsAtCorner[c];
                        }
                        return;
                    }
                    const int parity = static_cast<int>((i + j + k) & 1);
                    for (int q = 0; q < nt; ++q) {
                        const int* t = templates.tets[parity][q];
                        const TemplateGradient& g = tg[parity][q];
                        const double df[3] = {f[t[1]] - f[t[0]], f[t[2]] - f[t[0]], f[t[3]] - f[t[0]]};
                        double gi[3];
                        for (int r = 0; r < 3; ++r)
                            gi[r] = g.inv[r][0] * df[0] + g.inv[r][1] * df[1] + g.inv[r][2] * df[2];
                        for (int v = 0; v < 4; ++v) {
                            const int32_t id = ids[t[v]];
                            if (id < 0) continue;
                            double* a = &acc[4 * static_cast<size_t>(id)];
                            a[0] += g.volume * gi[0];
                            a[1] += g.volume * gi[1];
                            a[2] += g.volume * gi[2];
                            a[3] += g.volume;
                        }
                    }
                });
        });
    }
    // Index space to world: x = A i + b, so grad_x = A^-T grad_i. A is divided by its size (a power
    // of two, common/affine.h) first, so that a grid of any spacing keeps its cofactors and
    // determinant in range; for ordinary spacings the bits are those of A itself.
    Affine3d map;
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 4; ++c) map.m[r][c] = m[4 * r + c];
    const double size = linear_size(map), unit = 1.0 / size;
    const double a[3][3] = {{m[0] * unit, m[1] * unit, m[2] * unit}, {m[4] * unit, m[5] * unit, m[6] * unit},
                            {m[8] * unit, m[9] * unit, m[10] * unit}};
    const double det_a = relative_determinant(map);
    double inv_t[3][3];  // (A^-1)^T = cofactor(A) / det
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) {
            const int r1 = (r + 1) % 3, r2 = (r + 2) % 3, c1 = (c + 1) % 3, c2 = (c + 2) % 3;
            inv_t[r][c] = (a[r1][c1] * a[r2][c2] - a[r1][c2] * a[r2][c1]) / det_a * unit;
        }
    UninitializedVector<double> grads(static_cast<size_t>(3 * nv));
    parallel_for(nv, threads, 1 << 15, [&](int64_t v0, int64_t v1) {
        for (int64_t v = v0; v < v1; ++v) {
            const double* s = &acc[4 * v];
            if (!(s[3] > 0)) {
                grads[3 * v] = grads[3 * v + 1] = grads[3 * v + 2] = 0.0;
                continue;
            }
            const double gi[3] = {s[0] / s[3], s[1] / s[3], s[2] / s[3]};
            for (int r = 0; r < 3; ++r)
                grads[3 * v + r] = inv_t[r][0] * gi[0] + inv_t[r][1] * gi[1] + inv_t[r][2] * gi[2];
        }
    });
    return grads;
}

}  // namespace

// (grid_to_tets.h) Each vertex's index is 8 times its rank among
// the vertices of its grid parity, plus that parity ((i & 1) << 2 | (j & 1) << 1 |
// (k & 1)): a kernel then reads a vertex's corner in any of its cells from its
// index alone (kernels/trilinear_segment.h). A cell has one corner of each
// parity, so the eight ranks advance together and first-use order is kept to
// within a few places; indices left over where a parity has fewer vertices
// are copies of vertex 0, which no tet uses.
void number_by_parity(UninitializedVector<int64_t>& vertex_node, UninitializedVector<int32_t>& vertex, int64_t ny,
                      int64_t nz, int threads) {
    auto parity = [&](int64_t n) {
        return static_cast<int>((((n / (ny * nz)) & 1) << 2) | ((((n / nz) % ny) & 1) << 1) | ((n % nz) & 1));
    };
    // Each chunk counts its vertices of each parity; their prefix sums are each chunk's first rank.
    const int64_t n = static_cast<int64_t>(vertex_node.size()), chunk = 1 << 16;
    const int64_t chunks = (n + chunk - 1) / chunk;
    std::vector<std::array<int64_t, 8>> first(static_cast<size_t>(chunks + 1), std::array<int64_t, 8>{});
    parallel_for(chunks, threads, 1, [&](int64_t c0, int64_t c1) {
        for (int64_t c = c0; c < c1; ++c)
            for (int64_t v = c * chunk; v < std::min(n, (c + 1) * chunk); ++v) ++first[c + 1][parity(vertex_node[v])];
    });
    for (int64_t c = 0; c < chunks; ++c)
        for (int p = 0; p < 8; ++p) first[c + 1][p] += first[c][p];
    const int64_t most = *std::max_element(first[chunks].begin(), first[chunks].end());
    if (8 * most > std::numeric_limits<int32_t>::max())
        fail(ErrorKind::InvalidArgument, "the grid uses more than 2^31 - 1 nodes");
    UninitializedVector<int64_t> renumbered(static_cast<size_t>(8 * most));
    parallel_for(chunks, threads, 1, [&](int64_t c0, int64_t c1) {
        for (int64_t c = c0; c < c1; ++c) {
            std::array<int64_t, 8> next = first[c];
            for (int64_t v = c * chunk; v < std::min(n, (c + 1) * chunk); ++v) {
                const int64_t node = vertex_node[v];
                const int p = parity(node);
                const int64_t id = 8 * next[p]++ + p;
                renumbered[id] = node;
                vertex[node] = static_cast<int32_t>(id);
            }
        }
    });
    for (int p = 0; p < 8; ++p)  // the indices a parity leaves over: copies of vertex 0, used by no tet
        for (int64_t k = first[chunks][p]; k < most; ++k) renumbered[8 * k + p] = n > 0 ? vertex_node[0] : 0;
    vertex_node.swap(renumbered);
}


double check_grid(const double* values, int64_t nx, int64_t ny, int64_t nz, const double* m,
                  const std::string& field, int threads, const std::vector<GridField>& extra) {
    if (nx < 2 || ny < 2 || nz < 2)
        fail(ErrorKind::InvalidArgument, "values: a grid needs at least 2 nodes along each axis, got (", nx, ", ", ny,
             ", ", nz, ")");
    const double det_m = relative_determinant(checked_affine(m, "index_to_world"));
    const int64_t nodes = nx * ny * nz;
    for (const GridField& f : extra)
        if (f.name.empty() || f.name == field)
            fail(ErrorKind::InvalidArgument, "grid field names must be distinct and non-empty, got '", f.name, "'");
    for (size_t g = 0; g <= extra.size(); ++g) {  // Finite values, the first offender named.
        const double* grid = g == 0 ? values : extra[g - 1].values;
        const std::string& name = g == 0 ? field : extra[g - 1].name;
        std::atomic<int64_t> first{std::numeric_limits<int64_t>::max()};
        parallel_for(nodes, threads, 1 << 18, [&](int64_t begin, int64_t end) {
            for (int64_t i = begin; i < end; ++i)
                if (!std::isfinite(grid[i])) {
                    int64_t seen = first.load();
                    while (i < seen && !first.compare_exchange_weak(seen, i)) {
                    }
                    return;
                }
        });
        const int64_t i = first.load();
        if (i != std::numeric_limits<int64_t>::max())
            fail(ErrorKind::NonFinite, g == 0 ? std::string("values[") : "fields['" + name + "'][", i / (ny * nz), ", ",
                 (i / nz) % ny, ", ", i % nz, "] = ", grid[i], " is not finite");
    }
    return det_m;
}

bool value_range_visible(double lo, double hi, const GridActivity& activity) {
    for (size_t s = 0; s < activity.support_lo.size(); ++s)
        if (lo < activity.support_hi[s] && hi > activity.support_lo[s]) return true;
    for (double iso : activity.isovalues)
        if (lo <= iso && iso <= hi) return true;
    return false;
}

bool field_range_glows(double lo, double hi, const GridField& f) {
    for (size_t s = 0; s < f.support_lo.size(); ++s)
        if (lo < f.support_hi[s] && hi > f.support_lo[s]) return true;
    return false;
}

bool grid_cell_kept(const double* values, int64_t nx, int64_t ny, int64_t nz, const GridActivity& activity,
                    const std::vector<GridField>& extra, int64_t i, int64_t j, int64_t k) {
    if (activity.mask) return activity.mask[((i * (ny - 1)) + j) * (nz - 1) + k] != 0;
    if (!activity.cull_by_value) return true;
    return nodes_seen(values, activity, extra, [&](const double* grid, double& lo, double& hi) {
        lo = INFINITY;
        hi = -INFINITY;
        for (int c = 0; c < 8; ++c) {
            const double v = grid[((i + (c >> 2)) * ny + j + ((c >> 1) & 1)) * nz + k + (c & 1)];
            lo = std::min(lo, v);
            hi = std::max(hi, v);
        }
    });
}

void set_point_bounds(const std::vector<double>& points, int64_t nv, int threads, MeshReport& report) {
    using Box = std::pair<Vec3d, Vec3d>;  // lo, hi
    auto join = [](const Box& a, const Box& b) {
        const Vec3d &l = a.first, &h = a.second, &bl = b.first, &bh = b.second;
        return Box{Vec3d{std::min(l.x, bl.x), std::min(l.y, bl.y), std::min(l.z, bl.z)},
                   Vec3d{std::max(h.x, bh.x), std::max(h.y, bh.y), std::max(h.z, bh.z)}};
    };
    const Box empty{Vec3d{INFINITY, INFINITY, INFINITY}, Vec3d{-INFINITY, -INFINITY, -INFINITY}};
    const Box bounds = parallel_reduce(nv, threads, 1 << 16, empty, [&](int64_t v0, int64_t v1) {
        Box box = empty;
        for (int64_t v = v0; v < v1; ++v) {
            const Vec3d p{points[3 * v], points[3 * v + 1], points[3 * v + 2]};
            box = join(box, Box{p, p});
        }
        return box;
    }, join);
    report.bounds_min = nv ? bounds.first : Vec3d{0, 0, 0};
    report.bounds_max = nv ? bounds.second : Vec3d{0, 0, 0};
}

double grid_tet_quality(const double* m, const double off[4][3]) {
    double p[4][3];
    for (int v = 0; v < 4; ++v)
        for (int r = 0; r < 3; ++r) p[v][r] = m[4 * r] * off[v][0] + m[4 * r + 1] * off[v][1] + m[4 * r + 2] * off[v][2];
    double longest = 0.0;
    for (int a = 0; a < 4; ++a)
        for (int b = a + 1; b < 4; ++b) {
            const double dx = p[a][0] - p[b][0], dy = p[a][1] - p[b][1], dz = p[a][2] - p[b][2];
            longest = std::max(longest, dx * dx + dy * dy + dz * dz);
        }
    return 6.0 * std::sqrt(2.0) * std::abs(tet_det(p[0], p[1], p[2], p[3])) / 6.0 / (longest * std::sqrt(longest));
}

void check_grid_budget(int64_t nx, int64_t ny, int64_t nz, int64_t kept, int64_t tets, int64_t max_bytes) {
    const int64_t bytes = tets * kGridBytesPerTet + nx * ny * nz * kGridBytesPerNode;
    if (max_bytes <= 0 || bytes <= max_bytes) return;
    auto gib = [](int64_t b) {
        char text[32];
        std::snprintf(text, sizeof text, "%.1f GiB", static_cast<double>(b) / double(int64_t(1) << 30));
        return std::string(text);
    };
    fail(ErrorKind::OverBudget, "grid ", nx, "x", ny, "x", nz, ": its mesh would take about ", gib(bytes), " (", tets,
         " tets from ", kept, " kept cells), more than the memory budget of ", gib(max_bytes),
         "; crop or resample the grid, show less of it, or raise the budget (max_memory)");
}

int64_t count_kept_cells(const double* values, int64_t nx, int64_t ny, int64_t nz, const GridActivity& activity,
                         const std::vector<GridField>& extra, int threads) {
    const int64_t cx = nx - 1, cy = ny - 1, cz = nz - 1;
    return parallel_reduce(cx, resolve_thread_count(threads), 1, int64_t(0), [&](int64_t i0, int64_t i1) {
        int64_t n = 0;
        for (int64_t i = i0; i < i1; ++i)
            for (int64_t j = 0; j < cy; ++j)
                for (int64_t k = 0; k < cz; ++k) n += grid_cell_kept(values, nx, ny, nz, activity, extra, i, j, k);
        return n;
    }, [](int64_t a, int64_t b) { return a + b; });
}

GridConversion grid_to_tets(const double* values, int64_t nx, int64_t ny, int64_t nz, const double* m, int split,
                            const GridActivity& activity, const std::string& field, int threads,
                            const std::function<bool(double)>& poll, const std::vector<GridField>& extra,
                            bool trilinear, int64_t max_bytes) {
    const auto start = std::chrono::steady_clock::now();
    if (split != 5 && split != 6) fail(ErrorKind::InvalidArgument, "split must be 5 or 6, got ", split);
    threads = resolve_thread_count(threads);
    const double det_m = check_grid(values, nx, ny, nz, m, field, threads, extra);
    auto stage = [&](double fraction) {
        if (poll && poll(fraction)) fail(ErrorKind::Cancelled, "grid conversion cancelled");
    };
    const int64_t nodes = nx * ny * nz;

    const int64_t cx = nx - 1, cy = ny - 1, cz = nz - 1;
    const int64_t cells = cx * cy * cz;
    GridConversion out;
    out.cells_total = cells;
    auto node = [&](int64_t i, int64_t j, int64_t k) { return (i * ny + j) * nz + k; };
    auto cell_index = [&](int64_t i, int64_t j, int64_t k) { return (i * cy + j) * cz + k; };
    auto corner_node = [&](int64_t i, int64_t j, int64_t k, int c) {
        return node(i + (c >> 2), j + ((c >> 1) & 1), k + (c & 1));
    };

    // Kept cells.
    UninitializedVector<uint8_t> keep(static_cast<size_t>(cells));
    parallel_for(cx, threads, 1, [&](int64_t i0, int64_t i1) {
        for (int64_t i = i0; i < i1; ++i)
            for (int64_t j = 0; j < cy; ++j)
                for (int64_t k = 0; k < cz; ++k) {
                    const bool kept = grid_cell_kept(values, nx, ny, nz, activity, extra, i, j, k);
                    keep[cell_index(i, j, k)] = kept ? 1 : 0;
                }
    });
    stage(0.1);

    // Cell ranks: bricks of 8^3 cells in Morton order, cells within a brick in
    // Morton order.
    const Bricks bricks(cx, cy, cz);
    auto for_brick_cells = [&](int64_t brick, auto&& body) { bricks.for_cells(brick, body); };
    const int64_t nb = bricks.size();
    std::vector<int64_t> brick_start(static_cast<size_t>(nb + 1), 0);
    parallel_for(nb, threads, 16, [&](int64_t b0, int64_t b1) {
        for (int64_t b = b0; b < b1; ++b) {
            int64_t n = 0;
            for_brick_cells(b, [&](int64_t i, int64_t j, int64_t k) { n += keep[cell_index(i, j, k)]; });
            brick_start[b + 1] = n;
        }
    });
    for (int64_t b = 0; b < nb; ++b) brick_start[b + 1] += brick_start[b];
    const int64_t kept_cells = brick_start[nb];
    out.cells_kept = kept_cells;
    const int nt = split == 6 ? 6 : 5;
    if (kept_cells * nt > kMaxTets)
        fail(ErrorKind::InvalidArgument, "the grid would make ", kept_cells * nt, " tets, more than the limit of ",
             kMaxTets, "; crop or resample it");
    check_grid_budget(nx, ny, nz, kept_cells, kept_cells * nt, max_bytes);
    UninitializedVector<int32_t> cell_rank(static_cast<size_t>(cells));  // a rank, or -1: not kept
    UninitializedVector<int64_t> kept_cell(static_cast<size_t>(kept_cells));
    parallel_for(nb, threads, 16, [&](int64_t b0, int64_t b1) {
        for (int64_t b = b0; b < b1; ++b) {
            int64_t r = brick_start[b];
            for_brick_cells(b, [&](int64_t i, int64_t j, int64_t k) {
                const int64_t c = cell_index(i, j, k);
                if (!keep[c]) {
                    cell_rank[c] = -1;
                    return;
                }
                cell_rank[c] = static_cast<int32_t>(r);
                kept_cell[r++] = c;
            });
        }
    });
    stage(0.2);

    // Vertices by first use along the cells, numbered as a serial pass over
    // the ranks and each cell's corners would number them: a node's first
    // user is the kept cell of smallest rank around it, and each brick (a run
    // of ranks) numbers the nodes it uses first, in rank and corner order,
    // from the count of the bricks before it. Rounds of about 2^20 nodes or
    // cells poll between them, at least as often as the serial pass did
    // (every 2^20 kept cells).
    constexpr int64_t kRound = 1 << 20;
    auto in_rounds = [&](int64_t n, int64_t round, double from, double to, auto&& body) {
        for (int64_t begin = 0; begin < n; begin += round) {
            const int64_t end = std::min(n, begin + round);
            body(begin, end);
            if (end < n) stage(from + (to - from) * double(end) / double(n));
        }
    };
    UninitializedVector<int32_t> first_user(static_cast<size_t>(nodes));  // a rank, or -1: no kept cell
    UninitializedVector<int32_t> vertex(static_cast<size_t>(nodes));      // a vertex, or -1: unused
    in_rounds(nx, std::max<int64_t>(1, kRound / (ny * nz)), 0.2, 0.22, [&](int64_t i0, int64_t i1) {
        parallel_for(i1 - i0, threads, 1, [&](int64_t a, int64_t b) {
            for (int64_t i = i0 + a; i < i0 + b; ++i)
                for (int64_t j = 0; j < ny; ++j) {
                    // The rows of cells around the nodes (i, j, *); as unsigned a rank
                    // of -1 (not kept) is the largest, so a minimum of -1 says none.
                    const uint32_t* rows[4] = {};
                    int count = 0;
                    for (int64_t ci = std::max<int64_t>(i - 1, 0); ci <= std::min(i, cx - 1); ++ci)
                        for (int64_t cj = std::max<int64_t>(j - 1, 0); cj <= std::min(j, cy - 1); ++cj)
                            rows[count++] = reinterpret_cast<const uint32_t*>(&cell_rank[cell_index(ci, cj, 0)]);
                    int32_t* first_row = &first_user[node(i, j, 0)];
                    int32_t* vertex_row = &vertex[node(i, j, 0)];
                    for (int64_t k = 0; k < nz; ++k) {
                        uint32_t first = std::numeric_limits<uint32_t>::max();
                        for (int row = 0; row < count; ++row) {
                            if (k > 0) first = std::min(first, rows[row][k - 1]);
                            if (k < cz) first = std::min(first, rows[row][k]);
                        }
                        first_row[k] = static_cast<int32_t>(first);
                        vertex_row[k] = -1;
                    }
                }
        });
    });
    int64_t corner_step[8];  // node index offset of each corner
    for (int q = 0; q < 8; ++q) corner_step[q] = corner_node(0, 0, 0, q);
    auto for_first_uses = [&](int64_t brick, auto&& visit) {
        int64_t r = brick_start[brick];
        for_brick_cells(brick, [&](int64_t i, int64_t j, int64_t k) {
            if (!keep[cell_index(i, j, k)]) return;
            const int64_t base = node(i, j, k);
            for (int q = 0; q < 8; ++q)
                if (first_user[base + corner_step[q]] == r) visit(base + corner_step[q]);
            ++r;
        });
    };
    std::vector<int64_t> brick_first(static_cast<size_t>(nb + 1), 0);  // each brick's first vertex
    UninitializedVector<int64_t> vertex_node(static_cast<size_t>(std::min<int64_t>(nodes, 8 * kept_cells)));
    const int64_t bricks_per_round = kRound / (kBrick * kBrick * kBrick);
    in_rounds(nb, bricks_per_round, 0.22, 0.3, [&](int64_t b0, int64_t b1) {
        parallel_for(b1 - b0, threads, 16, [&](int64_t a, int64_t b) {
            for (int64_t brick = b0 + a; brick < b0 + b; ++brick) {
                int64_t count = 0;
                for_first_uses(brick, [&](int64_t) { ++count; });
                brick_first[brick + 1] = count;
            }
        });
        for (int64_t brick = b0; brick < b1; ++brick) brick_first[brick + 1] += brick_first[brick];
        if (brick_first[b1] > std::numeric_limits<int32_t>::max())
            fail(ErrorKind::InvalidArgument, "the grid uses more than 2^31 - 1 nodes");
        parallel_for(b1 - b0, threads, 16, [&](int64_t a, int64_t b) {
            for (int64_t brick = b0 + a; brick < b0 + b; ++brick) {
                int64_t id = brick_first[brick];
                for_first_uses(brick, [&](int64_t n) {
                    vertex[n] = static_cast<int32_t>(id);
                    vertex_node[id++] = n;
                });
            }
        });
    });
    const int64_t used_vertices = brick_first[nb];
    vertex_node.resize(static_cast<size_t>(used_vertices));
    UninitializedVector<int32_t>().swap(first_user);
    if (trilinear) number_by_parity(vertex_node, vertex, ny, nz, threads);
    const int64_t nv = static_cast<int64_t>(vertex_node.size());
    stage(0.3);

    TetMeshParts parts;
    parts.points.resize(static_cast<size_t>(3 * nv));
    std::vector<double>& field_values = parts.fields[field];
    field_values.resize(static_cast<size_t>(nv));
    std::vector<std::vector<double>*> extra_values;
    for (const GridField& f : extra) {
        std::vector<double>& out_values = parts.fields[f.name];
        out_values.resize(static_cast<size_t>(nv));
        extra_values.push_back(&out_values);
    }
    if (trilinear) {
        parts.grid_cells.tets_per_cell = split == 6 ? 6 : 5;
        parts.grid_cells.num_cells = kept_cells;
        out.trilinear_tets = kept_cells * parts.grid_cells.tets_per_cell;
    }
    parallel_for(nv, threads, 1 << 15, [&](int64_t v0, int64_t v1) {
        for (int64_t v = v0; v < v1; ++v) {
            const int64_t n = vertex_node[v];
            const double i = static_cast<double>(n / (ny * nz)), j = static_cast<double>((n / nz) % ny),
                         k = static_cast<double>(n % nz);
            double* p = &parts.points[3 * v];
            p[0] = m[0] * i + m[1] * j + m[2] * k + m[3];
            p[1] = m[4] * i + m[5] * j + m[6] * k + m[7];
            p[2] = m[8] * i + m[9] * j + m[10] * k + m[11];
            field_values[v] = values[n];
            for (size_t g = 0; g < extra.size(); ++g) (*extra_values[g])[v] = extra[g].values[n];
        }
    });

    // Green–Gauss gradients over every cell of the grid (scatter_gradients) are only read by
    // isosurface shading: the mesh computes them on first use from a copy of the grid and the
    // node-to-vertex map (given_gradients), which it frees then (on smoke.vdb the scatter is a
    // quarter of the conversion).
    const Templates templates = make_templates(split, det_m);
    stage(0.5);

    // Tets and their neighbours, by cell rank. The neighbours are written in
    // the render topology's form (TetMeshParts: by the rank of the opposite
    // vertex, the tet beyond), with each tet's vertex XOR, so that the render
    // geometry takes them as they are instead of rewriting 32 bytes a tet.
    const int64_t num_tets = kept_cells * nt;
    parts.tets.resize(static_cast<size_t>(4 * num_tets));
    parts.neighbors.resize(static_cast<size_t>(4 * num_tets));
    parts.render_vertex_xor.resize(static_cast<size_t>(num_tets));
    const int64_t dims[3] = {cx, cy, cz};
    // The boundary (faces without a neighbour, ascending) is gathered as the
    // tets are made, per run of bricks, rather than by scanning the
    // neighbours after: two reads of 16 bytes a tet fewer.
    const int64_t runs = std::min<int64_t>(nb, 512);
    std::vector<std::vector<int32_t>> run_boundary(static_cast<size_t>(runs));
    parallel_for(runs, threads, 1, [&](int64_t run0, int64_t run1) {
        for (int64_t run = run0; run < run1; ++run) {
            std::vector<int32_t>& boundary_out = run_boundary[static_cast<size_t>(run)];
            for (int64_t b = nb * run / runs; b < nb * (run + 1) / runs; ++b) {
                int64_t r = brick_start[b];
                for_brick_cells(b, [&](int64_t i, int64_t j, int64_t k) {
                    if (!keep[cell_index(i, j, k)]) return;
                    const int64_t ijk[3] = {i, j, k};
                    const int parity = split == 6 ? 0 : static_cast<int>((i + j + k) & 1);
                    int32_t ids[8];
                    for (int q = 0; q < 8; ++q) ids[q] = vertex[corner_node(i, j, k, q)];
                    // The face reference of the first tet of each face neighbour
                    // (dir = 2 axis + side; -1 where not kept), and of this cell (6).
                    int32_t first[7];
                    for (int dir = 0; dir < 6; ++dir) {
                        int64_t n[3] = {ijk[0], ijk[1], ijk[2]};
                        n[dir / 2] += (dir & 1) ? 1 : -1;
                        const int32_t rank = n[dir / 2] < 0 || n[dir / 2] >= dims[dir / 2]
                                                 ? -1
                                                 : cell_rank[cell_index(n[0], n[1], n[2])];
                        first[dir] = rank < 0 ? -1 : pack_face_ref(rank * nt, 0);
                    }
                    first[6] = pack_face_ref(static_cast<int32_t>(r * nt), 0);
                    int32_t* tet_out = &parts.tets[4 * r * nt];
                    int32_t* across_out = &parts.neighbors[4 * r * nt];
                    int32_t* xor_out = &parts.render_vertex_xor[r * nt];
                    for (int q = 0; q < nt; ++q) {
                        const int* tv = templates.tets[parity][q];
                        int32_t tet_ids[4], beyond[4];
                        for (int v = 0; v < 4; ++v) tet_out[4 * q + v] = tet_ids[v] = ids[tv[v]];
                        for (int f = 0; f < 4; ++f) {
                            const int32_t base = first[templates.cell[parity][q][f]];
                            beyond[f] = base < 0 ? kNoNeighbor : face_ref_tet(base + templates.offset[parity][q][f]);
                            if (base < 0) boundary_out.push_back(pack_face_ref(static_cast<int32_t>(r * nt + q), f));
                        }
                        xor_out[q] = vertex_xor(tet_ids);
                        render_row(tet_ids, beyond, &across_out[4 * q]);
                    }
                    ++r;
                });
            }
        }
    });
    {
        std::vector<int64_t> offset(static_cast<size_t>(runs + 1), 0);
        for (int64_t run = 0; run < runs; ++run) offset[run + 1] = offset[run] + int64_t(run_boundary[run].size());
        parts.boundary.resize(static_cast<size_t>(offset[runs]));
        parallel_for(runs, threads, 1, [&](int64_t run0, int64_t run1) {
            for (int64_t run = run0; run < run1; ++run) {
                std::copy(run_boundary[run].begin(), run_boundary[run].end(), parts.boundary.begin() + offset[run]);
                std::vector<int32_t>().swap(run_boundary[run]);
            }
        });
    }
    stage(0.8);
    {
        auto grid = std::make_shared<UninitializedVector<double>>(static_cast<size_t>(nodes));
        parallel_for(nodes, threads, 1 << 18, [&](int64_t n0, int64_t n1) {
            std::copy(values + n0, values + n1, grid->data() + n0);
        });
        auto vertex_of_node = std::make_shared<UninitializedVector<int32_t>>(std::move(vertex));
        std::array<double, 16> matrix;
        std::copy(m, m + 16, matrix.begin());
        LazyGradients& lazy = parts.lazy_gradients;
        lazy.field = field;
        lazy.bytes = nodes * (sizeof(double) + sizeof(int32_t));
        lazy.compute = [grid, vertex_of_node, nx, ny, nz, matrix, det_m, split, nv](int threads_now) {
            return scatter_gradients(grid->data(), nx, ny, nz, matrix.data(), det_m, split, vertex_of_node->data(),
                                     nv, threads_now);
        };
    }

    // The report: what construction would have found.
    MeshReport& report = parts.report;
    report.num_points = nv;
    report.used_points = used_vertices;
    report.num_tets = num_tets;
    report.boundary_faces = static_cast<int64_t>(parts.boundary.size());
    report.interior_faces = (4 * num_tets - report.boundary_faces) / 2;
    {
        ConcurrentUnionFind cells_uf(kept_cells);
        parallel_for(kept_cells, threads, 1 << 16, [&](int64_t r0, int64_t r1) { cells_uf.init(r0, r1); });
        parallel_for(kept_cells, threads, 1 << 14, [&](int64_t r0, int64_t r1) {
            for (int64_t r = r0; r < r1; ++r) {
                const int64_t c = kept_cell[r];
                const int64_t i = c / (cy * cz), j = (c / cz) % cy, k = c % cz;
                if (i + 1 < cx && cell_rank[cell_index(i + 1, j, k)] >= 0)
                    cells_uf.unite(static_cast<int32_t>(r), cell_rank[cell_index(i + 1, j, k)]);
                if (j + 1 < cy && cell_rank[cell_index(i, j + 1, k)] >= 0)
                    cells_uf.unite(static_cast<int32_t>(r), cell_rank[cell_index(i, j + 1, k)]);
                if (k + 1 < cz && cell_rank[cell_index(i, j, k + 1)] >= 0)
                    cells_uf.unite(static_cast<int32_t>(r), cell_rank[cell_index(i, j, k + 1)]);
            }
        });
        std::atomic<int64_t> components{0};
        parallel_for(kept_cells, threads, 1 << 16, [&](int64_t r0, int64_t r1) {
            int64_t roots = 0;
            for (int64_t r = r0; r < r1; ++r) roots += cells_uf.find(static_cast<int32_t>(r)) == r;
            components += roots;
        });
        report.components = components.load();
    }
    {
        // Each template's quality in the world, for the cells that use it.
        int64_t cells_of_parity[2] = {kept_cells, 0};
        if (split == 5) {
            cells_of_parity[0] = cells_of_parity[1] = 0;
            for (int64_t r = 0; r < kept_cells; ++r) {
                const int64_t c = kept_cell[r];
                ++cells_of_parity[((c / (cy * cz)) + ((c / cz) % cy) + (c % cz)) & 1];
            }
        }
        report.min_quality = kept_cells > 0 ? std::numeric_limits<double>::infinity() : 0.0;
        for (int parity = 0; parity < 2; ++parity) {
            if (cells_of_parity[parity] == 0) continue;
            for (int q = 0; q < nt; ++q) {
                double off[4][3];
                for (int v = 0; v < 4; ++v) {
                    const Vec3d o = corner_offset(templates.tets[parity][q][v]);
                    off[v][0] = o.x;
                    off[v][1] = o.y;
                    off[v][2] = o.z;
                }
                const double quality = grid_tet_quality(m, off);
                report.min_quality = std::min(report.min_quality, quality);
                if (quality < 1e-4) report.sliver_tets += cells_of_parity[parity];
            }
        }
    }
    set_point_bounds(parts.points, nv, threads, report);
    stage(0.9);
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    out.mesh = std::make_unique<TetMesh>(std::move(parts), seconds);
    return out;
}

}  // namespace tetvol

namespace tetvol {

UninitializedVector<double> grid_node_gradients(const double* values, int64_t nx, int64_t ny, int64_t nz,
                                                const double* m, const int64_t* nodes, int64_t count, int threads) {
    const double det_m = m[0] * (m[5] * m[10] - m[6] * m[9]) - m[1] * (m[4] * m[10] - m[6] * m[8]) +
                         m[2] * (m[4] * m[9] - m[5] * m[8]);
    const double a[3][3] = {{m[0], m[1], m[2]}, {m[4], m[5], m[6]}, {m[8], m[9], m[10]}};
    double inv_t[3][3];  // (A^-1)^T = cofactor(A) / det: grad_x = A^-T grad_i
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) {
            const int r1 = (r + 1) % 3, r2 = (r + 2) % 3, c1 = (c + 1) % 3, c2 = (c + 2) % 3;
            inv_t[r][c] = (a[r1][c1] * a[r2][c2] - a[r1][c2] * a[r2][c1]) / det_m;
        }
    UninitializedVector<double> out(static_cast<size_t>(3 * count));  // each written below
    parallel_for(count, threads, 1 << 12, [&](int64_t v0, int64_t v1) {
        for (int64_t v = v0; v < v1; ++v) {
            const int64_t n = nodes[v];
            const int64_t i = n / (ny * nz), j = (n / nz) % ny, k = n % nz;
            double sum[3] = {0, 0, 0}, weight = 0;
            // The node is corner `c` of each cell around it; each of that
            // cell's Kuhn tets holding the corner adds its gradient (equal
            // volumes, so equal weights), as the full split's scatter does.
            for (int c = 0; c < 8; ++c) {
                const int64_t ci = i - (c >> 2), cj = j - ((c >> 1) & 1), ck = k - (c & 1);
                if (ci < 0 || cj < 0 || ck < 0 || ci >= nx - 1 || cj >= ny - 1 || ck >= nz - 1) continue;
                double f[8];
                for (int q = 0; q < 8; ++q) f[q] = values[((ci + (q >> 2)) * ny + cj + ((q >> 1) & 1)) * nz + ck + (q & 1)];
                for (const auto& t : kKuhn) {
                    if (std::find(t, t + 4, c) == t + 4) continue;
                    for (int step = 0; step < 3; ++step) sum[step_axis(t[step], t[step + 1])] += f[t[step + 1]] - f[t[step]];
                    weight += 1;
                }
            }
            for (int r = 0; r < 3; ++r)
                out[3 * v + r] = (inv_t[r][0] * sum[0] + inv_t[r][1] * sum[1] + inv_t[r][2] * sum[2]) / weight;
        }
    });
    return out;
}

}  // namespace tetvol
