// SPDX-License-Identifier: GPL-3.0-or-later
#include "tet_mesh.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <limits>
#include <mutex>
#include <numeric>

#include "../common/errors.h"
#include "../common/parallel.h"
#include "adjacency.h"
#include "tet_topology.h"

namespace tetvol {

namespace {

// Tets flatter than this (in 6*sqrt(2)*V / Lmax^3) count as zero-volume: far
// below anything float32 rendering can resolve, far above double rounding.
constexpr double kFlatQuality = 1e-12;
constexpr double kSliverQuality = 1e-4;

double max_edge_length_cubed(const double* p[4]) {
    double longest = 0.0;
    for (int i = 0; i < 4; ++i)
        for (int j = i + 1; j < 4; ++j) {
            const double dx = p[i][0] - p[j][0], dy = p[i][1] - p[j][1], dz = p[i][2] - p[j][2];
            longest = std::max(longest, dx * dx + dy * dy + dz * dz);
        }
    return longest * std::sqrt(longest);
}

// The ordered vertex triple that tet t induces on its face k.
inline void induced_face(const int32_t* tet, int face, int32_t out[3]) {
    for (int i = 0; i < 3; ++i) out[i] = tet[tet_face_vertex(face, i)];
}

// Two tets sharing a face are consistently oriented when they induce opposite
// orientations on it (one triple is an odd permutation of the other).
inline bool opposite_orientation(const int32_t a[3], const int32_t b[3]) {
    int shift = 0;
    while (shift < 3 && b[shift] != a[0]) ++shift;
    // b rotated so that it starts with a[0]: same orientation iff b[shift+1] == a[1].
    return b[(shift + 1) % 3] != a[1];
}

struct UnionFind {
    std::vector<int32_t> parent;
    explicit UnionFind(int64_t n) : parent(static_cast<size_t>(n)) { std::iota(parent.begin(), parent.end(), 0); }
    int32_t find(int32_t x) {
        while (parent[x] != x) {
            parent[x] = parent[parent[x]];
            x = parent[x];
        }
        return x;
    }
    void unite(int32_t a, int32_t b) {
        a = find(a);
        b = find(b);
        if (a != b) parent[std::max(a, b)] = std::min(a, b);
    }
};

}  // namespace

double tet_det(const double* p0, const double* p1, const double* p2, const double* p3) {
    const Vec3d a{p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]};
    const Vec3d b{p2[0] - p0[0], p2[1] - p0[1], p2[2] - p0[2]};
    const Vec3d c{p3[0] - p0[0], p3[1] - p0[1], p3[2] - p0[2]};
    return dot(a, cross(b, c));
}

