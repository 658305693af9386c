// SPDX-License-Identifier: GPL-3.0-or-later
//
// A mesh ready to render: it owns the validated TetMesh and its render-time
// arrays (kernels/mesh_view.h): geometry built once per mesh, vertex records
// and gradients once per field, and a field's copy in GPU memory once a CUDA
// frame asks for it. Scenes share one PreparedMesh between all the volumes
// that show it.
//
// Geometry: positions in the mesh's local frame, in float: relative to the
// mesh centre and scaled by the power of two that brings the bounding box's
// diagonal into [1, 2), so that no mesh, however small or large, leaves the
// float range in the walk's products (and, the scaling being exact, any
// other mesh walks bit for bit as it would unscaled); tets reordered
// along a Morton curve of their centroids and vertices renumbered by first
// use, so neighbouring rays and consecutive steps touch nearby memory; the
// boundary faces and their BVH.
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "../common/affine.h"
#include "../common/uninitialized_vector.h"
#include "../cuda/device_mesh.h"
#include "../kernels/mesh_view.h"
#include "../mesh/tet_mesh.h"

namespace tetvol {

struct PreparedField {
    // The field is stored as (value - value_offset) * value_scale, in float.
    UninitializedVector<Vec4f> verts;  // local position, the stored scalar (0 for a cell field)
    UninitializedVector<float> cells;  // a cell field: per render tet, the stored value; else empty
    // A grid's trilinear interpolant (TetMesh::grid_cells): per cell, the
    // coefficients of xy, yz, xz and xyz in its parity frame (kernels/trilinear_segment.h),
    // times value_scale; else empty.
    UninitializedVector<Vec4f> cell_bubble;
    // Green–Gauss vertex gradients, scaled (only their directions matter):
    // built the first time a frame shades isosurfaces with smooth normals,
    // the only reader, so a field rendered as a volume alone never holds
    // them. Published once, never changed after.
    std::atomic<const UninitializedVector<Vec3f>*> grads{nullptr};
    std::unique_ptr<const UninitializedVector<Vec3f>> grads_owner;
    // The mid-range of the values where it is more than twice their
    // spread (else 0), and a power of two, 1 unless the values less the
    // offset would leave the float range (or lose their precision below it);
    // the frame maps transfer-function and isosurface values alike.
    double value_offset = 0.0;
    double value_scale = 1.0;
    double min_value = 0.0, max_value = 0.0;
    double seconds = 0.0;
};

struct GeometryOptions {
    bool reorder = true;     // Morton order of tets, first-use order of vertices
    bool conforming = false; // the maker guarantees no hanging faces (a grid's split): nothing to count
    int threads = 0;
    // Called on the constructing thread between the stages with the fraction
    // built (0 to 1); returning true stops the build with ErrorKind::Cancelled.
    std::function<bool(double)> progress;
};

class PreparedMesh {
public:
    PreparedMesh(std::unique_ptr<TetMesh> mesh, const GeometryOptions& options);

    const TetMesh& mesh() const { return *m_owned; }
    // The mesh's face adjacency (TetMesh::neighbors), rebuilt from the render
    // topology: the mesh gives its own copy up once this one is built.
    std::vector<int32_t> mesh_neighbors(int threads) const;

    // Builds (once) and returns the per-field data; with_gradients: its
    // vertex gradients too. seconds (if given) receives the time this call
    // spent building, 0 when everything asked for was there.
    const PreparedField& field(const std::string& name, int threads, bool with_gradients = false,
                               double* seconds = nullptr);
    MeshView view(const PreparedField& field) const;
    // Per-point values (one per point of mesh(), in its order) prepared as a field is, but not kept
    // by the mesh: a light cache that changes with the lights (Emission::values). Raises
    // Error(InvalidArgument) for the wrong count and Error(NonFinite) naming a value that is not.
    std::shared_ptr<const PreparedField> prepare_values(const std::vector<double>& values, int threads) const;

    // The field's arrays in GPU memory (`view` is the host view of `field`),
    // uploaded on first use; uploaded_seconds is the upload's time, 0 when
    // cached. Raises Error(Device) where the GPU cannot take them.
    const DeviceMesh& device_field(const std::string& name, const MeshView& view, double& uploaded_seconds,
                                   size_t& device_bytes);

