// SPDX-License-Identifier: GPL-3.0-or-later
//
// The owning tetrahedral mesh: validated input arrays, the fixes applied to
// them (merged duplicate points, re-oriented tets) and the face adjacency.
//
// Construction validates everything the renderer relies on, so kernels can
// assume valid input: finite coordinates and scalars, indices in range, four
// distinct vertices per tet, at most two tets per face. What can be handled is
// handled and counted in MeshReport; what cannot raises tetvol::Error.
#pragma once

#include <cstdint>
#include <functional>
#include <map>
#include <mutex>
#include <string>
#include <vector>

#include "../common/field_list.h"
#include "../common/uninitialized_vector.h"
#include "../common/vec.h"

namespace tetvol {

// What construction found and did, each field once (common/field_list.h): the bindings export them
// by name.
#define TETVOL_MESH_REPORT(X)                                                                              \
    X(int64_t, num_points, 0, false)                                                                      \
    X(int64_t, num_tets, 0, false)                                                                        \
    X(int64_t, used_points, 0, false) /* points referenced by at least one tet */                         \
    X(int64_t, duplicate_points, 0, false) /* same position and values as an earlier point: merged */     \
    X(int64_t, conflicting_duplicates, 0, false) /* same position, different values: kept apart */        \
    X(int64_t, collapsed_tets, 0, false) /* tets left with a repeated vertex by merging: dropped */        \
    X(int64_t, zero_volume_tets, 0, false) /* flat within rounding; zero weight in gradients */            \
    X(int64_t, removed_flat_tets, 0, false) /* flat tets lying in the boundary surface: dropped */         \
    X(int64_t, sliver_tets, 0, false) /* quality below 1e-4 (not flat) */                                 \
    X(int64_t, inverted_tets, 0, false) /* negative orientation: two vertices swapped */                  \
    X(int64_t, interior_faces, 0, false)                                                                  \
    X(int64_t, boundary_faces, 0, false)                                                                  \
    X(int64_t, hanging_faces, 0, false) /* boundary faces lying against another boundary face */          \
    X(int64_t, inconsistent_neighbors, 0, false) /* adjacent tets that overlap (both orient the face alike) */ \
    X(int64_t, components, 0, false) /* face-connected components */                                      \
    X(double, min_quality, 0.0, false) /* 6*sqrt(2)*V / Lmax^3: 1 for a regular tet */                    \
    X(Vec3d, bounds_min, (Vec3d{0, 0, 0}), false)                                                         \
    X(Vec3d, bounds_max, (Vec3d{0, 0, 0}), false)

struct MeshReport {
    TETVOL_DECLARE_FIELDS(TETVOL_MESH_REPORT)
    TETVOL_VISIT_FIELDS(TETVOL_MESH_REPORT)
};

struct MeshOptions {
    int threads = 0;  // 0: one per hardware thread; see resolve_thread_count (common/parallel.h)
    // Cancellation: called on the constructing thread about every 50 ms while
    // the mesh is built; returning true stops construction with
    // Error(Cancelled). Empty: never asked.
    std::function<bool()> poll;
    // For tests only: duplicate detection groups points by 64-bit hashes and
    // checks the groups; fewer bits make collisions common, to exercise
    // their handling. The result does not depend on it.
    int duplicate_hash_bits = 64;
};

class Canceller;

// Vertex gradients of one field that their maker leaves to be computed on
// first use (isosurface shading reads them, a volume rendered alone never
// does): grid_to_tets keeps what its scatter needs, `bytes` of it, freed once
// they are computed.
struct LazyGradients {
    std::string field;
    std::function<UninitializedVector<double>(int threads)> compute;
    size_t bytes = 0;
};

// Tets cut from the cells of a regular grid whose field is to be rendered as
// the grid's own trilinear interpolant (kernels/trilinear_segment.h). Either
// tets [0, num_cells * tets_per_cell) come in runs of tets_per_cell per cell,
// the vertices of each run being that cell's corners (the full split), or
// tet_cell gives each tet its cell, num_cells for a tet in no trilinear cell
// (linear), and cell_points each cell's eight corners by parity (a mesh whose
// trilinear cells are scattered among coarser tets). Point p's grid node has
// the parity p & 7, bits (i & 1) << 2 | (j & 1) << 1 | (k & 1): its corner in
// the parity frame of every cell it belongs to. (Points no tet uses fill the
// numbering; render vertices keep it.)
struct GridCells {
    int32_t tets_per_cell = 0;          // runs of this many tets per cell; 0: tet_cell, or none
    int64_t num_cells = 0;
    UninitializedVector<int32_t> tet_cell;     // per tet, its cell or num_cells (linear); empty with runs
    UninitializedVector<int32_t> cell_points;  // 8 per cell: cell_points[8 c + parity]; empty with runs
    bool trilinear() const { return tets_per_cell > 0 || !tet_cell.empty(); }
    // The cell whose interpolant tet t renders, or -1 where it is linear.
    int64_t cell_of(int64_t tet) const;
    // The cells' corners' points, 8 per cell by parity, into out (8 * num_cells), from the tets where
    // they come in runs.
    void corner_points(const UninitializedVector<int32_t>& tets, int32_t* out) const;
};

// A mesh whose maker guarantees everything construction would check or fix
// (grid_to_tets builds one from a grid's structure): positively oriented tets
// of distinct, used vertices, their face references and sorted boundary, and
// a report that says so.
struct TetMeshParts {
    std::vector<double> points;
    UninitializedVector<int32_t> tets;
    // Face references across each tet's faces; or, where render_vertex_xor is
    // given, already the render topology of a mesh that keeps its numbering
    // (kernels/mesh_view.h: per tet, by the rank of the opposite vertex, the
    // tet beyond or kNoNeighbor), render_vertex_xor holding each tet's XOR of
    // its vertices: PreparedMesh then takes both as they are.
    UninitializedVector<int32_t> neighbors;
    UninitializedVector<int32_t> render_vertex_xor;
    std::vector<int32_t> boundary;
    std::map<std::string, std::vector<double>> fields;
    std::map<std::string, UninitializedVector<double>> gradients;
    MeshReport report;
    GridCells grid_cells;
    LazyGradients lazy_gradients;
};

class TetMesh {
public:
    // points: n*3 doubles; tets: m*4 vertex indices (any integer width, passed
    // as int64); fields: name -> n values.
    // gradients: optional name -> n*3 vertex gradients that replace the
    // Green–Gauss estimate over this mesh for that field (for a mesh cut from a
    // larger grid, whose gradients should not see the cut).
    // cell_fields: name -> m values, one per input tet (constant inside it);
    // they follow the tets construction keeps. A name is a point field or a
    // cell field, not both.
    TetMesh(std::vector<double> points, const int64_t* tets, int64_t num_tets,
            std::map<std::string, std::vector<double>> fields, const MeshOptions& options,
            std::map<std::string, UninitializedVector<double>> gradients = {},
            std::map<std::string, std::vector<double>> cell_fields = {});

