// SPDX-License-Identifier: GPL-3.0-or-later
//
// tetvol._core.Scene: volumes placed by affine transforms (scene/scene.h).
#include <memory>
#include <string>

#include "../src/scene/scene.h"
#include "convert.h"

namespace tetvol::bindings {

namespace {

// A volume's media as the core takes them (the checks of each are the core's).
struct Media {
    TransferFunction tf;
    Isosurfaces iso;
    Emission emission;
};

Media media_from(const std::shared_ptr<PreparedMesh>& mesh, DoubleArray tf_points, DoubleArray iso_values,
                 DoubleArray iso_rgba, const std::string& emission_field, DoubleArray emission_points,
                 std::shared_ptr<PreparedField> emission_values) {
    require_shape(tf_points, "tf points", {-1, 5});
    require_shape(iso_values, "isovalues", {-1});
    require_shape(iso_rgba, "isosurface colours", {iso_values.shape(0), 4});
    require_shape(emission_points, "emission points", {-1, 5});
    Media m{TransferFunction(tf_points.data(), tf_points.shape(0)),
            Isosurfaces(iso_values.data(), iso_rgba.data(), iso_values.shape(0)), Emission()};
    if (emission_points.shape(0) > 0) {
        m.emission.field = emission_field;
        m.emission.radiance = TransferFunction(emission_points.data(), emission_points.shape(0));
        if (emission_values) {  // prepared by this mesh's prepare_values: the scene checks it is
            m.emission.values = std::move(emission_values);
            m.emission.values_mesh = mesh.get();
        }
    }
    return m;
}

}  // namespace

void bind_scene(py::module_& mod) {
    py::class_<Scene>(mod, "Scene")
        .def(py::init<>())
        .def("add", [](Scene& scene, std::shared_ptr<PreparedMesh> mesh, const std::string& field,
                       DoubleArray tf_points, DoubleArray iso_values, DoubleArray iso_rgba, DoubleArray transform,
                       const std::string& emission_field, DoubleArray emission_points,
                       std::shared_ptr<PreparedField> emission_values) {
            Media m = media_from(mesh, tf_points, iso_values, iso_rgba, emission_field, emission_points,
                                 std::move(emission_values));
            return scene.add(std::move(mesh), field, std::move(m.tf), std::move(m.iso), affine_from(transform),
                             std::move(m.emission));
        }, py::arg("mesh"), py::arg("field"), py::arg("tf_points"), py::arg("iso_values"), py::arg("iso_rgba"),
           py::arg("transform"), py::arg("emission_field"), py::arg("emission_points"),
           py::arg("emission_values") = nullptr)
        .def("add_instances", [](Scene& scene, std::shared_ptr<PreparedMesh> mesh, const std::string& field,
                                 DoubleArray tf_points, DoubleArray iso_values, DoubleArray iso_rgba,
                                 DoubleArray transforms, const std::string& emission_field,
                                 DoubleArray emission_points, std::shared_ptr<PreparedField> emission_values) {
            require_shape(transforms, "transforms", {-1, 4, 4});
            const Media m = media_from(mesh, tf_points, iso_values, iso_rgba, emission_field, emission_points,
                                       std::move(emission_values));
            return scene.add_instances(std::move(mesh), field, m.tf, m.iso, transforms.data(), transforms.shape(0),
                                       m.emission);
        }, py::arg("mesh"), py::arg("field"), py::arg("tf_points"), py::arg("iso_values"), py::arg("iso_rgba"),
           py::arg("transforms"), py::arg("emission_field"), py::arg("emission_points"),
           py::arg("emission_values") = nullptr)
        .def("__len__", &Scene::size);
}

}  // namespace tetvol::bindings
