// SPDX-License-Identifier: GPL-3.0-or-later
//
// Host/device markers. Every kernel header marks its functions TETVOL_HD so that
// the same source compiles as plain C++ for the CPU backend and, under nvcc, as
// __host__ __device__ code for the CUDA backend. Without nvcc the macros expand
// to nothing and the headers need no CUDA at all.
#pragma once

#if defined(__CUDACC__)
#define TETVOL_HD __host__ __device__
#define TETVOL_DEVICE __device__
#else
#define TETVOL_HD
#define TETVOL_DEVICE
#endif

// Inlining control for the per-step hot path, and for its rare slow paths.
#if defined(__CUDACC__)
#define TETVOL_INLINE __forceinline__
#define TETVOL_NOINLINE __noinline__
#elif defined(__GNUC__) || defined(__clang__)
#define TETVOL_INLINE inline __attribute__((always_inline))
#define TETVOL_NOINLINE __attribute__((noinline))
#else
#define TETVOL_INLINE inline
#define TETVOL_NOINLINE
#endif

// TETVOL_DEVICE_PASS is 1 only while nvcc compiles the device side of a file.
#if defined(__CUDA_ARCH__)
#define TETVOL_DEVICE_PASS 1
#else
#define TETVOL_DEVICE_PASS 0
#endif
