// Command-line cases: sparse_convert and sparse_info run as a user would run them.
#include "NiftiWriter.h"
#include "ToolRun.h"

#include <sparse/Scene.h>
#include <sparse/Study.h>

#include <nlohmann/json.hpp>

#include <OpenImageIO/imageio.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <sstream>

using namespace sparse;
using namespace sparse::test;
namespace fs = std::filesystem;
using nlohmann::json;


TEST(SparseConvert, BadInputGivesOneClearErrorAndNoOutput)
{
    test::TempDir dir;
    const std::string d = dir.path().string() + "/";
    writeBytes(d + "vol.raw", 8 * 8 * 8 * 2);
    const std::string out = " -o " + d + "out.vdb";

    expectFailure(dir, out + " -i " + d + "missing.nii.gz", 1, {"missing.nii.gz", "no such file"});
    expectFailure(dir, out + " -i " + d + "vol.raw --raw-dims 8 8 9 --raw-type u16", 1,
                  {"vol.raw", "truncated", "1152 bytes", "1024"});
    expectFailure(dir, out + " -i " + d + "vol.raw --raw-dims 8 8 4 --raw-type u16", 1,
                  {"vol.raw", "do not match the file size"});
    expectFailure(dir, out + " -i " + d + "vol.raw --raw-dims 8 8 8 --raw-type f16", 1,
                  {"unsupported voxel type 'f16'", "u8"});
    {
        std::ofstream f(d + "corrupt.nii.gz", std::ios::binary);
        const unsigned char gz[] = {0x1f, 0x8b, 0x08, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x03, 0x01, 0x02};
        f.write(reinterpret_cast<const char*>(gz), sizeof gz);
    }
    expectFailure(dir, out + " -i " + d + "corrupt.nii.gz", 1, {"corrupt.nii.gz"});
    fs::create_directories(d + "emptydicom");
    expectFailure(dir, out + " -i " + d + "emptydicom", 1, {"emptydicom", "no DICOM series"});
    std::ofstream(d + "singular.txt") << "1 0 0 0\n0 1 0 0\n0 0 0 0\n0 0 0 1\n";
    expectFailure(dir, out + " -i " + d + "vol.raw --raw-dims 8 8 8 --raw-type u16 --registration " + d + "singular.txt",
                  1, {"singular.txt", "singular matrix"});
    expectFailure(dir, " -o " + d + "vol.raw -i " + d + "vol.raw --raw-dims 8 8 8 --raw-type u16", 2,
                  {"is also an input", "vol.raw"});
    expectFailure(dir, out + " --bogus", 2, {"--bogus"});
    expectFailure(dir, out + " -i " + d + "vol.raw --raw-dims 8 8", 2, {"vol.raw", "--raw-dims"});
    expectFailure(dir, out, 2, {"nothing to convert"});
    expectFailure(dir, out + " -i " + d + "vol.raw --raw-type u16", 2, {"--raw-type needs --raw-dims"});
    expectFailure(dir, out + " -i " + d + "vol.raw --raw-dims 8 8 8 --raw-type u16 --kind xray", 1,
                  {"unknown modality kind 'xray'"});
    // The input itself was never touched.
    EXPECT_EQ(fs::file_size(d + "vol.raw"), 8u * 8 * 8 * 2);
}

TEST(SparseConvert, ExistingOutputNeedsForce)
{
    test::TempDir dir;
    const std::string d = dir.path().string() + "/";
    writeBytes(d + "a.raw", 16 * 16 * 16);
    const std::string args = " -q -o " + d + "s.vdb -i " + d + "a.raw --raw-dims 16 16 16 --name A";
    ASSERT_EQ(convert(dir, args).rc, 0);
    const auto size = fs::file_size(d + "s.vdb");
    expectFailure(dir, args, 1, {"s.vdb", "output exists", "--force"});
    EXPECT_EQ(fs::file_size(d + "s.vdb"), size);
    const Result forced = convert(dir, " --force" + args + " --half");
    EXPECT_EQ(forced.rc, 0) << forced.err;
    EXPECT_EQ(Study::load(d + "s.vdb").size(), 1u);
    // No temporary files left beside the output.
    EXPECT_EQ(listDir(dir), (std::vector<std::string>{"a.raw", "s.vdb"}));
}

TEST(SparseConvert, AddReplaceRemoveOnAnExistingStudy)
{
    test::TempDir dir;
    const std::string d = dir.path().string() + "/";
    writeBytes(d + "a.raw", 16 * 16 * 16);
    ASSERT_EQ(convert(dir, "-q --phantom --phantom-scale 4 -o " + d + "p.vdb").rc, 0);
    const Result add = convert(dir, "-q --add-to " + d + "p.vdb -o " + d + "q.vdb -i " + d
        + "a.raw --raw-dims 16 16 16 --name extra --kind SPECT --raw-spacing 4 4 4 --raw-origin -30 -30 -30");
    ASSERT_EQ(add.rc, 0) << add.err;
    EXPECT_EQ(Study::load(d + "q.vdb").names(), (std::vector<std::string>{"CT", "MR", "PET", "labels", "extra"}));
    // Adding a name that exists is an error; --replace replaces it in place.
    const std::string again = "-q --add-to " + d + "q.vdb -o " + d + "r.vdb -i " + d
        + "a.raw --raw-dims 16 16 16 --name MR --kind MR";
    const Result dup = convert(dir, again);
    EXPECT_EQ(dup.rc, 1);
    EXPECT_NE(dup.err.find("already has a modality named 'MR'"), std::string::npos) << dup.err;
    ASSERT_EQ(convert(dir, again + " --replace").rc, 0);
    const Study r = Study::load(d + "r.vdb");
    EXPECT_EQ(r.names(), (std::vector<std::string>{"CT", "MR", "PET", "labels", "extra"}));
    EXPECT_EQ(r.at("MR").indexDims(), openvdb::Coord(16));
    ASSERT_EQ(convert(dir, "-q --add-to " + d + "r.vdb -o " + d + "s.vdb --remove CT --remove extra").rc, 0);
    EXPECT_EQ(Study::load(d + "s.vdb").names(), (std::vector<std::string>{"MR", "PET", "labels"}));
    // The study added to is an input: it cannot be the output.
    expectFailure(dir, "--force --add-to " + d + "s.vdb -o " + d + "s.vdb --remove MR", 2, {"is also an input"});
}