    // Takes parts as they are (see TetMeshParts); construction_seconds: the maker's time.
    TetMesh(TetMeshParts parts, double construction_seconds);

    int64_t num_points() const { return static_cast<int64_t>(m_points.size() / 3); }
    int64_t num_tets() const { return static_cast<int64_t>(m_tets.size() / 4); }
    const std::vector<double>& points() const { return m_points; }
    const UninitializedVector<int32_t>& tets() const { return m_tets; }
    // neighbors()[4*t + k]: face reference across face k of tet t, or kNoNeighbor.
    // Held until the render arrays are built from it (PreparedMesh, which
    // holds the same adjacency in its own form and can give it back): it is
    // released, or taken to be rewritten in place.
    // (Where the maker gave the render topology, TetMeshParts::render_vertex_xor,
    // neighbors() is in that form until PreparedMesh takes it.)
    const UninitializedVector<int32_t>& neighbors() const { return m_neighbors; }
    bool neighbors_in_render_form() const { return !m_render_vertex_xor.empty(); }
    const UninitializedVector<int32_t>& render_vertex_xor() const { return m_render_vertex_xor; }
    // Neighbours given in the render form back to face references (for a
    // preparation that renumbers); nothing where they are face references.
    void neighbors_to_face_references(int threads);
    UninitializedVector<int32_t> take_render_vertex_xor() {
        UninitializedVector<int32_t> taken;
        taken.swap(m_render_vertex_xor);
        return taken;
    }
    void release_neighbors() { UninitializedVector<int32_t>().swap(m_neighbors); }
    UninitializedVector<int32_t> take_neighbors() {
        UninitializedVector<int32_t> taken;
        taken.swap(m_neighbors);
        return taken;
    }
    const std::map<std::string, std::vector<double>>& fields() const { return m_fields; }
    // A point field; raises naming the mesh's fields (of both kinds) if there is none of that name.
    const std::vector<double>& field(const std::string& name) const;
    const std::map<std::string, std::vector<double>>& cell_fields() const { return m_cell_fields; }
    // A cell field (one value per tet), or nullptr.
    const std::vector<double>* cell_field(const std::string& name) const;
    // Raises unless `name` is a point or a cell field; returns whether it is a cell field.
    bool require_field(const std::string& name) const;
    // Precomputed vertex gradients of a field, or nullptr; lazy ones (LazyGradients)
    // are computed here on the first call, on `threads`, and kept.
    const UninitializedVector<double>* given_gradients(const std::string& name, int threads = 0) const;
    // A point field's vertex gradients (3 per point): the maker's where given, else the Green–Gauss
    // estimate over this mesh.
    std::vector<double> field_gradients(const std::string& name, int threads = 0) const;
    const MeshReport& report() const { return m_report; }
    MeshReport& report() { return m_report; }
    // Boundary faces as face references (tet << 2 | face), sorted.
    const std::vector<int32_t>& boundary_faces() const { return m_boundary; }
    // The grid cells the tets were cut from, when the field is the grid's trilinear interpolant.
    const GridCells& grid_cells() const { return m_grid_cells; }
    GridCells& grid_cells() { return m_grid_cells; }

