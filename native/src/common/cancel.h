// SPDX-License-Identifier: GPL-3.0-or-later
//
// Cooperative cancellation of long host work (mesh construction). The
// caller's poll returns true to stop; long loops call check() every few
// thousand items, and check() throws Error(Cancelled) naming the stage.
//
// The poll runs only on the thread that created the Canceller (the caller's:
// a Python binding polls signals there, under the GIL), at the first check()
// and then at most every interval, however often check() is called, so
// polling costs nothing measurable. Other threads (parallel_for workers) only read the flag, so
// once the poll has said stop every worker leaves its chunk at its next
// check().
#pragma once

#include <atomic>
#include <chrono>
#include <functional>
#include <thread>
#include <utility>

#include "errors.h"

namespace tetvol {

class Canceller {
public:
    using Clock = std::chrono::steady_clock;

    explicit Canceller(std::function<bool()> poll, Clock::duration interval = std::chrono::milliseconds(50))
        : m_poll(std::move(poll)), m_owner(std::this_thread::get_id()), m_interval(interval), m_last(Clock::now() - interval) {}

    // Items a loop may run between two checks: about a millisecond of the
    // cheapest per-item work in mesh construction.
    static constexpr int64_t kStride = 1 << 14;

    void check(const char* stage) {
        if (!m_poll) return;
        if (m_cancelled.load(std::memory_order_relaxed)) stop(stage);
        if (std::this_thread::get_id() != m_owner) return;
        const Clock::time_point now = Clock::now();
        if (now - m_last < m_interval) return;
        m_last = now;
        if (m_poll()) {
            m_cancelled.store(true, std::memory_order_relaxed);
            stop(stage);
        }
    }

    // check() every kStride items: for (i ...) { cancel.every(i, "stage"); ... }
    void every(int64_t i, const char* stage) {
        if ((i & (kStride - 1)) == 0) check(stage);
    }

    bool cancelled() const { return m_cancelled.load(std::memory_order_relaxed); }

private:
    [[noreturn]] static void stop(const char* stage) { fail(ErrorKind::Cancelled, "cancelled while ", stage); }

    std::function<bool()> m_poll;
    std::thread::id m_owner;
    Clock::duration m_interval;
    Clock::time_point m_last;  // touched only by the owner
    std::atomic<bool> m_cancelled{false};
};

}  // namespace tetvol
