// SPDX-License-Identifier: GPL-3.0-or-later
#include "frame.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <limits>
#include <set>
#include <sstream>
#include <string>

#include <unistd.h>

#include "../common/errors.h"
#include "../common/parallel.h"
#include "../cuda/cuda_backend.h"
#include "psi_table.h"

namespace tetvol {

namespace {

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point start) {
    return std::chrono::duration<double>(Clock::now() - start).count();
}

// Bytes of memory a new allocation can take without pushing the machine into
// swap: MemAvailable on Linux, else the physical memory.
double available_memory() {
    std::ifstream meminfo("/proc/meminfo");
    std::string key;
    double kilobytes;
    std::string unit;
    while (meminfo >> key >> kilobytes >> unit)
        if (key == "MemAvailable:") return kilobytes * 1024.0;
    const long pages = sysconf(_SC_PHYS_PAGES), page = sysconf(_SC_PAGE_SIZE);
    return pages > 0 && page > 0 ? static_cast<double>(pages) * page : 0.0;
}

bool finite3(const Vec3d& v) { return std::isfinite(v.x) && std::isfinite(v.y) && std::isfinite(v.z); }

void check_settings(const FrameSettings& s, const CameraView& cam) {
    if (s.psi_size < 2 || s.psi_size > 8192)
        fail(ErrorKind::InvalidArgument, "psi_size must be in [2, 8192], got ", s.psi_size);
    if (s.tile_size < 0 || s.tile_size > 1024)
        fail(ErrorKind::InvalidArgument, "tile_size must be in [1, 1024] (0: the default), got ", s.tile_size);
    if (s.film.samples_per_axis < 1 || s.film.samples_per_axis > 16)
        fail(ErrorKind::InvalidArgument, "samples per pixel must be n x n with n in [1, 16], got n = ",
             s.film.samples_per_axis);
    if (!(s.opacity_threshold > 0.0f))
        fail(ErrorKind::InvalidArgument, "early termination threshold must be > 0, got ", s.opacity_threshold);
    if (s.max_steps < 0 || s.max_steps > std::numeric_limits<int32_t>::max())
        fail(ErrorKind::InvalidArgument, "max_steps must be in [1, 2^31) (0: the default), got ", s.max_steps);
    if (s.threads < 0) fail(ErrorKind::InvalidArgument, "threads must be >= 0 (0: all cores), got ", s.threads);
    if (s.shading.num_lights < 0 || s.shading.num_lights > kMaxLights)
        fail(ErrorKind::InvalidArgument, "at most ", kMaxLights, " lights, got ", s.shading.num_lights);
    const Vec4f& bg = s.film.background;
    if (s.film.has_background && !(bg.x >= 0 && bg.y >= 0 && bg.z >= 0 && bg.w >= 0 && bg.w <= 1 &&
                                   std::isfinite(bg.x) && std::isfinite(bg.y) && std::isfinite(bg.z)))
        fail(ErrorKind::InvalidArgument, "background colour must be finite and >= 0 with alpha in [0, 1]");
    if (!finite3(cam.eye) || !finite3(cam.forward) || !finite3(cam.right) || !finite3(cam.up) ||
        !std::isfinite(cam.x0) || !std::isfinite(cam.x1) || !std::isfinite(cam.y0) || !std::isfinite(cam.y1) ||
        !(cam.x1 > cam.x0) || !(cam.y1 > cam.y0))
        fail(ErrorKind::InvalidArgument, "camera: eye, axes and image window must be finite, the window not empty");
    if (!(cam.far_dist > cam.near_dist))
        fail(ErrorKind::InvalidArgument, "camera clip range must satisfy near < far, got near = ", cam.near_dist,
             ", far = ", cam.far_dist);
}

// Volumes that are one medium in one place (one mesh and field, one
// transform, one transfer function: a volume duplicated in place) walk as one
// of their summed extinction: k copies of a medium overlapping exactly are one
// medium of k times the extinction and the same colour, which the one-volume
// loops integrate exactly and as fast as one volume. All their isosurfaces
// show (each composited, as overlapping surfaces are).
struct Medium {
    const SceneVolume* volume;
    int32_t count;
    Isosurfaces isosurfaces;
};

bool same_place(const SceneVolume& a, const SceneVolume& b) {
    if (a.mesh != b.mesh || a.field != b.field || a.tf.points() != b.tf.points()) return false;
    if (a.emission.field != b.emission.field || a.emission.radiance.points() != b.emission.radiance.points())
        return false;
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 4; ++c)
            if (a.object_to_world.m[r][c] != b.object_to_world.m[r][c]) return false;
    return true;
}

std::vector<Medium> coalesce(const Scene& scene) {
    std::vector<Medium> out;
    for (const SceneVolume& v : scene.volumes()) {
        auto it = std::find_if(out.begin(), out.end(), [&](const Medium& m) { return same_place(*m.volume, v); });
        if (it == out.end()) {
            out.push_back(Medium{&v, 1, v.isosurfaces});
        } else {
            ++it->count;
            it->isosurfaces = Isosurfaces::concatenate(it->isosurfaces, v.isosurfaces);
        }
    }
    return out;
}

