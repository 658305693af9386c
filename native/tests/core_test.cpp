// SPDX-License-Identifier: GPL-3.0-or-later
//
// The core library used from C++ alone, with no Python: builds a mesh from a
// grid, renders a scene of it and checks it against closed forms, and checks the
// orientation test's antisymmetry and psi's two evaluations against each other;
// and the hooks that have no Python face: duplicate detection under hash
// collisions, cancellation of mesh construction, thread requests; and that the
// parallel sort, fold, BVH build and face links give their serial versions';
// and the emission field's segment rule against a float64 quadrature; and the
// two mesh pipelines the bindings call (build_mesh, convert_grid).
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <functional>
#include <random>
#include <set>
#include <thread>
#include <vector>

#include "accel/bvh_build.h"
#include "common/errors.h"
#include "common/parallel.h"
#include "kernels/boundary_query.h"
#include "kernels/emission_integral.h"
#include "kernels/psi.h"
#include "kernels/ray_frame.h"
#include "mesh/grid_to_tets.h"
#include "mesh/tet_mesh.h"
#include "render/frame.h"
#include "render/mesh_pipelines.h"
#include "render/prepared_mesh.h"
#include "render/psi_table.h"
#include "scene/scene.h"

using namespace tetvol;

static int failures = 0;

#define EXPECT(cond, ...)                          \
    do {                                           \
        if (!(cond)) {                             \
            std::printf("FAILED %s: ", #cond);     \
            std::printf(__VA_ARGS__);              \
            std::printf("\n");                     \
            ++failures;                            \
        }                                          \
    } while (0)

static void constant_box_renders_its_closed_form() {
    const int n = 5;
    std::vector<double> values(n * n * n, 0.5);
    const double h = 1.0 / (n - 1);
    const double m[16] = {h, 0, 0, 0, 0, h, 0, 0, 0, 0, h, 0, 0, 0, 0, 1};
    for (int split : {5, 6}) {
        // The same tets through general validation: the grid's structure and the general build agree
        // (the grid gives its neighbours in the render topology's form, TetMeshParts).
        GridConversion grid = grid_to_tets(values.data(), n, n, n, m, split, GridActivity{}, "f", 0, nullptr);
        const TetMesh& built = *grid.mesh;
        std::vector<int64_t> tets(built.tets().begin(), built.tets().end());
        TetMesh checked(built.points(), tets.data(), built.num_tets(), built.fields(), MeshOptions{});
        EXPECT(built.neighbors_in_render_form(), "split %d: the grid's neighbours are not in render form", split);
        std::vector<int32_t> next(tets.size()), vertex_xor(tets.size() / 4);
        for (int64_t t = 0; t < built.num_tets(); ++t) {
            const int32_t ids[4] = {built.tets()[4 * t], built.tets()[4 * t + 1], built.tets()[4 * t + 2],
                                    built.tets()[4 * t + 3]};
            vertex_xor[t] = ids[0] ^ ids[1] ^ ids[2] ^ ids[3];
            for (int k = 0; k < 4; ++k) {
                const int32_t ref = checked.neighbors()[4 * t + k];
                next[4 * t + vertex_rank(ids, k)] = ref == kNoNeighbor ? kNoNeighbor : face_ref_tet(ref);
            }
        }
        EXPECT(std::equal(next.begin(), next.end(), built.neighbors().begin()) &&
                   next.size() == built.neighbors().size(),
               "split %d: neighbours differ from the general adjacency", split);
        EXPECT(std::equal(vertex_xor.begin(), vertex_xor.end(), built.render_vertex_xor().begin()) &&
                   vertex_xor.size() == built.render_vertex_xor().size(),
               "split %d: vertex XOR words differ", split);
        EXPECT(checked.boundary_faces() == built.boundary_faces(), "split %d: boundary differs from the general adjacency",
               split);
        EXPECT(checked.report().inverted_tets == 0, "%lld inverted tets",
               static_cast<long long>(checked.report().inverted_tets));
    }
    GridConversion grid = grid_to_tets(values.data(), n, n, n, m, 6, GridActivity{}, "f", 0, nullptr);
    auto mesh = std::move(grid.mesh);
    EXPECT(mesh->num_tets() == 6 * 64, "%lld tets", static_cast<long long>(mesh->num_tets()));
    EXPECT(mesh->report().boundary_faces == 2 * 6 * 16, "%lld boundary faces",
           static_cast<long long>(mesh->report().boundary_faces));
    auto prepared = std::make_shared<PreparedMesh>(std::move(mesh), GeometryOptions{});

    // A transfer function of constant colour and extinction 2 over [0, 1].
    const double tf_points[10] = {0.0, 0.8, 0.4, 0.2, 2.0, 1.0, 0.8, 0.4, 0.2, 2.0};
    Scene scene;
    scene.add(prepared, "f", TransferFunction(tf_points, 2), Isosurfaces(), Affine3d{});
    for (IntegrationMode mode : {IntegrationMode::Exact, IntegrationMode::PreIntegrated}) {
        CameraView camera;
        camera.projection = Projection::Orthographic;
        camera.eye = Vec3d{0.5, 0.5, -1.0};
        camera.forward = {0, 0, 1};
        camera.right = {1, 0, 0};
        camera.up = {0, 1, 0};
        camera.x0 = camera.y0 = -0.4;
        camera.x1 = camera.y1 = 0.4;
        FrameSettings settings;
        settings.mode = mode;
        settings.psi_size = 256;
        settings.early_termination = kNoEarlyTermination;
        FrameBuffers out(8, 8);
        const FrameResult result = render_frame(scene, camera, settings, out, nullptr);
        const float alpha = 1.0f - std::exp(-2.0f);
        const float* rgba = out.rgba();
        for (int p = 0; p < 64; ++p) {
            EXPECT(std::fabs(rgba[4 * p + 3] - alpha) < 1e-5f, "pixel %d alpha %g", p, rgba[4 * p + 3]);
            EXPECT(std::fabs(rgba[4 * p] - 0.8f * alpha) < 1e-5f, "pixel %d red %g", p, rgba[4 * p]);
        }
        EXPECT(result.stats.step_cap_hits == 0 && result.stats.tet_steps > 64, "steps %lld",
               static_cast<long long>(result.stats.tet_steps));
    }
    // A ray list: each pixel its own segment, ending where its vector ends (inside the box, outside,
    // or starting inside), whatever the tile; alpha is 1 - exp(-2 L), L the segment's length in the box.
    std::mt19937 gen(11);
    std::uniform_real_distribution<double> unit(0.0, 1.0);
    const int w = 70, hgt = 3;  // more than one tile along a row
    std::vector<double> rays(6 * w * hgt), inside(w * hgt);
    for (int i = 0; i < w * hgt; ++i) {
        const Vec3d a{unit(gen), unit(gen), i % 3 == 0 ? -1.0 : unit(gen)};
        const Vec3d b{unit(gen), unit(gen), i % 5 == 0 ? 2.0 : unit(gen)};
        double lo = 0.0, hi = 1.0;  // the part of a + t (b - a), t in [0, 1], inside the unit cube
        const double ao[3] = {a.x, a.y, a.z}, d[3] = {b.x - a.x, b.y - a.y, b.z - a.z};
        for (int k = 0; k < 3; ++k) {
            if (d[k] == 0.0) continue;
            double t0 = (0.0 - ao[k]) / d[k], t1 = (1.0 - ao[k]) / d[k];
            if (t0 > t1) std::swap(t0, t1);
            lo = std::max(lo, t0);
            hi = std::min(hi, t1);
        }
        inside[i] = std::max(0.0, hi - lo) * std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
        const double r[6] = {a.x, a.y, a.z, d[0], d[1], d[2]};
        std::copy(r, r + 6, &rays[6 * i]);
    }
    CameraView list;
    list.projection = Projection::Rays;
    list.rays = rays.data();
    FrameSettings settings;
    settings.early_termination = kNoEarlyTermination;
    settings.mode = IntegrationMode::Exact;
    FrameBuffers out(w, hgt);
    render_frame(scene, list, settings, out, nullptr);
    double worst = 0.0;
    for (int i = 0; i < w * hgt; ++i)
        worst = std::max(worst, std::fabs(out.rgba()[4 * i + 3] - (1.0 - std::exp(-2.0 * inside[i]))));
    EXPECT(worst < 2e-6, "ray list: alpha off by %g", worst);
}

static void orientation_is_antisymmetric() {
    std::mt19937 gen(7);
    std::uniform_real_distribution<float> u(-1.0f, 1.0f);
    for (int i = 0; i < 100000; ++i) {
        ProjVertex p{u(gen), u(gen), 0, 0, 1}, q{u(gen), u(gen), 0, 0, 2};
        if (i % 3 == 0) q.x = p.x;  // ties on one axis
        if (i % 5 == 0) q = ProjVertex{p.x, p.y, 0, 0, 2};  // coincident projections
        if (i % 7 == 0) p.x = p.y = q.x = q.y = 0.0f;  // an edge on the ray
        const bool pq = orient_positive(cross2(p, q), p, q);
        const bool qp = orient_positive(cross2(q, p), q, p);
        EXPECT(pq != qp, "case %d", i);
    }
}

static void psi_closed_form_matches_quadrature() {
    double worst = 0.0;
    for (int i = 0; i <= 60; ++i)
        for (int j = 0; j <= 60; ++j) {
            const float a = i == 0 ? 0.0f : std::pow(10.0f, -3.0f + 0.1f * i);
            const float b = j == 0 ? 0.0f : std::pow(10.0f, -3.0f + 0.1f * j);
            const double ref = psi_reference(a, b);
            const double got = psi_exact<Scalar>(a, b, std::exp(-0.5f * (a + b)));
            worst = std::max(worst, std::fabs(got - ref));
        }
    EXPECT(worst < 1e-6, "worst %g", worst);
}

// A piecewise-linear function of random control points in [0, 1]: sorted, some
// values repeated (jumps) and some neighbours equal (plateaus).
struct TestFunction {
    std::vector<float> values, inv_width;
    std::vector<Vec4f> rgbt;
    TfView view() const { return TfView{static_cast<int32_t>(values.size()), values.data(), rgbt.data(), inv_width.data()}; }
    // The function at f on interval idx (count of values <= the point), clamped at the ends, in double.
    void on_interval(int32_t idx, double f, double out[4]) const {
        const int32_t n = static_cast<int32_t>(values.size());
        const Vec4f* a = &rgbt[idx <= 0 ? 0 : idx - 1];
        const Vec4f* b = &rgbt[idx >= n ? n - 1 : idx];
        double w = 0.0;
        if (idx > 0 && idx < n && values[idx] > values[idx - 1])
            w = (f - values[idx - 1]) / (static_cast<double>(values[idx]) - values[idx - 1]);
        out[0] = a->x + w * (b->x - a->x);
        out[1] = a->y + w * (b->y - a->y);
        out[2] = a->z + w * (b->z - a->z);
        out[3] = a->w + w * (b->w - a->w);
    }
    int32_t interval(double f) const {
        int32_t idx = 0;
        while (idx < static_cast<int32_t>(values.size()) && values[idx] <= f) ++idx;
        return idx;
    }
};

static TestFunction random_function(std::mt19937& gen, int n, float extinction, bool glows) {
    std::uniform_real_distribution<float> u(0.0f, 1.0f);
    TestFunction fn;
    for (int i = 0; i < n; ++i) fn.values.push_back(u(gen));
    std::sort(fn.values.begin(), fn.values.end());
    for (int i = 1; i < n; ++i)
        if (gen() % 5 == 0) fn.values[i] = fn.values[i - 1];  // a jump
    for (int i = 0; i < n; ++i) {
        if (i > 0 && gen() % 4 == 0) {
            fn.rgbt.push_back(fn.rgbt.back());  // a plateau
            continue;
        }
        const bool dark = !glows || gen() % 3 == 0;
        fn.rgbt.push_back(Vec4f{dark ? 0.0f : 3 * u(gen), dark ? 0.0f : 2 * u(gen), dark ? 0.0f : u(gen),
                                extinction * u(gen)});
    }
    for (int i = 0; i + 1 < n; ++i) {
        const float w = fn.values[i + 1] - fn.values[i];
        fn.inv_width.push_back(w > 0.0f ? 1.0f / w : 0.0f);
    }
    return fn;
}

static void emission_intervals_are_the_search() {
    std::mt19937 gen(41);
    std::uniform_real_distribution<float> u(-0.2f, 1.2f);
    int wrong = 0;
    for (int trial = 0; trial < 400; ++trial) {
        const TestFunction fn = random_function(gen, 1 + static_cast<int>(gen() % 40), 1.0f, true);
        const TfView tf = fn.view();
        for (int k = 0; k < 50; ++k) {
            // Control values themselves as well as values between them.
            const float f = k % 3 == 0 ? tf.values[gen() % tf.n] : u(gen);
            const int32_t want = tf_interval_of(tf, f);
            const int32_t guess = static_cast<int32_t>(gen() % (tf.n + 5)) - 2;
            wrong += tf_interval_near(tf, f, guess) != want;
            wrong += tf_interval_walk(tf, f, std::min(std::max(guess, 0), tf.n)) != want;
            const float v1 = u(gen);
            int32_t last_below = -1;  // the last value < f, where a falling scan starts
            for (int32_t i = 0; i < tf.n; ++i)
                if (tf.values[i] < f) last_below = i;
            wrong += first_control_index(tf, f, v1, want) != (v1 >= f ? want : last_below);
        }
    }
    EXPECT(wrong == 0, "%d intervals differ from the binary search", wrong);
}

// The emission rule on random steps (both functions crossing many control
// values, jumps and plateaus, thin and thick pieces) against the integral in
// double: radiance int_0^D (C tau + E) T dx by the midpoint rule on 200,000 steps.
static void emission_segments_match_quadrature() {
    std::mt19937 gen(43);
    std::uniform_real_distribution<float> u(0.0f, 1.0f);
    double worst = 0.0;
    for (int trial = 0; trial < 60; ++trial) {
        const TestFunction tfn = random_function(gen, 2 + static_cast<int>(gen() % 6), trial % 3 == 0 ? 0.3f : 6.0f, true);
        const TestFunction efn = random_function(gen, 2 + static_cast<int>(gen() % 60), 0.0f, true);
        const float length = 0.05f + 1.5f * u(gen);
        const float f0 = u(gen), f1 = trial % 7 == 0 ? f0 : u(gen), g0 = u(gen), g1 = u(gen);
        TfCursor c{}, e{};
        c.f = f0;
        e.f = g0;
        Radiance got;
        integrate_range_emitting<IntegrationMode::Exact>(tfn.view(), efn.view(), PsiParams{}, length, f1, g1, c, e, got);
        // In double: cut at every control value either function crosses; on each piece colour,
        // extinction and emission are linear, the depth is exact, and 8 x 5-point Gauss-Legendre
        // takes the radiance to far below float rounding.
        const double df = static_cast<double>(f1) - f0, dg = static_cast<double>(g1) - g0;
        std::vector<double> cuts = {0.0, 1.0};
        for (float v : tfn.values)
            if (df != 0.0 && (v - f0) / df > 0.0 && (v - f0) / df < 1.0) cuts.push_back((v - f0) / df);
        for (float v : efn.values)
            if (dg != 0.0 && (v - g0) / dg > 0.0 && (v - g0) / dg < 1.0) cuts.push_back((v - g0) / dg);
        std::sort(cuts.begin(), cuts.end());
        const double gx[5] = {-0.906179845938664, -0.538469310105683, 0.0, 0.538469310105683, 0.906179845938664};
        const double gw[5] = {0.236926885056189, 0.478628670499366, 0.568888888888889, 0.478628670499366,
                              0.236926885056189};
        double rgb[3] = {0, 0, 0}, depth = 0.0;
        for (size_t q = 0; q + 1 < cuts.size(); ++q) {
            const double sa = cuts[q], sb = cuts[q + 1];
            if (!(sb > sa)) continue;
            const int32_t kf = tfn.interval(f0 + 0.5 * (sa + sb) * df), kg = efn.interval(g0 + 0.5 * (sa + sb) * dg);
            auto medium_at = [&](double s, double out[4]) { tfn.on_interval(kf, f0 + s * df, out); };
            double ta[4], tb[4];
            medium_at(sa, ta);
            medium_at(sb, tb);
            const double w = (sb - sa) * length;  // the piece's length
            auto depth_to = [&](double x) {  // depth from sa to sa + x (a length), tau linear
                return ta[3] * x + 0.5 * (tb[3] - ta[3]) / w * x * x;
            };
            for (int sub = 0; sub < 8; ++sub) {
                const double xa = w * sub / 8, xb = w * (sub + 1) / 8;
                for (int g = 0; g < 5; ++g) {
                    const double x = 0.5 * (xa + xb) + 0.5 * (xb - xa) * gx[g];
                    const double s = sa + x / length;
                    double m[4], e[4];
                    medium_at(s, m);
                    efn.on_interval(kg, g0 + s * dg, e);
                    const double t = std::exp(-(depth + depth_to(x)));
                    for (int k = 0; k < 3; ++k) rgb[k] += 0.5 * (xb - xa) * gw[g] * (m[k] * m[3] + e[k]) * t;
                }
            }
            depth += depth_to(w);
        }
        const double want[4] = {rgb[0], rgb[1], rgb[2], std::exp(-depth)};
        const double have[4] = {got.r, got.g, got.b, got.transmittance};
        for (int k = 0; k < 4; ++k) worst = std::max(worst, std::fabs(have[k] - want[k]) / (1.0 + std::fabs(want[k])));
        const TfCursor end_f = tf_locate(tfn.view(), f1), end_g = tf_locate(efn.view(), g1);
        EXPECT(c.idx == end_f.idx && e.idx == end_g.idx && c.f == f1 && e.f == g1, "trial %d: cursors not at the ends",
               trial);
    }
    EXPECT(worst < 2e-5, "worst relative difference %g", worst);
}

// A thin glowing piece in closed form (psi and the transmittance's first
// moment) against integrate_overlap_piece's Gauss-Legendre rule.
static void thin_emission_closed_form_matches_quadrature() {
    std::mt19937 gen(47);
    std::uniform_real_distribution<float> u(0.0f, 1.0f);
    double worst = 0.0;
    int thick = 0;
    for (int trial = 0; trial < 20000; ++trial) {
        const float depth = trial % 2 ? 0.499f * u(gen) : std::pow(10.0f, -8.0f + 7.7f * u(gen));
        const float share = trial % 50 == 0 ? 0.0f : trial % 50 == 1 ? 1.0f : u(gen);
        const float length = 0.01f + u(gen);
        const Vec4f cf{u(gen), u(gen), u(gen), depth * share / length}, cb{u(gen), u(gen), u(gen), depth * (1 - share) / length};
        const Vec4f ef{5 * u(gen), u(gen), trial % 3 ? u(gen) : 0.0f, 0.0f}, eb{5 * u(gen), u(gen), u(gen), 0.0f};
        Radiance closed{0.1f, 0.2f, 0.3f, 0.9f, 0.1f}, quadrature = closed;
        thick += !integrate_emitting_thin<Scalar>(length, cf, cb, ef, eb, closed, true);
        const MediumEnds medium{cf, cb};
        const Vec3f extra[2] = {Vec3f{ef.x, ef.y, ef.z}, Vec3f{eb.x, eb.y, eb.z}};
        integrate_overlap_piece(length, 1, &medium, quadrature, extra);
        const double pairs[4][2] = {{closed.r, quadrature.r}, {closed.g, quadrature.g}, {closed.b, quadrature.b},
                                    {closed.transmittance, quadrature.transmittance}};
        for (const auto& p : pairs) worst = std::max(worst, std::fabs(p[0] - p[1]) / (std::fabs(p[1]) + 1e-30));
    }
    EXPECT(thick == 0, "%d thin pieces not taken as thin", thick);
    EXPECT(worst < 1e-6, "worst relative difference %g", worst);
}

// A 6-tet-per-cell grid with every tet given its own four points (copies of
// the grid's), some copies with another value: duplicates to merge and
// conflicting duplicates to keep apart.
struct Exploded {
    std::vector<double> points, values;
    std::vector<int64_t> tets;
};

static Exploded exploded_grid(int n) {
    std::vector<double> values(n * n * n);
    std::mt19937 gen(3);
    for (double& v : values) v = std::uniform_real_distribution<double>(0, 1)(gen);
    const double m[16] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};
    const GridConversion grid = grid_to_tets(values.data(), n, n, n, m, 6, GridActivity{}, "f", 0, nullptr);
    const UninitializedVector<int32_t>& tets = grid.mesh->tets();
    const std::vector<double>& points = grid.mesh->points();
    const std::vector<double>& node_values = grid.mesh->field("f");
    Exploded out;
    for (size_t k = 0; k < tets.size(); ++k) {
        const int64_t v = tets[k];
        for (int c = 0; c < 3; ++c) {
            const double x = points[3 * v + c];
            out.points.push_back(x == 0.0 && gen() % 2 ? -0.0 : x);  // -0 and 0 are one position
        }
        out.values.push_back(node_values[v] + (gen() % 5 == 0 ? 1.0 : 0.0));
        out.tets.push_back(static_cast<int64_t>(k));
    }
    // Shuffle the tets' order so that coincident copies are not neighbours by index.
    for (size_t t = out.tets.size() / 4 - 1; t > 0; --t) {
        const size_t u = gen() % (t + 1);
        for (int i = 0; i < 4; ++i) std::swap(out.tets[4 * t + i], out.tets[4 * u + i]);
    }
    return out;
}

