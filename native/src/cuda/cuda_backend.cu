// SPDX-License-Identifier: GPL-3.0-or-later
//
// CUDA backend (see cuda_backend.h). The kernel is trace_scene_ray from
// kernels/scene_ray.h with the film of kernels/film.h, one thread per pixel:
// the same code the CPU runs for a ray that meets several volumes. Plain
// device allocations (no managed memory), each call checked; a failure
// becomes an Error of kind Device naming the call.
//
// Floating point: nvcc fuses multiply-adds by default. The vertex projection,
// whose bits must agree wherever a vertex is projected, is written with
// explicit round-to-nearest intrinsics (mul_rn/add_rn, common/vec.h), and
// the exit-face decision rests on exact signs (kernels/ray_frame.h: filtered
// products with a bound that also holds for a fused product, then an exact
// double fallback), so fusing elsewhere changes values by rounding only,
// never which face a ray leaves through.
#include "cuda_backend.h"

#include <cuda_runtime.h>

#include <algorithm>
#include <chrono>
#include <map>
#include <mutex>
#include <utility>
#include <vector>

#include "../common/errors.h"
#include "../kernels/film.h"
#include "../kernels/scene_ray.h"

namespace tetvol {

namespace {

void check(cudaError_t status, const char* what) {
    if (status != cudaSuccess)
        fail(ErrorKind::Device, "CUDA ", what, " failed: ", cudaGetErrorName(status), " (",
             cudaGetErrorString(status), ")");
}

// One device allocation, freed with the object.
class DeviceBuffer {
public:
    DeviceBuffer() = default;
    DeviceBuffer(const DeviceBuffer&) = delete;
    DeviceBuffer& operator=(const DeviceBuffer&) = delete;
    DeviceBuffer(DeviceBuffer&& other) noexcept { *this = std::move(other); }
    DeviceBuffer& operator=(DeviceBuffer&& other) noexcept {
        std::swap(data_, other.data_);
        std::swap(bytes_, other.bytes_);
        return *this;
    }
    ~DeviceBuffer() {
        if (data_) cudaFree(data_);
    }

