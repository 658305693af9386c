// SPDX-License-Identifier: GPL-3.0-or-later
#include "gradients.h"

#include <algorithm>
#include <cmath>
#include <mutex>

#include "../common/parallel.h"
#include "../common/vec.h"

namespace tetvol {

namespace {

// 6 V g and 6 V for one tet (see the header).
inline void weighted_gradient(const double* points, const int32_t* tet, const double* values, Vec3d& six_v_g,
                              double& six_v) {
    const double* p0 = points + 3 * tet[0];
    Vec3d e[3];
    double df[3];
    for (int j = 0; j < 3; ++j) {
        const double* p = points + 3 * tet[j + 1];
        e[j] = Vec3d{p[0] - p0[0], p[1] - p0[1], p[2] - p0[2]};
        df[j] = values[tet[j + 1]] - values[tet[0]];
    }
    const Vec3d c23 = cross(e[1], e[2]);
    const Vec3d c31 = cross(e[2], e[0]);
    const Vec3d c12 = cross(e[0], e[1]);
    six_v = dot(e[0], c23);
    six_v_g = c23 * df[0] + c31 * df[1] + c12 * df[2];
}

}  // namespace

std::vector<double> tet_gradients(const double* points, const int32_t* tets, int64_t num_tets, const double* values,
                                  int threads) {
    std::vector<double> out(static_cast<size_t>(3 * num_tets), 0.0);
    parallel_for(num_tets, threads, 1 << 15, [&](int64_t begin, int64_t end) {
        for (int64_t t = begin; t < end; ++t) {
            Vec3d six_v_g;
            double six_v;
            weighted_gradient(points, tets + 4 * t, values, six_v_g, six_v);
            if (six_v == 0.0 || !std::isfinite(six_v)) continue;
            const Vec3d g = six_v_g * (1.0 / six_v);
            if (!std::isfinite(g.x) || !std::isfinite(g.y) || !std::isfinite(g.z)) continue;
            out[3 * t] = g.x;
            out[3 * t + 1] = g.y;
            out[3 * t + 2] = g.z;
        }
    });
    return out;
}

std::vector<double> vertex_gradients(const double* points, int64_t num_points, const int32_t* tets, int64_t num_tets,
                                     const double* values, int threads) {
    // Scatter into per-thread accumulators (x, y, z, volume), then reduce.
    const int workers = std::max(1, std::min<int>(resolve_thread_count(threads), static_cast<int>(num_tets / 65536) + 1));
    std::vector<std::vector<double>> partial(static_cast<size_t>(workers));
    std::mutex slot_mutex;
    int next_slot = 0;
    const int64_t chunk = (num_tets + workers - 1) / std::max(workers, 1);
    parallel_for(workers, workers, 1, [&](int64_t begin, int64_t end) {
        for (int64_t w = begin; w < end; ++w) {
            int slot;
            {
                std::lock_guard<std::mutex> lock(slot_mutex);
                slot = next_slot++;
            }
            std::vector<double>& acc = partial[slot];
            acc.assign(static_cast<size_t>(4 * num_points), 0.0);
            const int64_t t_end = std::min(num_tets, (w + 1) * chunk);
            for (int64_t t = w * chunk; t < t_end; ++t) {
                Vec3d six_v_g;
                double six_v;
                weighted_gradient(points, tets + 4 * t, values, six_v_g, six_v);
                if (!(six_v > 0.0)) continue;  // flat (or, impossible after orientation, inverted)
                for (int i = 0; i < 4; ++i) {
                    double* a = &acc[4 * tets[4 * t + i]];
                    a[0] += six_v_g.x;
                    a[1] += six_v_g.y;
                    a[2] += six_v_g.z;
                    a[3] += six_v;
                }
            }
        }
    });
    std::vector<double> out(static_cast<size_t>(3 * num_points), 0.0);
    parallel_for(num_points, threads, 1 << 16, [&](int64_t begin, int64_t end) {
        for (int64_t v = begin; v < end; ++v) {
            double sum[4] = {0, 0, 0, 0};
            for (const auto& acc : partial)
                for (int k = 0; k < 4; ++k) sum[k] += acc[4 * v + k];
            if (sum[3] > 0.0)
                for (int k = 0; k < 3; ++k) out[3 * v + k] = sum[k] / sum[3];
        }
    });
    return out;
}

}  // namespace tetvol
