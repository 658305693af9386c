// SPDX-License-Identifier: GPL-3.0-or-later
#include "grid_bisection.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <limits>
#include <mutex>

#include "../common/errors.h"
#include "../common/morton.h"
#include "../common/parallel.h"
#include "tet_topology.h"

namespace tetvol {

namespace {

// A tet of the hierarchy in Maubach's form: vertices in grid index
// coordinates, in the order that fixes the refinement edge v[0] -- v[tag].
struct BisectionTet {
    int32_t v[4][3];
    int32_t tag;
};

// The refinement edge's midpoint is a grid node: the tet can be bisected.
// Only the cells' own Kuhn tets (refinement edge a unit cell's diagonal) cannot.
bool refinable(const BisectionTet& t) {
    for (int a = 0; a < 3; ++a)
        if ((t.v[t.tag][a] - t.v[0][a]) & 1) return false;
    return true;
}

// Maubach's rule in three dimensions: z halves v0 -- vk; the children are
// (v0 .. v(k-1), z, v(k+1) .. v3) and (v1 .. vk, z, v(k+1) .. v3), tag k - 1,
// or 3 after 1.
void bisect(const BisectionTet& t, BisectionTet& first, BisectionTet& second) {
    const int k = t.tag;
    int32_t z[3];
    for (int a = 0; a < 3; ++a) z[a] = (t.v[0][a] + t.v[k][a]) / 2;
    for (int i = 0; i < 4; ++i)
        for (int a = 0; a < 3; ++a) {
            first.v[i][a] = i < k ? t.v[i][a] : (i == k ? z[a] : t.v[i][a]);
            second.v[i][a] = i < k ? t.v[i + 1][a] : (i == k ? z[a] : t.v[i][a]);
        }
    first.tag = second.tag = k > 1 ? k - 1 : 3;
}

int64_t floor_div(int64_t a, int64_t b) {
    int64_t q = a / b;
    if ((a % b != 0) && ((a < 0) != (b < 0))) --q;
    return q;
}

// A tet's four face planes in integers, each oriented toward the vertex off it:
// n_f . (p - a_f) >= 0 inside, and scale_f = n_f . (v_f - a_f) > 0.
struct TetPlanes {
    int64_t n[4][3], a[4][3], scale[4];
    explicit TetPlanes(const BisectionTet& t) {
        for (int f = 0; f < 4; ++f) {
            const int32_t* p0 = t.v[(f + 1) & 3];
            const int32_t* p1 = t.v[(f + 2) & 3];
            const int32_t* p2 = t.v[(f + 3) & 3];
            const int64_t e1[3] = {p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]};
            const int64_t e2[3] = {p2[0] - p0[0], p2[1] - p0[1], p2[2] - p0[2]};
            int64_t nf[3] = {e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2],
                             e1[0] * e2[1] - e1[1] * e2[0]};
            const int32_t* q = t.v[f];
            int64_t side = nf[0] * (q[0] - p0[0]) + nf[1] * (q[1] - p0[1]) + nf[2] * (q[2] - p0[2]);
            if (side < 0) {
                for (int c = 0; c < 3; ++c) nf[c] = -nf[c];
                side = -side;
            }
            for (int c = 0; c < 3; ++c) {
                n[f][c] = nf[c];
                a[f][c] = p0[c];
            }
            scale[f] = side;
        }
    }
    // The barycentric coordinate of vertex f at node (i, j, k).
    double barycentric(int f, int64_t i, int64_t j, int64_t k) const {
        return double(n[f][0] * (i - a[f][0]) + n[f][1] * (j - a[f][1]) + n[f][2] * (k - a[f][2])) / double(scale[f]);
    }
};

// The grid nodes in the closed tet, row by row: for each (i, j) of its
// bounding box, the k range the four face planes allow (exact in integers).
// visit(i, j, k) returns false to stop; returns false if stopped.
template <typename Visit>
bool for_nodes_in(const BisectionTet& t, Visit&& visit) {
    const TetPlanes planes(t);
    const auto& n = planes.n;
    const auto& a = planes.a;
    int64_t lo[3], hi[3];
    for (int c = 0; c < 3; ++c) {
        lo[c] = hi[c] = t.v[0][c];
        for (int i = 1; i < 4; ++i) {
            lo[c] = std::min<int64_t>(lo[c], t.v[i][c]);
            hi[c] = std::max<int64_t>(hi[c], t.v[i][c]);
        }
    }
    for (int64_t i = lo[0]; i <= hi[0]; ++i)
        for (int64_t j = lo[1]; j <= hi[1]; ++j) {
            int64_t k0 = lo[2], k1 = hi[2];
            for (int f = 0; f < 4 && k0 <= k1; ++f) {
                // n . (p - a) >= 0  <=>  n_z k >= r
                const int64_t r = n[f][2] * a[f][2] - n[f][0] * (i - a[f][0]) - n[f][1] * (j - a[f][1]);
                if (n[f][2] > 0)
                    k0 = std::max(k0, -floor_div(-r, n[f][2]));
                else if (n[f][2] < 0)
                    k1 = std::min(k1, floor_div(-r, -n[f][2]));
                else if (r > 0)
                    k1 = k0 - 1;
            }
            for (int64_t k = k0; k <= k1; ++k)
                if (!visit(i, j, k)) return false;
        }
    return true;
}

