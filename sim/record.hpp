#pragma once
// Rendering a whole rig into a recording folder (core/recording.hpp): frames, manifest,
// ground truth and the scene.
#include <string>

#include "core/progress.hpp"
#include "core/recording.hpp"
#include "sim/render.hpp"

namespace scanpipe::sim {

// The rig's calibration in OpenCV's conventions, as the manifest records it.
Manifest rig_manifest(const Rig& rig);

// Renders every view and writes DIR (created if missing), its frames in `frames`' files.
// Returns the manifest written.
Manifest render_recording(const Renderer& renderer, const std::string& dir, const Progress& progress = {},
                          FrameFormat frames = FrameFormat::png);

// One view's ground truth as an organized cloud: the points the camera sees, with
// normals, source pixels, and extras proj_u, proj_v (projector pixel) and lit (0/1).
PointCloud truth_cloud(const ViewGeometry& g);

}  // namespace scanpipe::sim
