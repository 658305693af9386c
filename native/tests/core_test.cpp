// SPDX-License-Identifier: GPL-3.0-or-later
//
// The core library used from C++ alone, with no Python: builds a mesh from a
// grid, renders a scene of it and checks it against closed forms, and checks the
// orientation test's antisymmetry and psi's two evaluations against each other.
#include <cmath>
#include <cstdio>
#include <random>
#include <vector>

#include "kernels/psi.h"
#include "kernels/ray_frame.h"
#include "mesh/grid_to_tets.h"
#include "mesh/tet_mesh.h"
#include "render/frame.h"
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
    GridTets grid = grid_to_tets(values.data(), n, n, n, m, 6, GridActivity{}, nullptr);
    std::map<std::string, std::vector<double>> fields{{"f", grid.values}};
    auto mesh = std::make_unique<TetMesh>(grid.points, grid.tets.data(), static_cast<int64_t>(grid.tets.size() / 4),
                                          fields, MeshOptions{});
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
        settings.opacity_threshold = 2.0f;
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

int main() {
    constant_box_renders_its_closed_form();
    orientation_is_antisymmetric();
    psi_closed_form_matches_quadrature();
    std::printf("%s (%d failures)\n", failures ? "FAILED" : "OK", failures);
    return failures ? 1 : 0;
}
