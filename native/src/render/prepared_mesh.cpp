// SPDX-License-Identifier: GPL-3.0-or-later
#include "prepared_mesh.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <limits>

#include "../accel/bvh_build.h"
#include "../common/errors.h"
#include "../common/morton.h"
#include "../common/parallel.h"
#include "../cuda/cuda_backend.h"
#include "../kernels/boundary_query.h"
#include "../mesh/gradients.h"
#include "../mesh/tet_topology.h"

namespace tetvol {

namespace {

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point start) {
    return std::chrono::duration<double>(Clock::now() - start).count();
}

// 1, or the power of two that brings `largest` (a largest magnitude) into
// [1, 2) when it lies outside [2^-60, 2^60]: float products of such numbers
// (squared lengths, the walk's interpolation) stay in range.
double float_safe_scale(double largest) {
    if (!(largest > 0.0) || !std::isfinite(largest)) return 1.0;
    const int e = std::ilogb(largest);
    return e > 60 || e < -60 ? std::ldexp(1.0, -e) : 1.0;
}

}  // namespace

PreparedMesh::PreparedMesh(std::unique_ptr<TetMesh> owned, const GeometryOptions& options)
    : m_owned(std::move(owned)), m_mesh(*m_owned) {
    const auto start = Clock::now();
    const TetMesh& mesh = m_mesh;
    const int threads = options.threads;
    const MeshReport& report = mesh.report();
    const int64_t m = mesh.num_tets();
    const int64_t n = mesh.num_points();
    const std::vector<double>& points = mesh.points();
    const UninitializedVector<int32_t>& tets = mesh.tets();
    m_origin = (report.bounds_min + report.bounds_max) * 0.5;
    const double diagonal = stable_length(report.bounds_max - report.bounds_min);
    m_unit = diagonal > 0.0 && std::isfinite(diagonal) ? std::ldexp(1.0, -std::ilogb(diagonal)) : 1.0;
    // The fractions are the stages' shares of the time on smoke.vdb's 7M-tet mesh (topology 38 %, BVH 33 %,
    // final faces 24 %); the reordering only a general mesh has is put at the start.
    auto stage = [&](double fraction) {
        if (options.progress && options.progress(fraction))
            fail(ErrorKind::Cancelled, "building the render geometry cancelled");
    };
    stage(0.0);

    // A grid's cells come in runs of tets per cell (TetMesh::grid_cells), which the render order keeps.
    const GridCells& cells = mesh.grid_cells();
    if (cells.trilinear() && options.reorder)
        fail(ErrorKind::Internal, "a mesh of grid cells must keep its tet order");
    // Tet order: Morton code of the centroid, in the bounding box (or the
    // mesh's own, kept as no table at all).
    if (options.reorder && m > 1) {
        m_tet_order.resize(static_cast<size_t>(m));
        const Vec3d lo = report.bounds_min;
        const Vec3d extent = report.bounds_max - report.bounds_min;
        const double span = std::max({extent.x, extent.y, extent.z, 1e-300});
        const double q = double((1 << 21) - 1) / span;
        std::vector<std::pair<uint64_t, int32_t>> keys(static_cast<size_t>(m));
        parallel_for(m, threads, 1 << 16, [&](int64_t begin, int64_t end) {
            for (int64_t t = begin; t < end; ++t) {
                Vec3d c{0, 0, 0};
                for (int i = 0; i < 4; ++i) {
                    const double* p = &points[3 * tets[4 * t + i]];
                    c = c + Vec3d{p[0], p[1], p[2]};
                }
                c = c * 0.25 - lo;
                const uint64_t code = morton3(static_cast<uint64_t>(c.x * q), static_cast<uint64_t>(c.y * q),
                                              static_cast<uint64_t>(c.z * q));
                keys[t] = {code, static_cast<int32_t>(t)};
            }
        });
        std::sort(keys.begin(), keys.end());
        for (int64_t t = 0; t < m; ++t) m_tet_order[t] = keys[t].second;
        m_tet_rank.resize(static_cast<size_t>(m));
        for (int64_t r = 0; r < m; ++r) m_tet_rank[m_tet_order[r]] = static_cast<int32_t>(r);
        stage(0.15);
    }

    // Vertex order: first use along the tet order (or the mesh's own order).
    if (!options.reorder && (report.used_points == n || cells.trilinear())) {
        // Every point used (a grid's mesh), or a grid's trilinear cells, whose numbering carries each
        // vertex's parity (GridCells; the few fill points no tet uses included): the mesh's own numbering.
        m_point_to_vertex.resize(static_cast<size_t>(n));
        m_vertex_order.resize(static_cast<size_t>(n));
        parallel_for(n, threads, 1 << 16, [&](int64_t begin, int64_t end) {
            for (int64_t p = begin; p < end; ++p)
                m_point_to_vertex[p] = m_vertex_order[p] = static_cast<int32_t>(p);
        });
    } else if (options.reorder) {
        m_point_to_vertex.assign(static_cast<size_t>(n), -1);
        m_vertex_order.reserve(static_cast<size_t>(report.used_points));
        for (int64_t r = 0; r < m; ++r)
            for (int i = 0; i < 4; ++i) {
                const int32_t p = tets[4 * mesh_tet(r) + i];
                if (m_point_to_vertex[p] < 0) {
                    m_point_to_vertex[p] = static_cast<int32_t>(m_vertex_order.size());
                    m_vertex_order.push_back(p);
                }
            }
    } else {
        m_point_to_vertex.assign(static_cast<size_t>(n), -1);
        m_vertex_order.reserve(static_cast<size_t>(report.used_points));
        std::vector<uint8_t> used(static_cast<size_t>(n), 0);
        for (int32_t p : tets) used[p] = 1;
        for (int64_t p = 0; p < n; ++p)
            if (used[p]) {
                m_point_to_vertex[p] = static_cast<int32_t>(m_vertex_order.size());
                m_vertex_order.push_back(static_cast<int32_t>(p));
            }
    }
    stage(0.2);
    const int64_t nv = static_cast<int64_t>(m_vertex_order.size());
    m_positions.resize(static_cast<size_t>(nv));
    struct Box {
        Vec3f lo, hi;
    };
    auto join = [](const Box& a, const Box& b) {
        return Box{Vec3f{std::min(a.lo.x, b.lo.x), std::min(a.lo.y, b.lo.y), std::min(a.lo.z, b.lo.z)},
                   Vec3f{std::max(a.hi.x, b.hi.x), std::max(a.hi.y, b.hi.y), std::max(a.hi.z, b.hi.z)}};
    };
    const Box empty{Vec3f{3.0e38f, 3.0e38f, 3.0e38f}, Vec3f{-3.0e38f, -3.0e38f, -3.0e38f}};
    const Box bounds = parallel_reduce(nv, threads, 1 << 16, empty, [&](int64_t begin, int64_t end) {
        Box box = empty;
        for (int64_t v = begin; v < end; ++v) {
            const double* p = &points[3 * m_vertex_order[v]];
            const Vec3f q = to_float((Vec3d{p[0], p[1], p[2]} - m_origin) * m_unit);
            m_positions[v] = q;
            box = join(box, Box{q, q});
        }
        return box;
    }, join);
    Vec3f lo_f = bounds.lo, hi_f = bounds.hi;
    if (nv == 0) lo_f = hi_f = Vec3f{0, 0, 0};
    m_tets_per_cell = cells.tets_per_cell;
    m_lo = lo_f;
    m_hi = hi_f;
    m_scale = std::max(length(hi_f - lo_f), std::numeric_limits<float>::min());
    stage(0.25);

    // Topology: per face, in the rank order of the opposite vertex, the tet
    // beyond it, and per tet the XOR of its vertices (kernels/mesh_view.h,
    // render_row). A grid's maker writes it so as it makes the tets
    // (TetMeshParts), and it is taken as it is; a preparation that renumbers
    // takes it back to face references first. Otherwise, without reordering
    // render tet r is mesh tet r and its four entries are read before they are
    // written: the mesh's adjacency becomes m_next in place, with no second
    // array to fault in and none to free after. Without reordering (and every
    // point used) render and mesh numbering are one.
    const bool same_numbering = !options.reorder && static_cast<int64_t>(m_vertex_order.size()) == n;
    if (m_owned->neighbors_in_render_form() && !same_numbering) m_owned->neighbors_to_face_references(threads);
    if (m_owned->neighbors_in_render_form()) {
        m_next = m_owned->take_neighbors();
        m_vertex_xor = m_owned->take_render_vertex_xor();
    } else {
        if (options.reorder)
            m_next.resize(static_cast<size_t>(4 * m));
        else
            m_next = m_owned->take_neighbors();
        const int32_t* neighbors = options.reorder ? mesh.neighbors().data() : m_next.data();
        m_vertex_xor.resize(static_cast<size_t>(m));
        parallel_for(m, threads, 1 << 16, [&](int64_t begin, int64_t end) {
            for (int64_t r = begin; r < end; ++r) {
                const int32_t t = mesh_tet(r);
                int32_t ids[4];
                if (same_numbering)
                    for (int k = 0; k < 4; ++k) ids[k] = tets[4 * r + k];
                else
                    tet_vertices(r, ids);
                m_vertex_xor[r] = vertex_xor(ids);
                int32_t beyond[4];  // read whole before the row is written (in place without reordering)
                for (int k = 0; k < 4; ++k) {
                    const int32_t ref = neighbors[4 * t + k];
                    beyond[k] = ref == kNoNeighbor ? kNoNeighbor : render_tet(face_ref_tet(ref));
                }
                render_row(ids, beyond, &m_next[4 * r]);
            }
        });
    }

    stage(0.55);
    // Boundary faces in outward order, then the BVH over them.
    const std::vector<int32_t>& boundary = mesh.boundary_faces();
    m_faces.resize(boundary.size());
    parallel_for(static_cast<int64_t>(boundary.size()), threads, 1 << 14, [&](int64_t begin, int64_t end) {
        for (int64_t i = begin; i < end; ++i) {
            const int32_t r = render_tet(face_ref_tet(boundary[i]));
            const int k = face_ref_face(boundary[i]);
            int32_t ids[4];
            tet_vertices(r, ids);
            BoundaryFace& f = m_faces[i];
            for (int j = 0; j < 3; ++j) f.v[j] = ids[tet_face_vertex(k, j)];
            f.face_ref = pack_face_ref(r, vertex_rank(ids, k));
        }
    });
    m_nodes = build_face_bvh(m_faces, m_positions.data(), 1e-5f * m_scale, threads);
    m_wide_nodes = widen_bvh(m_nodes);
    stage(0.8);
    link_boundary_faces(threads);
    if (!options.conforming) count_hanging_faces(threads);
    stage(0.82);
    if (report.inconsistent_neighbors == 0) mark_final_boundary_faces(threads);
    m_nodes = UninitializedVector<BvhNode>();  // only the wide tree is read from here on
    m_owned->release_neighbors();
    stage(1.0);
    m_seconds = seconds_since(start);
}

