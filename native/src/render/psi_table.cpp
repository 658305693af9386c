// SPDX-License-Identifier: GPL-3.0-or-later
#include "psi_table.h"

#include <cmath>
#include <list>
#include <memory>
#include <mutex>

#include "../common/errors.h"
#include "../common/parallel.h"
#include "../kernels/psi.h"

namespace tetvol {

namespace {

// 8-point Gauss–Legendre on [-1, 1].
constexpr double kNodes[8] = {-0.9602898564975363, -0.7966664774136267, -0.5255324099163290, -0.1834346424956498,
                              0.1834346424956498,  0.5255324099163290,  0.7966664774136267,  0.9602898564975363};
constexpr double kWeights[8] = {0.1012285362903763, 0.2223810344533745, 0.3137066458778873, 0.3626837833783620,
                                0.3626837833783620, 0.3137066458778873, 0.2223810344533745, 0.1012285362903763};

}  // namespace

double psi_reference(double a, double b) {
    if (std::isinf(a) || std::isinf(b)) return 0.0;
    const double k = 0.5 * (b - a);
    const double root_k = std::sqrt(std::abs(k));
    auto exponent = [&](double x) { return (a + k * x) * x; };
    constexpr double kStep = 2.0;  // largest change of the exponent across one panel
    double x = 0.0, sum = 0.0;
    while (x < 1.0) {
        const double tx = exponent(x);
        if (tx > 44.0) break;  // exp(-44) ~ 8e-20: the rest is negligible
        const double slope = a + 2.0 * k * x;
        double h = kStep / std::max({slope, root_k * std::sqrt(kStep), 1e-300});
        h = std::min(h, 1.0 - x);
        const double mid = x + 0.5 * h;
        double panel = 0.0;
        for (int q = 0; q < 8; ++q) panel += kWeights[q] * std::exp(-exponent(mid + 0.5 * h * kNodes[q]));
        sum += 0.5 * h * panel;
        x += h;
    }
    return sum;
}

PsiTable psi_table(int n, int threads) {
    if (n < 2 || n > 8192) fail(ErrorKind::InvalidArgument, "psi table size must be in [2, 8192], got ", n);
    static std::mutex mutex;
    static std::list<std::pair<int, PsiTable>> kept;  // most recently used first
    {
        std::lock_guard<std::mutex> lock(mutex);
        for (auto it = kept.begin(); it != kept.end(); ++it)
            if (it->first == n) {
                kept.splice(kept.begin(), kept, it);
                return kept.front().second;
            }
    }
    // Built outside the lock: two threads asking for one new size at once
    // both build it (the same bits), rather than one waiting on the other.
    auto table = std::make_shared<std::vector<float>>(static_cast<size_t>(n) * n);
    std::vector<double> depth(n);
    for (int i = 0; i < n; ++i) depth[i] = psi_depth_of_gamma(static_cast<double>(i) / (n - 1));
    parallel_for(n, threads, 4, [&](int64_t begin, int64_t end) {
        for (int64_t i = begin; i < end; ++i)
            for (int j = 0; j < n; ++j) (*table)[i * n + j] = static_cast<float>(psi_reference(depth[i], depth[j]));
    });
    std::lock_guard<std::mutex> lock(mutex);
    for (auto it = kept.begin(); it != kept.end(); ++it)
        if (it->first == n) return it->second;
    kept.emplace_front(n, std::move(table));
    while (static_cast<int>(kept.size()) > kPsiTablesKept) kept.pop_back();
    return kept.front().second;
}

}  // namespace tetvol
