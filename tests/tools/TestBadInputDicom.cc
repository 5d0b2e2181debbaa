// Issue 34: bad input, round 3 (this file's part of it): DICOM folders through the tools.
// A damaged slice is one line naming it and exit 1, never an abort or a series read without
// it; the series is chosen by its SeriesInstanceUID; a good series converts in silence.
#include "DicomWriter.h"
#include "ToolRun.h"

#include <nlohmann/json.hpp>

using namespace sparse;
using namespace sparse::test;

namespace {

/// A folder DIR/NAME holding a series of @a n slices.
std::string seriesFolder(const TempDir& dir, const std::string& name, int n = 5)
{
    const std::string d = dir.file(name);
    fs::create_directories(d);
    writeDicomSeries(d, dicomSeries(n));
    return d;
}

/// The byte after the first occurrence of @a needle in @a path.
size_t after(const std::string& path, const std::string& needle)
{
    const std::string bytes = slurp(path);
    const size_t at = bytes.find(needle);
    EXPECT_NE(at, std::string::npos) << needle;
    return at + needle.size();
}

} // namespace

TEST(BadInputDicom, ASliceCutInsideItsSequenceIsRefusedNotAnAbort)
{
    // GDCM asserted ("Should not happen") and aborted on an item cut after its tag.
    TempDir dir;
    const std::string d = seriesFolder(dir, "cut");
    const std::string slice = d + "/" + dicomSliceName(3);
    const size_t item = after(slice, std::string("\x08\x00\x40\x11SQ\0\0\xff\xff\xff\xff\xfe\xff\x00\xe0", 16));
    DicomSlice s = dicomSeries(5)[2];
    s.write(slice, item);
    expectFailure(dir, "-o " + dir.file("out.vdb") + " -i " + d, 1, {slice, "truncated DICOM file"});
    expectFailure(dir, "--list-frames " + d, 1, {slice, "truncated DICOM file"}, SPARSE_INFO_EXE);
    // Cut to 1000 bytes, as the slice was: a larger slice, its pixels cut.
    s.rows = s.columns = 32;
    s.write(slice, 1000);
    expectFailure(dir, "-o " + dir.file("out.vdb") + " -i " + d, 1, {slice, "truncated DICOM file: element (7FE0,0010)"});
}

TEST(BadInputDicom, ADamagedOrMissingSliceIsNamedNotDropped)
{
    TempDir dir;
    const std::string out = "-o " + dir.file("out.vdb") + " -i ";
    {  // random bytes where a slice was
        const std::string d = seriesFolder(dir, "random");
        writeBytes(d + "/" + dicomSliceName(5), 900);
        expectFailure(dir, out + d, 1, {d + "/" + dicomSliceName(5), "not a DICOM file", "among 4 DICOM images"});
    }
    {  // a missing slice: the gap is named by its neighbours
        const std::string d = seriesFolder(dir, "missing");
        fs::remove(d + "/" + dicomSliceName(3));
        expectFailure(dir, out + d, 1, {dicomSliceName(2) + " and " + d + "/" + dicomSliceName(4), "a slice is missing"});
    }
    {  // a slice that cannot be read
        const std::string d = seriesFolder(dir, "link");
        fs::remove(d + "/" + dicomSliceName(3));
        fs::create_symlink(d + "/nowhere", d + "/" + dicomSliceName(3));
        expectFailure(dir, out + d, 1, {d + "/" + dicomSliceName(3), "a link to a missing file"});
    }
    {  // a copy of a slice under another name: 6 slices at half the spacing before
        const std::string d = seriesFolder(dir, "copy");
        fs::copy_file(d + "/" + dicomSliceName(2), d + "/copy_of_2.dcm");
        expectFailure(dir, out + d, 1, {d + "/" + dicomSliceName(2), "a copy of " + d + "/copy_of_2.dcm"});
    }
    {  // a second slice at one position, a tilted slice, a pixel spacing of 0
        std::vector<DicomSlice> s = dicomSeries(5);
        s[3].position = s[1].position;
        const std::string d = dir.file("same");
        fs::create_directories(d);
        writeDicomSeries(d, s);
        expectFailure(dir, out + d, 1, {d + "/" + dicomSliceName(4), "at the same position as " + d + "/" + dicomSliceName(2)});
        s = dicomSeries(5);
        s[1].orientation = "0.9962\\0.0872\\0\\-0.0872\\0.9962\\0";
        writeDicomSeries(d, s);
        expectFailure(dir, out + d, 1, {d + "/" + dicomSliceName(2), "a tilted slice"});
        s = dicomSeries(5);
        s[0].pixelSpacing = "0\\0.5";
        writeDicomSeries(d, s);
        expectFailure(dir, out + d, 1, {d + "/" + dicomSliceName(1), "PixelSpacing (0028,0030) is '0\\0.5'"});
    }
}

