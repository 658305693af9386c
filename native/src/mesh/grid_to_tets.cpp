// SPDX-License-Identifier: GPL-3.0-or-later
#include "grid_to_tets.h"

#include <algorithm>
#include <cmath>
#include <cstdint>

#include "../common/errors.h"
#include "tet_mesh.h"

namespace tetvol {

namespace {

// Corner c of a cell, c = 4 di + 2 dj + dk.
constexpr int corner(int di, int dj, int dk) { return 4 * di + 2 * dj + dk; }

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

// Gradient in index space of the linear interpolant on a template tet, times
// its volume in index space (a cell has volume 1).
struct TemplateGradient {
    double inv[3][3];  // inverse of the edge matrix (rows: corner_k - corner_0)
    double volume;
};

TemplateGradient template_gradient(const int (&t)[4]) {
    double e[3][3];
    for (int r = 0; r < 3; ++r) {
        e[r][0] = (t[r + 1] >> 2) - (t[0] >> 2);
        e[r][1] = ((t[r + 1] >> 1) & 1) - ((t[0] >> 1) & 1);
        e[r][2] = (t[r + 1] & 1) - (t[0] & 1);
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

std::vector<double> full_grid_gradients(const double* values, int64_t nx, int64_t ny, int64_t nz, const double* m,
                                        int split, const std::vector<int32_t>& vertex, int64_t count) {
    auto node = [&](int64_t i, int64_t j, int64_t k) { return (i * ny + j) * nz + k; };
    TemplateGradient kuhn[6], even[5], odd[5];
    for (int q = 0; q < 6; ++q) kuhn[q] = template_gradient(kKuhn[q]);
    for (int q = 0; q < 5; ++q) {
        even[q] = template_gradient(kFiveEven[q]);
        odd[q] = template_gradient(kFiveOdd[q]);
    }
    std::vector<double> acc(static_cast<size_t>(4 * count), 0.0);
    for (int64_t i = 0; i + 1 < nx; ++i)
        for (int64_t j = 0; j + 1 < ny; ++j)
            for (int64_t k = 0; k + 1 < nz; ++k) {
                int32_t ids[8];
                double f[8];
                bool any = false;
                for (int c = 0; c < 8; ++c) {
                    const int64_t nd = node(i + (c >> 2), j + ((c >> 1) & 1), k + (c & 1));
                    ids[c] = vertex[nd];
                    f[c] = values[nd];
                    any = any || ids[c] >= 0;
                }
                if (!any) continue;
                const bool is_odd = (i + j + k) & 1;
                const int tets = split == 6 ? 6 : 5;
                for (int q = 0; q < tets; ++q) {
                    const int(&t)[4] = split == 6 ? kKuhn[q] : (is_odd ? kFiveOdd[q] : kFiveEven[q]);
                    const TemplateGradient& tg = split == 6 ? kuhn[q] : (is_odd ? odd[q] : even[q]);
                    const double df[3] = {f[t[1]] - f[t[0]], f[t[2]] - f[t[0]], f[t[3]] - f[t[0]]};
                    double g[3];
                    for (int r = 0; r < 3; ++r) g[r] = tg.inv[r][0] * df[0] + tg.inv[r][1] * df[1] + tg.inv[r][2] * df[2];
                    for (int v = 0; v < 4; ++v) {
                        const int32_t id = ids[t[v]];
                        if (id < 0) continue;
                        double* a = &acc[4 * static_cast<size_t>(id)];
                        a[0] += tg.volume * g[0];
                        a[1] += tg.volume * g[1];
                        a[2] += tg.volume * g[2];
                        a[3] += tg.volume;
                    }
                }
            }
    // Index space to world: x = A i + b, so grad_x = A^-T grad_i.
    const double a[3][3] = {{m[0], m[1], m[2]}, {m[4], m[5], m[6]}, {m[8], m[9], m[10]}};
    const double det = a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1]) -
                       a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0]) +
                       a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0]);
    double inv_t[3][3];  // (A^-1)^T = cofactor(A) / det
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) {
            const int r1 = (r + 1) % 3, r2 = (r + 2) % 3, c1 = (c + 1) % 3, c2 = (c + 2) % 3;
            inv_t[r][c] = (a[r1][c1] * a[r2][c2] - a[r1][c2] * a[r2][c1]) / det;
        }
    std::vector<double> out(static_cast<size_t>(3 * count), 0.0);
    for (int64_t v = 0; v < count; ++v) {
        const double* s = &acc[4 * v];
        if (!(s[3] > 0)) continue;
        const double gi[3] = {s[0] / s[3], s[1] / s[3], s[2] / s[3]};
        for (int r = 0; r < 3; ++r) out[3 * v + r] = inv_t[r][0] * gi[0] + inv_t[r][1] * gi[1] + inv_t[r][2] * gi[2];
    }
    return out;
}

}  // namespace