void PreparedMesh::mark_final_boundary_faces(int threads) {
    // A boundary face is final when every boundary vertex lies behind (or on)
    // its plane: the mesh is then in the half-space behind the face, and a ray
    // that leaves through the face never meets it again, so the walk skips the
    // re-entry query. On a convex mesh every face is final. (Interior vertices
    // lie inside the hull of the boundary in a mesh without overlapping tets,
    // which is why meshes with overlaps are left out.)
    const double tol_scale = 1e-6 * m_scale;
    const float pad = 1e-5f * m_scale;  // the BVH boxes' padding (see the constructor)
    // Most faces of a bumpy surface are not final, and one of the boundary's
    // extreme vertices along the 26 directions of a cube's faces, edges and
    // corners usually shows it at once, before the BVH is walked: a shortcut
    // only (a face is final exactly when no boundary vertex lies in front).
    constexpr int kDirections = 26;
    struct Extremes {
        float value[kDirections];
        int32_t vertex[kDirections];
    };
    float dirs[kDirections][3];
    for (int d = 0; d < kDirections; ++d) {
        const int code = d < 13 ? d : d + 1;  // 0 .. 26 without 13, the zero vector
        dirs[d][0] = static_cast<float>(code / 9 - 1);
        dirs[d][1] = static_cast<float>((code / 3) % 3 - 1);
        dirs[d][2] = static_cast<float>(code % 3 - 1);
    }
    Extremes none;
    for (int d = 0; d < kDirections; ++d) {
        none.value[d] = -std::numeric_limits<float>::infinity();
        none.vertex[d] = -1;
    }
    // Over the faces' first vertices: every boundary vertex is some face's
    // first or close to one, and the extremes need not be exact.
    const Extremes extremes = parallel_reduce(
        static_cast<int64_t>(m_faces.size()), threads, 1 << 14, none,
        [&](int64_t begin, int64_t end) {
            Extremes e = none;
            for (int64_t i = begin; i < end; ++i) {
                const int32_t v = m_faces[i].v[0];
                const Vec3f p = m_positions[v];
                for (int d = 0; d < kDirections; ++d) {
                    const float value = dirs[d][0] * p.x + dirs[d][1] * p.y + dirs[d][2] * p.z;
                    if (value > e.value[d]) {
                        e.value[d] = value;
                        e.vertex[d] = v;
                    }
                }
            }
            return e;
        },
        [&](Extremes a, const Extremes& b) {
            for (int d = 0; d < kDirections; ++d)
                if (b.value[d] > a.value[d]) {
                    a.value[d] = b.value[d];
                    a.vertex[d] = b.vertex[d];
                }
            return a;
        });
    // This pass reads no m_next, and each face marks only its own slot.
    std::atomic<int64_t> final_faces{0};
    parallel_for(static_cast<int64_t>(m_faces.size()), threads, 256, [&](int64_t begin, int64_t end) {
        std::vector<int32_t> stack;
        int64_t finals = 0;
        for (int64_t i = begin; i < end; ++i) {
            const BoundaryFace& f = m_faces[i];
            const Vec3f pa = m_positions[f.v[0]], pb = m_positions[f.v[1]], pc = m_positions[f.v[2]];
            const Vec3d a{pa.x, pa.y, pa.z}, b{pb.x, pb.y, pb.z}, c{pc.x, pc.y, pc.z};
            const Vec3d n = cross(b - a, c - a);
            const double norm = length(n);
            if (!(norm > 0.0)) continue;
            const double offset = dot(n, a);
            const double tol = tol_scale * norm;
            const double box_tol = tol + pad * (std::abs(n.x) + std::abs(n.y) + std::abs(n.z));
            bool supporting = true;
            for (int d = 0; d < kDirections && supporting; ++d) {
                if (extremes.vertex[d] < 0) continue;
                const Vec3f p = m_positions[extremes.vertex[d]];
                if (n.x * p.x + n.y * p.y + n.z * p.z > offset + tol) supporting = false;
            }
            if (!supporting) continue;
            stack.assign(1, 0);
            while (supporting && !stack.empty()) {
                const BvhNode& node = m_nodes[stack.back()];
                const int32_t index = stack.back();
                stack.pop_back();
                const double support = std::max(n.x * node.lo[0], n.x * node.hi[0]) +
                                       std::max(n.y * node.lo[1], n.y * node.hi[1]) +
                                       std::max(n.z * node.lo[2], n.z * node.hi[2]);
                if (support <= offset + box_tol) continue;
                if (node.count > 0) {
                    for (int32_t k = node.index; k < node.index + node.count && supporting; ++k)
                        for (int j = 0; j < 3; ++j) {
                            const Vec3f p = m_positions[m_faces[k].v[j]];
                            if (n.x * p.x + n.y * p.y + n.z * p.z > offset + tol) supporting = false;
                        }
                } else {
                    stack.push_back(index + 1);
                    stack.push_back(node.index);
                }
            }
            if (!supporting) continue;
            m_next[4 * face_ref_tet(f.face_ref) + face_ref_face(f.face_ref)] = kBoundaryFinal;
            ++finals;
        }
        final_faces += finals;
    });
    m_final_faces = final_faces.load();
}

