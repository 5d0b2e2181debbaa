/// @file Study.h
/// @brief A study: the ordered set of modalities of one region in one world frame, stored
/// as one multi-grid .vdb file.
#pragma once

#include <sparse/Modality.h>
#include <sparse/io/OutputFile.h>

#include <string>
#include <vector>

namespace sparse {

/// @brief An ordered set of uniquely named modalities sharing one world frame (LPS, mm).
///
/// Thread safety: const members may be called concurrently; mutators may not.
class Study
{
public:
    /// @brief Load every grid of a .vdb file as a modality, in file order.
    /// The file's structure is checked before OpenVDB reads it (io::checkVdbStructure) and
    /// every grid's contents after (Modality::validateContents).
    /// @throw IoError if the file is missing or unreadable; FormatError if it is not a whole
    /// VDB file, holds no grids, a grid of an unsupported type, non-finite values or an
    /// unusable transform.
    static Study load(const std::string& path);

    /// @brief Write the study as one .vdb file through an io::OutputFile: checked, synced,
    /// locked and moved into place atomically. Nothing is left behind on failure.
    /// @throw IoError if @a path exists and @a overwrite is false, is not a regular file,
    /// is being written by another process, or on a write error; ValueError if the study
    /// is empty or a modality would not load back (Modality::validateContents).
    void save(const std::string& path, bool overwrite = false) const;
    /// Write to (and commit) an output claimed earlier, e.g. at the start of a tool's run.
    void save(io::OutputFile& out) const;

    size_t size() const { return mModalities.size(); }
    bool empty() const { return mModalities.empty(); }
    const Modality& operator[](size_t i) const { return mModalities[i]; }
    Modality& operator[](size_t i) { return mModalities[i]; }
    const std::vector<Modality>& modalities() const { return mModalities; }

    /// The modality called @a name, or null.
    const Modality* find(const std::string& name) const;
    /// @throw KeyError naming @a name and listing the modalities there are.
    const Modality& at(const std::string& name) const;
    std::vector<std::string> names() const;

    /// @brief Append a modality. @throw ValueError if the name is taken or it is empty.
    void add(Modality modality);
    /// @brief Replace the modality of the same name in place (its position is kept).
    /// @throw KeyError if there is none.
    void replace(Modality modality);
    /// @brief Remove the modality called @a name. @throw KeyError if there is none.
    void remove(const std::string& name);

    /// World-space box bounding every modality's worldBBox().
    openvdb::BBoxd worldBBox() const;
    /// Sum of the modalities' in-memory sizes in bytes.
    openvdb::Index64 memoryBytes() const;

private:
    std::vector<Modality> mModalities;
};

/// @brief How two modalities overlap in world space.
struct Overlap
{
    /// Volume (mm^3) of the intersection of the two world bounding boxes.
    double bboxVolume = 0.0;
    /// That volume as a fraction of each modality's own world bounding box volume.
    double bboxFractionA = 0.0, bboxFractionB = 0.0;
    /// Fraction of A's active voxels whose centres lie inside B's scanned field of view,
    /// and fraction that land on an active voxel of B (and the converse for B).
    double activeInFieldA = 0.0, activeOnActiveA = 0.0;
    double activeInFieldB = 0.0, activeOnActiveB = 0.0;
};

/// @brief Measure the world-space overlap of two modalities. Active-voxel fractions are
/// computed on at most @a maxSamples active voxels of each (a fixed stride over the active
/// voxels, so the result is deterministic).
Overlap computeOverlap(const Modality& a, const Modality& b, size_t maxSamples = 1u << 20);

} // namespace sparse
