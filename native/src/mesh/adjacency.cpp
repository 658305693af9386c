// SPDX-License-Identifier: GPL-3.0-or-later
#include "adjacency.h"

#include <algorithm>

#include "../common/cancel.h"
#include "../common/errors.h"
#include "../common/parallel.h"
#include "tet_topology.h"

namespace tetvol {

namespace {

struct FaceEntry {
    int32_t b, c;  // the two larger vertex indices of the face, b < c
    int32_t ref;   // (tet << 2) | face
};

inline bool entry_less(const FaceEntry& x, const FaceEntry& y) {
    if (x.b != y.b) return x.b < y.b;
    if (x.c != y.c) return x.c < y.c;
    return x.ref < y.ref;
}

inline void sorted_face(const int32_t* tet, int face, int32_t& a, int32_t& b, int32_t& c) {
    a = tet[tet_face_vertex(face, 0)];
    b = tet[tet_face_vertex(face, 1)];
    c = tet[tet_face_vertex(face, 2)];
    if (a > b) std::swap(a, b);
    if (b > c) std::swap(b, c);
    if (a > b) std::swap(a, b);
}

}  // namespace

void compute_adjacency(const int32_t* tets, int64_t num_tets, int64_t num_points, int threads,
                       UninitializedVector<int32_t>& neighbors, std::vector<int32_t>& boundary, Canceller* cancel) {
    Canceller never(nullptr);
    Canceller& stop = cancel ? *cancel : never;
    const char* stage = "finding the face neighbours of the tets";
    const int64_t num_faces = 4 * num_tets;
    neighbors.assign(static_cast<size_t>(num_faces), kNoNeighbor);
    boundary.clear();
    if (num_tets == 0) return;

    // Counting sort of faces by their smallest vertex, one histogram per
    // block of tets so the blocks count and scatter in parallel; each bucket
    // still lists its faces in tet order, as a serial pass would.
    const int blocks = static_cast<int>(std::min<int64_t>(resolve_thread_count(threads), (num_tets + 65535) / 65536));
    const int64_t per_block = (num_tets + blocks - 1) / blocks;
    std::vector<std::vector<int32_t>> counts(static_cast<size_t>(blocks));
    parallel_for(blocks, threads, 1, [&](int64_t first, int64_t last) {
        for (int64_t k = first; k < last; ++k) {
            std::vector<int32_t>& count = counts[static_cast<size_t>(k)];
            count.assign(static_cast<size_t>(num_points), 0);
            for (int64_t t = k * per_block, end = std::min(num_tets, t + per_block); t < end; ++t) {
                stop.every(t, stage);
                for (int f = 0; f < 4; ++f) {
                    int32_t a, b, c;
                    sorted_face(tets + 4 * t, f, a, b, c);
                    ++count[a];
                }
            }
        }
    });
    // offsets[v]: first entry of bucket v; counts become each block's cursor.
    std::vector<int32_t> offsets(static_cast<size_t>(num_points) + 1, 0);
    for (int64_t v = 0, at = 0; v < num_points; ++v) {
        stop.every(v, stage);
        offsets[v] = static_cast<int32_t>(at);
        for (int k = 0; k < blocks; ++k) {
            const int32_t n = counts[k][v];
            counts[k][v] = static_cast<int32_t>(at);
            at += n;
        }
    }
    offsets[num_points] = static_cast<int32_t>(num_faces);
    std::vector<FaceEntry> entries(static_cast<size_t>(num_faces));
    parallel_for(blocks, threads, 1, [&](int64_t first, int64_t last) {
        for (int64_t k = first; k < last; ++k) {
            std::vector<int32_t>& cursor = counts[static_cast<size_t>(k)];
            for (int64_t t = k * per_block, end = std::min(num_tets, t + per_block); t < end; ++t) {
                stop.every(t, stage);
                for (int f = 0; f < 4; ++f) {
                    int32_t a, b, c;
                    sorted_face(tets + 4 * t, f, a, b, c);
                    entries[cursor[a]++] = FaceEntry{b, c, pack_face_ref(static_cast<int32_t>(t), f)};
                }
            }
        }
    });

    // Match equal faces inside each bucket; buckets are independent.
    std::vector<uint8_t> is_boundary(static_cast<size_t>(num_faces), 0);
    parallel_for(num_points, threads, 4096, [&](int64_t begin, int64_t end) {
        stop.check(stage);
        for (int64_t v = begin; v < end; ++v) {
            FaceEntry* first = entries.data() + offsets[v];
            FaceEntry* last = entries.data() + offsets[v + 1];
            std::sort(first, last, entry_less);
            for (FaceEntry* run = first; run != last;) {
                FaceEntry* run_end = run + 1;
                while (run_end != last && run_end->b == run->b && run_end->c == run->c) ++run_end;
                const int64_t count = run_end - run;
                if (count == 1) {
                    is_boundary[run->ref] = 1;
                } else if (count == 2) {
                    neighbors[run[0].ref] = run[1].ref;
                    neighbors[run[1].ref] = run[0].ref;
                } else {
                    std::string tet_list;
                    for (FaceEntry* e = run; e != run_end; ++e) {
                        if (!tet_list.empty()) tet_list += ", ";
                        tet_list += std::to_string(face_ref_tet(e->ref));
                    }
                    fail(ErrorKind::NonManifold, "face (", v, ", ", run->b, ", ", run->c, ") is shared by ", count,
                         " tets (", tet_list, "); a face may belong to at most two tets");
                }
                run = run_end;
            }
        }
    });
    for (int64_t f = 0; f < num_faces; ++f) {
        stop.every(f, stage);
        if (is_boundary[f]) boundary.push_back(static_cast<int32_t>(f));
    }
}

}  // namespace tetvol