static void duplicate_detection_does_not_depend_on_hash_collisions() {
    const Exploded e = exploded_grid(7);
    UninitializedVector<int32_t> reference_tets;
    MeshReport reference;
    for (int bits : {64, 12, 3, 1, 0}) {
        std::map<std::string, std::vector<double>> fields{{"f", e.values}, {"g", e.values}};
        fields["g"][5] += 0.5;  // a second field that splits one group further
        MeshOptions options;
        options.duplicate_hash_bits = bits;
        TetMesh mesh(e.points, e.tets.data(), static_cast<int64_t>(e.tets.size() / 4), fields, options);
        const MeshReport& r = mesh.report();
        if (bits == 64) {
            reference = r;
            reference_tets = mesh.tets();
            EXPECT(r.duplicate_points > 0 && r.conflicting_duplicates > 0, "dups %lld, conflicting %lld",
                   static_cast<long long>(r.duplicate_points), static_cast<long long>(r.conflicting_duplicates));
            continue;
        }
        EXPECT(r.duplicate_points == reference.duplicate_points && r.conflicting_duplicates ==
                   reference.conflicting_duplicates && r.num_tets == reference.num_tets &&
                   r.boundary_faces == reference.boundary_faces && mesh.tets() == reference_tets,
               "%d hash bits: %lld/%lld duplicates, %lld/%lld conflicting", bits,
               static_cast<long long>(r.duplicate_points), static_cast<long long>(reference.duplicate_points),
               static_cast<long long>(r.conflicting_duplicates),
               static_cast<long long>(reference.conflicting_duplicates));
    }
}

