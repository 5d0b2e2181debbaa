/// @file Progress.h
/// @brief Progress of long setups (reading and converting scans, gradients, bricks, models)
/// for a process-wide observer, such as a tool's progress bar on a terminal.
#pragma once

#include <algorithm>
#include <atomic>
#include <cstdint>
#include <functional>
#include <string>

namespace sparse {

/// Called with a task's name and its fraction done: 0 when it starts, 1 when it ends, and in
/// between at most once per percent. Calls are serialised; keep it short.
using ProgressObserver = std::function<void(const std::string& task, double fraction)>;

/// Install @a observer for the whole process (empty: none, the default).
void setProgressObserver(ProgressObserver observer);

/// @brief One long task of @a total steps, reported to the observer while it lives.
/// advance() may be called from several threads at once.
class ProgressTask
{
public:
    ProgressTask(std::string name, std::uint64_t total);
    ~ProgressTask();
    ProgressTask(const ProgressTask&) = delete;
    ProgressTask& operator=(const ProgressTask&) = delete;

    /// @a steps more of the total are done.
    void advance(std::uint64_t steps = 1)
    {
        if (!mActive) return;
        const std::uint64_t done = mDone.fetch_add(steps, std::memory_order_relaxed) + steps;
        const int percent = mTotal ? int(100 * std::min(done, mTotal) / mTotal) : 100;
        if (percent > mPercent.load(std::memory_order_relaxed)) report(percent);
    }

private:
    void report(int percent);
    std::string mName;
    std::uint64_t mTotal;
    bool mActive;
    std::atomic<std::uint64_t> mDone{0};
    std::atomic<int> mPercent{0};
};

} // namespace sparse
