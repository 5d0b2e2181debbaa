// Bad inputs, full disks, interrupts and concurrent writers: each case of issue 12, on
// inputs these tests write themselves. Every refusal is one line on stderr, a non-zero
// exit and nothing left in the folder.
#include "ToolRun.h"

#include <sparse/Study.h>

#include <openvdb/io/File.h>
#include <openvdb/openvdb.h>

#include <zlib.h>

#include <fcntl.h>
#include <signal.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <thread>

using namespace sparse;
using namespace sparse::test;

namespace {

// --- generated scans -------------------------------------------------------------------

/// The fields of a NIfTI-1 header that the cases change.
struct Nifti
{
    int nx = 12, ny = 10, nz = 8;
    std::int16_t datatype = 16, bitpix = 32;  // float32
    float voxOffset = 352.0f;
    std::int16_t sformCode = 1;
    float srow[12] = {2, 0, 0, -10, 0, 2, 0, -12, 0, 0, 2, -8};
    /// Voxel values in file order (default: a ramp).
    std::vector<float> values;

    std::vector<unsigned char> bytes() const
    {
        std::vector<unsigned char> h(352, 0);
        auto put = [&](size_t off, const void* v, size_t n) { std::memcpy(h.data() + off, v, n); };
        const std::int32_t size = 348;
        put(0, &size, 4);
        const std::int16_t dim[8] = {3, std::int16_t(nx), std::int16_t(ny), std::int16_t(nz), 1, 1, 1, 1};
        put(40, dim, 16);
        put(70, &datatype, 2);
        put(72, &bitpix, 2);
        const float pixdim[8] = {1, 2, 2, 2, 1, 1, 1, 1};
        put(76, pixdim, 32);
        put(108, &voxOffset, 4);
        put(254, &sformCode, 2);
        put(280, srow, 48);
        put(344, "n+1", 4);
        std::vector<float> v = values;
        if (v.empty()) {
            v.resize(size_t(nx) * ny * nz);
            for (size_t i = 0; i < v.size(); ++i) v[i] = float(i % 97);
        }
        h.resize(size_t(voxOffset) > h.size() ? size_t(voxOffset) : h.size(), 0);
        const auto* p = reinterpret_cast<const unsigned char*>(v.data());
        h.insert(h.end(), p, p + v.size() * sizeof(float));
        return h;
    }
};

void writeFile(const std::string& path, const std::vector<unsigned char>& bytes, size_t keep = SIZE_MAX)
{
    std::ofstream f(path, std::ios::binary);
    f.write(reinterpret_cast<const char*>(bytes.data()), std::streamsize(std::min(keep, bytes.size())));
}

void writeText(const std::string& path, const std::string& text)
{
    std::ofstream(path, std::ios::binary) << text;
}

std::vector<unsigned char> gzipped(const std::vector<unsigned char>& bytes)
{
    uLongf size = compressBound(uLong(bytes.size())) + 64;
    std::vector<unsigned char> out(size);
    z_stream z{};
    deflateInit2(&z, 6, Z_DEFLATED, 15 + 16, 8, Z_DEFAULT_STRATEGY);  // gzip wrapper
    z.next_in = const_cast<unsigned char*>(bytes.data());
    z.avail_in = unsigned(bytes.size());
    z.next_out = out.data();
    z.avail_out = unsigned(out.size());
    deflate(&z, Z_FINISH);
    out.resize(z.total_out);
    deflateEnd(&z);
    return out;
}

/// sparse_convert's arguments: global options, then the input and its own options.
std::string convertArgs(const TempDir& dir, const std::string& input, const std::string& inputOptions = "",
                        const std::string& global = "")
{
    return global + " -o " + dir.file("out.vdb") + " -i " + dir.file(input) + " " + inputOptions;
}

/// A study of one modality, written by sparse_convert from a generated raw scan.
std::string smallStudy(const TempDir& dir, const std::string& name = "base.vdb", const std::string& modality = "A")
{
    std::vector<unsigned char> raw(16 * 16 * 16);
    for (size_t i = 0; i < raw.size(); ++i) raw[i] = (i % 16 > 4 && i % 16 < 12) ? 200 : 0;
    writeFile(dir.file(modality + ".raw"), raw);
    const Result r = convert(dir, "-q -o " + dir.file(name) + " -i " + dir.file(modality + ".raw")
        + " --raw-dims 16 16 16 --name " + modality);
    EXPECT_EQ(r.rc, 0) << r.err;
    fs::remove(dir.file(modality + ".raw"));
    return dir.file(name);
}

/// Save one FloatGrid as a study with OpenVDB's own writer (files sparse would not write).
void saveGrid(const std::string& path, openvdb::FloatGrid::Ptr grid)
{
    openvdb::initialize();
    grid->setName("G");
    openvdb::io::File file(path);
    file.write({grid});
    file.close();
}

std::string readAll(const std::string& path)
{
    std::ifstream in(path, std::ios::binary);
    return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

/// Files of @a dir whose names mark them as temporaries or locks.
std::vector<std::string> leftovers(const TempDir& dir)
{
    std::vector<std::string> out;
    for (const std::string& n : listDir(dir)) {
        if (n.find(".tmp") != std::string::npos || n.find(".lock") != std::string::npos) out.push_back(n);
    }
    return out;
}

} // namespace

// 1. A full disk: the write fails, the tool says so, and an existing study survives --force.
TEST(Hardening, FullDiskFailsAndKeepsTheExistingStudy)
{
    TempDir dir;
    const std::string study = dir.file("study.vdb");
    ASSERT_EQ(convert(dir, "-q --phantom -o " + study).rc, 0);
    const std::string before = readAll(study);
    // RLIMIT_FSIZE makes every write past 256 KiB fail (EFBIG), as a full disk does (ENOSPC).
    const std::string limited = "bash -c \"trap '' XFSZ; ulimit -f 256; exec " + std::string(SPARSE_CONVERT_EXE);
    const std::vector<std::string> names = listDir(dir);
    Result r = run(dir, limited, "--phantom --force -o " + study + "\"");
    EXPECT_EQ(r.rc, 1) << r.err;
    EXPECT_EQ(r.errLines(), 1) << r.err;
    EXPECT_NE(r.err.find("cannot write"), std::string::npos) << r.err;
    EXPECT_EQ(r.out.find("wrote"), std::string::npos) << r.out;
    EXPECT_EQ(readAll(study), before) << "the study was replaced by a failed write";
    EXPECT_EQ(listDir(dir), names);
    r = run(dir, limited, "--phantom -o " + dir.file("new.vdb") + "\"");
    EXPECT_EQ(r.rc, 1) << r.err;
    EXPECT_FALSE(fs::exists(dir.file("new.vdb")));
    EXPECT_EQ(listDir(dir), names);
}

// 2 and 7. Truncated, tiny, randomised and empty .vdb files: refused by every tool, fast.
TEST(Hardening, BrokenStudiesAreRefusedByEveryTool)
{
    TempDir dir;
    const std::string study = smallStudy(dir);
    const std::string bytes = readAll(study);
    std::vector<size_t> cuts = {0, 8, 30, 100, 300, bytes.size() / 2, bytes.size() - 1};
    std::mt19937 rng(12);
    for (size_t cut : cuts) {
        writeText(dir.file("cut.vdb"), bytes.substr(0, cut));
        for (const std::string& exe : {std::string(SPARSE_INFO_EXE), std::string(SPARSE_RENDER_EXE)}) {
            const std::string args = dir.file("cut.vdb") + (exe == SPARSE_RENDER_EXE ? " -o " + dir.file("x.png") : "");
            expectFailure(dir, args, 1, {"cut.vdb"}, exe);
        }
        expectFailure(dir, "--add-to " + dir.file("cut.vdb") + " -o " + dir.file("x.vdb") + " --phantom", 1, {"cut.vdb"});
    }
    // Random bytes over the header (after the magic number, and over it).
    for (size_t from : {size_t(0), size_t(8), size_t(20)}) {
        std::string noisy = bytes;
        for (size_t i = from; i < std::min<size_t>(noisy.size(), 120); ++i) noisy[i] = char(rng());
        writeText(dir.file("noisy.vdb"), noisy);
        expectFailure(dir, dir.file("noisy.vdb"), 1, {"noisy.vdb"}, SPARSE_INFO_EXE);
        expectFailure(dir, "--add-to " + dir.file("noisy.vdb") + " -o " + dir.file("x.vdb") + " --phantom", 1, {"noisy.vdb"});
    }
    // A VDB file without grids is not a study of 0 modalities.
    openvdb::initialize();
    {
        openvdb::io::File empty(dir.file("empty.vdb"));
        empty.write(openvdb::GridPtrVec());
        empty.close();
    }
    expectFailure(dir, dir.file("empty.vdb"), 1, {"no grids"}, SPARSE_INFO_EXE);
}

// 2. One active 8192^3 tile in a file of a few hundred bytes: refused against the budget.
TEST(Hardening, HugeActiveTilesAreCheckedAgainstTheMemoryBudget)
{
    TempDir dir;
    auto grid = openvdb::FloatGrid::create(0.0f);
    grid->fill(openvdb::CoordBBox(openvdb::Coord(0), openvdb::Coord(8191)), 1.0f, true);  // 8 root tiles
    ASSERT_EQ(grid->tree().leafCount(), 0u);
    saveGrid(dir.file("tile.vdb"), grid);
    ASSERT_LT(fs::file_size(dir.file("tile.vdb")), 2000u);
    const Result r = info(dir, dir.file("tile.vdb") + " --no-overlap");
    EXPECT_EQ(r.rc, 0) << r.err;  // describing it costs nothing
    expectFailure(dir, dir.file("tile.vdb") + " -o " + dir.file("t.png"), 1, {"memory budget", "active voxels"},
                  SPARSE_RENDER_EXE);
}

// 7. A grid holding NaN values is refused when it is read, not rendered black.
TEST(Hardening, NonFiniteGridValuesAreRefused)
{
    TempDir dir;
    auto grid = openvdb::FloatGrid::create(0.0f);
    grid->tree().setValue(openvdb::Coord(1, 2, 3), 1.0f);
    grid->tree().setValue(openvdb::Coord(4, 5, 6), std::numeric_limits<float>::quiet_NaN());
    saveGrid(dir.file("nan.vdb"), grid);
    expectFailure(dir, dir.file("nan.vdb") + " -o " + dir.file("n.png"), 1, {"NaN or infinite", "4,5,6"}, SPARSE_RENDER_EXE);
    expectFailure(dir, dir.file("nan.vdb"), 1, {"NaN or infinite"}, SPARSE_INFO_EXE);
}

// 3 and 4. NIfTI files cut short, with data missing, corrupt, NaN voxels, dims of 0 and
// non-finite transforms.
TEST(Hardening, BrokenNiftiFilesAreRefused)
{
    TempDir dir;
    const Nifti good;
    const std::vector<unsigned char> bytes = good.bytes();
    writeFile(dir.file("good.nii"), bytes);
    ASSERT_EQ(convert(dir, convertArgs(dir, "good.nii", "", "-q")).rc, 0) << "the uncut file converts";
    fs::remove(dir.file("out.vdb"));

    for (size_t keep : {size_t(1000), size_t(352), bytes.size() / 2, bytes.size() - 1}) {
        writeFile(dir.file("cut.nii"), bytes, keep);
        expectFailure(dir, convertArgs(dir, "cut.nii"), 1, {"cut.nii", "truncated"});
        writeFile(dir.file("cut.nii.gz"), gzipped(std::vector<unsigned char>(bytes.begin(), bytes.begin() + long(keep))));
        expectFailure(dir, convertArgs(dir, "cut.nii.gz"), 1, {"cut.nii.gz", "truncated"});
    }
    writeFile(dir.file("h.nii"), bytes, 300);
    expectFailure(dir, convertArgs(dir, "h.nii"), 1, {"header needs 348 bytes"});

    std::vector<unsigned char> gz = gzipped(bytes);
    writeFile(dir.file("gzcut.nii.gz"), gz, gz.size() / 2);
    expectFailure(dir, convertArgs(dir, "gzcut.nii.gz"), 1, {"gzcut.nii.gz"});
    for (size_t i = gz.size() / 3; i < gz.size() / 3 + 40; ++i) gz[i] ^= 0x5a;
    writeFile(dir.file("corrupt.nii.gz"), gz);
    expectFailure(dir, convertArgs(dir, "corrupt.nii.gz"), 1, {"corrupt.nii.gz"});

    Nifti past = good;
    past.voxOffset = 1e9f;
    std::vector<unsigned char> pastBytes = good.bytes();
    std::memcpy(pastBytes.data() + 108, &past.voxOffset, 4);
    writeFile(dir.file("past.nii"), pastBytes);
    expectFailure(dir, convertArgs(dir, "past.nii"), 1, {"past the end"});

    std::vector<unsigned char> zeroDim = bytes;
    const std::int16_t zero = 0;
    std::memcpy(zeroDim.data() + 40 + 2 * 2, &zero, 2);
    writeFile(dir.file("dim0.nii"), zeroDim);
    expectFailure(dir, convertArgs(dir, "dim0.nii"), 1, {"dim[2] is 0"});

    for (float bad : {std::numeric_limits<float>::quiet_NaN(), std::numeric_limits<float>::infinity()}) {
        Nifti n = good;
        n.values.assign(size_t(n.nx) * n.ny * n.nz, 1.0f);
        n.values[17] = bad;
        writeFile(dir.file("nan.nii"), n.bytes());
        // NaN is no data unless --nan error; infinity is refused either way.
        if (std::isnan(bad)) expectFailure(dir, convertArgs(dir, "nan.nii", "--nan error"), 1, {"1 voxels are NaN"});
        else expectFailure(dir, convertArgs(dir, "nan.nii"), 1, {"1 voxel values are infinite"});
        Nifti s = good;
        s.srow[5] = bad;
        writeFile(dir.file("sform.nii"), s.bytes());
        expectFailure(dir, convertArgs(dir, "sform.nii"), 1, {"sform", "non-finite"});  // was SIGABRT in ITK
    }

    // A header of a few hundred bytes claiming 5 GB: refused before anything is allocated.
    Nifti huge = good;
    huge.nx = huge.ny = 1100;
    huge.nz = 1100;
    huge.values = {0.0f};  // the header is what matters
    std::vector<unsigned char> hugeBytes = huge.bytes();
    hugeBytes.resize(352);
    writeFile(dir.file("huge.nii.gz"), gzipped(hugeBytes));
    expectFailure(dir, convertArgs(dir, "huge.nii.gz", "", "--memory-limit 1G"), 1, {"memory budget", "1100x1100x1100"});
    expectFailure(dir, convertArgs(dir, "huge.nii.gz"), 1, {"truncated"});
}

// 3. MetaImage and NRRD with their data missing.
TEST(Hardening, BrokenMetaImageAndNrrdFilesAreRefused)
{
    TempDir dir;
    const std::string header = "ObjectType = Image\nNDims = 3\nDimSize = 16 16 16\nElementType = MET_USHORT\n"
                               "ElementSpacing = 1 1 1\n";
    std::vector<unsigned char> data(16 * 16 * 16 * 2, 7);
    writeFile(dir.file("scan.raw"), data);
    writeText(dir.file("good.mhd"), header + "ElementDataFile = scan.raw\n");
    ASSERT_EQ(convert(dir, convertArgs(dir, "good.mhd", "", "-q")).rc, 0);
    fs::remove(dir.file("out.vdb"));

    writeFile(dir.file("quarter.raw"), data, data.size() / 4);
    writeText(dir.file("quarter.mhd"), header + "ElementDataFile = quarter.raw\n");
    expectFailure(dir, convertArgs(dir, "quarter.mhd"), 1, {"quarter.mhd", "truncated"});
    std::string local = header + "ElementDataFile = LOCAL\n";
    local.append(data.size() / 4, 'x');
    writeText(dir.file("local.mha"), local);
    expectFailure(dir, convertArgs(dir, "local.mha"), 1, {"truncated"});
    writeText(dir.file("list.mhd"), header + "ElementDataFile = LIST\n");
    expectFailure(dir, convertArgs(dir, "list.mhd"), 1, {"LIST names no files"});
    writeText(dir.file("nodata.mhd"), header);
    expectFailure(dir, convertArgs(dir, "nodata.mhd"), 1, {"without ElementDataFile"});
    writeText(dir.file("zero.mhd"), "NDims = 3\nDimSize = 16 0 16\nElementType = MET_USHORT\nElementDataFile = scan.raw\n");
    expectFailure(dir, convertArgs(dir, "zero.mhd"), 1, {"DimSize"});

    const std::string nrrd = "NRRD0004\ntype: ushort\ndimension: 3\nsizes: 16 16 16\nencoding: raw\nendian: little\n\n";
    std::string attached = nrrd;
    attached.append(data.size() / 2, 'x');
    writeText(dir.file("half.nrrd"), attached);
    expectFailure(dir, convertArgs(dir, "half.nrrd"), 1, {"half.nrrd", "truncated"});
    writeText(dir.file("gz.nrrd"), "NRRD0004\ntype: ushort\ndimension: 3\nsizes: 16 16 16\nencoding: gzip\n\n"
        + std::string(reinterpret_cast<const char*>(gzipped(std::vector<unsigned char>(100, 1)).data()),
                      gzipped(std::vector<unsigned char>(100, 1)).size()));
    expectFailure(dir, convertArgs(dir, "gz.nrrd"), 1, {"gz.nrrd", "truncated"});

    // Data longer than the header's sizes, with no byte skip to say where the voxels start,
    // would be read from the wrong byte: refused with both byte counts (8192 needed).
    std::vector<unsigned char> longer(data.begin(), data.end());
    longer.insert(longer.begin(), 352, 0);
    writeFile(dir.file("long.raw"), longer);
    const std::string detached = "NRRD0004\ntype: ushort\ndimension: 3\nsizes: 16 16 16\nendian: little\n";
    writeText(dir.file("long.nhdr"), detached + "encoding: raw\ndata file: long.raw\n\n");
    expectFailure(dir, convertArgs(dir, "long.nhdr"), 1, {"long.nhdr", "8192", "8544", "352 more", "byte skip"});
    writeText(dir.file("skip.nhdr"), detached + "encoding: raw\nbyte skip: 352\ndata file: long.raw\n\n");
    ASSERT_EQ(convert(dir, convertArgs(dir, "skip.nhdr", "", "-q")).rc, 0);
    fs::remove(dir.file("out.vdb"));
    const std::vector<unsigned char> longGz = gzipped(longer);
    writeFile(dir.file("long.raw.gz"), longGz);
    writeText(dir.file("longgz.nhdr"), detached + "encoding: gzip\ndata file: long.raw.gz\n\n");
    expectFailure(dir, convertArgs(dir, "longgz.nhdr"), 1, {"longgz.nhdr", "8192", "8544"});
}

// 5. Command-line values that cannot bound the work.
TEST(Hardening, UnboundedRenderSettingsAreRefused)
{
    TempDir dir;
    const std::string study = smallStudy(dir);
    const std::string base = study + " -o " + dir.file("r.png") + " ";
    expectFailure(dir, base + "--size 1x1 --step 1e-9", 2, {"--step", "0.001 to 16"}, SPARSE_RENDER_EXE);
    expectFailure(dir, base + "--step 0", 2, {"--step"}, SPARSE_RENDER_EXE);
    expectFailure(dir, base + "--step nan", 2, {"--step"}, SPARSE_RENDER_EXE);
    expectFailure(dir, base + "--azimuth nan", 2, {"--azimuth", "finite"}, SPARSE_RENDER_EXE);
    expectFailure(dir, base + "--elevation inf", 2, {"--elevation", "finite"}, SPARSE_RENDER_EXE);
    expectFailure(dir, base + "--size 32768x32768 --memory-limit 8G", 1, {"32768x32768", "memory budget"}, SPARSE_RENDER_EXE);
    expectFailure(dir, base + "--memory-limit lots", 2, {"--memory-limit"}, SPARSE_RENDER_EXE);
    writeText(dir.file("step.json"), R"({"renderer": {"step": 1e-9}})");
    expectFailure(dir, base + "-s " + dir.file("step.json"), 1, {"renderer.step"}, SPARSE_RENDER_EXE);
}

// 6. Raw dims whose product overflows, and negative offsets.
TEST(Hardening, RawSizesThatOverflowAreRefused)
{
    TempDir dir;
    writeFile(dir.file("four.raw"), std::vector<unsigned char>(4, 1));
    expectFailure(dir, convertArgs(dir, "four.raw", "--raw-dims 769546 494770 48448661"), 1, {"four.raw", "truncated"});
    expectFailure(dir, convertArgs(dir, "four.raw", "--raw-dims 65536 65536 65536 --raw-type f64"), 1, {"truncated"});
    expectFailure(dir, convertArgs(dir, "four.raw", "--raw-dims 1 1 4 --raw-offset -1"), 2, {"--raw-offset"});
    expectFailure(dir, convertArgs(dir, "four.raw", "--raw-dims 1 1 4 --raw-origin 1e300 0 0"), 1, {"origin", "1e+300"});
    expectFailure(dir, convertArgs(dir, "four.raw", "--raw-dims 1 1 4 --raw-spacing nan 1 1"), 2, {"--raw-spacing"});
}

// 8. SIGINT, SIGTERM and SIGKILL during a conversion leave no temporaries and no partial
// output. Each signal arrives while the work runs: after the tool claimed its output (its
// lock appeared), at a random fraction of the time an uninterrupted run then takes. The tool
// must die of the signal, else the trial tested nothing: a run that finished first is tried
// again, sooner.
TEST(Hardening, InterruptsLeaveNothingBehind)
{
    TempDir dir;
    std::mt19937 rng(8);
    const std::string out = dir.file("k.vdb"), lock = dir.file(".k.vdb.lock");
    using Clock = std::chrono::steady_clock;
    // Start the conversion and wait until it holds its output: the time it did, or a time
    // point of the epoch if it exited first (its status in @a status).
    auto start = [&](pid_t& pid, int& status) {
        pid = ::fork();
        if (pid == 0) {
            ::execl(SPARSE_CONVERT_EXE, SPARSE_CONVERT_EXE, "-q", "--force", "--phantom", "--phantom-scale", "0.6",
                    "-o", out.c_str(), static_cast<char*>(nullptr));
            ::_exit(127);
        }
        const Clock::time_point give = Clock::now() + std::chrono::seconds(120);
        while (!fs::exists(lock)) {
            if (::waitpid(pid, &status, WNOHANG) == pid || Clock::now() > give) return Clock::time_point();
            std::this_thread::sleep_for(std::chrono::microseconds(200));
        }
        return Clock::now();
    };
    // An uninterrupted run: how long it works once it holds its output.
    pid_t pid = 0;
    int status = 0;
    ASSERT_FALSE(fs::exists(lock));
    const Clock::time_point claimed = start(pid, status);
    ASSERT_NE(claimed, Clock::time_point()) << "sparse_convert exited before it claimed " << out;
    ASSERT_EQ(::waitpid(pid, &status, 0), pid);
    const double work = std::chrono::duration<double>(Clock::now() - claimed).count();
    ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << "status " << status;
    fs::remove(out);
    for (int sig : {SIGINT, SIGTERM, SIGKILL}) {
        for (int trial = 0; trial < probeTrials(3); ++trial) {
            double at = work * std::uniform_real_distribution<double>(0.02, 0.9)(rng);
            bool interrupted = false;
            for (int attempt = 0; attempt < 4 && !interrupted; ++attempt, at *= 0.5) {
                ASSERT_FALSE(fs::exists(lock)) << "a lock left before signal " << sig << " trial " << trial;
                const Clock::time_point t = start(pid, status);
                ASSERT_NE(t, Clock::time_point()) << "sparse_convert exited before it claimed " << out;
                std::this_thread::sleep_until(t + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(at)));
                ::kill(pid, sig);
                ASSERT_EQ(::waitpid(pid, &status, 0), pid);
                interrupted = WIFSIGNALED(status) && WTERMSIG(status) == sig;
                if (!interrupted) {
                    // It finished before the signal came: whole, and tried again sooner.
                    ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << "signal " << sig << ": status " << status;
                    fs::remove(out);
                }
            }
            EXPECT_TRUE(interrupted) << "signal " << sig << " trial " << trial << " never arrived during the work ("
                                     << work << " s uninterrupted)";
            if (sig == SIGKILL) {
                // What a SIGKILL leaves (an empty lock at most) goes with the next write here.
                ASSERT_EQ(convert(dir, "-q --phantom -o " + dir.file("next.vdb") + " --force").rc, 0);
            }
            const std::vector<std::string> left = leftovers(dir);
            EXPECT_EQ(left, std::vector<std::string>()) << "signal " << sig << " trial " << trial;
            bool whole = true;
            if (fs::exists(out)) {
                try {
                    Study::load(out);
                } catch (const std::exception&) {
                    whole = false;
                }
                EXPECT_TRUE(whole) << "a signal left a partial output";
                fs::remove(out);
            }
            probeNote("kill signal=" + std::to_string(sig) + " interrupted=" + std::to_string(interrupted)
                      + " leftovers=" + std::to_string(left.size()) + " truncated=" + std::to_string(!whole));
        }
    }
}