    // Allocates `bytes` (nothing for 0) and copies `source` there if given.
    void assign(const void* source, size_t bytes, const char* what) {
        if (bytes == 0) return;
        check(cudaMalloc(&data_, bytes), what);
        bytes_ = bytes;
        if (source) check(cudaMemcpy(data_, source, bytes, cudaMemcpyHostToDevice), what);
    }
    template <class T>
    T* get() const {
        return static_cast<T*>(data_);
    }
    size_t bytes() const { return bytes_; }

private:
    void* data_ = nullptr;
    size_t bytes_ = 0;
};

template <class T>
DeviceBuffer upload(const T* source, int64_t count, const char* what) {
    DeviceBuffer buffer;
    if (source && count > 0) buffer.assign(source, sizeof(T) * static_cast<size_t>(count), what);
    return buffer;
}

// Counters of one band of rows, summed per warp before the atomics.
struct DeviceCounters {
    unsigned long long steps, reentries, cap_hits, degenerate, face_tests, nan_pixels, dropped_volumes;
    unsigned int max_steps;
};

__device__ void add_counter(unsigned long long* total, uint64_t value) {
    const unsigned int sum = __reduce_add_sync(0xffffffffu, static_cast<unsigned int>(value));
    if ((threadIdx.x & 31) == 0 && sum) atomicAdd(total, static_cast<unsigned long long>(sum));
}

template <IntegrationMode Mode>
__global__ void trace_band(const InstanceView* volumes, const int32_t* all, int32_t num_volumes, CameraView cam,
                           FilmParams film, int32_t row0, int32_t rows, float* rgba, float* depth,
                           DeviceCounters* counters) {
    // Blocks are one warp wide, so a warp's lanes are all live for the
    // reductions; lanes outside the image count zeros.
    const int32_t x = blockIdx.x * blockDim.x + threadIdx.x;
    const int32_t y = row0 + blockIdx.y;
    RayCounters local;
    if (x < cam.width && y < row0 + rows) {
        float pixel[4] = {0, 0, 0, 0};
        float z = INFINITY;
        const int32_t n = film.samples_per_axis;
        for (int32_t sy = y * n; sy < (y + 1) * n; ++sy)
            for (int32_t sx = x * n; sx < (x + 1) * n; ++sx) {
                Vec3d origin, dir;
                sample_ray(cam, film, sx, sy, origin, dir);
                PixelOut out;
                trace_scene_ray<Mode>(volumes, all, num_volumes, cam.projection, origin, dir, cam.near_dist,
                                      cam.far_dist, out, local, nullptr);
                film_add(film, pixel, &z, out.rgba, film_depth(cam, film, out.depth, to_float(dir)));
            }
        film_finish(film, pixel);
        const int64_t index = static_cast<int64_t>(y - row0) * cam.width + x;
        for (int c = 0; c < 4; ++c) rgba[4 * index + c] = pixel[c];
        depth[index] = z;
    }
    add_counter(&counters->steps, local.steps);
    add_counter(&counters->reentries, local.reentries);
    add_counter(&counters->cap_hits, local.cap_hits);
    add_counter(&counters->degenerate, local.degenerate);
    add_counter(&counters->face_tests, local.face_tests);
    add_counter(&counters->nan_pixels, local.nan_pixels);
    add_counter(&counters->dropped_volumes, local.dropped_volumes);
    const unsigned int most = __reduce_max_sync(0xffffffffu, local.max_steps);
    if ((threadIdx.x & 31) == 0 && most) atomicMax(&counters->max_steps, most);
}

}  // namespace

class DeviceMesh {
public:
    explicit DeviceMesh(const MeshView& host) : view(host) {
        next = upload(host.next, 4 * int64_t(host.num_tets), "upload of the tet neighbours");
        vertex_xor = upload(host.vertex_xor, host.num_tets, "upload of the tet vertex words");
        verts = upload(host.verts, host.num_verts, "upload of the vertices");
        grads = upload(host.grads, host.grads ? host.num_verts : 0, "upload of the vertex gradients");
        cells = upload(host.cell_values, host.cell_values ? host.num_tets : 0, "upload of the cell values");
        faces = upload(host.faces, host.num_faces, "upload of the boundary faces");
        adjacent = upload(host.face_adjacent, host.face_adjacent ? 3 * int64_t(host.num_faces) : 0,
                          "upload of the boundary face links");
        nodes = upload(host.nodes, host.num_nodes, "upload of the boundary BVH");
        view.next = next.get<int32_t>();
        view.vertex_xor = vertex_xor.get<int32_t>();
        view.verts = verts.get<Vec4f>();
        view.grads = grads.get<Vec3f>();
        view.cell_values = cells.get<float>();
        view.faces = faces.get<BoundaryFace>();
        view.face_adjacent = adjacent.get<int32_t>();
        view.nodes = nodes.get<BvhWideNode>();
    }

    size_t bytes() const {
        return next.bytes() + vertex_xor.bytes() + verts.bytes() + grads.bytes() + cells.bytes() + faces.bytes() +
               adjacent.bytes() + nodes.bytes();
    }

