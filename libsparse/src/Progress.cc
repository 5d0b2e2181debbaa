#include <sparse/Progress.h>

#include <mutex>

namespace sparse {

namespace {

std::mutex& observerMutex()
{
    static std::mutex m;
    return m;
}

ProgressObserver& observer()
{
    static ProgressObserver o;
    return o;
}

} // namespace

void setProgressObserver(ProgressObserver o)
{
    std::lock_guard<std::mutex> lock(observerMutex());
    observer() = std::move(o);
}

ProgressTask::ProgressTask(std::string name, std::uint64_t total) : mName(std::move(name)), mTotal(total)
{
    std::lock_guard<std::mutex> lock(observerMutex());
    mActive = bool(observer());
    if (mActive) observer()(mName, 0.0);
}

ProgressTask::~ProgressTask()
{
    if (!mActive) return;
    std::lock_guard<std::mutex> lock(observerMutex());
    if (observer()) observer()(mName, 1.0);
}

void ProgressTask::report(int percent)
{
    std::lock_guard<std::mutex> lock(observerMutex());
    if (percent <= mPercent.load() || percent >= 100) return;  // 100 % is the destructor's
    mPercent.store(percent);
    if (observer()) observer()(mName, percent / 100.0);
}

} // namespace sparse