// 9. Two writers of one output: the second fails at once; nothing is lost.
TEST(Hardening, ConcurrentWritersDoNotLoseUpdates)
{
    TempDir dir;
    const std::string base = smallStudy(dir);
    std::vector<unsigned char> raw(16 * 16 * 16, 0);
    for (size_t i = 0; i < raw.size(); i += 3) raw[i] = 90;
    writeFile(dir.file("m.raw"), raw);
    for (int round = 0; round < 2 * probeTrials(1); ++round) {
        const char* force = round % 2 ? "--force" : "";
        // Four writers at once, each adding its own modality Mk (and the phantom, to take a while).
        std::vector<pid_t> pids;
        for (int k = 0; k < 4; ++k) {
            const std::string name = "M" + std::to_string(k);
            const std::string cmd = std::string(SPARSE_CONVERT_EXE) + " -q " + force + " --add-to " + base + " -o "
                + dir.file("shared.vdb") + " --phantom --phantom-scale 0.8 -i " + dir.file("m.raw")
                + " --raw-dims 16 16 16 --name " + name + " >/dev/null 2>" + dir.file(name + ".err");
            const pid_t pid = ::fork();
            if (pid == 0) {
                ::execl("/bin/sh", "sh", "-c", cmd.c_str(), static_cast<char*>(nullptr));
                ::_exit(127);
            }
            pids.push_back(pid);
        }
        std::vector<std::string> succeeded;
        for (size_t k = 0; k < pids.size(); ++k) {
            int status = 0;
            ::waitpid(pids[k], &status, 0);
            const std::string name = "M" + std::to_string(k);
            const std::string err = readAll(dir.file(name + ".err"));
            fs::remove(dir.file(name + ".err"));
            if (WIFEXITED(status) && WEXITSTATUS(status) == 0) {
                succeeded.push_back(name);
                continue;
            }
            EXPECT_TRUE(err.find("another process is writing") != std::string::npos
                        || err.find("output exists") != std::string::npos
                        || err.find("appeared while") != std::string::npos) << err;
        }
        ASSERT_GE(succeeded.size(), 1u);
        if (!*force) {
            EXPECT_EQ(succeeded.size(), 1u) << "without --force exactly one writer may succeed";
        }
        // The output is whole and holds the update of a writer that said it succeeded. With
        // --force, writers that succeeded did not overlap (the lock): the last one's is kept.
        const Study s = Study::load(dir.file("shared.vdb"));
        EXPECT_EQ(s.size(), 6u);  // A, the phantom's four, one Mk
        std::string kept;
        for (const std::string& n : s.names()) if (n.size() == 2 && n[0] == 'M') kept = n;
        const bool lost = std::find(succeeded.begin(), succeeded.end(), kept) == succeeded.end();
        EXPECT_FALSE(lost) << "the output holds " << kept << ", no writer of which succeeded";
        probeNote(std::string("concurrent force=") + (*force ? "1" : "0") + " writers=4 succeeded="
                  + std::to_string(succeeded.size()) + " kept=" + kept + " lost=" + std::to_string(lost));
        EXPECT_EQ(leftovers(dir), std::vector<std::string>());
        fs::remove(dir.file("shared.vdb"));
    }
}