GridTets grid_to_tets(const double* values, int64_t nx, int64_t ny, int64_t nz, const double* m, int split,
                      const GridActivity& activity, const std::function<bool(double)>& poll) {
    if (split != 5 && split != 6) fail(ErrorKind::InvalidArgument, "split must be 5 or 6, got ", split);
    if (nx < 2 || ny < 2 || nz < 2)
        fail(ErrorKind::InvalidArgument, "values: a grid needs at least 2 nodes along each axis, got (", nx, ", ", ny,
             ", ", nz, ")");
    for (int64_t i = 0; i < nx * ny * nz; ++i)
        if (!std::isfinite(values[i])) {
            const int64_t x = i / (ny * nz), y = (i / nz) % ny, z = i % nz;
            fail(ErrorKind::NonFinite, "values[", x, ", ", y, ", ", z, "] = ", values[i], " is not finite");
        }
    for (int i = 0; i < 16; ++i)
        if (!std::isfinite(m[i])) fail(ErrorKind::NonFinite, "index_to_world has a non-finite entry ", m[i]);

    const int64_t cx = nx - 1, cy = ny - 1, cz = nz - 1;
    GridTets out;
    out.cells_total = cx * cy * cz;
    auto node = [&](int64_t i, int64_t j, int64_t k) { return (i * ny + j) * nz + k; };
    auto corner_node = [&](int64_t i, int64_t j, int64_t k, int c) {
        return node(i + (c >> 2), j + ((c >> 1) & 1), k + (c & 1));
    };
    auto keep_cell = [&](int64_t i, int64_t j, int64_t k) -> bool {
        if (activity.mask) return activity.mask[(i * cy + j) * cz + k] != 0;
        if (!activity.cull_by_value) return true;
        double lo = values[corner_node(i, j, k, 0)], hi = lo;
        for (int c = 1; c < 8; ++c) {
            const double v = values[corner_node(i, j, k, c)];
            lo = std::min(lo, v);
            hi = std::max(hi, v);
        }
        for (size_t s = 0; s < activity.support_lo.size(); ++s)
            if (lo < activity.support_hi[s] && hi > activity.support_lo[s]) return true;
        for (double c : activity.isovalues)
            if (lo <= c && c <= hi) return true;
        return false;
    };

    // Pass 1: active cells and the nodes they use.
    std::vector<uint8_t> kept(static_cast<size_t>(out.cells_total), 0);
    std::vector<int32_t> vertex(static_cast<size_t>(nx * ny * nz), -1);
    int64_t cells_done = 0, next_poll = 1 << 20;
    const double total_work = 2.0 * static_cast<double>(out.cells_total);
    for (int64_t i = 0; i < cx; ++i) {
        for (int64_t j = 0; j < cy; ++j)
            for (int64_t k = 0; k < cz; ++k) {
                if (!keep_cell(i, j, k)) continue;
                kept[(i * cy + j) * cz + k] = 1;
                ++out.cells_kept;
                for (int c = 0; c < 8; ++c) vertex[corner_node(i, j, k, c)] = 0;
            }
        cells_done += cy * cz;
        if (poll && cells_done >= next_poll) {
            next_poll = cells_done + (1 << 20);
            if (poll(cells_done / total_work)) fail(ErrorKind::Cancelled, "grid conversion cancelled");
        }
    }
    int64_t count = 0;
    for (int64_t i = 0; i < nx; ++i)
        for (int64_t j = 0; j < ny; ++j)
            for (int64_t k = 0; k < nz; ++k) {
                int32_t& id = vertex[node(i, j, k)];
                if (id < 0) continue;
                if (count >= INT32_MAX) fail(ErrorKind::InvalidArgument, "grid uses more than 2^31 - 1 nodes");
                id = static_cast<int32_t>(count++);
                out.points.push_back(m[0] * i + m[1] * j + m[2] * k + m[3]);
                out.points.push_back(m[4] * i + m[5] * j + m[6] * k + m[7]);
                out.points.push_back(m[8] * i + m[9] * j + m[10] * k + m[11]);
                out.values.push_back(values[node(i, j, k)]);
            }

    out.gradients = full_grid_gradients(values, nx, ny, nz, m, split, vertex, count);

    // Pass 2: tets of the active cells, each positively oriented: a template
    // tet keeps its vertex order when its orientation in index space times the
    // sign of the index-to-world determinant is positive.
    const double det_m = m[0] * (m[5] * m[10] - m[6] * m[9]) - m[1] * (m[4] * m[10] - m[6] * m[8]) +
                         m[2] * (m[4] * m[9] - m[5] * m[8]);
    auto oriented = [&](const int (&t)[4]) {
        double p[4][3];
        for (int i = 0; i < 4; ++i) {
            p[i][0] = t[i] >> 2;
            p[i][1] = (t[i] >> 1) & 1;
            p[i][2] = t[i] & 1;
        }
        return tet_det(p[0], p[1], p[2], p[3]) * det_m > 0;
    };
    bool keep_kuhn[6], keep_even[5], keep_odd[5];
    for (int q = 0; q < 6; ++q) keep_kuhn[q] = oriented(kKuhn[q]);
    for (int q = 0; q < 5; ++q) {
        keep_even[q] = oriented(kFiveEven[q]);
        keep_odd[q] = oriented(kFiveOdd[q]);
    }
    auto emit = [&](const int (&t)[4], bool keep, const int64_t ids[8]) {
        out.tets.push_back(ids[t[0]]);
        out.tets.push_back(ids[t[1]]);
        out.tets.push_back(ids[keep ? t[2] : t[3]]);
        out.tets.push_back(ids[keep ? t[3] : t[2]]);
    };
    out.tets.reserve(static_cast<size_t>(4 * split * out.cells_kept));
    for (int64_t i = 0; i < cx; ++i) {
        for (int64_t j = 0; j < cy; ++j)
            for (int64_t k = 0; k < cz; ++k) {
                if (!kept[(i * cy + j) * cz + k]) continue;
                int64_t ids[8];
                for (int c = 0; c < 8; ++c) ids[c] = vertex[corner_node(i, j, k, c)];
                if (split == 6) {
                    for (int q = 0; q < 6; ++q) emit(kKuhn[q], keep_kuhn[q], ids);
                } else if ((i + j + k) & 1) {
                    for (int q = 0; q < 5; ++q) emit(kFiveOdd[q], keep_odd[q], ids);
                } else {
                    for (int q = 0; q < 5; ++q) emit(kFiveEven[q], keep_even[q], ids);
                }
            }
        cells_done += cy * cz;
        if (poll && cells_done >= next_poll) {
            next_poll = cells_done + (1 << 20);
            if (poll(cells_done / total_work)) fail(ErrorKind::Cancelled, "grid conversion cancelled");
        }
    }
    return out;
}

}  // namespace tetvol
