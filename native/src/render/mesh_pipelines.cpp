// SPDX-License-Identifier: GPL-3.0-or-later
#include "mesh_pipelines.h"

#include <utility>

namespace tetvol {

std::shared_ptr<PreparedMesh> build_mesh(MeshArrays arrays, int threads, bool reorder,
                                         const std::function<bool()>& poll) {
    MeshOptions options;
    options.threads = threads;
    options.poll = poll;
    auto mesh = std::make_unique<TetMesh>(std::move(arrays.points), arrays.tets, arrays.num_tets,
                                          std::move(arrays.fields), options, std::move(arrays.gradients),
                                          std::move(arrays.cell_fields));
    GeometryOptions geometry;
    geometry.threads = threads;
    geometry.reorder = reorder;
    if (poll) geometry.progress = [&poll](double) { return poll(); };
    return std::make_shared<PreparedMesh>(std::move(mesh), geometry);
}

ConvertedGrid convert_grid(const GridRequest& r) {
    // One progress from 0 to 1 over both stages: the tets, then the render
    // geometry (kGridShare: the tets' share of the time on smoke.vdb's 7M-tet
    // full split, 0.74 s of 1.31 s when it was measured).
    constexpr double kGridShare = 0.6;
    auto share = [&r](double lo, double width) -> std::function<bool(double)> {
        if (!r.progress) return nullptr;
        return [&r, lo, width](double f) { return r.progress(lo + width * f); };
    };
    GridConversion grid;
    if (!r.tolerances.empty()) {
        GridTolerance tolerance;
        tolerance.value = r.tolerances[0];
        tolerance.extra.assign(r.tolerances.begin() + 1, r.tolerances.end());
        grid = adaptive_grid_to_tets(r.values, r.nx, r.ny, r.nz, r.index_to_world, tolerance, r.activity, r.field,
                                     r.threads, share(0.0, kGridShare), r.extra, r.max_bytes);
    } else {
        grid = grid_to_tets(r.values, r.nx, r.ny, r.nz, r.index_to_world, r.split, r.activity, r.field, r.threads,
                            share(0.0, kGridShare), r.extra, r.trilinear, r.max_bytes);
    }
    ConvertedGrid out;
    out.cells_total = grid.cells_total;
    out.cells_kept = grid.cells_kept;
    out.max_node_error = grid.max_node_error;
    out.trilinear_tets = grid.trilinear_tets;
    GeometryOptions geometry;
    geometry.threads = r.threads;
    geometry.reorder = false;    // cells, tets and vertices come in Morton order already
    geometry.conforming = true;  // the split's faces match by its templates, the adaptive mesh's by closure
    geometry.progress = share(kGridShare, 1.0 - kGridShare);
    out.mesh = std::make_shared<PreparedMesh>(std::move(grid.mesh), geometry);
    return out;
}

}  // namespace tetvol
