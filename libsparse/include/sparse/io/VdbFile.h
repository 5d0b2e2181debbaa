/// @file io/VdbFile.h
/// @brief The checks and writes of .vdb files that OpenVDB's io::File leaves out.
#pragma once

#include <sparse/io/OutputFile.h>

#include <openvdb/openvdb.h>

#include <cstdint>
#include <istream>
#include <string>

namespace sparse::io {

/// @brief Check the structure of a .vdb file before OpenVDB reads it: its header, file
/// metadata and grid descriptors are whole, every length and offset lies inside the file,
/// and it holds at least one grid. So a truncated or corrupt file is refused with one
/// error instead of being read into unbounded memory or as an empty study.
/// @param size the file's size in bytes; @param where names the file in messages.
/// @throw FormatError naming what is wrong and where (byte offset).
void checkVdbStructure(std::istream& in, std::uint64_t size, const std::string& where);

/// Write @a grids and @a metadata to @a out as a .vdb file (OpenVDB's format, with grid
/// offsets), checking the stream. @throw IoError; call out.commit() after it.
void writeVdb(OutputFile& out, const openvdb::GridCPtrVec& grids, const openvdb::MetaMap& metadata);

} // namespace sparse::io