void PreparedMesh::link_boundary_faces(int threads) {
    // Boundary faces across each edge, for the entry query's walk from the
    // previous ray's face (kernels/boundary_query.h). Edges are matched by
    // their sorted vertex pair; where more than two faces share an edge (a
    // non-manifold boundary) the link is only one of them, which is fine
    // for a hint: in each run of one pair (by edge index) the first edge
    // links to the second's face, every other edge to the previous one's.
    struct Edge {
        uint64_t key;  // the vertex pair
        int32_t edge;  // 3 face + j
    };
    // The edges in (pair, edge index) order without a comparison sort: bucketed
    // by their lower vertex (a counting sort, in edge order), then each
    // bucket, a vertex's few boundary edges, by the higher one, stably.
    const int64_t nf = static_cast<int64_t>(m_faces.size());
    const int64_t ne = 3 * nf;
    auto pair_of = [&](int64_t e) {  // edge e = 3 face + j runs from v[j] to v[j + 1]
        const BoundaryFace& f = m_faces[e / 3];
        const int j = static_cast<int>(e % 3);
        const uint32_t a = static_cast<uint32_t>(f.v[j]), b = static_cast<uint32_t>(f.v[j == 2 ? 0 : j + 1]);
        return a < b ? (uint64_t(a) << 32 | b) : (uint64_t(b) << 32 | a);
    };
    // bucket_end[v]: where vertex v's bucket ends. Counted into entry v + 1,
    // summed, then advanced while filling, which leaves each entry at its
    // bucket's end (one array, no copy of the starts).
    const size_t nv = m_positions.size();
    std::vector<int64_t> bucket_end(nv + 1, 0);
    for (int64_t e = 0; e < ne; ++e) ++bucket_end[(pair_of(e) >> 32) + 1];
    for (size_t v = 0; v < nv; ++v) bucket_end[v + 1] += bucket_end[v];
    UninitializedVector<Edge> edges(static_cast<size_t>(ne));
    for (int64_t e = 0; e < ne; ++e) {
        const uint64_t key = pair_of(e);
        edges[bucket_end[key >> 32]++] = Edge{key, static_cast<int32_t>(e)};
    }
    parallel_for(static_cast<int64_t>(nv), threads, 1 << 14, [&](int64_t v0, int64_t v1) {
        for (int64_t v = v0; v < v1; ++v) {  // insertion sort: stable, and the buckets are small
            const int64_t begin = v == 0 ? 0 : bucket_end[v - 1];
            for (int64_t i = begin + 1; i < bucket_end[v]; ++i)
                for (int64_t j = i; j > begin && edges[j - 1].key > edges[j].key; --j) std::swap(edges[j - 1], edges[j]);
        }
    });
    m_face_adjacent.resize(static_cast<size_t>(3 * nf));
    parallel_for(3 * nf, threads, 1 << 15, [&](int64_t begin, int64_t end) {
        for (int64_t i = begin; i < end; ++i) {
            const uint64_t key = edges[i].key;
            int32_t link = -1;
            if (i > 0 && edges[i - 1].key == key)
                link = edges[i - 1].edge / 3;
            else if (i + 1 < 3 * nf && edges[i + 1].key == key)
                link = edges[i + 1].edge / 3;
            m_face_adjacent[edges[i].edge] = link;
        }
    });
}