TEST(BadInputDicom, ASeriesIsChosenByItsSeriesInstanceUid)
{
    TempDir dir;
    const std::string d = seriesFolder(dir, "two", 3);
    std::vector<DicomSlice> b = dicomSeries(2);
    for (auto& s : b) {
        s.seriesUid = "1.2.826.0.1.3680043.2.1125.7.2";
        s.instanceNumber += 10;
    }
    writeDicomSeries(d, b);
    const std::string uid = "1.2.826.0.1.3680043.2.1125.7.1";
    expectFailure(dir, "-o " + dir.file("out.vdb") + " -i " + d, 1,
                  {"holds 2 DICOM series", uid + " (3 files; ITK's id " + uid + ".1269)", "--dicom-series"});
    expectFailure(dir, "-o " + dir.file("out.vdb") + " -i " + d + " --dicom-series 9.9", 1,
                  {"no DICOM series '9.9'", uid + " (3 files; ITK's id " + uid + ".1269)"});
    // The UID (0020,000E), and ITK's id, both read the series.
    for (const std::string& id : {uid, uid + ".1269"}) {
        const Result r = convert(dir, "-o " + dir.file("out.vdb") + " --force -i " + d + " --dicom-series " + id);
        EXPECT_EQ(r.rc, 0) << id << ": " << r.err;
        const Result listed = info(dir, dir.file("out.vdb") + " --json");
        const nlohmann::json j = nlohmann::json::parse(listed.out, nullptr, false);
        ASSERT_FALSE(j.is_discarded()) << listed.out;
        EXPECT_EQ(j["modalities"][0]["index_dims"], nlohmann::json::array({9, 6, 3})) << listed.out;
    }
}

TEST(BadInputDicom, ListFramesOfAFolderSaysWhatItHolds)
{
    TempDir dir;
    fs::create_directories(dir.file("empty"));
    expectFailure(dir, "--list-frames " + dir.file("empty"), 1, {"no DICOM series found", "it is empty"}, SPARSE_INFO_EXE);
    fs::create_directories(dir.file("text"));
    std::ofstream(dir.file("text/readme.txt")) << "hello\n";
    expectFailure(dir, "--list-frames " + dir.file("text"), 1, {"none of its 1 file is DICOM (readme.txt)"}, SPARSE_INFO_EXE);
    const std::string d = seriesFolder(dir, "good", 4);
    std::vector<DicomSlice> other = dicomSeries(4);
    for (auto& s : other) s.seriesUid = "1.2.826.0.1.3680043.2.1125.7.9";
    const Result one = info(dir, "--list-frames " + d);
    EXPECT_EQ(one.rc, 0) << one.err;
    EXPECT_EQ(one.out, d + ": 9x6x4 (DICOM series, 4 files), 1 volume\n");
    EXPECT_EQ(one.err, "");
    const std::string two = dir.file("two");
    fs::create_directories(two);
    writeDicomSeries(two, dicomSeries(4));
    for (auto& s : other) s.instanceNumber += 10;
    writeDicomSeries(two, other);
    expectFailure(dir, "--list-frames " + two, 1, {"holds 2 DICOM series", "1.2.826.0.1.3680043.2.1125.7.9 (4 files"},
                  SPARSE_INFO_EXE);
}

TEST(BadInputDicom, AGoodSeriesConvertsWithoutAWordOnStderr)
{
    TempDir dir;
    const std::string d = seriesFolder(dir, "good", 4);
    std::ofstream(d + "/notes.txt") << "set aside: not named like the slices\n";
    const Result r = convert(dir, "-o " + dir.file("out.vdb") + " -i " + d + " --kind CT");
    EXPECT_EQ(r.rc, 0) << r.err;
    EXPECT_EQ(r.err, "");
}