// 9b. A writer holds its output's lock while it works: every other writer of that output
// fails at once, with --force too, and leaves the output and the held lock as they were.
TEST(Hardening, AHeldLockKeepsOtherWritersOutEvenWithForce)
{
    TempDir dir;
    const std::string shared = smallStudy(dir, "shared.vdb");
    const std::string before = readAll(shared);
    // This process takes the locks as a writer does (sparse_convert's own protocol).
    std::vector<int> held;
    for (const char* name : {".shared.vdb.lock", ".fresh.vdb.lock"}) {
        const int fd = ::open(dir.file(name).c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0666);
        ASSERT_GE(fd, 0) << name;
        ASSERT_EQ(::flock(fd, LOCK_EX | LOCK_NB), 0) << name;
        held.push_back(fd);
    }
    expectFailure(dir, "--phantom --phantom-scale 3 --force -o " + shared, 1,
                  {"shared.vdb", "another process is writing", ".shared.vdb.lock"});
    expectFailure(dir, "--phantom --phantom-scale 3 -o " + dir.file("fresh.vdb"), 1,
                  {"fresh.vdb", "another process is writing", ".fresh.vdb.lock"});
    EXPECT_EQ(readAll(shared), before);
    EXPECT_TRUE(fs::exists(dir.file(".shared.vdb.lock"))) << "a held lock was removed as stale";
    EXPECT_FALSE(fs::exists(dir.file("fresh.vdb")));
    for (int fd : held) ::close(fd);
    // Released and left behind (as a SIGKILL leaves them): the next writer goes through and
    // removes both.
    ASSERT_EQ(convert(dir, "-q --phantom --phantom-scale 3 --force -o " + shared).rc, 0);
    EXPECT_EQ(Study::load(shared).size(), 4u);
    EXPECT_EQ(leftovers(dir), std::vector<std::string>());
}

