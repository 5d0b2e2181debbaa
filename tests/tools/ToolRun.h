// Running the command tools from tests: exit code, stdout, stderr, the folder's contents.
#pragma once

#include "TestUtil.h"

#include <gtest/gtest.h>

#include <sys/wait.h>

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <initializer_list>
#include <sstream>
#include <string>
#include <vector>

namespace sparse::test {

namespace fs = std::filesystem;

struct Result
{
    int rc = -1;
    std::string out, err;
    /// Number of non-empty lines on stderr.
    int errLines() const
    {
        std::istringstream s(err);
        int n = 0;
        for (std::string line; std::getline(s, line);) n += !line.empty();
        return n;
    }
};

inline std::string slurp(const std::string& path)
{
    std::ifstream in(path);
    return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

/// @brief Run @a exe with @a args in a shell. With SPARSE_PROBE_LOG=FILE set, each run's
/// arguments, exit code, stderr line count and peak memory (GNU time) are appended to FILE:
/// scripts/probe_hardening.sh reads them for its figures.
inline Result run(const test::TempDir& dir, const std::string& exe, const std::string& args)
{
    const std::string out = dir.file(".stdout"), err = dir.file(".stderr"), peak = dir.file(".peak");
    const char* probe = std::getenv("SPARSE_PROBE_LOG");
    const bool timed = probe && exe.find(' ') == std::string::npos;  // not for "bash -c ..." wrappers
    const std::string cmd = (timed ? "/usr/bin/time -f %M -o " + peak + " " : std::string()) + exe + " " + args + " >"
        + out + " 2>" + err + " </dev/null";
    const int status = std::system(cmd.c_str());
    Result r;
    r.rc = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    r.out = slurp(out);
    r.err = slurp(err);
    if (probe) {
        // GNU time writes "Command exited with non-zero status N" before the number.
        std::string kb = timed ? slurp(peak) : std::string("-");
        while (!kb.empty() && (kb.back() == '\n' || kb.back() == ' ')) kb.pop_back();
        kb = kb.substr(kb.find_last_of('\n') == std::string::npos ? 0 : kb.find_last_of('\n') + 1);
        std::ofstream(probe, std::ios::app) << "rc=" << r.rc << " lines=" << r.errLines() << " peak_kb="
                                            << kb << " | " << fs::path(exe).filename().string()
                                            << " " << args << " | " << r.err.substr(0, r.err.find('\n')) << "\n";
        fs::remove(peak);
    }
    fs::remove(out);
    fs::remove(err);
    return r;
}

/// Append @a line to SPARSE_PROBE_LOG, when it is set.
inline void probeNote(const std::string& line)
{
    if (const char* probe = std::getenv("SPARSE_PROBE_LOG")) std::ofstream(probe, std::ios::app) << line << "\n";
}

/// Repetitions of the interrupt and concurrency trials: SPARSE_PROBE_TRIALS, default @a fallback.
inline int probeTrials(int fallback)
{
    const char* t = std::getenv("SPARSE_PROBE_TRIALS");
    return t ? std::max(1, std::atoi(t)) : fallback;
}

inline Result convert(const test::TempDir& dir, const std::string& args) { return run(dir, SPARSE_CONVERT_EXE, args); }
inline Result info(const test::TempDir& dir, const std::string& args) { return run(dir, SPARSE_INFO_EXE, args); }
inline Result render(const test::TempDir& dir, const std::string& args) { return run(dir, SPARSE_RENDER_EXE, args); }

inline std::vector<std::string> listDir(const test::TempDir& dir)
{
    std::vector<std::string> names;
    for (const auto& e : fs::directory_iterator(dir.path())) names.push_back(e.path().filename().string());
    std::sort(names.begin(), names.end());
    return names;
}

inline void writeBytes(const std::string& path, size_t n)
{
    std::ofstream f(path, std::ios::binary);
    for (size_t i = 0; i < n; ++i) f.put(char(i % 7 == 0 ? 0 : 1 + i % 200));
}

/// Expect a failed run: exit code @a rc, one line on stderr containing every needle, and no
/// file added to the folder.
inline void expectFailure(const test::TempDir& dir, const std::string& args, int rc,
                   std::initializer_list<std::string> needles, const std::string& exe = SPARSE_CONVERT_EXE)
{
    const std::vector<std::string> before = listDir(dir);
    const Result r = run(dir, exe, args);
    EXPECT_EQ(r.rc, rc) << args << "\n" << r.err;
    EXPECT_EQ(r.errLines(), 1) << args << "\n" << r.err;
    for (const auto& n : needles) EXPECT_NE(r.err.find(n), std::string::npos) << "'" << n << "' not in: " << r.err;
    EXPECT_EQ(listDir(dir), before) << "a failed run left files behind: " << args;
}


} // namespace sparse::test
