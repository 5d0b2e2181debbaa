/// @file Registration.h
/// @brief Registration matrices: 4x4 world-to-world transforms (rigid or affine) that
/// are composed onto a modality's index-to-world transform at conversion.
#pragma once

#include <openvdb/openvdb.h>

#include <string>

namespace sparse {

/// The world frame a registration matrix was written in.
enum class WorldFrame {
    LPS, ///< DICOM/ITK scanner frame, sparse's own world frame
    RAS  ///< NIfTI/nibabel/FSL frame (x and y negated with respect to LPS)
};

/// @brief Parse "lps" or "ras" (case-insensitive). @throw ValueError otherwise.
WorldFrame parseWorldFrame(const std::string& text);

/// @brief Read a 4x4 matrix from a text file: 16 numbers, row by row, in the column-vector
/// convention (translation in the last column), separated by white space or commas;
/// lines starting with '#' are comments.
/// @throw IoError if unreadable; FormatError naming the file, the token and its position
/// if the text is not 16 numbers.
openvdb::Mat4d readMatrixFile(const std::string& path);

/// @brief Check that @a m is a usable world-to-world transform: finite, last row
/// (0, 0, 0, 1) and non-singular. @a where names the matrix in the error message.
/// @throw ValueError stating what is wrong, with the determinant for a singular matrix.
void validateRegistration(const openvdb::Mat4d& m, const std::string& where);

/// @brief Express a world-to-world matrix given in @a frame in sparse's LPS world frame.
openvdb::Mat4d toLps(const openvdb::Mat4d& m, WorldFrame frame);

/// The map of points given in @a frame to sparse's LPS world frame (RAS: x and y negated).
openvdb::Mat4d pointsToLps(WorldFrame frame);

} // namespace sparse