TEST(SparseInfo, ReportsModalitiesAndOverlaps)
{
    test::TempDir dir;
    const std::string d = dir.path().string() + "/";
    ASSERT_EQ(convert(dir, "-q --phantom -o " + d + "p.vdb").rc, 0);
    const Result r = info(dir, "--json " + d + "p.vdb");
    ASSERT_EQ(r.rc, 0) << r.err;
    const json j = json::parse(r.out);
    ASSERT_EQ(j["modalities"].size(), 4u);
    const json& ct = j["modalities"][0];
    EXPECT_EQ(ct["name"], "CT");
    EXPECT_EQ(ct["kind"], "CT");
    EXPECT_EQ(ct["grid_type"], "Tree_float_5_4_3");
    EXPECT_NEAR(ct["voxel_size"][0].get<double>(), 1.25, 1e-9);
    EXPECT_LT(ct["memory_bytes"].get<double>(), ct["dense_float_bytes"].get<double>());
    EXPECT_EQ(j["modalities"][3]["grid_type"], "Tree_int32_5_4_3");
    EXPECT_EQ(j["overlaps"].size(), 6u);
    // Every field of view covers the whole head, so all active voxels lie in every other field.
    for (const auto& o : j["overlaps"]) {
        EXPECT_GT(o["bbox_volume_mm3"].get<double>(), 0.0) << o.dump();
        EXPECT_GT(o["active_a_in_field_b"].get<double>(), 0.99) << o.dump();
        EXPECT_GT(o["active_b_in_field_a"].get<double>(), 0.99) << o.dump();
    }
    const Result text = info(dir, d + "p.vdb");
    EXPECT_EQ(text.rc, 0);
    EXPECT_NE(text.out.find("index->world"), std::string::npos);
    EXPECT_NE(text.out.find("overlaps in world space"), std::string::npos);

    const Result missing = info(dir, d + "none.vdb");
    EXPECT_EQ(missing.rc, 1);
    EXPECT_EQ(missing.errLines(), 1);
    EXPECT_NE(missing.err.find("none.vdb"), std::string::npos);
    const Result unknown = info(dir, "-m nope " + d + "p.vdb");
    EXPECT_EQ(unknown.rc, 1);
    EXPECT_NE(unknown.err.find("no modality named 'nope'"), std::string::npos) << unknown.err;
    EXPECT_EQ(info(dir, "").rc, 2);
}

TEST(SparseInfo, WritesJointHistogramsWithASceneOverlay)
{
    test::TempDir dir;
    const std::string d = dir.path().string() + "/";
    ASSERT_EQ(convert(dir, "-q --phantom --phantom-scale 2 -o " + d + "p.vdb").rc, 0);
    std::ofstream(d + "joint.json") << R"({"fusion": {"mode": "pgf", "inputs": [{"modality": "MR"}, {"modality": "PET"}],
        "joint": {"axes": [{"modality": "MR"}, {"modality": "PET"}],
                  "regions": [{"box": {"min": [0.5, 0.2], "max": [0.9, 0.8]}, "colour": [0, 1, 0]}]}}})";
    const Result r = info(dir, d + "p.vdb --histogram2d MR,PET --bins 64 --log --scene " + d + "joint.json -o " + d + "h.png");
    ASSERT_EQ(r.rc, 0) << r.err;
    EXPECT_NE(r.out.find("MR x PET, 64x64 bins"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("joint regions drawn"), std::string::npos) << r.out;
    auto in = OIIO::ImageInput::open(d + "h.png");
    ASSERT_TRUE(in);
    EXPECT_EQ(in->spec().width, 16 + 512 + 16);
    in->close();
    const std::string i = SPARSE_INFO_EXE;
    expectFailure(dir, d + "p.vdb --histogram2d MR,PET -o " + d + "h.png", 1, {"h.png", "exists"}, i);
    expectFailure(dir, d + "p.vdb --histogram2d MR -o " + d + "x.png", 1, {"--histogram2d", "expected two modalities as A,B", "'MR'"}, i);
    expectFailure(dir, d + "p.vdb --histogram2d MR,PET", 1, {"--histogram2d: needs -o"}, i);
    expectFailure(dir, d + "p.vdb --histogram2d MR,SPECT -o " + d + "x.png", 1, {"no modality named 'SPECT'"}, i);
    expectFailure(dir, d + "p.vdb --histogram2d MR,PET --bins 1 -o " + d + "x.png", 1, {"expected 2 to 4096 bins, got 1"}, i);
    expectFailure(dir, d + "p.vdb -o " + d + "x.png", 1, {"-o and --scene go with --histogram2d"}, i);
    EXPECT_FALSE(fs::exists(d + "x.png"));
}