static void coincident_points_do_not_depend_on_hash_collisions() {
    // One position (0 and -0 alike), values from a small set: one run of
    // positions whose value hashes collide when truncated.
    // (And one proper tet elsewhere: a mesh whose every tet collapses is refused.)
    const int n = 4000;
    std::vector<double> points(3 * n), values(n);
    std::vector<int64_t> tets(n);
    for (int i = 0; i < n; ++i) {
        points[3 * i] = 1.0;
        points[3 * i + 1] = i % 3 ? 0.0 : -0.0;
        values[i] = (i / 2 * 7) % 37;
        tets[i] = i;  // each tet has two pairs of equal values: all collapse when merged
    }
    const double proper[12] = {10, 0, 0, 11, 0, 0, 10, 1, 0, 10, 0, 1};
    for (int i = 0; i < 4; ++i) {
        points.insert(points.end(), proper + 3 * i, proper + 3 * i + 3);
        values.push_back(0.0);
        tets.push_back(n + i);
    }
    long long reference[3] = {0, 0, 0};
    for (int bits : {64, 2, 0}) {
        MeshOptions options;
        options.duplicate_hash_bits = bits;
        TetMesh mesh(points, tets.data(), n / 4 + 1, {{"f", values}}, options);
        const MeshReport& r = mesh.report();
        const long long got[3] = {r.duplicate_points, r.conflicting_duplicates, r.collapsed_tets};
        if (bits == 64) std::copy(got, got + 3, reference);
        EXPECT(got[0] == reference[0] && got[1] == reference[1] && got[2] == reference[2] && got[1] == 36 &&
                   got[0] == n - 37 && got[2] == n / 4,
               "%d hash bits: %lld duplicates, %lld conflicting, %lld collapsed", bits, got[0], got[1], got[2]);
    }
}

