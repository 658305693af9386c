// SPDX-License-Identifier: GPL-3.0-or-later
#include "grid_bisection.h"

#include <algorithm>
#include <array>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <memory>
#include <mutex>

#include "../common/errors.h"
#include "../common/morton.h"
#include "../common/parallel.h"
#include "../common/union_find.h"
#include "grid_hierarchy.h"
#include "tet_topology.h"

namespace tetvol {

namespace {


// The directions of grid_hierarchy.h bound the box too, and a tet grown by a cell (its edges' cross
// products with the axes are among them).

// A tet of the hierarchy: its diamond's centre (doubled coordinates), class
// and scale (grid_hierarchy.h).
struct HTet {
    int32_t p[3];
    int16_t cls;
    int8_t m;
    int8_t inside = 0;  // known to lie in the box (its parent did)
};

// Its vertices (node coordinates).
struct Verts {
    int32_t v[4][3];
};

inline Verts verts_of(const HierarchyClass& c, const HTet& t) {
    Verts s;
    const int32_t h = int32_t(1) << t.m;
    for (int i = 0; i < 4; ++i)
        for (int a = 0; a < 3; ++a) s.v[i][a] = (t.p[a] + c.off[i][a] * h) >> 1;  // even: exact
    return s;
}

// Its vertices and their extent along each direction.
struct Shape : Verts {
    int32_t lo[kDirections], hi[kDirections];
};

inline void extents(const Verts& s, int32_t* lo, int32_t* hi) {
    for (int d = 0; d < kDirections; ++d) {
        int32_t l = std::numeric_limits<int32_t>::max(), h = std::numeric_limits<int32_t>::min();
        for (int i = 0; i < 4; ++i) {
            const int32_t u = kDirection[d][0] * s.v[i][0] + kDirection[d][1] * s.v[i][1] + kDirection[d][2] * s.v[i][2];
            l = std::min(l, u);
            h = std::max(h, u);
        }
        lo[d] = l;
        hi[d] = h;
    }
}

inline Shape shape_of(const HierarchyClass& c, const HTet& t, const Verts& v) {
    Shape s;
    static_cast<Verts&>(s) = v;
    const int32_t h = int32_t(1) << t.m;
    for (int d = 0; d < kDirections; ++d) {
        const int32_t up = kDirection[d][0] * t.p[0] + kDirection[d][1] * t.p[1] + kDirection[d][2] * t.p[2];
        s.lo[d] = (up + h * c.ext_lo[d]) >> 1;
        s.hi[d] = (up + h * c.ext_hi[d]) >> 1;
    }
    return s;
}

// Set bits of a byte.
constexpr int8_t popcount8(uint32_t b) {
    return static_cast<int8_t>((b & 1) + ((b >> 1) & 1) + ((b >> 2) & 1) + ((b >> 3) & 1) + ((b >> 4) & 1) +
                               ((b >> 5) & 1) + ((b >> 6) & 1) + ((b >> 7) & 1));
}
struct PopcountTable {
    int8_t count[256];
    constexpr PopcountTable() : count() {
        for (int b = 0; b < 256; ++b) count[b] = popcount8(static_cast<uint32_t>(b));
    }
};
constexpr PopcountTable kPopcount;
inline int popcount(uint8_t b) { return kPopcount.count[b]; }

inline HTet child_of(const HierarchyClass& c, const HTet& t, int i) {
    HTet k;
    const int32_t half = (int32_t(1) << t.m) / 2;
    for (int a = 0; a < 3; ++a) k.p[a] = t.p[a] + c.child_delta[i][a] * half;
    k.cls = c.child_class[i];
    k.m = static_cast<int8_t>(t.m + c.child_dm[i]);
    k.inside = t.inside;  // a child lies in its parent
    return k;
}

inline HTet twin_of(const HierarchyClass& c, const HTet& t, int f) {
    HTet k;
    const int32_t h = int32_t(1) << t.m;
    for (int a = 0; a < 3; ++a) k.p[a] = t.p[a] + c.twin_delta[f][a] * h;
    k.cls = c.twin_class[f];
    k.m = t.m;
    return k;
}

// Whether a node's error between values u and v counts, for the main field
// (further null) or a further one: the measure in grid_bisection.h.
bool error_shows(const GridActivity& activity, const GridField* further, double u, double v) {
    if (!activity.cull_by_value) return true;
    const double lo = std::min(u, v), hi = std::max(u, v);
    if (!further) return value_range_visible(lo, hi, activity);
    return further->support_lo.empty() || field_range_glows(lo, hi, *further);
}

void check_size(int64_t tets) {
    if (tets > kMaxTets)
        fail(ErrorKind::InvalidArgument, "the adaptive conversion would make more than ", kMaxTets,
             " tets; raise the tolerance, or crop or resample the grid");
}

// The grid, its measure and the hierarchy's state: which diamonds are split.
class Refinement {
public:
    Refinement(const double* values, int64_t nx, int64_t ny, int64_t nz, int levels, const GridTolerance& tolerance,
               const GridActivity& activity, const std::vector<GridField>& extra, int threads)
        : m_values(values), m_n{nx, ny, nz}, m_last{int32_t(nx - 1), int32_t(ny - 1), int32_t(nz - 1)}, m_levels(levels),
          m_tolerance(tolerance), m_activity(activity), m_extra(extra), m_tables(hierarchy_tables()),
          m_split(static_cast<size_t>(nx * ny * nz)), m_done(static_cast<size_t>(nx * ny * nz)) {
        parallel_for(nx * ny * nz, threads, 1 << 16, [&](int64_t n0, int64_t n1) {
            for (int64_t n = n0; n < n1; ++n) {
                m_split[n].store(0, std::memory_order_relaxed);
                m_done[n].store(0, std::memory_order_relaxed);
            }
        });
        for (int d = 0; d < kDirections; ++d) {
            int32_t lo = 0, hi = 0;
            for (int a = 0; a < 3; ++a) {
                const int32_t e = kDirection[d][a] * m_last[a];
                lo += std::min(e, 0);
                hi += std::max(e, 0);
            }
            m_box_lo[d] = lo;
            m_box_hi[d] = hi;
        }
        build_lists();
        m_vstep.resize(m_tables.classes.size());
        for (size_t q = 0; q < m_tables.classes.size(); ++q)
            for (int i = 0; i < 4; ++i)
                m_vstep[q][i] = (m_tables.classes[q].off[i][0] * ny + m_tables.classes[q].off[i][1]) * nz +
                                m_tables.classes[q].off[i][2];
    }

    const HierarchyTables& tables() const { return m_tables; }
    // The largest error the measure counted in a tet it left whole (the main field's; an upper bound
    // of the mesh's linear tets', since some of those tets were bisected after all).
    double accepted_error() const { return m_worst; }
    const std::atomic<uint8_t>* split_flags() const { return m_split.data(); }
    int levels() const { return m_levels; }
    int64_t node(int64_t i, int64_t j, int64_t k) const { return (i * m_n[1] + j) * m_n[2] + k; }
    int64_t node(const int32_t* v) const { return node(v[0], v[1], v[2]); }
    bool in_box(const int32_t* v) const {
        return v[0] >= 0 && v[1] >= 0 && v[2] >= 0 && v[0] <= m_last[0] && v[1] <= m_last[1] && v[2] <= m_last[2];
    }
    // No volume in common with the grid's box (separated along one of the nine directions).
    bool outside(const Verts& v) const {
        // The box's own planes first (most tets outside are so), then the other directions.
        for (int a = 0; a < 3; ++a) {
            const int32_t lo = std::min({v.v[0][a], v.v[1][a], v.v[2][a], v.v[3][a]});
            const int32_t hi = std::max({v.v[0][a], v.v[1][a], v.v[2][a], v.v[3][a]});
            if (hi <= 0 || lo >= m_last[a]) return true;
        }
        int32_t lo[kDirections], hi[kDirections];
        extents(v, lo, hi);
        for (int d = 0; d < kDirections; ++d)
            if (hi[d] <= m_box_lo[d] || lo[d] >= m_box_hi[d]) return true;
        return false;
    }
    bool inside(const Verts& v) const {
        for (int i = 0; i < 4; ++i)
            if (!in_box(v.v[i])) return false;
        return true;
    }
    // Whether the diamond centred at node v (node coordinates) is split; centres outside the box are
    // (their tets all cross it or lie outside: a crossing tet is always bisected).
    bool split_node(const int32_t* v) const {
        return !in_box(v) || m_split[node(v)].load(std::memory_order_relaxed) != 0;
    }
    bool split_at(int64_t n) const { return m_split[n].load(std::memory_order_relaxed) != 0; }
    // The diamond centred at grid node n (in doubled coordinates, its level set), and its key.
    HTet diamond_at(int64_t n, int& key) const {
        HTet t;
        t.p[0] = static_cast<int32_t>(2 * (n / (m_n[1] * m_n[2])));
        t.p[1] = static_cast<int32_t>(2 * ((n / m_n[2]) % m_n[1]));
        t.p[2] = static_cast<int32_t>(2 * (n % m_n[2]));
        int m;
        key = diamond_key(t.p, m);
        t.m = static_cast<int8_t>(m);
        return t;
    }
    // Whether every point within reach * h of t's centre (in doubled coordinates) is in the box: then
    // so are t's vertices (reach 1) and its twins' and their children's (reach 2).
    bool deep(const HTet& t, int reach) const {
        const int32_t r = reach << t.m;
        for (int a = 0; a < 3; ++a)
            if (t.p[a] - r < 0 || t.p[a] + r > 2 * m_last[a]) return false;
        return true;
    }
    // Vertex i of t (node coordinates).
    static void vertex_of(const HierarchyClass& c, const HTet& t, int i, int32_t v[3]) {
        const int32_t h = int32_t(1) << t.m;
        for (int a = 0; a < 3; ++a) v[a] = (t.p[a] + c.off[i][a] * h) >> 1;
    }
    bool split_centre(const HTet& t) const {
        if (t.m == 0) return false;  // a cell: the finest level
        const int32_t v[3] = {t.p[0] / 2, t.p[1] / 2, t.p[2] / 2};
        return split_node(v);
    }
    // Whether t exists: a root, or its parent (whose centre is its newest vertex) is split.
    bool exists(const HierarchyClass& c, const HTet& t, const Verts& s) const {
        if (t.m == m_levels && c.type == 0) return true;
        return split_node(s.v[c.newest]);
    }

