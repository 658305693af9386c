// SPDX-License-Identifier: GPL-3.0-or-later
//
// Host-side parallel loop over an index range with plain std::threads. The
// threads live only for the duration of one call, so nothing is left running
// when a call returns or throws (the host process may be an artist's Blender
// session). The first exception thrown by a worker is rethrown on the caller.
#pragma once

#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <exception>
#include <memory>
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

// Sorts data[0, n) by `less` in parallel: blocks sorted by std::sort, then
// rounds of pairwise merges, each merge cut between the threads at the
// output positions' co-ranks. Where no two elements are equivalent the
// result is std::sort's whatever the threads (equivalent ones may come in
// another order). Merging goes through a second buffer of n elements.
template <typename T, typename Less>
void parallel_sort(T* data, int64_t n, int threads, Less less) {
    threads = resolve_thread_count(threads);
    constexpr int64_t kSmallest = 1 << 15;  // elements a block is worth
    int64_t blocks = 1;  // a power of two, about two per thread so that the block sorts balance
    if (threads > 1)
        while (blocks < 2 * threads && n / (2 * blocks) >= kSmallest) blocks *= 2;
    if (blocks == 1) {
        std::sort(data, data + n, less);
        return;
    }
    const int64_t width = (n + blocks - 1) / blocks;
    parallel_for(blocks, threads, 1, [&](int64_t b0, int64_t b1) {
        for (int64_t b = b0; b < b1; ++b)
            std::sort(data + std::min(n, b * width), data + std::min(n, (b + 1) * width), less);
    });
    std::unique_ptr<T[]> buffer(new T[static_cast<size_t>(n)]);
    T* from = data;
    T* to = buffer.get();
    // How many of the first k outputs of merging a[0, na) and b[0, nb) come
    // from a (ties: a's first, as std::merge takes them).
    auto co_rank = [&](const T* a, int64_t na, const T* b, int64_t nb, int64_t k) {
        int64_t lo = std::max<int64_t>(0, k - nb), hi = std::min(k, na);
        while (lo < hi) {
            const int64_t i = lo + (hi - lo) / 2, j = k - i;
            if (j > 0 && i < na && !less(b[j - 1], a[i]))
                lo = i + 1;
            else
                hi = i;
        }
        return lo;
    };
    const int64_t piece = std::max<int64_t>(kSmallest, (n + 4 * threads - 1) / (4 * threads));
    for (int64_t run = width; run < n; run *= 2) {
        // Pieces of about `piece` outputs; a merge's pieces share its two runs.
        struct Piece {
            int64_t start, k0, k1;  // the pair's first element; its outputs [k0, k1)
        };
        std::vector<Piece> pieces;
        for (int64_t start = 0; start < n; start += 2 * run)
            for (int64_t k = 0, len = std::min(n, start + 2 * run) - start; k < len; k += piece)
                pieces.push_back(Piece{start, k, std::min(len, k + piece)});
        parallel_for(static_cast<int64_t>(pieces.size()), threads, 1, [&](int64_t p0, int64_t p1) {
            for (int64_t p = p0; p < p1; ++p) {
                const Piece& c = pieces[p];
                const T* a = from + c.start;
                const int64_t na = std::min(run, n - c.start);
                const T* b = a + na;
                const int64_t nb = std::min(run, n - c.start - na);
                const int64_t i0 = co_rank(a, na, b, nb, c.k0), i1 = co_rank(a, na, b, nb, c.k1);
                std::merge(a + i0, a + i1, b + (c.k0 - i0), b + (c.k1 - i1), to + c.start + c.k0, less);
            }
        });
        std::swap(from, to);
    }
    if (from != data)
        parallel_for(n, threads, 1 << 16, [&](int64_t i0, int64_t i1) { std::copy(from + i0, from + i1, data + i0); });
}

// parallel_for whose caller watches: body(thread, begin, end) runs on `threads` workers (thread in
// [0, threads), for per-thread scratch) while the calling thread only waits, calling poll(fraction of
// the items done) about every 20 ms and once at the end; poll returning true stops the handing out of
// chunks (those under way finish). Returns whether every chunk ran. A worker's exception, or poll's,
// stops the rest and is rethrown here once every worker has stopped.
template <typename Body, typename Poll>
bool parallel_for_polled(int64_t n, int threads, int64_t grain, Body&& body, Poll&& poll) {
    threads = resolve_thread_count(threads);
    grain = std::max<int64_t>(grain, 1);
    const int64_t chunks = n > 0 ? (n + grain - 1) / grain : 0;
    threads = static_cast<int>(std::max<int64_t>(1, std::min<int64_t>(threads, chunks)));
    std::atomic<int64_t> next{0};
    std::atomic<bool> stop{false};
    std::mutex mutex;
    std::condition_variable wake;
    int64_t done = 0;
    int running = 0;
    std::exception_ptr failure;
    auto worker = [&](int index) {
        try {
            for (;;) {
                if (stop.load(std::memory_order_relaxed)) break;
                const int64_t c = next.fetch_add(1, std::memory_order_relaxed);
                if (c >= chunks) break;
                const int64_t begin = c * grain;
                body(index, begin, std::min(n, begin + grain));
                std::lock_guard<std::mutex> lock(mutex);
                ++done;
            }
        } catch (...) {
            std::lock_guard<std::mutex> lock(mutex);
            if (!failure) failure = std::current_exception();
            stop = true;
        }
        std::lock_guard<std::mutex> lock(mutex);
        --running;
        wake.notify_all();
    };
    std::vector<std::thread> pool;
    pool.reserve(static_cast<size_t>(threads));
    for (int i = 0; i < threads; ++i) {
        {
            std::lock_guard<std::mutex> lock(mutex);
            ++running;
        }
        try {
            pool.emplace_back(worker, i);
        } catch (...) {
            std::lock_guard<std::mutex> lock(mutex);
            --running;  // this one could not start; those running share the work
            break;
        }
    }
    if (pool.empty()) {  // not even one thread: the caller works, and polls once at the end
        running = 1;
        worker(0);
    }
    std::exception_ptr poll_failure;
    for (;;) {
        bool all_stopped;
        double fraction;
        {
            std::unique_lock<std::mutex> lock(mutex);
            wake.wait_for(lock, std::chrono::milliseconds(20), [&] { return running == 0; });
            all_stopped = running == 0;
            fraction = chunks > 0 ? static_cast<double>(done) / static_cast<double>(chunks) : 1.0;
        }
        if (!poll_failure) {
            try {
                if (poll(fraction)) stop = true;
            } catch (...) {
                poll_failure = std::current_exception();
                stop = true;
            }
        }
        if (all_stopped) break;
    }
    for (auto& thread : pool) thread.join();
    if (failure) std::rethrow_exception(failure);
    if (poll_failure) std::rethrow_exception(poll_failure);
    return done == chunks;
}

}  // namespace tetvol