// The grid nodes the mesh holds, as rows of the fit: rows 0 .. nv-1 are the
// vertices' own nodes (the mesh's value there is x[v]); the rows after them
// the other nodes held, each with the four vertices of one tet holding it
// and their barycentric weights there (value sum_f weight * x[vertex]).
// Only those other nodes take memory (56 bytes each), not the whole grid.
struct NodeSamples {
    const std::vector<int64_t>* vertex_node = nullptr;
    std::vector<int64_t> node;
    std::vector<int32_t> vertex;
    std::vector<double> weight;
    int64_t vertices() const { return static_cast<int64_t>(vertex_node->size()); }
    int64_t size() const { return vertices() + static_cast<int64_t>(node.size()); }
    int64_t node_of(int64_t s) const { return s < vertices() ? (*vertex_node)[s] : node[s - vertices()]; }
    double at(int64_t s, const std::vector<double>& x) const {
        const int64_t nv = vertices();
        if (s < nv) return x[s];
        const int32_t* v = &vertex[4 * (s - nv)];
        const double* w = &weight[4 * (s - nv)];
        return w[0] * x[v[0]] + w[1] * x[v[1]] + w[2] * x[v[2]] + w[3] * x[v[3]];
    }
    // Calls add(v, w) for each vertex v and weight w of row s.
    template <typename Add>
    void for_row(int64_t s, Add&& add) const {
        const int64_t nv = vertices();
        if (s < nv) {
            add(static_cast<int32_t>(s), 1.0);
            return;
        }
        for (int f = 0; f < 4; ++f) add(vertex[4 * (s - nv) + f], weight[4 * (s - nv) + f]);
    }
    // out = A x: the mesh's values at the rows.
    void gather(const std::vector<double>& x, std::vector<double>& out, int threads) const {
        out.resize(static_cast<size_t>(size()));
        parallel_for(size(), threads, 1 << 14, [&](int64_t s0, int64_t s1) {
            for (int64_t s = s0; s < s1; ++s) out[s] = at(s, x);
        });
    }
    // out = A^T (r .* r_scale) with r_scale 1 (or the weights squared when `squared`), each thread
    // into its own buffer over a fixed range of rows, then summed: the same sums in the same order
    // whatever the timing.
    void scatter(const std::vector<double>& r, std::vector<double>& out, size_t nv, int threads,
                 bool squared = false) const {
        const int parts = std::max(1, threads);
        std::vector<std::vector<double>> partial(static_cast<size_t>(parts), std::vector<double>(nv, 0.0));
        const int64_t n = size(), per = (n + parts - 1) / parts;
        parallel_for(parts, threads, 1, [&](int64_t p0, int64_t p1) {
            for (int64_t p = p0; p < p1; ++p) {
                std::vector<double>& acc = partial[p];
                for (int64_t s = p * per; s < std::min(n, (p + 1) * per); ++s)
                    for_row(s, [&](int32_t v, double w) { acc[v] += (squared ? w * w : w) * r[s]; });
            }
        });
        out.assign(nv, 0.0);
        parallel_for(static_cast<int64_t>(nv), threads, 1 << 15, [&](int64_t v0, int64_t v1) {
            for (int64_t v = v0; v < v1; ++v)
                for (const std::vector<double>& acc : partial) out[v] += acc[v];
        });
    }
    double worst_error(const double* grid, const std::vector<double>& x, int threads) const {
        double worst = 0.0;
        std::mutex mutex;
        parallel_for(size(), threads, 1 << 14, [&](int64_t s0, int64_t s1) {
            double local = 0.0;
            for (int64_t s = s0; s < s1; ++s) local = std::max(local, std::abs(grid[node_of(s)] - at(s, x)));
            std::lock_guard<std::mutex> lock(mutex);
            worst = std::max(worst, local);
        });
        return worst;
    }
};

