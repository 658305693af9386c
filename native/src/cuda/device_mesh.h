// SPDX-License-Identifier: GPL-3.0-or-later
//
// A field's render arrays in GPU memory, as host code that knows nothing of
// CUDA holds them: an opaque object freed through the backend (cuda_backend.cu,
// or cuda_stub.cpp in a build without nvcc).
#pragma once

#include <memory>

namespace tetvol {

class DeviceMesh;
struct DeviceMeshDeleter {
    void operator()(DeviceMesh* mesh) const noexcept;
};
using DeviceMeshPtr = std::unique_ptr<DeviceMesh, DeviceMeshDeleter>;

}  // namespace tetvol
