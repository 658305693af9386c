// SPDX-License-Identifier: GPL-3.0-or-later
#include "point_location.h"

#include <algorithm>
#include <cmath>

#include "../common/parallel.h"

namespace tetvol {
namespace {

// A uniform grid over a box: `dims` buckets per axis of side `size`.
struct Buckets {
    double lo[3], size[3];
    int64_t dims[3];
    std::vector<int64_t> first;   // per bucket (+1): where its tets start in `tets`
    std::vector<int32_t> tets;

    int64_t axis_cell(int a, double x) const {
        const double c = std::floor((x - lo[a]) / size[a]);
        return static_cast<int64_t>(std::min(std::max(c, 0.0), static_cast<double>(dims[a] - 1)));
    }
    int64_t index(int64_t i, int64_t j, int64_t k) const { return (k * dims[1] + j) * dims[0] + i; }
};

Buckets bucket_tets(const TetMesh& mesh, Canceller& cancel) {
    const MeshReport& report = mesh.report();
    const double lo[3] = {report.bounds_min.x, report.bounds_min.y, report.bounds_min.z};
    const double hi[3] = {report.bounds_max.x, report.bounds_max.y, report.bounds_max.z};
    const int64_t m = mesh.num_tets();
    Buckets b;
    // About one bucket per tet, cubes where the box allows (at most 2^24 buckets).
    double extent[3], volume = 1.0;
    for (int a = 0; a < 3; ++a) {
        extent[a] = std::max(hi[a] - lo[a], 1e-300);
        volume *= extent[a];
    }
    const double side = std::cbrt(volume / static_cast<double>(std::max<int64_t>(m, 1)));
    int64_t total = 1;
    for (int a = 0; a < 3; ++a) {
        b.dims[a] = std::min<int64_t>(std::max<int64_t>(1, static_cast<int64_t>(std::ceil(extent[a] / side))), 256);
        total *= b.dims[a];
        b.lo[a] = lo[a];
        b.size[a] = extent[a] / static_cast<double>(b.dims[a]);
    }
    const std::vector<double>& p = mesh.points();
    const UninitializedVector<int32_t>& tets = mesh.tets();
    auto range = [&](int64_t t, int64_t from[3], int64_t to[3]) {
        for (int a = 0; a < 3; ++a) {
            double mn = p[3 * tets[4 * t] + a], mx = mn;
            for (int v = 1; v < 4; ++v) {
                const double x = p[3 * tets[4 * t + v] + a];
                mn = std::min(mn, x);
                mx = std::max(mx, x);
            }
            from[a] = b.axis_cell(a, mn);
            to[a] = b.axis_cell(a, mx);
        }
    };
    // Counting sort of (bucket, tet) pairs: count (pass 0), then place (pass 1).
    auto each_pair = [&](auto&& visit) {
        for (int64_t t = 0; t < m; ++t) {
            cancel.every(t, "bucketing tets to locate points");
            int64_t from[3], to[3];
            range(t, from, to);
            for (int64_t k = from[2]; k <= to[2]; ++k)
                for (int64_t j = from[1]; j <= to[1]; ++j)
                    for (int64_t i = from[0]; i <= to[0]; ++i) visit(b.index(i, j, k), static_cast<int32_t>(t));
        }
    };
    b.first.assign(total + 1, 0);
    each_pair([&](int64_t cell, int32_t) { ++b.first[cell + 1]; });
    for (int64_t c = 0; c < total; ++c) b.first[c + 1] += b.first[c];
    b.tets.resize(static_cast<size_t>(b.first[total]));
    std::vector<int64_t> fill(b.first.begin(), b.first.end() - 1);
    each_pair([&](int64_t cell, int32_t t) { b.tets[fill[cell]++] = t; });
    return b;
}

}  // namespace

PointLocation locate_points(const TetMesh& mesh, const double* points, int64_t count, int threads,
                            Canceller& cancel) {
    PointLocation out;
    out.tet.assign(static_cast<size_t>(count), -1);
    out.weights.assign(static_cast<size_t>(4 * count), 0.0);
    if (count == 0 || mesh.num_tets() == 0) return out;
    const Buckets b = bucket_tets(mesh, cancel);
    const MeshReport& report = mesh.report();
    const std::vector<double>& p = mesh.points();
    const UninitializedVector<int32_t>& tets = mesh.tets();
    parallel_for(count, threads, 1 << 10, [&](int64_t begin, int64_t end) {
        for (int64_t n = begin; n < end; ++n) {
            cancel.every(n, "locating points");
            const double x[3] = {points[3 * n], points[3 * n + 1], points[3 * n + 2]};
            if (!(x[0] >= report.bounds_min.x && x[0] <= report.bounds_max.x && x[1] >= report.bounds_min.y &&
                  x[1] <= report.bounds_max.y && x[2] >= report.bounds_min.z && x[2] <= report.bounds_max.z))
                continue;   // outside the box (NaN too)
            const int64_t cell = b.index(b.axis_cell(0, x[0]), b.axis_cell(1, x[1]), b.axis_cell(2, x[2]));
            double best_score = -1e-9, best_w[4] = {0, 0, 0, 0};
            int32_t best = -1;
            for (int64_t e = b.first[cell]; e < b.first[cell + 1]; ++e) {
                const int32_t t = b.tets[e];
                const double* v[4];
                for (int i = 0; i < 4; ++i) v[i] = &p[3 * tets[4 * int64_t(t) + i]];
                const double total = tet_det(v[0], v[1], v[2], v[3]);
                if (!(total > 0.0)) continue;
                double w[4], score = 1.0;
                for (int i = 0; i < 4; ++i) {
                    const double* q[4] = {v[0], v[1], v[2], v[3]};
                    q[i] = x;
                    w[i] = tet_det(q[0], q[1], q[2], q[3]) / total;
                    score = std::min(score, w[i]);
                }
                if (score > best_score) {
                    best_score = score;
                    best = t;
                    std::copy(w, w + 4, best_w);
                }
            }
            out.tet[n] = best;
            if (best >= 0) std::copy(best_w, best_w + 4, &out.weights[4 * n]);
        }
    });
    cancel.check("locating points");
    return out;
}

}  // namespace tetvol
