// SPDX-License-Identifier: GPL-3.0-or-later
//
// Gradients of a piecewise-linear field (docs/method.md, "Data the renderer reads"), in double.
//
// Per tet, the gradient g of the linear interpolant solves E g = df with the
// edge matrix E = [v1-v0; v2-v0; v3-v0] and df_j = f_j - f0. Written with cross
// products, 6 V g = df1 (e2 x e3) + df2 (e3 x e1) + df3 (e1 x e2), so the
// volume-weighted gradient needs no division and stays bounded on slivers.
//
// Green–Gauss vertex gradients are the volume-weighted mean over the tets
// around a vertex, sum(V_i g_i) / sum(V_i). By the divergence theorem this is
// also (1/V) times the surface integral of f n over the boundary of the
// vertex's star, hence the name. On a linear field every g_i is the exact
// gradient, so the mean is exact at every vertex, interior or boundary. On a
// curved field an interior vertex with a point-symmetric star (a regular grid
// split with the 6-tet Kuhn rule) is exact up to second order, because the
// quadratic terms of opposite tets cancel; a boundary vertex only sees the
// tets on one side, so its estimate is one-sided and first-order accurate.
// Zero-volume tets get weight zero; a vertex surrounded only by them, or used
// by no tet, gets the zero vector (the renderer then falls back to the tet's
// own gradient, and to the view direction).
#pragma once

#include <cstdint>
#include <vector>

namespace tetvol {

// m*3 gradients of the linear interpolant in each tet; zero for flat tets.
std::vector<double> tet_gradients(const double* points, const int32_t* tets, int64_t num_tets, const double* values,
                                  int threads);

// n*3 Green–Gauss (volume-weighted) vertex gradients.
std::vector<double> vertex_gradients(const double* points, int64_t num_points, const int32_t* tets, int64_t num_tets,
                                     const double* values, int threads);

}  // namespace tetvol
