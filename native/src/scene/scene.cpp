// SPDX-License-Identifier: GPL-3.0-or-later
#include "scene.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>

#include "../common/errors.h"

namespace tetvol {

namespace {

// A value for the float kernels: scaled, and clamped to the float range (a
// control value beyond every float lies beyond all the data, which the scale
// keeps in range).
float to_kernel_float(double x) {
    constexpr double kLargest = 3.0e38;
    return static_cast<float>(x > kLargest ? kLargest : (x < -kLargest ? -kLargest : x));
}

}  // namespace

TransferFunction::TransferFunction(const double* points, int64_t n) : m_points(points, points + 5 * n) {
    for (int64_t i = 0; i < n; ++i) {
        double* p = &m_points[5 * i];
        if (!std::isfinite(p[0]))
            fail(ErrorKind::InvalidArgument, "transfer function point ", i, ": value ", p[0], " is not finite");
        if (i > 0 && p[0] < p[-5])
            fail(ErrorKind::InvalidArgument, "transfer function point ", i, ": values must not decrease (", p[-5],
                 " then ", p[0], ")");
        for (int c = 1; c < 4; ++c)
            if (!(p[c] >= 0.0) || !(p[c] <= 3.0e38))
                fail(ErrorKind::InvalidArgument, "transfer function point ", i, ": colour ", p[c],
                     " must be a number in [0, 3e38]");
        if (!(p[4] >= 0.0))
            fail(ErrorKind::InvalidArgument, "transfer function point ", i, ": extinction ", p[4],
                 " must be a number >= 0");
    }
}

Isosurfaces::Isosurfaces(const double* values, const double* rgba, int64_t n) {
    std::vector<int64_t> order(static_cast<size_t>(n));
    std::iota(order.begin(), order.end(), int64_t(0));
    std::stable_sort(order.begin(), order.end(), [&](int64_t a, int64_t b) { return values[a] < values[b]; });
    for (int64_t i : order) {
        m_values.push_back(values[i]);
        const double* c = rgba + 4 * i;
        m_color_opacity.push_back(Vec4f{static_cast<float>(c[0]), static_cast<float>(c[1]), static_cast<float>(c[2]),
                                        static_cast<float>(c[3])});
    }
}

double volume_extinction_cap(double size) {
    const double cap = std::min(size > 0.0 && std::isfinite(size) ? 1e30 / size : 1e30, 1e37);
    return std::exp2(std::floor(std::log2(cap)));
}

Isosurfaces Isosurfaces::concatenate(const Isosurfaces& a, const Isosurfaces& b) {
    std::vector<double> values(a.m_values), rgba;
    values.insert(values.end(), b.m_values.begin(), b.m_values.end());
    for (const Isosurfaces* s : {&a, &b})
        for (const Vec4f& c : s->m_color_opacity) rgba.insert(rgba.end(), {c.x, c.y, c.z, c.w});
    return Isosurfaces(values.data(), rgba.data(), static_cast<int64_t>(values.size()));
}

ShadingTables make_tables(const TransferFunction& tf, const Isosurfaces& isosurfaces, double value_offset,
                          double value_scale, double max_extinction, double extinction_scale) {
    ShadingTables t;
    const int32_t k = tf.size();
    const std::vector<double>& points = tf.points();
    for (int32_t i = 0; i < k; ++i) {
        const double* p = &points[5 * i];
        t.tf_values.push_back(to_kernel_float((p[0] - value_offset) * value_scale));
        t.tf_rgbt.push_back(Vec4f{static_cast<float>(p[1]), static_cast<float>(p[2]), static_cast<float>(p[3]),
                                  static_cast<float>(std::min(p[4] * extinction_scale, max_extinction))});
    }
    // Rounding to float can make distinct values equal (a jump) but never
    // reverse them.
    for (int32_t i = 0; i + 1 < k; ++i) {
        const float w = t.tf_values[i + 1] - t.tf_values[i];
        t.tf_inv_width.push_back(w > 0.0f ? 1.0f / w : 0.0f);
    }
    for (int32_t i = 0; i < isosurfaces.size(); ++i) {
        t.iso_values.push_back(to_kernel_float((isosurfaces.values()[i] - value_offset) * value_scale));
        t.iso_color_opacity.push_back(isosurfaces.color_opacity()[i]);
    }
    return t;
}

TfView ShadingTables::tf() const {
    TfView v;
    v.n = static_cast<int32_t>(tf_values.size());
    v.values = tf_values.data();
    v.rgbt = tf_rgbt.data();
    v.inv_width = tf_inv_width.data();
    return v;
}

IsoView ShadingTables::iso() const {
    IsoView v;
    v.n = static_cast<int32_t>(iso_values.size());
    v.values = iso_values.data();
    v.color_opacity = iso_color_opacity.data();
    return v;
}

namespace {

// What a volume's mesh, field, media and isosurfaces must satisfy, whatever its placement.
void check_media(const std::shared_ptr<PreparedMesh>& mesh, const std::string& field, const TransferFunction& tf,
                 const Isosurfaces& isosurfaces, const Emission& emission) {
    if (!mesh) fail(ErrorKind::InvalidArgument, "scene volume: no mesh");
    const bool cells = mesh->mesh().require_field(field);  // raises, naming the fields the mesh has
    if (cells && isosurfaces.size() > 0)
        fail(ErrorKind::InvalidArgument, "field '", field, "' is cell data (constant in each tet, jumping at faces): "
             "it has no isosurfaces; average it to the points (TetMesh.cell_data_to_points, or "
             "tetvol.load(..., cell_data=\"points\")) for those");
    if (!emission.radiance.empty()) {
        if (tf.empty())
            fail(ErrorKind::InvalidArgument, "an emission field needs a transfer function on '", field,
                 "' (its extinction; one of zero extinction for light alone)");
        if (emission.values) {
            if (emission.values_mesh != mesh.get())
                fail(ErrorKind::InvalidArgument, "emission '", emission.field, "': its values were prepared for "
                     "another mesh than the volume's");
        } else if (mesh->mesh().require_field(emission.field)) {
            fail(ErrorKind::InvalidArgument, "emission field '", emission.field, "' is cell data: an emission field "
                 "is a point field (average it to the points with TetMesh.cell_data_to_points)");
        }
        if (cells)
            fail(ErrorKind::InvalidArgument, "field '", field, "' is cell data: a volume with an emission field "
                 "renders point fields only (average it to the points with TetMesh.cell_data_to_points)");
    }
}

// An object-to-world map a volume can be placed by: the one rule of affine maps (common/affine.h).
void check_placement(const Affine3d& object_to_world) {
    double rows[16] = {0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1};
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 4; ++c) rows[4 * r + c] = object_to_world.m[r][c];
    checked_affine(rows, "scene volume transform");
}

}  // namespace

