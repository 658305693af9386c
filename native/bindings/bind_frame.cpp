// SPDX-License-Identifier: GPL-3.0-or-later
//
// tetvol._core.FrameSettings and render: the frame the core owns
// (render/frame.h), its buffers handed to NumPy, its stats exported by their
// field lists.
#include <pybind11/functional.h>
#include <pybind11/stl.h>

#include <memory>
#include <string>
#include <vector>

#include "../src/render/frame.h"
#include "convert.h"

namespace tetvol::bindings {

namespace {

// A NumPy view of memory owned by the frame's buffers (kept alive by `owner`).
template <typename T>
py::array frame_array(T* data, std::vector<py::ssize_t> shape, py::handle owner) {
    return py::array_t<T>(shape, data, owner);
}

py::dict stats_dict(const FrameResult& r) {
    py::dict d;
    const bool device = r.backend == Backend::Cuda;
    export_fields(r.stats, d, device);
    export_fields(r, d, device);
    return d;
}

// Renders a frame: (rgba, depth, stats). `poll(fraction, tiles, rgba, depth)`
// is called on this thread with the GIL while the frame renders (the arrays
// are the frame's, filled in as far as `tiles` say); a true result cancels.
// Without it the frame still stops for Ctrl-C (a pending KeyboardInterrupt).
py::tuple render_binding(const Scene& scene, const py::dict& camera, int32_t width, int32_t height,
                         const FrameSettings& settings, py::object poll) {
    CameraView cam = camera_from(camera);
    DoubleArray rays;  // a ray list's rays (6 per pixel), held while the frame renders
    if (cam.projection == Projection::Rays) {
        rays = py::cast<DoubleArray>(camera["rays"]);
        require_shape(rays, "camera rays", {static_cast<py::ssize_t>(width) * height, 6});
        cam.rays = rays.data();
    }
    auto buffers = std::make_shared<FrameBuffers>(width, height);
    py::capsule owner(new std::shared_ptr<FrameBuffers>(buffers),
                      [](void* p) { delete static_cast<std::shared_ptr<FrameBuffers>*>(p); });
    py::array rgba = frame_array(buffers->rgba(), {height, width, 4}, owner);
    py::array depth = frame_array(buffers->depth(), {height, width}, owner);
    const FramePoll poll_fn = [&](double fraction, const std::vector<TileRect>& tiles) {
        py::gil_scoped_acquire acquire;
        if (PyErr_CheckSignals() != 0) throw py::error_already_set();
        if (poll.is_none()) return false;
        py::list done;
        for (const TileRect& t : tiles) done.append(py::make_tuple(t.x, t.y, t.width, t.height));
        return py::cast<bool>(poll(fraction, done, rgba, depth));
    };
    FrameResult result;
    {
        py::gil_scoped_release release;
        result = render_frame(scene, cam, settings, *buffers, poll_fn);
    }
    return py::make_tuple(rgba, depth, stats_dict(result));
}

IntegrationMode mode_from(const std::string& mode) {
    if (mode == "preint") return IntegrationMode::PreIntegrated;
    if (mode == "exact") return IntegrationMode::Exact;
    fail(ErrorKind::InvalidArgument, "mode must be 'preint' or 'exact', got '", mode, "'");
}

NormalMode normals_from(const std::string& normals) {
    if (normals == "smooth") return NormalMode::Smooth;
    if (normals == "flat") return NormalMode::Flat;
    fail(ErrorKind::InvalidArgument, "normals must be 'smooth' or 'flat', got '", normals, "'");
}

Backend backend_from(const std::string& backend) {
    if (backend == "auto") return Backend::Auto;
    if (backend == "cpu") return Backend::Cpu;
    if (backend == "cuda") return Backend::Cuda;
    fail(ErrorKind::InvalidArgument, "backend must be 'auto', 'cpu' or 'cuda', got '", backend, "'");
}

}  // namespace

void bind_frame(py::module_& mod) {
    py::class_<FrameSettings>(mod, "FrameSettings")
        .def(py::init<>())
        .def_property("mode", [](const FrameSettings& s) { return s.mode == IntegrationMode::Exact ? "exact" : "preint"; },
                      [](FrameSettings& s, const std::string& v) { s.mode = mode_from(v); })
        .def_readwrite("psi_size", &FrameSettings::psi_size)
        .def_readwrite("thin_polynomial", &FrameSettings::thin_polynomial)
        .def_property("normals", [](const FrameSettings& s) { return s.normals == NormalMode::Flat ? "flat" : "smooth"; },
                      [](FrameSettings& s, const std::string& v) { s.normals = normals_from(v); })
        .def_property("early_termination", [](const FrameSettings& s) -> py::object {
                          if (s.early_termination > 1.0f) return py::none();
                          return py::float_(s.early_termination);
                      },
                      [](FrameSettings& s, py::object v) {  // None: rays run to their end
                          s.early_termination = v.is_none() ? kNoEarlyTermination : py::cast<float>(v);
                      })
        .def_readwrite("max_steps", &FrameSettings::max_steps)
        .def_readwrite("threads", &FrameSettings::threads)
        .def_readwrite("tile_size", &FrameSettings::tile_size)
        .def_readwrite("simd", &FrameSettings::simd)
        .def_property("backend", [](const FrameSettings& s) {
                          return s.backend == Backend::Cuda ? "cuda" : (s.backend == Backend::Cpu ? "cpu" : "auto");
                      },
                      [](FrameSettings& s, const std::string& v) { s.backend = backend_from(v); })
        .def_property("samples_per_axis", [](const FrameSettings& s) { return s.film.samples_per_axis; },
                      [](FrameSettings& s, int32_t n) { s.film.samples_per_axis = n; })
        .def_property("depth_along_axis", [](const FrameSettings& s) { return s.film.depth_along_axis; },
                      [](FrameSettings& s, bool v) { s.film.depth_along_axis = v; })
        .def("set_background", [](FrameSettings& s, py::object rgba) {
            s.film.has_background = !rgba.is_none();
            if (rgba.is_none()) return;
            auto c = py::cast<std::vector<float>>(rgba);
            if (c.size() != 4) fail(ErrorKind::InvalidArgument, "background: expected (r, g, b, a)");
            s.film.background = Vec4f{c[0], c[1], c[2], c[3]};
        }, py::arg("rgba"))
        .def("set_shading", [](FrameSettings& s, float ambient, float diffuse, float specular, float shininess,
                               FloatArray lights) {
            require_shape(lights, "lights", {-1, 6});
            if (lights.shape(0) > kMaxLights) fail(ErrorKind::InvalidArgument, "at most ", kMaxLights, " lights");
            s.shading.ambient = ambient;
            s.shading.diffuse = diffuse;
            s.shading.specular = specular;
            s.shading.shininess = shininess;
            s.shading.num_lights = static_cast<int32_t>(lights.shape(0));
            for (int32_t i = 0; i < s.shading.num_lights; ++i) {
                const float* l = lights.data() + 6 * i;
                s.shading.lights[i].to_light = Vec3f{l[0], l[1], l[2]};
                s.shading.lights[i].color = Vec3f{l[3], l[4], l[5]};
            }
        }, py::arg("ambient"), py::arg("diffuse"), py::arg("specular"), py::arg("shininess"), py::arg("lights"));

    mod.def("render", &render_binding, py::arg("scene"), py::arg("camera"), py::arg("width"), py::arg("height"),
            py::arg("settings"), py::arg("poll") = py::none());
    mod.def("default_max_steps", &default_max_steps, py::arg("num_tets"));
    mod.def("check_transfer_function", [](DoubleArray points) {
        require_shape(points, "transfer function points", {-1, 5});
        TransferFunction(points.data(), points.shape(0));
    }, py::arg("points"));
}

}  // namespace tetvol::bindings