static void mesh_construction_is_cancellable() {
    const Exploded e = exploded_grid(24);  // 76k tets, 300k points
    std::map<std::string, std::vector<double>> fields{{"f", e.values}};
    const std::thread::id caller = std::this_thread::get_id();
    std::set<std::thread::id> pollers;
    int polls = 0;
    MeshOptions options;
    options.poll = [&] {
        pollers.insert(std::this_thread::get_id());
        return ++polls >= 1;  // the first poll comes at the first check
    };
    bool cancelled = false;
    try {
        TetMesh mesh(e.points, e.tets.data(), static_cast<int64_t>(e.tets.size() / 4), fields, options);
    } catch (const Error& error) {
        cancelled = error.kind() == ErrorKind::Cancelled && std::string(error.what()).find("cancelled while") == 0;
    }
    EXPECT(cancelled && polls == 1, "construction went on after the poll said stop (%d polls)", polls);
    EXPECT(pollers.size() == 1 && *pollers.begin() == caller, "polled on another thread");
    // A poll that never says stop is asked on this thread only and changes nothing.
    pollers.clear();
    options.poll = [&] {
        pollers.insert(std::this_thread::get_id());
        return false;
    };
    TetMesh polled(e.points, e.tets.data(), static_cast<int64_t>(e.tets.size() / 4), fields, options);
    TetMesh plain(e.points, e.tets.data(), static_cast<int64_t>(e.tets.size() / 4), fields, MeshOptions{});
    EXPECT(polled.tets() == plain.tets(), "a poll changed the mesh");
    EXPECT(pollers.size() == 1 && *pollers.begin() == caller, "polled on another thread");
}

static void thread_requests_are_capped_and_checked() {
    const int hw = hardware_thread_count();
    EXPECT(resolve_thread_count(0) == hw && resolve_thread_count(20000) == hw && resolve_thread_count(1) == 1,
           "resolve(0) %d, resolve(20000) %d, hardware %d", resolve_thread_count(0), resolve_thread_count(20000), hw);
    for (int bad : {-1, kMaxThreadRequest + 1}) {
        bool rejected = false;
        try {
            resolve_thread_count(bad);
        } catch (const Error& error) {
            rejected = error.kind() == ErrorKind::InvalidArgument;
        }
        EXPECT(rejected, "threads = %d accepted", bad);
    }
}

// The parallel sort gives std::sort's order where no two elements are
// equivalent, on any number of threads.
static void parallel_sort_is_std_sort() {
    std::mt19937_64 rng(5);
    for (int64_t n : {int64_t(10), int64_t(1 << 16) + 7, int64_t(300001)}) {
        std::vector<std::pair<uint64_t, int32_t>> data(static_cast<size_t>(n));
        for (int64_t i = 0; i < n; ++i) data[i] = {rng() % 1000, static_cast<int32_t>(i)};  // keys repeat, pairs do not
        std::shuffle(data.begin(), data.end(), rng);
        std::vector<std::pair<uint64_t, int32_t>> expected = data;
        std::sort(expected.begin(), expected.end());
        for (int threads : {1, 2, 0}) {
            std::vector<std::pair<uint64_t, int32_t>> sorted = data;
            parallel_sort(sorted.data(), n, threads, std::less<std::pair<uint64_t, int32_t>>());
            EXPECT(sorted == expected, "parallel_sort of %lld on %d threads is not std::sort's",
                   static_cast<long long>(n), threads);
        }
    }
}

