// SPDX-License-Identifier: GPL-3.0-or-later
#include "shadow_map.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include "../common/parallel.h"

namespace tetvol {

namespace {

constexpr float kLargestDepth = 80.0f;  // exp(-80) is 0 to float; a weight of 0 times it stays 0

// Per grid sample, the largest |T[i - 1] - 2 T[i] + T[i + 1]| along the three axes.
std::vector<float> sample_bends(const ShadowMapView& map, int threads) {
    const int64_t n0 = map.n[0], n1 = map.n[1], n2 = map.n[2];
    const int64_t total = n0 * n1 * n2;
    std::vector<float> t(static_cast<size_t>(total)), bends(static_cast<size_t>(total), 0.0f);
    parallel_for(total, threads, 1 << 16, [&](int64_t a, int64_t b) {
        for (int64_t i = a; i < b; ++i) t[i] = std::exp(-std::min(map.depth[i], kLargestDepth));
    });
    const int64_t stride[3] = {n1 * n2, n2, 1};
    parallel_for(n0, threads, 1, [&](int64_t a, int64_t b) {
        for (int64_t i = a; i < b; ++i)
            for (int64_t j = 0; j < n1; ++j)
                for (int64_t k = 0; k < n2; ++k) {
                    const int64_t at = i * stride[0] + j * stride[1] + k;
                    const int64_t index[3] = {i, j, k};
                    float worst = 0.0f;
                    for (int axis = 0; axis < 3; ++axis) {
                        if (index[axis] == 0 || index[axis] == map.n[axis] - 1) continue;
                        const float d = t[at - stride[axis]] - 2.0f * t[at] + t[at + stride[axis]];
                        worst = std::max(worst, std::fabs(d));
                    }
                    bends[at] = worst;
                }
    });
    return bends;
}

}  // namespace

void sample_shadow_map(const ShadowMapView& map, const double* points, int64_t n, int threads, float* transmittance,
                       float* bend) {
    const std::vector<float> bends = sample_bends(map, threads);
    const int64_t stride[3] = {static_cast<int64_t>(map.n[1]) * map.n[2], map.n[2], 1};
    parallel_for(n, threads, 4096, [&](int64_t a, int64_t b) {
        for (int64_t p = a; p < b; ++p) {
            const Vec3d x{points[3 * p] - map.origin.x, points[3 * p + 1] - map.origin.y, points[3 * p + 2] - map.origin.z};
            double c[3] = {dot(map.axes[0], x), dot(map.axes[1], x), dot(map.axes[2], x)};
            if (map.point) {
                c[0] /= c[2];
                c[1] /= c[2];
            }
            const double lo[3] = {map.lo.x, map.lo.y, map.lo.z}, step[3] = {map.step.x, map.step.y, map.step.z};
            int64_t base[3];
            float f[3];
            bool inside = true;
            for (int axis = 0; axis < 3; ++axis) {
                c[axis] = (c[axis] - lo[axis]) / step[axis];
                inside = inside && c[axis] >= 0.0 && c[axis] <= map.n[axis] - 1;  // (NaN: outside)
                if (!inside) break;
                base[axis] = std::min<int64_t>(static_cast<int64_t>(c[axis]), map.n[axis] - 2);
                f[axis] = static_cast<float>(c[axis] - static_cast<double>(base[axis]));
            }
            if (!inside) {
                transmittance[p] = 1.0f;
                bend[p] = 0.0f;
                continue;
            }
            const int64_t at = base[0] * stride[0] + base[1] * stride[1] + base[2];
            float total = 0.0f, weight = 0.0f, plain = 0.0f, worst = 0.0f;
            for (int di = 0; di < 2; ++di)
                for (int dj = 0; dj < 2; ++dj) {
                    const int64_t column = at + di * stride[0] + dj * stride[1];
                    const float near = std::min(map.depth[column], kLargestDepth);
                    const float far = std::min(map.depth[column + 1], kLargestDepth);
                    const float depth = near + f[2] * (far - near);
                    const float w = (di ? f[0] : 1.0f - f[0]) * (dj ? f[1] : 1.0f - f[1]);
                    plain += w * depth;
                    if (far > near) {
                        total += w * depth;
                        weight += w;
                    }
                    worst = std::max(worst, std::max(bends[column], bends[column + 1]));
                }
            transmittance[p] = std::exp(-(weight > 1e-6f ? total / weight : plain));
            bend[p] = worst;
        }
    });
}

}  // namespace tetvol