void PreparedMesh::count_hanging_faces(int threads) {
    // A face lies against another boundary face when a short ray leaving the
    // mesh through it re-enters at once (a non-conforming interface, or two
    // parts that touch without sharing vertices).
    std::vector<Vec4f> verts(m_positions.size());
    for (size_t i = 0; i < verts.size(); ++i) verts[i] = Vec4f{m_positions[i].x, m_positions[i].y, m_positions[i].z, 0};
    MeshView view;
    view.next = m_next.data();
    view.vertex_xor = m_vertex_xor.data();
    view.num_tets = static_cast<int32_t>(m_vertex_xor.size());
    view.verts = verts.data();
    view.num_verts = static_cast<int32_t>(verts.size());
    view.faces = m_faces.data();
    view.num_faces = static_cast<int32_t>(m_faces.size());
    view.nodes = m_wide_nodes.data();
    view.num_nodes = static_cast<int32_t>(m_wide_nodes.size());
    std::atomic<int64_t> hanging{0};
    parallel_for(static_cast<int64_t>(m_faces.size()), threads, 1024, [&](int64_t begin, int64_t end) {
        int64_t local = 0;
        for (int64_t i = begin; i < end; ++i) {
            const BoundaryFace& f = m_faces[i];
            const Vec3f a = m_positions[f.v[0]], b = m_positions[f.v[1]], c = m_positions[f.v[2]];
            Vec3f normal = cross(b - a, c - a);
            const float area2 = length(normal);
            if (!(area2 > 0.0f)) continue;
            normal = normal * (1.0f / area2);
            const float size = std::sqrt(area2);
            const float delta = 1e-3f * size;
            const Vec3f centroid = (a + b + c) * (1.0f / 3.0f);
            const RayFrame r = make_ray_frame(centroid - normal * delta, normal);
            EntryHit hit;
            uint32_t tests = 0;
            if (find_entry(view, r, 0.0f, -3.0e38f, 0.0f, -1, hit, tests) && hit.t <= 2.0f * delta && hit.face != i)
                ++local;
        }
        hanging += local;
    });
    m_hanging_faces = hanging;
    m_owned->report().hanging_faces = hanging;  // the report says what the render geometry found
}