// The parallel fold gives the serial one's (the first of equal minima, 0
// before -0 here) on any number of threads.
static void parallel_reduce_is_the_serial_fold() {
    std::vector<double> values(300000, -0.0);
    values[0] = 0.0;
    for (size_t i = 1; i < values.size(); i += 7) values[i] = 1.0 + double(i);
    auto smaller = [](double a, double b) { return std::min(a, b); };
    for (int threads : {1, 2, 0}) {
        const double lo = parallel_reduce(static_cast<int64_t>(values.size()), threads, 1000, INFINITY,
                                          [&](int64_t begin, int64_t end) {
                                              double l = INFINITY;
                                              for (int64_t i = begin; i < end; ++i) l = std::min(l, values[i]);
                                              return l;
                                          },
                                          smaller);
        EXPECT(lo == 0.0 && !std::signbit(lo), "parallel_reduce on %d threads gave %g, not the serial +0", threads, lo);
    }
}

// The serial BVH build (depth first; a node's faces partitioned about the
// middle of their centroids' longest axis, or ordered about their median by
// std::nth_element where that leaves a side empty or from depth 28): the
// parallel build must give its tree.
static std::vector<BvhNode> serial_face_bvh(std::vector<BoundaryFace>& faces, const std::vector<Vec3f>& positions,
                                            float pad) {
    struct Box {
        float lo[3], hi[3], c[3];
    };
    const int32_t n = static_cast<int32_t>(faces.size());
    std::vector<Box> boxes(n);
    std::vector<int32_t> order(n);
    for (int32_t i = 0; i < n; ++i) {
        for (int a = 0; a < 3; ++a) {
            const float x[3] = {(&positions[faces[i].v[0]].x)[a], (&positions[faces[i].v[1]].x)[a],
                                (&positions[faces[i].v[2]].x)[a]};
            boxes[i].lo[a] = std::min({x[0], x[1], x[2]});
            boxes[i].hi[a] = std::max({x[0], x[1], x[2]});
            boxes[i].c[a] = (x[0] + x[1] + x[2]) / 3;
        }
        order[i] = i;
    }
    std::vector<BvhNode> nodes;
    std::function<int32_t(int32_t, int32_t, int)> build = [&](int32_t begin, int32_t end, int depth) {
        const int32_t index = static_cast<int32_t>(nodes.size());
        nodes.emplace_back();
        BvhNode node;
        float clo[3] = {3.0e38f, 3.0e38f, 3.0e38f}, chi[3] = {-3.0e38f, -3.0e38f, -3.0e38f};
        for (int a = 0; a < 3; ++a) {
            node.lo[a] = 3.0e38f;
            node.hi[a] = -3.0e38f;
        }
        for (int32_t i = begin; i < end; ++i)
            for (int a = 0; a < 3; ++a) {
                node.lo[a] = std::min(node.lo[a], boxes[order[i]].lo[a]);
                node.hi[a] = std::max(node.hi[a], boxes[order[i]].hi[a]);
                clo[a] = std::min(clo[a], boxes[order[i]].c[a]);
                chi[a] = std::max(chi[a], boxes[order[i]].c[a]);
            }
        for (int a = 0; a < 3; ++a) {
            node.lo[a] -= pad;
            node.hi[a] += pad;
        }
        if (end - begin <= kBvhLeafSize) {
            node.index = begin;
            node.count = end - begin;
            nodes[index] = node;
            return index;
        }
        int axis = 0;
        for (int a = 1; a < 3; ++a)
            if (chi[a] - clo[a] > chi[axis] - clo[axis]) axis = a;
        int32_t mid = end;
        if (depth < 28 && chi[axis] > clo[axis]) {
            const float middle = 0.5f * (clo[axis] + chi[axis]);
            mid = static_cast<int32_t>(std::partition(order.begin() + begin, order.begin() + end,
                                                      [&](int32_t f) { return boxes[f].c[axis] < middle; }) -
                                       order.begin());
        }
        if (mid == begin || mid == end) {
            mid = begin + (end - begin) / 2;
            std::nth_element(order.begin() + begin, order.begin() + mid, order.begin() + end,
                             [&](int32_t x, int32_t y) {
                                 return boxes[x].c[axis] != boxes[y].c[axis] ? boxes[x].c[axis] < boxes[y].c[axis]
                                                                           : x < y;
                             });
        }
        build(begin, mid, depth + 1);
        node.index = build(mid, end, depth + 1);
        node.count = -axis;
        nodes[index] = node;
        return index;
    };
    build(0, n, 0);
    std::vector<BoundaryFace> sorted(n);
    for (int32_t i = 0; i < n; ++i) sorted[i] = faces[order[i]];
    faces.swap(sorted);
    return nodes;
}

static void bvh_is_the_serial_build() {
    // Faces on a coarse lattice of points, so that many centroids tie and the
    // index decides; counts that make uneven halves.
    std::mt19937 rng(11);
    std::vector<Vec3f> positions;
    for (int i = 0; i < 4000; ++i)
        positions.push_back(Vec3f{float(rng() % 23), float(rng() % 17) * 0.5f, float(rng() % 9) * 3.0f});
    for (int n : {1, 5, 9, 1000, 150001}) {
        std::vector<BoundaryFace> faces(static_cast<size_t>(n));
        for (BoundaryFace& f : faces) {
            for (int j = 0; j < 3; ++j) f.v[j] = static_cast<int32_t>(rng() % positions.size());
            f.face_ref = static_cast<int32_t>(rng());
        }
        std::vector<BoundaryFace> expected_faces = faces;
        const std::vector<BvhNode> expected = serial_face_bvh(expected_faces, positions, 0.01f);
        for (int threads : {1, 2, 0}) {
            UninitializedVector<BoundaryFace> built_faces(faces.begin(), faces.end());
            const UninitializedVector<BvhNode> built = build_face_bvh(built_faces, positions.data(), 0.01f, threads);
            const bool same_nodes = built.size() == expected.size() &&
                                    std::memcmp(built.data(), expected.data(), built.size() * sizeof(BvhNode)) == 0;
            const bool same_faces =
                std::memcmp(built_faces.data(), expected_faces.data(), n * sizeof(BoundaryFace)) == 0;
            EXPECT(same_nodes && same_faces, "BVH of %d faces on %d threads: nodes %s, faces %s", n, threads,
                   same_nodes ? "same" : "differ", same_faces ? "same" : "differ");
        }
    }
}