// 9c. Without --force, an output that appears while the writer works (after it claimed
// the output, before it writes it) is kept: the writer fails and says so.
TEST(Hardening, AnOutputThatAppearsMeanwhileIsKept)
{
    TempDir dir;
    const std::string out = dir.file("late.vdb"), lock = dir.file(".late.vdb.lock"), err = dir.file("late.err");
    const std::string cmd = std::string(SPARSE_CONVERT_EXE) + " -q --phantom --phantom-scale 1 -o " + out + " 2>" + err;
    const std::string theirs = "written by another program";
    using Clock = std::chrono::steady_clock;
    // Run the writer; @a appear (if >= 0) seconds after it claimed the output, the output
    // appears. (status, whether it appeared: false if the writer had written it first).
    auto writer = [&](double appear, int& status) {
        const pid_t pid = ::fork();
        if (pid == 0) {
            ::execl("/bin/sh", "sh", "-c", cmd.c_str(), static_cast<char*>(nullptr));
            ::_exit(127);
        }
        bool appeared = false;
        while (!fs::exists(lock)) {
            if (::waitpid(pid, &status, WNOHANG) == pid) return false;
            std::this_thread::sleep_for(std::chrono::microseconds(200));
        }
        const Clock::time_point claimed = Clock::now();
        if (appear >= 0.0) {
            std::this_thread::sleep_until(claimed + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(appear)));
            const int fd = ::open(out.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
            appeared = fd >= 0;
            if (appeared) {
                EXPECT_EQ(::write(fd, theirs.data(), theirs.size()), ssize_t(theirs.size()));
                ::close(fd);
            }
        }
        EXPECT_EQ(::waitpid(pid, &status, 0), pid);
        return appeared;
    };
    int status = 0;
    const Clock::time_point t0 = Clock::now();
    writer(-1.0, status);
    const double work = std::chrono::duration<double>(Clock::now() - t0).count();
    ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << readAll(err);
    fs::remove(out);
    // Halfway through the work; if the writer finished first, sooner; if it was still
    // claiming the output (then it says "output exists"), later.
    bool tested = false;
    double at = 0.5 * work;
    for (int attempt = 0; attempt < 4 && !tested; ++attempt) {
        const bool appeared = writer(at, status);
        const std::string e = readAll(err);
        if (!appeared) {  // written first: whole
            EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << e;
            fs::remove(out);
            at *= 0.5;
            continue;
        }
        const std::string kept = readAll(out);
        EXPECT_TRUE(kept == theirs) << "the output that appeared was replaced (" << kept.size() << " bytes)";
        EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 1) << "status " << status << ": " << e;
        tested = e.find("appeared while") != std::string::npos;
        if (!tested) {
            EXPECT_NE(e.find("output exists"), std::string::npos) << e;
            at = 0.5 * (at + work);
        } else {
            EXPECT_NE(e.find("late.vdb"), std::string::npos) << e;
            EXPECT_NE(e.find("nothing was written"), std::string::npos) << e;
        }
        fs::remove(out);
    }
    EXPECT_TRUE(tested) << "the output never appeared while the writer worked (" << work << " s)";
    fs::remove(err);
    EXPECT_EQ(leftovers(dir), std::vector<std::string>());
}

