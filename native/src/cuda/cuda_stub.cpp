// SPDX-License-Identifier: GPL-3.0-or-later
//
// The CUDA backend's entry points in a build without nvcc: it reports itself
// not compiled, and any use raises a clear error.
#include "../common/errors.h"
#include "cuda_backend.h"

namespace tetvol {

class DeviceMesh {};

void DeviceMeshDeleter::operator()(DeviceMesh* mesh) const noexcept { delete mesh; }

CudaStatus cuda_status() {
    CudaStatus status;
    status.reason = "this build of tetvol has no CUDA backend (CMake found no CUDA compiler)";
    return status;
}

DeviceMeshPtr upload_mesh(const MeshView&) { fail(ErrorKind::Device, cuda_status().reason); }

std::size_t device_bytes(const DeviceMesh&) { return 0; }

FrameStats render_frame_cuda(FramePlan&, const std::vector<const DeviceMesh*>&) {
    fail(ErrorKind::Device, cuda_status().reason);
}

}  // namespace tetvol
