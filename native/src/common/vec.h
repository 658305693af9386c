// SPDX-License-Identifier: GPL-3.0-or-later
//
// Small value types shared by host and device code: 3- and 4-vectors in float
// and double, and arithmetic whose rounding is pinned down where the traversal
// needs bit-identical results at different call sites (see mul_rn/add_rn).
#pragma once

#include <cmath>
#include <cstdint>

#include "host_device.h"

namespace tetvol {

struct Vec3f {
    float x, y, z;
};

struct alignas(16) Vec4f {
    float x, y, z, w;
};

struct Vec3d {
    double x, y, z;
};

// Multiplication and addition that the compiler may not fuse into an FMA.
// The host build uses -ffp-contract=off for the kernels; on the device nvcc
// contracts by default, so the intrinsics pin the rounding there.
TETVOL_HD inline float mul_rn(float a, float b) {
#if TETVOL_DEVICE_PASS
    return __fmul_rn(a, b);
#else
    return a * b;
#endif
}

TETVOL_HD inline float add_rn(float a, float b) {
#if TETVOL_DEVICE_PASS
    return __fadd_rn(a, b);
#else
    return a + b;
#endif
}

TETVOL_HD inline float sub_rn(float a, float b) {
#if TETVOL_DEVICE_PASS
    return __fsub_rn(a, b);
#else
    return a - b;
#endif
}

TETVOL_HD inline Vec3f make_vec3f(float x, float y, float z) { return Vec3f{x, y, z}; }
TETVOL_HD inline Vec3f operator+(Vec3f a, Vec3f b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
TETVOL_HD inline Vec3f operator-(Vec3f a, Vec3f b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
TETVOL_HD inline Vec3f operator*(Vec3f a, float s) { return {a.x * s, a.y * s, a.z * s}; }
TETVOL_HD inline Vec3f operator*(float s, Vec3f a) { return {a.x * s, a.y * s, a.z * s}; }
TETVOL_HD inline float dot(Vec3f a, Vec3f b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
TETVOL_HD inline Vec3f cross(Vec3f a, Vec3f b) {
    return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}
TETVOL_HD inline float length(Vec3f a) { return sqrtf(dot(a, a)); }

TETVOL_HD inline Vec3d operator+(Vec3d a, Vec3d b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
TETVOL_HD inline Vec3d operator-(Vec3d a, Vec3d b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
TETVOL_HD inline Vec3d operator*(Vec3d a, double s) { return {a.x * s, a.y * s, a.z * s}; }
TETVOL_HD inline Vec3d operator*(double s, Vec3d a) { return {a.x * s, a.y * s, a.z * s}; }
TETVOL_HD inline double dot(Vec3d a, Vec3d b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
TETVOL_HD inline Vec3d cross(Vec3d a, Vec3d b) {
    return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}
TETVOL_HD inline double length(Vec3d a) { return sqrt(dot(a, a)); }
// |a| for any finite a: scaled by its largest component first, so that the
// squares neither overflow (1e300) nor underflow (1e-300).
TETVOL_HD inline double stable_length(Vec3d a) {
    const double m = fmax(fmax(fabs(a.x), fabs(a.y)), fabs(a.z));
    if (!(m > 0.0) || !(m <= 1.7976931348623157e308)) return m;
    const double s = 1.0 / m;
    return m * length(Vec3d{a.x * s, a.y * s, a.z * s});
}
TETVOL_HD inline Vec3d normalize(Vec3d a) { return a * (1.0 / length(a)); }
TETVOL_HD inline Vec3f to_float(Vec3d a) {
    return {static_cast<float>(a.x), static_cast<float>(a.y), static_cast<float>(a.z)};
}

TETVOL_HD inline float clamp01(float x) { return x < 0.0f ? 0.0f : (x > 1.0f ? 1.0f : x); }

}  // namespace tetvol