    // Top-down refinement from the roots to the least set of split diamonds in which every
    // existing tet is split, crosses the box's boundary, is finest, or meets the measure
    // (over_tolerance), closed under the diamonds' parents so that the leaves conform.
    void refine(int threads, const std::function<void(double)>& stage);

    // The measure of grid_bisection.h on a tet inside the box that can be bisected.
    // worst: raised to the largest error it counted where it returns false (the main field's).
    // s: t's vertices where the caller has them (have), else made here when needed.
    bool over_tolerance(const HierarchyClass& c, const HTet& t, int64_t centre, Verts& s, bool& have, double& worst) const;
    // The main field's range over the corners of the cell whose lowest corner is node n and of its
    // face neighbours in the grid.
    void widened_range(int64_t n, double& lo, double& hi) const;
    // Of a cell's own tets (the finest; `tets` bits by pos, its diamond's key `key`, its corners'
    // nodes `corners`), those over the measure: rendered by the cell's trilinear interpolant.
    // worst: raised to the largest error counted in a tet left linear (the main field's).
    uint8_t finest_over(const int64_t corners[8], int key, uint8_t tets, double& worst) const;
    // With cull_by_value: the interpolant of a linear tet (its vertices' range) or of a cell (its
    // corners' range) is visible.
    bool range_visible(const int64_t* nodes, int count) const {
        if (!m_activity.cull_by_value) return true;
        return nodes_seen(m_values, m_activity, m_extra, [&](const double* grid, double& lo, double& hi) {
            lo = INFINITY;
            hi = -INFINITY;
            for (int i = 0; i < count; ++i) {
                lo = std::min(lo, grid[nodes[i]]);
                hi = std::max(hi, grid[nodes[i]]);
            }
        });
    }

private:
    // The nodes a tet measures (measured_nodes) for the small scales, the same for every tet of a
    // class and scale up to a translation: offsets from the centre node, nearest the tet's centroid
    // first, their node index steps and their coordinates relative to vertex 0.
    static constexpr int kListed = 2;  // scales 1 .. kListed
    struct Listed {
        int64_t step;
        double x, y, z;
        int8_t at[3];
    };
    std::vector<Listed> m_listed;
    std::vector<std::array<int64_t, 4>> m_vstep;  // per class, its vertices' node steps from the centre, unit h / 2
    int32_t m_list_first[kListed + 1][336], m_list_count[kListed + 1][336];
    void build_lists();
    struct Local {
        std::vector<HTet> stack;
        std::vector<int64_t> fresh;  // nodes whose diamonds this worker split
        std::vector<int64_t> closing;
        double worst = 0.0;
    };
    // Processes t and, with dfs, everything below it; without, its children go to `next`.
    void process(const HTet& t, Local& local, std::vector<HTet>* next) const;
    void mark_split(int64_t n, Local& local) const;
    template <bool kMain>
    bool field_over(const double* grid, const GridField* further, double tolerance, const HierarchyClass& c,
                    const HTet& t, int64_t centre, Verts& s, bool& have, double& worst) const;