TEST(SparseConvert, RealStudyWithRegistration)
{
    const std::string data = test::sharedDataDir();
    const std::string dirp = data + "/mridir_porcine_ct_mr";
    std::error_code ec;
    if (data.empty() || !fs::exists(dirp + "/ct_ds2.nii.gz", ec)) {
        GTEST_SKIP() << "skipped: ../shared/data/mridir_porcine_ct_mr is absent";
    }
    test::TempDir dir;
    const std::string out = dir.file("pig.vdb");
    const Result r = convert(dir, "-o " + out + " -i " + dirp + "/ct_ds2.nii.gz --name CT --kind CT --units HU"
        " --window -1024 3071 --background -1024 --tolerance 300 -i " + dirp + "/mr_T2.nii.gz --name T2 --kind MR"
        " --tolerance 200 --registration " + dirp + "/T_mrworld_to_ctworld.txt --registration-frame ras");
    ASSERT_EQ(r.rc, 0) << r.err;
    const json j = json::parse(info(dir, "--json " + out).out);
    ASSERT_EQ(j["modalities"].size(), 2u);
    EXPECT_TRUE(j["modalities"][1].contains("registration"));
    // Air (within 300 HU of -1024) and the out-of-field ring (-2048, clamped to -1024) are
    // inactive: exactly the 5790459 voxels above -724 HU stay active (count from nibabel).
    EXPECT_EQ(j["modalities"][0]["active_voxels"].get<std::uint64_t>(), 5790459u);
    // Registered, most of the MR tissue lies on CT tissue.
    EXPECT_GT(j["overlaps"][0]["active_b_on_active_a"].get<double>(), 0.8) << j["overlaps"].dump();
}

TEST(SparseConvert, FullPorcineCtAtScale)
{
    const std::string data = test::sharedDataDir();
    const std::string ct = data + "/mridir_porcine_ct_mr/ct.nii.gz";
    std::error_code ec;
    if (data.empty() || !fs::exists(ct, ec)) GTEST_SKIP() << "skipped: " << ct << " is absent";
    test::TempDir dir;
    const std::string out = dir.file("ct.vdb");
    const Result r = convert(dir, "-v -o " + out + " -i " + ct
        + " --name CT --kind CT --units HU --window -1024 3071 --background -1024 --tolerance 300");
    ASSERT_EQ(r.rc, 0) << r.err;
    EXPECT_NE(r.err.find("peak memory"), std::string::npos) << r.err;
    const json j = json::parse(info(dir, "--json --no-overlap " + out).out);
    const json& m = j["modalities"][0];
    EXPECT_EQ(m["index_dims"], json::array({512, 512, 409}));
    // Air and the -2048 out-of-field ring are inactive; the count of voxels above -724 HU
    // is from nibabel.
    EXPECT_EQ(m["active_voxels"].get<std::uint64_t>(), 46201449u);
    EXPECT_LT(m["memory_bytes"].get<double>(), 0.6 * m["dense_float_bytes"].get<double>());
    EXPECT_EQ(m["dense_float_bytes"].get<std::uint64_t>(), 512u * 512u * 409u * 4u);
}

