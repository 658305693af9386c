// SPDX-License-Identifier: GPL-3.0-or-later
#include "tet_mesh.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstring>
#include <functional>
#include <limits>
#include <mutex>
#include <numeric>
#include <queue>
#include <utility>

#include "../common/cancel.h"
#include "../common/errors.h"
#include "../common/parallel.h"
#include "../common/union_find.h"
#include "adjacency.h"
#include "gradients.h"
#include "tet_topology.h"

namespace tetvol {

namespace {

// Tets flatter than this (in 6*sqrt(2)*V / Lmax^3) count as zero-volume: far
// below anything float32 rendering can resolve, far above double rounding.
constexpr double kFlatQuality = 1e-12;
constexpr double kSliverQuality = 1e-4;

// A tet's shape measure 6 sqrt(2) V / Lmax^3 (1 for the regular tet, 0 when
// flat) and the sign of its orientation, on the tet moved to its first vertex
// and divided by the power of two above its largest coordinate difference:
// the same number at any size, where the plain products would underflow for
// tets of 1e-300 or overflow for 1e300.
struct TetShape {
    double quality;
    bool negative;
};

TetShape tet_shape(const double* p[4]) {
    double d[4][3], largest = 0.0;
    for (int i = 1; i < 4; ++i)
        for (int a = 0; a < 3; ++a) {
            d[i][a] = p[i][a] - p[0][a];
            largest = std::max(largest, std::abs(d[i][a]));
        }
    if (!(largest > 0.0) || !std::isfinite(largest)) return TetShape{0.0, false};
    const double unit = std::ldexp(1.0, -std::ilogb(largest) - 1);
    for (int i = 1; i < 4; ++i)
        for (int a = 0; a < 3; ++a) d[i][a] *= unit;
    const Vec3d a{d[1][0], d[1][1], d[1][2]}, b{d[2][0], d[2][1], d[2][2]}, c{d[3][0], d[3][1], d[3][2]};
    const double det = dot(a, cross(b, c));
    double longest = std::max({dot(a, a), dot(b, b), dot(c, c), dot(b - a, b - a), dot(c - a, c - a), dot(c - b, c - b)});
    const double cube = longest * std::sqrt(longest);
    return TetShape{cube > 0.0 ? std::sqrt(2.0) * std::abs(det) / cube : 0.0, det < 0.0};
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

// A strong 64-bit mix (the splitmix64 finalizer), and the bits of a double
// with -0 read as +0, so that values equal under == hash alike.
inline uint64_t mix64(uint64_t x) {
    x ^= x >> 30;
    x *= 0xbf58476d1ce4e5b9ULL;
    x ^= x >> 27;
    x *= 0x94d049bb133111ebULL;
    return x ^ (x >> 31);
}
inline uint64_t double_bits(double v) {
    v += 0.0;
    uint64_t bits;
    std::memcpy(&bits, &v, sizeof(bits));
    return bits;
}

// A used point for duplicate detection: hashes of its position and of its
// values (all fields), then its index, compared as a tuple.
struct PointKey {
    uint64_t position_hash;
    uint64_t value_hash;  // 64 bits: 32 would collide among a few million distinct values
    int32_t index;
    bool operator<(const PointKey& o) const {
        if (position_hash != o.position_hash) return position_hash < o.position_hash;
        if (value_hash != o.value_hash) return value_hash < o.value_hash;
        return index < o.index;
    }
};

// Sorts v by less, a strict total order, so the result does not depend on the
// thread count: blocks sorted in parallel, then merged pairwise, each merge
// cut into pieces of at most kPiece outputs at their co-ranks (merge path) so
// that the pieces also run in parallel. No step between two cancellation
// checks handles more than kPiece elements (std::sort of one block would be
// seconds of uninterruptible work for tens of millions of points).
template <class T, class Less>
void sort_cancellable(std::vector<T>& v, const Less& less, int threads, Canceller& cancel, const char* stage) {
    constexpr int64_t kPiece = 1 << 16;
    const int64_t n = static_cast<int64_t>(v.size());
    if (n <= kPiece) {
        std::sort(v.begin(), v.end(), less);
        return;
    }
    const int64_t blocks = (n + kPiece - 1) / kPiece;
    parallel_for(blocks, threads, 1, [&](int64_t first, int64_t last) {
        for (int64_t b = first; b < last; ++b) {
            cancel.check(stage);
            std::sort(v.begin() + b * kPiece, v.begin() + std::min(n, (b + 1) * kPiece), less);
        }
    });
    // Of the first d elements of merge(a[0, na), b[0, nb)), how many come from a.
    auto co_rank = [&less](int64_t d, const T* a, int64_t na, const T* b, int64_t nb) {
        int64_t lo = std::max<int64_t>(0, d - nb), hi = std::min(d, na);
        while (lo < hi) {
            const int64_t i = lo + (hi - lo) / 2, j = d - i;
            if (j > 0 && i < na && less(a[i], b[j - 1])) lo = i + 1;
            else hi = i;
        }
        return lo;
    };
    std::vector<T> merged(v.size());
    for (int64_t width = kPiece; width < n; width *= 2) {
        const int64_t pieces_per_pair = 2 * width / kPiece;
        const int64_t pairs = (n + 2 * width - 1) / (2 * width);
        parallel_for(pairs * pieces_per_pair, threads, 1, [&](int64_t first, int64_t last) {
            for (int64_t task = first; task < last; ++task) {
                cancel.check(stage);
                const int64_t lo = task / pieces_per_pair * 2 * width;
                const int64_t mid = std::min(n, lo + width), hi = std::min(n, lo + 2 * width);
                const int64_t d0 = std::min(hi - lo, task % pieces_per_pair * kPiece);
                const int64_t d1 = std::min(hi - lo, d0 + kPiece);
                if (d0 == d1) continue;
                const T* a = v.data() + lo;
                const T* b = v.data() + mid;
                const int64_t i0 = co_rank(d0, a, mid - lo, b, hi - mid), i1 = co_rank(d1, a, mid - lo, b, hi - mid);
                std::merge(a + i0, a + i1, b + (d0 - i0), b + (d1 - i1), merged.begin() + lo + d0, less);
            }
        });
        v.swap(merged);
    }
}

}  // namespace

double tet_det(const double* p0, const double* p1, const double* p2, const double* p3) {
    const Vec3d a{p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]};
    const Vec3d b{p2[0] - p0[0], p2[1] - p0[1], p2[2] - p0[2]};
    const Vec3d c{p3[0] - p0[0], p3[1] - p0[1], p3[2] - p0[2]};
    return dot(a, cross(b, c));
}

TetMesh::TetMesh(std::vector<double> points, const int64_t* tets, int64_t num_tets,
                 std::map<std::string, std::vector<double>> fields, const MeshOptions& options,
                 std::map<std::string, UninitializedVector<double>> gradients,
                 std::map<std::string, std::vector<double>> cell_fields)
    : m_points(std::move(points)),
      m_fields(std::move(fields)),
      m_gradients(std::move(gradients)),
      m_cell_fields(std::move(cell_fields)) {
    const auto start = std::chrono::steady_clock::now();
    resolve_thread_count(options.threads);  // rejects a bad request before any work
    Canceller cancel(options.poll);
    if (m_points.size() % 3 != 0) fail(ErrorKind::InvalidArgument, "points: expected an (n, 3) array");
    if (num_points() > std::numeric_limits<int32_t>::max())
        fail(ErrorKind::InvalidArgument, "points: ", num_points(), " points exceed the limit of 2^31 - 1");
    if (num_tets > kMaxTets)
        fail(ErrorKind::InvalidArgument, "tets: ", num_tets, " tets exceed the limit of ", kMaxTets);
    validate_points(cancel);
    validate_fields(cancel);
    validate_cell_fields(num_tets, cancel);
    copy_and_validate_tets(tets, num_tets, cancel);
    m_report.num_points = num_points();
    merge_duplicate_points(options.threads, options.duplicate_hash_bits, cancel);
    orient_tets(options.threads, cancel);
    compute_adjacency(m_tets.data(), this->num_tets(), num_points(), options.threads, m_neighbors, m_boundary,
                      &cancel);
    remove_flat_boundary_tets(options.threads, cancel);
    if (num_tets > 0 && this->num_tets() == 0 && m_report.zero_volume_tets + m_report.collapsed_tets > 0)
        fail(ErrorKind::InvalidArgument, "tets: every one of the ", num_tets, " tets has zero volume (",
             m_report.zero_volume_tets, " flat, ", m_report.collapsed_tets, " collapsed by merged points): the points ",
             "lie in a plane, a line or a point, and there is nothing to render");
    orient_flat_tets(cancel);
    m_report.num_tets = this->num_tets();
    count_components(cancel);
    count_used_points(cancel);
    m_report.boundary_faces = static_cast<int64_t>(m_boundary.size());
    m_report.interior_faces = (4 * this->num_tets() - m_report.boundary_faces) / 2;
    m_construction_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

TetMesh::TetMesh(TetMeshParts parts, double construction_seconds)
    : m_points(std::move(parts.points)),
      m_tets(std::move(parts.tets)),
      m_neighbors(std::move(parts.neighbors)),
      m_render_vertex_xor(std::move(parts.render_vertex_xor)),
      m_boundary(std::move(parts.boundary)),
      m_fields(std::move(parts.fields)),
      m_gradients(std::move(parts.gradients)),
      m_report(parts.report),
      m_grid_cells(std::move(parts.grid_cells)),
      m_lazy_gradients(std::move(parts.lazy_gradients)),
      m_construction_seconds(construction_seconds) {}

void TetMesh::neighbors_to_face_references(int threads) {
    if (m_render_vertex_xor.empty()) return;
    UninitializedVector<int32_t> refs(m_neighbors.size());
    parallel_for(num_tets(), threads, 1 << 16, [&](int64_t begin, int64_t end) {
        for (int64_t t = begin; t < end; ++t) {
            const int32_t* ids = &m_tets[4 * t];
            for (int k = 0; k < 4; ++k) {
                const int32_t other = m_neighbors[4 * t + vertex_rank(ids, k)];
                if (other < 0) {
                    refs[4 * t + k] = kNoNeighbor;
                    continue;
                }
                // The other tet's face against this one: opposite its vertex that this tet lacks.
                const int32_t* theirs = &m_tets[4 * static_cast<int64_t>(other)];
                int face = 0;
                while (face < 3 && (theirs[face] == ids[0] || theirs[face] == ids[1] || theirs[face] == ids[2] ||
                                    theirs[face] == ids[3]))
                    ++face;
                refs[4 * t + k] = pack_face_ref(other, face);
            }
        }
    });
    m_neighbors.swap(refs);
    UninitializedVector<int32_t>().swap(m_render_vertex_xor);
}

const UninitializedVector<double>* TetMesh::given_gradients(const std::string& name, int threads) const {
    std::lock_guard<std::mutex> lock(m_gradient_mutex);
    auto it = m_gradients.find(name);
    if (it != m_gradients.end()) return &it->second;
    if (!m_lazy_gradients.compute || m_lazy_gradients.field != name) return nullptr;
    UninitializedVector<double>& out = m_gradients[name];  // a map's elements stay where they are
    out = m_lazy_gradients.compute(threads);
    m_lazy_gradients = LazyGradients();  // what it held is freed
    return &out;
}

std::vector<double> TetMesh::field_gradients(const std::string& name, int threads) const {
    const std::vector<double>& values = field(name);
    if (const UninitializedVector<double>* given = given_gradients(name, threads))
        return std::vector<double>(given->begin(), given->end());
    return vertex_gradients(m_points.data(), num_points(), m_tets.data(), num_tets(), values.data(), threads);
}

int64_t GridCells::cell_of(int64_t tet) const {
    if (!tet_cell.empty()) return tet_cell[tet] < num_cells ? tet_cell[tet] : -1;
    if (tets_per_cell > 0 && tet < num_cells * tets_per_cell) return tet / tets_per_cell;
    return -1;
}

void GridCells::corner_points(const UninitializedVector<int32_t>& tets, int32_t* out) const {
    if (!cell_points.empty()) {
        std::copy(cell_points.begin(), cell_points.end(), out);
        return;
    }
    // In runs (the full split), a tet's vertices are corners of its cell, numbered so that an index's
    // low three bits are its parity (grid_to_tets).
    for (int64_t c = 0; c < num_cells; ++c)
        for (int64_t t = c * tets_per_cell; t < (c + 1) * tets_per_cell; ++t)
            for (int i = 0; i < 4; ++i) out[8 * c + (tets[4 * t + i] & 7)] = tets[4 * t + i];
}

const std::vector<double>& TetMesh::field(const std::string& name) const {
    auto it = m_fields.find(name);
    if (it == m_fields.end()) {
        if (m_cell_fields.count(name))
            fail(ErrorKind::InvalidArgument, "field '", name, "' is cell data (one value per tet), not point data");
        require_field(name);  // raises: no field of that name
    }
    return it->second;
}

const std::vector<double>* TetMesh::cell_field(const std::string& name) const {
    auto it = m_cell_fields.find(name);
    return it == m_cell_fields.end() ? nullptr : &it->second;
}

bool TetMesh::require_field(const std::string& name) const {
    if (m_fields.count(name)) return false;
    if (m_cell_fields.count(name)) return true;
    std::string known;
    for (const auto& entry : m_fields) known += (known.empty() ? "" : ", ") + entry.first;
    for (const auto& entry : m_cell_fields) known += (known.empty() ? "" : ", ") + entry.first + " (cells)";
    fail(ErrorKind::InvalidArgument, "field '", name, "' not found; the mesh has: ",
         known.empty() ? std::string("no fields") : known);
}

void TetMesh::validate_cell_fields(int64_t num_tets, Canceller& cancel) const {
    for (const auto& [name, values] : m_cell_fields) {
        if (m_fields.count(name))
            fail(ErrorKind::InvalidArgument, "cell_data['", name, "']: point_data has a field of that name too");
        if (static_cast<int64_t>(values.size()) != num_tets)
            fail(ErrorKind::InvalidArgument, "cell_data['", name, "']: expected ", num_tets,
                 " values (one per tet), got ", values.size());
        for (int64_t t = 0; t < num_tets; ++t) {
            cancel.every(t, "validating the cell data");
            if (!std::isfinite(values[t]))
                fail(ErrorKind::NonFinite, "cell_data['", name, "'][", t, "] = ", values[t], " is not finite");
        }
    }
}

void TetMesh::move_cell_values(int64_t t, int64_t kept) {
    for (auto& entry : m_cell_fields) entry.second[kept] = entry.second[t];
}

void TetMesh::truncate_cell_values(int64_t count) {
    for (auto& entry : m_cell_fields) entry.second.resize(static_cast<size_t>(count));
}

void TetMesh::validate_points(Canceller& cancel) const {
    const int64_t n = num_points();
    for (int64_t i = 0; i < n; ++i) {
        cancel.every(i, "validating the points");
        const double* p = &m_points[3 * i];
        if (!std::isfinite(p[0]) || !std::isfinite(p[1]) || !std::isfinite(p[2]))
            fail(ErrorKind::NonFinite, "points[", i, "] = (", p[0], ", ", p[1], ", ", p[2], ") is not finite");
    }
}

void TetMesh::validate_fields(Canceller& cancel) const {
    const int64_t n = num_points();
    for (const auto& [name, values] : m_fields) {
        if (static_cast<int64_t>(values.size()) != n)
            fail(ErrorKind::InvalidArgument, "point_data['", name, "']: expected ", n, " values (one per point), got ",
                 values.size());
        for (int64_t i = 0; i < n; ++i) {
            cancel.every(i, "validating the point data");
            if (!std::isfinite(values[i]))
                fail(ErrorKind::NonFinite, "point_data['", name, "'][", i, "] = ", values[i], " is not finite");
        }
    }
    for (const auto& [name, grads] : m_gradients) {
        if (m_fields.find(name) == m_fields.end())
            fail(ErrorKind::InvalidArgument, "point_gradients['", name, "']: no field of that name");
        if (static_cast<int64_t>(grads.size()) != 3 * n)
            fail(ErrorKind::InvalidArgument, "point_gradients['", name, "']: expected an array of shape (", n,
                 ", 3), got ", grads.size(), " values");
        for (int64_t i = 0; i < 3 * n; ++i) {
            cancel.every(i, "validating the point gradients");
            if (!std::isfinite(grads[i]))
                fail(ErrorKind::NonFinite, "point_gradients['", name, "'][", i / 3, "] is not finite");
        }
    }
}

void TetMesh::copy_and_validate_tets(const int64_t* tets, int64_t num_tets, Canceller& cancel) {
    const int64_t n = num_points();
    m_tets.resize(static_cast<size_t>(4 * num_tets));
    for (int64_t t = 0; t < num_tets; ++t) {
        cancel.every(t, "validating the tets");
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

void TetMesh::merge_duplicate_points(int threads, int hash_bits, Canceller& cancel) {
    // Points at the same position with the same values (in every field) are
    // one point: each merges into the first (lowest index) of its group; a
    // point at the position of an earlier group but with other values starts
    // a group of its own (a conflicting duplicate).
    //
    // The used points are sorted by (hash of the position, hash of the
    // values, index), 24-byte keys compared without touching the points, so
    // that the points of one position are a run and, within it, those of one
    // value hash a run led by its lowest index. A scan checks each run
    // against the points themselves; a run that mixes positions or values (a
    // hash collision) is sorted again by the positions and values themselves.
    // O(n log n) for any mix of coincident positions and values (comparing
    // each point with the earlier ones at its position was quadratic: 19 s
    // for 80,000 coincident points with distinct values).
    const int64_t n = num_points();
    const char* stage = "merging duplicate points";
    std::vector<uint8_t> used(static_cast<size_t>(n), 0);
    for (size_t k = 0; k < m_tets.size(); ++k) {
        cancel.every(static_cast<int64_t>(k), stage);
        used[m_tets[k]] = 1;
    }
    const double* p = m_points.data();
    std::vector<const double*> columns;
    for (const auto& entry : m_fields) columns.push_back(entry.second.data());
    const uint64_t mask = hash_bits >= 64 ? ~uint64_t(0) : hash_bits <= 0 ? 0 : (uint64_t(1) << hash_bits) - 1;
    std::vector<PointKey> keys;
    keys.reserve(static_cast<size_t>(n));
    for (int64_t i = 0; i < n; ++i) {
        cancel.every(i, stage);
        if (!used[i]) continue;
        uint64_t h = mix64(double_bits(p[3 * i]) + 0x9e3779b97f4a7c15ULL);
        h = mix64(h ^ double_bits(p[3 * i + 1]));
        const uint64_t position_hash = mix64(h ^ double_bits(p[3 * i + 2])) & mask;
        uint64_t v = 0;
        for (const double* c : columns) v = mix64(v ^ double_bits(c[i]));
        keys.push_back(PointKey{position_hash, v & mask, static_cast<int32_t>(i)});
    }
    sort_cancellable(keys, std::less<PointKey>(), threads, cancel, stage);
    std::vector<int32_t> order(keys.size());
    for (size_t k = 0; k < keys.size(); ++k) order[k] = keys[k].index;

    auto same_position = [p](int32_t a, int32_t b) {
        return p[3 * a] == p[3 * b] && p[3 * a + 1] == p[3 * b + 1] && p[3 * a + 2] == p[3 * b + 2];
    };
    auto same_values = [&columns](int32_t a, int32_t b) {
        for (const double* c : columns)
            if (c[a] != c[b]) return false;
        return true;
    };
    // For colliding hashes: a strict total order on (position, values, index).
    auto exact_less = [p, &columns](int32_t a, int32_t b) {
        for (int k = 0; k < 3; ++k)
            if (p[3 * a + k] != p[3 * b + k]) return p[3 * a + k] < p[3 * b + k];
        for (const double* c : columns)
            if (c[a] != c[b]) return c[a] < c[b];
        return a < b;
    };
    auto sort_exactly = [&](size_t begin, size_t end) {
        std::vector<int32_t> part(order.begin() + begin, order.begin() + end);
        sort_cancellable(part, exact_less, threads, cancel, stage);
        std::copy(part.begin(), part.end(), order.begin() + begin);
    };
    std::vector<int32_t> remap;  // filled lazily: most meshes have no duplicates
    for (size_t run = 0, runs = 0; run < order.size(); ++runs) {
        cancel.every(static_cast<int64_t>(runs), stage);
        size_t run_end = run + 1;
        while (run_end < order.size() && keys[run_end].position_hash == keys[run].position_hash) ++run_end;
        if (run_end - run == 1) {
            run = run_end;
            continue;
        }
        bool one_position = true;
        for (size_t i = run + 1; i < run_end && one_position; ++i) {
            cancel.every(static_cast<int64_t>(i), stage);
            one_position = same_position(order[run], order[i]);
        }
        if (!one_position) {
            sort_exactly(run, run_end);
        } else {
            // Equal values have equal hashes; a value hash shared by other values is sorted out.
            for (size_t at = run; at < run_end;) {
                size_t at_end = at + 1;
                bool mixed = false;
                for (; at_end < run_end && keys[at_end].value_hash == keys[at].value_hash; ++at_end) {
                    cancel.every(static_cast<int64_t>(at_end), stage);
                    mixed = mixed || !same_values(order[at], order[at_end]);
                }
                if (mixed) sort_exactly(at, at_end);
                at = at_end;
            }
        }
        // Positions in turn, each a run; in it, a group of equal values led by its lowest index.
        for (size_t at = run; at < run_end;) {
            size_t at_end = at + 1;
            while (at_end < run_end && same_position(order[at], order[at_end])) ++at_end;
            int32_t leader = order[at];
            for (size_t i = at + 1; i < at_end; ++i) {
                cancel.every(static_cast<int64_t>(i), stage);
                if (!same_values(leader, order[i])) {
                    leader = order[i];
                    ++m_report.conflicting_duplicates;
                    continue;
                }
                if (remap.empty()) {
                    remap.resize(static_cast<size_t>(n));
                    std::iota(remap.begin(), remap.end(), 0);
                }
                remap[order[i]] = leader;
                ++m_report.duplicate_points;
            }
            at = at_end;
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
        cancel.every(t, stage);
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
        move_cell_values(t, kept);
        ++kept;
    }
    m_tets.resize(static_cast<size_t>(4 * kept));
    truncate_cell_values(kept);
}

void TetMesh::orient_tets(int threads, Canceller& cancel) {
    const int64_t m = num_tets();
    m_flat.assign(static_cast<size_t>(m), 0);
    std::atomic<int64_t> flat{0}, slivers{0}, inverted{0};
    std::mutex min_mutex;
    double min_quality = m > 0 ? 1e300 : 0.0;
    parallel_for(m, threads, 1 << 15, [&](int64_t begin, int64_t end) {
        cancel.check("orienting the tets");
        int64_t local_flat = 0, local_slivers = 0, local_inverted = 0;
        double local_min = 1e300;
        for (int64_t t = begin; t < end; ++t) {
            int32_t* tet = &m_tets[4 * t];
            const double* p[4];
            for (int i = 0; i < 4; ++i) p[i] = &m_points[3 * tet[i]];
            const TetShape shape = tet_shape(p);
            const double quality = shape.quality;
            local_min = std::min(local_min, quality);
            if (quality <= kFlatQuality) {
                m_flat[t] = 1;
                ++local_flat;
                continue;
            }
            if (quality < kSliverQuality) ++local_slivers;
            if (shape.negative) {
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

void TetMesh::remove_flat_boundary_tets(int threads, Canceller& cancel) {
    // A flat tet with a face on the boundary lies in the boundary surface, and
    // its two sides cannot both face outwards: no orientation is right for it.
    // Without it the boundary is the neighbours' faces, which are proper, and
    // a flat neighbour then has a boundary face in turn. So the tets dropped
    // are the flat ones reached from the boundary through flat tets: one
    // breadth-first pass, then one adjacency of what is left (peeling a layer
    // at a time, with an adjacency per layer, was quadratic in the depth of a
    // flat region: seconds for an all-flat grid of 2M tets).
    const char* stage = "removing flat tets from the boundary";
    const int64_t m = num_tets();
    std::vector<uint8_t> drop(static_cast<size_t>(m), 0);
    std::vector<int32_t> queue;
    for (size_t k = 0; k < m_boundary.size(); ++k) {
        cancel.every(static_cast<int64_t>(k), stage);
        const int32_t t = face_ref_tet(m_boundary[k]);
        if (m_flat[t] && !drop[t]) {
            drop[t] = 1;
            queue.push_back(t);
        }
    }
    if (queue.empty()) return;
    for (size_t q = 0; q < queue.size(); ++q) {
        cancel.every(static_cast<int64_t>(q), stage);
        for (int k = 0; k < 4; ++k) {
            const int32_t ref = m_neighbors[4 * static_cast<int64_t>(queue[q]) + k];
            if (ref == kNoNeighbor) continue;
            const int32_t u = face_ref_tet(ref);
            if (m_flat[u] && !drop[u]) {
                drop[u] = 1;
                queue.push_back(u);
            }
        }
    }
    int64_t kept = 0;
    for (int64_t t = 0; t < m; ++t) {
        cancel.every(t, stage);
        if (drop[t]) continue;
        for (int i = 0; i < 4; ++i) m_tets[4 * kept + i] = m_tets[4 * t + i];
        m_flat[kept] = m_flat[t];
        move_cell_values(t, kept);
        ++kept;
    }
    m_tets.resize(static_cast<size_t>(4 * kept));
    m_flat.resize(static_cast<size_t>(kept));
    truncate_cell_values(kept);
    m_report.removed_flat_tets += static_cast<int64_t>(queue.size());
    compute_adjacency(m_tets.data(), kept, num_points(), threads, m_neighbors, m_boundary, &cancel);
}

void TetMesh::orient_flat_tets(Canceller& cancel) {
    // A flat tet has no geometric orientation, so it takes the one that agrees
    // with most of its already oriented neighbours; the traversal then sees a
    // consistently oriented mesh. The order is that of passes over the
    // undecided flat tets in index order, each deciding a tet as soon as one
    // of its neighbours is decided (in an earlier pass, or earlier in the same
    // pass): tet t is decided in pass P(t) = min over its neighbours u of 1
    // for a proper u, P(u) for a flat u < t, P(u) + 1 for a flat u > t. Keys
    // (P, t) grow along that recurrence, so a priority queue visits the tets
    // in exactly the order of the passes, in O(f log f) for f flat tets
    // (the passes themselves took O(f) each, up to f of them).
    const char* stage = "orienting flat tets";
    const int64_t m = num_tets();
    std::vector<uint8_t> decided(static_cast<size_t>(m));
    std::vector<int32_t> pass(static_cast<size_t>(m), std::numeric_limits<int32_t>::max());
    using Key = std::pair<int32_t, int32_t>;  // (pass, tet)
    std::priority_queue<Key, std::vector<Key>, std::greater<Key>> next;
    for (int64_t t = 0; t < m; ++t) {
        cancel.every(t, stage);
        decided[t] = !m_flat[t];
        if (!m_flat[t]) continue;
        for (int k = 0; k < 4; ++k) {
            const int32_t ref = m_neighbors[4 * t + k];
            if (ref != kNoNeighbor && !m_flat[face_ref_tet(ref)]) {
                pass[t] = 1;
                next.emplace(1, static_cast<int32_t>(t));
                break;
            }
        }
    }
    auto flip = [this](int32_t t) {
        int32_t* tet = &m_tets[4 * t];
        std::swap(tet[2], tet[3]);
        int32_t* nb = &m_neighbors[4 * t];
        std::swap(nb[2], nb[3]);
        for (int k = 2; k < 4; ++k)
            if (nb[k] != kNoNeighbor) m_neighbors[nb[k]] = pack_face_ref(t, k);
    };
    for (int64_t visited = 0; !next.empty(); ++visited) {
        cancel.every(visited, stage);
        const auto [p, t] = next.top();
        next.pop();
        if (decided[t] || p != pass[t]) continue;  // an outdated entry
        int agree = 0, disagree = 0;
        for (int k = 0; k < 4; ++k) {
            const int32_t ref = m_neighbors[4 * t + k];
            if (ref == kNoNeighbor || !decided[face_ref_tet(ref)]) continue;
            int32_t mine[3], theirs[3];
            induced_face(&m_tets[4 * t], k, mine);
            induced_face(&m_tets[4 * face_ref_tet(ref)], face_ref_face(ref), theirs);
            (opposite_orientation(mine, theirs) ? agree : disagree)++;
        }
        if (disagree > agree) flip(t);
        decided[t] = 1;
        for (int k = 0; k < 4; ++k) {
            const int32_t ref = m_neighbors[4 * t + k];
            if (ref == kNoNeighbor) continue;
            const int32_t u = face_ref_tet(ref);
            if (decided[u]) continue;
            const int32_t pu = u > t ? p : p + 1;
            if (pu < pass[u]) {
                pass[u] = pu;
                next.emplace(pu, u);
            }
        }
    }
    int64_t inconsistent = 0;
    for (int64_t f = 0; f < 4 * m; ++f) {
        cancel.every(f, stage);
        const int32_t ref = m_neighbors[f];
        if (ref == kNoNeighbor || ref < f) continue;
        int32_t mine[3], theirs[3];
        induced_face(&m_tets[4 * (f >> 2)], static_cast<int>(f & 3), mine);
        induced_face(&m_tets[4 * face_ref_tet(ref)], face_ref_face(ref), theirs);
        if (!opposite_orientation(mine, theirs)) ++inconsistent;
    }
    m_report.inconsistent_neighbors = inconsistent;
}

void TetMesh::count_components(Canceller& cancel) {
    const int64_t m = num_tets();
    UnionFind sets(m);
    for (int64_t f = 0; f < 4 * m; ++f) {
        cancel.every(f, "counting components");
        const int32_t ref = m_neighbors[f];
        if (ref != kNoNeighbor) sets.unite(static_cast<int32_t>(f >> 2), face_ref_tet(ref));
    }
    int64_t components = 0;
    for (int64_t t = 0; t < m; ++t)
        if (sets.find(static_cast<int32_t>(t)) == t) ++components;
    m_report.components = components;
}

void TetMesh::count_used_points(Canceller& cancel) {
    const int64_t n = num_points();
    std::vector<uint8_t> used(static_cast<size_t>(n), 0);
    for (int32_t v : m_tets) used[v] = 1;
    Vec3d lo{0, 0, 0}, hi{0, 0, 0};
    bool any = false;
    int64_t count = 0;
    for (int64_t i = 0; i < n; ++i) {
        cancel.every(i, "counting used points");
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

size_t TetMesh::memory_bytes() const {
    size_t bytes = m_points.size() * sizeof(double) + m_tets.size() * sizeof(int32_t) +
                   m_neighbors.size() * sizeof(int32_t) + m_boundary.size() * sizeof(int32_t) + m_flat.size() +
                   (m_grid_cells.tet_cell.size() + m_grid_cells.cell_points.size()) * sizeof(int32_t);
    for (const auto& field : m_fields) bytes += field.second.size() * sizeof(double);
    std::lock_guard<std::mutex> lock(m_gradient_mutex);
    for (const auto& gradient : m_gradients) bytes += gradient.second.size() * sizeof(double);
    bytes += m_lazy_gradients.bytes;
    for (const auto& field : m_cell_fields) bytes += field.second.size() * sizeof(double);
    return bytes;
}

std::vector<int32_t> first_tets_of(const TetMesh& mesh, const int64_t* points, int64_t n, int threads) {
    // slot[v]: where point v's answer goes (the first of its places in `points`), or -1.
    std::vector<int32_t> slot(static_cast<size_t>(mesh.num_points()), -1);
    std::vector<int64_t> first_place(static_cast<size_t>(n));
    int32_t wanted = 0;
    for (int64_t i = 0; i < n; ++i) {
        int32_t& s = slot[points[i]];
        if (s < 0) s = wanted++;
        first_place[i] = s;
    }
    std::vector<std::atomic<int32_t>> found(static_cast<size_t>(wanted));
    for (auto& f : found) f.store(std::numeric_limits<int32_t>::max(), std::memory_order_relaxed);
    const int32_t* tets = mesh.tets().data();
    parallel_for(mesh.num_tets(), threads, 1 << 16, [&](int64_t a, int64_t b) {
        for (int64_t t = a; t < b; ++t)
            for (int k = 0; k < 4; ++k) {
                const int32_t s = slot[tets[4 * t + k]];
                if (s < 0) continue;
                std::atomic<int32_t>& f = found[s];
                int32_t seen = f.load(std::memory_order_relaxed);
                while (static_cast<int32_t>(t) < seen && !f.compare_exchange_weak(seen, static_cast<int32_t>(t),
                                                                                   std::memory_order_relaxed)) {
                }
            }
    });
    std::vector<int32_t> out(static_cast<size_t>(n));
    for (int64_t i = 0; i < n; ++i) {
        const int32_t t = found[first_place[i]].load(std::memory_order_relaxed);
        out[i] = t == std::numeric_limits<int32_t>::max() ? -1 : t;
    }
    return out;
}

}  // namespace tetvol