// 10. Outputs never go over numbered images, the benchmark's study, or devices.
TEST(Hardening, OutputsNeverReplaceWhatTheyMustNot)
{
    TempDir dir;
    const std::string study = smallStudy(dir);
    writeText(dir.file("r-1.png"), "keep me");
    expectFailure(dir, study + " --fuse A --weights 1 --weights 1 -o " + dir.file("r.png"), 1, {"r-1.png", "exists"},
                  SPARSE_RENDER_EXE);
    EXPECT_EQ(readAll(dir.file("r-1.png")), "keep me");
    const std::string before = readAll(study);
    expectFailure(dir, "table1 " + study + " --inputs A --modes pf --size 8x8 --repeats 1 --json " + study, 2, {"--json"},
                  SPARSE_BENCH_EXE);
    EXPECT_EQ(readAll(study), before);
    expectFailure(dir, "--phantom -o /dev/null --force", 1, {"not a regular file"});
    struct stat st {};
    ASSERT_EQ(::stat("/dev/null", &st), 0);
    EXPECT_TRUE(S_ISCHR(st.st_mode)) << "/dev/null was replaced";
    ASSERT_EQ(::mkfifo(dir.file("fifo.png").c_str(), 0644), 0);
    expectFailure(dir, study + " -o " + dir.file("fifo.png") + " --force", 1, {"not a regular file"}, SPARSE_RENDER_EXE);
    fs::create_symlink(study, dir.file("link.vdb"));
    expectFailure(dir, "--phantom --force -o " + dir.file("link.vdb"), 1, {"symbolic link"});
}