TEST(SparseRender, WritesPngAndExrWithDepth)
{
    test::TempDir dir;
    const std::string d = dir.path().string() + "/";
    ASSERT_EQ(convert(dir, "-q --phantom --phantom-scale 2 -o " + d + "p.vdb").rc, 0);
    const Result png = render(dir, d + "p.vdb -o " + d + "ct.png -m CT --view left --size 96x64 -v");
    ASSERT_EQ(png.rc, 0) << png.err;
    EXPECT_NE(png.err.find("render"), std::string::npos);
    EXPECT_NE(png.err.find("samples"), std::string::npos) << png.err;
    ASSERT_EQ(render(dir, d + "p.vdb -o " + d + "ct.exr -m CT --view left --size 96x64 -q").rc, 0);
    auto in = OIIO::ImageInput::open(d + "ct.exr");
    ASSERT_TRUE(in);
    const OIIO::ImageSpec& spec = in->spec();
    EXPECT_EQ(spec.width, 96);
    EXPECT_EQ(spec.height, 64);
    ASSERT_EQ(spec.nchannels, 5);
    EXPECT_EQ(spec.channelnames[4], "Z");
    EXPECT_EQ(spec.channelformat(0), OIIO::TypeDesc::HALF);
    std::vector<float> px(size_t(96) * 64 * 5);
    ASSERT_TRUE(in->read_image(0, 0, 0, 5, OIIO::TypeDesc::FLOAT, px.data()));
    in->close();
    // The centre pixel sees the skull: opaque, at a depth between the eye and the centre.
    const float* c = &px[(size_t(32) * 96 + 48) * 5];
    EXPECT_GT(c[3], 0.9f);
    EXPECT_GT(c[4], 0.0f);
    EXPECT_LT(c[4], 1000.0f);
    // A corner pixel misses: transparent, depth "infinitely" far.
    EXPECT_EQ(px[3], 0.0f);
    EXPECT_GT(px[4], 1e30f);
    // Every depth: a distance where the opacity reached the depth threshold (0.5), and there on
    // the ray through the pixel's centre, in the skull's 7 mm bone shell under the skin
    // (the head an ellipsoid of semi-axes 70, 85, 75 mm). The camera is the scene's.
    const Study study = Study::load(d + "p.vdb");
    Scene scene = defaultScene();
    scene.modality = "CT";
    scene.camera.view = "left";
    scene.width = 96;
    scene.height = 64;
    const Camera cam = resolveCamera(scene, study);
    int onSkull = 0;
    for (int y = 0; y < 64; ++y) {
        for (int x = 0; x < 96; ++x) {
            const float* p = &px[(size_t(y) * 96 + size_t(x)) * 5];
            if (p[3] < 0.49f) {  // never reached: "infinitely" far (the largest float)
                EXPECT_GT(p[4], 1e30f) << x << "," << y << ": alpha " << p[3];
                continue;
            }
            if (p[3] < 0.51f) continue;  // half precision at the threshold
            ASSERT_LT(p[4], 1e4f) << x << "," << y << ": alpha " << p[3];
            openvdb::Vec3d o, along;
            cam.ray(x + 0.5, y + 0.5, o, along);
            const openvdb::Vec3d hit = o + double(p[4]) * along.unit();
            const openvdb::Vec3d q(hit.x() / 70.0, hit.y() / 85.0, hit.z() / 75.0);
            const double rho = q.length();  // 1 at the skin, about 0.9 at the bone's inner side
            EXPECT_GT(rho, 0.85) << x << "," << y << ": depth " << p[4];
            EXPECT_LT(rho, 1.0) << x << "," << y << ": depth " << p[4];
            ++onSkull;
        }
    }
    EXPECT_GT(onSkull, 500) << "the skull must fill much of the view";
    // The PNG: 8-bit RGBA tagged sRGB (libpng's sRGB chunk, before the pixels), every pixel
    // opaque over the default black background, and each colour the sRGB encoding of the
    // EXR's linear one (premultiplied: over black, the colour itself).
    const std::string bytes = slurp(d + "ct.png");
    const size_t srgbChunk = bytes.find("sRGB"), idat = bytes.find("IDAT");
    EXPECT_NE(srgbChunk, std::string::npos) << "no sRGB chunk";
    EXPECT_LT(srgbChunk, idat);
    auto pin = OIIO::ImageInput::open(d + "ct.png");
    ASSERT_TRUE(pin);
    ASSERT_EQ(pin->spec().nchannels, 4);
    EXPECT_EQ(pin->spec().format, OIIO::TypeDesc::UINT8);
    EXPECT_EQ(pin->spec().width, 96);
    EXPECT_EQ(pin->spec().height, 64);
    std::vector<unsigned char> p8(size_t(96) * 64 * 4);
    ASSERT_TRUE(pin->read_image(0, 0, 0, 4, OIIO::TypeDesc::UINT8, p8.data()));
    pin->close();
    auto srgb = [](float v) {
        v = std::min(1.0f, std::max(0.0f, v));
        return 255.0f * (v <= 0.0031308f ? 12.92f * v : 1.055f * std::pow(v, 1.0f / 2.4f) - 0.055f);
    };
    int opaque = 0;
    double colourErr = 0.0, lit = 0.0;
    for (size_t i = 0; i < size_t(96) * 64; ++i) {
        opaque += p8[i * 4 + 3] == 255;
        for (int k = 0; k < 3; ++k) {
            colourErr = std::max(colourErr, double(std::abs(float(p8[i * 4 + size_t(k)]) - srgb(px[i * 5 + size_t(k)]))));
            lit += p8[i * 4 + size_t(k)];
        }
    }
    EXPECT_EQ(opaque, 96 * 64);
    EXPECT_LT(colourErr, 1.5) << "8-bit levels off the sRGB encoding of the EXR";  // half against 8 bits
    EXPECT_GT(lit / (3.0 * 96 * 64), 10.0) << "something was rendered";
}

