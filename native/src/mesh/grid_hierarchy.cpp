// SPDX-License-Identifier: GPL-3.0-or-later
#include "grid_hierarchy.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdlib>
#include <map>
#include <unordered_map>

#include "../common/errors.h"

namespace tetvol {

namespace {

struct SimTet {
    int32_t v[4][3];  // node coordinates
    int32_t tag;
};

void sim_bisect(const SimTet& t, SimTet& first, SimTet& second) {
    const int k = t.tag;
    int32_t z[3];
    for (int a = 0; a < 3; ++a) z[a] = (t.v[0][a] + t.v[k][a]) / 2;
    for (int i = 0; i < 4; ++i)
        for (int a = 0; a < 3; ++a) {
            first.v[i][a] = i < k ? t.v[i][a] : (i == k ? z[a] : t.v[i][a]);
            second.v[i][a] = i < k ? t.v[i + 1][a] : (i == k ? z[a] : t.v[i][a]);
        }
    first.tag = second.tag = k > 1 ? k - 1 : 3;
}

// A tet's centre (doubled coordinates: the sum of its refinement edge's ends), scale and offsets.
struct Identity {
    int32_t p[3];
    int m;
    int key;
    std::array<int8_t, 13> code;  // offsets (12) and tag: the class's identity within its key
};

Identity identify(const SimTet& t) {
    Identity id;
    for (int a = 0; a < 3; ++a) id.p[a] = t.v[0][a] + t.v[t.tag][a];
    id.key = diamond_key(id.p, id.m);
    const int32_t h = int32_t(1) << id.m;
    for (int i = 0; i < 4; ++i)
        for (int a = 0; a < 3; ++a) {
            const int32_t d = 2 * t.v[i][a] - id.p[a];
            if (d % h != 0 || std::abs(d / h) > 1) fail(ErrorKind::Internal, "grid hierarchy: an offset off the lattice");
            id.code[3 * i + a] = static_cast<int8_t>(d / h);
        }
    id.code[12] = static_cast<int8_t>(t.tag);
    return id;
}

HierarchyTables build() {
    constexpr int L = 3, S = 1 << L;  // enough for every class to meet its children and twins
    std::vector<std::vector<SimTet>> levels(1);
    const int axes[6][3] = {{0, 1, 2}, {0, 2, 1}, {1, 0, 2}, {1, 2, 0}, {2, 0, 1}, {2, 1, 0}};
    for (const auto& order : axes) {
        SimTet t{};
        for (int s = 0; s < 3; ++s) {
            for (int c = 0; c < 3; ++c) t.v[s + 1][c] = t.v[s][c];
            t.v[s + 1][order[s]] = S;
        }
        t.tag = 3;
        levels[0].push_back(t);
    }
    auto refinable = [](const SimTet& t) {
        for (int a = 0; a < 3; ++a)
            if ((t.v[t.tag][a] - t.v[0][a]) & 1) return false;
        return true;
    };
    while (refinable(levels.back().front())) {
        std::vector<SimTet> next;
        for (const SimTet& t : levels.back()) {
            SimTet a, b;
            sim_bisect(t, a, b);
            next.push_back(a);
            next.push_back(b);
        }
        levels.push_back(std::move(next));
    }

    // Classes: the distinct (key, offsets, tag), sorted within each key.
    std::map<std::pair<int, std::array<int8_t, 13>>, int> index;
    for (const auto& level : levels)
        for (const SimTet& t : level) {
            const Identity id = identify(t);
            index.emplace(std::make_pair(id.key, id.code), 0);
        }
    HierarchyTables out;
    out.classes.resize(index.size());
    int n = 0;
    for (auto& entry : index) {
        const int key = entry.first.first;
        if (out.count[key] == 0) out.first[key] = static_cast<int16_t>(n);
        HierarchyClass& c = out.classes[n];
        c = HierarchyClass{};
        for (int i = 0; i < 4; ++i)
            for (int a = 0; a < 3; ++a) c.off[i][a] = entry.first.second[3 * i + a];
        c.tag = entry.first.second[12];
        for (int d = 0; d < kDirections; ++d) {
            int lo = 100, hi = -100;
            for (int i = 0; i < 4; ++i) {
                const int u = kDirection[d][0] * c.off[i][0] + kDirection[d][1] * c.off[i][1] + kDirection[d][2] * c.off[i][2];
                lo = std::min(lo, u);
                hi = std::max(hi, u);
            }
            c.ext_lo[d] = static_cast<int8_t>(lo);
            c.ext_hi[d] = static_cast<int8_t>(hi);
        }
        c.newest = static_cast<int8_t>(c.tag == 3 ? 1 : c.tag + 1);
        const int odd = key & 7;
        const int odd_count = (odd & 1) + ((odd >> 1) & 1) + ((odd >> 2) & 1);
        c.type = static_cast<int8_t>(3 - odd_count);
        c.key = static_cast<int16_t>(key);
        c.pos = out.count[key]++;
        double e[3][3];
        for (int r = 0; r < 3; ++r)
            for (int a = 0; a < 3; ++a) e[r][a] = double(c.off[r + 1][a] - c.off[0][a]);
        const double det = e[0][0] * (e[1][1] * e[2][2] - e[1][2] * e[2][1]) -
                           e[0][1] * (e[1][0] * e[2][2] - e[1][2] * e[2][0]) +
                           e[0][2] * (e[1][0] * e[2][1] - e[1][1] * e[2][0]);
        if (det == 0) fail(ErrorKind::Internal, "grid hierarchy: a flat class");
        c.positive = det > 0;
        for (int mirrored = 0; mirrored < 2; ++mirrored) {
            const bool swapped = c.positive == mirrored;
            for (int f = 0; f < 4; ++f) c.slot[mirrored][f] = static_cast<int8_t>(swapped && f >= 2 ? 5 - f : f);
        }
        // inverse = adjugate / det, so that g = inverse * df solves e g = df.
        for (int r = 0; r < 3; ++r)
            for (int cc = 0; cc < 3; ++cc) {
                const int r1 = (cc + 1) % 3, r2 = (cc + 2) % 3, c1 = (r + 1) % 3, c2 = (r + 2) % 3;
                c.inverse[r][cc] = (e[r1][c1] * e[r2][c2] - e[r1][c2] * e[r2][c1]) / det;
            }
        if (c.type == 0) {
            // Barycentric coordinates of each corner u (in {0, 1}^3) from the vertices' corners.
            int corner_of[4][3];
            for (int i = 0; i < 4; ++i) {
                for (int a = 0; a < 3; ++a) corner_of[i][a] = (c.off[i][a] + 1) / 2;
                c.corner[i] = static_cast<int8_t>(corner_of[i][0] << 2 | corner_of[i][1] << 1 | corner_of[i][2]);
            }
            auto monomials = [](const int u[3], double out[4]) {
                out[0] = u[0] * u[1];
                out[1] = u[1] * u[2];
                out[2] = u[0] * u[2];
                out[3] = u[0] * u[1] * u[2];
            };
            double ec[3][3];
            for (int r = 0; r < 3; ++r)
                for (int a = 0; a < 3; ++a) ec[r][a] = double(corner_of[r + 1][a] - corner_of[0][a]);
            const double dc = ec[0][0] * (ec[1][1] * ec[2][2] - ec[1][2] * ec[2][1]) -
                              ec[0][1] * (ec[1][0] * ec[2][2] - ec[1][2] * ec[2][0]) +
                              ec[0][2] * (ec[1][0] * ec[2][1] - ec[1][1] * ec[2][0]);
            for (int q = 0, o = 0; q < 8; ++q)
                if (q != c.corner[0] && q != c.corner[1] && q != c.corner[2] && q != c.corner[3]) c.other[o++] = static_cast<int8_t>(q);
            for (int q = 0; q < 8; ++q) {
                const int u[3] = {q >> 2, (q >> 1) & 1, q & 1};
                // lambda_1..3 solve sum_r lambda_r ec[r] = u - corner_0 (Cramer), lambda_0 the rest.
                const double rhs[3] = {double(u[0] - corner_of[0][0]), double(u[1] - corner_of[0][1]),
                                       double(u[2] - corner_of[0][2])};
                double lambda[4];
                for (int r = 0; r < 3; ++r) {
                    double mm[3][3];
                    for (int rr = 0; rr < 3; ++rr)
                        for (int a = 0; a < 3; ++a) mm[rr][a] = rr == r ? rhs[a] : ec[rr][a];
                    lambda[r + 1] = (mm[0][0] * (mm[1][1] * mm[2][2] - mm[1][2] * mm[2][1]) -
                                     mm[0][1] * (mm[1][0] * mm[2][2] - mm[1][2] * mm[2][0]) +
                                     mm[0][2] * (mm[1][0] * mm[2][1] - mm[1][1] * mm[2][0])) /
                                    dc;
                }
                lambda[0] = 1.0 - lambda[1] - lambda[2] - lambda[3];
                double mq[4], acc[4] = {0, 0, 0, 0};
                monomials(u, mq);
                for (int i = 0; i < 4; ++i) {
                    double mv[4];
                    monomials(corner_of[i], mv);
                    for (int k = 0; k < 4; ++k) acc[k] += lambda[i] * mv[k];
                }
                for (int k = 0; k < 4; ++k) {
                    const double r = mq[k] - acc[k];
                    if (std::abs(r - std::round(r)) > 1e-9) fail(ErrorKind::Internal, "grid hierarchy: a residual off the integers");
                    c.residual[q][k] = double(std::lround(r));
                }
            }
        }
        for (int f = 0; f < 4; ++f) c.twin_class[f] = -1;
        c.child_class[0] = c.child_class[1] = -1;
        entry.second = n++;
    }
    if (n != 336) fail(ErrorKind::Internal, "grid hierarchy: ", n, " classes, expected 336");
    auto class_of = [&](const Identity& id) { return index.at(std::make_pair(id.key, id.code)); };
    auto set = [](auto& slot, auto value, bool& first) {
        if (first) slot = value;
        else if (slot != value) fail(ErrorKind::Internal, "grid hierarchy: a class with two answers");
    };

    // Children and twins, each the same wherever the class occurs.
    for (size_t l = 0; l < levels.size(); ++l) {
        std::unordered_map<int64_t, std::vector<std::pair<int32_t, int>>> faces;  // face -> (tet, face index)
        auto node = [](const int32_t* v) { return (int64_t(v[0]) * (S + 1) + v[1]) * (S + 1) + v[2]; };
        const std::vector<SimTet>& level = levels[l];
        for (size_t t = 0; t < level.size(); ++t)
            for (int f = 0; f < 4; ++f) {
                int64_t k[3], m = 0;
                for (int i = 0, j = 0; i < 4; ++i)
                    if (i != f) k[j++] = node(level[t].v[i]);
                std::sort(k, k + 3);
                m = (k[0] * 8192 + k[1]) * 8192 + k[2];
                faces[m].emplace_back(static_cast<int32_t>(t), f);
            }
        std::vector<uint8_t> seen(out.classes.size() * 4, 0), child_seen(out.classes.size(), 0);
        for (const auto& entry : faces) {
            if (entry.second.size() > 2) fail(ErrorKind::Internal, "grid hierarchy: a face of three tets");
            if (entry.second.size() < 2) continue;
            for (int side = 0; side < 2; ++side) {
                const auto& a = entry.second[side];
                const auto& b = entry.second[1 - side];
                const Identity ia = identify(level[a.first]), ib = identify(level[b.first]);
                HierarchyClass& c = out.classes[class_of(ia)];
                if (ia.m != ib.m) fail(ErrorKind::Internal, "grid hierarchy: twins of two scales");
                const int32_t h = int32_t(1) << ia.m;
                bool first = c.twin_class[a.second] < 0;
                for (int x = 0; x < 3; ++x) {
                    const int32_t d = ib.p[x] - ia.p[x];
                    if (d % h != 0 || std::abs(d / h) > 127) fail(ErrorKind::Internal, "grid hierarchy: a twin off the lattice");
                    set(c.twin_delta[a.second][x], static_cast<int8_t>(d / h), first);
                }
                set(c.twin_class[a.second], static_cast<int16_t>(class_of(ib)), first);
                set(c.twin_face[a.second], static_cast<int8_t>(b.second), first);
            }
        }
        if (l + 1 == levels.size()) continue;
        for (const SimTet& t : level) {
            const Identity id = identify(t);
            HierarchyClass& c = out.classes[class_of(id)];
            SimTet kids[2];
            sim_bisect(t, kids[0], kids[1]);
            for (int i = 0; i < 2; ++i) {
                const Identity k = identify(kids[i]);
                bool first = c.child_class[i] < 0;
                const int32_t half = (int32_t(1) << id.m) / 2;
                for (int x = 0; x < 3; ++x) {
                    const int32_t d = k.p[x] - id.p[x];
                    if (half == 0 || d % half != 0) fail(ErrorKind::Internal, "grid hierarchy: a child off the lattice");
                    set(c.child_delta[i][x], static_cast<int8_t>(d / half), first);
                }
                set(c.child_class[i], static_cast<int16_t>(class_of(k)), first);
                set(c.child_dm[i], static_cast<int8_t>(k.m - id.m), first);
            }
        }
    }
    for (const HierarchyClass& c : out.classes) {
        for (int f = 0; f < 4; ++f)
            if (f != 0 && f != c.tag && (c.twin_delta[f][0] | c.twin_delta[f][1] | c.twin_delta[f][2]) != 0)
                fail(ErrorKind::Internal, "grid hierarchy: a twin across the refinement edge in another diamond");
        if (c.child_class[0] < 0 || c.child_class[1] < 0) fail(ErrorKind::Internal, "grid hierarchy: a class without children");
        for (int f = 0; f < 4; ++f)
            if (c.twin_class[f] < 0) fail(ErrorKind::Internal, "grid hierarchy: a class without a twin");
    }
    return out;
}

}  // namespace

const HierarchyTables& hierarchy_tables() {
    static const HierarchyTables tables = build();
    return tables;
}

}  // namespace tetvol