Backend choose_backend(Backend requested) {
    if (requested == Backend::Cpu) return Backend::Cpu;
    const CudaStatus status = cuda_status();
    if (requested == Backend::Cuda) {
        if (!status.available) fail(ErrorKind::Device, "backend 'cuda' is not available: ", status.reason);
        return Backend::Cuda;
    }
    return status.available ? Backend::Cuda : Backend::Cpu;
}

}  // namespace

int32_t default_max_steps(int64_t num_tets) {
    return static_cast<int32_t>(10000 + 8 * std::sqrt(static_cast<double>(std::max<int64_t>(num_tets, 1))));
}

void FrameBuffers::Free::operator()(float* p) const noexcept { std::free(p); }

FrameBuffers::FrameBuffers(int32_t width, int32_t height) : m_width(width), m_height(height) {
    if (width < 1 || height < 1 || width > 65536 || height > 65536)
        fail(ErrorKind::InvalidArgument, "image size must be between 1 and 65536 pixels per side, got ", width,
             " x ", height);
    const double pixels = static_cast<double>(width) * height;
    const double bytes = pixels * 5 * sizeof(float);
    const double available = available_memory();
    if (available > 0 && bytes > 0.8 * available) {
        std::ostringstream need;
        need.precision(3);
        need << bytes / (1 << 30) << " GiB";
        std::ostringstream have;
        have.precision(3);
        have << available / (1 << 30) << " GiB";
        fail(ErrorKind::InvalidArgument, "a ", width, " x ", height, " frame needs ", need.str(),
             " of memory and this machine has ", have.str(), " available");
    }
    auto allocate = [](size_t count) {
        const size_t size = (count * sizeof(float) + 63) / 64 * 64;
        void* p = std::aligned_alloc(64, size);
        if (!p) fail(ErrorKind::InvalidArgument, "could not allocate ", size, " bytes for the frame");
        return static_cast<float*>(p);
    };
    const size_t n = static_cast<size_t>(width) * static_cast<size_t>(height);
    m_rgba.reset(allocate(4 * n));
    m_depth.reset(allocate(n));
    std::fill(m_rgba.get(), m_rgba.get() + 4 * n, 0.0f);
    std::fill(m_depth.get(), m_depth.get() + n, std::numeric_limits<float>::infinity());
}

