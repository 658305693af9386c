// SPDX-License-Identifier: GPL-3.0-or-later
//
// tetvol._core.from_grid and split_cells: a grid, or cells of other shapes,
// to tets (convert_grid in render/mesh_pipelines.h; mesh/cell_split.h).
#include <pybind11/functional.h>
#include <pybind11/stl.h>

#include <memory>
#include <string>
#include <vector>

#include "../src/mesh/cell_split.h"
#include "../src/render/mesh_pipelines.h"
#include "convert.h"

namespace tetvol::bindings {

namespace {

CellType cell_type_from_name(const std::string& name) {
    if (name == "tetra") return CellType::Tetra;
    if (name == "tetra10") return CellType::Tetra10;
    if (name == "pyramid") return CellType::Pyramid;
    if (name == "wedge") return CellType::Wedge;
    if (name == "hexahedron") return CellType::Hexahedron;
    fail(ErrorKind::UnsupportedCell, "cell type '", name, "' cannot be split into tetrahedra");
}

std::vector<double> values_of(const DoubleArray& a) { return std::vector<double>(a.data(), a.data() + a.size()); }

py::tuple from_grid(DoubleArray values, DoubleArray matrix, int split, py::object mask, DoubleArray support_lo,
                    DoubleArray support_hi, DoubleArray isovalues, bool cull, const std::string& field, int threads,
                    py::object poll, py::list fields, DoubleArray tolerances, bool trilinear, int64_t max_bytes) {
    if (values.ndim() != 3)
        fail(ErrorKind::InvalidArgument, "values: expected a 3-D array (nx, ny, nz), got ", values.ndim(),
             " dimensions");
    require_shape(matrix, "index_to_world", {4, 4});
    GridRequest r;
    r.values = values.data();
    r.nx = values.shape(0);
    r.ny = values.shape(1);
    r.nz = values.shape(2);
    r.index_to_world = matrix.data();
    r.split = split;
    py::array_t<uint8_t, py::array::c_style> mask_array;
    if (!mask.is_none()) {
        mask_array = py::cast<py::array_t<uint8_t, py::array::c_style>>(mask);
        require_shape(mask_array, "active", {r.nx - 1, r.ny - 1, r.nz - 1});
        r.activity.mask = mask_array.data();
    }
    r.activity.cull_by_value = cull;
    r.activity.support_lo = values_of(support_lo);
    r.activity.support_hi = values_of(support_hi);
    r.activity.isovalues = values_of(isovalues);
    r.field = field;
    // (name, values of the grid's shape, support lo, support hi) per further field.
    std::vector<DoubleArray> extra_arrays;
    for (py::handle item : fields) {
        const py::tuple t = py::cast<py::tuple>(item);
        DoubleArray grid = py::cast<DoubleArray>(t[1]);
        if (grid.ndim() != 3 || grid.shape(0) != r.nx || grid.shape(1) != r.ny || grid.shape(2) != r.nz)
            fail(ErrorKind::InvalidArgument, "fields['", py::cast<std::string>(t[0]), "']: expected the values' shape (",
                 r.nx, ", ", r.ny, ", ", r.nz, ")");
        GridField f;
        f.name = py::cast<std::string>(t[0]);
        f.values = grid.data();
        f.support_lo = values_of(py::cast<DoubleArray>(t[2]));
        f.support_hi = values_of(py::cast<DoubleArray>(t[3]));
        extra_arrays.push_back(std::move(grid));
        r.extra.push_back(std::move(f));
    }
    r.tolerances = values_of(tolerances);
    r.trilinear = trilinear;
    r.max_bytes = max_bytes;
    r.threads = threads;
    r.progress = [poll](double fraction) {
        py::gil_scoped_acquire acquire;
        if (PyErr_CheckSignals() != 0) throw py::error_already_set();
        return !poll.is_none() && py::cast<bool>(poll(fraction));
    };
    ConvertedGrid out;
    {
        py::gil_scoped_release release;
        out = convert_grid(r);
    }
    return py::make_tuple(out.mesh, out.cells_total, out.cells_kept, out.max_node_error, out.trilinear_tets);
}

}  // namespace

void bind_grid(py::module_& mod) {
    mod.attr("GRID_BYTES_PER_TET") = kGridBytesPerTet;
    mod.attr("GRID_BYTES_PER_NODE") = kGridBytesPerNode;
    mod.def("from_grid", &from_grid, py::arg("values"), py::arg("index_to_world"), py::arg("split"), py::arg("mask"),
            py::arg("support_lo"), py::arg("support_hi"), py::arg("isovalues"), py::arg("cull"), py::arg("field"),
            py::arg("threads"), py::arg("poll"), py::arg("fields"), py::arg("tolerances") = DoubleArray(),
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
}

}  // namespace tetvol::bindings