    MeshView view;  // the host view's counts and bounds, with device pointers

private:
    DeviceBuffer next, vertex_xor, verts, grads, cells, faces, adjacent, nodes;
};

void DeviceMeshDeleter::operator()(DeviceMesh* mesh) const noexcept { delete mesh; }

CudaStatus cuda_status() {
    CudaStatus status;
    status.compiled = true;
    int count = 0;
    const cudaError_t err = cudaGetDeviceCount(&count);
    if (err == cudaErrorInsufficientDriver) {
        status.reason = "no NVIDIA driver, or one older than this build's CUDA runtime " +
                        std::to_string(CUDART_VERSION / 1000) + "." + std::to_string(CUDART_VERSION % 1000 / 10) +
                        " needs";
        cudaGetLastError();
        return status;
    }
    if (err != cudaSuccess) {
        status.reason = std::string("no usable CUDA device: ") + cudaGetErrorString(err);
        cudaGetLastError();  // clear the sticky-free error state for later calls
        return status;
    }
    if (count == 0) {
        status.reason = "no CUDA device found";
        return status;
    }
    cudaDeviceProp prop;
    if (cudaGetDeviceProperties(&prop, 0) != cudaSuccess) {
        status.reason = "the properties of CUDA device 0 could not be read";
        cudaGetLastError();
        return status;
    }
    status.device = std::string(prop.name) + " (compute capability " + std::to_string(prop.major) + "." +
                    std::to_string(prop.minor) + ")";
    // The build holds code for 8.0 and 9.0 and PTX for 9.0 and newer.
    if (prop.major < 8) {
        status.reason = status.device + " is older than the compute capability 8.0 this build targets";
        return status;
    }
    status.available = true;
    return status;
}

DeviceMeshPtr upload_mesh(const MeshView& view) {
    const CudaStatus status = cuda_status();
    if (!status.available) fail(ErrorKind::Device, "the CUDA backend cannot run here: ", status.reason);
    return DeviceMeshPtr(new DeviceMesh(view));
}

size_t device_bytes(const DeviceMesh& mesh) { return mesh.bytes(); }

FrameStats render_frame_cuda(FramePlan& plan, const std::vector<const DeviceMesh*>& meshes) {
    using Clock = std::chrono::steady_clock;
    FrameStats stats;
    const auto setup_start = Clock::now();
    const CameraView& cam = plan.camera;
    const int32_t nv = static_cast<int32_t>(plan.volumes.size());

    // The volumes with their arrays on the device: mesh arrays from the
    // meshes' caches; transfer functions, isosurfaces and the psi table per
    // frame (a few kilobytes, and 1 MB for a 512^2 table).
    std::vector<DeviceBuffer> buffers;
    buffers.reserve(static_cast<size_t>(5 * nv));
    std::vector<InstanceView> volumes = plan.volumes;
    DeviceBuffer psi;
    for (int32_t i = 0; i < nv; ++i) {
        InstanceView& v = volumes[i];
        v.mesh = meshes[i]->view;
        RenderParams& p = v.params;
        const int32_t k = p.tf.n;
        buffers.push_back(upload(p.tf.values, k, "upload of a transfer function"));
        p.tf.values = buffers.back().get<float>();
        buffers.push_back(upload(p.tf.rgbt, k, "upload of a transfer function"));
        p.tf.rgbt = buffers.back().get<Vec4f>();
        buffers.push_back(upload(p.tf.inv_width, k > 1 ? k - 1 : 0, "upload of a transfer function"));
        p.tf.inv_width = buffers.back().get<float>();
        buffers.push_back(upload(p.iso.values, p.iso.n, "upload of the isovalues"));
        p.iso.values = buffers.back().get<float>();
        buffers.push_back(upload(p.iso.color_opacity, p.iso.n, "upload of the isosurface colours"));
        p.iso.color_opacity = buffers.back().get<Vec4f>();
        if (p.integration.psi.data) {
            if (!psi.get<float>()) {
                const int64_t n = static_cast<int64_t>(p.integration.psi.n) * p.integration.psi.n;
                psi = upload(p.integration.psi.data, n, "upload of the psi table");
            }
            p.integration.psi.data = psi.get<float>();
        }
    }
    DeviceBuffer device_volumes = upload(volumes.data(), nv, "upload of the scene");
    std::vector<int32_t> all(static_cast<size_t>(nv));
    for (int32_t i = 0; i < nv; ++i) all[i] = i;
    DeviceBuffer device_all = upload(all.data(), nv, "upload of the scene");

    // Bands of rows: enough launches for progress and prompt cancellation,
    // each large enough to fill the device.
    const int32_t band = std::max<int32_t>(16, (cam.height + 15) / 16);
    const size_t band_pixels = static_cast<size_t>(band) * cam.width;
    DeviceBuffer rgba, depth, counters;
    rgba.assign(nullptr, 4 * sizeof(float) * band_pixels, "allocation of the image");
    depth.assign(nullptr, sizeof(float) * band_pixels, "allocation of the depth image");
    counters.assign(nullptr, sizeof(DeviceCounters), "allocation of the counters");
    check(cudaMemset(counters.get<void>(), 0, sizeof(DeviceCounters)), "clearing of the counters");
    cudaEvent_t start_event, stop_event;
    check(cudaEventCreate(&start_event), "event creation");
    check(cudaEventCreate(&stop_event), "event creation");
    struct Events {
        cudaEvent_t a, b;
        ~Events() {
            cudaEventDestroy(a);
            cudaEventDestroy(b);
        }
    } events{start_event, stop_event};
    stats.setup_seconds = std::chrono::duration<double>(Clock::now() - setup_start).count();

    const auto render_start = Clock::now();
    const int32_t bands = (cam.height + band - 1) / band;
    stats.tiles_total = bands;
    const int64_t n = plan.film.samples_per_axis;
    stats.rays = static_cast<int64_t>(cam.width) * cam.height * n * n;
    stats.threads = 1;
    float kernel_ms = 0.0f;
    bool cancelled = false;
    const InstanceView* dv = device_volumes.get<InstanceView>();
    const int32_t* da = device_all.get<int32_t>();
    for (int32_t b = 0; b < bands && !cancelled; ++b) {
        const int32_t row0 = b * band, rows = std::min(band, cam.height - row0);
        const dim3 block(32, 1), grid((cam.width + 31) / 32, rows);
        check(cudaEventRecord(start_event), "event record");
        if (plan.mode == IntegrationMode::Exact)
            trace_band<IntegrationMode::Exact><<<grid, block>>>(dv, da, nv, cam, plan.film, row0, rows,
                                                                  rgba.get<float>(), depth.get<float>(),
                                                                  counters.get<DeviceCounters>());
        else
            trace_band<IntegrationMode::PreIntegrated><<<grid, block>>>(dv, da, nv, cam, plan.film, row0, rows,
                                                                          rgba.get<float>(), depth.get<float>(),
                                                                          counters.get<DeviceCounters>());
        check(cudaGetLastError(), "kernel launch");
        check(cudaEventRecord(stop_event), "event record");
        check(cudaEventSynchronize(stop_event), "kernel");
        float ms = 0.0f;
        check(cudaEventElapsedTime(&ms, start_event, stop_event), "event timing");
        kernel_ms += ms;
        const size_t pixels = static_cast<size_t>(rows) * cam.width;
        const size_t offset = static_cast<size_t>(row0) * cam.width;
        check(cudaMemcpy(plan.rgba + 4 * offset, rgba.get<float>(), 4 * sizeof(float) * pixels,
                         cudaMemcpyDeviceToHost),
              "copy of the image");
        if (plan.depth)
            check(cudaMemcpy(plan.depth + offset, depth.get<float>(), sizeof(float) * pixels, cudaMemcpyDeviceToHost),
                  "copy of the depth image");
        ++stats.tiles_done;
        if (plan.poll) {
            const std::vector<TileRect> done{TileRect{0, row0, cam.width, rows}};
            cancelled = plan.poll(static_cast<double>(stats.tiles_done) / bands, done);
        }
    }
    stats.render_seconds = std::chrono::duration<double>(Clock::now() - render_start).count();
    stats.kernel_seconds = 1e-3 * kernel_ms;
    stats.cancelled = cancelled && stats.tiles_done < stats.tiles_total;

    DeviceCounters total;
    check(cudaMemcpy(&total, counters.get<void>(), sizeof(total), cudaMemcpyDeviceToHost), "copy of the counters");
    stats.tet_steps = static_cast<int64_t>(total.steps);
    stats.reentries = static_cast<int64_t>(total.reentries);
    stats.step_cap_hits = static_cast<int64_t>(total.cap_hits);
    stats.degenerate_steps = static_cast<int64_t>(total.degenerate);
    stats.face_tests = static_cast<int64_t>(total.face_tests);
    stats.nan_pixels = static_cast<int64_t>(total.nan_pixels);
    stats.dropped_volumes = static_cast<int64_t>(total.dropped_volumes);
    stats.max_steps_per_ray = total.max_steps;
    return stats;
}

}  // namespace tetvol