// The range of the n values value(i) (used vertices', or tets'), the offset they are stored relative
// to and the power of two that keeps them in float range (PreparedField::value_offset, value_scale).
template <class Value>
static void set_value_range(PreparedField& field, int64_t n, int threads, Value value) {
    using Range = std::pair<double, double>;
    auto join = [](const Range& a, const Range& b) {
        return Range{std::min(a.first, b.first), std::max(a.second, b.second)};
    };
    const Range empty{std::numeric_limits<double>::infinity(), -std::numeric_limits<double>::infinity()};
    auto chunk = [&](int64_t begin, int64_t end) {
        Range r = empty;
        for (int64_t i = begin; i < end; ++i) r = join(r, Range{value(i), value(i)});
        return r;
    };
    const Range range = n == 0 ? Range{0.0, 0.0} : parallel_reduce(n, threads, 1 << 16, empty, chunk, join);
    const double lo = range.first, hi = range.second;
    field.min_value = lo;
    field.max_value = hi;
    // Values far from zero against their spread (pressures about 1e5, depths, a constant) are stored
    // relative to their mid-range, so that a value's float resolution is the spread's, not the
    // magnitude's: 1e6 + [0, 2] in float steps by 0.06, relative to its middle by 1e-7.
    const double mid = 0.5 * (lo + hi);
    field.value_offset = std::isfinite(mid) && std::abs(mid) > 2.0 * (hi - lo) ? mid : 0.0;
    field.value_scale = float_safe_scale(std::max(std::abs(lo - field.value_offset), std::abs(hi - field.value_offset)));
}

std::unique_ptr<PreparedField> PreparedMesh::build_point_field(const std::vector<double>& values, int threads) const {
    const int64_t nv = num_verts();
    auto prepared = std::make_unique<PreparedField>();
    prepared->verts.resize(static_cast<size_t>(nv));
    set_value_range(*prepared, nv, threads, [&](int64_t v) { return values[m_vertex_order[v]]; });
    const double scale = prepared->value_scale, offset = prepared->value_offset;
    PreparedField& out = *prepared;
    parallel_for(nv, threads, 1 << 16, [&](int64_t begin, int64_t end) {
        for (int64_t v = begin; v < end; ++v) {
            const Vec3f& p = m_positions[v];
            out.verts[v] = Vec4f{p.x, p.y, p.z, static_cast<float>((values[m_vertex_order[v]] - offset) * scale)};
        }
    });
    if (m_mesh.grid_cells().trilinear()) build_cell_bubble(values, scale, threads, out.cell_bubble);
    return prepared;
}

std::shared_ptr<const PreparedField> PreparedMesh::prepare_values(const std::vector<double>& values,
                                                                  int threads) const {
    if (static_cast<int64_t>(values.size()) != m_mesh.num_points())
        fail(ErrorKind::InvalidArgument, "point values: expected one per point of the mesh (", m_mesh.num_points(),
             "), got ", values.size());
    for (size_t i = 0; i < values.size(); ++i)
        if (!std::isfinite(values[i]))
            fail(ErrorKind::NonFinite, "point values: value ", values[i], " at point ", i, " is not finite");
    const auto start = Clock::now();
    std::shared_ptr<PreparedField> out = build_point_field(values, threads);
    out->seconds = seconds_since(start);
    return out;
}

