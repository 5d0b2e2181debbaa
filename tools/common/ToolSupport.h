// Shared scaffolding of the sparse command tools: exit codes, error lines, threads, paths.
#pragma once

#include <CLI/CLI.hpp>

#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

namespace sparse::tool {

/// Exit codes shared by every tool.
enum ExitCode : int { kOk = 0, kFailed = 1, kUsage = 2 };

/// Bad usage: reported on one line, exit code 2.
class UsageError : public std::runtime_error
{
public:
    using std::runtime_error::runtime_error;
};

/// @brief Run a tool's body, turning exceptions into one line on stderr ("tool: message")
/// and the exit code: 2 for usage errors (including CLI11's), 1 for sparse and other errors
/// (an allocation failure included). Unfinished outputs are removed on SIGINT/SIGTERM/SIGHUP.
int runTool(const std::string& toolName, const std::function<int()>& body);

/// Show the library's long setups (conversion, gradients, bricks, models) as progress bars on
/// stderr when it is a terminal and @a enabled (not --quiet); a task shows once it has run
/// for a quarter of a second.
void showProgressOnTerminal(bool enabled);

/// Limit TBB to @a threads worker threads for the lifetime of the returned handle
/// (0 = all cores). @throw UsageError for a negative count.
std::shared_ptr<void> limitThreads(int threads);

/// True if both paths name the same file (existing or not, after normalisation).
bool samePath(const std::string& a, const std::string& b);

/// Write @a text to @a path through an io::OutputFile (atomic, checked, never over
/// anything but a regular file, and over an existing one only with @a overwrite).
/// @throw sparse::IoError when it cannot be written.
void writeText(const std::string& path, const std::string& text, bool overwrite);

/// @brief Parse "WIDTHxHEIGHT" (each 1 to 32768). @throw UsageError naming --size.
void parseImageSize(const std::string& text, int& width, int& height);

/// CLI11 check: a finite number (no nan, inf).
extern const CLI::Validator Finite;

/// The --memory-limit option of every tool, into @a text.
void addMemoryLimitOption(CLI::App& app, std::string& text);
/// Set the memory budget from --memory-limit (default when empty) and limit the address
/// space a little above it. @throw UsageError for a bad size.
void applyMemoryLimit(const std::string& text);

/// Peak resident memory of this process in bytes.
std::uint64_t peakMemoryBytes();

/// Wall-clock phase timer for -v reports.
class PhaseTimer
{
public:
    PhaseTimer() : mStart(std::chrono::steady_clock::now()) {}
    /// Seconds since construction or the last lap, and restart.
    double lap();

private:
    std::chrono::steady_clock::time_point mStart;
};

/// Parse @a args (program name excluded) with @a app; CLI11 errors become UsageError,
/// except --help and --version, which print and return false.
bool parseArgs(CLI::App& app, const std::vector<std::string>& args);

} // namespace sparse::tool
