// SPDX-License-Identifier: GPL-3.0-or-later
//
// The CUDA backend, seen from host code that knows nothing of CUDA: whether it
// was compiled and can run here, a field's render arrays in device memory, and
// a frame rendered from them. The kernel is the scene tracer of
// kernels/scene_ray.h with the film stage of kernels/film.h, compiled by nvcc
// from the same headers as the CPU loop; one thread traces one pixel's
// samples.
//
// Builds without nvcc link cuda_stub.cpp instead: cuda_status() says why, and
// the other calls raise a clear error.
#pragma once

#include <cstddef>
#include <memory>
#include <string>
#include <vector>

#include "../render/renderer.h"
#include "device_mesh.h"

namespace tetvol {

struct CudaStatus {
    bool compiled = false;   // this build has the backend
    bool available = false;  // and a usable device with a working driver is here
    std::string reason;      // why not, when either is false
    std::string device;      // name and compute capability of device 0
};

// Never throws: no driver, no device, or a driver too old all give a reason.
CudaStatus cuda_status();


// Raises Error (with the CUDA call and its message) when the device cannot
// take the mesh.
DeviceMeshPtr upload_mesh(const MeshView& view);
std::size_t device_bytes(const DeviceMesh& mesh);

// Renders the plan on the device: bands of rows, one launch each, with
// progress and cancellation between bands. meshes[i]: volume i's field on the
// device (PreparedMesh::device_field); the plan's host views give the counts.
FrameStats render_frame_cuda(FramePlan& plan, const std::vector<const DeviceMesh*>& meshes);

}  // namespace tetvol
