// SPDX-License-Identifier: GPL-3.0-or-later
#include "frame.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <deque>
#include <fstream>
#include <functional>
#include <limits>
#include <set>
#include <sstream>
#include <string>
#include <unordered_map>

#include <unistd.h>

#include "../common/errors.h"
#include "../common/parallel.h"
#include "../cuda/cuda_backend.h"
#include "depth_profiles.h"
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
    if (!(s.early_termination > 0.0f))
        fail(ErrorKind::InvalidArgument, "early termination threshold must be > 0, got ", s.early_termination);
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
    if (cam.projection == Projection::Rays && (cam.rays == nullptr || s.film.samples_per_axis != 1))
        fail(ErrorKind::InvalidArgument, "a ray list needs its rays and one sample per pixel (each pixel is a ray)");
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
    if (a.emission.field != b.emission.field || a.emission.values != b.emission.values ||
        a.emission.radiance.points() != b.emission.radiance.points())
        return false;
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 4; ++c)
            if (a.object_to_world.m[r][c] != b.object_to_world.m[r][c]) return false;
    return true;
}

// Mixes x into the hash h (the boost hash_combine step, on 64 bits).
inline void hash_mix(size_t& h, size_t x) { h ^= x + 0x9e3779b97f4a7c15ull + (h << 6) + (h >> 2); }

// A hash of what same_place compares, so that coalescing is linear in the
// scene's volumes (a particle-like scene has many thousands of instances).
size_t place_hash(const SceneVolume& v) {
    size_t h = std::hash<const void*>()(v.mesh.get());
    auto mix = [&h](size_t x) { hash_mix(h, x); };
    mix(std::hash<std::string>()(v.field));
    mix(std::hash<std::string>()(v.emission.field));
    mix(std::hash<const void*>()(v.emission.values.get()));
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 4; ++c) mix(std::hash<double>()(v.object_to_world.m[r][c]));
    for (double x : v.tf.points()) mix(std::hash<double>()(x));
    for (double x : v.emission.radiance.points()) mix(std::hash<double>()(x));
    return h;
}

// Returns false when `cancelled` (polled now and then) says stop. Media are
// found by hash in an open-addressing table (a scene of a million instances is
// a million media: node-based maps spend more on allocating than on hashing).
bool coalesce(const Scene& scene, const std::function<bool(size_t)>& cancelled, std::vector<Medium>& out) {
    const size_t count = scene.volumes().size();
    size_t capacity = 16;
    while (capacity < 2 * count) capacity *= 2;
    std::vector<int32_t> slot(capacity, -1);  // a medium's index in `out`, or -1
    std::vector<size_t> hashes;
    out.reserve(count);
    hashes.reserve(count);
    size_t visited = 0;
    for (const SceneVolume& v : scene.volumes()) {
        if (cancelled(visited++)) return false;
        const size_t h = place_hash(v);
        size_t at = h & (capacity - 1);
        while (slot[at] >= 0 && !(hashes[slot[at]] == h && same_place(*out[slot[at]].volume, v)))
            at = (at + 1) & (capacity - 1);
        if (slot[at] < 0) {
            slot[at] = static_cast<int32_t>(out.size());
            hashes.push_back(h);
            out.push_back(Medium{&v, 1, v.isosurfaces});
        } else {
            Medium& m = out[slot[at]];
            ++m.count;
            m.isosurfaces = Isosurfaces::concatenate(m.isosurfaces, v.isosurfaces);
        }
    }
    return true;
}

// Tables by what they are made of: media with one transfer function (or
// emission), isosurfaces, field scale, extinction cap and multiplicity share
// one (the instances of a volume, however many).
class TableCache {
public:
    const ShadingTables& get(const TransferFunction& tf, const Isosurfaces& iso, double value_offset,
                             double value_scale, double max_extinction, double extinction_scale) {
        size_t h = std::hash<double>()(value_scale);
        auto mix = [&h](size_t x) { hash_mix(h, x); };
        mix(std::hash<double>()(value_offset));
        mix(std::hash<double>()(max_extinction));
        mix(std::hash<double>()(extinction_scale));
        for (double x : tf.points()) mix(std::hash<double>()(x));
        for (double x : iso.values()) mix(std::hash<double>()(x));
        auto range = m_index.equal_range(h);
        for (auto it = range.first; it != range.second; ++it) {
            const Entry& e = m_entries[it->second];
            if (e.value_offset == value_offset && e.value_scale == value_scale && e.max_extinction == max_extinction &&
                e.extinction_scale == extinction_scale && e.tf.points() == tf.points() &&
                e.iso.values() == iso.values() && same_colors(e.iso, iso))
                return e.tables;
        }
        m_entries.push_back(Entry{tf, iso, value_offset, value_scale, max_extinction, extinction_scale,
                                  make_tables(tf, iso, value_offset, value_scale, max_extinction, extinction_scale)});
        m_index.emplace(h, m_entries.size() - 1);
        return m_entries.back().tables;
    }

private:
    struct Entry {
        TransferFunction tf;
        Isosurfaces iso;
        double value_offset, value_scale, max_extinction, extinction_scale;
        ShadingTables tables;
    };
    static bool same_colors(const Isosurfaces& a, const Isosurfaces& b) {
        const auto &x = a.color_opacity(), &y = b.color_opacity();
        // (memcmp of two empty vectors would read null pointers: undefined, whatever the length)
        return x.size() == y.size() && (x.empty() || std::memcmp(x.data(), y.data(), x.size() * sizeof(Vec4f)) == 0);
    }
    std::deque<Entry> m_entries;  // stable addresses: views point into the tables
    std::unordered_multimap<size_t, size_t> m_index;
};

