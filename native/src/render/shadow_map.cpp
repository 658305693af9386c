// SPDX-License-Identifier: GPL-3.0-or-later
#include "shadow_map.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

#include "../common/parallel.h"

namespace tetvol {

namespace {

constexpr float kLargestDepth = 80.0f;  // exp(-80) is 0 to float; a weight of 0 times it stays 0

// The bends (per grid sample, the largest |T[i - 1] - 2 T[i] + T[i + 1]| along the three axes) of
// the columns that have any: a column with no medium (its last optical depth 0: depths only grow)
// has T = 1 throughout, and where its four neighbours have none either its bends are all 0. Most
// of a map's columns miss a culled volume, so only the others are stored (a full grid of a point
// light's map is 10M samples: allocating it cost more than sampling a million points).
class ColumnBends {
public:
    ColumnBends(const ShadowMapView& map, int threads) {
        const int64_t n0 = map.n[0], n1 = map.n[1], n2 = map.n[2];
        std::vector<uint8_t> empty(static_cast<size_t>(n0 * n1));
        for (int64_t column = 0; column < n0 * n1; ++column) empty[column] = !(map.depth[column * n2 + n2 - 1] > 0.0f);
        m_first.assign(static_cast<size_t>(n0 * n1), -1);
        int64_t stored = 0;
        for (int64_t i = 0; i < n0; ++i)
            for (int64_t j = 0; j < n1; ++j) {
                const int64_t column = i * n1 + j;
                const bool quiet = empty[column] && (i == 0 || empty[column - n1]) && (i == n0 - 1 || empty[column + n1]) &&
                                   (j == 0 || empty[column - 1]) && (j == n1 - 1 || empty[column + 1]);
                if (!quiet) m_first[column] = (stored++) * n2;
            }
        m_bends.resize(static_cast<size_t>(stored * n2));
        // Rows of T (n1 x n2) for rows i - 1, i and i + 1, per task.
        parallel_for(n0, threads, 4, [&](int64_t a, int64_t b) {
            std::vector<float> rows[3];
            for (auto& row : rows) row.resize(static_cast<size_t>(n1 * n2));
            const auto fill = [&](int64_t i, std::vector<float>& row) {
                if (i < 0 || i >= n0) return;
                for (int64_t j = 0; j < n1; ++j) {
                    const float* depth = map.depth + (i * n1 + j) * n2;
                    float* out = row.data() + j * n2;
                    if (empty[i * n1 + j])
                        std::fill(out, out + n2, 1.0f);
                    else
                        for (int64_t k = 0; k < n2; ++k) out[k] = std::exp(-std::min(depth[k], kLargestDepth));
                }
            };
            fill(a - 1, rows[0]);
            fill(a, rows[1]);
            for (int64_t i = a; i < b; ++i) {
                fill(i + 1, rows[2]);
                const std::vector<float>& below = rows[0];
                const std::vector<float>& here = rows[1];
                const std::vector<float>& above = rows[2];
                for (int64_t j = 0; j < n1; ++j) {
                    const int64_t first = m_first[i * n1 + j];
                    if (first < 0) continue;
                    const float* t = here.data() + j * n2;
                    float* out = m_bends.data() + first;
                    for (int64_t k = 0; k < n2; ++k) {
                        float worst = 0.0f;
                        if (i > 0 && i < n0 - 1) worst = std::fabs(below[j * n2 + k] - 2.0f * t[k] + above[j * n2 + k]);
                        if (j > 0 && j < n1 - 1) worst = std::max(worst, std::fabs(t[k - n2] - 2.0f * t[k] + t[k + n2]));
                        if (k > 0 && k < n2 - 1) worst = std::max(worst, std::fabs(t[k - 1] - 2.0f * t[k] + t[k + 1]));
                        out[k] = worst;
                    }
                }
                std::swap(rows[0], rows[1]);
                std::swap(rows[1], rows[2]);
            }
        });
    }

    // The bend at sample k of a column (its index i n1 + j).
    float at(int64_t column, int64_t k) const {
        const int64_t first = m_first[column];
        return first < 0 ? 0.0f : m_bends[first + k];
    }

private:
    std::vector<int64_t> m_first;  // per column: its first sample's place in m_bends, or -1 (all 0)
    std::vector<float> m_bends;
};

}  // namespace

void sample_shadow_map(const ShadowMapView& map, const double* points, int64_t n, int threads, float* transmittance,
                       float* bend) {
    const ColumnBends bends(map, threads);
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
                    const int64_t index = column / stride[1];
                    worst = std::max(worst, std::max(bends.at(index, base[2]), bends.at(index, base[2] + 1)));
                }
            transmittance[p] = std::exp(-(weight > 1e-6f ? total / weight : plain));
            bend[p] = worst;
        }
    });
}

}  // namespace tetvol
