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
#include "../src/kernels/scene_ray.h"
#include "../src/kernels/special_functions.h"
#include "../src/mesh/cell_split.h"
#include "../src/mesh/gradients.h"
#include "../src/mesh/grid_bisection.h"
#include "../src/mesh/grid_to_tets.h"
#include "../src/mesh/point_location.h"
#include "../src/mesh/tet_mesh.h"
#include "../src/render/frame.h"
#include "../src/render/prepared_mesh.h"
#include "../src/render/psi_table.h"
#include "../src/scene/scene.h"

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

py::dict report_dict(const PreparedMesh& m) {
    const MeshReport& r = m.mesh().report();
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
    d["hanging_faces"] = m.hanging_faces();
    d["inconsistent_neighbors"] = r.inconsistent_neighbors;
    d["components"] = r.components;
    d["min_quality"] = r.min_quality;
    d["bounds_min"] = py::make_tuple(r.bounds_min.x, r.bounds_min.y, r.bounds_min.z);
    d["bounds_max"] = py::make_tuple(r.bounds_max.x, r.bounds_max.y, r.bounds_max.z);
    return d;
}

std::shared_ptr<PreparedMesh> make_mesh(DoubleArray points, Int64Array tets, py::dict fields, int threads, bool reorder,
                                        py::dict gradients, py::dict cell_fields) {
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
    std::map<std::string, std::vector<double>> cell_map;
    for (auto item : cell_fields) {
        const std::string name = py::cast<std::string>(item.first);
        DoubleArray values = py::cast<DoubleArray>(item.second);
        if (values.ndim() != 1)
            fail(ErrorKind::InvalidArgument, "cell_data['", name, "']: expected a 1-D array of ", tets.shape(0),
                 " values, got ", values.ndim(), " dimensions");
        cell_map[name] = std::vector<double>(values.data(), values.data() + values.shape(0));
    }
    std::map<std::string, UninitializedVector<double>> gradient_map;
    for (auto item : gradients) {
        const std::string name = py::cast<std::string>(item.first);
        DoubleArray g = py::cast<DoubleArray>(item.second);
        require_shape(g, ("point_gradients['" + name + "']").c_str(), {n, 3});
        gradient_map[name] = UninitializedVector<double>(g.data(), g.data() + 3 * n);
    }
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
    std::shared_ptr<PreparedMesh> out;
    try {
        py::gil_scoped_release release;
        auto mesh = std::make_unique<TetMesh>(std::move(pts), tet_data, m, std::move(field_map), options,
                                              std::move(gradient_map), std::move(cell_map));
        GeometryOptions geometry;
        geometry.threads = threads;
        geometry.reorder = reorder;
        geometry.progress = [&options](double) { return options.poll(); };
        out = std::make_shared<PreparedMesh>(std::move(mesh), geometry);
    } catch (const Error& e) {
        if (interrupted && e.kind() == ErrorKind::Cancelled) std::rethrow_exception(interrupted);
        throw;
    }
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

CameraView camera_from(const py::dict& camera) {
    CameraView cam;
    const std::string projection = py::cast<std::string>(camera["projection"]);
    if (projection == "perspective") cam.projection = Projection::Perspective;
    else if (projection == "orthographic") cam.projection = Projection::Orthographic;
    else fail(ErrorKind::InvalidArgument, "camera projection must be 'perspective' or 'orthographic', got '", projection, "'");
    cam.eye = vec3_from(camera["eye"], "camera eye");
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
    return cam;
}

Affine3d affine_from(DoubleArray matrix) {
    require_shape(matrix, "transform", {4, 4});
    return checked_affine(matrix.data(), "scene volume transform");
}

// A numpy view of memory owned by the frame's buffers (kept alive by `owner`).
template <typename T>
py::array frame_array(T* data, std::vector<py::ssize_t> shape, py::handle owner) {
    return py::array_t<T>(shape, data, owner);
}

py::dict stats_dict(const FrameResult& r) {
    const FrameStats& stats = r.stats;
    py::dict d;
    d["rays"] = stats.rays;
    d["tet_steps"] = stats.tet_steps;
    d["max_steps_per_ray"] = stats.max_steps_per_ray;
    d["reentries"] = stats.reentries;
    d["step_cap_hits"] = stats.step_cap_hits;
    d["degenerate_steps"] = stats.degenerate_steps;
    d["face_tests"] = stats.face_tests;
    d["nan_pixels"] = stats.nan_pixels;
    d["dropped_volumes"] = stats.dropped_volumes;
    d["invisible_volumes"] = stats.invisible_volumes;
    d["tiles_done"] = stats.tiles_done;
    d["tiles_total"] = stats.tiles_total;
    d["cancelled"] = stats.cancelled;
    d["eye_inside"] = stats.eye_inside;
    d["render_seconds"] = stats.render_seconds;
    d["setup_seconds"] = stats.setup_seconds;
    d["psi_table_seconds"] = r.psi_seconds;
    d["field_seconds"] = r.field_seconds;
    d["threads"] = stats.threads;
    d["simd"] = stats.simd;
    d["packet_tet_steps"] = stats.packet_tet_steps;
    d["volumes"] = r.volumes;
    d["num_tets"] = r.tets;
    d["bytes_per_tet"] = r.bytes_per_tet;
    d["backend"] = r.backend == Backend::Cuda ? "cuda" : "cpu";
    if (r.backend == Backend::Cuda) {
        d["kernel_seconds"] = stats.kernel_seconds;
        d["upload_seconds"] = r.upload_seconds;  // nonzero on a frame that uploaded a field
        d["device_bytes_per_tet"] = r.device_bytes_per_tet;
    }
    return d;
}

// Renders a frame: (rgba, depth, stats). `poll(fraction, tiles, rgba, depth)`
// is called on this thread with the GIL while the frame renders (the arrays
// are the frame's, filled in as far as `tiles` say); a true result cancels.
// Without it the frame still stops for Ctrl-C (a pending KeyboardInterrupt).
py::tuple render_binding(const Scene& scene, const py::dict& camera, int32_t width, int32_t height,
                         const FrameSettings& settings, py::object poll) {
    const CameraView cam = camera_from(camera);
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
                case ErrorKind::OverBudget: name = "MemoryBudgetError"; break;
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

    py::class_<PreparedMesh, std::shared_ptr<PreparedMesh>>(mod, "TetMesh")
        .def(py::init(&make_mesh), py::arg("points"), py::arg("tets"), py::arg("fields"), py::arg("threads") = 0,
             py::arg("reorder") = true, py::arg("gradients") = py::dict(), py::arg("cell_fields") = py::dict())
        .def_property_readonly("points", [](py::object self) {
            const TetMesh& m = self.cast<const PreparedMesh&>().mesh();
            return view_of(m.points().data(), {m.num_points(), 3}, self);
        })
        .def_property_readonly("tets", [](py::object self) {
            const TetMesh& m = self.cast<const PreparedMesh&>().mesh();
            return view_of(m.tets().data(), {m.num_tets(), 4}, self);
        })
        .def_property_readonly("neighbors", [](const PreparedMesh& m) {
            std::vector<int32_t> n;
            {
                py::gil_scoped_release release;
                n = m.mesh_neighbors(0);
            }
            py::array_t<int32_t> out({m.num_tets(), int64_t(4)});
            std::copy(n.begin(), n.end(), out.mutable_data());
            return out;
        })
        .def_property_readonly("boundary_faces", [](py::object self) {
            const auto& b = self.cast<const PreparedMesh&>().mesh().boundary_faces();
            return view_of(b.data(), {static_cast<py::ssize_t>(b.size())}, self);
        })
        .def("field", [](py::object self, const std::string& name) {
            const auto& values = self.cast<const PreparedMesh&>().mesh().field(name);
            return view_of(values.data(), {static_cast<py::ssize_t>(values.size())}, self);
        })
        .def_property_readonly("field_names", [](const PreparedMesh& m) {
            std::vector<std::string> names;
            for (const auto& entry : m.mesh().fields()) names.push_back(entry.first);
            return names;
        })
        .def("cell_field", [](py::object self, const std::string& name) {
            const std::vector<double>* values = self.cast<const PreparedMesh&>().mesh().cell_field(name);
            if (!values) fail(ErrorKind::InvalidArgument, "no cell field '", name, "'");
            return view_of(values->data(), {static_cast<py::ssize_t>(values->size())}, self);
        })
        .def_property_readonly("cell_field_names", [](const PreparedMesh& m) {
            std::vector<std::string> names;
            for (const auto& entry : m.mesh().cell_fields()) names.push_back(entry.first);
            return names;
        })
        .def_property_readonly("report", &report_dict)
        .def_property_readonly("construction_seconds", [](const PreparedMesh& m) { return m.mesh().construction_seconds(); })
        .def_property_readonly("geometry_seconds", &PreparedMesh::geometry_seconds)
        .def_property_readonly("bytes_per_tet", &PreparedMesh::bytes_per_tet)
        .def_property_readonly("trilinear_cells", [](const PreparedMesh& m) { return m.mesh().grid_cells().num_cells; })
        .def_property_readonly("tet_cells", [](const PreparedMesh& m) {
            // Per tet, the trilinear cell whose interpolant it renders (an index into cell_points), or -1.
            const GridCells& cells = m.mesh().grid_cells();
            const int64_t nt = m.mesh().num_tets();
            py::array_t<int32_t> out(nt);
            int32_t* o = out.mutable_data();
            for (int64_t t = 0; t < nt; ++t) {
                int64_t c = -1;
                if (!cells.tet_cell.empty()) c = cells.tet_cell[t] < cells.num_cells ? cells.tet_cell[t] : -1;
                else if (cells.tets_per_cell > 0 && t < cells.num_cells * cells.tets_per_cell) c = t / cells.tets_per_cell;
                o[t] = static_cast<int32_t>(c);
            }
            return out;
        })
        .def_property_readonly("cell_points", [](const PreparedMesh& m) {
            // Per trilinear cell, its eight corners' points by grid parity ((i & 1) << 2 | (j & 1) << 1 | (k & 1)).
            const GridCells& cells = m.mesh().grid_cells();
            py::array_t<int32_t> out({cells.num_cells, int64_t(8)});
            int32_t* o = out.mutable_data();
            if (!cells.cell_points.empty()) {
                std::copy(cells.cell_points.begin(), cells.cell_points.end(), o);
            } else {
                const auto& tets = m.mesh().tets();
                for (int64_t c = 0; c < cells.num_cells; ++c)
                    for (int64_t t = c * cells.tets_per_cell; t < (c + 1) * cells.tets_per_cell; ++t)
                        for (int i = 0; i < 4; ++i) o[8 * c + (tets[4 * t + i] & 7)] = tets[4 * t + i];
            }
            return out;
        })
        .def_property_readonly("memory_bytes", &PreparedMesh::memory_bytes)
        .def("prepare_field", [](PreparedMesh& m, const std::string& name, int threads) {
            py::gil_scoped_release release;
            const PreparedField& f = m.field(name, threads, !m.mesh().require_field(name));
            return py::make_tuple(f.seconds, f.min_value, f.max_value);
        }, py::arg("name"), py::arg("threads") = 0)
        .def("tet_gradients", [](const PreparedMesh& pm, const std::string& name, int threads) {
            const TetMesh& m = pm.mesh();
            const auto& values = m.field(name);
            std::vector<double> g;
            {
                py::gil_scoped_release release;
                g = tet_gradients(m.points().data(), m.tets().data(), m.num_tets(), values.data(), threads);
            }
            DoubleArray out({m.num_tets(), int64_t(3)});
            std::copy(g.begin(), g.end(), out.mutable_data());
            return out;
        }, py::arg("name"), py::arg("threads") = 0)
        .def("vertex_gradients", [](const PreparedMesh& pm, const std::string& name, int threads) {
            const TetMesh& m = pm.mesh();
            const auto& values = m.field(name);
            std::vector<double> g;
            const UninitializedVector<double>* given;
            {
                py::gil_scoped_release release;  // a grid's gradients may be computed here (LazyGradients)
                given = m.given_gradients(name, threads);
            }
            if (given) {
                g.assign(given->begin(), given->end());
            } else {
                py::gil_scoped_release release;
                g = vertex_gradients(m.points().data(), m.num_points(), m.tets().data(), m.num_tets(), values.data(),
                                     threads);
            }
            DoubleArray out({m.num_points(), int64_t(3)});
            std::copy(g.begin(), g.end(), out.mutable_data());
            return out;
        }, py::arg("name"), py::arg("threads") = 0)
        .def("locate", [](const PreparedMesh& m, py::object point, int threads) {
            const Vec3d p = vec3_from(point, "point");
            py::gil_scoped_release release;
            const int32_t r = m.locate(p, threads);
            return r < 0 ? -1 : m.mesh_tet(r);
        }, py::arg("point"), py::arg("threads") = 0)
        .def("locate_points", [](const PreparedMesh& m, DoubleArray points, int threads) {
            require_shape(points, "points", {-1, 3});
            // Ctrl-C stops it, as mesh construction (the handler's exception is raised here).
            std::exception_ptr interrupted;
            Canceller cancel([&interrupted] {
                py::gil_scoped_acquire acquire;
                if (PyErr_CheckSignals() == 0) return false;
                interrupted = std::make_exception_ptr(py::error_already_set());
                return true;
            });
            PointLocation found;
            try {
                py::gil_scoped_release release;
                found = locate_points(m.mesh(), points.data(), points.shape(0), threads, cancel);
            } catch (const Error& e) {
                if (interrupted && e.kind() == ErrorKind::Cancelled) std::rethrow_exception(interrupted);
                throw;
            }
            const int64_t n = points.shape(0);
            py::array_t<int32_t> tets(n);
            std::copy(found.tet.begin(), found.tet.end(), tets.mutable_data());
            DoubleArray weights({n, int64_t(4)});
            std::copy(found.weights.begin(), found.weights.end(), weights.mutable_data());
            return py::make_tuple(tets, weights);
        }, py::arg("points"), py::arg("threads") = 0);

    py::class_<Scene>(mod, "Scene")
        .def(py::init<>())
        .def("add", [](Scene& scene, std::shared_ptr<PreparedMesh> mesh, const std::string& field,
                       DoubleArray tf_points, DoubleArray iso_values, DoubleArray iso_rgba, DoubleArray transform,
                       const std::string& emission_field, DoubleArray emission_points) {
            require_shape(tf_points, "tf points", {-1, 5});
            require_shape(iso_values, "isovalues", {-1});
            require_shape(iso_rgba, "isosurface colours", {iso_values.shape(0), 4});
            require_shape(emission_points, "emission points", {-1, 5});
            TransferFunction tf(tf_points.data(), tf_points.shape(0));
            Isosurfaces iso(iso_values.data(), iso_rgba.data(), iso_values.shape(0));
            Emission emission;
            if (emission_points.shape(0) > 0) {
                emission.field = emission_field;
                emission.radiance = TransferFunction(emission_points.data(), emission_points.shape(0));
            }
            return scene.add(std::move(mesh), field, std::move(tf), std::move(iso), affine_from(transform),
                             std::move(emission));
        }, py::arg("mesh"), py::arg("field"), py::arg("tf_points"), py::arg("iso_values"), py::arg("iso_rgba"),
           py::arg("transform"), py::arg("emission_field"), py::arg("emission_points"))
        .def("add_instances", [](Scene& scene, std::shared_ptr<PreparedMesh> mesh, const std::string& field,
                                 DoubleArray tf_points, DoubleArray iso_values, DoubleArray iso_rgba,
                                 DoubleArray transforms, const std::string& emission_field,
                                 DoubleArray emission_points) {
            require_shape(tf_points, "tf points", {-1, 5});
            require_shape(iso_values, "isovalues", {-1});
            require_shape(iso_rgba, "isosurface colours", {iso_values.shape(0), 4});
            require_shape(emission_points, "emission points", {-1, 5});
            require_shape(transforms, "transforms", {-1, 4, 4});
            const TransferFunction tf(tf_points.data(), tf_points.shape(0));
            const Isosurfaces iso(iso_values.data(), iso_rgba.data(), iso_values.shape(0));
            Emission emission;
            if (emission_points.shape(0) > 0) {
                emission.field = emission_field;
                emission.radiance = TransferFunction(emission_points.data(), emission_points.shape(0));
            }
            return scene.add_instances(std::move(mesh), field, tf, iso, transforms.data(), transforms.shape(0),
                                       emission);
        }, py::arg("mesh"), py::arg("field"), py::arg("tf_points"), py::arg("iso_values"), py::arg("iso_rgba"),
           py::arg("transforms"), py::arg("emission_field"), py::arg("emission_points"))
        .def("__len__", &Scene::size);

    py::class_<FrameSettings>(mod, "FrameSettings")
        .def(py::init<>())
        .def_property("mode", [](const FrameSettings& s) { return s.mode == IntegrationMode::Exact ? "exact" : "preint"; },
                      [](FrameSettings& s, const std::string& v) { s.mode = mode_from(v); })
        .def_readwrite("psi_size", &FrameSettings::psi_size)
        .def_readwrite("thin_polynomial", &FrameSettings::thin_polynomial)
        .def_property("normals", [](const FrameSettings& s) { return s.normals == NormalMode::Flat ? "flat" : "smooth"; },
                      [](FrameSettings& s, const std::string& v) { s.normals = normals_from(v); })
        .def_readwrite("opacity_threshold", &FrameSettings::opacity_threshold)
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

    mod.attr("GRID_BYTES_PER_TET") = kGridBytesPerTet;
    mod.attr("GRID_BYTES_PER_NODE") = kGridBytesPerNode;
    mod.def("from_grid", [](DoubleArray values, DoubleArray matrix, int split, py::object mask, DoubleArray support_lo,
                            DoubleArray support_hi, DoubleArray isovalues, bool cull, const std::string& field,
                            int threads, py::object poll, py::list extra_fields, DoubleArray tolerances,
                            bool trilinear, int64_t max_bytes) {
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
        // (name, values of the grid's shape, support lo, support hi) per further field.
        std::vector<DoubleArray> extra_arrays;
        std::vector<GridField> extra;
        for (py::handle item : extra_fields) {
            const py::tuple t = py::cast<py::tuple>(item);
            DoubleArray grid = py::cast<DoubleArray>(t[1]);
            if (grid.ndim() != 3 || grid.shape(0) != nx || grid.shape(1) != ny || grid.shape(2) != nz)
                fail(ErrorKind::InvalidArgument, "fields['", py::cast<std::string>(t[0]), "']: expected the values' shape (",
                     nx, ", ", ny, ", ", nz, ")");
            DoubleArray lo = py::cast<DoubleArray>(t[2]), hi = py::cast<DoubleArray>(t[3]);
            GridField f;
            f.name = py::cast<std::string>(t[0]);
            f.values = grid.data();
            f.support_lo.assign(lo.data(), lo.data() + lo.size());
            f.support_hi.assign(hi.data(), hi.data() + hi.size());
            extra_arrays.push_back(std::move(grid));
            extra.push_back(std::move(f));
        }
        std::function<bool(double)> poll_fn = [poll](double fraction) {
            py::gil_scoped_acquire acquire;
            if (PyErr_CheckSignals() != 0) throw py::error_already_set();
            return !poll.is_none() && py::cast<bool>(poll(fraction));
        };
        // One progress from 0 to 1 over both stages: the tets, then the render geometry
        // (kGridShare: the tets' share of the time on smoke.vdb's 7M-tet conversion, 0.74 s of 1.31 s).
        constexpr double kGridShare = 0.6;
        auto share = [&poll_fn](double lo, double width) -> std::function<bool(double)> {
            return [&poll_fn, lo, width](double f) { return poll_fn(lo + width * f); };
        };
        std::shared_ptr<PreparedMesh> mesh;
        int64_t total = 0, kept = 0, trilinear_tets = 0;
        double max_error = 0.0;
        {
            py::gil_scoped_release release;
            // Tolerances (the main field's, then one per further field) ask for the adaptive conversion.
            const bool adaptive = tolerances.size() > 0;
            GridConversion grid;
            if (adaptive) {
                GridTolerance tolerance;
                tolerance.value = tolerances.data()[0];
                tolerance.extra.assign(tolerances.data() + 1, tolerances.data() + tolerances.size());
                grid = adaptive_grid_to_tets(values.data(), nx, ny, nz, matrix.data(), tolerance, activity, field,
                                             threads, share(0.0, kGridShare), extra, max_bytes);
            } else {
                grid = grid_to_tets(values.data(), nx, ny, nz, matrix.data(), split, activity, field, threads,
                                    share(0.0, kGridShare), extra, trilinear, max_bytes);
            }
            total = grid.cells_total;
            kept = grid.cells_kept;
            max_error = grid.max_node_error;
            trilinear_tets = grid.trilinear_tets;
            GeometryOptions geometry;
            geometry.threads = threads;
            geometry.reorder = false;         // cells, tets and vertices come in Morton order already
            geometry.conforming = true;  // the split's faces match by its templates, the adaptive mesh's by closure
            geometry.progress = share(kGridShare, 1.0 - kGridShare);
            mesh = std::make_shared<PreparedMesh>(std::move(grid.mesh), geometry);
        }
        return py::make_tuple(mesh, total, kept, max_error, trilinear_tets);
    }, py::arg("values"), py::arg("index_to_world"), py::arg("split"), py::arg("mask"), py::arg("support_lo"),
       py::arg("support_hi"), py::arg("isovalues"), py::arg("cull"), py::arg("field"), py::arg("threads"),
       py::arg("poll"), py::arg("extra_fields"), py::arg("tolerances") = DoubleArray(),
       py::arg("trilinear") = false, py::arg("max_bytes") = int64_t(0));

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
        std::copy(tets.begin(), tets.end(), out.mutable_data());
        return out;
    }, py::arg("cell_type"), py::arg("cells"), py::arg("points"));

    // Thread requests (common/parallel.h): 0 to MAX_THREADS, served with at
    // most hardware_threads() threads.
    mod.attr("MAX_THREADS") = kMaxThreadRequest;
    // What one ray walks of a scene (kernels/scene_ray.h); more is left out and counted.
    mod.attr("MAX_RAY_VOLUMES") = kMaxRayVolumes;
    mod.attr("MAX_OVERLAPPING_VOLUMES") = kMaxOverlap;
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
        const PsiTable table = psi_table(n, 0);
        PsiParams view{table->data(), n};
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
