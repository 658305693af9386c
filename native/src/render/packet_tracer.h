// SPDX-License-Identifier: GPL-3.0-or-later
//
// The CPU's packet tile renderer: sixteen rays of a tile, as two interleaved
// groups of eight in AVX2 registers (kernels/lanes_pair.h), take their common
// steps together, running the same kernels as the scalar tracer
// (kernels/lanes.h). Whatever is not a common step (entry, near clip,
// isosurface hits, re-entry, far clip, the step cap) is handed to the lane's
// scalar tracer, which hands the ray back once it is in stride again.
#pragma once

#include "../kernels/render_ray.h"
#include "depth_profiles.h"
#include "renderer.h"

namespace tetvol {

// Built with AVX2 support and running on a processor that has it.
bool packet_tracer_available();

// Traces `samples` through volume v.
void render_volume_packet(const FramePlan& plan, const InstanceView& v, TileSamples& samples, RayCounters& counters);

// Traces `samples` through volume v, recording each ray's optical depth into `profiles` (its
// position in `samples` its row) rather than a film.
void profile_volume_packet(const FramePlan& plan, const InstanceView& v, TileSamples& samples,
                           DepthProfiles& profiles, RayCounters& counters);

}  // namespace tetvol
