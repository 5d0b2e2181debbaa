/// @file raycast/Volume.h
/// @brief What the raycaster's sample loops read of one modality: its bricks, the cells
/// worth sampling and the spans of the leaves that hold them; and the cursor that finds a
/// sample's cell in them.
#pragma once

#include "Bricks.h"
#include "Spans.h"

#include <sparse/Modality.h>
#include <sparse/ModelStore.h>
#include <sparse/Sampling.h>
#include <sparse/pipeline/Clip.h>
#include <sparse/pipeline/Lanes.h>

#include <openvdb/openvdb.h>

#include <functional>
#include <limits>
#include <memory>
#include <vector>

namespace sparse::raycast::detail {

/// What the sample loop reads of one modality, scalar or label: bricks, the cells worth
/// sampling and the spans of the leaves that hold them.
struct VolumeBase
{
    /// Value (scalars) or label id (labels) and world gradient in padded bricks, and per
    /// brick the cells worth sampling (where a sample can be visible).
    std::unique_ptr<Bricks> bricks;
    std::vector<Bricks::CellMask> visible;
    openvdb::Mat4d indexToWorld;  ///< column convention
    double finestVoxel = 1.0;     ///< the smallest of the three voxel sides (mm)
    ModelKey storeKey;            ///< the bricks' key in a model store (empty: none was given)
    openvdb::CoordBBox field;     ///< the scanned box (index space; Modality::indexBBox())
    /// Where the grid has data (Modality::fieldOfView()): no cell outside it is visible.
    openvdb::CoordBBox dataField = kWholeIndexSpace;
    Spans spans;  ///< of the leaves holding visible cells

protected:
    /// @brief Sample only the cells of @a masks (per brick) inside the field of view, in the
    /// leaves that @a clips do not cut away; false if there are none.
    bool setVisible(std::vector<Bricks::CellMask> masks, const pipeline::Clipping& clips);
    pipeline::Clipping mClips;  ///< of the current spans
};

/// @brief Everything about one modality that does not change with the camera. GridT:
/// FloatGrid (scalars) or Int32Grid (labels).
template<typename GridT>
struct Volume : VolumeBase
{
    typename GridT::ConstPtr grid;      ///< the modality's grid, in its own transform

    /// The grid's bricks are read from @a store when it holds them, else built (and stored).
    Volume(typename GridT::ConstPtr g, const openvdb::CoordBBox& fieldBox, ModelStore* store = nullptr);

    /// @brief Scalar grids: restrict sampling to where a sample can reach @a threshold
    /// (empty-space leaping inside the active region: for a transfer function, whatever lies
    /// below its first opaque value is empty). A cell is sampled when the largest of its
    /// eight corners reaches the threshold. -inf: every cell near an active voxel. Leaves
    /// that @a clips cut away are not sampled.
    /// @return false if nothing is left to sample.
    /// The cells come from @a store when it holds them for this grid and threshold (and go
    /// there when built).
    bool setSpanThreshold(double threshold, const pipeline::Clipping& clips = {}, ModelStore* store = nullptr);

    /// @brief Surfaces (level sets): sample only the cells the zero crossing passes through
    /// (pipeline/Surface.h), in the leaves @a clips keep.
    /// @return false if nothing is left to sample.
    bool setCrossings(const pipeline::Clipping& clips = {}, ModelStore* store = nullptr);

    /// Label grids: sample only the cells with a corner whose id is @a visible, in the
    /// leaves @a clips keep.
    /// @return false if nothing is left to sample.
    bool setVisibleLabels(const std::function<bool(int)>& isVisible, const pipeline::Clipping& clips = {},
                          ModelStore* store = nullptr);

private:
    double mThreshold = std::numeric_limits<double>::quiet_NaN();  ///< of the current spans (NaN: crossings or none)
    bool mCrossings = false;                                        ///< the current spans are setCrossings()'s
    std::vector<char> mVisibleIds;                                  ///< of the current spans
};

using ScalarVolume = Volume<openvdb::FloatGrid>;
using LabelVolume = Volume<openvdb::Int32Grid>;

/// @brief The leaves, in the index space of @a common, that may hold a visible cell of one of
/// @a inputs: each input's span leaves mapped there conservatively (the box around the
/// mapped corners of the leaf's cells). One intersector then finds the spans of all inputs
/// at once; the sample loop still tests each input's own cells.
openvdb::BoolGrid::Ptr unionLeaves(const std::vector<const VolumeBase*>& inputs, const VolumeBase& common);

enum class CellState { kNoLeaf, kOff, kOn };

/// A sample position split into its cell and the fractions inside it. Single precision:
/// index coordinates stay far below 2^24, and float floors and products are cheaper in the
/// sample loop.
struct Cell
{
    openvdb::Coord c;
    float fx = 0, fy = 0, fz = 0;
    Cell() = default;
    explicit Cell(const openvdb::Vec3s& p)
    {
        const int x = floorToInt(p.x()), y = floorToInt(p.y()), z = floorToInt(p.z());
        c = openvdb::Coord{x, y, z};
        fx = p.x() - float(x);
        fy = p.y() - float(y);
        fz = p.z() - float(z);
    }
};

/// Finds the brick and visibility of a cell, with the current brick cached, and whether
/// that brick lies wholly inside a field of view (its cells need no test of their own).
class BrickCursor
{
public:
    /// @a field: the voxels with data (VolumeBase::dataField); its cells have their origin
    /// in [min, max - 1].
    BrickCursor(const Bricks& bricks, const std::vector<Bricks::CellMask>& visible, const openvdb::CoordBBox& field = kWholeIndexSpace)
        : mBricks(&bricks), mVisible(&visible), mFieldCells(field.min(), field.max() - openvdb::Coord(1)) {}

