// SPDX-License-Identifier: GPL-3.0-or-later
#include "convert.h"

#include <pybind11/stl.h>

#include <string>

namespace tetvol::bindings {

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

Vec3d vec3_from(const py::handle& h, const char* name) {
    auto seq = py::cast<std::vector<double>>(h);
    if (seq.size() != 3) fail(ErrorKind::InvalidArgument, name, ": expected 3 numbers, got ", seq.size());
    return Vec3d{seq[0], seq[1], seq[2]};
}

CameraView camera_from(const py::dict& camera) {
    CameraView cam;
    const std::string projection = py::cast<std::string>(camera["projection"]);
    if (projection == "rays") {  // a ray list: the rays are the caller's to attach (they must outlive the frame)
        cam.projection = Projection::Rays;
        cam.near_dist = py::cast<double>(camera["near"]);
        cam.far_dist = py::cast<double>(camera["far"]);
        return cam;
    }
    if (projection == "perspective") cam.projection = Projection::Perspective;
    else if (projection == "orthographic") cam.projection = Projection::Orthographic;
    else fail(ErrorKind::InvalidArgument, "camera projection must be 'perspective', 'orthographic' or 'rays', got '",
              projection, "'");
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

}  // namespace tetvol::bindings
