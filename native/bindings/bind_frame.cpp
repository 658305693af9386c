// SPDX-License-Identifier: GPL-3.0-or-later
//
// tetvol._core.FrameSettings and render: the frame the core owns
// (render/frame.h), its buffers handed to NumPy, its stats exported by their
// field lists.
#include <pybind11/functional.h>
#include <pybind11/stl.h>

#include <cmath>
#include <memory>
#include <string>
#include <vector>

#include "../src/render/frame.h"
#include "../src/render/shadow_map.h"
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

// The optical depth along each of the rays (n x 6: origin, vector to the end) at `samples` evenly
// spaced points of it: (profiles (n x samples, float32), stats); poll(fraction) as render's, without
// the image.
py::tuple depth_profiles_binding(const Scene& scene, DoubleArray rays, int32_t samples, const FrameSettings& settings,
                                 py::object poll) {
    require_shape(rays, "rays", {-1, 6});
    const py::ssize_t n = rays.shape(0);
    if (n < 1 || n > (py::ssize_t(1) << 31) - 1) fail(ErrorKind::InvalidArgument, "depth profiles: 1 to 2^31 - 1 rays, got ", n);
    if (samples < 2 || samples > (1 << 20))
        fail(ErrorKind::InvalidArgument, "depth profiles need 2 to 2^20 samples per ray, got ", samples);
    CameraView cam;
    cam.projection = Projection::Rays;
    cam.width = static_cast<int32_t>(n);
    cam.height = 1;
    cam.rays = rays.data();
    py::array_t<float> profiles({n, static_cast<py::ssize_t>(samples)});
    float* out = profiles.mutable_data();
    const FramePoll poll_fn = [&](double fraction, const std::vector<TileRect>&) {
        py::gil_scoped_acquire acquire;
        if (PyErr_CheckSignals() != 0) throw py::error_already_set();
        return poll.is_none() ? false : py::cast<bool>(poll(fraction));
    };
    FrameResult result;
    {
        py::gil_scoped_release release;
        result = render_depth_profiles(scene, cam, settings, samples, out, poll_fn);
    }
    return py::make_tuple(profiles, stats_dict(result));
}

// A shadow map's transmittance and bend at world points (render/shadow_map.h): depth (n0, n1, n2)
// float32, the map's frame (origin, axes as rows, lo, step, point), points (n, 3).
py::tuple sample_shadow_map_binding(FloatArray depth, DoubleArray origin, DoubleArray axes, DoubleArray lo,
                                    DoubleArray step, bool point, DoubleArray points, int threads) {
    require_shape(depth, "shadow map", {-1, -1, -1});
    require_shape(origin, "shadow map origin", {3});
    require_shape(axes, "shadow map axes", {3, 3});
    require_shape(lo, "shadow map lo", {3});
    require_shape(step, "shadow map step", {3});
    require_shape(points, "points", {-1, 3});
    ShadowMapView map;
    map.depth = depth.data();
    for (int a = 0; a < 3; ++a) {
        if (depth.shape(a) < 2 || depth.shape(a) > (1 << 30))
            fail(ErrorKind::InvalidArgument, "shadow map: 2 to 2^30 samples along each axis, got ", depth.shape(a));
        map.n[a] = static_cast<int32_t>(depth.shape(a));
        if (!(step.data()[a] > 0.0) || !std::isfinite(step.data()[a]) || !std::isfinite(lo.data()[a]))
            fail(ErrorKind::InvalidArgument, "shadow map: steps must be finite and > 0, and lo finite");
        map.axes[a] = Vec3d{axes.data()[3 * a], axes.data()[3 * a + 1], axes.data()[3 * a + 2]};
    }
    map.origin = Vec3d{origin.data()[0], origin.data()[1], origin.data()[2]};
    map.lo = Vec3d{lo.data()[0], lo.data()[1], lo.data()[2]};
    map.step = Vec3d{step.data()[0], step.data()[1], step.data()[2]};
    map.point = point;
    const py::ssize_t n = points.shape(0);
    py::array_t<float> transmittance(n), bend(n);
    float* t = transmittance.mutable_data();
    float* b = bend.mutable_data();
    {
        py::gil_scoped_release release;
        sample_shadow_map(map, points.data(), n, threads, t, b);
    }
    return py::make_tuple(transmittance, bend);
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
    mod.def("depth_profiles", &depth_profiles_binding, py::arg("scene"), py::arg("rays"), py::arg("samples"),
            py::arg("settings"), py::arg("poll") = py::none());
    mod.def("sample_shadow_map", &sample_shadow_map_binding, py::arg("depth"), py::arg("origin"), py::arg("axes"),
            py::arg("lo"), py::arg("step"), py::arg("point"), py::arg("points"), py::arg("threads") = 0);
    mod.def("default_max_steps", &default_max_steps, py::arg("num_tets"));
    mod.def("check_transfer_function", [](DoubleArray points) {
        require_shape(points, "transfer function points", {-1, 5});
        TransferFunction(points.data(), points.shape(0));
    }, py::arg("points"));
}

}  // namespace tetvol::bindings
