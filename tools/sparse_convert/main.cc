// sparse_convert: convert medical and raw scans (and the analytic phantom) into a study.
//
//   sparse_convert -o study.vdb -i ch2.nii.gz --name T1 --kind MR -i aal.nii.gz --kind label
//
// Options after "-i FILE" apply to that input only.
#include "ToolSupport.h"

#include <sparse/Exceptions.h>
#include <sparse/Numbers.h>
#include <sparse/Resources.h>
#include <sparse/Phantom.h>
#include <sparse/Registration.h>
#include <sparse/Study.h>
#include <sparse/Surface.h>
#include <sparse/Version.h>
#include <sparse/io/OutputFile.h>
#include <sparse/io/ScanReader.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <optional>

namespace fs = std::filesystem;
using namespace sparse;

namespace {

struct Settings
{
    std::string output;
    std::string addTo;
    std::vector<std::string> remove;
    bool force = false;
    bool phantom = false;
    double phantomScale = 1.0;
    bool verbose = false;
    bool quiet = false;
    int threads = 0;
    std::string memoryLimit;
};

struct InputSpec
{
    std::string path;
    std::string name, kind, units;
    std::optional<double> background, tolerance;
    std::vector<double> window;
    std::string nan;  ///< --nan POLICY
    bool half = false;
    std::string registration;
    std::string frame = "lps";
    bool replace = false;
    std::string dicomSeries;
    std::optional<int> timeFrame;  ///< --frame N
    std::string frames;            ///< --frames A:B
    std::vector<int> rawDims;
    std::string rawType = "u8", rawEndian = "little";
    std::vector<double> rawSpacing{1.0, 1.0, 1.0}, rawOrigin{0.0, 0.0, 0.0};
    std::int64_t rawOffset = 0;
    // Surfaces
    double voxelSize = 0.0, halfWidth = 3.0;
    std::vector<int> surfaceLabels;
    std::optional<double> surfaceAt;
    std::string surfaceName;
};

const char* const kInputHelp = R"(
Inputs: each "-i FILE" is followed by the options for that input only:
  --name NAME              modality name (default: file name without extension)
  --kind KIND              MR, CT, PET, SPECT, MRA, fMRI, label, colour, surface, other (label:
                           Int32 grid; surface: FILE is a mesh, made a level set)
  --units TEXT             units of the values (e.g. HU)
  --background V           voxels within --tolerance of V become inactive (default: by kind:
                           CT air, inactive at or below air + 200 HU; MR, MRA, PET, SPECT the
                           noise floor of the scan's faces; others 0; -v says what was chosen)
  --tolerance T            (default: by kind, as above; 0 with --background)
  --window LO HI           clamp values to [LO, HI] before the background test
  --nan POLICY             what NaN voxels (resampled SPM, FSL, nibabel scans carry them outside
                           their field or mask) mean: no-data (default: inactive, like voxels
                           outside the field of view; -v and sparse_info count them) or error
                           (refuse the scan). Infinite values are refused either way
  --half                   store the float grid as 16-bit half floats
  --registration FILE      4x4 world-to-world matrix (16 numbers, row by row) composed onto the
                           scan's index-to-world transform
  --registration-frame F   lps (sparse's world frame, default) or ras (NIfTI/nibabel/FSL)
  --replace                replace the modality of the same name in the --add-to study
  --dicom-series UID       the series to read from a DICOM directory holding several
  4-D and 5-D scans (fMRI, dynamic PET, diffusion; sparse_info --list-frames FILE lists them):
  --frame N                read volume N (0-based, in the file's order) as this modality
  --frames A:B             read volumes A to B (both included; A: to the last) as modalities
                           NAME_t000, NAME_t001, ... (the frame's number), each with its time,
                           b-value or gradient
  Surfaces (level sets: signed distances in mm on cubic voxels, drawn where they are zero):
  --surface-from-label IDS also make a surface around the voxels of these label ids (1,2,...)
  --surface-at ISO         also make a surface at this isovalue of a scalar scan (inside: above)
  --surface-name NAME      the name of that surface (default: NAME-surface)
  --voxel-size MM          the surface's voxel (default: the scan's finest; a mesh: its largest
                           extent / 256)
  --half-width N           its narrow band, in voxels each side (default 3)
  Raw binary (x varies fastest; skip a header with --raw-offset):
  --raw-dims X Y Z         (required for raw input)
  --raw-type T             u8 i8 u16 i16 u32 i32 f32 f64 (default u8)
  --raw-endian E           little or big (default little)
  --raw-spacing X Y Z      voxel size in mm (default 1 1 1)
  --raw-origin X Y Z       world (LPS mm) position of voxel 0 (default 0 0 0)
  --raw-offset BYTES       header bytes to skip (default 0)
FILE is a NIfTI (.nii, .nii.gz), NRRD, MetaImage (.mha, .mhd) file, a DICOM directory, raw, or
a mesh (.stl, .obj, .ply, .off: --kind surface; vertices in LPS mm, or RAS with
--registration-frame ras, then --registration).)";

void addInputOptions(CLI::App& app, InputSpec& s)
{
    app.add_option("--name", s.name);
    app.add_option("--kind", s.kind);
    app.add_option("--units", s.units);
    app.add_option("--background", s.background)->check(tool::Finite);
    app.add_option("--tolerance", s.tolerance)->check(tool::Finite);
    app.add_option("--window", s.window)->expected(2)->check(tool::Finite);
    app.add_option("--nan", s.nan);
    app.add_flag("--half", s.half);
    app.add_option("--registration", s.registration);
    app.add_option("--registration-frame", s.frame);
    app.add_flag("--replace", s.replace);
    app.add_option("--dicom-series", s.dicomSeries);
    app.add_option("--frame", s.timeFrame)->check(CLI::NonNegativeNumber);
    app.add_option("--frames", s.frames);
    app.add_option("--raw-dims", s.rawDims)->expected(3);
    app.add_option("--raw-type", s.rawType);
    app.add_option("--raw-endian", s.rawEndian);
    app.add_option("--raw-spacing", s.rawSpacing)->expected(3)->check(tool::Finite);
    app.add_option("--raw-origin", s.rawOrigin)->expected(3)->check(tool::Finite);
    app.add_option("--raw-offset", s.rawOffset);
    app.add_option("--voxel-size", s.voxelSize)->check(tool::Finite);
    app.add_option("--half-width", s.halfWidth)->check(tool::Finite);
    app.add_option("--surface-from-label", s.surfaceLabels)->delimiter(',');
    app.add_option("--surface-at", s.surfaceAt)->check(tool::Finite);
    app.add_option("--surface-name", s.surfaceName);
}

/// Whether @a path names a mesh file (by its extension).
bool isMeshFile(const std::string& path)
{
    std::string ext = fs::path(path).extension().string();
    for (char& c : ext) c = char(std::tolower(static_cast<unsigned char>(c)));
    return ext == ".stl" || ext == ".obj" || ext == ".ply" || ext == ".off";
}

bool isInputFlag(const std::string& a) { return a == "-i" || a == "--input"; }

/// The surface options of input @a s, for the surface named @a name.
SurfaceOptions surfaceOptions(const InputSpec& s, const std::string& name)
{
    SurfaceOptions o;
    o.name = name;
    o.voxelSize = s.voxelSize;
    o.halfWidth = s.halfWidth;
    o.sourceFile = s.path;
    return o;
}

/// The frames --frames A:B (or A:, to the last) of input @a s names.
std::pair<int, int> frameRange(const InputSpec& s)
{
    const std::string& text = s.frames;
    const size_t colon = text.find(':');
    auto bad = [&] {
        return tool::UsageError("input " + s.path + ": --frames: expected A:B (0-based frames, both included) or A: (to the "
                                "last frame), got '" + text + "'");
    };
    if (colon == std::string::npos) throw bad();
    auto whole = [&](const std::string& t) {
        const std::optional<double> v = parseNumber(t);
        if (!v || *v < 0 || *v != std::floor(*v) || *v > 1e9) throw bad();
        return int(*v);
    };
    const int first = whole(text.substr(0, colon));
    const std::string tail = text.substr(colon + 1);
    const int last = tail.empty() ? int(io::listFrames(s.path).frames.size()) - 1 : whole(tail);
    if (last < first) throw bad();
    return {first, last};
}

/// The modalities input @a s makes: its scan, or its mesh's surface; and the surface asked
/// of its labels or values.
std::vector<Modality> convertInput(const InputSpec& s)
{
    const bool mesh = isMeshFile(s.path) || (!s.kind.empty() && parseModalityKind(s.kind) == ModalityKind::Surface);
    const bool derived = !s.surfaceLabels.empty() || s.surfaceAt.has_value();
    if (mesh && derived) {
        throw tool::UsageError("input " + s.path + ": a mesh is a surface already: --surface-from-label and --surface-at "
                               "take a label or scalar scan");
    }
    if (!s.surfaceLabels.empty() && s.surfaceAt) {
        throw tool::UsageError("input " + s.path + ": expected one of --surface-from-label and --surface-at, got both");
    }
    if (!mesh && !derived && (s.voxelSize != 0.0 || s.halfWidth != 3.0 || !s.surfaceName.empty())) {
        throw tool::UsageError("input " + s.path + ": --voxel-size, --half-width and --surface-name apply to surfaces: "
                               "give --kind surface (a mesh), --surface-from-label or --surface-at");
    }
    const WorldFrame frame = parseWorldFrame(s.frame);
    // Read the registration first: a bad matrix fails before a long conversion.
    std::optional<openvdb::Mat4d> registration;
    if (!s.registration.empty()) {
        const openvdb::Mat4d m = toLps(readMatrixFile(s.registration), frame);
        validateRegistration(m, s.registration);
        registration = m;
    }
    if (mesh) {
        if (!s.rawDims.empty()) throw tool::UsageError("input " + s.path + ": a mesh takes no --raw-dims");
        if (!s.nan.empty()) throw tool::UsageError("input " + s.path + ": a mesh has no voxels: --nan takes a scan");
        if (s.timeFrame || !s.frames.empty()) throw tool::UsageError("input " + s.path + ": a mesh has no frames");
        if (!s.kind.empty() && parseModalityKind(s.kind) != ModalityKind::Surface) {
            throw tool::UsageError("input " + s.path + ": a mesh converts to a surface: expected --kind surface (or none), got --kind " + s.kind);
        }
        Mesh polygons = io::readMesh(s.path);
        if (frame == WorldFrame::RAS) polygons.transform(pointsToLps(frame));
        if (registration) polygons.transform(*registration);
        const std::string name = !s.name.empty() ? s.name : fs::path(s.path).stem().string();
        return {meshToSurface(polygons, surfaceOptions(s, name))};
    }

    io::ConversionOptions conv;
    conv.name = s.name;
    if (!s.kind.empty()) conv.kind = parseModalityKind(s.kind);
    conv.units = s.units;
    conv.background = s.background;
    conv.tolerance = s.tolerance;
    if (!s.window.empty()) conv.window = std::make_pair(s.window[0], s.window[1]);
    if (!s.nan.empty()) {
        try {
            conv.nan = io::parseNanPolicy(s.nan);
        } catch (const ValueError& e) {
            throw tool::UsageError("input " + s.path + ": --nan: " + e.what());
        }
    }
    conv.half = s.half;
    conv.dicomSeries = s.dicomSeries;
    conv.validate();

    const bool manyFrames = !s.frames.empty();
    if (manyFrames && s.timeFrame) throw tool::UsageError("input " + s.path + ": expected one of --frame and --frames, got both");
    if ((manyFrames || s.timeFrame) && !s.rawDims.empty()) {
        throw tool::UsageError("input " + s.path + ": a raw file is one volume (--raw-dims X Y Z): --frame and --frames "
                               "take a 4-D or 5-D NIfTI, NRRD or MetaImage file");
    }
    if (manyFrames && derived) {
        throw tool::UsageError("input " + s.path + ": --surface-from-label and --surface-at take one volume: give --frame N, "
                               "not --frames");
    }
    conv.frame = s.timeFrame;
    if (manyFrames) {
        const auto [first, last] = frameRange(s);
        std::vector<Modality> out = io::readScanFrames(s.path, conv, first, last);
        if (registration) {
            for (Modality& m : out) m.applyRegistration(*registration);
        }
        return out;
    }

    Modality modality;
    if (!s.rawDims.empty()) {
        io::RawLayout layout;
        layout.dims = openvdb::Coord(s.rawDims[0], s.rawDims[1], s.rawDims[2]);
        layout.type = io::parseVoxelType(s.rawType);
        layout.endian = io::parseEndian(s.rawEndian);
        layout.spacing = openvdb::Vec3d(s.rawSpacing[0], s.rawSpacing[1], s.rawSpacing[2]);
        layout.origin = openvdb::Vec3d(s.rawOrigin[0], s.rawOrigin[1], s.rawOrigin[2]);
        if (s.rawOffset < 0) {
            throw tool::UsageError("input " + s.path + ": --raw-offset: expected a byte count >= 0, got "
                + std::to_string(s.rawOffset));
        }
        layout.headerOffset = std::uint64_t(s.rawOffset);
        modality = io::readRaw(s.path, layout, conv);
    } else {
        modality = io::readScan(s.path, conv);
    }
    if (registration) modality.applyRegistration(*registration);
    std::vector<Modality> out{modality};
    if (derived) {
        const SurfaceOptions o = surfaceOptions(s, s.surfaceName.empty() ? modality.name() + "-surface" : s.surfaceName);
        out.push_back(s.surfaceAt ? isoToSurface(modality, *s.surfaceAt, o) : labelToSurface(modality, s.surfaceLabels, o));
    }
    return out;
}

int run(int argc, char** argv)
{
    // Split argv at each -i/--input: the first group is global, each other group is one input.
    std::vector<std::vector<std::string>> groups(1);
    for (int i = 1; i < argc; ++i) {
        const std::string a = argv[i];
        if (isInputFlag(a)) {
            if (i + 1 >= argc) throw tool::UsageError(a + ": expected a file after it");
            groups.push_back({argv[++i]});
        } else {
            groups.back().push_back(a);
        }
    }

    Settings st;
    CLI::App app("sparse_convert " SPARSE_VERSION_STRING
                 ": convert scans into a sparse study (.vdb, one grid per modality)\n"
                 "usage: sparse_convert -o OUT.vdb [--add-to STUDY.vdb] [--force] [--phantom]"
                 " (-i FILE [input options])...", "sparse_convert");
    app.add_option("-o,--output", st.output, "study file to write (.vdb)");
    app.add_option("--add-to", st.addTo, "existing study to add to (never overwritten; give another -o)");
    app.add_option("--remove", st.remove, "remove this modality of the --add-to study (repeatable)");
    app.add_flag("--force", st.force, "overwrite an existing output file");
    app.add_flag("--phantom", st.phantom, "add the analytic phantom (CT, MR, PET, labels)");
    app.add_option("--phantom-scale", st.phantomScale, "multiply the phantom's voxel sizes by this");
    app.add_flag("-v,--verbose", st.verbose, "report timing per phase and peak memory on stderr");
    app.add_flag("-q,--quiet", st.quiet, "print nothing on success");
    app.add_option("--threads", st.threads, "worker threads (0 = all cores)");
    tool::addMemoryLimitOption(app, st.memoryLimit);
    app.set_version_flag("--version", SPARSE_VERSION_STRING);
    app.footer(kInputHelp);
    if (!tool::parseArgs(app, groups[0])) return tool::kOk;

    std::vector<InputSpec> inputs(groups.size() - 1);
    for (size_t g = 1; g < groups.size(); ++g) {
        InputSpec& s = inputs[g - 1];
        s.path = groups[g][0];
        CLI::App sub("input " + s.path, "sparse_convert");
        addInputOptions(sub, s);
        std::vector<std::string> rest(groups[g].begin() + 1, groups[g].end());
        try {
            tool::parseArgs(sub, rest);
        } catch (const tool::UsageError& e) {
            throw tool::UsageError("input " + s.path + ": " + e.what()
                + " (options after -i FILE apply to that input; global options go before the first -i)");
        }
        if (s.rawDims.empty()) {
            for (const char* raw : {"--raw-type", "--raw-endian", "--raw-spacing", "--raw-origin", "--raw-offset"}) {
                if (sub.get_option(raw)->count() > 0) {
                    throw tool::UsageError("input " + s.path + ": " + raw + " needs --raw-dims X Y Z");
                }
            }
        }
    }

    if (st.output.empty()) throw tool::UsageError("no output: give -o OUT.vdb");
    if (inputs.empty() && !st.phantom && st.addTo.empty()) {
        throw tool::UsageError("nothing to convert: give -i FILE, --phantom or --add-to STUDY");
    }
    // Never write over an input, whatever --force says.
    std::vector<std::string> readPaths;
    if (!st.addTo.empty()) readPaths.push_back(st.addTo);
    for (const auto& s : inputs) {
        readPaths.push_back(s.path);
        if (!s.registration.empty()) readPaths.push_back(s.registration);
    }
    for (const auto& p : readPaths) {
        if (tool::samePath(p, st.output)) {
            throw tool::UsageError("output " + st.output + " is also an input (" + p
                + "): refusing to write over an input; choose another -o");
        }
    }
    auto threadLimit = tool::limitThreads(st.threads);
    tool::applyMemoryLimit(st.memoryLimit);
    tool::showProgressOnTerminal(!st.quiet);
    // Claimed (and locked) before the work: a second writer of the same output fails now,
    // not after both have converted.
    io::OutputFile output(st.output, st.force);
    openvdb::initialize();

    tool::PhaseTimer timer;
    Study study;
    if (!st.addTo.empty()) {
        study = Study::load(st.addTo);
        if (st.verbose) std::cerr << "load " << st.addTo << ": " << timer.lap() << " s\n";
    }
    for (const auto& name : st.remove) study.remove(name);
    if (st.phantom) {
        PhantomOptions po;
        po.voxelScale = st.phantomScale;
        const Study phantom = makePhantom(po);
        for (const auto& m : phantom.modalities()) study.add(m);
        if (st.verbose) std::cerr << "phantom: " << timer.lap() << " s\n";
    }
    for (const auto& s : inputs) {
        for (const Modality& m : convertInput(s)) {
            if (s.replace) study.replace(m);
            else study.add(m);
            if (st.verbose) {
                std::cerr << "convert " << s.path << " (" << m.name() << "): " << timer.lap() << " s\n"
                          << "  background of " << m.name() << ": " << m.backgroundNote() << "\n";
                if (const openvdb::Index64 nan = m.nanVoxelCount()) {
                    std::cerr << "  NaN voxels of " << m.name() << ": " << nan << " (no data: inactive)\n";
                }
            }
        }
    }
    study.save(output);
    if (st.verbose) {
        std::cerr << "write " << st.output << ": " << timer.lap() << " s\n"
                  << "peak memory: " << formatBytes(tool::peakMemoryBytes()) << "\n";
    }

    if (!st.quiet) {
        std::uint64_t dense = 0;
        for (const auto& m : study.modalities()) {
            const openvdb::Coord d = m.indexDims();
            const std::uint64_t voxels = std::uint64_t(d.x()) * d.y() * d.z();
            dense += voxels * 4u;
            char percent[32];
            std::snprintf(percent, sizeof percent, "%.1f%%",
                          voxels ? 100.0 * double(m.activeVoxelCount()) / double(voxels) : 0.0);
            std::cout << m.name() << ": " << kindName(m.kind()) << ", " << d.x() << "x" << d.y() << "x"
                      << d.z() << ", " << m.activeVoxelCount() << " active voxels (" << percent
                      << "), " << formatBytes(m.memoryBytes()) << "\n";
        }
        std::cout << "wrote " << st.output << ": " << study.size() << " modalities, "
                  << formatBytes(study.memoryBytes()) << " in memory (dense float: "
                  << formatBytes(dense) << ")\n";
    }
    return tool::kOk;
}

} // namespace

int main(int argc, char** argv)
{
    return tool::runTool("sparse_convert", [&] { return run(argc, argv); });
}
