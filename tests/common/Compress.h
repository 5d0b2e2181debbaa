// Compressed bytes for the readers' tests (link BZip2::BZip2).
#pragma once

#include <bzlib.h>

#include <string>

namespace sparse::test {

/// @a raw as one bzip2 stream (level 9).
inline std::string bzip2Bytes(const std::string& raw)
{
    std::string out(raw.size() + raw.size() / 100 + 700, '\0');
    unsigned n = unsigned(out.size());
    BZ2_bzBuffToBuffCompress(out.data(), &n, const_cast<char*>(raw.data()), unsigned(raw.size()), 9, 0, 0);
    out.resize(n);
    return out;
}

} // namespace sparse::test
