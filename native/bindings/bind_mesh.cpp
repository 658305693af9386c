// SPDX-License-Identifier: GPL-3.0-or-later
//
// tetvol._core.TetMesh: the core's PreparedMesh (a validated TetMesh and its
// render geometry), made by build_mesh (render/mesh_pipelines.h).
#include <pybind11/stl.h>

#include <algorithm>
#include <map>
#include <memory>
#include <string>

#include "../src/mesh/gradients.h"
#include "../src/mesh/point_location.h"
#include "../src/render/mesh_pipelines.h"
#include "convert.h"

namespace tetvol::bindings {

namespace {

// name -> values, each a 1-D array (its length is TetMesh's to check).
std::map<std::string, std::vector<double>> value_arrays(const py::dict& arrays, const char* what, int64_t count) {
    std::map<std::string, std::vector<double>> out;
    for (auto item : arrays) {
        const std::string name = py::cast<std::string>(item.first);
        DoubleArray values = py::cast<DoubleArray>(item.second);
        if (values.ndim() != 1)
            fail(ErrorKind::InvalidArgument, what, "['", name, "']: expected a 1-D array of ", count,
                 " values, got ", values.ndim(), " dimensions");
        out[name] = std::vector<double>(values.data(), values.data() + values.shape(0));
    }
    return out;
}

std::shared_ptr<PreparedMesh> make_mesh(DoubleArray points, Int64Array tets, py::dict fields, int threads, bool reorder,
                                        py::dict gradients, py::dict cell_fields) {
    require_shape(points, "points", {-1, 3});
    require_shape(tets, "tets", {-1, 4});
    const int64_t n = points.shape(0);
    MeshArrays arrays;
    arrays.points.assign(points.data(), points.data() + 3 * n);
    arrays.tets = tets.data();
    arrays.num_tets = tets.shape(0);
    arrays.fields = value_arrays(fields, "point_data", n);
    arrays.cell_fields = value_arrays(cell_fields, "cell_data", tets.shape(0));
    for (auto item : gradients) {
        const std::string name = py::cast<std::string>(item.first);
        DoubleArray g = py::cast<DoubleArray>(item.second);
        require_shape(g, ("point_gradients['" + name + "']").c_str(), {n, 3});
        arrays.gradients[name] = UninitializedVector<double>(g.data(), g.data() + 3 * n);
    }
    Interrupt interrupt;
    const std::function<bool()> poll = interrupt.poll();
    return interrupt.run([&] {
        py::gil_scoped_release release;
        return build_mesh(std::move(arrays), threads, reorder, poll);
    });
}

// Three values per row, as an (rows, 3) array.
DoubleArray xyz_rows(const std::vector<double>& values, int64_t rows) {
    DoubleArray out({rows, int64_t(3)});
    std::copy(values.begin(), values.end(), out.mutable_data());
    return out;
}

}  // namespace

void bind_mesh(py::module_& mod) {
    // Per-point values prepared for one mesh (PreparedMesh::prepare_values), opaque to Python.
    py::class_<PreparedField, std::shared_ptr<PreparedField>>(mod, "PreparedValues")
        .def_property_readonly("range", [](const PreparedField& f) { return py::make_tuple(f.min_value, f.max_value); })
        .def_property_readonly("seconds", [](const PreparedField& f) { return f.seconds; });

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
        .def_property_readonly("report", [](const PreparedMesh& m) {
            py::dict d;
            export_fields(m.mesh().report(), d);
            return d;
        })
        .def_property_readonly("construction_seconds", [](const PreparedMesh& m) { return m.mesh().construction_seconds(); })
        .def_property_readonly("geometry_seconds", &PreparedMesh::geometry_seconds)
        .def_property_readonly("bytes_per_tet", &PreparedMesh::bytes_per_tet)
        .def_property_readonly("trilinear_cells", [](const PreparedMesh& m) { return m.mesh().grid_cells().num_cells; })
        .def_property_readonly("tet_cells", [](const PreparedMesh& m) {
            // Per tet, the trilinear cell whose interpolant it renders (an index into cell_points), or -1.
            const GridCells& cells = m.mesh().grid_cells();
            py::array_t<int32_t> out(m.mesh().num_tets());
            int32_t* o = out.mutable_data();
            for (int64_t t = 0; t < m.mesh().num_tets(); ++t) o[t] = static_cast<int32_t>(cells.cell_of(t));
            return out;
        })
        .def_property_readonly("cell_points", [](const PreparedMesh& m) {
            // Per trilinear cell, its eight corners' points by grid parity ((i & 1) << 2 | (j & 1) << 1 | (k & 1)).
            const GridCells& cells = m.mesh().grid_cells();
            py::array_t<int32_t> out({cells.num_cells, int64_t(8)});
            cells.corner_points(m.mesh().tets(), out.mutable_data());
            return out;
        })
        .def_property_readonly("memory_bytes", &PreparedMesh::memory_bytes)
        .def("prepare_field", [](PreparedMesh& m, const std::string& name, int threads) {
            py::gil_scoped_release release;
            const PreparedField& f = m.field(name, threads, !m.mesh().require_field(name));
            return py::make_tuple(f.seconds, f.min_value, f.max_value);
        }, py::arg("name"), py::arg("threads") = 0)
        .def("prepare_values", [](const PreparedMesh& m, DoubleArray values, int threads) {
            require_shape(values, "point values", {m.mesh().num_points()});
            std::vector<double> v(values.data(), values.data() + values.size());
            py::gil_scoped_release release;
            return std::const_pointer_cast<PreparedField>(m.prepare_values(v, threads));
        }, py::arg("values"), py::arg("threads") = 0)
        .def("tet_gradients", [](const PreparedMesh& pm, const std::string& name, int threads) {
            const TetMesh& m = pm.mesh();
            const auto& values = m.field(name);
            std::vector<double> g;
            {
                py::gil_scoped_release release;
                g = tet_gradients(m.points().data(), m.tets().data(), m.num_tets(), values.data(), threads);
            }
            return xyz_rows(g, m.num_tets());
        }, py::arg("name"), py::arg("threads") = 0)
        .def("vertex_gradients", [](const PreparedMesh& pm, const std::string& name, int threads) {
            std::vector<double> g;
            {
                py::gil_scoped_release release;  // a grid's gradients may be computed here (LazyGradients)
                g = pm.mesh().field_gradients(name, threads);
            }
            return xyz_rows(g, pm.mesh().num_points());
        }, py::arg("name"), py::arg("threads") = 0)
        .def("first_tets_of", [](const PreparedMesh& m, py::array_t<int64_t, py::array::c_style | py::array::forcecast> points,
                                 int threads) {
            if (points.ndim() != 1) fail(ErrorKind::InvalidArgument, "first_tets_of: points must be a 1-D index array");
            const int64_t n = points.shape(0), count = m.mesh().num_points();
            for (int64_t i = 0; i < n; ++i)
                if (points.data()[i] < 0 || points.data()[i] >= count)
                    fail(ErrorKind::InvalidArgument, "first_tets_of: point index ", points.data()[i], " at ", i,
                         " is outside [0, ", count, ")");
            std::vector<int32_t> tets;
            {
                py::gil_scoped_release release;
                tets = first_tets_of(m.mesh(), points.data(), n, threads);
            }
            py::array_t<int32_t> out(n);
            std::copy(tets.begin(), tets.end(), out.mutable_data());
            return out;
        }, py::arg("points"), py::arg("threads") = 0)
        .def("locate", [](const PreparedMesh& m, py::object point, int threads) {
            const Vec3d p = vec3_from(point, "point");
            py::gil_scoped_release release;
            const int32_t r = m.locate(p, threads);
            return r < 0 ? -1 : m.mesh_tet(r);
        }, py::arg("point"), py::arg("threads") = 0)
        .def("locate_points", [](const PreparedMesh& m, DoubleArray points, int threads) {
            require_shape(points, "points", {-1, 3});
            Interrupt interrupt;  // Ctrl-C stops it, as mesh construction
            Canceller cancel(interrupt.poll());
            const PointLocation found = interrupt.run([&] {
                py::gil_scoped_release release;
                return locate_points(m.mesh(), points.data(), points.shape(0), threads, cancel);
            });
            const int64_t n = points.shape(0);
            py::array_t<int32_t> tets(n);
            std::copy(found.tet.begin(), found.tet.end(), tets.mutable_data());
            DoubleArray weights({n, int64_t(4)});
            std::copy(found.weights.begin(), found.weights.end(), weights.mutable_data());
            return py::make_tuple(tets, weights);
        }, py::arg("points"), py::arg("threads") = 0);
}

}  // namespace tetvol::bindings
