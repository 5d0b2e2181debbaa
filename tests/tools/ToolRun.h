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

inline Result run(const test::TempDir& dir, const std::string& exe, const std::string& args)
{
    const std::string out = dir.file(".stdout"), err = dir.file(".stderr");
    const std::string cmd = exe + " " + args + " >" + out + " 2>" + err + " </dev/null";
    const int status = std::system(cmd.c_str());
    Result r;
    r.rc = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    r.out = slurp(out);
    r.err = slurp(err);
    fs::remove(out);
    fs::remove(err);
    return r;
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