    SPARSE_INLINE CellState state(const openvdb::Coord& c)
    {
        const openvdb::Coord origin = c & ~7;
        if (origin != mOrigin || !mValid) {
            mBrick = mBricks->find(c);
            if (mBrick) mMask = &(*mVisible)[mBricks->indexOf(mBrick)];
            mOrigin = origin;
            mValid = true;
            mInField = mBrick && mFieldCells.isInside(openvdb::CoordBBox(origin, origin.offsetBy(7)));
        }
        if (!mBrick) return CellState::kNoLeaf;
        return mMask->isOn(openvdb::Index(((c.x() & 7) << 6) | ((c.y() & 7) << 3) | (c.z() & 7))) ? CellState::kOn
                                                                                                 : CellState::kOff;
    }
    const openvdb::Coord& origin() const { return mOrigin; }
    /// Whether every cell of the brick of the last state() call is in the field of view
    /// (false where there is no brick).
    bool brickInField() const { return mInField; }

    /// (gradient, value) in the cell of the last state() call (not kNoLeaf).
    SPARSE_INLINE openvdb::Vec4s trilinear(const openvdb::Coord& c, float fx, float fy, float fz) const
    {
        return mBricks->trilinear(*mBrick, c.x() & 7, c.y() & 7, c.z() & 7, fx, fy, fz);
    }

    /// The brick and visible cells of the last state() call (not kNoLeaf).
    const Bricks::Brick& brick() const { return *mBrick; }
    const Bricks::CellMask& visible() const { return *mMask; }

    /// Index of the brick of the last state() call (not kNoLeaf).
    size_t index() const { return mBricks->indexOf(mBrick); }

    /// The value at the origin voxel of cell @a c of the last state() call (not kNoLeaf).
    float originValue(const openvdb::Coord& c) const
    {
        return mBricks->value(mBrick->voxels[((c.x() & 7) * Bricks::kSide + (c.y() & 7)) * Bricks::kSide + (c.z() & 7)]);
    }

    /// Label bricks: the nearest id in the cell of the last state() call (not kNoLeaf).
    int nearestLabel(const openvdb::Coord& c, float fx, float fy, float fz) const
    {
        return mBricks->nearestLabel(*mBrick, c.x() & 7, c.y() & 7, c.z() & 7, fx, fy, fz);
    }

    /// @brief A look aside at cell @a at: its (gradient, value), or @a empty where it has no
    /// brick, and with @a label its nearest label id (@a emptyLabel without a brick); the
    /// cursor is then put back on cell @a current (the last state() call's).
    openvdb::Vec4s peek(const Cell& at, const openvdb::Coord& current, const openvdb::Vec4s& empty, int* label = nullptr,
                        int emptyLabel = 0)
    {
        openvdb::Vec4s v = empty;
        if (label) *label = emptyLabel;
        if (state(at.c) != CellState::kNoLeaf) {
            v = trilinear(at.c, at.fx, at.fy, at.fz);
            if (label) *label = nearestLabel(at.c, at.fx, at.fy, at.fz);
        }
        state(current);
        return v;
    }

private:
    const Bricks* mBricks;
    const std::vector<Bricks::CellMask>* mVisible;
    const Bricks::Brick* mBrick = nullptr;
    const Bricks::CellMask* mMask = nullptr;
    openvdb::Coord mOrigin{0};
    bool mValid = false;
    openvdb::CoordBBox mFieldCells;
    bool mInField = false;
};

} // namespace sparse::raycast::detail
