#include <sparse/Exceptions.h>
#include <sparse/io/VdbFile.h>

#include <openvdb/io/Archive.h>

#include <ext/stdio_filebuf.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <ostream>

namespace sparse::io {

namespace {

/// Reads the little-endian fields of a .vdb file, each bounded by the file's size.
class BoundedReader
{
public:
    BoundedReader(std::istream& in, std::uint64_t size, const std::string& where)
        : mIn(in), mSize(size), mWhere(where) {}

    [[noreturn]] void fail(const std::string& what) const
    {
        throw FormatError(mWhere + ": not a whole VDB file: " + what + " at byte " + std::to_string(mPos)
            + " (the file has " + std::to_string(mSize) + " bytes; truncated or corrupt)");
    }

    void bytes(void* out, std::uint64_t n, const char* what)
    {
        if (n > mSize - mPos) fail(std::string(what) + " runs past the end of the file");
        mIn.read(static_cast<char*>(out), std::streamsize(n));
        if (!mIn) fail(std::string("cannot read ") + what);
        mPos += n;
    }
    template<typename T>
    T value(const char* what)
    {
        T v;
        bytes(&v, sizeof v, what);
        return v;
    }
    std::string string(const char* what)
    {
        const std::uint32_t n = value<std::uint32_t>(what);
        if (n > mSize - mPos) fail(std::string(what) + " of " + std::to_string(n) + " bytes runs past the end of the file");
        std::string s(n, '\0');
        bytes(s.data(), n, what);
        return s;
    }
    void skip(std::uint64_t n, const char* what)
    {
        if (n > mSize - mPos) fail(std::string(what) + " of " + std::to_string(n) + " bytes runs past the end of the file");
        seek(mPos + n);
    }
    void seek(std::uint64_t pos)
    {
        mIn.seekg(std::streamoff(pos));
        if (!mIn) fail("cannot seek");
        mPos = pos;
    }
    std::uint64_t pos() const { return mPos; }
    std::uint64_t size() const { return mSize; }

private:
    std::istream& mIn;
    std::uint64_t mSize, mPos = 0;
    const std::string& mWhere;
};

/// Gives Archive's stream writer to sparse (io::File writes only by name and drops errors).
class StreamArchive : public openvdb::io::Archive
{
public:
    void writeTo(std::ostream& os, const openvdb::GridCPtrVec& grids, const openvdb::MetaMap& meta) const
    {
        Archive::write(os, grids, /*seekable=*/true, meta);
    }
};

} // namespace

void checkVdbStructure(std::istream& in, std::uint64_t size, const std::string& where)
{
    static_assert(sizeof(std::int64_t) == 8, "VDB offsets are 64-bit");
    BoundedReader r(in, size, where);
    if (r.value<std::int64_t>("the file header") != std::int64_t(0x56444220)) {
        throw FormatError(where + ": not a VDB file: the first 8 bytes are not the VDB magic number");
    }
    const std::uint32_t version = r.value<std::uint32_t>("the format version");
    if (version < 220 || version > 1000) {
        throw FormatError(where + ": unsupported VDB format version " + std::to_string(version)
            + ": expected 220 (OpenVDB 3) or later");
    }
    r.value<std::uint32_t>("the library major version");
    r.value<std::uint32_t>("the library minor version");
    const char offsets = r.value<char>("the grid-offsets flag");
    if (version < 222) r.value<char>("the compression flags");
    char uuid[36];
    r.bytes(uuid, sizeof uuid, "the file UUID");
    if (offsets != 1) {
        throw FormatError(where + ": the VDB file was written as a stream, without grid offsets: expected a file "
            "written by openvdb::io::File (read it with vdb_print and save it again)");
    }
    const std::int32_t metaCount = r.value<std::int32_t>("the file metadata count");
    if (metaCount < 0 || std::uint64_t(metaCount) > r.size() - r.pos()) r.fail("a file metadata count of " + std::to_string(metaCount));
    for (std::int32_t i = 0; i < metaCount; ++i) {
        r.string("a file metadata name");
        r.string("a file metadata type");
        r.skip(r.value<std::uint32_t>("a file metadata size"), "a file metadata value");
    }
    const std::int32_t grids = r.value<std::int32_t>("the grid count");
    // A grid descriptor takes at least 3 string lengths and 3 offsets.
    if (grids < 1) {
        throw FormatError(where + ": the VDB file holds no grids (" + std::to_string(grids)
            + "): expected at least one modality");
    }
    if (std::uint64_t(grids) > (r.size() - r.pos()) / 36) r.fail("a grid count of " + std::to_string(grids));
    for (std::int32_t g = 0; g < grids; ++g) {
        const std::string name = r.string("a grid name");
        r.string("a grid type");
        if (version >= 221) r.string("a grid's instance parent");
        const std::uint64_t here = r.pos() + 24;
        const std::int64_t gridPos = r.value<std::int64_t>("a grid offset");
        const std::int64_t blockPos = r.value<std::int64_t>("a grid's block offset");
        const std::int64_t endPos = r.value<std::int64_t>("a grid's end offset");
        if (gridPos < std::int64_t(here) || blockPos < gridPos || endPos < blockPos
            || std::uint64_t(endPos) > r.size()) {
            throw FormatError(where + ": not a whole VDB file: grid '" + name + "' claims bytes "
                + std::to_string(gridPos) + " to " + std::to_string(endPos) + ", the file has "
                + std::to_string(r.size()) + " bytes (truncated or corrupt)");
        }
        r.seek(std::uint64_t(endPos));
    }
}

void writeVdb(OutputFile& out, const openvdb::GridCPtrVec& grids, const openvdb::MetaMap& metadata)
{
    const int fd = ::dup(out.fd());
    if (fd < 0) throw IoError(out.path() + ": cannot write: " + std::strerror(errno));
    __gnu_cxx::stdio_filebuf<char> buf(fd, std::ios::out | std::ios::binary, 1 << 16);  // closes fd
    std::ostream os(&buf);
    try {
        StreamArchive().writeTo(os, grids, metadata);
    } catch (const std::exception& e) {
        throw IoError(out.path() + ": cannot write the study: " + e.what());
    }
    os.flush();
    if (!os || buf.close() == nullptr) {
        throw IoError(out.path() + ": cannot write the study (the disk may be full): " + std::strerror(errno ? errno : EIO));
    }
}

} // namespace sparse::io