    // Render vertex indices of a render tet, in the mesh's positive order.
    void tet_vertices(int64_t render_tet, int32_t ids[4]) const;

    // Render tet holding `point` (world coordinates), or -1.
    int32_t locate(const Vec3d& point, int threads) const;

    const Vec3d& origin() const { return m_origin; }
    // Object coordinates to the local frame of the render arrays.
    Affine3d local_from_object() const;
    double geometry_seconds() const { return m_seconds; }
    int64_t hanging_faces() const { return m_hanging_faces; }
    // Boundary faces a ray cannot re-enter the mesh after leaving through.
    int64_t final_faces() const { return m_final_faces; }
    // Render-time bytes per tet: topology, per-vertex data of one field,
    // boundary faces and BVH nodes, divided by the number of tets.
    double bytes_per_tet();
    // Everything this mesh holds in host memory: the validated mesh, the render
    // arrays and the fields prepared so far.
    size_t memory_bytes();

    int64_t num_tets() const { return static_cast<int64_t>(m_vertex_xor.size()); }
    int64_t num_verts() const { return static_cast<int64_t>(m_positions.size()); }
    // Render tet -> mesh tet, and back (the identity without reordering).
    int32_t mesh_tet(int64_t render) const {
        return m_tet_order.empty() ? static_cast<int32_t>(render) : m_tet_order[render];
    }
    int32_t render_tet(int64_t mesh) const { return m_tet_rank.empty() ? static_cast<int32_t>(mesh) : m_tet_rank[mesh]; }
    const UninitializedVector<int32_t>& vertex_order() const { return m_vertex_order; }  // render vertex -> mesh point

private:
    const PreparedField& cell_field(const std::string& name, int threads, bool with_gradients, double* seconds);
    // A point field's render records (and a grid's cell coefficients) from per-point values.
    std::unique_ptr<PreparedField> build_point_field(const std::vector<double>& values, int threads) const;
    void build_cell_bubble(const std::vector<double>& values, double scale, int threads,
                           UninitializedVector<Vec4f>& out) const;
    void link_boundary_faces(int threads);
    void count_hanging_faces(int threads);
    void mark_final_boundary_faces(int threads);

    std::unique_ptr<TetMesh> m_owned;
    const TetMesh& m_mesh;
    Vec3d m_origin{0, 0, 0};
    double m_unit = 1.0;  // local = (object - origin) * m_unit
    Vec3f m_lo{0, 0, 0}, m_hi{0, 0, 0};
    float m_scale = 1.0f;
    UninitializedVector<int32_t> m_next;        // 4 per render tet, by slot (kernels/mesh_view.h)
    UninitializedVector<int32_t> m_vertex_xor;  // 1 per render tet
    UninitializedVector<Vec3f> m_positions;
    UninitializedVector<BoundaryFace> m_faces;
    UninitializedVector<BvhNode> m_nodes;           // the binary BVH, for the final faces' pass only
    UninitializedVector<BvhWideNode> m_wide_nodes;  // the BVH the walk's entry queries read
    UninitializedVector<int32_t> m_face_adjacent;  // 3 per boundary face
    std::vector<int32_t> m_tet_order;
    UninitializedVector<int32_t> m_vertex_order;
    std::vector<int32_t> m_tet_rank;          // mesh tet -> render tet
    UninitializedVector<int32_t> m_point_to_vertex;  // mesh point -> render vertex, -1 if unused
    int32_t m_tets_per_cell = 0;             // grid-cell meshes: tets per cell (render order is the mesh's)
    int64_t m_hanging_faces = 0;
    int64_t m_final_faces = 0;
    double m_seconds = 0.0;
    std::mutex m_field_mutex;
    std::map<std::string, std::unique_ptr<PreparedField>> m_fields;
    std::mutex m_device_mutex;
    std::map<std::string, std::pair<DeviceMeshPtr, bool>> m_device;  // field -> (arrays, with gradients)
};

}  // namespace tetvol