// Vertex values x (the grid's on entry) replaced by the least-squares fit of
// the mesh to the grid at every sample, then held within the tolerance.
//
// Why: the interpolant of a curved field errs to one side inside each tet (by
// the field's curvature), and that bias adds up along a ray; the fit centres
// the error on zero. Conjugate gradients on the normal equations (CGLS) with
// the columns scaled to unit norm (A^T A is then like a diagonally scaled
// mass matrix, well conditioned), from the interpolant: measured, 13
// iterations bring the normal equations' residual down by 1e6 on smoke.vdb.
//
// Holding: a sample over the tolerance (where `counts` says its error shows)
// halves the correction x - grid of its tet's vertices, round after round,
// and after eight rounds drops it. With every correction of a tet dropped its
// samples are back on the interpolant, which the refinement left within the
// tolerance, so the loop ends with every sample within it.
template <typename Counts>
void fit_values(const NodeSamples& samples, const double* grid, std::vector<double>& x, double tol, Counts&& counts,
                int threads) {
    const size_t nv = x.size();
    const int64_t ns = samples.size();
    if (nv == 0 || ns == 0) return;
    const std::vector<double> x0 = x;
    std::vector<double> b(static_cast<size_t>(ns));
    for (int64_t s = 0; s < ns; ++s) b[s] = grid[samples.node_of(s)];
    std::vector<double> scale(nv, 0.0);
    {
        const std::vector<double> ones(static_cast<size_t>(ns), 1.0);
        samples.scatter(ones, scale, nv, threads, true);  // each column's squared norm
        for (double& c : scale) c = c > 0 ? 1.0 / std::sqrt(c) : 0.0;
    }
    std::vector<double> r, q, sv, p(nv), dp(nv), y(nv, 0.0);
    samples.gather(x0, r, threads);
    for (int64_t s = 0; s < ns; ++s) r[s] = b[s] - r[s];
    samples.scatter(r, sv, nv, threads);
    for (size_t v = 0; v < nv; ++v) sv[v] *= scale[v];
    p = sv;
    double gamma = 0.0;
    for (double c : sv) gamma += c * c;
    const double gamma0 = gamma;
    // Stop once the normal equations' residual has fallen by 1e6: the values then move by far less
    // than the tolerance they are held to below.
    for (int iteration = 0; iteration < 60 && gamma > 1e-12 * gamma0 && gamma > 0; ++iteration) {
        for (size_t v = 0; v < nv; ++v) dp[v] = scale[v] * p[v];
        samples.gather(dp, q, threads);
        double qq = 0.0;
        for (double c : q) qq += c * c;
        if (!(qq > 0)) break;
        const double alpha = gamma / qq;
        for (size_t v = 0; v < nv; ++v) y[v] += alpha * p[v];
        for (int64_t s = 0; s < ns; ++s) r[s] -= alpha * q[s];
        samples.scatter(r, sv, nv, threads);
        double next = 0.0;
        for (size_t v = 0; v < nv; ++v) {
            sv[v] *= scale[v];
            next += sv[v] * sv[v];
        }
        const double beta = next / gamma;
        gamma = next;
        for (size_t v = 0; v < nv; ++v) p[v] = sv[v] + beta * p[v];
    }
    std::vector<double> correction(nv);
    for (size_t v = 0; v < nv; ++v) correction[v] = scale[v] * y[v];
    std::vector<uint8_t> shrink(nv);
    for (int round = 0;; ++round) {
        for (size_t v = 0; v < nv; ++v) x[v] = x0[v] + correction[v];
        std::fill(shrink.begin(), shrink.end(), 0);
        std::vector<int64_t> over;  // nodes over the tolerance, found in parallel, marked after
        std::mutex over_mutex;
        parallel_for(ns, threads, 1 << 15, [&](int64_t s0, int64_t s1) {
            std::vector<int64_t> local;
            for (int64_t s = s0; s < s1; ++s) {
                const double u = samples.at(s, x);
                if (std::abs(u - b[s]) > tol && counts(u, b[s])) local.push_back(s);
            }
            std::lock_guard<std::mutex> lock(over_mutex);
            over.insert(over.end(), local.begin(), local.end());
        });
        for (int64_t s : over)
            samples.for_row(s, [&](int32_t v, double) { shrink[v] = 1; });
        const bool any = !over.empty();
        if (!any) return;
        if (round > 64)
            fail(ErrorKind::Internal, "grid bisection: the fitted values cannot be held within the tolerance");
        for (size_t v = 0; v < nv; ++v)
            if (shrink[v]) correction[v] = round < 8 ? 0.5 * correction[v] : 0.0;
    }
}

