// SPDX-License-Identifier: GPL-3.0-or-later
//
// Host-side parallel loop over an index range with plain std::threads. The
// threads live only for the duration of one call, so nothing is left running
// when a call returns or throws (the host process may be an artist's Blender
// session). The first exception thrown by a worker is rethrown on the caller.
#pragma once

#include <algorithm>
#include <atomic>
#include <cstdint>
#include <exception>
#include <mutex>
#include <thread>
#include <vector>

#include "errors.h"

namespace tetvol {

// Thread requests. Every entry point that takes a thread count (mesh
// construction, render geometry, gradients, the psi table, frames) reads it
// through resolve_thread_count:
//   0                        one thread per hardware thread;
//   1 .. kMaxThreadRequest   that many, but never more than the hardware
//                            threads: more would only contend for the cores
//                            (and each costs a stack and a kernel thread);
//   anything else            a mistake: InvalidArgument.
constexpr int kMaxThreadRequest = 1 << 16;

inline int hardware_thread_count() {
    const unsigned hw = std::thread::hardware_concurrency();
    return hw == 0 ? 1 : static_cast<int>(std::min<unsigned>(hw, kMaxThreadRequest));
}

inline int resolve_thread_count(int requested) {
    if (requested < 0 || requested > kMaxThreadRequest)
        fail(ErrorKind::InvalidArgument, "threads = ", requested, ": expected 0 (one per hardware thread) to ",
             kMaxThreadRequest);
    const int hw = hardware_thread_count();
    return requested == 0 ? hw : std::min(requested, hw);
}

// Calls body(begin, end) on disjoint chunks covering [0, n). Chunks are handed
// out dynamically so uneven work balances; grain is the smallest chunk size.
template <typename Body>
void parallel_for(int64_t n, int threads, int64_t grain, Body&& body) {
    threads = resolve_thread_count(threads);  // checks the request even when there is nothing to do
    if (n <= 0) return;
    grain = std::max<int64_t>(grain, 1);
    const int64_t chunks = (n + grain - 1) / grain;
    if (threads <= 1 || chunks <= 1) {
        body(int64_t(0), n);
        return;
    }
    threads = static_cast<int>(std::min<int64_t>(threads, chunks));
    std::atomic<int64_t> next{0};
    std::exception_ptr failure;
    std::mutex failure_mutex;
    auto worker = [&]() {
        for (;;) {
            const int64_t c = next.fetch_add(1, std::memory_order_relaxed);
            if (c >= chunks) return;
            const int64_t begin = c * grain;
            const int64_t end = std::min(n, begin + grain);
            try {
                body(begin, end);
            } catch (...) {
                std::lock_guard<std::mutex> lock(failure_mutex);
                if (!failure) failure = std::current_exception();
                next.store(chunks, std::memory_order_relaxed);
                return;
            }
        }
    };
    std::vector<std::thread> pool;
    pool.reserve(threads - 1);
    try {
        for (int t = 1; t < threads; ++t) pool.emplace_back(worker);
    } catch (...) {
        // Could not start a thread: the ones already running finish the work.
    }
    worker();
    for (auto& thread : pool) thread.join();
    if (failure) std::rethrow_exception(failure);
}

// Folds [0, n) to one value in parallel: chunk(begin, end) gives the value
// of each chunk of `grain` items, and join(a, b) folds those in chunk order,
// so the result is the serial pass's wherever join is associative (std::min
// and std::max are, keeping the first of equal values such as -0 and 0).
template <typename T, typename Chunk, typename Join>
T parallel_reduce(int64_t n, int threads, int64_t grain, T init, Chunk&& chunk, Join&& join) {
    grain = std::max<int64_t>(grain, 1);
    const int64_t chunks = n > 0 ? (n + grain - 1) / grain : 0;
    std::vector<T> values(static_cast<size_t>(chunks), init);
    parallel_for(chunks, threads, 1, [&](int64_t c0, int64_t c1) {
        for (int64_t c = c0; c < c1; ++c) values[c] = chunk(c * grain, std::min(n, (c + 1) * grain));
    });
    T result = init;
    for (const T& value : values) result = join(result, value);
    return result;
}

}  // namespace tetvol
