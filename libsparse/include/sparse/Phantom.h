/// @file Phantom.h
/// @brief An analytic multimodal head phantom, so tests and demos need no downloaded data.
#pragma once

#include <sparse/Study.h>

namespace sparse {

/// @brief Parameters of the phantom. World frame LPS, millimetres, centred on @c centre.
struct PhantomOptions
{
    /// Scale of every voxel size (1 = the default resolutions below; 2 = half as many voxels
    /// per axis). Useful to make tiny studies for fast tests.
    double voxelScale = 1.0;
    openvdb::Vec3d centre{0.0, 0.0, 0.0};

    /// @throw ValueError if voxelScale is not positive and finite.
    void validate() const;
};

/// @brief The analytic fields the phantom samples, in world space (LPS mm). The head is an
/// ellipsoid with semi-axes (70, 85, 75) mm around the centre: skin, a 7 mm bone shell,
/// CSF, grey matter, white matter; a PET-like hot spot in the right frontal lobe.
namespace phantom {
/// Semi-axes (mm) of the head ellipsoid.
openvdb::Vec3d headSemiAxes();
/// CT number (HU): air -1000, soft tissue 40, bone 1200, CSF 10, brain 35.
float ctValue(const openvdb::Vec3d& world, const PhantomOptions& options = {});
/// T1-weighted MR intensity (0..255): air 0, skin 140, bone 20, CSF 30, grey 110, white 190.
float mrValue(const openvdb::Vec3d& world, const PhantomOptions& options = {});
/// PET-like uptake (0..1): 0 outside the brain, 0.2 in grey matter, a Gaussian hot spot.
float petValue(const openvdb::Vec3d& world, const PhantomOptions& options = {});
/// Labels: 0 outside the brain, 1 left hemisphere, 2 right hemisphere, 3 hot-spot region.
int labelValue(const openvdb::Vec3d& world, const PhantomOptions& options = {});
} // namespace phantom

/// @brief Build the phantom study: four modalities at different resolutions, two of them
/// under rotated transforms, all in one world frame:
///  - "CT"   FloatGrid, 1.25 mm, axis-aligned, background -1000 HU (air inactive);
///  - "MR"   FloatGrid, 1.0 mm, rotated 12 deg about z and 6 deg about x;
///  - "PET"  FloatGrid, 3.0 mm x 3.0 mm x 2.5 mm, rotated 20 deg about y, background 0;
///  - "labels" Int32Grid, 2.0 mm, axis-aligned, background 0.
/// Voxel sizes are multiplied by options.voxelScale. Built in parallel with TBB.
Study makePhantom(const PhantomOptions& options = {});

} // namespace sparse