FrameResult render_frame(const Scene& scene, const CameraView& camera_in, const FrameSettings& settings,
                         FrameBuffers& out, const FramePoll& poll) {
    CameraView camera = camera_in;
    camera.width = out.width();
    camera.height = out.height();
    check_settings(settings, camera);
    FrameResult result;
    result.backend = choose_backend(settings.backend);
    bool any_emission = false, any_trilinear = false;
    for (const SceneVolume& v : scene.volumes()) {
        any_emission = any_emission || !v.emission.radiance.empty();
        any_trilinear = any_trilinear || v.mesh->mesh().grid_cells().trilinear();
    }
    if ((any_emission || any_trilinear) && result.backend == Backend::Cuda) {
        // The CUDA backend reads neither emission fields nor a grid's trilinear cells yet: automatic
        // choice takes the CPU.
        if (settings.backend == Backend::Cuda)
            fail(ErrorKind::Device, "backend 'cuda' does not render ",
                 any_emission ? "emission fields" : "grids by their trilinear interpolant", " yet; use backend 'cpu'");
        result.backend = Backend::Cpu;
    }
    const int threads = resolve_thread_count(settings.threads);
    const auto setup_start = Clock::now();

    FramePlan plan;
    plan.camera = camera;
    plan.film = settings.film;
    plan.mode = settings.mode;
    plan.threads = threads;
    plan.tile_size = settings.tile_size;
    plan.simd = settings.simd;
    plan.rgba = out.rgba();
    plan.depth = out.depth();
    plan.poll = poll;

    // The psi table, held for the whole frame.
    PsiTable psi;
    bool any_tf = false;
    for (const SceneVolume& v : scene.volumes()) any_tf = any_tf || !v.tf.empty();
    // One volume whose every tet renders a grid's trilinear cells (kernels/trilinear_segment.h) never
    // reads the table (several may meet in the cluster walk, which integrates pieces with psi): a
    // frame's first of them in a process spares its build.
    const bool all_trilinear = [&] {
        if (scene.size() != 1) return false;
        const TetMesh& mesh = scene.volumes()[0].mesh->mesh();
        const GridCells& cells = mesh.grid_cells();
        return !cells.tet_cell.empty() ||
               (cells.tets_per_cell > 0 && cells.num_cells * cells.tets_per_cell == mesh.num_tets());
    }();
    if (settings.mode == IntegrationMode::PreIntegrated && any_tf && !all_trilinear) {
        const auto start = Clock::now();
        psi = psi_table(settings.psi_size, threads);
        result.psi_seconds = seconds_since(start);
    }

    const std::vector<Medium> media = coalesce(scene);
    const int32_t n = static_cast<int32_t>(media.size());
    std::vector<ShadingTables> tables(static_cast<size_t>(n)), emission_tables(static_cast<size_t>(n));
    std::set<const PreparedMesh*> distinct;
    double bytes = 0.0;
    for (int32_t i = 0; i < n; ++i) {
        const SceneVolume& v = *media[i].volume;
        PreparedMesh& mesh = *v.mesh;
        // Gradients only for what reads them: isosurfaces with smooth normals.
        const bool gradients = media[i].isosurfaces.size() > 0 && settings.normals == NormalMode::Smooth;
        double built = 0.0;
        const PreparedField& field = mesh.field(v.field, threads, gradients, &built);
        result.field_seconds += built;
        // The volume's world size: its box's diagonal through the linear part's norm (an upper bound).
        const Vec3d extent = mesh.mesh().report().bounds_max - mesh.mesh().report().bounds_min;
        double norm = 0.0;
        for (int r = 0; r < 3; ++r)
            for (int c = 0; c < 3; ++c) norm += v.object_to_world.m[r][c] * v.object_to_world.m[r][c];
        tables[i] = make_tables(v.tf, media[i].isosurfaces, field.value_scale,
                                volume_extinction_cap(length(extent) * std::sqrt(norm)), media[i].count);
        const PreparedField* emission_field = nullptr;
        if (!v.emission.radiance.empty()) {
            emission_field = &mesh.field(v.emission.field, threads, false, &built);
            result.field_seconds += built;
            // Coalesced copies in one place emit as many times over (their extinctions add likewise).
            std::vector<double> radiance = v.emission.radiance.points();
            for (size_t k = 0; k < radiance.size(); k += 5)
                for (size_t c = 1; c <= 3; ++c) radiance[k + c] *= media[i].count;
            emission_tables[i] = make_tables(TransferFunction(radiance.data(), v.emission.radiance.size()),
                                             Isosurfaces(), emission_field->value_scale, 0.0);
        }
        if (distinct.insert(&mesh).second) {
            result.tets += mesh.num_tets();
            bytes += mesh.bytes_per_tet() * static_cast<double>(mesh.num_tets());
        }

        InstanceView iv;
        iv.mesh = mesh.view(field);
        if (emission_field) {
            iv.mesh.emission_verts = emission_field->verts.data();
            iv.mesh.emission_cell_bubble = emission_field->cell_bubble.empty() ? nullptr : emission_field->cell_bubble.data();
        }
        iv.frame = make_local_frame(compose(mesh.local_from_object(), v.world_to_object));
        RenderParams& p = iv.params;
        p.integration.mode = settings.mode;
        if (psi) {
            p.integration.psi.data = psi->data();
            p.integration.psi.n = settings.psi_size;
        }
        if (!settings.thin_polynomial) p.integration.psi.thin_depth = -1.0f;
        p.tf = tables[i].tf();
        p.iso = tables[i].iso();
        if (emission_field) p.emission = emission_tables[i].tf();
        p.shading = settings.shading;
        p.normals = settings.normals;
        p.opacity_threshold = settings.opacity_threshold;
        p.max_steps = settings.max_steps > 0 ? static_cast<int32_t>(settings.max_steps)
                                             : default_max_steps(mesh.num_tets());
        p.normal_to_world = normal_matrix(v.world_to_object);
        // A perspective eye inside the volume starts every ray in the eye's
        // tet (the near clip then trims what lies in front of it).
        if (camera.projection == Projection::Perspective) {
            p.eye_tet = mesh.locate(v.world_to_object.point(camera.eye), threads);
            if (p.eye_tet >= 0) {
                mesh.tet_vertices(p.eye_tet, p.eye_tet_verts);
                result.stats.eye_inside = true;
            }
        }
        plan.volumes.push_back(iv);
    }
    result.volumes = scene.size();
    result.bytes_per_tet = result.tets > 0 ? bytes / static_cast<double>(result.tets) : 0.0;
    plan.screen = screen_bounds(plan.volumes, camera);
    const double setup_seconds = seconds_since(setup_start);

    const bool eye_inside = result.stats.eye_inside;
    if (result.backend == Backend::Cuda) {
        std::vector<const DeviceMesh*> device(static_cast<size_t>(n));
        size_t device_bytes = 0;
        std::set<const DeviceMesh*> counted;
        for (int32_t i = 0; i < n; ++i) {
            const SceneVolume& v = *media[i].volume;
            double seconds = 0.0;
            size_t b = 0;
            device[i] = &v.mesh->device_field(v.field, plan.volumes[i].mesh, seconds, b);
            result.upload_seconds += seconds;
            if (counted.insert(device[i]).second) device_bytes += b;
        }
        result.device_bytes_per_tet =
            result.tets > 0 ? static_cast<double>(device_bytes) / static_cast<double>(result.tets) : 0.0;
        result.stats = render_frame_cuda(plan, device);
    } else {
        result.stats = render_cpu(plan);
    }
    result.stats.eye_inside = eye_inside;
    result.stats.setup_seconds += setup_seconds - result.field_seconds;
    return result;
}

}  // namespace tetvol