TEST(SparseRender, ExrLayersPngAndJpegReadBackAsWritten)
{
    // The encoders (libpng, libjpeg, OpenEXR) read back by another library: every channel
    // named and typed as documented, and the 8-bit images equal to the EXR's pixels.
    test::TempDir dir;
    const std::string d = dir.path().string() + "/";
    ASSERT_EQ(convert(dir, "-q --phantom --phantom-scale 2 -o " + d + "p.vdb").rc, 0);
    const std::string args = d + "p.vdb --fuse CT,MR --fusion mf --size 80x48 -q -o " + d;
    ASSERT_EQ(render(dir, args + "f.exr --aov").rc, 0);
    ASSERT_EQ(render(dir, args + "f.png").rc, 0);
    ASSERT_EQ(render(dir, args + "f.jpg").rc, 0);
    auto read = [](const std::string& path, OIIO::ImageSpec& spec) {
        auto in = OIIO::ImageInput::open(path);
        EXPECT_TRUE(in) << path;
        if (!in) return std::vector<float>();
        spec = in->spec();
        std::vector<float> px(size_t(spec.width) * size_t(spec.height) * size_t(spec.nchannels));
        EXPECT_TRUE(in->read_image(0, 0, 0, spec.nchannels, OIIO::TypeDesc::FLOAT, px.data()));
        in->close();
        return px;
    };
    OIIO::ImageSpec exr, png, jpg;
    const std::vector<float> e = read(d + "f.exr", exr), p = read(d + "f.png", png), j = read(d + "f.jpg", jpg);
    ASSERT_EQ(exr.width, 80);
    ASSERT_EQ(exr.height, 48);
    std::vector<std::string> names(exr.channelnames.begin(), exr.channelnames.end());
    for (const char* name : {"R", "G", "B", "A", "Z", "CT.R", "CT.A", "CT.Z", "MR.B", "MR.Z", "weights.CT", "weights.MR"}) {
        const auto it = std::find(names.begin(), names.end(), name);
        ASSERT_NE(it, names.end()) << name;
        // RGBA (the image's and each layer's) in half; depths and weights in float.
        const std::string c(name);
        const bool half = c.rfind("weights.", 0) != 0 && (c.size() == 1 || c[c.size() - 2] == '.') &&
                          std::string("RGBA").find(c.back()) != std::string::npos;
        EXPECT_EQ(exr.channelformat(int(it - names.begin())), half ? OIIO::TypeDesc::HALF : OIIO::TypeDesc::FLOAT) << name;
    }
    EXPECT_EQ(exr.get_string_attribute("compression"), "zip");
    ASSERT_EQ(png.nchannels, 4);
    ASSERT_EQ(jpg.nchannels, 3);
    EXPECT_EQ(png.get_string_attribute("oiio:ColorSpace"), "sRGB");
    auto srgb = [](float v) {
        v = std::min(1.0f, std::max(0.0f, v));
        return v <= 0.0031308f ? 12.92f * v : 1.055f * std::pow(v, 1.0f / 2.4f) - 0.055f;
    };
    const size_t n = size_t(80) * 48, ne = size_t(exr.nchannels);
    const int r = int(std::find(names.begin(), names.end(), "R") - names.begin());
    double pngErr = 0.0, jpgErr = 0.0, lit = 0.0;
    for (size_t i = 0; i < n; ++i) {
        EXPECT_EQ(p[i * 4 + 3], 1.0f);  // opaque over the default black background
        for (int c = 0; c < 3; ++c) {
            const float want = srgb(e[i * ne + size_t(r + c)]);
            pngErr = std::max(pngErr, double(std::abs(p[i * 4 + size_t(c)] - want)));
            jpgErr += std::abs(j[i * 3 + size_t(c)] - want);
            lit += want;
        }
    }
    EXPECT_GT(lit / double(3 * n), 0.02);  // something was rendered
    EXPECT_LT(pngErr, 1.5 / 255.0);        // half RGBA against 8 bits
    EXPECT_LT(jpgErr / double(3 * n), 3.0 / 255.0);
}

TEST(SparseRender, BadScenesAndInputsWriteNoImage)
{
    test::TempDir dir;
    const std::string d = dir.path().string() + "/";
    ASSERT_EQ(convert(dir, "-q --phantom --phantom-scale 3 -o " + d + "p.vdb").rc, 0);
    auto scene = [&](const std::string& name, const std::string& text) {
        std::ofstream(d + name) << text;
        return d + name;
    };
    const std::string out = " -o " + d + "img.png";
    const std::string r = SPARSE_RENDER_EXE;
    expectFailure(dir, d + "p.vdb" + out + " -s " + scene("unknown.json", R"({"camera": {"zoom": 2}})"), 1,
                  {"unknown.json", "camera.zoom: unknown field"}, r);
    expectFailure(dir, d + "p.vdb" + out + " -s " + scene("type.json", R"({"image": {"width": "big"}})"), 1,
                  {"type.json", "image.width: expected an integer, got a string"}, r);
    expectFailure(dir, d + "p.vdb" + out + " -s " + scene("range.json", R"({"renderer": {"early_termination": 2}})"), 1,
                  {"range.json", "renderer.early_termination", "got 2"}, r);
    expectFailure(dir, d + "p.vdb" + out + " -s " + scene("mod.json", R"({"modality": "SPECT"})"), 1,
                  {"no modality named 'SPECT'", "CT, MR, PET, labels"}, r);
    expectFailure(dir, d + "missing.vdb" + out, 1, {"missing.vdb", "no such study file"}, r);
    expectFailure(dir, d + "p.vdb" + out + " --size 12by4", 2, {"--size", "12by4"}, r);
    expectFailure(dir, d + "p.vdb" + out + " --tf rainbow", 1, {"unknown transfer-function preset 'rainbow'"}, r);
    expectFailure(dir, d + "p.vdb -o " + d + "img.tiff", 2, {"img.tiff", ".png, .jpg or .exr"}, r);
    expectFailure(dir, d + "p.vdb -o " + d + "p.vdb", 2, {"is also an input"}, r);
    expectFailure(dir, d + "p.vdb" + out + " -m labels --tf ct-bone", 1, {"label volume"}, r);
    // Renderers by name: an unknown one lists the registered ones; a field of the renderer
    // block that the named renderer does not take is named.
    expectFailure(dir, d + "p.vdb" + out + " --renderer warp", 2,
                  {"--renderer", "renderer 'warp' is not registered", "raycast"}, r);
    expectFailure(dir, d + "p.vdb" + out + " -s " + scene("name.json", R"({"renderer": {"name": "warp"}})"), 2,
                  {"renderer.name", "'warp' is not registered"}, r);
    expectFailure(dir, d + "p.vdb" + out + " -s " + scene("own.json", R"({"renderer": {"name": "raycast", "kernel": 2}})"), 1,
                  {"own.json: renderer.kernel: unknown field for renderer 'raycast'"}, r);
    ASSERT_EQ(render(dir, d + "p.vdb -q" + out + " --size 32x32 --renderer raycast").rc, 0);
    std::remove((d + "img.png").c_str());
    ASSERT_EQ(render(dir, d + "p.vdb -q" + out + " --size 32x32").rc, 0);
    expectFailure(dir, d + "p.vdb" + out + " --size 32x32", 1, {"img.png", "output exists", "--force"}, r);
    EXPECT_EQ(render(dir, d + "p.vdb -q --force" + out + " --size 32x32").rc, 0);
}

