// SPDX-License-Identifier: GPL-3.0-or-later
//
// The one exception type of the core library. Host code throws it with a kind
// and a message that names the array, the index and the value; the bindings
// turn each kind into its own Python exception class. Kernels never throw.
#pragma once

#include <sstream>
#include <stdexcept>
#include <string>

namespace tetvol {

enum class ErrorKind {
    InvalidArgument,  // wrong shape, size or option
    NonFinite,        // NaN or Inf in coordinates or scalars
    IndexOutOfRange,  // a tet refers to a vertex that does not exist
    RepeatedVertex,   // the same vertex twice in one tet
    NonManifold,      // a face shared by more than two tets
    UnsupportedCell,  // a cell type the splitter cannot handle
    Cancelled,        // the caller asked to stop
    Device,           // no usable GPU for an explicit request, or a GPU call failed
    OverBudget,       // the work would take more memory than its budget
    Internal,         // a bug: an invariant of the library failed
};

class Error : public std::runtime_error {
public:
    Error(ErrorKind kind, const std::string& message) : std::runtime_error(message), m_kind(kind) {}
    ErrorKind kind() const { return m_kind; }

private:
    ErrorKind m_kind;
};

// Builds a message from streamable parts: fail(ErrorKind::NonFinite, "points[", i, "] = ", x).
template <typename... Parts>
[[noreturn]] void fail(ErrorKind kind, const Parts&... parts) {
    std::ostringstream out;
    (out << ... << parts);
    throw Error(kind, out.str());
}

}  // namespace tetvol