// What float32 rays resolve: depths and extinctions per world unit are float,
// so a volume's world size (its box's diagonal) and its distance from the eye
// must lie well inside float's range. Measured on a cube of side s: right
// from s = 1e-36 to 1e38; at 1e-37 the extinctions that show it reach the
// float cap (1e37 per unit), at 2e38 depths overflow. The bounds keep a
// factor of ten to ten thousand from those.
constexpr double kSmallestWorldSize = 1e-32, kLargestWorldSize = 1e37;

// The volume's world size (the diagonal of its box's image's bounding box, which bounds every
// chord); raises Error naming volume `index` when that or its distance from the eye is outside
// what float32 rays resolve.
double world_size(const SceneVolume& v, int32_t index, const CameraView& camera) {
    if (v.mesh->num_tets() == 0) return 0.0;
    const MeshReport& report = v.mesh->mesh().report();
    Vec3d lo{INFINITY, INFINITY, INFINITY}, hi{-INFINITY, -INFINITY, -INFINITY};
    double farthest = 0.0;
    for (int corner = 0; corner < 8; ++corner) {
        const Vec3d p{corner & 1 ? report.bounds_max.x : report.bounds_min.x,
                      corner & 2 ? report.bounds_max.y : report.bounds_min.y,
                      corner & 4 ? report.bounds_max.z : report.bounds_min.z};
        const Vec3d w = v.object_to_world.point(p);
        lo = Vec3d{std::min(lo.x, w.x), std::min(lo.y, w.y), std::min(lo.z, w.z)};
        hi = Vec3d{std::max(hi.x, w.x), std::max(hi.y, w.y), std::max(hi.z, w.z)};
        farthest = std::max(farthest, stable_length(w - camera.eye));
    }
    const double size = stable_length(hi - lo);
    if (!(size >= kSmallestWorldSize && size <= kLargestWorldSize))
        fail(ErrorKind::InvalidArgument, "volume ", index, ": its world size (box diagonal) ", size,
             " is outside what the renderer's float32 rays resolve, ", kSmallestWorldSize, " to ", kLargestWorldSize,
             " world units; scale the scene into that range (extinctions per unit length inversely)");
    if (!(farthest <= kLargestWorldSize) && camera.projection != Projection::Rays)   // a ray list has no eye
        fail(ErrorKind::InvalidArgument, "volume ", index, " is ", farthest, " world units from the camera's eye, "
             "beyond the ", kLargestWorldSize, " that the renderer's float32 ray depths resolve; move the eye closer "
             "or scale the scene down");
    return size;
}

// The value of channel c of a piecewise-linear function of control points
// (value, four channels) at x, held beyond its ends.
double control_channel_at(const std::vector<double>& p, int c, double x) {
    const size_t n = p.size() / 5;
    if (x <= p[0]) return p[c];
    if (x >= p[5 * (n - 1)]) return p[5 * (n - 1) + c];
    size_t j = 1;
    while (p[5 * j] <= x) ++j;  // p[5 (j - 1)] <= x < p[5 j]
    const double* a = &p[5 * (j - 1)];
    const double* b = &p[5 * j];
    return a[c] + (x - a[0]) / (b[0] - a[0]) * (b[c] - a[c]);
}

// The largest value of channel c over [lo, hi]: at the ends or at a control point between (at a
// jump, both of its sides).
double largest_over(const TransferFunction& f, int c, double lo, double hi) {
    const std::vector<double>& p = f.points();
    double m = std::max(control_channel_at(p, c, lo), control_channel_at(p, c, hi));
    for (size_t k = 0; k < p.size(); k += 5)
        if (p[k] >= lo && p[k] <= hi) m = std::max(m, p[k + c]);
    return m;
}

