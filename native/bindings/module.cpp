// SPDX-License-Identifier: GPL-3.0-or-later
//
// Python bindings of the core library: they check dtypes and shapes (naming the
// argument), convert types, release the GIL around native work, and turn
// tetvol::Error into the matching Python exception of tetvol.errors. Logic lives
// in the core library or in the Python package, not here.
#include <pybind11/functional.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <algorithm>
#include <chrono>
#include <cstring>
#include <map>
#include <memory>
#include <mutex>
#include <string>

#include "../src/common/errors.h"
#include "../src/common/parallel.h"
#include "../src/cuda/cuda_backend.h"
#include "../src/kernels/psi.h"
#include "../src/kernels/special_functions.h"
#include "../src/mesh/cell_split.h"
#include "../src/mesh/gradients.h"
#include "../src/mesh/grid_to_tets.h"
#include "../src/mesh/tet_mesh.h"
#include "../src/render/prepared_mesh.h"
#include "../src/render/psi_table.h"
#include "../src/render/renderer.h"

#ifndef TETVOL_VERSION
#define TETVOL_VERSION "0.0.0"
#endif

namespace py = pybind11;
using namespace tetvol;

namespace {

using DoubleArray = py::array_t<double, py::array::c_style>;
using FloatArray = py::array_t<float, py::array::c_style>;
using Int64Array = py::array_t<int64_t, py::array::c_style>;

void require_shape(const py::array& a, const char* name, std::initializer_list<py::ssize_t> shape) {
    bool ok = a.ndim() == static_cast<py::ssize_t>(shape.size());
    size_t axis = 0;
    std::string expected = "(";
    for (py::ssize_t extent : shape) {
        if (ok && extent >= 0 && a.shape(axis) != extent) ok = false;
        expected += (axis ? ", " : "") + (extent < 0 ? std::string("n") : std::to_string(extent));
        ++axis;
    }
    expected += shape.size() == 1 ? ",)" : ")";
    if (ok) return;
    std::string got = "(";
    for (py::ssize_t i = 0; i < a.ndim(); ++i) got += (i ? ", " : "") + std::to_string(a.shape(i));
    got += a.ndim() == 1 ? ",)" : ")";
    fail(ErrorKind::InvalidArgument, name, ": expected an array of shape ", expected, ", got ", got);
}

// A read-only NumPy view of memory owned by `owner`.
template <typename T>
py::array view_of(const T* data, std::vector<py::ssize_t> shape, py::handle owner) {
    py::array_t<T> out(shape, data, owner);
    out.attr("setflags")(py::arg("write") = false);
    return std::move(out);
}

// Copies a vector into an array's memory; nothing for an empty one (memcpy
// from the null data() of an empty vector is undefined even for 0 bytes).
template <typename T>
void copy_out(void* destination, const std::vector<T>& source) {
    if (!source.empty()) std::memcpy(destination, source.data(), sizeof(T) * source.size());
}

// The mesh as Python sees it: the validated mesh and its render arrays.
struct NativeMesh {
    std::unique_ptr<TetMesh> mesh;
    std::unique_ptr<PreparedMesh> prepared;
    // Per field, its render arrays on the GPU once a CUDA frame asked for
    // them; freed with the mesh.
    std::map<std::string, DeviceMeshPtr> device;
    std::mutex device_mutex;
};

py::dict report_dict(const NativeMesh& m) {
    const MeshReport& r = m.mesh->report();
    py::dict d;
    d["num_points"] = r.num_points;
    d["num_tets"] = r.num_tets;
    d["used_points"] = r.used_points;
    d["duplicate_points"] = r.duplicate_points;
    d["conflicting_duplicates"] = r.conflicting_duplicates;
    d["collapsed_tets"] = r.collapsed_tets;
    d["zero_volume_tets"] = r.zero_volume_tets;
    d["removed_flat_tets"] = r.removed_flat_tets;
    d["sliver_tets"] = r.sliver_tets;
    d["inverted_tets"] = r.inverted_tets;
    d["interior_faces"] = r.interior_faces;
    d["boundary_faces"] = r.boundary_faces;
    d["hanging_faces"] = m.prepared->hanging_faces();
    d["inconsistent_neighbors"] = r.inconsistent_neighbors;
    d["components"] = r.components;
    d["min_quality"] = r.min_quality;
    d["bounds_min"] = py::make_tuple(r.bounds_min.x, r.bounds_min.y, r.bounds_min.z);
    d["bounds_max"] = py::make_tuple(r.bounds_max.x, r.bounds_max.y, r.bounds_max.z);
    return d;
}

std::unique_ptr<NativeMesh> make_mesh(DoubleArray points, Int64Array tets, py::dict fields, int threads, bool reorder,
                                      py::dict gradients) {
    require_shape(points, "points", {-1, 3});
    require_shape(tets, "tets", {-1, 4});
    const int64_t n = points.shape(0);
    std::vector<double> pts(points.data(), points.data() + 3 * n);
    std::map<std::string, std::vector<double>> field_map;
    for (auto item : fields) {
        const std::string name = py::cast<std::string>(item.first);
        DoubleArray values = py::cast<DoubleArray>(item.second);
        if (values.ndim() != 1)
            fail(ErrorKind::InvalidArgument, "point_data['", name, "']: expected a 1-D array of ", n,
                 " values, got ", values.ndim(), " dimensions");
        field_map[name] = std::vector<double>(values.data(), values.data() + values.shape(0));
    }
    std::map<std::string, std::vector<double>> gradient_map;
    for (auto item : gradients) {
        const std::string name = py::cast<std::string>(item.first);
        DoubleArray g = py::cast<DoubleArray>(item.second);
        require_shape(g, ("point_gradients['" + name + "']").c_str(), {n, 3});
        gradient_map[name] = std::vector<double>(g.data(), g.data() + 3 * n);
    }
    auto out = std::make_unique<NativeMesh>();
    const int64_t* tet_data = tets.data();
    const int64_t m = tets.shape(0);
    MeshOptions options;
    options.threads = threads;
    // Ctrl-C: construction polls Python's signal handlers (on this thread,
    // under the GIL); the exception a handler raises (KeyboardInterrupt) stops
    // it and is raised here in place of the core's Cancelled.
    std::exception_ptr interrupted;
    options.poll = [&interrupted] {
        py::gil_scoped_acquire acquire;
        if (PyErr_CheckSignals() == 0) return false;
        interrupted = std::make_exception_ptr(py::error_already_set());
        return true;
    };
    try {
        py::gil_scoped_release release;
        out->mesh = std::make_unique<TetMesh>(std::move(pts), tet_data, m, std::move(field_map), options,
                                              std::move(gradient_map));
        GeometryOptions geometry;
        geometry.threads = threads;
        geometry.reorder = reorder;
        out->prepared = std::make_unique<PreparedMesh>(*out->mesh, geometry);
    } catch (const Error& e) {
        if (interrupted && e.kind() == ErrorKind::Cancelled) std::rethrow_exception(interrupted);
        throw;
    }
    // The render geometry takes no poll (render/prepared_mesh.h): a signal
    // that came during it is raised now.
    if (PyErr_CheckSignals() != 0) throw py::error_already_set();
    return out;
}

CellType cell_type_from_name(const std::string& name) {
    if (name == "tetra") return CellType::Tetra;
    if (name == "tetra10") return CellType::Tetra10;
    if (name == "pyramid") return CellType::Pyramid;
    if (name == "wedge") return CellType::Wedge;
    if (name == "hexahedron") return CellType::Hexahedron;
    fail(ErrorKind::UnsupportedCell, "cell type '", name, "' cannot be split into tetrahedra");
}

Vec3d vec3_from(const py::handle& h, const char* name) {
    auto seq = py::cast<std::vector<double>>(h);
    if (seq.size() != 3) fail(ErrorKind::InvalidArgument, name, ": expected 3 numbers, got ", seq.size());
    return Vec3d{seq[0], seq[1], seq[2]};
}

py::dict render_binding(NativeMesh& m, const std::string& field, py::dict camera, FloatArray tf_values,
                        FloatArray tf_rgbt, FloatArray iso_values, FloatArray iso_rgba, const std::string& mode,
                        int psi_size, py::dict shading, FloatArray lights, const std::string& normals,
                        float opacity_threshold, int max_steps, int threads, int tile_size, bool simd,
                        bool thin_polynomial, const std::string& backend, py::object poll,
                        py::array_t<float, py::array::c_style> rgba, py::array_t<float, py::array::c_style> depth) {
    require_shape(tf_values, "tf values", {-1});
    require_shape(tf_rgbt, "tf colors", {tf_values.shape(0), 4});
    require_shape(iso_values, "isovalues", {-1});
    require_shape(iso_rgba, "isosurface colors", {iso_values.shape(0), 4});
    require_shape(lights, "lights", {-1, 6});
    if (lights.shape(0) > kMaxLights) fail(ErrorKind::InvalidArgument, "at most ", kMaxLights, " lights");

    FrameRequest req;
    CameraView& cam = req.camera;
    const std::string projection = py::cast<std::string>(camera["projection"]);
    if (projection == "perspective") cam.projection = Projection::Perspective;
    else if (projection == "orthographic") cam.projection = Projection::Orthographic;
    else fail(ErrorKind::InvalidArgument, "camera projection must be 'perspective' or 'orthographic', got '", projection, "'");
    cam.eye = vec3_from(camera["eye"], "camera eye") - m.prepared->origin();
    cam.forward = vec3_from(camera["forward"], "camera forward");
    cam.right = vec3_from(camera["right"], "camera right");
    cam.up = vec3_from(camera["up"], "camera up");
    auto window = py::cast<std::vector<double>>(camera["window"]);
    if (window.size() != 4) fail(ErrorKind::InvalidArgument, "camera window: expected (x0, x1, y0, y1)");
    cam.x0 = window[0];
    cam.x1 = window[1];
    cam.y0 = window[2];
    cam.y1 = window[3];
    cam.near_dist = py::cast<double>(camera["near"]);
    cam.far_dist = py::cast<double>(camera["far"]);
    cam.height = static_cast<int32_t>(rgba.shape(0));
    cam.width = static_cast<int32_t>(rgba.shape(1));
    require_shape(rgba, "rgba", {cam.height, cam.width, 4});
    require_shape(depth, "depth", {cam.height, cam.width});

    RenderParams& p = req.params;
    if (mode == "preint") p.integration.mode = IntegrationMode::PreIntegrated;
    else if (mode == "exact") p.integration.mode = IntegrationMode::Exact;
    else fail(ErrorKind::InvalidArgument, "mode must be 'preint' or 'exact', got '", mode, "'");
    const int32_t k = static_cast<int32_t>(tf_values.shape(0));
    std::vector<float> inv_width(k > 1 ? k - 1 : 0);
    for (int32_t i = 0; i + 1 < k; ++i) {
        const float w = tf_values.data()[i + 1] - tf_values.data()[i];
        inv_width[i] = w > 0.0f ? 1.0f / w : 0.0f;
    }
    std::vector<Vec4f> rgbt(k);
    std::memcpy(rgbt.data(), tf_rgbt.data(), sizeof(float) * 4 * k);
    p.tf.n = k;
    p.tf.values = tf_values.data();
    p.tf.rgbt = rgbt.data();
    p.tf.inv_width = inv_width.data();
    const int32_t ni = static_cast<int32_t>(iso_values.shape(0));
    std::vector<Vec4f> iso_co(ni);
    std::memcpy(iso_co.data(), iso_rgba.data(), sizeof(float) * 4 * ni);
    p.iso.n = ni;
    p.iso.values = iso_values.data();
    p.iso.color_opacity = iso_co.data();
    p.shading.ambient = py::cast<float>(shading["ambient"]);
    p.shading.diffuse = py::cast<float>(shading["diffuse"]);
    p.shading.specular = py::cast<float>(shading["specular"]);
    p.shading.shininess = py::cast<float>(shading["shininess"]);
    p.shading.num_lights = static_cast<int32_t>(lights.shape(0));
    for (int32_t i = 0; i < p.shading.num_lights; ++i) {
        const float* l = lights.data() + 6 * i;
        p.shading.lights[i].to_light = Vec3f{l[0], l[1], l[2]};
        p.shading.lights[i].color = Vec3f{l[3], l[4], l[5]};
    }
    if (normals == "smooth") p.normals = NormalMode::Smooth;
    else if (normals == "flat") p.normals = NormalMode::Flat;
    else fail(ErrorKind::InvalidArgument, "normals must be 'smooth' or 'flat', got '", normals, "'");
    p.opacity_threshold = opacity_threshold;
    p.max_steps = max_steps;
    req.threads = threads;
    req.tile_size = tile_size;
    req.simd = simd;
    req.rgba = rgba.mutable_data();
    req.depth = depth.mutable_data();
    if (!poll.is_none()) {
        req.poll = [poll](double fraction, const std::vector<TileRect>& tiles) {
            py::gil_scoped_acquire acquire;
            py::list done;
            for (const TileRect& t : tiles) done.append(py::make_tuple(t.x, t.y, t.width, t.height));
            return py::cast<bool>(poll(fraction, done));
        };
    }

    FrameStats stats;
    double field_seconds = 0.0, psi_seconds = 0.0, upload_seconds = 0.0;
    size_t bytes_on_device = 0;
    {
        py::gil_scoped_release release;
        const bool cached = m.prepared->has_field(field);
        const PreparedField& prepared = m.prepared->field(field, threads);
        field_seconds = cached ? 0.0 : prepared.seconds;
        if (p.integration.mode == IntegrationMode::PreIntegrated && k > 0) {
            const auto psi_start = std::chrono::steady_clock::now();
            const std::vector<float>& table = psi_table(psi_size, threads);
            psi_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - psi_start).count();
            p.integration.psi.data = table.data();
            p.integration.psi.n = psi_size;
        }
        if (!thin_polynomial) p.integration.psi.thin_depth = -1.0f;
        const MeshView view = m.prepared->view(prepared);
        if (backend == "cuda") {
            const DeviceMesh* device = nullptr;
            {
                std::lock_guard<std::mutex> lock(m.device_mutex);
                DeviceMeshPtr& slot = m.device[field];
                if (!slot) {
                    const auto upload_start = std::chrono::steady_clock::now();
                    slot = upload_mesh(view);
                    upload_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - upload_start).count();
                }
                device = slot.get();
                bytes_on_device = device_bytes(*device);
            }
            stats = render_frame_cuda(*m.prepared, *device, req);
        } else if (backend == "cpu") {
            stats = render_frame(*m.prepared, view, req);
        } else {
            fail(ErrorKind::InvalidArgument, "backend must be 'cpu' or 'cuda', got '", backend, "'");
        }
    }
    py::dict d;
    d["rays"] = stats.rays;
    d["tet_steps"] = stats.tet_steps;
    d["max_steps_per_ray"] = stats.max_steps_per_ray;
    d["reentries"] = stats.reentries;
    d["step_cap_hits"] = stats.step_cap_hits;
    d["degenerate_steps"] = stats.degenerate_steps;
    d["face_tests"] = stats.face_tests;
    d["nan_pixels"] = stats.nan_pixels;
    d["tiles_done"] = stats.tiles_done;
    d["tiles_total"] = stats.tiles_total;
    d["cancelled"] = stats.cancelled;
    d["eye_inside"] = stats.eye_inside;
    d["render_seconds"] = stats.render_seconds;
    d["setup_seconds"] = stats.setup_seconds + psi_seconds;
    d["psi_table_seconds"] = psi_seconds;
    d["field_seconds"] = field_seconds;
    d["threads"] = stats.threads;
    d["simd"] = stats.simd;
    d["bytes_per_tet"] = m.prepared->bytes_per_tet();
    if (backend == "cuda") {
        d["kernel_seconds"] = stats.kernel_seconds;
        d["upload_seconds"] = upload_seconds;  // nonzero on the frame that uploaded the field
        d["device_bytes_per_tet"] = static_cast<double>(bytes_on_device) / std::max<int64_t>(1, m.prepared->num_tets());
    }
    return d;
}