TEST(SparseRender, SeveralWeightsReFuseFromTheSessionsModels)
{
    // One render per --weights; under the intermediate pipeline the second render of the same
    // rays records them and the third re-fuses from the record, as -v reports.
    test::TempDir dir;
    const std::string d = dir.path().string() + "/";
    ASSERT_EQ(convert(dir, "-q --phantom --phantom-scale 3 -o " + d + "p.vdb").rc, 0);
    const std::string args = d + "p.vdb -o " + d + "f.png --fuse MR,PET,labels --fusion mf --pipeline intermediate"
                             " --size 48x48 -v --weights 0.4,0.3,0.3 --weights 0.2,0.5,0.3 --weights 0.6,0.2,0.2";
    const Result r = render(dir, args);
    ASSERT_EQ(r.rc, 0) << r.err;
    for (const char* name : {"f-1.png", "f-2.png", "f-3.png"}) EXPECT_TRUE(fs::exists(d + name)) << name;
    EXPECT_FALSE(fs::exists(d + "f.png"));
    const size_t second = r.err.find("render 2 of 3"), third = r.err.find("render 3 of 3");
    ASSERT_NE(second, std::string::npos) << r.err;
    ASSERT_NE(third, std::string::npos) << r.err;
    EXPECT_EQ(r.err.find("model built rays/mf"), r.err.find("model built rays/mf", second)) << r.err;
    EXPECT_NE(r.err.find("model built rays/mf", second), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("model hit   rays/mf", third), std::string::npos) << r.err;
    // Existing outputs are refused before any render; bad weights name themselves.
    const std::string r2 = SPARSE_RENDER_EXE;
    expectFailure(dir, args, 1, {"f-1.png", "output exists"}, r2);
    expectFailure(dir, d + "p.vdb -o " + d + "g.png --fuse MR,PET --weights 0.5,0.6", 2, {"--weights 0.5,0.6", "sum to 1"}, r2);
    expectFailure(dir, d + "p.vdb -o " + d + "g.png --weights 0.5,0.5", 2, {"--weights", "no fusion block"}, r2);
    expectFailure(dir, d + "p.vdb -o " + d + "g.png --pipeline fast", 2, {"--pipeline", "full or intermediate"}, r2);
}

TEST(SparseConvert, MeshesAndLabelsBecomeSurfacesThatInfoMeasures)
{
    test::TempDir dir;
    const std::string d = dir.path().string() + "/";
    // A 20 x 10 x 8 mm box written in RAS, moved 5 mm along RAS x by the registration.
    {
        std::ofstream out(d + "box.obj");
        const double lo[3] = {0.0, 0.0, 0.0}, hi[3] = {20.0, 10.0, 8.0};
        for (int i = 0; i < 8; ++i) out << "v " << (i & 1 ? hi[0] : lo[0]) << " " << (i & 2 ? hi[1] : lo[1]) << " " << (i & 4 ? hi[2] : lo[2]) << "\n";
        out << "f 1 3 4 2\nf 5 6 8 7\nf 1 2 6 5\nf 3 7 8 4\nf 1 5 7 3\nf 2 4 8 6\n";
        std::ofstream(d + "move.txt") << "1 0 0 5\n0 1 0 0\n0 0 1 0\n0 0 0 1\n";
    }
    const Result made = convert(dir, "-q -o " + d + "s.vdb --phantom -i " + d + "box.obj --kind surface --voxel-size 0.25 "
                                     "--registration " + d + "move.txt --registration-frame ras");
    ASSERT_EQ(made.rc, 0) << made.err;
    const Result r = info(dir, "--json " + d + "s.vdb");
    ASSERT_EQ(r.rc, 0) << r.err;
    const json j = json::parse(r.out);
    const json* box = nullptr;
    for (const json& m : j["modalities"]) if (m["name"] == "box") box = &m;
    ASSERT_NE(box, nullptr);
    EXPECT_EQ((*box)["kind"], "surface");
    EXPECT_NEAR((*box)["enclosed_volume_mm3"].get<double>(), 1600.0, 16.0);
    EXPECT_NEAR((*box)["surface_area_mm2"].get<double>(), 2.0 * (200.0 + 80.0 + 160.0), 0.02 * 880.0);
    // RAS x in [5, 25] is LPS x in [-25, -5]; RAS y in [0, 10] is LPS y in [-10, 0]. The
    // world box holds the narrow band, 3 voxels (0.75 mm) beyond the faces.
    EXPECT_NEAR((*box)["world_bbox"]["min"][0].get<double>(), -25.75, 0.3);
    EXPECT_NEAR((*box)["world_bbox"]["max"][0].get<double>(), -4.25, 0.3);
    EXPECT_NEAR((*box)["world_bbox"]["min"][1].get<double>(), -10.75, 0.3);
    EXPECT_NEAR((*box)["world_bbox"]["max"][2].get<double>(), 8.75, 0.3);
    const Result text = info(dir, "-m box " + d + "s.vdb");
    EXPECT_NE(text.out.find("enclosed volume"), std::string::npos) << text.out;

    // A surface around label ids, beside the labels.
    const std::string aal = "/usr/share/mricron/templates/aal.nii.gz";
    if (fs::exists(aal)) {
        const Result lab = convert(dir, "-q -o " + d + "aal.vdb -i " + aal + " --name AAL --kind label --surface-from-label 37,38 "
                                        "--surface-name Hippocampus");
        ASSERT_EQ(lab.rc, 0) << lab.err;
        const json a = json::parse(info(dir, "--json " + d + "aal.vdb").out);
        ASSERT_EQ(a["modalities"].size(), 2u);
        EXPECT_EQ(a["modalities"][0]["kind"], "label");
        EXPECT_EQ(a["modalities"][1]["name"], "Hippocampus");
        EXPECT_EQ(a["modalities"][1]["kind"], "surface");
        EXPECT_GT(a["modalities"][1]["enclosed_volume_mm3"].get<double>(), 5000.0);  // both hippocampi, several mL
    } else {
        std::cout << "[ SKIPPED part ] --surface-from-label needs " << aal << " (Debian's mricron-data)\n";
    }
    const Result bad = convert(dir, "-q -o " + d + "x.vdb -i " + d + "box.obj --surface-at 3");
    EXPECT_EQ(bad.rc, 2) << bad.err;
    EXPECT_NE(bad.err.find("a mesh is a surface already"), std::string::npos) << bad.err;
    const Result stray = convert(dir, "-q -o " + d + "x.vdb --phantom -i " + d + "box.obj --kind surface --half-width 0.5");
    EXPECT_EQ(stray.rc, 1) << stray.err;
    EXPECT_NE(stray.err.find("half-width"), std::string::npos) << stray.err;
    EXPECT_FALSE(fs::exists(d + "x.vdb"));
}