// Whether a medium whose field spans [lo, hi] can change a pixel: extinction somewhere in that
// range, or an isosurface of some opacity in it. (Emission is asked apart: its field is another.)
bool absorbs_or_has_surfaces(const TransferFunction& tf, const Isosurfaces& iso, double lo, double hi) {
    if (!tf.empty() && largest_over(tf, 4, lo, hi) > 0.0) return true;
    for (int32_t k = 0; k < iso.size(); ++k)
        if (iso.values()[k] >= lo && iso.values()[k] <= hi && iso.color_opacity()[k].w > 0.0f) return true;
    return false;
}

bool emits_over(const TransferFunction& radiance, double lo, double hi) {
    return !radiance.empty() && (largest_over(radiance, 1, lo, hi) > 0.0 || largest_over(radiance, 2, lo, hi) > 0.0 ||
                                 largest_over(radiance, 3, lo, hi) > 0.0);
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

// Everything a frame needs before its rays: the psi table (held in `psi`), the media coalesced and
// those that cannot show left out, each one's field, tables (views into `tables`) and local frame,
// the volumes holding the eye and their screen bounds; `media` ends as the kept ones, in
// plan.volumes' order. Returns false when the poll cancelled the planning (result.stats.cancelled).
bool plan_frame(const Scene& scene, const CameraView& camera, const FrameSettings& settings, const FramePoll& poll,
                FrameResult& result, FramePlan& plan, PsiTable& psi, TableCache& tables, std::vector<Medium>& media) {
    const int threads = resolve_thread_count(settings.threads);
    plan.camera = camera;
    plan.film = settings.film;
    plan.mode = settings.mode;
    plan.threads = threads;
    plan.tile_size = settings.tile_size;
    plan.simd = settings.simd;
    plan.poll = poll;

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
        result.psi_table_seconds = seconds_since(start);
    }

    // Planning polls for cancel too: a scene of many instances takes a while to plan.
    auto planning_cancelled = [&, polled = false](size_t i) mutable {
        if (polled) return true;
        if (!poll || i % 1024 != 1023) return false;
        polled = poll(0.0, {});
        return polled;
    };
    auto cancelled_frame = [&] {
        result.stats.cancelled = true;
        return false;
    };
    if (!coalesce(scene, planning_cancelled, media)) return cancelled_frame();
    const int32_t n = static_cast<int32_t>(media.size());
    std::set<const PreparedMesh*> distinct;
    double bytes = 0.0;
    plan.volumes.reserve(static_cast<size_t>(n));
    int32_t shown = 0;  // media kept so far, moved to the front of `media`
    // The last field looked up: instances of one volume come one after another.
    struct {
        const PreparedMesh* mesh = nullptr;
        const std::string* name = nullptr;
        bool gradients = false;
        const PreparedField* field = nullptr;
    } last;
    // A volume's emission field: given with it (a light cache), else its mesh's.
    auto emission_field_of = [&](const SceneVolume& w, double* seconds) -> const PreparedField& {
        if (w.emission.values) {
            *seconds = 0.0;
            return *w.emission.values;
        }
        return w.mesh->field(w.emission.field, threads, false, seconds);
    };
    for (int32_t i = 0; i < n; ++i) {
        if (planning_cancelled(static_cast<size_t>(i))) return cancelled_frame();
        const SceneVolume& v = *media[i].volume;
        PreparedMesh& mesh = *v.mesh;
        // Gradients only for what reads them: isosurfaces with smooth normals.
        const bool gradients = media[i].isosurfaces.size() > 0 && settings.normals == NormalMode::Smooth;
        double built = 0.0;
        if (last.mesh != &mesh || *last.name != v.field || last.gradients != gradients) {
            last.field = &mesh.field(v.field, threads, gradients, &built);
            last.mesh = &mesh;
            last.name = &v.field;
            last.gradients = gradients;
        }
        const PreparedField& field = *last.field;
        result.field_seconds += built;
        const double size = world_size(v, static_cast<int32_t>(media[i].volume - scene.volumes().data()), camera);
        // Media that cannot show (no extinction, surface or light over their fields' ranges) are left out here,
        // not walked by every ray that meets their box.
        if (!absorbs_or_has_surfaces(v.tf, media[i].isosurfaces, field.min_value, field.max_value)) {
            bool emits = false;
            if (!v.emission.radiance.empty()) {
                const PreparedField& g = emission_field_of(v, &built);
                result.field_seconds += built;
                emits = emits_over(v.emission.radiance, g.min_value, g.max_value);
            }
            if (!emits) {
                ++result.stats.invisible_volumes;
                continue;
            }
        }
        const ShadingTables& media_tables = tables.get(v.tf, media[i].isosurfaces, field.value_offset,
                                                       field.value_scale, volume_extinction_cap(size), media[i].count);
        const ShadingTables* emission_tables = nullptr;
        const PreparedField* emission_field = nullptr;
        if (!v.emission.radiance.empty()) {
            emission_field = &emission_field_of(v, &built);
            result.field_seconds += built;
            // Coalesced copies in one place emit as many times over (their extinctions add likewise).
            std::vector<double> radiance = v.emission.radiance.points();
            for (size_t k = 0; k < radiance.size(); k += 5)
                for (size_t c = 1; c <= 3; ++c) radiance[k + c] *= media[i].count;
            emission_tables = &tables.get(TransferFunction(radiance.data(), v.emission.radiance.size()),
                                          Isosurfaces(), emission_field->value_offset, emission_field->value_scale,
                                          0.0, 1.0);
        }
        if (distinct.insert(&mesh).second) {
            result.num_tets += mesh.num_tets();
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
        p.tf = media_tables.tf();
        p.iso = media_tables.iso();
        if (emission_tables) p.emission = emission_tables->tf();
        p.shading = settings.shading;
        p.normals = settings.normals;
        p.early_termination = settings.early_termination;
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
        media[shown++] = media[i];
    }
    media.resize(shown);
    result.volumes = scene.size();
    result.bytes_per_tet = result.num_tets > 0 ? bytes / static_cast<double>(result.num_tets) : 0.0;
    plan.screen = screen_bounds(plan.volumes, camera);
    return true;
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
    if (camera.projection == Projection::Rays && result.backend == Backend::Cuda) {
        // Ray lists stay in host memory: the CPU traces them.
        if (settings.backend == Backend::Cuda) fail(ErrorKind::Device, "backend 'cuda' does not trace ray lists; use 'cpu'");
        result.backend = Backend::Cpu;
    }
    if ((any_emission || any_trilinear) && result.backend == Backend::Cuda) {
        // The CUDA backend reads neither emission fields nor a grid's trilinear cells yet: automatic
        // choice takes the CPU.
        if (settings.backend == Backend::Cuda)
            fail(ErrorKind::Device, "backend 'cuda' does not render ",
                 any_emission ? "emission fields" : "grids by their trilinear interpolant", " yet; use backend 'cpu'");
        result.backend = Backend::Cpu;
    }
    const auto setup_start = Clock::now();
    FramePlan plan;
    PsiTable psi;  // held for the whole frame
    TableCache tables;
    std::vector<Medium> media;
    if (!plan_frame(scene, camera, settings, poll, result, plan, psi, tables, media)) return result;
    plan.rgba = out.rgba();
    plan.depth = out.depth();
    const double setup_seconds = seconds_since(setup_start);

    const bool eye_inside = result.stats.eye_inside;
    const int64_t invisible = result.stats.invisible_volumes;
    if (result.backend == Backend::Cuda) {
        std::vector<const DeviceMesh*> device(media.size());
        size_t device_bytes = 0;
        std::set<const DeviceMesh*> counted;
        for (size_t i = 0; i < media.size(); ++i) {
            const SceneVolume& v = *media[i].volume;
            double seconds = 0.0;
            size_t b = 0;
            device[i] = &v.mesh->device_field(v.field, plan.volumes[i].mesh, seconds, b);
            result.upload_seconds += seconds;
            if (counted.insert(device[i]).second) device_bytes += b;
        }
        result.device_bytes_per_tet =
            result.num_tets > 0 ? static_cast<double>(device_bytes) / static_cast<double>(result.num_tets) : 0.0;
        result.stats = render_frame_cuda(plan, device);
    } else {
        result.stats = render_cpu(plan);
    }
    result.stats.eye_inside = eye_inside;
    result.stats.invisible_volumes = invisible;
    result.stats.setup_seconds += setup_seconds - result.field_seconds;
    return result;
}

FrameResult render_depth_profiles(const Scene& scene, const CameraView& rays, const FrameSettings& settings,
                                  int32_t samples, float* out, const FramePoll& poll) {
    if (rays.projection != Projection::Rays)
        fail(ErrorKind::InvalidArgument, "depth profiles are traced along a ray list (projection 'rays')");
    if (samples < 2 || samples > (1 << 20))
        fail(ErrorKind::InvalidArgument, "depth profiles need 2 to 2^20 samples per ray, got ", samples);
    check_settings(settings, rays);
    if (settings.backend == Backend::Cuda)
        fail(ErrorKind::Device, "backend 'cuda' does not trace ray lists; use 'cpu'");
    FrameResult result;
    result.backend = Backend::Cpu;
    const auto setup_start = Clock::now();
    FramePlan plan;
    PsiTable psi;
    TableCache tables;
    std::vector<Medium> media;
    if (!plan_frame(scene, rays, settings, poll, result, plan, psi, tables, media)) return result;
    const double setup_seconds = seconds_since(setup_start);
    const int64_t invisible = result.stats.invisible_volumes;
    result.stats = trace_depth_profiles(plan, samples, out);
    result.stats.invisible_volumes = invisible;
    result.stats.setup_seconds += setup_seconds - result.field_seconds;
    return result;
}

}  // namespace tetvol