int32_t Scene::add(std::shared_ptr<PreparedMesh> mesh, const std::string& field, TransferFunction tf,
                   Isosurfaces isosurfaces, const Affine3d& object_to_world, Emission emission) {
    check_media(mesh, field, tf, isosurfaces, emission);
    check_placement(object_to_world);
    m_volumes.push_back(SceneVolume{std::move(mesh), field, std::move(tf), std::move(isosurfaces),
                                    std::move(emission), object_to_world, inverse(object_to_world)});
    return static_cast<int32_t>(m_volumes.size() - 1);
}

int32_t Scene::add_instances(std::shared_ptr<PreparedMesh> mesh, const std::string& field, const TransferFunction& tf,
                             const Isosurfaces& isosurfaces, const double* matrices, int64_t count,
                             const Emission& emission) {
    check_media(mesh, field, tf, isosurfaces, emission);
    if (count < 0 || static_cast<int64_t>(m_volumes.size()) + count > std::numeric_limits<int32_t>::max())
        fail(ErrorKind::InvalidArgument, "a scene holds fewer than 2^31 volumes; ", count, " more were asked for");
    // All maps are checked before any volume is added, so a bad one leaves the scene as it was.
    std::vector<Affine3d> maps(static_cast<size_t>(count));
    for (int64_t k = 0; k < count; ++k) {
        try {
            maps[static_cast<size_t>(k)] = checked_affine(matrices + 16 * k, "transform");
        } catch (const Error& e) {
            fail(e.kind(), "instance ", k, ": ", e.what());
        }
    }
    const int32_t first = static_cast<int32_t>(m_volumes.size());
    m_volumes.reserve(m_volumes.size() + static_cast<size_t>(count));
    for (const Affine3d& m : maps)
        m_volumes.push_back(SceneVolume{mesh, field, tf, isosurfaces, emission, m, inverse(m)});
    return first;
}

}  // namespace tetvol
