#pragma once
// The capture sequence, one for every rig: for each pattern of a view, show it, trigger
// the camera, receive exactly that frame, hand it on at once (so decoding can start
// before the view is complete), go on. A turntable run repeats it per view, moving the
// table (or the simulator's scene) between views. Any FrameSource with any
// PatternProjector: an Aravis camera with a window or DLP projector, the simulator, a
// recording.
#include <functional>
#include <vector>

#include "core/acquisition.hpp"
#include "core/patterns.hpp"

namespace scanpipe {

struct ViewCapture {
  std::size_t view = 0;
  std::size_t frames = 0;
  double seconds = 0;
  StreamStats stats;  // the source's counters after the view
};

using FrameSink = std::function<void(Frame&&)>;
using Positioner = std::function<void(std::size_t view)>;  // brings view `view` before the camera

// The projector's images for a pattern set: one 8-bit image per frame, projection order.
std::vector<std::vector<std::uint8_t>> projector_images(const PatternSet& patterns);

// Captures every pattern of one view. Throws Error when the source fails (frames already
// handed to `sink` stay handed) or a frame does not belong to its trigger: another view or
// pattern, or a frame id or camera timestamp that does not advance.
ViewCapture capture_view(FrameSource& source, PatternProjector& projector, const PatternSet& patterns, std::size_t view, const FrameSink& sink);

// A run of views: loads the projector once, then positions and captures each view;
// `view_done` is called after each complete view (a recorder writes its manifest there).
std::vector<ViewCapture> capture_views(FrameSource& source, PatternProjector& projector, const PatternSet& patterns,
                                       const std::vector<std::size_t>& views, const Positioner& position, const FrameSink& sink,
                                       const std::function<void(const ViewCapture&)>& view_done = {});

}  // namespace scanpipe