    double construction_seconds() const { return m_construction_seconds; }
    // Bytes held by the arrays above (points, tets, adjacency, boundary, fields, gradients).
    size_t memory_bytes() const;

private:
    void validate_points(Canceller& cancel) const;
    void validate_fields(Canceller& cancel) const;
    void validate_cell_fields(int64_t num_tets, Canceller& cancel) const;
    // Moves tet t's cell values to slot `kept` (tets being dropped), and truncates to `count`.
    void move_cell_values(int64_t t, int64_t kept);
    void truncate_cell_values(int64_t count);
    void copy_and_validate_tets(const int64_t* tets, int64_t num_tets, Canceller& cancel);
    void merge_duplicate_points(int threads, int hash_bits, Canceller& cancel);
    void orient_tets(int threads, Canceller& cancel);
    void remove_flat_boundary_tets(int threads, Canceller& cancel);
    void orient_flat_tets(Canceller& cancel);
    void count_components(Canceller& cancel);
    void count_used_points(Canceller& cancel);

    std::vector<double> m_points;
    UninitializedVector<int32_t> m_tets;
    UninitializedVector<int32_t> m_neighbors;
    UninitializedVector<int32_t> m_render_vertex_xor;  // TetMeshParts::render_vertex_xor, until taken
    std::vector<int32_t> m_boundary;
    std::vector<uint8_t> m_flat;  // 1 for zero-volume tets
    std::map<std::string, std::vector<double>> m_fields;
    mutable std::map<std::string, UninitializedVector<double>> m_gradients;  // lazy ones added on first use
    mutable LazyGradients m_lazy_gradients;
    mutable std::mutex m_gradient_mutex;
    std::map<std::string, std::vector<double>> m_cell_fields;
    MeshReport m_report;
    GridCells m_grid_cells;
    double m_construction_seconds = 0.0;
};

// Signed volume times six of a tet in double precision, relative to vertex 0.
double tet_det(const double* p0, const double* p1, const double* p2, const double* p3);

// For each of n point indices (each in [0, num_points)), the first tet (lowest index) that has it
// as a vertex, or -1 where none does: one pass over the tets. The light cache starts the light's
// ray of a point on the medium's boundary just inside one of its tets.
std::vector<int32_t> first_tets_of(const TetMesh& mesh, const int64_t* points, int64_t n, int threads);

}  // namespace tetvol