// Whether a node's error between values u and v counts, for the main field
// (further null) or a further one: the measure in grid_bisection.h.
bool error_shows(const GridActivity& activity, const GridField* further, double u, double v) {
    if (!activity.cull_by_value) return true;
    const double lo = std::min(u, v), hi = std::max(u, v);
    if (!further) return value_range_visible(lo, hi, activity);
    return further->support_lo.empty() || field_range_glows(lo, hi, *further);
}

// The linear interpolant of a grid on a tet, at its vertices' values.
struct TetInterpolant {
    double f0, g[3];
    int32_t origin[3];
    double at(int64_t i, int64_t j, int64_t k) const {
        return f0 + g[0] * double(i - origin[0]) + g[1] * double(j - origin[1]) + g[2] * double(k - origin[2]);
    }
};

class Hierarchy {
public:
    Hierarchy(const double* values, int64_t nx, int64_t ny, int64_t nz, const GridTolerance& tolerance,
              const GridActivity& activity, const std::vector<GridField>& extra)
        : m_values(values), m_n{nx, ny, nz}, m_tolerance(tolerance), m_activity(activity), m_extra(extra) {}

    int64_t node(int64_t i, int64_t j, int64_t k) const { return (i * m_n[1] + j) * m_n[2] + k; }
    int64_t node(const int32_t* p) const { return node(p[0], p[1], p[2]); }

    bool outside(const BisectionTet& t) const {  // no volume in common with the grid's box
        for (int c = 0; c < 3; ++c) {
            int32_t lo = t.v[0][c], hi = t.v[0][c];
            for (int i = 1; i < 4; ++i) {
                lo = std::min(lo, t.v[i][c]);
                hi = std::max(hi, t.v[i][c]);
            }
            if (hi <= 0 || lo >= m_n[c] - 1) return true;
        }
        return false;
    }
    bool inside(const BisectionTet& t) const {
        for (int i = 0; i < 4; ++i)
            for (int c = 0; c < 3; ++c)
                if (t.v[i][c] < 0 || t.v[i][c] > m_n[c] - 1) return false;
        return true;
    }

    TetInterpolant interpolant(const BisectionTet& t, const double* grid) const {
        double e[3][3], df[3];
        const double f0 = grid[node(t.v[0])];
        for (int r = 0; r < 3; ++r) {
            for (int c = 0; c < 3; ++c) e[r][c] = double(t.v[r + 1][c] - t.v[0][c]);
            df[r] = grid[node(t.v[r + 1])] - f0;
        }
        // g solves e g = df (Cramer; the entries are small integers, so det is exact).
        const double det = e[0][0] * (e[1][1] * e[2][2] - e[1][2] * e[2][1]) -
                           e[0][1] * (e[1][0] * e[2][2] - e[1][2] * e[2][0]) +
                           e[0][2] * (e[1][0] * e[2][1] - e[1][1] * e[2][0]);
        TetInterpolant out;
        out.f0 = f0;
        for (int c = 0; c < 3; ++c) {
            double m[3][3];
            for (int r = 0; r < 3; ++r)
                for (int cc = 0; cc < 3; ++cc) m[r][cc] = cc == c ? df[r] : e[r][cc];
            out.g[c] = (m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) -
                        m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0]) +
                        m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])) /
                       det;
            out.origin[c] = t.v[0][c];
        }
        return out;
    }

    // Whether some grid node in the tet is over its tolerance (the measure in
    // grid_bisection.h).
    bool over_tolerance(const BisectionTet& t) const {
        // The refinement edge's midpoint first, where a tet too coarse is most often off; the
        // interpolant there is the mean of the edge's ends, so a tet to bisect costs nothing more.
        {
            const int k = t.tag;
            const int64_t a = node(t.v[0]), b = node(t.v[k]);
            const int64_t mid = node((t.v[0][0] + t.v[k][0]) / 2, (t.v[0][1] + t.v[k][1]) / 2,
                                     (t.v[0][2] + t.v[k][2]) / 2);
            const double u = 0.5 * (m_values[a] + m_values[b]), v = m_values[mid];
            if (std::abs(v - u) > m_tolerance.value && error_shows(m_activity, nullptr, u, v)) return true;
        }
        const TetInterpolant main = interpolant(t, m_values);
        TetInterpolant further[8];
        const size_t count = std::min<size_t>(m_extra.size(), 8);
        for (size_t g = 0; g < count; ++g) further[g] = interpolant(t, m_extra[g].values);
        // Whether node (i, j, k) is within the tolerance (the visitor of for_nodes_in: false stops).
        auto within = [&](int64_t i, int64_t j, int64_t k) {
            const int64_t n = node(i, j, k);
            const double v = m_values[n], u = main.at(i, j, k);
            if (std::abs(v - u) > m_tolerance.value && error_shows(m_activity, nullptr, u, v)) return false;
            for (size_t g = 0; g < count; ++g) {
                const double gv = m_extra[g].values[n], gu = further[g].at(i, j, k);
                if (std::abs(gv - gu) > m_tolerance.extra[g] && error_shows(m_activity, &m_extra[g], gu, gv))
                    return false;
            }
            return true;
        };
        return !for_nodes_in(t, within);
    }

    // With cull_by_value: the tet's interpolant has positive extinction
    // somewhere, an isosurface, or light from a further field.
    bool visible(const BisectionTet& t) const {
        if (!m_activity.cull_by_value) return true;
        return nodes_seen(m_values, m_activity, m_extra, [&](const double* grid, double& lo, double& hi) {
            lo = INFINITY;
            hi = -INFINITY;
            for (int i = 0; i < 4; ++i) {
                const double v = grid[node(t.v[i])];
                lo = std::min(lo, v);
                hi = std::max(hi, v);
            }
        });
    }

