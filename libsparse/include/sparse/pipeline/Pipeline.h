/// @file pipeline/Pipeline.h
/// @brief The per-sample pipeline every renderer shares (DESIGN.md sections 4 and 6): a
/// renderer decides where samples are and in which order they are composited; how a sample
/// is resolved, classified, fused and shaded comes from here.
///
/// | stage | header |
/// |---|---|
/// | resolved inputs (windows, empty values, visibility, classifiers) | Inputs.h |
/// | the sample record, per-frame stage constants | Sample.h |
/// | classification | ResolvedInput::classify() (Inputs.h) |
/// | classification and weights of a fused sample (post-classification) | Classify.h |
/// | fusion, fuseSample<Mode> | Fuse.h |
/// | shading, step opacity (scalar and SIMD lanes) | Shading.h, Lanes.h |
/// | compositors, image blending | Composite.h |
/// | surfaces: crossings of a level set, their colour and opacity | Surface.h |
/// | where a ray's samples start (the per-pixel jitter) | Jitter.h |
#pragma once

#include <sparse/pipeline/Classify.h>
#include <sparse/pipeline/Composite.h>
#include <sparse/pipeline/Fuse.h>
#include <sparse/pipeline/Inputs.h>
#include <sparse/pipeline/Jitter.h>
#include <sparse/pipeline/Sample.h>
#include <sparse/pipeline/Shading.h>
#include <sparse/pipeline/Surface.h>
