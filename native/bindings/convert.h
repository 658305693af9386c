// SPDX-License-Identifier: GPL-3.0-or-later
//
// What the binding files share: array types, shape checks that name the
// argument, read-only views of the core's memory, Python values to the core's,
// the export of the core's field lists (common/field_list.h) by one loop, and
// Ctrl-C while the core works. The binding files (bind_*.cpp, one per class or
// group of functions, each a list of .defs) convert types and call the core:
// no pipeline or rule of the core's lives in them.
#pragma once

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <exception>
#include <functional>
#include <initializer_list>
#include <utility>
#include <vector>

#include "../src/common/affine.h"
#include "../src/common/errors.h"
#include "../src/common/vec.h"
#include "../src/kernels/camera.h"
#include "../src/render/frame.h"

namespace tetvol::bindings {

namespace py = pybind11;

using DoubleArray = py::array_t<double, py::array::c_style>;
using FloatArray = py::array_t<float, py::array::c_style>;
using Int64Array = py::array_t<int64_t, py::array::c_style>;

// Raises Error(InvalidArgument) naming `name` where a's shape is not `shape`
// (an extent of -1 takes any size).
void require_shape(const py::array& a, const char* name, std::initializer_list<py::ssize_t> shape);

// A read-only NumPy view of memory owned by `owner`.
template <typename T>
py::array view_of(const T* data, std::vector<py::ssize_t> shape, py::handle owner) {
    py::array_t<T> out(shape, data, owner);
    out.attr("setflags")(py::arg("write") = false);
    return std::move(out);
}

Vec3d vec3_from(const py::handle& h, const char* name);
CameraView camera_from(const py::dict& camera);
// A scene volume's 4 x 4 object-to-world matrix, by the core's one rule of affine maps (checked_affine).
Affine3d affine_from(DoubleArray matrix);

inline py::object to_python(const Vec3d& v) { return py::make_tuple(v.x, v.y, v.z); }
inline py::object to_python(const Backend& b) { return py::str(b == Backend::Cuda ? "cuda" : "cpu"); }
template <class T>
py::object to_python(const T& value) {
    return py::cast(value);
}

// The fields of a struct declared by a field list, by name into d; those only
// the CUDA backend measures only where `device`.
template <class Fields>
void export_fields(const Fields& fields, py::dict& d, bool device = false) {
    fields.for_each_field([&](const char* name, const auto& value, bool device_only) {
        if (!device_only || device) d[name] = to_python(value);
    });
}

// Ctrl-C while the core works: poll() asks Python's signal handlers (taking
// the GIL) and keeps the exception a handler raised; run(work) raises that
// exception in place of the core's Cancelled it led to. `work` releases the
// GIL itself.
class Interrupt {
public:
    std::function<bool()> poll() {
        return [this] {
            py::gil_scoped_acquire acquire;
            if (PyErr_CheckSignals() == 0) return false;
            m_raised = std::make_exception_ptr(py::error_already_set());
            return true;
        };
    }
    template <class Work>
    auto run(Work&& work) -> decltype(work()) {
        try {
            return work();
        } catch (const Error& e) {
            if (m_raised && e.kind() == ErrorKind::Cancelled) std::rethrow_exception(m_raised);
            throw;
        }
    }

private:
    std::exception_ptr m_raised;
};

void bind_mesh(py::module_& mod);
void bind_scene(py::module_& mod);
void bind_frame(py::module_& mod);
void bind_grid(py::module_& mod);
void bind_numerics(py::module_& mod);

}  // namespace tetvol::bindings
