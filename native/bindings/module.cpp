// SPDX-License-Identifier: GPL-3.0-or-later
//
// tetvol._core, the Python bindings of the core library: the module, its
// version, and tetvol::Error turned into the matching exception of
// tetvol.errors. Each bind_*.cpp is one class or group of functions, a list of
// .defs that check dtypes and shapes (naming the argument), convert types,
// release the GIL around native work and call the core (convert.h says what
// they share). Logic lives in the core library or in the Python package.
#include <pybind11/pybind11.h>

#include "../src/common/errors.h"
#include "convert.h"

#ifndef TETVOL_VERSION
#define TETVOL_VERSION "0.0.0"
#endif

namespace py = pybind11;
using namespace tetvol;

namespace {

const char* exception_name(ErrorKind kind) {
    switch (kind) {
        case ErrorKind::InvalidArgument: return "InvalidArgumentError";
        case ErrorKind::NonFinite: return "NonFiniteError";
        case ErrorKind::IndexOutOfRange: return "IndexOutOfRangeError";
        case ErrorKind::RepeatedVertex: return "RepeatedVertexError";
        case ErrorKind::NonManifold: return "NonManifoldError";
        case ErrorKind::UnsupportedCell: return "UnsupportedCellError";
        case ErrorKind::Cancelled: return "CancelledError";
        case ErrorKind::Device: return "BackendUnavailableError";
        case ErrorKind::OverBudget: return "MemoryBudgetError";
        case ErrorKind::Internal: return "InternalError";
    }
    return "InvalidArgumentError";
}

}  // namespace

PYBIND11_MODULE(_core, mod) {
    mod.doc() = "tetvol native core: tetrahedral mesh preprocessing and CPU ray casting";
    mod.attr("__version__") = TETVOL_VERSION;

    py::register_exception_translator([](std::exception_ptr p) {
        try {
            if (p) std::rethrow_exception(p);
        } catch (const Error& e) {
            try {
                py::object cls = py::module_::import("tetvol.errors").attr(exception_name(e.kind()));
                PyErr_SetString(cls.ptr(), e.what());
            } catch (const py::error_already_set&) {
                PyErr_SetString(PyExc_RuntimeError, e.what());
            }
        }
    });

    bindings::bind_mesh(mod);
    bindings::bind_scene(mod);
    bindings::bind_frame(mod);
    bindings::bind_grid(mod);
    bindings::bind_numerics(mod);
}
