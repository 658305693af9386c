// SPDX-License-Identifier: GPL-3.0-or-later
//
// Morton (Z-order) codes: interleaving the bits of three coordinates puts
// points close in space close in the order, which is how cells, bricks and
// tets are laid out so that a ray's consecutive tets share cache lines.
#pragma once

#include <cstdint>

namespace tetvol {

// The low 21 bits of x spread to every third bit.
inline uint64_t spread_bits3(uint64_t x) {
    x &= 0x1fffff;
    x = (x | x << 32) & 0x1f00000000ffffULL;
    x = (x | x << 16) & 0x1f0000ff0000ffULL;
    x = (x | x << 8) & 0x100f00f00f00f00fULL;
    x = (x | x << 4) & 0x10c30c30c30c30c3ULL;
    x = (x | x << 2) & 0x1249249249249249ULL;
    return x;
}

// The 63-bit code of (x, y, z), each below 2^21.
inline uint64_t morton3(uint64_t x, uint64_t y, uint64_t z) {
    return spread_bits3(x) | spread_bits3(y) << 1 | spread_bits3(z) << 2;
}

}  // namespace tetvol
