/// @file Framing.h
/// @brief resolveCamera() with each input's visible box supplied by the caller: a renderer
/// that keeps boxes (in a model store) does not scan the grids again for the fit.
#pragma once

#include <sparse/Scene.h>

#include <functional>
#include <string>

namespace sparse {

/// @brief The world box visibleWorldBBox() takes for one input of modality @a m: @a compute()
/// finds it; a hook may instead return the box it kept for the same grid content and @a key,
/// which names everything else the box depends on (the visibility threshold or labels, the
/// channel, the field of view, a surface).
using VisibleBoxHook =
    std::function<openvdb::BBoxd(const Modality& m, const std::string& key, const std::function<openvdb::BBoxd()>& compute)>;

/// resolveCamera(scene, study) with the visible boxes through @a hook (none: computed).
Camera resolveCamera(const Scene& scene, const Study& study, const VisibleBoxHook& hook);

} // namespace sparse
