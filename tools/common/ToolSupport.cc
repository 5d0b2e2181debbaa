#include "ToolSupport.h"

#include <sparse/Exceptions.h>
#include <sparse/Numbers.h>
#include <sparse/Progress.h>
#include <sparse/Resources.h>
#include <sparse/io/OutputFile.h>

#include <tbb/global_control.h>

#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>

namespace fs = std::filesystem;

namespace sparse::tool {

int runTool(const std::string& toolName, const std::function<int()>& body)
{
    io::removeOutputsOnSignals();
    try {
        return body();
    } catch (const std::bad_alloc&) {
        struct rlimit rl {};
        std::string limit;
        if (getrlimit(RLIMIT_AS, &rl) == 0 && rl.rlim_cur != RLIM_INFINITY) {
            limit = ", address space " + formatBytes(std::uint64_t(rl.rlim_cur));
        }
        std::cerr << toolName << ": error: out of memory: an allocation failed (memory budget "
                  << formatBytes(memoryBudget()) << limit << "; set it with --memory-limit, or use a smaller input)"
                  << std::endl;
        return kFailed;
    } catch (const UsageError& e) {
        std::cerr << toolName << ": " << e.what() << " (see " << toolName << " -h)" << std::endl;
        return kUsage;
    } catch (const std::exception& e) {
        std::cerr << toolName << ": error: " << e.what() << std::endl;
        return kFailed;
    }
}

void showProgressOnTerminal(bool enabled)
{
    if (!enabled || !::isatty(2)) {
        setProgressObserver({});
        return;
    }
    struct Shown
    {
        std::chrono::steady_clock::time_point start;
        bool drawn = false;
    };
    auto tasks = std::make_shared<std::map<std::string, Shown>>();
    setProgressObserver([tasks](const std::string& name, double fraction) {
        const auto now = std::chrono::steady_clock::now();
        if (fraction <= 0.0) {
            (*tasks)[name] = Shown{now, false};
            return;
        }
        const auto it = tasks->find(name);
        if (it == tasks->end()) return;
        Shown& t = it->second;
        if (!t.drawn && std::chrono::duration<double>(now - t.start).count() < 0.25) {
            if (fraction >= 1.0) tasks->erase(it);
            return;
        }
        t.drawn = true;
        const int percent = int(fraction * 100.0), filled = percent / 5;
        std::fprintf(stderr, "\r%-24.24s [%.*s%*s] %3d%%", name.c_str(), filled, "####################", 20 - filled, "", percent);
        if (fraction >= 1.0) {
            std::fprintf(stderr, "\n");
            tasks->erase(it);
        }
        std::fflush(stderr);
    });
}

std::shared_ptr<void> limitThreads(int threads)
{
    if (threads < 0) throw UsageError("--threads: expected a count >= 0, got " + std::to_string(threads));
    if (threads == 0) return nullptr;
    return std::make_shared<tbb::global_control>(tbb::global_control::max_allowed_parallelism,
                                                 size_t(threads));
}

bool samePath(const std::string& a, const std::string& b)
{
    std::error_code ec;
    if (fs::exists(a, ec) && fs::exists(b, ec)) return fs::equivalent(a, b, ec);
    return fs::weakly_canonical(fs::absolute(a), ec) == fs::weakly_canonical(fs::absolute(b), ec);
}

void writeText(const std::string& path, const std::string& text, bool overwrite)
{
    io::OutputFile out(path, overwrite);
    out.write(text.data(), text.size());
    out.commit();
}

void parseImageSize(const std::string& text, int& w, int& h)
{
    const auto x = text.find('x');
    size_t used1 = 0, used2 = 0;
    try {
        if (x == std::string::npos) throw std::invalid_argument("no x");
        w = std::stoi(text.substr(0, x), &used1);
        h = std::stoi(text.substr(x + 1), &used2);
    } catch (const std::exception&) {
        used1 = 0;
    }
    if (used1 == 0 || used1 != x || used2 != text.size() - x - 1 || w < 1 || h < 1 || w > 32768 || h > 32768) {
        throw UsageError("--size: expected WIDTHxHEIGHT, each 1 to 32768 (e.g. 512x512), got '" + text + "'");
    }
}

const CLI::Validator Finite(
    [](std::string& text) -> std::string {
        return parseNumber(text) ? std::string() : "expected a finite number, got '" + text + "'";
    },
    "FINITE");

void addMemoryLimitOption(CLI::App& app, std::string& text)
{
    app.add_option("--memory-limit", text,
                   "memory budget: SIZE (512M, 8G) or PERCENT of physical memory (default 75%); inputs, "
                   "images and models that need more are refused before they are allocated");
}

void applyMemoryLimit(const std::string& text)
{
    if (!text.empty()) {
        try {
            setMemoryBudget(parseMemorySize(text));
        } catch (const ValueError& e) {
            throw UsageError(std::string("--memory-limit: ") + e.what());
        }
    }
#if !defined(__SANITIZE_ADDRESS__) && !defined(__SANITIZE_THREAD__) && !defined(SPARSE_NO_ADDRESS_LIMIT)
    // The budget's checks come before each allocation sized by an input; the address-space
    // limit catches what they cannot see (OpenVDB and ITK reading a corrupt file), as an
    // allocation failure instead of the machine's memory. Headroom: code, stacks, arenas.
    const std::uint64_t limit = memoryBudget() + (std::uint64_t(2) << 30);
    struct rlimit rl {};
    if (getrlimit(RLIMIT_AS, &rl) == 0 && (rl.rlim_max == RLIM_INFINITY || rl.rlim_max > limit)) {
        if (rl.rlim_cur == RLIM_INFINITY || rl.rlim_cur > limit) {
            rl.rlim_cur = rlim_t(limit);
            setrlimit(RLIMIT_AS, &rl);
        }
    }
#endif
}

std::uint64_t peakMemoryBytes()
{
    struct rusage usage {};
    getrusage(RUSAGE_SELF, &usage);
    return std::uint64_t(usage.ru_maxrss) * 1024u;  // ru_maxrss is in KiB on Linux
}

double PhaseTimer::lap()
{
    const auto now = std::chrono::steady_clock::now();
    const double s = std::chrono::duration<double>(now - mStart).count();
    mStart = now;
    return s;
}

bool parseArgs(CLI::App& app, const std::vector<std::string>& args)
{
    std::vector<std::string> reversed(args.rbegin(), args.rend());  // CLI11 wants them reversed
    try {
        app.parse(reversed);
    } catch (const CLI::CallForHelp& e) {
        app.exit(e);
        return false;
    } catch (const CLI::CallForAllHelp& e) {
        app.exit(e);
        return false;
    } catch (const CLI::CallForVersion& e) {
        app.exit(e);
        return false;
    } catch (const CLI::ParseError& e) {
        throw UsageError(e.what());
    }
    return true;
}

} // namespace sparse::tool