// Face links on a boundary with non-manifold edges everywhere (a checkerboard
// of cells meeting along edges): in each run of one vertex pair the first
// edge links to the second's face, every other edge to the previous one's,
// as the serial pairing of sorted edges gave.
static void face_links_are_the_serial_pairing() {
    const int n = 31;
    std::vector<double> values(n * n * n, 1.0);
    std::vector<uint8_t> mask((n - 1) * (n - 1) * (n - 1));
    for (int i = 0; i < n - 1; ++i)
        for (int j = 0; j < n - 1; ++j)
            for (int k = 0; k < n - 1; ++k) mask[(i * (n - 1) + j) * (n - 1) + k] = (i + j + k) % 2;
    GridActivity activity;
    activity.mask = mask.data();
    const double m[16] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};
    GeometryOptions options;
    options.reorder = false;
    options.conforming = true;
    PreparedMesh mesh(grid_to_tets(values.data(), n, n, n, m, 6, activity, "f", 0, nullptr).mesh, options);
    const MeshView view = mesh.view(mesh.field("f", 0));
    const int64_t nf = view.num_faces;
    std::vector<std::pair<uint64_t, int32_t>> edges;
    for (int64_t f = 0; f < nf; ++f)
        for (int j = 0; j < 3; ++j) {
            const uint32_t a = static_cast<uint32_t>(view.faces[f].v[j]);
            const uint32_t b = static_cast<uint32_t>(view.faces[f].v[(j + 1) % 3]);
            const uint64_t key = a < b ? (uint64_t(a) << 32 | b) : (uint64_t(b) << 32 | a);
            edges.push_back({key, static_cast<int32_t>(3 * f + j)});
        }
    std::sort(edges.begin(), edges.end());
    std::vector<int32_t> expected(static_cast<size_t>(3 * nf), -1);
    for (size_t i = 0; i + 1 < edges.size(); ++i) {
        if (edges[i].first != edges[i + 1].first) continue;
        const int32_t e0 = edges[i].second, e1 = edges[i + 1].second;
        if (expected[e0] < 0) expected[e0] = e1 / 3;
        if (expected[e1] < 0) expected[e1] = e0 / 3;
    }
    int64_t shared_by_four = 0;
    for (size_t i = 0; i + 3 < edges.size(); ++i) shared_by_four += edges[i].first == edges[i + 3].first;
    EXPECT(nf > 100000 && shared_by_four > 1000, "%lld faces, %lld edges of four faces", static_cast<long long>(nf),
           static_cast<long long>(shared_by_four));
    EXPECT(std::equal(expected.begin(), expected.end(), view.face_adjacent),
           "face links differ from the serial pairing");
}

// A grid's trilinear cells given cell by cell (GridCells::tet_cell and cell_points, the form of
// meshes whose trilinear cells are scattered among coarser tets) render as the full split's runs do,
// bit for bit, with the packets and without.
static void cell_records_render_as_runs() {
    const int n = 7;
    std::mt19937 gen(11);
    std::uniform_real_distribution<double> u(0.0, 1.0);
    std::vector<double> values(n * n * n);
    for (double& v : values) v = u(gen);
    const double h = 1.0 / (n - 1);
    const double m[16] = {h, 0, 0, 0, 0, h, 0, 0, 0, 0, -h, 0, 0, 0, 0, 1};
    const double tf_points[15] = {0.0, 0.2, 0.3, 0.9, 0.0, 0.5, 0.9, 0.5, 0.1, 3.0, 1.0, 1.0, 1.0, 0.4, 1.0};
    std::vector<std::vector<float>> images;
    for (int form = 0; form < 2; ++form) {
        GridConversion grid = grid_to_tets(values.data(), n, n, n, m, 6, GridActivity{}, "f", 0, nullptr, {}, true);
        GridCells& cells = grid.mesh->grid_cells();
        if (form == 1) {
            const int64_t per = cells.tets_per_cell;
            cells.tet_cell.resize(static_cast<size_t>(grid.mesh->num_tets()));
            cells.cell_points.assign(static_cast<size_t>(8 * cells.num_cells), -1);
            for (int64_t t = 0; t < grid.mesh->num_tets(); ++t) {
                cells.tet_cell[t] = static_cast<int32_t>(t / per);
                for (int i = 0; i < 4; ++i) {
                    const int32_t p = grid.mesh->tets()[4 * t + i];
                    cells.cell_points[8 * (t / per) + (p & 7)] = p;
                }
            }
            cells.tets_per_cell = 0;
        }
        GeometryOptions geometry;
        geometry.reorder = false;
        auto prepared = std::make_shared<PreparedMesh>(std::move(grid.mesh), geometry);
        Scene scene;
        scene.add(prepared, "f", TransferFunction(tf_points, 3), Isosurfaces(), Affine3d{});
        for (bool simd : {false, true}) {
            CameraView camera;
            camera.projection = Projection::Perspective;
            camera.eye = Vec3d{1.9, 1.4, 1.2};
            const Vec3d forward = normalize(Vec3d{0.5, 0.5, -0.5} - camera.eye);
            camera.forward = forward;
            camera.right = normalize(cross(forward, Vec3d{0, 0, 1}));
            camera.up = cross(camera.right, forward);
            camera.x0 = camera.y0 = -0.5;
            camera.x1 = camera.y1 = 0.5;
            FrameSettings settings;
            settings.simd = simd;
            settings.early_termination = kNoEarlyTermination;
            FrameBuffers out(24, 24);
            render_frame(scene, camera, settings, out, nullptr);
            images.emplace_back(out.rgba(), out.rgba() + 4 * 24 * 24);
        }
    }
    float largest = 0.0f;
    for (float v : images[0]) largest = std::max(largest, v);
    EXPECT(largest > 0.1f, "the grid shows (largest %g)", largest);
    for (size_t k = 1; k < images.size(); ++k) EXPECT(images[k] == images[0], "image %zu differs", k);
}