template <typename F>
py::array_t<float> map_floats(FloatArray x, F f) {
    py::array_t<float> out(x.request().shape);
    const float* in = x.data();
    float* o = out.mutable_data();
    for (py::ssize_t i = 0; i < x.size(); ++i) o[i] = f(in[i]);
    return out;
}

}  // namespace

PYBIND11_MODULE(_core, mod) {
    mod.doc() = "tetvol native core: tetrahedral mesh preprocessing and CPU ray casting";
    mod.attr("__version__") = TETVOL_VERSION;

    py::register_exception_translator([](std::exception_ptr p) {
        try {
            if (p) std::rethrow_exception(p);
        } catch (const Error& e) {
            const char* name = "InvalidArgumentError";
            switch (e.kind()) {
                case ErrorKind::InvalidArgument: name = "InvalidArgumentError"; break;
                case ErrorKind::NonFinite: name = "NonFiniteError"; break;
                case ErrorKind::IndexOutOfRange: name = "IndexOutOfRangeError"; break;
                case ErrorKind::RepeatedVertex: name = "RepeatedVertexError"; break;
                case ErrorKind::NonManifold: name = "NonManifoldError"; break;
                case ErrorKind::UnsupportedCell: name = "UnsupportedCellError"; break;
                case ErrorKind::Cancelled: name = "CancelledError"; break;
                case ErrorKind::Device: name = "BackendUnavailableError"; break;
                case ErrorKind::Internal: name = "InternalError"; break;
            }
            try {
                py::object cls = py::module_::import("tetvol.errors").attr(name);
                PyErr_SetString(cls.ptr(), e.what());
            } catch (const py::error_already_set&) {
                PyErr_SetString(PyExc_RuntimeError, e.what());
            }
        }
    });

    py::class_<NativeMesh>(mod, "Mesh")
        .def(py::init(&make_mesh), py::arg("points"), py::arg("tets"), py::arg("fields"), py::arg("threads") = 0,
             py::arg("reorder") = true, py::arg("gradients") = py::dict())
        .def_property_readonly("points", [](py::object self) {
            const auto& m = self.cast<const NativeMesh&>();
            return view_of(m.mesh->points().data(), {m.mesh->num_points(), 3}, self);
        })
        .def_property_readonly("tets", [](py::object self) {
            const auto& m = self.cast<const NativeMesh&>();
            return view_of(m.mesh->tets().data(), {m.mesh->num_tets(), 4}, self);
        })
        .def_property_readonly("neighbors", [](py::object self) {
            const auto& m = self.cast<const NativeMesh&>();
            return view_of(m.mesh->neighbors().data(), {m.mesh->num_tets(), 4}, self);
        })
        .def_property_readonly("boundary_faces", [](py::object self) {
            const auto& m = self.cast<const NativeMesh&>();
            const auto& b = m.mesh->boundary_faces();
            return view_of(b.data(), {static_cast<py::ssize_t>(b.size())}, self);
        })
        .def("field", [](py::object self, const std::string& name) {
            const auto& m = self.cast<const NativeMesh&>();
            const auto& values = m.mesh->field(name);
            return view_of(values.data(), {static_cast<py::ssize_t>(values.size())}, self);
        })
        .def_property_readonly("field_names", [](const NativeMesh& m) {
            std::vector<std::string> names;
            for (const auto& entry : m.mesh->fields()) names.push_back(entry.first);
            return names;
        })
        .def_property_readonly("report", &report_dict)
        .def_property_readonly("construction_seconds", [](const NativeMesh& m) { return m.mesh->construction_seconds(); })
        .def_property_readonly("geometry_seconds", [](const NativeMesh& m) { return m.prepared->geometry_seconds(); })
        .def_property_readonly("bytes_per_tet", [](const NativeMesh& m) { return m.prepared->bytes_per_tet(); })
        .def("prepare_field", [](NativeMesh& m, const std::string& name, int threads) {
            py::gil_scoped_release release;
            const PreparedField& f = m.prepared->field(name, threads);
            return py::make_tuple(f.seconds, f.min_value, f.max_value);
        }, py::arg("name"), py::arg("threads") = 0)
        .def("tet_gradients", [](const NativeMesh& m, const std::string& name, int threads) {
            const auto& values = m.mesh->field(name);
            std::vector<double> g;
            {
                py::gil_scoped_release release;
                g = tet_gradients(m.mesh->points().data(), m.mesh->tets().data(), m.mesh->num_tets(), values.data(), threads);
            }
            DoubleArray out({m.mesh->num_tets(), int64_t(3)});
            copy_out(out.mutable_data(), g);
            return out;
        }, py::arg("name"), py::arg("threads") = 0)
        .def("vertex_gradients", [](const NativeMesh& m, const std::string& name, int threads) {
            const auto& values = m.mesh->field(name);
            std::vector<double> g;
            if (const std::vector<double>* given = m.mesh->given_gradients(name)) {
                g = *given;
            } else {
                py::gil_scoped_release release;
                g = vertex_gradients(m.mesh->points().data(), m.mesh->num_points(), m.mesh->tets().data(),
                                     m.mesh->num_tets(), values.data(), threads);
            }
            DoubleArray out({m.mesh->num_points(), int64_t(3)});
            copy_out(out.mutable_data(), g);
            return out;
        }, py::arg("name"), py::arg("threads") = 0)
        .def("locate", [](const NativeMesh& m, py::object point, int threads) {
            const Vec3d p = vec3_from(point, "point");
            py::gil_scoped_release release;
            const int32_t r = m.prepared->locate(p, threads);
            return r < 0 ? -1 : m.prepared->tet_order()[r];
        }, py::arg("point"), py::arg("threads") = 0);

    mod.def("render", &render_binding, py::arg("mesh"), py::arg("field"), py::arg("camera"), py::arg("tf_values"),
            py::arg("tf_rgbt"), py::arg("iso_values"), py::arg("iso_rgba"), py::arg("mode"), py::arg("psi_size"),
            py::arg("shading"), py::arg("lights"), py::arg("normals"), py::arg("opacity_threshold"),
            py::arg("max_steps"), py::arg("threads"), py::arg("tile_size"), py::arg("simd"),
            py::arg("thin_polynomial"), py::arg("backend"), py::arg("poll"),
            py::arg("rgba").noconvert(), py::arg("depth").noconvert());

    mod.def("from_grid", [](DoubleArray values, DoubleArray matrix, int split, py::object mask, DoubleArray support_lo,
                            DoubleArray support_hi, DoubleArray isovalues, bool cull, py::object poll) {
        if (values.ndim() != 3)
            fail(ErrorKind::InvalidArgument, "values: expected a 3-D array (nx, ny, nz), got ", values.ndim(),
                 " dimensions");
        require_shape(matrix, "index_to_world", {4, 4});
        const int64_t nx = values.shape(0), ny = values.shape(1), nz = values.shape(2);
        GridActivity activity;
        py::array_t<uint8_t, py::array::c_style> mask_array;
        if (!mask.is_none()) {
            mask_array = py::cast<py::array_t<uint8_t, py::array::c_style>>(mask);
            require_shape(mask_array, "active", {nx - 1, ny - 1, nz - 1});
            activity.mask = mask_array.data();
        }
        activity.cull_by_value = cull;
        activity.support_lo.assign(support_lo.data(), support_lo.data() + support_lo.size());
        activity.support_hi.assign(support_hi.data(), support_hi.data() + support_hi.size());
        activity.isovalues.assign(isovalues.data(), isovalues.data() + isovalues.size());
        std::function<bool(double)> poll_fn;
        if (!poll.is_none())
            poll_fn = [poll](double fraction) {
                py::gil_scoped_acquire acquire;
                return py::cast<bool>(poll(fraction));
            };
        GridTets out;
        {
            py::gil_scoped_release release;
            out = grid_to_tets(values.data(), nx, ny, nz, matrix.data(), split, activity, poll_fn);
        }
        const int64_t n = static_cast<int64_t>(out.values.size());
        const int64_t m = static_cast<int64_t>(out.tets.size() / 4);
        DoubleArray points({n, int64_t(3)});
        Int64Array tets({m, int64_t(4)});
        DoubleArray vals({n});
        DoubleArray grads({n, int64_t(3)});
        copy_out(grads.mutable_data(), out.gradients);
        copy_out(points.mutable_data(), out.points);
        copy_out(tets.mutable_data(), out.tets);
        copy_out(vals.mutable_data(), out.values);
        return py::make_tuple(points, tets, vals, grads, out.cells_total, out.cells_kept);
    }, py::arg("values"), py::arg("index_to_world"), py::arg("split"), py::arg("mask"), py::arg("support_lo"),
       py::arg("support_hi"), py::arg("isovalues"), py::arg("cull"), py::arg("poll"));

    mod.def("split_cells", [](const std::string& type, Int64Array cells, DoubleArray points) {
        const CellType t = cell_type_from_name(type);
        const int nodes = nodes_per_cell(t);
        require_shape(cells, (type + " cells").c_str(), {-1, nodes});
        require_shape(points, "points", {-1, 3});
        std::vector<int64_t> tets;
        {
            py::gil_scoped_release release;
            split_cells(t, cells.data(), cells.shape(0), points.data(), points.shape(0), tets);
        }
        Int64Array out({static_cast<int64_t>(tets.size() / 4), int64_t(4)});
        copy_out(out.mutable_data(), tets);
        return out;
    }, py::arg("cell_type"), py::arg("cells"), py::arg("points"));

    // Thread requests (common/parallel.h): 0 to MAX_THREADS, served with at
    // most hardware_threads() threads.
    mod.attr("MAX_THREADS") = kMaxThreadRequest;
    mod.def("hardware_threads", &hardware_thread_count);
    mod.def("cuda_status", [] {
        const CudaStatus status = cuda_status();
        py::dict d;
        d["compiled"] = status.compiled;
        d["available"] = status.available;
        d["reason"] = status.available ? std::string() : status.reason;
        d["device"] = status.device;
        return d;
    });
    // Out-of-domain depths as the kernels read them (kernels/psi.h): below 0
    // or NaN as 0. The quadrature itself takes +inf (psi 0) but would step
    // forever through a negative depth, whose integrand grows.
    mod.def("psi_reference", [](double a, double b) {
        return psi_reference(a > 0.0 ? a : 0.0, b > 0.0 ? b : 0.0);
    });
    mod.def("psi_exact", [](FloatArray a, FloatArray b) {
        if (a.size() != b.size()) fail(ErrorKind::InvalidArgument, "a and b must have the same size");
        py::array_t<float> out(a.request().shape);
        for (py::ssize_t i = 0; i < a.size(); ++i) {
            const float x = psi_clamp_depth(a.data()[i]), y = psi_clamp_depth(b.data()[i]);
            out.mutable_data()[i] = psi_exact<Scalar>(x, y, expf(-0.5f * (x + y)));
        }
        return out;
    });
    mod.def("psi_lookup", [](FloatArray a, FloatArray b, int n) {
        if (a.size() != b.size()) fail(ErrorKind::InvalidArgument, "a and b must have the same size");
        const std::vector<float>& table = psi_table(n, 0);
        PsiParams view{table.data(), n};
        py::array_t<float> out(a.request().shape);
        for (py::ssize_t i = 0; i < a.size(); ++i) out.mutable_data()[i] = psi_lookup<Scalar>(view, a.data()[i], b.data()[i]);
        return out;
    });
    mod.def("psi_thin", [](FloatArray a, FloatArray b) {
        if (a.size() != b.size()) fail(ErrorKind::InvalidArgument, "a and b must have the same size");
        py::array_t<float> out(a.request().shape);
        for (py::ssize_t i = 0; i < a.size(); ++i) out.mutable_data()[i] = psi_thin<float>(a.data()[i], b.data()[i]);
        return out;
    });
    mod.def("exp_thin", [](FloatArray x) { return map_floats(x, exp_thin<float>); });
    mod.def("exp_nonpositive", [](FloatArray x) { return map_floats(x, exp_nonpositive<float>); });
    mod.def("erfcx", [](FloatArray x) { return map_floats(x, erfcx_f<float>); });
    mod.def("dawson", [](FloatArray x) { return map_floats(x, dawson_f<float>); });
}
