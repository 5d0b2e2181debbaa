#include "ToolSupport.h"

#include <sparse/Exceptions.h>

#include <tbb/global_control.h>

#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>

namespace fs = std::filesystem;

namespace sparse::tool {

int runTool(const std::string& toolName, const std::function<int()>& body)
{
    try {
        return body();
    } catch (const UsageError& e) {
        std::cerr << toolName << ": " << e.what() << " (see " << toolName << " -h)" << std::endl;
        return kUsage;
    } catch (const std::exception& e) {
        std::cerr << toolName << ": error: " << e.what() << std::endl;
        return kFailed;
    }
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

void writeTextAtomically(const std::string& path, const std::string& text)
{
    namespace fs = std::filesystem;
    const fs::path target(path);
    const fs::path tmp = target.string() + ".tmp" + std::to_string(::getpid());
    {
        std::ofstream out(tmp, std::ios::binary);
        out << text;
        if (!out.flush()) {
            std::error_code ec;
            fs::remove(tmp, ec);
            throw IoError(path + ": cannot write");
        }
    }
    std::error_code ec;
    fs::rename(tmp, target, ec);
    if (ec) {
        fs::remove(tmp, ec);
        throw IoError(path + ": cannot move the written file into place: " + ec.message());
    }
}

std::string formatBytes(std::uint64_t bytes)
{
    const char* units[] = {"B", "KiB", "MiB", "GiB", "TiB"};
    double v = double(bytes);
    int u = 0;
    while (v >= 1024.0 && u < 4) {
        v /= 1024.0;
        ++u;
    }
    char buf[32];
    std::snprintf(buf, sizeof buf, u == 0 ? "%.0f %s" : "%.1f %s", v, units[u]);
    return buf;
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