const PreparedField& PreparedMesh::field(const std::string& name, int threads, bool with_gradients, double* seconds) {
    std::lock_guard<std::mutex> lock(m_field_mutex);
    const auto start = Clock::now();
    if (seconds) *seconds = 0.0;
    if (m_mesh.require_field(name)) return cell_field(name, threads, with_gradients, seconds);
    const std::vector<double>& values = m_mesh.field(name);
    std::unique_ptr<PreparedField>& slot = m_fields[name];
    const int64_t nv = num_verts();
    bool built = false;
    if (!slot) {
        built = true;
        slot = build_point_field(values, threads);
    }
    PreparedField& field = *slot;
    if (with_gradients && !field.grads.load(std::memory_order_acquire)) {
        built = true;
        const UninitializedVector<double>* given = m_mesh.given_gradients(name, threads);
        const std::vector<double> computed =
            given ? std::vector<double>()
                  : vertex_gradients(m_mesh.points().data(), m_mesh.num_points(), m_mesh.tets().data(),
                                     m_mesh.num_tets(), values.data(), threads);
        const double* grads = given ? given->data() : computed.data();
        auto larger = [](double a, double b) { return std::max(a, b); };
        const double largest = parallel_reduce(nv, threads, 1 << 16, 0.0, [&](int64_t begin, int64_t end) {
            double l = 0.0;
            for (int64_t v = begin; v < end; ++v) {
                const double* g = &grads[3 * m_vertex_order[v]];
                l = std::max({l, std::abs(g[0]), std::abs(g[1]), std::abs(g[2])});
            }
            return l;
        }, larger);
        const double grad_scale = float_safe_scale(largest);
        auto out = std::make_unique<UninitializedVector<Vec3f>>(static_cast<size_t>(nv));
        parallel_for(nv, threads, 1 << 16, [&](int64_t begin, int64_t end) {
            for (int64_t v = begin; v < end; ++v) {
                const double* g = &grads[3 * m_vertex_order[v]];
                (*out)[v] = to_float(Vec3d{g[0], g[1], g[2]} * grad_scale);
            }
        });
        field.grads.store(out.get(), std::memory_order_release);
        field.grads_owner = std::move(out);
    }
    if (built) {
        const double spent = seconds_since(start);
        field.seconds += spent;
        if (seconds) *seconds = spent;
    }
    return field;
}

// Each grid cell's coefficients of xy, yz, xz and xyz in its parity frame
// (kernels/trilinear_segment.h): its corners, found through its tets, are
// indexed by their parity c = 4 x + 2 y + z, which is their coordinate there.
void PreparedMesh::build_cell_bubble(const std::vector<double>& values, double scale, int threads,
                                     UninitializedVector<Vec4f>& out) const {
    const GridCells& cells = m_mesh.grid_cells();
    const auto& tets = m_mesh.tets();
    const int64_t per = cells.tets_per_cell;
    // With tet_cell, a last record of zeros for the tets in no trilinear cell.
    out.resize(static_cast<size_t>(cells.num_cells + (per > 0 ? 0 : 1)));
    out.back() = Vec4f{0, 0, 0, 0};
    parallel_for(cells.num_cells, threads, 1 << 14, [&](int64_t begin, int64_t end) {
        for (int64_t c = begin; c < end; ++c) {
            double f[8] = {0, 0, 0, 0, 0, 0, 0, 0};
            if (per > 0) {
                // Four of the Kuhn split's six tets (templates 0, 2, 4, 5) hold the eight corners; the
                // 5-split needs all five.
                constexpr int kKuhnCover[4] = {0, 2, 4, 5}, kAll[5] = {0, 1, 2, 3, 4};
                const int* which = per == 6 ? kKuhnCover : kAll;
                for (int q = 0; q < (per == 6 ? 4 : 5); ++q)
                    for (int i = 0; i < 4; ++i) {
                        const int32_t p = tets[4 * static_cast<size_t>(c * per + which[q]) + i];
                        f[p & 7] = values[p] * scale;
                    }
            } else {
                for (int q = 0; q < 8; ++q) f[q] = values[cells.cell_points[8 * c + q]] * scale;
            }
            out[c] = Vec4f{static_cast<float>(f[6] - f[4] - f[2] + f[0]), static_cast<float>(f[3] - f[2] - f[1] + f[0]),
                           static_cast<float>(f[5] - f[4] - f[1] + f[0]),
                           static_cast<float>(f[7] - f[6] - f[5] - f[3] + f[4] + f[2] + f[1] - f[0])};
        }
    });
}