TetMesh::TetMesh(std::vector<double> points, const int64_t* tets, int64_t num_tets,
                 std::map<std::string, std::vector<double>> fields, const MeshOptions& options,
                 std::map<std::string, std::vector<double>> gradients)
    : m_points(std::move(points)), m_fields(std::move(fields)), m_gradients(std::move(gradients)) {
    const auto start = std::chrono::steady_clock::now();
    resolve_thread_count(options.threads);  // rejects a bad request before any work
    if (m_points.size() % 3 != 0) fail(ErrorKind::InvalidArgument, "points: expected an (n, 3) array");
    if (num_points() > std::numeric_limits<int32_t>::max())
        fail(ErrorKind::InvalidArgument, "points: ", num_points(), " points exceed the limit of 2^31 - 1");
    if (num_tets > kMaxTets)
        fail(ErrorKind::InvalidArgument, "tets: ", num_tets, " tets exceed the limit of ", kMaxTets);
    validate_points();
    validate_fields();
    copy_and_validate_tets(tets, num_tets);
    m_report.num_points = num_points();
    merge_duplicate_points();
    orient_tets(options.threads);
    compute_adjacency(m_tets.data(), this->num_tets(), num_points(), options.threads, m_neighbors, m_boundary);
    remove_flat_boundary_tets(options.threads);
    orient_flat_tets();
    m_report.num_tets = this->num_tets();
    count_components();
    count_used_points();
    m_report.boundary_faces = static_cast<int64_t>(m_boundary.size());
    m_report.interior_faces = (4 * this->num_tets() - m_report.boundary_faces) / 2;
    m_construction_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

const std::vector<double>* TetMesh::given_gradients(const std::string& name) const {
    auto it = m_gradients.find(name);
    return it == m_gradients.end() ? nullptr : &it->second;
}

const std::vector<double>& TetMesh::field(const std::string& name) const {
    auto it = m_fields.find(name);
    if (it == m_fields.end()) {
        std::string known;
        for (const auto& entry : m_fields) known += (known.empty() ? "" : ", ") + entry.first;
        fail(ErrorKind::InvalidArgument, "field '", name, "' not found; the mesh has: ",
             known.empty() ? std::string("no fields") : known);
    }
    return it->second;
}

void TetMesh::validate_points() const {
    const int64_t n = num_points();
    for (int64_t i = 0; i < n; ++i) {
        const double* p = &m_points[3 * i];
        if (!std::isfinite(p[0]) || !std::isfinite(p[1]) || !std::isfinite(p[2]))
            fail(ErrorKind::NonFinite, "points[", i, "] = (", p[0], ", ", p[1], ", ", p[2], ") is not finite");
    }
}

void TetMesh::validate_fields() const {
    const int64_t n = num_points();
    for (const auto& [name, values] : m_fields) {
        if (static_cast<int64_t>(values.size()) != n)
            fail(ErrorKind::InvalidArgument, "point_data['", name, "']: expected ", n, " values (one per point), got ",
                 values.size());
        for (int64_t i = 0; i < n; ++i)
            if (!std::isfinite(values[i]))
                fail(ErrorKind::NonFinite, "point_data['", name, "'][", i, "] = ", values[i], " is not finite");
    }
    for (const auto& [name, grads] : m_gradients) {
        if (m_fields.find(name) == m_fields.end())
            fail(ErrorKind::InvalidArgument, "point_gradients['", name, "']: no field of that name");
        if (static_cast<int64_t>(grads.size()) != 3 * n)
            fail(ErrorKind::InvalidArgument, "point_gradients['", name, "']: expected an array of shape (", n,
                 ", 3), got ", grads.size(), " values");
        for (int64_t i = 0; i < 3 * n; ++i)
            if (!std::isfinite(grads[i]))
                fail(ErrorKind::NonFinite, "point_gradients['", name, "'][", i / 3, "] is not finite");
    }
}

void TetMesh::copy_and_validate_tets(const int64_t* tets, int64_t num_tets) {
    const int64_t n = num_points();
    m_tets.resize(static_cast<size_t>(4 * num_tets));
    for (int64_t t = 0; t < num_tets; ++t) {
        const int64_t* tet = tets + 4 * t;
        for (int i = 0; i < 4; ++i) {
            if (tet[i] < 0 || tet[i] >= n)
                fail(ErrorKind::IndexOutOfRange, "tets[", t, "] = (", tet[0], ", ", tet[1], ", ", tet[2], ", ", tet[3],
                     "): index ", tet[i], " is out of range for ", n, " points");
            for (int j = 0; j < i; ++j)
                if (tet[i] == tet[j])
                    fail(ErrorKind::RepeatedVertex, "tets[", t, "] = (", tet[0], ", ", tet[1], ", ", tet[2], ", ",
                         tet[3], ") uses vertex ", tet[i], " twice");
            m_tets[4 * t + i] = static_cast<int32_t>(tet[i]);
        }
    }
}

void TetMesh::merge_duplicate_points() {
    const int64_t n = num_points();
    std::vector<uint8_t> used(static_cast<size_t>(n), 0);
    for (int32_t v : m_tets) used[v] = 1;
    std::vector<int32_t> order;
    order.reserve(static_cast<size_t>(n));
    for (int64_t i = 0; i < n; ++i)
        if (used[i]) order.push_back(static_cast<int32_t>(i));
    const double* p = m_points.data();
    auto less = [p](int32_t a, int32_t b) {
        for (int k = 0; k < 3; ++k)
            if (p[3 * a + k] != p[3 * b + k]) return p[3 * a + k] < p[3 * b + k];
        return a < b;
    };
    std::sort(order.begin(), order.end(), less);
    auto same_position = [p](int32_t a, int32_t b) {
        return p[3 * a] == p[3 * b] && p[3 * a + 1] == p[3 * b + 1] && p[3 * a + 2] == p[3 * b + 2];
    };
    auto same_values = [this](int32_t a, int32_t b) {
        for (const auto& entry : m_fields)
            if (entry.second[a] != entry.second[b]) return false;
        return true;
    };
    std::vector<int32_t> remap;  // filled lazily: most meshes have no duplicates
    for (size_t run = 0; run < order.size();) {
        size_t run_end = run + 1;
        while (run_end < order.size() && same_position(order[run], order[run_end])) ++run_end;
        for (size_t i = run + 1; i < run_end; ++i) {
            int32_t target = -1;
            for (size_t j = run; j < i; ++j) {
                const int32_t candidate = remap.empty() ? order[j] : remap[order[j]];
                if (candidate == order[j] && same_values(order[j], order[i])) {
                    target = order[j];
                    break;
                }
            }
            if (target < 0) {
                ++m_report.conflicting_duplicates;
                continue;
            }
            if (remap.empty()) {
                remap.resize(static_cast<size_t>(n));
                std::iota(remap.begin(), remap.end(), 0);
            }
            remap[order[i]] = target;
            ++m_report.duplicate_points;
        }
        run = run_end;
    }
    if (remap.empty()) return;
    // Merging makes two vertices of a tet equal when the input had an edge of
    // zero length (a degenerate cell, such as a grid with a collapsed line):
    // such a tet has no volume and no proper faces, so it is dropped.
    const int64_t m = num_tets();
    int64_t kept = 0;
    for (int64_t t = 0; t < m; ++t) {
        int32_t tet[4];
        for (int i = 0; i < 4; ++i) tet[i] = remap[m_tets[4 * t + i]];
        bool collapsed = false;
        for (int i = 0; i < 4; ++i)
            for (int j = 0; j < i; ++j) collapsed = collapsed || tet[i] == tet[j];
        if (collapsed) {
            ++m_report.collapsed_tets;
            continue;
        }
        for (int i = 0; i < 4; ++i) m_tets[4 * kept + i] = tet[i];
        ++kept;
    }
    m_tets.resize(static_cast<size_t>(4 * kept));
}

void TetMesh::orient_tets(int threads) {
    const int64_t m = num_tets();
    m_flat.assign(static_cast<size_t>(m), 0);
    std::atomic<int64_t> flat{0}, slivers{0}, inverted{0};
    std::mutex min_mutex;
    double min_quality = m > 0 ? 1e300 : 0.0;
    parallel_for(m, threads, 1 << 15, [&](int64_t begin, int64_t end) {
        int64_t local_flat = 0, local_slivers = 0, local_inverted = 0;
        double local_min = 1e300;
        for (int64_t t = begin; t < end; ++t) {
            int32_t* tet = &m_tets[4 * t];
            const double* p[4];
            for (int i = 0; i < 4; ++i) p[i] = &m_points[3 * tet[i]];
            const double det = tet_det(p[0], p[1], p[2], p[3]);
            const double scale = max_edge_length_cubed(p);
            const double quality = scale > 0 ? std::sqrt(2.0) * std::abs(det) / scale : 0.0;
            local_min = std::min(local_min, quality);
            if (quality <= kFlatQuality) {
                m_flat[t] = 1;
                ++local_flat;
                continue;
            }
            if (quality < kSliverQuality) ++local_slivers;
            if (det < 0) {
                std::swap(tet[2], tet[3]);
                ++local_inverted;
            }
        }
        flat += local_flat;
        slivers += local_slivers;
        inverted += local_inverted;
        std::lock_guard<std::mutex> lock(min_mutex);
        min_quality = std::min(min_quality, local_min);
    });
    m_report.zero_volume_tets = flat;
    m_report.sliver_tets = slivers;
    m_report.inverted_tets = inverted;
    m_report.min_quality = min_quality;
}

void TetMesh::remove_flat_boundary_tets(int threads) {
    // A flat tet with a face on the boundary lies in the boundary surface, and
    // its two sides cannot both face outwards: no orientation is right for it.
    // Without it the boundary is the neighbours' faces, which are proper. The
    // removal can expose another flat tet, hence the loop.
    for (;;) {
        const int64_t m = num_tets();
        std::vector<uint8_t> drop(static_cast<size_t>(m), 0);
        int64_t count = 0;
        for (int32_t ref : m_boundary) {
            const int32_t t = face_ref_tet(ref);
            if (m_flat[t] && !drop[t]) {
                drop[t] = 1;
                ++count;
            }
        }
        if (count == 0) return;
        int64_t kept = 0;
        for (int64_t t = 0; t < m; ++t) {
            if (drop[t]) continue;
            for (int i = 0; i < 4; ++i) m_tets[4 * kept + i] = m_tets[4 * t + i];
            m_flat[kept] = m_flat[t];
            ++kept;
        }
        m_tets.resize(static_cast<size_t>(4 * kept));
        m_flat.resize(static_cast<size_t>(kept));
        m_report.removed_flat_tets += count;
        compute_adjacency(m_tets.data(), kept, num_points(), threads, m_neighbors, m_boundary);
    }
}

void TetMesh::orient_flat_tets() {
    // A flat tet has no geometric orientation, so it takes the one that agrees
    // with its neighbours; the traversal then sees a consistently oriented mesh.
    const int64_t m = num_tets();
    std::vector<uint8_t> decided(static_cast<size_t>(m));
    std::vector<int32_t> pending;
    for (int64_t t = 0; t < m; ++t) {
        decided[t] = !m_flat[t];
        if (m_flat[t]) pending.push_back(static_cast<int32_t>(t));
    }
    auto flip = [this](int32_t t) {
        int32_t* tet = &m_tets[4 * t];
        std::swap(tet[2], tet[3]);
        int32_t* nb = &m_neighbors[4 * t];
        std::swap(nb[2], nb[3]);
        for (int k = 2; k < 4; ++k)
            if (nb[k] != kNoNeighbor) m_neighbors[nb[k]] = pack_face_ref(t, k);
    };
    bool progress = true;
    while (!pending.empty() && progress) {
        progress = false;
        std::vector<int32_t> still_pending;
        for (int32_t t : pending) {
            int agree = 0, disagree = 0;
            for (int k = 0; k < 4; ++k) {
                const int32_t ref = m_neighbors[4 * t + k];
                if (ref == kNoNeighbor || !decided[face_ref_tet(ref)]) continue;
                int32_t mine[3], theirs[3];
                induced_face(&m_tets[4 * t], k, mine);
                induced_face(&m_tets[4 * face_ref_tet(ref)], face_ref_face(ref), theirs);
                (opposite_orientation(mine, theirs) ? agree : disagree)++;
            }
            if (agree + disagree == 0) {
                still_pending.push_back(t);
                continue;
            }
            if (disagree > agree) flip(t);
            decided[t] = 1;
            progress = true;
        }
        pending.swap(still_pending);
    }
    int64_t inconsistent = 0;
    for (int64_t f = 0; f < 4 * m; ++f) {
        const int32_t ref = m_neighbors[f];
        if (ref == kNoNeighbor || ref < f) continue;
        int32_t mine[3], theirs[3];
        induced_face(&m_tets[4 * (f >> 2)], static_cast<int>(f & 3), mine);
        induced_face(&m_tets[4 * face_ref_tet(ref)], face_ref_face(ref), theirs);
        if (!opposite_orientation(mine, theirs)) ++inconsistent;
    }
    m_report.inconsistent_neighbors = inconsistent;
}

void TetMesh::count_components() {
    const int64_t m = num_tets();
    UnionFind sets(m);
    for (int64_t f = 0; f < 4 * m; ++f) {
        const int32_t ref = m_neighbors[f];
        if (ref != kNoNeighbor) sets.unite(static_cast<int32_t>(f >> 2), face_ref_tet(ref));
    }
    int64_t components = 0;
    for (int64_t t = 0; t < m; ++t)
        if (sets.find(static_cast<int32_t>(t)) == t) ++components;
    m_report.components = components;
}

void TetMesh::count_used_points() {
    const int64_t n = num_points();
    std::vector<uint8_t> used(static_cast<size_t>(n), 0);
    for (int32_t v : m_tets) used[v] = 1;
    Vec3d lo{0, 0, 0}, hi{0, 0, 0};
    bool any = false;
    int64_t count = 0;
    for (int64_t i = 0; i < n; ++i) {
        if (!used[i]) continue;
        ++count;
        const Vec3d p{m_points[3 * i], m_points[3 * i + 1], m_points[3 * i + 2]};
        if (!any) {
            lo = hi = p;
            any = true;
        }
        lo = {std::min(lo.x, p.x), std::min(lo.y, p.y), std::min(lo.z, p.z)};
        hi = {std::max(hi.x, p.x), std::max(hi.y, p.y), std::max(hi.z, p.z)};
    }
    m_report.used_points = count;
    m_report.bounds_min = lo;
    m_report.bounds_max = hi;
}

}  // namespace tetvol