private:
    const double* m_values;
    int64_t m_n[3];
    const GridTolerance& m_tolerance;
    const GridActivity& m_activity;
    const std::vector<GridField>& m_extra;
};

void check_size(size_t tets) {
    if (static_cast<int64_t>(tets) > kMaxTets)
        fail(ErrorKind::InvalidArgument, "the adaptive conversion would make more than ", kMaxTets,
             " tets; raise the tolerance, or crop or resample the grid");
}

}  // namespace

GridConversion adaptive_grid_to_tets(const double* values, int64_t nx, int64_t ny, int64_t nz, const double* m,
                                     const GridTolerance& tolerance, const GridActivity& activity,
                                     const std::string& field, int threads, const std::function<bool(double)>& poll,
                                     const std::vector<GridField>& extra) {
    threads = resolve_thread_count(threads);
    const double det_m = check_grid(values, nx, ny, nz, m, field, threads, extra);
    if (!(tolerance.value > 0) || !std::isfinite(tolerance.value))
        fail(ErrorKind::InvalidArgument, "tolerance must be positive and finite, got ", tolerance.value);
    if (tolerance.extra.size() != extra.size())
        fail(ErrorKind::InvalidArgument, "tolerance: expected one per further field (", extra.size(), "), got ",
             tolerance.extra.size());
    for (size_t g = 0; g < extra.size(); ++g)
        if (!(tolerance.extra[g] >= 0) || !std::isfinite(tolerance.extra[g]))
            fail(ErrorKind::InvalidArgument, "tolerance for field '", extra[g].name, "' must be >= 0 and finite, got ",
                 tolerance.extra[g]);
    if (extra.size() > 8) fail(ErrorKind::InvalidArgument, "an adaptive conversion takes at most 8 further fields");
    if (activity.mask)
        fail(ErrorKind::InvalidArgument,
             "an adaptive conversion cannot take a cell mask; pass active=(transfer function, isovalues) or none");
    if (std::max({nx, ny, nz}) > (int64_t(1) << 20))
        fail(ErrorKind::InvalidArgument, "an adaptive conversion takes at most 2^20 nodes per axis");
    auto stage = [&](double fraction) {
        if (poll && poll(fraction)) fail(ErrorKind::Cancelled, "grid conversion cancelled");
    };
    const Hierarchy hierarchy(values, nx, ny, nz, tolerance, activity, extra);

    // The root: the Kuhn split of a cube of 2^L cells from node (0, 0, 0)
    // holding the grid, each tet ordered along its path (tag 3: the cube's
    // diagonal is bisected first).
    int32_t side = 1;
    int levels = 1;
    while (side < std::max({nx, ny, nz}) - 1) side *= 2, levels += 3;
    std::vector<BisectionTet> current, next, leaves;
    {
        const int axes[6][3] = {{0, 1, 2}, {0, 2, 1}, {1, 0, 2}, {1, 2, 0}, {2, 0, 1}, {2, 1, 0}};
        for (const auto& order : axes) {
            BisectionTet t{};
            for (int s = 0; s < 3; ++s) {
                for (int c = 0; c < 3; ++c) t.v[s + 1][c] = t.v[s][c];
                t.v[s + 1][order[s]] = side;
            }
            t.tag = 3;
            current.push_back(t);
        }
    }

    // Top down, one level at a time: drop what is outside the grid, bisect
    // what crosses its boundary or misses a node by more than the tolerance.
    enum : uint8_t { kDrop, kLeaf, kBisect };
    std::vector<uint8_t> action;
    for (int level = 0; !current.empty(); ++level) {
        action.assign(current.size(), kDrop);
        parallel_for(static_cast<int64_t>(current.size()), threads, 256, [&](int64_t t0, int64_t t1) {
            for (int64_t t = t0; t < t1; ++t) {
                const BisectionTet& tet = current[t];
                if (hierarchy.outside(tet)) continue;
                if (!hierarchy.inside(tet)) {
                    // Only unit cells' Kuhn tets are not refinable, and they are in or out.
                    if (!refinable(tet))
                        fail(ErrorKind::Internal, "grid bisection: a unit tet crosses the grid's boundary");
                    action[t] = kBisect;
                } else {
                    action[t] = refinable(tet) && hierarchy.over_tolerance(tet) ? kBisect : kLeaf;
                }
            }
        });
        for (size_t t = 0; t < current.size(); ++t) {
            if (action[t] == kLeaf) {
                leaves.push_back(current[t]);
            } else if (action[t] == kBisect) {
                BisectionTet a, b;
                bisect(current[t], a, b);
                next.push_back(a);
                next.push_back(b);
            }
        }
        check_size(leaves.size() + next.size());
        current.swap(next);
        next.clear();
        stage(0.5 * std::min(1.0, double(level + 1) / levels));
    }
    std::vector<BisectionTet>().swap(current);

    // Conformity: bisect every leaf with a vertex at one of its edges'
    // midpoints until none has, marking the new vertices as they come. A
    // child's interpolant passes through the new vertex's value, not its
    // parent's, so the children these bisections make are measured again
    // (and bisected while over the tolerance) until they settle too.
    std::vector<uint8_t> is_vertex(static_cast<size_t>(nx * ny * nz), 0);
    for (const BisectionTet& t : leaves)
        for (int i = 0; i < 4; ++i) is_vertex[hierarchy.node(t.v[i])] = 1;
    std::vector<uint8_t> unmeasured(leaves.size(), 0), split;
    // A vertex at the midpoint of one of the tet's edges (of even length: a grid node).
    auto hangs = [&](const BisectionTet& tet) {
        for (int a = 0; a < 4; ++a)
            for (int b = a + 1; b < 4; ++b) {
                int32_t mid[3];
                bool node_at_mid = true;
                for (int c = 0; c < 3; ++c) {
                    const int32_t sum = tet.v[a][c] + tet.v[b][c];
                    node_at_mid = node_at_mid && (sum & 1) == 0;
                    mid[c] = sum / 2;
                }
                if (node_at_mid && is_vertex[hierarchy.node(mid)]) return true;
            }
        return false;
    };
    for (int round = 0;; ++round) {
        if (round > 64 * levels) fail(ErrorKind::Internal, "grid bisection: the conformity closure does not end");
        split.assign(leaves.size(), 0);
        std::atomic<int64_t> count{0};
        parallel_for(static_cast<int64_t>(leaves.size()), threads, 4096, [&](int64_t t0, int64_t t1) {
            int64_t local = 0;
            for (int64_t t = t0; t < t1; ++t) {
                const BisectionTet& tet = leaves[t];
                split[t] = hangs(tet) ? 1 : 0;
                if (!split[t] && unmeasured[t])
                    split[t] = refinable(tet) && hierarchy.over_tolerance(tet) ? 1 : 0;
                unmeasured[t] = 0;
                local += split[t];
            }
            count += local;
        });
        if (count.load() == 0) break;
        // Bisect, and go on bisecting the children that hang on what is marked
        // by now (fewer rounds); each child is measured next round.
        std::vector<BisectionTet> stack;
        for (size_t t = 0, n = leaves.size(); t < n; ++t) {
            if (!split[t]) continue;
            stack.assign(1, leaves[t]);
            bool first = true;
            while (!stack.empty()) {
                const BisectionTet tet = stack.back();
                stack.pop_back();
                BisectionTet a, b;
                bisect(tet, a, b);
                is_vertex[hierarchy.node(a.v[tet.tag])] = 1;  // the new vertex, where bisect put it
                for (const BisectionTet& child : {a, b}) {
                    if (refinable(child) && hangs(child)) {
                        stack.push_back(child);
                    } else if (first) {
                        leaves[t] = child;
                        unmeasured[t] = 1;
                        first = false;
                    } else {
                        leaves.push_back(child);
                        unmeasured.push_back(1);
                    }
                }
            }
        }
        check_size(leaves.size());
        stage(0.5 + 0.1 * std::min(1.0, (round + 1) / 8.0));
    }
    std::vector<uint8_t>().swap(is_vertex);
    std::vector<uint8_t>().swap(unmeasured);
    std::vector<uint8_t>().swap(split);

    // Cull on the interpolated values.
    std::vector<uint8_t> kept(leaves.size(), 0);
    parallel_for(static_cast<int64_t>(leaves.size()), threads, 4096, [&](int64_t t0, int64_t t1) {
        for (int64_t t = t0; t < t1; ++t) kept[t] = hierarchy.visible(leaves[t]) ? 1 : 0;
    });
    stage(0.62);

    // Kept leaves in Morton order of their centroids (the vertex sums), for
    // nearby memory along rays; vertices numbered by first use along them.
    std::vector<std::pair<uint64_t, int64_t>> order;
    order.reserve(leaves.size());
    for (size_t t = 0; t < leaves.size(); ++t) {
        if (!kept[t]) continue;
        uint64_t sum[3] = {0, 0, 0};
        for (int i = 0; i < 4; ++i)
            for (int c = 0; c < 3; ++c) sum[c] += static_cast<uint64_t>(leaves[t].v[i][c]);
        order.emplace_back(morton3(sum[0], sum[1], sum[2]), static_cast<int64_t>(t));
    }
    std::sort(order.begin(), order.end());
    std::vector<int32_t> vertex(static_cast<size_t>(nx * ny * nz), -1);
    std::vector<int64_t> vertex_node;
    std::vector<int64_t> tets(4 * order.size());
    for (size_t r = 0; r < order.size(); ++r) {
        const BisectionTet& t = leaves[order[r].second];
        int64_t ids[4];
        for (int i = 0; i < 4; ++i) {
            const int64_t n = hierarchy.node(t.v[i]);
            if (vertex[n] < 0) {
                vertex[n] = static_cast<int32_t>(vertex_node.size());
                vertex_node.push_back(n);
            }
            ids[i] = vertex[n];
        }
        // Positive orientation in the world: in index space times the map's sign.
        double p[4][3];
        for (int i = 0; i < 4; ++i)
            for (int c = 0; c < 3; ++c) p[i][c] = t.v[i][c];
        if (tet_det(p[0], p[1], p[2], p[3]) * det_m < 0) std::swap(ids[2], ids[3]);
        for (int i = 0; i < 4; ++i) tets[4 * r + i] = ids[i];
    }
    // Every grid node a kept tet holds, with the vertices and barycentric
    // weights of one such tet (the first in order: its owner, found first in
    // parallel), what the values are fitted to and measured on.
    NodeSamples samples;
    samples.vertex_node = &vertex_node;
    {
        // The other nodes: each owned by the first kept tet in order holding it (found in
        // parallel by an atomic minimum), counted per tet, then written in that order. A unit
        // cell's own tets hold only their vertices and are skipped.
        const int64_t kept_count = static_cast<int64_t>(order.size());
        std::vector<std::atomic<int32_t>> owner(static_cast<size_t>(nx * ny * nz));
        parallel_for(nx * ny * nz, threads, 1 << 16, [&](int64_t n0, int64_t n1) {
            for (int64_t n = n0; n < n1; ++n)
                owner[n].store(std::numeric_limits<int32_t>::max(), std::memory_order_relaxed);
        });
        auto others_in = [&](int64_t r, auto&& visit) {
            const BisectionTet& t = leaves[order[r].second];
            if (!refinable(t)) return;
            for_nodes_in(t, [&](int64_t i, int64_t j, int64_t k) {
                const int64_t n = hierarchy.node(i, j, k);
                if (vertex[n] < 0) visit(n, i, j, k);
                return true;
            });
        };
        parallel_for(kept_count, threads, 1024, [&](int64_t r0, int64_t r1) {
            for (int64_t r = r0; r < r1; ++r)
                others_in(r, [&](int64_t n, int64_t, int64_t, int64_t) {
                    std::atomic<int32_t>& o = owner[n];
                    int32_t seen = o.load(std::memory_order_relaxed);
                    while (r < seen &&
                           !o.compare_exchange_weak(seen, static_cast<int32_t>(r), std::memory_order_relaxed)) {
                    }
                });
        });
        std::vector<int64_t> first(static_cast<size_t>(kept_count + 1), 0);
        parallel_for(kept_count, threads, 1024, [&](int64_t r0, int64_t r1) {
            for (int64_t r = r0; r < r1; ++r)
                others_in(r, [&](int64_t n, int64_t, int64_t, int64_t) {
                    first[r + 1] += owner[n].load(std::memory_order_relaxed) == r;
                });
        });
        for (int64_t r = 0; r < kept_count; ++r) first[r + 1] += first[r];
        samples.node.resize(static_cast<size_t>(first[kept_count]));
        samples.vertex.resize(4 * samples.node.size());
        samples.weight.resize(4 * samples.node.size());
        parallel_for(kept_count, threads, 1024, [&](int64_t r0, int64_t r1) {
            for (int64_t r = r0; r < r1; ++r) {
                const BisectionTet& t = leaves[order[r].second];
                if (!refinable(t)) continue;
                const TetPlanes planes(t);
                int32_t ids[4];
                for (int f = 0; f < 4; ++f) ids[f] = vertex[hierarchy.node(t.v[f])];
                int64_t row = first[r];
                others_in(r, [&](int64_t n, int64_t i, int64_t j, int64_t k) {
                    if (owner[n].load(std::memory_order_relaxed) != r) return;
                    samples.node[row] = n;
                    for (int f = 0; f < 4; ++f) {
                        samples.vertex[4 * row + f] = ids[f];
                        samples.weight[4 * row + f] = planes.barycentric(f, i, j, k);
                    }
                    ++row;
                });
            }
        });
    }
    std::vector<BisectionTet>().swap(leaves);
    std::vector<int32_t>().swap(vertex);
    const int64_t nv = static_cast<int64_t>(vertex_node.size());
    stage(0.66);

    std::vector<double> points(static_cast<size_t>(3 * nv));
    parallel_for(nv, threads, 1 << 15, [&](int64_t v0, int64_t v1) {
        for (int64_t v = v0; v < v1; ++v) {
            const int64_t n = vertex_node[v];
            const double i = double(n / (ny * nz)), j = double((n / nz) % ny), k = double(n % nz);
            for (int r = 0; r < 3; ++r)
                points[3 * v + r] = m[4 * r] * i + m[4 * r + 1] * j + m[4 * r + 2] * k + m[4 * r + 3];
        }
    });
    // Vertex values: the grid's, then (fit) the least-squares fit to every
    // sampled node, held within the tolerance.
    std::map<std::string, std::vector<double>> fields;
    double worst = 0.0;
    for (size_t g = 0; g <= extra.size(); ++g) {
        const double* grid = g == 0 ? values : extra[g - 1].values;
        std::vector<double>& x = fields[g == 0 ? field : extra[g - 1].name];
        x.resize(static_cast<size_t>(nv));
        for (int64_t v = 0; v < nv; ++v) x[v] = grid[vertex_node[v]];
        const double tol = g == 0 ? tolerance.value : tolerance.extra[g - 1];
        const GridField* further = g == 0 ? nullptr : &extra[g - 1];
        auto counts = [&](double a, double b) { return error_shows(activity, further, a, b); };
        if (tolerance.fit) fit_values(samples, grid, x, tol, counts, threads);
        if (g == 0) worst = samples.worst_error(grid, x, threads);
        stage(0.66 + 0.08 * double(g + 1) / double(extra.size() + 1));
    }
    std::vector<int64_t>().swap(samples.node);
    std::vector<int32_t>().swap(samples.vertex);
    std::vector<double>().swap(samples.weight);
    std::map<std::string, UninitializedVector<double>> gradients;
    gradients[field] = grid_node_gradients(values, nx, ny, nz, m, vertex_node.data(), nv, threads);
    stage(0.75);

    GridConversion out;
    out.cells_total = (nx - 1) * (ny - 1) * (nz - 1);
    {
        std::atomic<int64_t> cells{0};
        parallel_for(nx - 1, threads, 1, [&](int64_t i0, int64_t i1) {
            int64_t local = 0;
            for (int64_t i = i0; i < i1; ++i)
                for (int64_t j = 0; j < ny - 1; ++j)
                    for (int64_t k = 0; k < nz - 1; ++k)
                        local += grid_cell_kept(values, nx, ny, nz, activity, extra, i, j, k);
            cells += local;
        });
        out.cells_kept = cells.load();
    }
    out.max_node_error = worst;

    MeshOptions options;
    options.threads = threads;
    options.poll = [&poll]() { return poll && poll(0.8); };
    const int64_t num_tets = static_cast<int64_t>(tets.size() / 4);
    out.mesh = std::make_unique<TetMesh>(std::move(points), tets.data(), num_tets, std::move(fields), options,
                                         std::move(gradients));
    stage(0.9);
    return out;
}

}  // namespace tetvol