TEST(SparseConvert, FramesOfADynamicPetBecomeModalitiesCarryingTheirTimes)
{
    // A dynamic PET: four frames of 5x4x3, frame t holding 100 (t + 1) + i; irregular frame
    // times in a BIDS sidecar, as PET-BIDS converters write them.
    test::TempDir dir;
    const std::string d = dir.path().string() + "/";
    test::NiftiFile pet;
    pet.dims = {5, 4, 3, 4};
    for (int t = 0; t < 4; ++t) {
        for (int v = 0; v < 60; ++v) pet.values.push_back(std::int16_t(100 * (t + 1) + v % 5));
    }
    pet.write(d + "pet.nii.gz");
    std::ofstream(d + "pet.json") << R"({"Modality": "PT", "FrameTimesStart": [0, 30, 90, 210],
                                        "FrameDuration": [30, 60, 120, 240]})";
    const double starts[4] = {0, 30, 90, 210}, lengths[4] = {30, 60, 120, 240};

    const Result listed = info(dir, "--list-frames " + d + "pet.nii.gz");
    ASSERT_EQ(listed.rc, 0) << listed.err;
    EXPECT_NE(listed.out.find("5x4x3x4, 4 volumes along time"), std::string::npos) << listed.out;
    EXPECT_NE(listed.out.find("frame 2 of 4: t = 90 s, 120 s long (pet.json)"), std::string::npos) << listed.out;

    // Without a frame: one clear line saying how to pick one, and no study.
    expectFailure(dir, "-o " + d + "s.vdb -i " + d + "pet.nii.gz --kind PET", 1,
                  {"pet.nii.gz", "4 volumes", "--frame N (0 to 3", "--frames A:B"});
    expectFailure(dir, "-o " + d + "s.vdb -i " + d + "pet.nii.gz --frame 4", 1, {"frame 4 is out of range", "frames 0 to 3"});
    expectFailure(dir, "-o " + d + "s.vdb -i " + d + "pet.nii.gz --frames 3:1", 2, {"--frames: expected A:B"});
    expectFailure(dir, "-o " + d + "s.vdb -i " + d + "pet.nii.gz --frames 0:1 --frame 1", 2, {"one of --frame and --frames"});

    const Result all = convert(dir, "-q -o " + d + "s.vdb -i " + d + "pet.nii.gz --kind PET --frames 0:3");
    ASSERT_EQ(all.rc, 0) << all.err;
    const Result described = info(dir, "--json --no-overlap " + d + "s.vdb");
    ASSERT_EQ(described.rc, 0) << described.err;
    const json j = json::parse(described.out);
    ASSERT_EQ(j["modalities"].size(), 4u);
    for (int t = 0; t < 4; ++t) {
        const json& m = j["modalities"][size_t(t)];
        EXPECT_EQ(m["name"], "pet_t00" + std::to_string(t));
        EXPECT_EQ(m["kind"], "PET");
        EXPECT_EQ(m["frame"]["index"], t);
        EXPECT_EQ(m["frame"]["time_s"].get<double>(), starts[t]);
        EXPECT_EQ(m["frame"]["duration_s"].get<double>(), lengths[t]);
        EXPECT_EQ(m["value_range"][0].get<double>(), 100.0 * (t + 1)) << "frame " << t << "'s own values";
    }
    const Result text = info(dir, "--no-overlap -m pet_t003 " + d + "s.vdb");
    EXPECT_NE(text.out.find("frame          frame 3 of 4: t = 210 s, 240 s long (pet.json)"), std::string::npos) << text.out;

    // One frame by number, under its own name; and "A:" runs to the last frame.
    ASSERT_EQ(convert(dir, "-q -o " + d + "one.vdb -i " + d + "pet.nii.gz --frame 1 --name early").rc, 0);
    const Study one = Study::load(d + "one.vdb");
    ASSERT_EQ(one.size(), 1u);
    EXPECT_EQ(one.at("early").frame()->time, 30.0);
    ASSERT_EQ(convert(dir, "-q -o " + d + "late.vdb -i " + d + "pet.nii.gz --frames 2:").rc, 0);
    EXPECT_EQ(Study::load(d + "late.vdb").size(), 2u);
}