// A cell field: vertex records with positions only (the walk does not read
// their scalars, kernels/mesh_view.h) and the values in render tet order.
// Called with m_field_mutex held.
const PreparedField& PreparedMesh::cell_field(const std::string& name, int threads, bool with_gradients,
                                              double* seconds) {
    // Scene::add refuses isosurfaces on a cell field, the only reason a frame asks for gradients.
    if (with_gradients) fail(ErrorKind::Internal, "gradients asked for the cell field '", name, "'");
    const auto start = Clock::now();
    std::unique_ptr<PreparedField>& slot = m_fields[name];
    if (slot) return *slot;
    const std::vector<double>& values = *m_mesh.cell_field(name);
    const int64_t nv = num_verts(), nt = num_tets();
    auto prepared = std::make_unique<PreparedField>();
    set_value_range(*prepared, nt, threads, [&](int64_t t) { return values[t]; });
    const double scale = prepared->value_scale, offset = prepared->value_offset;
    PreparedField& out = *prepared;
    out.verts.resize(static_cast<size_t>(nv));
    out.cells.resize(static_cast<size_t>(nt));
    parallel_for(nv, threads, 1 << 16, [&](int64_t begin, int64_t end) {
        for (int64_t v = begin; v < end; ++v) out.verts[v] = Vec4f{m_positions[v].x, m_positions[v].y, m_positions[v].z, 0.0f};
    });
    parallel_for(nt, threads, 1 << 16, [&](int64_t begin, int64_t end) {
        for (int64_t t = begin; t < end; ++t) out.cells[t] = static_cast<float>((values[mesh_tet(t)] - offset) * scale);
    });
    out.seconds = seconds_since(start);
    if (seconds) *seconds = out.seconds;
    slot = std::move(prepared);
    return *slot;
}

const DeviceMesh& PreparedMesh::device_field(const std::string& name, const MeshView& view, double& uploaded_seconds,
                                             size_t& bytes) {
    std::lock_guard<std::mutex> lock(m_device_mutex);
    auto& slot = m_device[name];
    uploaded_seconds = 0.0;
    // Again once the gradients exist (they come with the first frame that shades isosurfaces).
    if (!slot.first || (view.grads && !slot.second)) {
        const auto start = Clock::now();
        slot.first.reset();
        slot.first = upload_mesh(view);
        slot.second = view.grads != nullptr;
        uploaded_seconds = seconds_since(start);
    }
    bytes = device_bytes(*slot.first);
    return *slot.first;
}

std::vector<int32_t> PreparedMesh::mesh_neighbors(int threads) const {
    const int64_t m = num_tets();
    const UninitializedVector<int32_t>& tets = m_mesh.tets();
    std::vector<int32_t> out(static_cast<size_t>(4 * m));
    parallel_for(m, threads, 1 << 16, [&](int64_t begin, int64_t end) {
        for (int64_t t = begin; t < end; ++t) {
            const int64_t r = render_tet(t);
            int32_t ids[4];
            tet_vertices(r, ids);
            for (int k = 0; k < 4; ++k) {
                const int32_t next = m_next[4 * r + vertex_rank(ids, k)];
                if (next < 0) {
                    out[4 * t + k] = kNoNeighbor;
                    continue;
                }
                // The other tet's face is the one opposite its vertex off this face.
                const int32_t other = mesh_tet(next);
                const int32_t* v = &tets[4 * static_cast<size_t>(other)];
                const int32_t* own = &tets[4 * static_cast<size_t>(t)];
                int face = 0;
                for (int j = 0; j < 4; ++j)
                    if (v[j] != own[0] && v[j] != own[1] && v[j] != own[2] && v[j] != own[3]) face = j;
                out[4 * t + k] = pack_face_ref(other, face);
            }
        }
    });
    return out;
}

Affine3d PreparedMesh::local_from_object() const {
    Affine3d a;
    for (int r = 0; r < 3; ++r) {
        a.m[r][r] = m_unit;
        a.m[r][3] = -m_unit * (r == 0 ? m_origin.x : (r == 1 ? m_origin.y : m_origin.z));
    }
    return a;
}

MeshView PreparedMesh::view(const PreparedField& field) const {
    MeshView v;
    v.next = m_next.data();
    v.vertex_xor = m_vertex_xor.data();
    v.num_tets = static_cast<int32_t>(m_vertex_xor.size());
    v.verts = field.verts.data();
    const UninitializedVector<Vec3f>* grads = field.grads.load(std::memory_order_acquire);
    v.grads = grads ? grads->data() : nullptr;
    v.num_verts = static_cast<int32_t>(field.verts.size());
    v.cell_values = field.cells.empty() ? nullptr : field.cells.data();
    if (!field.cell_bubble.empty()) {
        const GridCells& cells = m_mesh.grid_cells();
        v.cell_bubble = field.cell_bubble.data();
        v.tets_per_cell = m_tets_per_cell;
        v.tet_cell = cells.tet_cell.empty() ? nullptr : cells.tet_cell.data();
        v.trilinear_tets = v.tet_cell ? v.num_tets : static_cast<int32_t>(cells.num_cells) * m_tets_per_cell;
    }
    v.faces = m_faces.data();
    v.face_adjacent = m_face_adjacent.data();
    v.num_faces = static_cast<int32_t>(m_faces.size());
    v.nodes = m_wide_nodes.data();
    v.num_nodes = static_cast<int32_t>(m_wide_nodes.size());
    v.bounds_lo = m_lo;
    v.bounds_hi = m_hi;
    v.scale = m_scale;
    v.convex = !m_faces.empty() && m_final_faces == static_cast<int64_t>(m_faces.size());
    return v;
}

