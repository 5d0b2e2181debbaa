#include <sparse/Exceptions.h>
#include <sparse/Format.h>
#include <sparse/Numbers.h>
#include <sparse/Registration.h>

#include <cctype>
#include <cmath>
#include <fstream>
#include <sstream>
#include <vector>

namespace sparse {

WorldFrame parseWorldFrame(const std::string& text)
{
    std::string t;
    for (char c : text) t += static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    if (t == "lps") return WorldFrame::LPS;
    if (t == "ras") return WorldFrame::RAS;
    throw ValueError("unknown world frame '" + text + "': expected lps or ras");
}

openvdb::Mat4d readMatrixFile(const std::string& path)
{
    std::ifstream in(path);
    if (!in) throw IoError(path + ": cannot open registration matrix file");
    std::vector<double> values;
    std::string line;
    int lineNo = 0;
    while (std::getline(in, line)) {
        ++lineNo;
        const auto first = line.find_first_not_of(" \t\r");
        if (first == std::string::npos || line[first] == '#') continue;
        for (char& c : line) if (c == ',' || c == ';' || c == '[' || c == ']') c = ' ';
        std::istringstream tokens(line);
        std::string token;
        while (tokens >> token) {
            const std::optional<double> v = parseNumber(token);
            if (!v) {
                throw FormatError(path + ":" + std::to_string(lineNo)
                    + ": registration matrix: expected a number, got '" + token + "'");
            }
            values.push_back(*v);
        }
    }
    if (values.size() != 16) {
        throw FormatError(path + ": registration matrix: expected 16 numbers (4x4, row by row), got "
            + std::to_string(values.size()));
    }
    openvdb::Mat4d m;
    for (int r = 0; r < 4; ++r) for (int c = 0; c < 4; ++c) m(r, c) = values[r * 4 + c];
    return m;
}

void validateRegistration(const openvdb::Mat4d& m, const std::string& where)
{
    for (int r = 0; r < 4; ++r) {
        for (int c = 0; c < 4; ++c) {
            if (!std::isfinite(m(r, c))) throw ValueError(where + ": matrix has a non-finite entry");
        }
    }
    const double eps = 1e-9;
    if (std::abs(m(3, 0)) > eps || std::abs(m(3, 1)) > eps || std::abs(m(3, 2)) > eps
        || std::abs(m(3, 3) - 1.0) > eps) {
        std::ostringstream got;
        got << m(3, 0) << " " << m(3, 1) << " " << m(3, 2) << " " << m(3, 3);
        throw ValueError(where + ": not an affine matrix: expected last row 0 0 0 1, got " + got.str());
    }
    // OpenVDB's maps lose their precision (and report misleading errors) far outside the
    // sizes of anything scanned: refuse those with the numbers (a zero axis is singular, below).
    double lengths[3];
    for (int c = 0; c < 3; ++c) {
        lengths[c] = std::sqrt(m(0, c) * m(0, c) + m(1, c) * m(1, c) + m(2, c) * m(2, c));
        if (lengths[c] != 0.0 && !(lengths[c] >= 1e-6 && lengths[c] <= 1e6)) {
            throw ValueError(where + ": axis " + std::to_string(c) + " has a scale (voxel size) of " + formatNumber(lengths[c])
                + ": expected 1e-6 to 1e6 (mm)");
        }
        if (!(std::abs(m(c, 3)) <= 1e7)) {
            throw ValueError(where + ": the translation (origin) is " + formatNumber(m(c, 3)) + " mm on axis "
                + std::to_string(c) + ": expected at most 1e7 mm (10 km) from the world origin");
        }
    }
    // Singular: the axes span (nearly) no volume, relative to the box of their lengths (1 for
    // orthogonal axes, whatever the voxel sizes: a 1e5 mm axis is no singularity).
    const double det = m.getMat3().det(), volume = lengths[0] * lengths[1] * lengths[2];
    if (!(std::abs(det) > 1e-9 * volume) || volume == 0.0) {
        throw ValueError(where + ": singular matrix (determinant " + formatNumber(det) + ", " +
                         formatNumber(volume > 0.0 ? std::abs(det) / volume : 0.0) +
                         " of the volume its axes' lengths span): expected an invertible rigid or affine transform");
    }
}

openvdb::Mat4d pointsToLps(WorldFrame frame)
{
    // F = diag(-1, -1, 1, 1) maps RAS to LPS and back.
    openvdb::Mat4d f = openvdb::Mat4d::identity();
    if (frame == WorldFrame::RAS) f(0, 0) = f(1, 1) = -1.0;
    return f;
}

openvdb::Mat4d toLps(const openvdb::Mat4d& m, WorldFrame frame)
{
    if (frame == WorldFrame::LPS) return m;
    const openvdb::Mat4d f = pointsToLps(frame);
    return f * m * f;  // M_lps = F * M_ras * F
}

} // namespace sparse