// 11. Messages: one line, naming the problem; JSON duplicates refused.
TEST(Hardening, MessagesAreOneClearLine)
{
    TempDir dir;
    const std::string study = smallStudy(dir);
    writeText(dir.file("dup.json"), R"({"image": {"width": 64, "width": 128}})");
    expectFailure(dir, study + " -s " + dir.file("dup.json") + " -o " + dir.file("d.png"), 1, {"duplicate key", "width"},
                  SPARSE_RENDER_EXE);
    writeText(dir.file("labels.json"),
              R"({"transfer_function": {"labels": [{"id": 3, "colour": [1, 0, 0]}, {"id": 3, "colour": [0, 1, 0]}]}})");
    expectFailure(dir, study + " -s " + dir.file("labels.json") + " -o " + dir.file("d.png"), 1,
                  {"label id 3 is given twice"}, SPARSE_RENDER_EXE);
#if !defined(__SANITIZE_ADDRESS__) && !defined(__SANITIZE_THREAD__)  // their shadow memory needs the address space
    // A failed allocation is a sentence, not "std::bad_alloc".
    const Result r = run(dir, "bash -c \"ulimit -v 1200000; exec " + std::string(SPARSE_CONVERT_EXE),
                         "-q --phantom --phantom-scale 0.3 -o " + dir.file("big.vdb") + "\"");
    EXPECT_EQ(r.rc, 1) << r.err;
    EXPECT_EQ(r.errLines(), 1) << r.err;
    EXPECT_NE(r.err.find("out of memory: an allocation failed"), std::string::npos) << r.err;
    EXPECT_FALSE(fs::exists(dir.file("big.vdb")));
#endif
}