// The wide BVH holds every boundary face in exactly one leaf slot, each slot's
// box holds its faces, and the entry query over it finds what testing every
// boundary face finds: the nearest inward crossing past the bounds, the lower
// face on a tie. On grids culled at random (holes, cavities, several
// components), for rays from outside and inside, along the axes and through
// grid vertices, first entries and re-entries.
static void entry_query_is_the_nearest_of_all_faces() {
    std::mt19937 rng(29);
    const double m[16] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};
    int checked = 0, wrong = 0, coverage_errors = 0;
    for (int trial = 0; trial < 6; ++trial) {
        const int n = 6 + trial * 2;
        std::vector<double> values(static_cast<size_t>(n) * n * n, 1.0);
        std::vector<uint8_t> mask(static_cast<size_t>(n - 1) * (n - 1) * (n - 1));
        for (auto& cell : mask) cell = (rng() % 100) < 45 ? 1 : 0;
        GridActivity activity;
        activity.mask = mask.data();
        GeometryOptions options;
        options.conforming = true;
        PreparedMesh mesh(grid_to_tets(values.data(), n, n, n, m, trial % 2 ? 5 : 6, activity, "f", 0, nullptr).mesh,
                          options);
        const MeshView view = mesh.view(mesh.field("f", 0));
        if (view.num_faces == 0) continue;
        // Coverage: each face in one leaf slot, inside that slot's box.
        std::vector<int> seen(static_cast<size_t>(view.num_faces), 0);
        for (int32_t w = 0; w < view.num_nodes; ++w) {
            const BvhWideNode& node = view.nodes[w];
            for (int i = 0; i < 4; ++i) {
                if (node.count[i] <= 0) continue;
                for (int32_t f = node.child[i]; f < node.child[i] + node.count[i]; ++f) {
                    ++seen[f];
                    for (int j = 0; j < 3; ++j) {
                        const Vec4f p = view.verts[view.faces[f].v[j]];
                        const float xyz[3] = {p.x, p.y, p.z};
                        for (int a = 0; a < 3; ++a)
                            if (!(xyz[a] >= node.lo[a][i] && xyz[a] <= node.hi[a][i])) ++coverage_errors;
                    }
                }
            }
        }
        for (int v : seen) coverage_errors += v != 1;
        std::uniform_real_distribution<float> unit(0.0f, 1.0f);
        const Vec3f lo = view.bounds_lo, hi = view.bounds_hi;
        for (int ray = 0; ray < 400; ++ray) {
            Vec3f o{lo.x + (hi.x - lo.x) * (1.6f * unit(rng) - 0.3f), lo.y + (hi.y - lo.y) * (1.6f * unit(rng) - 0.3f),
                    lo.z + (hi.z - lo.z) * (1.6f * unit(rng) - 0.3f)};
            Vec3f d{unit(rng) - 0.5f, unit(rng) - 0.5f, unit(rng) - 0.5f};
            if (ray % 4 == 1) {  // along an axis, from a grid vertex's line
                const int a = static_cast<int>(rng() % 3);
                d = Vec3f{a == 0 ? 1.0f : 0.0f, a == 1 ? 1.0f : 0.0f, a == 2 ? 1.0f : 0.0f};
                if (rng() % 2) d = d * -1.0f;
                const Vec4f p = view.verts[rng() % view.num_verts];
                o = Vec3f{p.x, p.y, p.z} - d * 3.0f;
            } else if (ray % 4 == 2) {  // through a vertex
                const Vec4f p = view.verts[rng() % view.num_verts];
                d = Vec3f{p.x, p.y, p.z} - o;
            }
            const float len = length(d);
            if (!(len > 0.0f)) continue;
            const RayFrame r = make_ray_frame(o, d * (1.0f / len));
            // A first entry (no lower bound), then re-entries past each crossing found.
            float t_after = -3.0e38f;
            for (int hop = 0; hop < 6; ++hop) {
                EntryHit hit;
                uint32_t tests = 0;
                const bool found = find_entry(view, r, -3.0e38f, t_after, 0.0f, -1, hit, tests);
                bool best_found = false;
                EntryHit best;
                for (int32_t f = 0; f < view.num_faces; ++f) {
                    EntryHit h;
                    if (!entry_face_test(view, r, f, h) || !(h.t > t_after)) continue;
                    if (!best_found || h.t < best.t || (h.t == best.t && f < best.face)) {
                        best = h;
                        best_found = true;
                    }
                }
                ++checked;
                if (found != best_found || (found && (hit.face != best.face || hit.t != best.t))) ++wrong;
                if (!found) break;
                t_after = hit.t;
            }
        }
    }
    EXPECT(coverage_errors == 0, "wide BVH: %d faces outside their slot's box or not in exactly one leaf",
           coverage_errors);
    EXPECT(checked > 1000 && wrong == 0, "entry query: %d of %d answers differ from the nearest of all faces", wrong,
           checked);
}

// The wide node's slab tests as the CPU runs them (SSE) and as the portable
// loop (the CUDA build's) give the same hits and entry distances, bit for bit:
// random boxes, empty and flat slots, rays along axes (infinite inverse
// directions, NaNs where an origin lies on a slab plane) and bounds either side.
static void wide_node_tests_agree() {
    std::mt19937 rng(31);
    std::uniform_real_distribution<float> coord(-4.0f, 4.0f);
    int differ = 0, hit_slots = 0;
    for (int trial = 0; trial < 20000; ++trial) {
        alignas(32) BvhWideNode node;
        for (int i = 0; i < 4; ++i) {
            for (int a = 0; a < 3; ++a) {
                float x = std::round(coord(rng)), y = std::round(coord(rng));  // on planes the origins share
                if (rng() % 4 == 0) y = x;                                     // flat slots
                node.lo[a][i] = std::min(x, y);
                node.hi[a][i] = std::max(x, y);
            }
            node.count[i] = static_cast<int32_t>(rng() % 3) - 1;
            node.child[i] = 0;
            if (node.count[i] < 0)
                for (int a = 0; a < 3; ++a) {
                    node.lo[a][i] = 3.0e38f;
                    node.hi[a][i] = -3.0e38f;
                }
        }
        RayBox ray;
        ray.o = Vec3f{std::round(coord(rng)), std::round(coord(rng)), coord(rng)};
        Vec3f d{coord(rng), coord(rng), coord(rng)};
        const int aim = static_cast<int>(rng() % 4);  // most rays towards a slot's centre
        if (trial % 4 != 0 && node.count[aim] >= 0)
            d = Vec3f{0.5f * (node.lo[0][aim] + node.hi[0][aim]), 0.5f * (node.lo[1][aim] + node.hi[1][aim]),
                      0.5f * (node.lo[2][aim] + node.hi[2][aim])} - ray.o;
        if (trial % 3 == 0) d.x = 0.0f;
        if (trial % 5 == 0) d.y = 0.0f;
        ray.inv_d = Vec3f{1.0f / d.x, 1.0f / d.y, 1.0f / d.z};
        const float t_lo = trial % 2 ? -3.0e38f : coord(rng), t_hi = trial % 7 ? 3.0e38f : t_lo + 2.0f;
        float a[4], b[4];
        const uint32_t ha = wide_node_hits(node, ray, t_lo, t_hi, a);
        const uint32_t hb = wide_node_hits_portable(node, ray, t_lo, t_hi, b);
        differ += ha != hb || std::memcmp(a, b, sizeof a) != 0;
        hit_slots += __builtin_popcount(ha);
    }
    EXPECT(differ == 0 && hit_slots > 5000, "wide node tests: %d of 20000 differ between SSE and portable (%d hits)",
           differ, hit_slots);
}