// The raycaster's lane kernels (SPARSE_ISA) render the scalar loop's image: the EXR (RGBA,
// depth) byte for byte, on the phantom and on Colin27 (opaque skin, a translucent preset
// from the left, a cutaway), for every instruction set this CPU runs. An
// unknown or unrunnable SPARSE_ISA is one error line and exit 1.
TEST(SparseRender, EveryLaneKernelRendersTheScalarLoopsImage)
{
    test::TempDir dir;
    const std::string d = dir.path().string() + "/";
    ASSERT_EQ(convert(dir, "-q --phantom --phantom-scale 2 -o " + d + "p.vdb").rc, 0);
    // (file, arguments, formats): the PNG once, its 8-bit encoding of the same pixels aside.
    struct Case
    {
        std::string study, args;
        std::vector<std::string> formats;
    };
    std::vector<Case> cases = {{"p.vdb", "--size 96x96 --tf hot-metal", {".exr", ".png"}}};
    const std::string ch2 = "/usr/share/mricron/templates/ch2.nii.gz";
    if (fs::exists(ch2)) {
        ASSERT_EQ(convert(dir, "-q -o " + d + "c.vdb -i " + ch2 + " --name T1 --kind MR").rc, 0);
        cases.push_back({"c.vdb", "--size 128x128", {".exr"}});
        cases.push_back({"c.vdb", "--size 128x128 --tf hot-metal --view left --no-jitter", {".exr"}});
        std::ofstream(d + "cut.json") << R"({"clip": {"planes": [{"point": [0, 10, 20], "normal": [0, 0.3, 1]}]}})";
        cases.push_back({"c.vdb", "--size 128x128 -s " + d + "cut.json", {".exr"}});
    } else {
        std::cout << "skipped Colin27: " << ch2 << " is absent (Debian's mricron-data)\n";
    }
    std::vector<std::string> isas = {"sse2"};
    if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("popcnt")) isas.push_back("avx2");
    if (__builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512dq")) isas.push_back("avx512");
    for (const Case& c : cases) {
        for (const std::string& ext : c.formats) {
            const std::string args = d + c.study + " " + c.args + " -q --force -o ";
            ASSERT_EQ(run(dir, "SPARSE_ISA=scalar " + std::string(SPARSE_RENDER_EXE), args + d + "scalar" + ext).rc, 0) << args;
            const std::string want = slurp(d + "scalar" + ext);
            ASSERT_GT(want.size(), 1000u);
            for (const std::string& isa : isas) {
                ASSERT_EQ(run(dir, "SPARSE_ISA=" + isa + " " + std::string(SPARSE_RENDER_EXE), args + d + isa + ext).rc, 0);
                EXPECT_TRUE(slurp(d + isa + ext) == want) << isa << " differs from the scalar loop: " << args << ext;
            }
        }
    }
    for (const std::string bad : {"avx3", "AVX2", "neon"}) {
        const Result r = run(dir, "SPARSE_ISA=" + bad + " " + std::string(SPARSE_RENDER_EXE), d + "p.vdb --size 16x16 -o " + d + "bad.png");
        EXPECT_EQ(r.rc, 1) << bad;
        EXPECT_EQ(r.errLines(), 1) << r.err;
        EXPECT_NE(r.err.find("SPARSE_ISA=" + bad + ": unknown instruction set; expected scalar, sse2, avx2 or avx512"),
                  std::string::npos) << r.err;
        EXPECT_FALSE(fs::exists(d + "bad.png"));
    }
}

// sparse_bench render keeps the scene's camera unless --fit or --distance is given: the
// same orbit with and without them repeated takes the same samples, another distance not;
// --image writes the first frame.
TEST(SparseBench, FitAndDistanceOverrideTheScenesCameraOnlyWhenGiven)
{
    test::TempDir dir;
    const std::string d = dir.path().string() + "/";
    ASSERT_EQ(convert(dir, "-q --phantom --phantom-scale 2 -o " + d + "p.vdb").rc, 0);
    std::ofstream(d + "far.json") << R"({"camera": {"distance": 400, "fit": "study"}})";
    auto samples = [&](const std::string& extra) {
        const Result r = run(dir, SPARSE_BENCH_EXE, "render " + d + "p.vdb -s " + d + "far.json --size 64x64 --frames 2 --json " + extra);
        EXPECT_EQ(r.rc, 0) << r.err;
        return json::parse(r.out.empty() ? "{}" : r.out).value("samples_per_frame", -1.0);
    };
    const double scene = samples("");
    EXPECT_GT(scene, 0.0);
    EXPECT_EQ(samples("--fit study --distance 400 --image " + d + "first.png"), scene);
    EXPECT_TRUE(fs::exists(d + "first.png"));
    EXPECT_NE(samples("--distance 200"), scene);
    EXPECT_NE(samples("--fit visible --distance 0"), scene);
}
