// SPDX-License-Identifier: GPL-3.0-or-later
#include "affine.h"

#include <cmath>

#include "errors.h"

namespace tetvol {

Affine3d checked_affine(const double* rows, const char* what) {
    for (int i = 0; i < 16; ++i)
        if (!std::isfinite(rows[i]))
            fail(ErrorKind::InvalidArgument, what, ": entry [", i / 4, "][", i % 4, "] = ", rows[i], " is not finite");
    Affine3d a;
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 4; ++c) a.m[r][c] = rows[4 * r + c];
    const double det = relative_determinant(a);
    if (!(std::abs(det) > 1e-12))
        fail(ErrorKind::InvalidArgument, what, " is singular (determinant ", a.determinant(), ", ", det,
             " relative to its largest entry cubed): it would flatten the volume");
    if (rows[12] != 0.0 || rows[13] != 0.0 || rows[14] != 0.0 || rows[15] != 1.0)
        fail(ErrorKind::InvalidArgument, what, ": the last row must be (0, 0, 0, 1) (an affine map), got (",
             rows[12], ", ", rows[13], ", ", rows[14], ", ", rows[15], ")");
    return a;
}

}  // namespace tetvol