void PreparedMesh::tet_vertices(int64_t render_tet, int32_t ids[4]) const {
    const int32_t* tet = &m_mesh.tets()[4 * static_cast<size_t>(mesh_tet(render_tet))];
    for (int k = 0; k < 4; ++k) ids[k] = m_point_to_vertex[tet[k]];
}

int32_t PreparedMesh::locate(const Vec3d& point, int threads) const {
    const MeshReport& report = m_mesh.report();
    const Vec3d& lo = report.bounds_min;
    const Vec3d& hi = report.bounds_max;
    if (point.x < lo.x || point.y < lo.y || point.z < lo.z || point.x > hi.x || point.y > hi.y || point.z > hi.z)
        return -1;
    const std::vector<double>& points = m_mesh.points();
    const UninitializedVector<int32_t>& tets = m_mesh.tets();
    // Best = largest smallest barycentric coordinate (the most interior tet).
    std::mutex best_mutex;
    double best_score = -1e-9;
    int32_t best = -1;
    parallel_for(m_mesh.num_tets(), threads, 1 << 16, [&](int64_t begin, int64_t end) {
        double local_score = -1e-9;
        int32_t local = -1;
        for (int64_t t = begin; t < end; ++t) {
            const double* p[4];
            for (int i = 0; i < 4; ++i) p[i] = &points[3 * tets[4 * t + i]];
            bool outside = false;
            for (int a = 0; a < 3 && !outside; ++a) {
                const double mn = std::min({p[0][a], p[1][a], p[2][a], p[3][a]});
                const double mx = std::max({p[0][a], p[1][a], p[2][a], p[3][a]});
                const double q = a == 0 ? point.x : (a == 1 ? point.y : point.z);
                outside = q < mn || q > mx;
            }
            if (outside) continue;
            const double total = tet_det(p[0], p[1], p[2], p[3]);
            if (!(total > 0.0)) continue;
            const double x[3] = {point.x, point.y, point.z};
            double score = 1.0;
            for (int i = 0; i < 4; ++i) {
                const double* q[4] = {p[0], p[1], p[2], p[3]};
                q[i] = x;
                score = std::min(score, tet_det(q[0], q[1], q[2], q[3]) / total);
            }
            if (score > local_score) {
                local_score = score;
                local = static_cast<int32_t>(t);
            }
        }
        std::lock_guard<std::mutex> lock(best_mutex);
        if (local >= 0 && (local_score > best_score || (local_score == best_score && local < best))) {
            best_score = local_score;
            best = local;
        }
    });
    return best < 0 ? -1 : render_tet(best);
}

size_t PreparedMesh::memory_bytes() {
    size_t bytes = m_mesh.memory_bytes() + (m_next.size() + m_vertex_xor.size()) * sizeof(int32_t) +
                   m_positions.size() * sizeof(Vec3f) +
                   m_faces.size() * sizeof(BoundaryFace) + m_wide_nodes.size() * sizeof(BvhWideNode) +
                   (m_face_adjacent.size() + m_tet_order.size() + m_vertex_order.size() + m_tet_rank.size() +
                    m_point_to_vertex.size()) * sizeof(int32_t);
    std::lock_guard<std::mutex> lock(m_field_mutex);
    for (const auto& field : m_fields)
        bytes += field.second->verts.size() * sizeof(Vec4f) + field.second->cells.size() * sizeof(float) +
                 field.second->cell_bubble.size() * sizeof(Vec4f) +
                 (field.second->grads_owner ? field.second->grads_owner->size() * sizeof(Vec3f) : 0);
    return bytes;
}

double PreparedMesh::bytes_per_tet() {
    // One field as a frame reads it: its vertices, and its gradients once built;
    // a grid's trilinear cells add their coefficients.
    bool gradients = false;
    {
        std::lock_guard<std::mutex> lock(m_field_mutex);
        for (const auto& field : m_fields) gradients = gradients || field.second->grads_owner != nullptr;
    }
    const double m = std::max<double>(1.0, static_cast<double>(m_vertex_xor.size()));
    const double bytes = static_cast<double>(m_next.size() + m_vertex_xor.size()) * sizeof(int32_t) +
                         static_cast<double>(m_positions.size()) * (sizeof(Vec4f) + (gradients ? sizeof(Vec3f) : 0)) +
                         static_cast<double>(m_faces.size()) * (sizeof(BoundaryFace) + 3 * sizeof(int32_t)) +
                         static_cast<double>(m_wide_nodes.size()) * sizeof(BvhWideNode) +
                         static_cast<double>(m_mesh.grid_cells().num_cells) * sizeof(Vec4f) +
                         static_cast<double>(m_mesh.grid_cells().tet_cell.size()) * sizeof(int32_t);
    return bytes / m;
}

}  // namespace tetvol
