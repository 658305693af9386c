// SPDX-License-Identifier: GPL-3.0-or-later
//
// What a frame renders: volumes, each a mesh (shared, in its own frame) with
// the field it shows, a transfer function, isosurfaces and an object-to-world
// map. Adding a volume validates it; the frame (render/frame.h) then reads the
// scene as it is.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "../common/affine.h"
#include "../kernels/render_ray.h"
#include "../render/prepared_mesh.h"

namespace tetvol {

// The float arrays a frame's kernels read for one transfer function and one
// set of isosurfaces, with the field's value scale applied (see
// PreparedField::value_scale).
struct ShadingTables {
    std::vector<float> tf_values;
    std::vector<Vec4f> tf_rgbt;
    std::vector<float> tf_inv_width;
    std::vector<float> iso_values;
    std::vector<Vec4f> iso_color_opacity;

    TfView tf() const;
    IsoView iso() const;
};

// Control points (value, r, g, b, extinction), values non-decreasing (equal
// neighbours make a jump); empty: no volume, isosurfaces only. Values are
// finite (any double: the frame scales them with the field), colours in
// [0, 3e38] (what float holds), extinctions >= 0.
class TransferFunction {
public:
    TransferFunction() = default;
    // points: n * 5. Raises Error(InvalidArgument) naming the point.
    TransferFunction(const double* points, int64_t n);

    bool empty() const { return m_points.empty(); }
    int32_t size() const { return static_cast<int32_t>(m_points.size() / 5); }
    const std::vector<double>& points() const { return m_points; }

private:
    std::vector<double> m_points;
};

// Isosurfaces: value, then colour and opacity (r, g, b, opacity), sorted by
// value. The values and colours are checked where they are made (the Python
// Isosurface); here they are only sorted.
class Isosurfaces {
public:
    Isosurfaces() = default;
    // values: n; rgba: n * 4.
    Isosurfaces(const double* values, const double* rgba, int64_t n);

    int32_t size() const { return static_cast<int32_t>(m_values.size()); }
    const std::vector<double>& values() const { return m_values; }
    // a's surfaces and b's, sorted by value (a's first where values tie).
    static Isosurfaces concatenate(const Isosurfaces& a, const Isosurfaces& b);
    const std::vector<Vec4f>& color_opacity() const { return m_color_opacity; }

private:
    std::vector<double> m_values;
    std::vector<Vec4f> m_color_opacity;
};

// The tables of tf and isosurfaces for a field whose values the renderer
// stores as (value - value_offset) * value_scale (PreparedField), extinctions
// times extinction_scale.
// Extinctions above max_extinction are opaque for every purpose in the volume
// at hand and are clamped to it, so that no product with a length overflows
// (see volume_extinction_cap).
ShadingTables make_tables(const TransferFunction& tf, const Isosurfaces& isosurfaces, double value_offset,
                          double value_scale, double max_extinction, double extinction_scale = 1.0);

// The extinction beyond which a volume of world size `size` (its bounding
// box's diagonal) is opaque for every purpose: an optical depth of 1e30 over
// the whole volume, still 1e23 over a ten-millionth of it, the float
// resolution of its positions; at most 1e37 (float's range, with room).
// Rounded down to a power of two, so that volumes of about one size (the
// instances of a scene) share their tables.
double volume_extinction_cap(double size);

// Light of its own from a second point field of the volume's mesh: control
// points (value, r, g, b) of radiance per unit length, piecewise linear in that
// field and held at the ends (kernels/emission_integral.h). Kept as a transfer
// function of zero extinction, so the frame builds its table the same way.
struct Emission {
    std::string field;
    TransferFunction radiance;   // empty: none
    // The field's values given rather than read from the mesh: prepared for the volume's mesh by
    // PreparedMesh::prepare_values (a light cache, which changes with the lights while the mesh
    // stays); `field` then only names it. Null: the mesh's point field `field`.
    std::shared_ptr<const PreparedField> values;
    const PreparedMesh* values_mesh = nullptr;  // the mesh `values` was prepared for
};

struct SceneVolume {
    std::shared_ptr<PreparedMesh> mesh;
    std::string field;
    TransferFunction tf;
    Isosurfaces isosurfaces;
    Emission emission;
    Affine3d object_to_world;
    Affine3d world_to_object;
};

class Scene {
public:
    // Adds a volume and returns its index. object_to_world: the 3 x 4 rows of
    // an affine map (finite, invertible). Raises Error naming what is wrong.
    int32_t add(std::shared_ptr<PreparedMesh> mesh, const std::string& field, TransferFunction tf,
                Isosurfaces isosurfaces, const Affine3d& object_to_world, Emission emission = {});

    // Adds `count` instances of one volume, placed by the 4 x 4 object-to-world
    // matrices (row-major, count * 16 doubles); returns the first one's index.
    // Raises Error naming the instance whose map is bad; the scene is then unchanged.
    int32_t add_instances(std::shared_ptr<PreparedMesh> mesh, const std::string& field, const TransferFunction& tf,
                          const Isosurfaces& isosurfaces, const double* matrices, int64_t count,
                          const Emission& emission = {});

    const std::vector<SceneVolume>& volumes() const { return m_volumes; }
    int32_t size() const { return static_cast<int32_t>(m_volumes.size()); }

private:
    std::vector<SceneVolume> m_volumes;
};

}  // namespace tetvol
