// SPDX-License-Identifier: GPL-3.0-or-later
//
// The core's numerics and limits as Python sees them: psi (reference, closed
// form, table, thin polynomial) and the special functions, for the tests;
// thread and scene limits; the CUDA backend's status.
#include <pybind11/stl.h>

#include <cmath>
#include <string>

#include "../src/common/parallel.h"
#include "../src/cuda/cuda_backend.h"
#include "../src/kernels/psi.h"
#include "../src/kernels/scene_ray.h"
#include "../src/kernels/special_functions.h"
#include "../src/render/psi_table.h"
#include "convert.h"

namespace tetvol::bindings {

namespace {

template <typename F>
py::array_t<float> map_floats(FloatArray x, F f) {
    py::array_t<float> out(x.request().shape);
    const float* in = x.data();
    float* o = out.mutable_data();
    for (py::ssize_t i = 0; i < x.size(); ++i) o[i] = f(in[i]);
    return out;
}

template <typename F>
py::array_t<float> map_float_pairs(FloatArray a, FloatArray b, F f) {
    if (a.size() != b.size()) fail(ErrorKind::InvalidArgument, "a and b must have the same size");
    py::array_t<float> out(a.request().shape);
    for (py::ssize_t i = 0; i < a.size(); ++i) out.mutable_data()[i] = f(a.data()[i], b.data()[i]);
    return out;
}

}  // namespace

void bind_numerics(py::module_& mod) {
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
        return map_float_pairs(a, b, [](float a_i, float b_i) {
            const float x = psi_clamp_depth(a_i), y = psi_clamp_depth(b_i);
            return psi_exact<Scalar>(x, y, expf(-0.5f * (x + y)));
        });
    });
    mod.def("psi_lookup", [](FloatArray a, FloatArray b, int n) {
        const PsiTable table = psi_table(n, 0);
        const PsiParams view{table->data(), n};
        return map_float_pairs(a, b, [&view](float a_i, float b_i) { return psi_lookup<Scalar>(view, a_i, b_i); });
    });
    mod.def("psi_thin", [](FloatArray a, FloatArray b) {
        return map_float_pairs(a, b, [](float a_i, float b_i) { return psi_thin<float>(a_i, b_i); });
    });
    // (Lambdas, not the functions' addresses: the kernels' functions are forced inline.)
    mod.def("exp_thin", [](FloatArray x) { return map_floats(x, [](float v) { return exp_thin<float>(v); }); });
    mod.def("exp_nonpositive",
            [](FloatArray x) { return map_floats(x, [](float v) { return exp_nonpositive<float>(v); }); });
    mod.def("erfcx", [](FloatArray x) { return map_floats(x, [](float v) { return erfcx_f<float>(v); }); });
    mod.def("dawson", [](FloatArray x) { return map_floats(x, [](float v) { return dawson_f<float>(v); }); });
}

}  // namespace tetvol::bindings