// A boundary face is marked final exactly when no boundary vertex lies in
// front of its plane (beyond the pass's tolerance): the brute-force test over
// every boundary vertex agrees with the marking on randomly culled grids and
// on a whole (convex) box.
static void final_faces_are_the_supporting_ones() {
    std::mt19937 rng(37);
    const double m[16] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};
    int differ = 0, finals = 0, faces = 0;
    for (int trial = 0; trial < 5; ++trial) {
        const int n = 5 + trial;
        std::vector<double> values(static_cast<size_t>(n) * n * n, 1.0);
        std::vector<uint8_t> mask(static_cast<size_t>(n - 1) * (n - 1) * (n - 1), 1);
        if (trial > 0)
            for (auto& cell : mask) cell = (rng() % 100) < 70 ? 1 : 0;
        GridActivity activity;
        activity.mask = mask.data();
        GeometryOptions options;
        options.conforming = true;
        PreparedMesh mesh(grid_to_tets(values.data(), n, n, n, m, 6, activity, "f", 0, nullptr).mesh, options);
        const MeshView view = mesh.view(mesh.field("f", 0));
        const float scale = view.scale;
        for (int32_t f = 0; f < view.num_faces; ++f) {
            const BoundaryFace& face = view.faces[f];
            const Vec4f pa = view.verts[face.v[0]], pb = view.verts[face.v[1]], pc = view.verts[face.v[2]];
            const double ax = pa.x, ay = pa.y, az = pa.z;
            const double ux = pb.x - ax, uy = pb.y - ay, uz = pb.z - az, vx = pc.x - ax, vy = pc.y - ay,
                         vz = pc.z - az;
            const double nx = uy * vz - uz * vy, ny = uz * vx - ux * vz, nz = ux * vy - uy * vx;
            const double norm = std::sqrt(nx * nx + ny * ny + nz * nz);
            const double offset = nx * ax + ny * ay + nz * az, tol = 1e-6 * scale * norm;
            bool supporting = norm > 0.0;
            for (int32_t g = 0; g < view.num_faces && supporting; ++g)
                for (int j = 0; j < 3; ++j) {
                    const Vec4f p = view.verts[view.faces[g].v[j]];
                    if (nx * p.x + ny * p.y + nz * p.z > offset + tol) supporting = false;
                }
            const int32_t tet = face_ref_tet(face.face_ref), slot = face_ref_face(face.face_ref);
            const bool marked = view.next[4 * tet + slot] == kBoundaryFinal;
            differ += marked != supporting;
            finals += marked;
            ++faces;
        }
    }
    EXPECT(differ == 0 && finals > 0 && finals < faces, "final faces: %d of %d differ from the brute force (%d final)",
           differ, faces, finals);
}

// The pipelines the bindings call: build_mesh is TetMesh plus its render
// geometry, cancellable through both stages; convert_grid picks the full split
// without tolerances (its trilinear cells where asked) and the adaptive
// conversion with them, and reports progress rising to 1 through both stages.
static void mesh_pipelines_are_the_stages_they_join() {
    const Exploded e = exploded_grid(6);
    MeshArrays arrays;
    arrays.points = e.points;
    arrays.tets = e.tets.data();
    arrays.num_tets = static_cast<int64_t>(e.tets.size() / 4);
    arrays.fields = {{"f", e.values}};
    const std::shared_ptr<PreparedMesh> built = build_mesh(arrays, 0, true, nullptr);
    TetMesh direct(e.points, e.tets.data(), arrays.num_tets, {{"f", e.values}}, MeshOptions{});
    EXPECT(built->mesh().num_tets() == direct.num_tets() && built->num_tets() == direct.num_tets(),
           "build_mesh: %lld tets, TetMesh %lld", static_cast<long long>(built->mesh().num_tets()),
           static_cast<long long>(direct.num_tets()));
    EXPECT(built->mesh().report().duplicate_points == direct.report().duplicate_points &&
               built->mesh().report().duplicate_points > 0,
           "build_mesh's report is not TetMesh's (duplicates %lld)",
           static_cast<long long>(built->mesh().report().duplicate_points));
    int polls = 0;
    bool cancelled = false;
    try {
        build_mesh(arrays, 0, true, [&polls] { return ++polls >= 1; });
    } catch (const Error& error) {
        cancelled = error.kind() == ErrorKind::Cancelled;
    }
    EXPECT(cancelled && polls == 1, "build_mesh went on after its poll said stop (%d polls)", polls);

    const int64_t n = 9;
    std::vector<double> values(static_cast<size_t>(n * n * n));
    for (int64_t i = 0; i < n; ++i)
        for (int64_t j = 0; j < n; ++j)
            for (int64_t k = 0; k < n; ++k)
                values[static_cast<size_t>((i * n + j) * n + k)] = 0.5 * i - 0.25 * j + 0.125 * k;  // linear
    const double m[16] = {0.1, 0, 0, 0, 0, 0.1, 0, 0, 0, 0, 0.1, 0, 0, 0, 0, 1};
    GridRequest r;
    r.values = values.data();
    r.nx = r.ny = r.nz = n;
    r.index_to_world = m;
    r.field = "f";
    std::vector<double> fractions;
    r.progress = [&fractions](double f) {
        fractions.push_back(f);
        return false;
    };
    const ConvertedGrid split = convert_grid(r);
    const int64_t cells = (n - 1) * (n - 1) * (n - 1);
    EXPECT(split.mesh->mesh().num_tets() == 6 * cells && split.cells_kept == cells && split.trilinear_tets == 0,
           "full split: %lld tets of %lld cells", static_cast<long long>(split.mesh->mesh().num_tets()),
           static_cast<long long>(cells));
    EXPECT(!fractions.empty() && fractions.back() == 1.0 && std::is_sorted(fractions.begin(), fractions.end()),
           "progress did not rise to 1 (%zu calls)", fractions.size());
    r.trilinear = true;
    const ConvertedGrid cubic = convert_grid(r);
    EXPECT(cubic.trilinear_tets == 6 * cells && cubic.mesh->mesh().grid_cells().num_cells == cells,
           "trilinear split: %lld trilinear tets", static_cast<long long>(cubic.trilinear_tets));
    r.trilinear = false;
    r.tolerances = {1e-3};
    const ConvertedGrid adaptive = convert_grid(r);
    EXPECT(adaptive.mesh->mesh().num_tets() < split.mesh->mesh().num_tets() && adaptive.trilinear_tets == 0,
           "adaptive on a linear field: %lld tets (split %lld)", static_cast<long long>(adaptive.mesh->mesh().num_tets()),
           static_cast<long long>(split.mesh->mesh().num_tets()));
    r.progress = [](double f) { return f > 0.0; };
    cancelled = false;
    try {
        convert_grid(r);
    } catch (const Error& error) {
        cancelled = error.kind() == ErrorKind::Cancelled;
    }
    EXPECT(cancelled, "convert_grid went on after its progress said stop");
}

int main() {
    constant_box_renders_its_closed_form();
    cell_records_render_as_runs();
    orientation_is_antisymmetric();
    psi_closed_form_matches_quadrature();
    emission_intervals_are_the_search();
    emission_segments_match_quadrature();
    thin_emission_closed_form_matches_quadrature();
    duplicate_detection_does_not_depend_on_hash_collisions();
    coincident_points_do_not_depend_on_hash_collisions();
    mesh_construction_is_cancellable();
    mesh_pipelines_are_the_stages_they_join();
    thread_requests_are_capped_and_checked();
    parallel_reduce_is_the_serial_fold();
    parallel_sort_is_std_sort();
    bvh_is_the_serial_build();
    face_links_are_the_serial_pairing();
    entry_query_is_the_nearest_of_all_faces();
    wide_node_tests_agree();
    final_faces_are_the_supporting_ones();
    std::printf("%s (%d failures)\n", failures ? "FAILED" : "OK", failures);
    return failures ? 1 : 0;
}
