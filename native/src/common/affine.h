// SPDX-License-Identifier: GPL-3.0-or-later
//
// Affine maps of 3-space in double: a 3x3 linear part and a translation, the
// rows of a 4x4 matrix whose last row is (0, 0, 0, 1). A scene instance places
// a mesh with one (object to world); rays go the other way (world to object),
// so the mesh's arrays never change when an instance moves.
#pragma once

#include <cmath>

#include "vec.h"

namespace tetvol {

struct Affine3d {
    double m[3][4] = {{1, 0, 0, 0}, {0, 1, 0, 0}, {0, 0, 1, 0}};

    TETVOL_HD Vec3d point(const Vec3d& p) const {
        return Vec3d{m[0][0] * p.x + m[0][1] * p.y + m[0][2] * p.z + m[0][3],
                     m[1][0] * p.x + m[1][1] * p.y + m[1][2] * p.z + m[1][3],
                     m[2][0] * p.x + m[2][1] * p.y + m[2][2] * p.z + m[2][3]};
    }
    TETVOL_HD Vec3d vector(const Vec3d& v) const {
        return Vec3d{m[0][0] * v.x + m[0][1] * v.y + m[0][2] * v.z, m[1][0] * v.x + m[1][1] * v.y + m[1][2] * v.z,
                     m[2][0] * v.x + m[2][1] * v.y + m[2][2] * v.z};
    }
    TETVOL_HD double determinant() const {
        return m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0]) +
               m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
    }
    TETVOL_HD bool is_identity() const {
        for (int r = 0; r < 3; ++r)
            for (int c = 0; c < 4; ++c)
                if (m[r][c] != (r == c ? 1.0 : 0.0)) return false;
        return true;
    }
};

// The power of two nearest above the largest entry of the linear part (1 for
// a zero map): dividing by it is exact, and keeps products of three entries
// in range for maps of any size (1e-300 or 1e300 per unit).
TETVOL_HD inline double linear_size(const Affine3d& a) {
    double largest = 0.0;
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) largest = fmax(largest, fabs(a.m[r][c]));
    if (!(largest > 0.0) || !(largest <= 1.7976931348623157e308)) return 1.0;  // zero, inf or NaN
    return ldexp(1.0, ilogb(largest) + 1);
}

// The determinant of the linear part divided by linear_size cubed: in
// (-1, 1), scale-free, near 0 for a map that flattens space.
TETVOL_HD inline double relative_determinant(const Affine3d& a) {
    const double s = 1.0 / linear_size(a);
    Affine3d n;
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) n.m[r][c] = a.m[r][c] * s;
    return n.determinant();
}

// The inverse map; the caller checks that the map is invertible. Computed on
// the linear part divided by linear_size (exactly), so that it neither
// underflows nor overflows however small or large the map: for maps of
// ordinary size the bits are those of the plain formula.
TETVOL_HD inline Affine3d inverse(const Affine3d& a_in) {
    const double size = linear_size(a_in), s = 1.0 / size;
    Affine3d a = a_in;
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) a.m[r][c] *= s;
    const double(*m)[4] = a.m;
    const double inv_det = 1.0 / a.determinant();
    Affine3d r;
    r.m[0][0] = (m[1][1] * m[2][2] - m[1][2] * m[2][1]) * inv_det;
    r.m[0][1] = (m[0][2] * m[2][1] - m[0][1] * m[2][2]) * inv_det;
    r.m[0][2] = (m[0][1] * m[1][2] - m[0][2] * m[1][1]) * inv_det;
    r.m[1][0] = (m[1][2] * m[2][0] - m[1][0] * m[2][2]) * inv_det;
    r.m[1][1] = (m[0][0] * m[2][2] - m[0][2] * m[2][0]) * inv_det;
    r.m[1][2] = (m[0][2] * m[1][0] - m[0][0] * m[1][2]) * inv_det;
    r.m[2][0] = (m[1][0] * m[2][1] - m[1][1] * m[2][0]) * inv_det;
    r.m[2][1] = (m[0][1] * m[2][0] - m[0][0] * m[2][1]) * inv_det;
    r.m[2][2] = (m[0][0] * m[1][1] - m[0][1] * m[1][0]) * inv_det;
    // The inverse of the scaled part, divided by the scale: the inverse of the map's.
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) r.m[i][j] *= s;
    const double(*t)[4] = a_in.m;
    for (int i = 0; i < 3; ++i)
        r.m[i][3] = -(r.m[i][0] * t[0][3] + r.m[i][1] * t[1][3] + r.m[i][2] * t[2][3]);
    return r;
}

// The affine map of the rows of a 4 x 4 matrix (row-major), checked as every
// entry point needs it: finite entries, an invertible linear part (relative
// determinant above 1e-12: beyond that the map flattens what float can
// resolve), and a last row of (0, 0, 0, 1). Raises Error(InvalidArgument)
// naming `what` and the rule broken (common/affine.cpp).
Affine3d checked_affine(const double* rows, const char* what);

// a after b: (a * b)(p) = a(b(p)).
TETVOL_HD inline Affine3d compose(const Affine3d& a, const Affine3d& b) {
    Affine3d r;
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 4; ++j) {
            double s = j == 3 ? a.m[i][3] : 0.0;
            for (int k = 0; k < 3; ++k) s += a.m[i][k] * b.m[k][j];
            r.m[i][j] = s;
        }
    return r;
}

// Normals (gradients) map by the inverse transpose of the linear part; in float
// for the kernels, which only need directions.
struct NormalMatrix {
    float m[3][3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
    bool identity = true;

    TETVOL_HD Vec3f apply(const Vec3f& g) const {
        if (identity) return g;
        return Vec3f{m[0][0] * g.x + m[0][1] * g.y + m[0][2] * g.z, m[1][0] * g.x + m[1][1] * g.y + m[1][2] * g.z,
                     m[2][0] * g.x + m[2][1] * g.y + m[2][2] * g.z};
    }
};

// For gradients in the space `world_to_object` maps into: g_world = L^T g_object,
// L being world_to_object's linear part (the inverse transpose of object to world).
inline NormalMatrix normal_matrix(const Affine3d& world_to_object) {
    NormalMatrix n;
    n.identity = true;
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) {
            n.m[r][c] = static_cast<float>(world_to_object.m[c][r]);
            if (world_to_object.m[c][r] != (r == c ? 1.0 : 0.0)) n.identity = false;
        }
    return n;
}

}  // namespace tetvol