    const double* m_values;
    int64_t m_n[3];
    int32_t m_last[3];
    int m_levels;
    const GridTolerance& m_tolerance;
    const GridActivity& m_activity;
    const std::vector<GridField>& m_extra;
    const HierarchyTables& m_tables;
    int32_t m_box_lo[kDirections], m_box_hi[kDirections];
    mutable UninitializedVector<std::atomic<uint8_t>> m_split;
    // Per node, the tets of its diamond (bits by pos) processed and left whole: to bisect after
    // all if the diamond is split later (by a mate over the tolerance, or to close a finer one).
    mutable UninitializedVector<std::atomic<uint8_t>> m_done;
    double m_worst = 0.0;
};

// Every corner of every cell a tet has volume in: the nodes x of the tet grown by the open unit cube,
// u . x < max over the tet of u . x + |u|_1 along the nine directions both ways (among them the grown
// tet's faces), from the tet's extents.
template <class Visit>
inline bool for_measured_rows(const int32_t* lo, const int32_t* hi, Visit&& visit) {
    for (int64_t i = lo[0]; i <= hi[0]; ++i) {
        const int64_t j0 = std::max<int64_t>({lo[1], lo[3] - 1 - i, i - hi[4] - 1});
        const int64_t j1 = std::min<int64_t>({hi[1], hi[3] + 1 - i, i - lo[4] + 1});
        const int64_t kx0 = std::max<int64_t>({lo[2], lo[7] - 1 - i, i - hi[8] - 1});
        const int64_t kx1 = std::min<int64_t>({hi[2], hi[7] + 1 - i, i - lo[8] + 1});
        for (int64_t j = j0; j <= j1; ++j) {
            const int64_t k0 = std::max<int64_t>({kx0, lo[5] - 1 - j, j - hi[6] - 1});
            const int64_t k1 = std::min<int64_t>({kx1, hi[5] + 1 - j, j - lo[6] + 1});
            if (k0 <= k1 && !visit(i, j, k0, k1)) return false;
        }
    }
    return true;
}

// The nodes of the tet grown by the closed cube [-2, 2]^3 in the box, row by row: every corner of the
// cells it has volume in and of their face neighbours (visit(i, j, k0, k1) returns false to stop).
template <class Visit>
inline bool for_widened_rows(const int32_t* lo, const int32_t* hi, const int32_t* last, Visit&& visit) {
    for (int64_t i = std::max(lo[0] - 2, 0); i <= std::min(hi[0] + 2, last[0]); ++i) {
        const int64_t j0 = std::max<int64_t>({0, lo[1] - 2, lo[3] - 4 - i, i - hi[4] - 4});
        const int64_t j1 = std::min<int64_t>({last[1], hi[1] + 2, hi[3] + 4 - i, i - lo[4] + 4});
        const int64_t kx0 = std::max<int64_t>({0, lo[2] - 2, lo[7] - 4 - i, i - hi[8] - 4});
        const int64_t kx1 = std::min<int64_t>({last[2], hi[2] + 2, hi[7] + 4 - i, i - lo[8] + 4});
        for (int64_t j = j0; j <= j1; ++j) {
            const int64_t k0 = std::max<int64_t>({kx0, lo[5] - 4 - j, j - hi[6] - 4});
            const int64_t k1 = std::min<int64_t>({kx1, hi[5] + 4 - j, j - lo[6] + 4});
            if (k0 <= k1 && !visit(i, j, k0, k1)) return false;
        }
    }
    return true;
}

// Isosurfaces. The walk carries the field's value across every face (kernels/render_ray.h): a step
// starts where the last one ended and is moved linearly onto its own end value, so at a face
// between a linear tet and a trilinear one the jump between them (at most the linear tet's
// deviation D) is spread over the next step. A trilinear tet holding an isosurface, entered so,
// would place it off by the jump over the field's slope; a tet beside the linear one whose field
// comes within D of an isovalue could be pushed across it. So a tet may stay linear (D > 0) only
// where the grid's values at the corners of the cells it has volume in and of their face
// neighbours (the cells a step from it can enter), widened by D, hold no isovalue: then every tet
// an isosurface crosses is trilinear and is entered from trilinear tets or exact linear ones, and
// no carried jump reaches an isovalue.
inline bool iso_near(const std::vector<double>& isovalues, double lo, double hi, double deviation) {
    for (double iso : isovalues)
        if (iso >= lo - deviation && iso <= hi + deviation) return true;
    return false;
}

void Refinement::build_lists() {
    const int64_t sx = m_n[1] * m_n[2], sy = m_n[2];
    for (int m = 1; m <= kListed; ++m)
        for (size_t q = 0; q < m_tables.classes.size(); ++q) {
            const HierarchyClass& c = m_tables.classes[q];
            const int32_t centre = 64;  // node coordinates of a stand-in centre
            HTet t{{2 * centre, 2 * centre, 2 * centre}, static_cast<int16_t>(q), static_cast<int8_t>(m), 1};
            const Shape s = shape_of(c, t, verts_of(c, t));
            std::vector<std::pair<int64_t, std::array<int, 3>>> found;
            for_measured_rows(s.lo, s.hi, [&](int64_t i, int64_t j, int64_t k0, int64_t k1) {
                for (int64_t k = k0; k <= k1; ++k) {
                    const int64_t p[3] = {i, j, k};
                    int64_t d2 = 0;  // squared distance from the centroid, times 16
                    for (int a = 0; a < 3; ++a) {
                        const int64_t e = 4 * p[a] - (s.v[0][a] + s.v[1][a] + s.v[2][a] + s.v[3][a]);
                        d2 += e * e;
                    }
                    found.push_back({d2, {int(i - centre), int(j - centre), int(k - centre)}});
                }
                return true;
            });
            std::sort(found.begin(), found.end());
            m_list_first[m][q] = static_cast<int32_t>(m_listed.size());
            m_list_count[m][q] = static_cast<int32_t>(found.size());
            for (const auto& e : found) {
                Listed l;
                l.step = e.second[0] * sx + e.second[1] * sy + e.second[2];
                l.x = double(e.second[0] + centre - s.v[0][0]);
                l.y = double(e.second[1] + centre - s.v[0][1]);
                l.z = double(e.second[2] + centre - s.v[0][2]);
                for (int a = 0; a < 3; ++a) l.at[a] = static_cast<int8_t>(e.second[a]);
                m_listed.push_back(l);
            }
        }
}

// Split node n's diamond (the caller set m_split[n]) and every parent diamond it needs: the
// diamonds of its tets' parents (their newest vertices), for every tet not outside the box.
void Refinement::mark_split(int64_t n, Local& local) const {
    local.fresh.push_back(n);
    local.closing.assign(1, n);
    while (!local.closing.empty()) {
        const int64_t at = local.closing.back();
        local.closing.pop_back();
        int key;
        HTet t = diamond_at(at, key);
        const bool deep1 = deep(t, 1);
        for (int pos = 0; pos < m_tables.count[key]; ++pos) {
            t.cls = static_cast<int16_t>(m_tables.first[key] + pos);
            const HierarchyClass& c = m_tables.classes[t.cls];
            if (t.m == m_levels && c.type == 0) continue;  // a root
            int32_t pc[3];
            vertex_of(c, t, c.newest, pc);
            if (!deep1) {
                const Verts s = verts_of(c, t);
                if (!inside(s) && outside(s)) continue;
                if (!in_box(pc)) continue;
            }
            const int64_t pn = node(pc);
            uint8_t expected = 0;
            if (m_split[pn].load(std::memory_order_relaxed) == 0 &&
                m_split[pn].compare_exchange_strong(expected, 1, std::memory_order_relaxed)) {
                local.fresh.push_back(pn);
                local.closing.push_back(pn);
            }
        }
    }
}

void Refinement::process(const HTet& start, Local& local, std::vector<HTet>* next) const {
    auto& stack = local.stack;
    stack.assign(1, start);
    while (!stack.empty()) {
        HTet t = stack.back();
        stack.pop_back();
        const HierarchyClass& c = m_tables.classes[t.cls];
        // A tet in the box has its centre there too (a node of the box); one not yet known to be is
        // checked, and where it is, so are its descendants (child_of passes the flag on).
        bool in = t.inside != 0;
        Verts s;
        bool have_verts = false;
        if (!in) {
            s = verts_of(c, t);
            have_verts = true;
            in = inside(s);
            if (!in && outside(s)) continue;  // dropped
            if (in) t.inside = 1;
        }
        const int32_t centre[3] = {t.p[0] >> 1, t.p[1] >> 1, t.p[2] >> 1};
        bool split = !in && !in_box(centre);
        if (!split) {
            const int64_t n = node(centre);
            split = m_split[n].load(std::memory_order_relaxed) != 0;
            if (!split) {
                if (!in || over_tolerance(c, t, n, s, have_verts, local.worst)) {
                    uint8_t expected = 0;
                    if (m_split[n].compare_exchange_strong(expected, 1, std::memory_order_relaxed))
                        mark_split(n, local);
                    split = true;
                } else {
                    m_done[n].fetch_or(static_cast<uint8_t>(1u << c.pos), std::memory_order_relaxed);
                }
            }
        }
        if (!split) continue;
        for (int i = 0; i < 2; ++i) {
            const HTet k = child_of(c, t, i);
            if (k.m == 0) continue;  // a finest tet: a leaf (or outside), decided when the mesh is written
            if (next) next->push_back(k);
            else stack.push_back(k);
        }
    }
}

void Refinement::refine(int threads, const std::function<void(double)>& stage) {
    // The roots: the root diamond's six tets, centred on the cube of 2^L cells.
    std::vector<HTet> work;
    {
        HTet r;
        r.p[0] = r.p[1] = r.p[2] = int32_t(1) << m_levels;
        int m;
        const int key = diamond_key(r.p, m);
        r.m = static_cast<int8_t>(m);
        for (int pos = 0; pos < m_tables.count[key]; ++pos) {
            r.cls = static_cast<int16_t>(m_tables.first[key] + pos);
            work.push_back(r);
        }
    }
    std::mutex mutex;
    std::vector<int64_t> fresh;
    // Runs the work (tets to process): level by level while there are few, then each as a
    // depth-first descent, in batches between polls; returns the diamonds split.
    auto run = [&](std::vector<HTet> items, double from, double to) {
        std::vector<int64_t> split_now;
        auto merge = [&](Local& local) {
            std::lock_guard<std::mutex> lock(mutex);
            split_now.insert(split_now.end(), local.fresh.begin(), local.fresh.end());
            local.fresh.clear();
            m_worst = std::max(m_worst, local.worst);
        };
        // Wide enough that each of the batches below balances across the threads.
        const size_t wide = static_cast<size_t>(1024 * std::max(1, threads));
        while (!items.empty() && items.size() < wide) {
            std::vector<HTet> next;
            const int64_t count = static_cast<int64_t>(items.size());
            parallel_for(count, threads, 1, [&](int64_t i0, int64_t i1) {
                Local local;
                std::vector<HTet> out;
                for (int64_t i = i0; i < i1; ++i) process(items[i], local, &out);
                merge(local);
                std::lock_guard<std::mutex> lock(mutex);
                next.insert(next.end(), out.begin(), out.end());
            });
            // (In whatever order the threads left them: the split diamonds do not depend on it.)
            items.swap(next);
        }
        const int64_t count = static_cast<int64_t>(items.size());
        const int64_t batches = 8, per = (count + batches - 1) / batches;
        for (int64_t b = 0; b * per < count; ++b) {
            const int64_t b0 = b * per, b1 = std::min(count, b0 + per);
            parallel_for(b1 - b0, threads, 1, [&](int64_t i0, int64_t i1) {
                Local local;
                for (int64_t i = b0 + i0; i < b0 + i1; ++i) process(items[i], local, nullptr);
                merge(local);
            });
            stage(from + (to - from) * double(b1) / double(count));
        }
        return split_now;
    };
    fresh = run(std::move(work), 0.0, 0.4);
    // Diamonds split after some of their tets were left whole: those tets' children.
    for (int round = 0; !fresh.empty(); ++round) {
        if (round > 64 * m_levels) fail(ErrorKind::Internal, "grid bisection: the refinement does not close");
        std::vector<HTet> items;
        const int64_t count = static_cast<int64_t>(fresh.size());
        parallel_for(count, threads, 1 << 12, [&](int64_t i0, int64_t i1) {
            std::vector<HTet> out;
            for (int64_t i = i0; i < i1; ++i) {
                const int64_t n = fresh[i];
                const uint8_t bits = m_done[n].exchange(0, std::memory_order_relaxed);
                if (!bits) continue;
                int key;
                HTet t = diamond_at(n, key);
                for (int pos = 0; pos < m_tables.count[key]; ++pos)
                    if (bits & (1u << pos)) {
                        t.cls = static_cast<int16_t>(m_tables.first[key] + pos);
                        const HierarchyClass& c = m_tables.classes[t.cls];
                        for (int i = 0; i < 2; ++i) {
                            const HTet k = child_of(c, t, i);
                            if (k.m > 0) out.push_back(k);
                        }
                    }
            }
            std::lock_guard<std::mutex> lock(mutex);
            items.insert(items.end(), out.begin(), out.end());
        });
        const double at = 0.4 + 0.1 * (1.0 - std::pow(0.5, round + 1));
        fresh = run(std::move(items), at, at);
    }
    UninitializedVector<std::atomic<uint8_t>>().swap(m_done);
}

template <bool kMain>
bool Refinement::field_over(const double* grid, const GridField* further, double tolerance, const HierarchyClass& c,
                            const HTet& t, int64_t centre, Verts& s, bool& have, double& worst) const {
    double f[4];
    {
        const int64_t half = int64_t(1) << (t.m - 1);
        const std::array<int64_t, 4>& step = m_vstep[t.cls];
        for (int i = 0; i < 4; ++i) f[i] = grid[centre + step[i] * half];
    }
    auto need_verts = [&]() {
        if (!have) s = verts_of(c, t);
        have = true;
    };
    const double scale = 1.0 / (0.5 * double(int64_t(1) << t.m));
    const double df[3] = {f[1] - f[0], f[2] - f[0], f[3] - f[0]};
    double g[3];
    for (int r = 0; r < 3; ++r)
        g[r] = (c.inverse[r][0] * df[0] + c.inverse[r][1] * df[1] + c.inverse[r][2] * df[2]) * scale;
    auto value_at = [&](int64_t i, int64_t j, int64_t k) {  // (after need_verts)
        const int32_t* o = s.v[0];
        return f[0] + g[0] * double(i - o[0]) + g[1] * double(j - o[1]) + g[2] * double(k - o[2]);
    };
    // Isosurfaces: a tet whose range widened by its deviation holds an isovalue renders its cells'
    // interpolant (no linear face beside it may jump across the value); so the deviation may not
    // pass the range's distance to the nearest isovalue (nor be nonzero where one is inside).
    double iso_limit = INFINITY, iso_zero = INFINITY;
    if (kMain && !m_activity.isovalues.empty()) {
        const double lo = std::min({f[0], f[1], f[2], f[3]}), hi = std::max({f[0], f[1], f[2], f[3]});
        double distance = INFINITY;
        for (double iso : m_activity.isovalues) distance = std::min(distance, iso < lo ? lo - iso : (iso > hi ? iso - hi : 0.0));
        iso_zero = 1e-12 * std::max(std::abs(lo), std::abs(hi));
        iso_limit = std::max(distance, iso_zero);
    }
    const double limit = std::min(tolerance, iso_limit), near_limit = limit * (1.0 - 1e-9);
    double deviation = 0.0;  // the largest error at any node measured
    // Nodes whose error is over the tolerance but invisible there: their cells decide (below).
    int64_t suspects[8];
    int suspect_count = 0;
    bool suspects_overflow = false;
    auto slow = [&](int64_t i, int64_t j, int64_t k, double v, double u) {
        const double a = std::abs(v - u);
        if (a > iso_limit) return true;
        if (a > tolerance) {
            if (error_shows(m_activity, further, u, v)) return true;
            if (suspect_count < 8) suspects[suspect_count++] = node(i, j, k);
            else suspects_overflow = true;
        }
        return false;
    };
    // The refinement edge's midpoint first: where a tet too coarse is most often off.
    if (t.m > kListed) {  // (the lists start there)
        const int32_t mid[3] = {t.p[0] >> 1, t.p[1] >> 1, t.p[2] >> 1};
        const double v = grid[node(mid)], u = 0.5 * (f[0] + f[c.tag]);
        if (std::abs(v - u) > limit && slow(mid[0], mid[1], mid[2], v, u)) return true;
    }
    // Every corner of every cell the tet has volume in (for_measured_rows).
    const int32_t mid[3] = {t.p[0] >> 1, t.p[1] >> 1, t.p[2] >> 1};
    if (t.m <= kListed) {
        const int64_t base = centre;
        const Listed* list = m_listed.data() + m_list_first[t.m][t.cls];
        const int32_t count = m_list_count[t.m][t.cls];
        for (int32_t e = 0; e < count; ++e) {
            const Listed& l = list[e];
            const double v = grid[base + l.step], u = f[0] + g[0] * l.x + g[1] * l.y + g[2] * l.z;
            const double a = std::abs(v - u);
            deviation = std::max(deviation, a);
            if (a <= limit) worst = std::max(worst, a);
            else if (slow(mid[0] + l.at[0], mid[1] + l.at[1], mid[2] + l.at[2], v, u)) return true;
        }
    } else {
        const int64_t sx = m_n[1] * m_n[2], sy = m_n[2];
        need_verts();
        const Shape shape = shape_of(c, t, s);
        const bool within = for_measured_rows(shape.lo, shape.hi, [&](int64_t i, int64_t j, int64_t k0, int64_t k1) {
            const double* row = grid + i * sx + j * sy;
            double u = value_at(i, j, k0);
            for (int64_t k = k0; k <= k1; ++k, u += g[2]) {
                const double v = row[k], a = std::abs(v - u);
                deviation = std::max(deviation, a);
                // (u is summed along the row: nodes near the limit are decided on the exact value.)
                if (a <= near_limit) worst = std::max(worst, a);
                else if (slow(i, j, k, v, value_at(i, j, k))) return false;
            }
            return true;
        });
        if (!within) return true;
    }
    if (suspects_overflow) return true;
    if (kMain && !m_activity.isovalues.empty() && deviation > iso_zero) {
        need_verts();
        const Shape grown = shape_of(c, t, s);
        const int64_t sx = m_n[1] * m_n[2], sy = m_n[2];
        double vlo = INFINITY, vhi = -INFINITY;
        const bool clear = for_widened_rows(grown.lo, grown.hi, m_last, [&](int64_t i, int64_t j, int64_t k0, int64_t k1) {
            const double* row = grid + i * sx + j * sy;
            for (int64_t k = k0; k <= k1; ++k) {
                vlo = std::min(vlo, row[k]);
                vhi = std::max(vhi, row[k]);
            }
            return !iso_near(m_activity.isovalues, vlo, vhi, deviation);
        });
        if (!clear) return true;
    }
    if (suspect_count == 0) return false;
    need_verts();
    const Shape shape = shape_of(c, t, s);
    const int32_t* lo = shape.lo;
    const int32_t* hi = shape.hi;  // many invisible errors over the tolerance: bisect rather than check each
    // A node over the tolerance where its own error is invisible: each cell around it that the tet
    // has volume in counts when the range of its corners' errors (grid and interpolant values) is
    // visible, since inside the cell the error is a blend of its corners' and lies in that range.
    for (int q = 0; q < suspect_count; ++q) {
        const int64_t n = suspects[q];
        const int64_t ni = n / (m_n[1] * m_n[2]), nj = (n / m_n[2]) % m_n[1], nk = n % m_n[2];
        for (int corner = 0; corner < 8; ++corner) {
            const int64_t a[3] = {ni - (corner >> 2), nj - ((corner >> 1) & 1), nk - (corner & 1)};
            bool touched = true;
            for (int x = 0; x < 3 && touched; ++x) touched = a[x] >= 0 && a[x] < m_last[x];
            for (int d = 0; d < kDirections && touched; ++d) {
                const int64_t w = kDirection[d][0] * (2 * a[0] + 1) + kDirection[d][1] * (2 * a[1] + 1) +
                                  kDirection[d][2] * (2 * a[2] + 1);
                const int64_t norm = d < 3 ? 1 : 2;
                touched = w < 2 * int64_t(hi[d]) + norm && w > 2 * int64_t(lo[d]) - norm;
            }
            if (!touched) continue;
            double vlo = INFINITY, vhi = -INFINITY;
            for (int q8 = 0; q8 < 8; ++q8) {
                const int64_t ci = a[0] + (q8 >> 2), cj = a[1] + ((q8 >> 1) & 1), ck = a[2] + (q8 & 1);
                const double v = grid[node(ci, cj, ck)], u = value_at(ci, cj, ck);
                vlo = std::min({vlo, v, u});
                vhi = std::max({vhi, v, u});
            }
            if (error_shows(m_activity, further, vlo, vhi)) return true;
        }
    }
    return false;
}

bool Refinement::over_tolerance(const HierarchyClass& c, const HTet& t, int64_t centre, Verts& s, bool& have,
                                double& worst) const {
    double main = 0.0, ignored = 0.0;
    if (field_over<true>(m_values, nullptr, m_tolerance.value, c, t, centre, s, have, main)) return true;
    for (size_t g = 0; g < m_extra.size(); ++g)
        if (field_over<false>(m_extra[g].values, &m_extra[g], m_tolerance.extra[g], c, t, centre, s, have, ignored))
            return true;
    worst = std::max(worst, main);
    return false;
}

void Refinement::widened_range(int64_t n, double& lo, double& hi) const {
    const int64_t sx = m_n[1] * m_n[2], sy = m_n[2], stride[3] = {sx, sy, 1};
    const int64_t at[3] = {n / sx, (n / sy) % m_n[1], n % sy};
    lo = INFINITY;
    hi = -INFINITY;
    auto take = [&](int64_t node) {
        lo = std::min(lo, m_values[node]);
        hi = std::max(hi, m_values[node]);
    };
    for (int q = 0; q < 8; ++q) take(n + (q >> 2) * sx + ((q >> 1) & 1) * sy + (q & 1));
    for (int a = 0; a < 3; ++a) {
        const int b = (a + 1) % 3, c = (a + 2) % 3;
        for (int side = 0; side < 2; ++side) {
            const int64_t layer = side == 0 ? at[a] - 1 : at[a] + 2;  // the neighbour's far face
            if (layer < 0 || layer > m_last[a]) continue;
            for (int q = 0; q < 4; ++q)
                take(n + (layer - at[a]) * stride[a] + (q >> 1) * stride[b] + (q & 1) * stride[c]);
        }
    }
}

uint8_t Refinement::finest_over(const int64_t corners[8], int key, uint8_t tets, double& worst_linear) const {
    uint8_t over = 0;
    double wide_lo = INFINITY, wide_hi = -INFINITY;  // the main field's range around the cell, once asked
    double main_worst[8] = {0, 0, 0, 0, 0, 0, 0, 0};
    for (size_t g = 0; g <= m_extra.size() && over != tets; ++g) {
        const double* grid = g == 0 ? m_values : m_extra[g - 1].values;
        const GridField* further = g == 0 ? nullptr : &m_extra[g - 1];
        const double tolerance = g == 0 ? m_tolerance.value : m_tolerance.extra[g - 1];
        double f[8];
        for (int q = 0; q < 8; ++q) f[q] = grid[corners[q]];
        // The cell's coefficients of xy, yz, xz, xyz (corner q = 4 x + 2 y + z).
        const double d[4] = {f[6] - f[4] - f[2] + f[0], f[3] - f[2] - f[1] + f[0], f[5] - f[4] - f[1] + f[0],
                             f[7] - f[6] - f[5] - f[3] + f[4] + f[2] + f[1] - f[0]};
        for (uint8_t bits = tets & static_cast<uint8_t>(~over); bits; bits &= static_cast<uint8_t>(bits - 1)) {
            const int pos = __builtin_ctz(bits);
            const HierarchyClass& c = m_tables.classes[m_tables.first[key] + pos];
            // Each corner's departure from the tet's interpolant (zero at its vertices).
            // The departure is zero at the tet's own vertices: the other four corners.
            double r[4], worst = 0.0;
            for (int o = 0; o < 4; ++o) {
                const double* row = c.residual[c.other[o]];
                r[o] = d[0] * row[0] + d[1] * row[1] + d[2] * row[2] + d[3] * row[3];
                worst = std::max(worst, std::abs(r[o]));
            }
            bool trilinear = false;
            if (worst > tolerance) {
                // Where it shows: the range of the corners' values and the tet's (value - departure).
                double vlo = INFINITY, vhi = -INFINITY;
                for (int q = 0; q < 8; ++q) {
                    vlo = std::min(vlo, f[q]);
                    vhi = std::max(vhi, f[q]);
                }
                for (int o = 0; o < 4; ++o) {
                    vlo = std::min(vlo, f[c.other[o]] - r[o]);
                    vhi = std::max(vhi, f[c.other[o]] - r[o]);
                }
                trilinear = error_shows(m_activity, further, vlo, vhi);
            }
            if (!trilinear && g == 0 && !m_activity.isovalues.empty()) {
                double lo = INFINITY, hi = -INFINITY;
                for (int i = 0; i < 4; ++i) {
                    lo = std::min(lo, f[c.corner[i]]);
                    hi = std::max(hi, f[c.corner[i]]);
                }
                if (worst > 1e-12 * std::max(std::abs(lo), std::abs(hi))) {
                    // (iso_near) The corners of this cell and of its face neighbours.
                    if (!(wide_lo <= wide_hi)) widened_range(corners[0], wide_lo, wide_hi);
                    trilinear = iso_near(m_activity.isovalues, wide_lo, wide_hi, worst);
                }
            }
            if (trilinear) over |= static_cast<uint8_t>(1u << pos);
            else if (g == 0 && worst <= tolerance) main_worst[pos] = worst;
        }
    }
    for (int pos = 0; pos < 8; ++pos)
        if (((tets & ~over) >> pos) & 1) worst_linear = std::max(worst_linear, main_worst[pos]);
    return over;
}

constexpr int64_t kBrick = 8;  // node positions per brick side

// The grid's node positions in bricks of 8^3, bricks in Morton order and positions within a brick
// in Morton order: the order the leaves are numbered in (each diamond's at its centre: a node's,
// then the cell's whose lowest corner it is).
struct NodeBricks {
    int64_t n[3], b[3];
    std::vector<int64_t> order;  // brick ids in Morton order
    int local[kBrick * kBrick * kBrick][3];
    NodeBricks(int64_t nx, int64_t ny, int64_t nz) : n{nx, ny, nz} {
        for (int a = 0; a < 3; ++a) b[a] = (n[a] + kBrick - 1) / kBrick;
        std::vector<std::pair<uint64_t, int64_t>> keyed(static_cast<size_t>(b[0] * b[1] * b[2]));
        for (int64_t id = 0; id < b[0] * b[1] * b[2]; ++id)
            keyed[id] = {morton3(id / (b[1] * b[2]), (id / b[2]) % b[1], id % b[2]), id};
        std::sort(keyed.begin(), keyed.end());
        for (const auto& k : keyed) order.push_back(k.second);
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
    template <class Body>
    void for_positions(int64_t position, Body&& body) const {
        const int64_t id = order[position];
        const int64_t i0 = (id / (b[1] * b[2])) * kBrick, j0 = ((id / b[2]) % b[1]) * kBrick, k0 = (id % b[2]) * kBrick;
        for (const auto& l : local) {
            const int64_t i = i0 + l[0], j = j0 + l[1], k = k0 + l[2];
            if (i < n[0] && j < n[1] && k < n[2]) body(i, j, k);
        }
    }
};

}  // namespace

GridConversion adaptive_grid_to_tets(const double* values, int64_t nx, int64_t ny, int64_t nz, const double* m,
                                     const GridTolerance& tolerance, const GridActivity& activity,
                                     const std::string& field, int threads, const std::function<bool(double)>& poll,
                                     const std::vector<GridField>& extra, int64_t max_bytes) {
    const auto start = std::chrono::steady_clock::now();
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
    stage(0.0);
    // The full split's count (the report's), which also bounds the mesh for the budget: the adaptive
    // mesh is at most the full split of the cells that split keeps (an estimate: it may keep a coarse
    // tet over cells the split drops).
    const int64_t cells_kept = activity.cull_by_value
                                   ? count_kept_cells(values, nx, ny, nz, activity, extra, threads)
                                   : (nx - 1) * (ny - 1) * (nz - 1);
    check_grid_budget(nx, ny, nz, cells_kept, 6 * cells_kept, max_bytes);
    const HierarchyTables& tables = hierarchy_tables();
    int levels = 0;  // the root cube has 2^levels cells per side
    while ((int64_t(1) << levels) < std::max({nx, ny, nz}) - 1) ++levels;
    Refinement hierarchy(values, nx, ny, nz, levels, tolerance, activity, extra, threads);
    hierarchy.refine(threads, [&](double f) {
        if (poll && poll(f)) fail(ErrorKind::Cancelled, "grid conversion cancelled");
    });
    stage(0.5);

    // The leaves, diamond by diamond in brick order: which of each diamond's tets are kept leaves
    // (bits by pos) and, for cells, which of those render the cell's trilinear interpolant.
    const int64_t nodes = nx * ny * nz, cx = nx - 1, cy = ny - 1, cz = nz - 1;
    const int64_t sx = ny * nz, sy = nz, csx = cy * cz, csy = cz;
    const NodeBricks bricks(nx, ny, nz);
    const int64_t nb = bricks.size();
    auto cell_index = [&](int64_t i, int64_t j, int64_t k) { return i * csx + j * csy + k; };
    // Node index steps: a tet of class c at scale m >= 1 centred on node n has vertex i at node
    // n + vertex_step[c][i] * 2^(m-1) and its twin across face f centred on n + twin_step[c][f] * 2^(m-1);
    // a cell's tet has vertex i at its lowest corner's node plus corner_step[corner[i]].
    const size_t nclasses = tables.classes.size();
    std::vector<std::array<int64_t, 4>> vertex_step(nclasses), twin_step(nclasses);
    for (size_t q = 0; q < nclasses; ++q) {
        const HierarchyClass& c = tables.classes[q];
        for (int i = 0; i < 4; ++i) vertex_step[q][i] = c.off[i][0] * sx + c.off[i][1] * sy + c.off[i][2];
        for (int f = 0; f < 4; ++f) twin_step[q][f] = c.twin_delta[f][0] * sx + c.twin_delta[f][1] * sy + c.twin_delta[f][2];
    }
    int64_t corner_step[8];
    for (int q = 0; q < 8; ++q) corner_step[q] = (q >> 2) * sx + ((q >> 1) & 1) * sy + (q & 1);
    // A cell tet's twin across face f: in this cell (axis -1) or the next one along axis, dir.
    struct CellTwin {
        int axis, dir;
        int64_t node_step, cell_step;
    };
    std::vector<std::array<CellTwin, 4>> cell_twin(nclasses);
    const int64_t cell_count[3] = {cx, cy, cz}, node_stride[3] = {sx, sy, 1}, cell_stride[3] = {csx, csy, 1};
    for (size_t q = 0; q < nclasses; ++q)
        for (int f = 0; f < 4; ++f) {
            CellTwin w{-1, 0, 0, 0};
            for (int a = 0; a < 3; ++a)
                if (tables.classes[q].twin_delta[f][a] != 0) {
                    w.axis = a;
                    w.dir = tables.classes[q].twin_delta[f][a] / 2;
                    w.node_step = w.dir * node_stride[a];
                    w.cell_step = w.dir * cell_stride[a];
                }
            cell_twin[q][f] = w;
        }
    // Per class and face, what the neighbours' pass reads: the twin's centre node step (unit h / 2)
    // or, for a cell's tet, the twin cell's index step and offset, the twin's place in its diamond,
    // and both faces' slots in the stored vertex order.
    struct Face {
        int64_t node_step, cell_step;
        int8_t axis, dir, pos, slot, twin_slot;
    };
    std::vector<std::array<Face, 4>> face_table(nclasses);
    {
        const int mi = det_m < 0 ? 1 : 0;
        for (size_t q = 0; q < nclasses; ++q)
            for (int f = 0; f < 4; ++f) {
                const HierarchyClass& c = tables.classes[q];
                const HierarchyClass& x = tables.classes[c.twin_class[f]];
                face_table[q][f] = Face{twin_step[q][f], cell_twin[q][f].cell_step, static_cast<int8_t>(cell_twin[q][f].axis),
                                        static_cast<int8_t>(cell_twin[q][f].dir), x.pos, c.slot[mi][f],
                                        x.slot[mi][c.twin_face[f]]};
            }
    }
    const std::atomic<uint8_t>* split_flags = hierarchy.split_flags();
    auto split_at = [&](int64_t n) { return split_flags[n].load(std::memory_order_relaxed) != 0; };
    UninitializedVector<uint8_t> node_leaves(static_cast<size_t>(nodes));
    UninitializedVector<uint8_t> cell_leaves(static_cast<size_t>(cx * cy * cz)), cell_trilinear(static_cast<size_t>(cx * cy * cz));
    UninitializedVector<std::atomic<uint8_t>> used(static_cast<size_t>(nodes));      // a kept leaf's vertex
    UninitializedVector<std::atomic<uint8_t>> corner(static_cast<size_t>(nodes));    // a trilinear cell's corner
    parallel_for(nodes, threads, 1 << 16, [&](int64_t n0, int64_t n1) {
        for (int64_t n = n0; n < n1; ++n) {
            used[n].store(0, std::memory_order_relaxed);
            corner[n].store(0, std::memory_order_relaxed);
        }
    });
    std::vector<int64_t> brick_leaves(static_cast<size_t>(nb + 1), 0), brick_cells(static_cast<size_t>(nb + 1), 0);
    // Node (i, j, k)'s diamond: its centre, key and scale; false where it has none (a corner of the
    // root cube). deep: every tet of it lies in the box.
    struct Diamond {
        HTet t;
        int key;
        int64_t half;  // 2^(m-1): a node step's unit
        bool deep, root;
    };
    auto node_diamond = [&](int64_t i, int64_t j, int64_t k, Diamond& d) {
        d.t.p[0] = static_cast<int32_t>(2 * i);
        d.t.p[1] = static_cast<int32_t>(2 * j);
        d.t.p[2] = static_cast<int32_t>(2 * k);
        if ((d.t.p[0] | d.t.p[1] | d.t.p[2]) == 0) return false;
        int mm;
        d.key = diamond_key(d.t.p, mm);
        if (mm > levels) return false;
        d.t.m = static_cast<int8_t>(mm);
        d.half = int64_t(1) << (mm - 1);
        d.deep = hierarchy.deep(d.t, 1);
        d.root = mm == levels && tables.classes[tables.first[d.key]].type == 0;
        return true;
    };
    std::mutex quality_mutex;
    std::vector<uint8_t> class_used(nclasses, 0);
    // A cell's tets that exist, by which of its corners (bit 4 x + 2 y + z) are split, per cell parity.
    std::array<std::array<uint8_t, 256>, 8> cell_exist;
    for (int parity = 0; parity < 8; ++parity) {
        const int key = 7 | parity << 3;
        for (unsigned mask = 0; mask < 256; ++mask) {
            uint8_t bits = 0;
            for (int pos = 0; pos < tables.count[key]; ++pos) {
                const HierarchyClass& c = tables.classes[tables.first[key] + pos];
                if ((mask >> c.corner[c.newest]) & 1) bits |= static_cast<uint8_t>(1u << pos);
            }
            cell_exist[parity][mask] = bits;
        }
    }
    const bool cull = activity.cull_by_value;
    double accepted = hierarchy.accepted_error();
    int64_t all_trilinear_tets = 0;
    parallel_for(nb, threads, 4, [&](int64_t b0, int64_t b1) {
        std::vector<uint8_t> seen(nclasses, 0);
        double finest_worst = 0.0;
        int64_t trilinear_tets = 0;
        for (int64_t b = b0; b < b1; ++b) {
            int64_t leaves = 0, trilinear_cells = 0;
            bricks.for_positions(b, [&](int64_t i, int64_t j, int64_t k) {
                const int64_t n = i * sx + j * sy + k;
                uint8_t bits = 0;
                Diamond d;
                if (!split_at(n) && node_diamond(i, j, k, d)) {
                    for (int pos = 0; pos < tables.count[d.key]; ++pos) {
                        d.t.cls = static_cast<int16_t>(tables.first[d.key] + pos);
                        const HierarchyClass& c = tables.classes[d.t.cls];
                        const std::array<int64_t, 4>& step = vertex_step[d.t.cls];
                        if (d.deep) {
                            if (!d.root && !split_at(n + step[c.newest] * d.half)) continue;  // does not exist
                        } else {
                            const Verts v = verts_of(c, d.t);
                            if (!hierarchy.inside(v) || !hierarchy.exists(c, d.t, v)) continue;
                        }
                        int64_t vn[4];
                        for (int q = 0; q < 4; ++q) vn[q] = n + step[q] * d.half;
                        if (cull && !hierarchy.range_visible(vn, 4)) continue;
                        bits |= static_cast<uint8_t>(1u << pos);
                        seen[d.t.cls] = 1;
                        for (int q = 0; q < 4; ++q) used[vn[q]].store(1, std::memory_order_relaxed);
                    }
                }
                node_leaves[n] = bits;
                leaves += popcount(bits);
                if (i >= cx || j >= cy || k >= cz) return;
                int64_t cn[8];
                for (int q = 0; q < 8; ++q) cn[q] = n + corner_step[q];
                // The cell's tets that exist: all (the roots) on a grid of one cell, else those whose
                // parent's centre (a corner) is split, read off its corners' flags.
                const int parity = int((i & 1) | (j & 1) << 1 | (k & 1) << 2);
                const int ckey = 7 | parity << 3;  // (diamond_key of the cell's centre)
                uint8_t exist = 0x3f;
                if (levels > 0) {
                    unsigned corners_split = 0;
                    for (int q = 0; q < 8; ++q) corners_split |= unsigned(split_at(cn[q])) << q;
                    exist = cell_exist[parity][corners_split];
                }
                uint8_t cbits = 0, tbits = 0;
                if (exist) {
                    const uint8_t over = hierarchy.finest_over(cn, ckey, exist, finest_worst);
                    const bool cell_visible = over && hierarchy.range_visible(cn, 8);
                    for (uint8_t e = exist; e; e &= static_cast<uint8_t>(e - 1)) {
                        const int pos = __builtin_ctz(e);
                        const int16_t cls = static_cast<int16_t>(tables.first[ckey] + pos);
                        const HierarchyClass& c = tables.classes[cls];
                        int64_t vn[4];
                        for (int q = 0; q < 4; ++q) vn[q] = cn[c.corner[q]];
                        const bool trilinear = (over >> pos) & 1;
                        if (cull && !(trilinear ? cell_visible : hierarchy.range_visible(vn, 4))) continue;
                        cbits |= static_cast<uint8_t>(1u << pos);
                        if (trilinear) tbits |= static_cast<uint8_t>(1u << pos);
                        seen[cls] = 1;
                        for (int q = 0; q < 4; ++q) used[vn[q]].store(1, std::memory_order_relaxed);
                    }
                }
                const int64_t c = cell_index(i, j, k);
                cell_leaves[c] = cbits;
                cell_trilinear[c] = tbits;
                leaves += popcount(cbits);
                trilinear_tets += popcount(tbits);
                if (tbits) {
                    ++trilinear_cells;
                    for (int q = 0; q < 8; ++q) corner[cn[q]].store(1, std::memory_order_relaxed);
                }
            });
            brick_leaves[b + 1] = leaves;
            brick_cells[b + 1] = trilinear_cells;
        }
        std::lock_guard<std::mutex> lock(quality_mutex);
        all_trilinear_tets += trilinear_tets;
        for (size_t q = 0; q < seen.size(); ++q) class_used[q] |= seen[q];
        accepted = std::max(accepted, finest_worst);
    });
    for (int64_t b = 0; b < nb; ++b) {
        brick_leaves[b + 1] += brick_leaves[b];
        brick_cells[b + 1] += brick_cells[b];
    }
    const int64_t num_tets = brick_leaves[nb], num_cells = brick_cells[nb];
    check_size(num_tets);
    stage(0.6);

    // Vertices: the kept leaves' and the trilinear cells' corners, in brick order, then numbered by
    // parity (GridCells).
    std::vector<int64_t> brick_vertices(static_cast<size_t>(nb + 1), 0);
    parallel_for(nb, threads, 4, [&](int64_t b0, int64_t b1) {
        for (int64_t b = b0; b < b1; ++b) {
            int64_t count = 0;
            bricks.for_positions(b, [&](int64_t i, int64_t j, int64_t k) {
                const int64_t n = i * sx + j * sy + k;
                count += (used[n].load(std::memory_order_relaxed) | corner[n].load(std::memory_order_relaxed)) != 0;
            });
            brick_vertices[b + 1] = count;
        }
    });
    for (int64_t b = 0; b < nb; ++b) brick_vertices[b + 1] += brick_vertices[b];
    const int64_t used_vertices = brick_vertices[nb];
    if (used_vertices > std::numeric_limits<int32_t>::max() / 8)
        fail(ErrorKind::InvalidArgument, "the grid uses more than 2^28 nodes");
    UninitializedVector<int64_t> vertex_node(static_cast<size_t>(used_vertices));
    UninitializedVector<int32_t> vertex(static_cast<size_t>(nodes));
    int64_t used_by_tets = 0;
    {
        std::atomic<int64_t> by_tets{0};
        parallel_for(nb, threads, 4, [&](int64_t b0, int64_t b1) {
            int64_t local = 0;
            for (int64_t b = b0; b < b1; ++b) {
                int64_t id = brick_vertices[b];
                bricks.for_positions(b, [&](int64_t i, int64_t j, int64_t k) {
                    const int64_t n = i * sx + j * sy + k;
                    const uint8_t u = used[n].load(std::memory_order_relaxed);
                    if (u | corner[n].load(std::memory_order_relaxed)) vertex_node[id++] = n;
                    local += u;
                });
            }
            by_tets += local;
        });
        used_by_tets = by_tets.load();
    }
    UninitializedVector<std::atomic<uint8_t>>().swap(used);
    UninitializedVector<std::atomic<uint8_t>>().swap(corner);
    number_by_parity(vertex_node, vertex, ny, nz, threads);
    const int64_t nv = static_cast<int64_t>(vertex_node.size());
    stage(0.65);

    // Each diamond's first leaf, so that any leaf's index follows from its centre and pos.
    UninitializedVector<int32_t> node_first(static_cast<size_t>(nodes));
    UninitializedVector<int32_t> cell_first(static_cast<size_t>(cx * cy * cz));
    parallel_for(nb, threads, 4, [&](int64_t b0, int64_t b1) {
        for (int64_t b = b0; b < b1; ++b) {
            int64_t r = brick_leaves[b];
            bricks.for_positions(b, [&](int64_t i, int64_t j, int64_t k) {
                const int64_t n = i * sx + j * sy + k;
                node_first[n] = static_cast<int32_t>(r);
                r += popcount(node_leaves[n]);
                if (i >= cx || j >= cy || k >= cz) return;
                const int64_t c = cell_index(i, j, k);
                cell_first[c] = static_cast<int32_t>(r);
                r += popcount(cell_leaves[c]);
            });
        }
    });

    // Tets (positively oriented in the world), their cells' records, and their neighbours: across
    // each face the tet of the same level (the twin), or the finest of the twin's descendants that
    // holds the face (then this tet writes the finer one's reference back too), or, where the
    // twin does not exist, nothing (the coarser tet beyond writes it).
    TetMeshParts parts;
    parts.tets.resize(static_cast<size_t>(4 * num_tets));
    parts.neighbors.resize(static_cast<size_t>(4 * num_tets));
    parallel_for(4 * num_tets, threads, 1 << 16, [&](int64_t f0, int64_t f1) {
        std::fill(parts.neighbors.data() + f0, parts.neighbors.data() + f1, kNoNeighbor);
    });
    GridCells& cells = parts.grid_cells;
    cells.tets_per_cell = 0;
    cells.num_cells = num_cells;
    cells.tet_cell.resize(static_cast<size_t>(num_tets));
    cells.cell_points.resize(static_cast<size_t>(8 * num_cells));
    const bool mirrored = det_m < 0;
    // A leaf's index (from its diamond's first and the kept tets before it) and whether it is kept.
    auto index_in = [&](uint8_t bits, int32_t first, int pos, int32_t& index) {
        index = first + popcount(static_cast<uint8_t>(bits & ((1u << pos) - 1)));
        return ((bits >> pos) & 1) != 0;
    };
    auto leaf_index = [&](const HierarchyClass& c, const HTet& t, int32_t& index) {
        if (t.m == 0) {
            const int64_t ci = cell_index(t.p[0] >> 1, t.p[1] >> 1, t.p[2] >> 1);
            return index_in(cell_leaves[ci], cell_first[ci], c.pos, index);
        }
        const int64_t n = hierarchy.node(t.p[0] >> 1, t.p[1] >> 1, t.p[2] >> 1);
        return index_in(node_leaves[n], node_first[n], c.pos, index);
    };
    // The slot of Maubach face f in the stored order (vertices 2 and 3 swapped where the class is
    // negatively oriented in the world).
    const int mirrored_index = mirrored ? 1 : 0;
    auto slot = [&](const HierarchyClass& c, int f) { return int(c.slot[mirrored_index][f]); };
    std::atomic<bool> nonconforming{false};
    // Tet r's neighbour across face f, anywhere: the twin and its descendants or ancestors walked in
    // coordinates, every vertex and centre checked against the box.
    auto general_face = [&](const HierarchyClass& c, const HTet& t, int f, int64_t r) {
        HTet x = twin_of(c, t, f);
        int xf = c.twin_face[f];
        bool finer = false;
        for (;;) {
            const HierarchyClass& xc = tables.classes[x.cls];
            const Verts xs = verts_of(xc, x);
            const bool in = hierarchy.inside(xs);
            if (in) {
                // In the box: a kept leaf, or split (finer beyond), or else not there for this tet.
                int32_t other;
                if (leaf_index(xc, x, other)) {
                    parts.neighbors[4 * r + slot(c, f)] = pack_face_ref(other, slot(xc, xf));
                    if (finer) parts.neighbors[4 * int64_t(other) + slot(xc, xf)] = pack_face_ref(int32_t(r), slot(c, f));
                    return;
                }
                if (!hierarchy.split_centre(x)) return;
            } else if (hierarchy.outside(xs) || !hierarchy.exists(xc, x, xs)) {
                return;
            }
            {  // split (a tet crossing the box's boundary always is)
                // The face is one child's (it cannot hold the refinement edge).
                if (xf != 0 && xf != xc.tag) {
                    nonconforming = true;
                    return;
                }
                const int child = xf == xc.tag ? 0 : 1;
                const int k = xc.tag;
                x = child_of(xc, x, child);
                xf = k;
                finer = true;
            }
        }
    };
    {
        // Raw arrays for the hot loop (the vectors' data behind references cost a load each use).
        const HierarchyClass* classes = tables.classes.data();
        const std::array<int64_t, 4>* vstep = vertex_step.data();
        const std::array<Face, 4>* faces = face_table.data();
        const uint8_t* nleaves = node_leaves.data();
        const int32_t* nfirst = node_first.data();
        const uint8_t* cleaves = cell_leaves.data();
        const uint8_t* ctri = cell_trilinear.data();
        const int32_t* cfirst = cell_first.data();
        const int32_t* vx = vertex.data();
        int32_t* tets_out = parts.tets.data();
        int32_t* across = parts.neighbors.data();
        int32_t* tet_cell = cells.tet_cell.data();
        int32_t* cell_points = cells.cell_points.data();
        const int16_t* key_first = tables.first;
        auto flag = [split_flags](int64_t n) { return split_flags[n].load(std::memory_order_relaxed) != 0; };
        parallel_for(nb, threads, 4, [&](int64_t b0, int64_t b1) {
            for (int64_t b = b0; b < b1; ++b) {
                int64_t r = brick_leaves[b];
                auto put = [&](const HierarchyClass& c, const int64_t vn[4], int32_t record) {
                    int32_t ids[4] = {vx[vn[0]], vx[vn[1]], vx[vn[2]], vx[vn[3]]};
                    if ((c.positive != 0) == mirrored) std::swap(ids[2], ids[3]);
                    int32_t* out = tets_out + 4 * r;
                    out[0] = ids[0];
                    out[1] = ids[1];
                    out[2] = ids[2];
                    out[3] = ids[3];
                    tet_cell[r] = record;
                };
                int64_t rec = brick_cells[b];
                bricks.for_positions(b, [&](int64_t i, int64_t j, int64_t k) {
                    const int64_t n = i * sx + j * sy + k;
                    const uint8_t bits = nleaves[n];
                    Diamond d;
                    if (bits && node_diamond(i, j, k, d)) {
                        // Twins and their children lie within 2h of the centre.
                        const bool deep2 = hierarchy.deep(d.t, 2);
                        const int64_t half = d.half;
                        for (uint8_t e = bits; e; e &= static_cast<uint8_t>(e - 1)) {
                            const int pos = __builtin_ctz(e);
                            const int cls = key_first[d.key] + pos;
                            d.t.cls = static_cast<int16_t>(cls);
                            const HierarchyClass& c = classes[cls];
                            const std::array<int64_t, 4>& step = vstep[cls];
                            const int64_t vn[4] = {n + step[0] * half, n + step[1] * half, n + step[2] * half,
                                                   n + step[3] * half};
                            put(c, vn, static_cast<int32_t>(num_cells));
                            for (int f = 0; f < 4; ++f) {
                                if (!deep2) {
                                    general_face(c, d.t, f, r);
                                    continue;
                                }
                                // The twin: a kept leaf (this tet writes its own side), or split (the
                                // finer tets beyond: this tet writes both sides), or else it does not
                                // exist (the coarser tet beyond writes both) or is dropped (boundary).
                                // A split centre has every tet of its diamond in the box existing.
                                const Face& face = faces[cls][f];
                                const int64_t xn = n + face.node_step * half;
                                int32_t other;
                                if (index_in(nleaves[xn], nfirst[xn], face.pos, other)) {
                                    across[4 * r + face.slot] = pack_face_ref(other, face.twin_slot);
                                    continue;
                                }
                                if (flag(xn)) {
                                    // Finer tets beyond: the twin's child holding the face, and on (all in the box).
                                    HTet x = twin_of(c, d.t, f);
                                    int xf = c.twin_face[f];
                                    for (;;) {
                                        const HierarchyClass& pc = classes[x.cls];
                                        if (xf != 0 && xf != pc.tag) {  // the face holds the refinement edge
                                            nonconforming = true;
                                            break;
                                        }
                                        const int child = xf == pc.tag ? 0 : 1;
                                        xf = pc.tag;
                                        x = child_of(pc, x, child);
                                        if (x.m > 0 && flag((x.p[0] >> 1) * sx + (x.p[1] >> 1) * sy + (x.p[2] >> 1))) continue;
                                        const HierarchyClass& kc = classes[x.cls];
                                        int32_t other;
                                        if (leaf_index(kc, x, other)) {
                                            across[4 * r + slot(c, f)] = pack_face_ref(other, slot(kc, xf));
                                            across[4 * int64_t(other) + slot(kc, xf)] = pack_face_ref(int32_t(r), slot(c, f));
                                        }
                                        break;
                                    }
                                    continue;
                                }
                            }
                            ++r;
                        }
                    }
                    if (i >= cx || j >= cy || k >= cz) return;
                    const int64_t ci = i * csx + j * csy + k;
                    const uint8_t cbits = cleaves[ci], tbits = ctri[ci];
                    if (!cbits) return;
                    const int32_t record = tbits ? static_cast<int32_t>(rec) : static_cast<int32_t>(num_cells);
                    if (tbits) {
                        for (int q = 0; q < 8; ++q) {
                            const int32_t id = vx[n + corner_step[q]];
                            cell_points[8 * rec + (id & 7)] = id;
                        }
                        ++rec;
                    }
                    // A cell's key: its coordinates' parities (odd set all three, bits 1 the parities).
                    const int ckey = 7 | int((i & 1) | (j & 1) << 1 | (k & 1) << 2) << 3;
                    const int64_t cell_at[3] = {i, j, k};
                    const bool rim = i == 0 || j == 0 || k == 0 || i == cx - 1 || j == cy - 1 || k == cz - 1;
                    for (uint8_t e = cbits; e; e &= static_cast<uint8_t>(e - 1)) {
                        const int pos = __builtin_ctz(e);
                        const int cls = key_first[ckey] + pos;
                        const HierarchyClass& c = classes[cls];
                        const int64_t vn[4] = {n + corner_step[c.corner[0]], n + corner_step[c.corner[1]],
                                               n + corner_step[c.corner[2]], n + corner_step[c.corner[3]]};
                        put(c, vn, ((tbits >> pos) & 1) ? record : static_cast<int32_t>(num_cells));
                        // The twin across each face is a cell's tet too: this cell's or the next one's.
                        for (int f = 0; f < 4; ++f) {
                            const Face& face = faces[cls][f];
                            if (rim && face.axis >= 0 &&
                                (cell_at[face.axis] + face.dir < 0 || cell_at[face.axis] + face.dir >= cell_count[face.axis]))
                                continue;  // the box's boundary
                            // A kept twin writes this side; else a coarser tet beyond writes both, or
                            // there is none (dropped): cells are never split.
                            const int64_t xci = ci + face.cell_step;
                            int32_t other;
                            if (index_in(cleaves[xci], cfirst[xci], face.pos, other))
                                across[4 * r + face.slot] = pack_face_ref(other, face.twin_slot);
                        }
                        ++r;
                    }
                });
            }
        });
    }
    if (nonconforming) fail(ErrorKind::Internal, "grid bisection: the leaves do not conform");
    UninitializedVector<uint8_t>().swap(node_leaves);
    UninitializedVector<uint8_t>().swap(cell_leaves);
    UninitializedVector<uint8_t>().swap(cell_trilinear);
    UninitializedVector<int32_t>().swap(node_first);
    UninitializedVector<int32_t>().swap(cell_first);
    UninitializedVector<int32_t>().swap(vertex);
    stage(0.8);

    // Points and field values (the grid's own: every vertex is a grid node).
    parts.points.resize(static_cast<size_t>(3 * nv));
    std::vector<double>& field_values = parts.fields[field];
    field_values.resize(static_cast<size_t>(nv));
    std::vector<std::vector<double>*> extra_values;
    for (const GridField& f : extra) {
        std::vector<double>& out_values = parts.fields[f.name];
        out_values.resize(static_cast<size_t>(nv));
        extra_values.push_back(&out_values);
    }
    parallel_for(nv, threads, 1 << 15, [&](int64_t v0, int64_t v1) {
        for (int64_t v = v0; v < v1; ++v) {
            const int64_t n = vertex_node[v];
            const double i = double(n / (ny * nz)), j = double((n / nz) % ny), k = double(n % nz);
            double* p = &parts.points[3 * v];
            for (int r = 0; r < 3; ++r) p[r] = m[4 * r] * i + m[4 * r + 1] * j + m[4 * r + 2] * k + m[4 * r + 3];
            field_values[v] = values[n];
            for (size_t g = 0; g < extra.size(); ++g) (*extra_values[g])[v] = extra[g].values[n];
        }
    });

    // The boundary: faces without a neighbour, in order (each chunk's found in one read, then joined).
    {
        const int64_t chunk = 1 << 16;
        const int64_t chunks = (num_tets + chunk - 1) / chunk;
        std::vector<std::vector<int32_t>> found(static_cast<size_t>(chunks));
        const int32_t* across = parts.neighbors.data();
        parallel_for(chunks, threads, 1, [&](int64_t c0, int64_t c1) {
            for (int64_t c = c0; c < c1; ++c) {
                std::vector<int32_t>& out = found[c];
                for (int64_t f = 4 * c * chunk; f < 4 * std::min(num_tets, (c + 1) * chunk); ++f)
                    if (across[f] == kNoNeighbor) out.push_back(static_cast<int32_t>(f));
            }
        });
        std::vector<int64_t> offset(static_cast<size_t>(chunks + 1), 0);
        for (int64_t c = 0; c < chunks; ++c) offset[c + 1] = offset[c] + static_cast<int64_t>(found[c].size());
        parts.boundary.resize(static_cast<size_t>(offset[chunks]));
        parallel_for(chunks, threads, 1, [&](int64_t c0, int64_t c1) {
            for (int64_t c = c0; c < c1; ++c) std::copy(found[c].begin(), found[c].end(), parts.boundary.begin() + offset[c]);
        });
    }

    // The report: what construction would have found.
    MeshReport& report = parts.report;
    report.num_points = nv;
    report.used_points = used_by_tets;
    report.num_tets = num_tets;
    report.boundary_faces = static_cast<int64_t>(parts.boundary.size());
    report.interior_faces = (4 * num_tets - report.boundary_faces) / 2;
    if (!activity.cull_by_value) {
        report.components = num_tets > 0 ? 1 : 0;  // every leaf kept: they tile the box
    } else {
        ConcurrentUnionFind uf(num_tets);
        parallel_for(num_tets, threads, 1 << 16, [&](int64_t t0, int64_t t1) { uf.init(t0, t1); });
        parallel_for(num_tets, threads, 1 << 14, [&](int64_t t0, int64_t t1) {
            for (int64_t t = t0; t < t1; ++t)
                for (int f = 0; f < 4; ++f) {
                    const int32_t ref = parts.neighbors[4 * t + f];
                    if (ref >= 0 && face_ref_tet(ref) > t) uf.unite(static_cast<int32_t>(t), face_ref_tet(ref));
                }
        });
        std::atomic<int64_t> components{0};
        parallel_for(num_tets, threads, 1 << 16, [&](int64_t t0, int64_t t1) {
            int64_t roots = 0;
            for (int64_t t = t0; t < t1; ++t) roots += uf.find(static_cast<int32_t>(t)) == t;
            components += roots;
        });
        report.components = components.load();
    }
    {
        // Each class's quality in the world (the same at every scale), for the classes used.
        report.min_quality = num_tets > 0 ? std::numeric_limits<double>::infinity() : 0.0;
        for (size_t q = 0; q < tables.classes.size(); ++q) {
            if (!class_used[q]) continue;
            const HierarchyClass& c = tables.classes[q];
            double off[4][3];
            for (int v = 0; v < 4; ++v)
                for (int r = 0; r < 3; ++r) off[v][r] = c.off[v][r];
            const double quality = grid_tet_quality(m, off);
            report.min_quality = std::min(report.min_quality, quality);
            if (quality < 1e-4) report.sliver_tets += 1;
        }
    }
    set_point_bounds(parts.points, nv, threads, report);

    // Shading gradients: the full grid's at the vertices, on first use.
    {
        auto grid = std::make_shared<UninitializedVector<double>>(static_cast<size_t>(nodes));
        parallel_for(nodes, threads, 1 << 18, [&](int64_t n0, int64_t n1) {
            std::copy(values + n0, values + n1, grid->data() + n0);
        });
        auto listed = std::make_shared<UninitializedVector<int64_t>>(std::move(vertex_node));
        std::array<double, 16> matrix;
        std::copy(m, m + 16, matrix.begin());
        LazyGradients& lazy = parts.lazy_gradients;
        lazy.field = field;
        lazy.bytes = nodes * sizeof(double) + nv * sizeof(int64_t);
        lazy.compute = [grid, listed, nx, ny, nz, matrix, nv](int threads_now) {
            return grid_node_gradients(grid->data(), nx, ny, nz, matrix.data(), listed->data(), nv, threads_now);
        };
    }

    GridConversion out;
    out.cells_total = cx * cy * cz;
    out.cells_kept = cells_kept;
    out.max_node_error = accepted;
    out.trilinear_tets = all_trilinear_tets;
    stage(0.9);
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    out.mesh = std::make_unique<TetMesh>(std::move(parts), seconds);
    return out;
}

}  // namespace tetvol
