#include "acquire/replay.hpp"

#include <fmt/format.h>

#include "core/error.hpp"

namespace scanpipe {

ReplaySource::ReplaySource(const std::string& recording) : dir_(recording), manifest_(read_manifest(recording)) {}

Frame ReplaySource::capture(std::size_t view, std::size_t pattern, bool /*trigger*/) {
  if (view >= manifest_.views.size())
    throw Error(dir_, "view", fmt::format("{} is not a view of the recording ({} views)", view, manifest_.views.size()));
  const auto& frames = manifest_.views[view].frames;
  if (pattern >= frames.size()) throw Error(dir_, fmt::format("view {}", view), fmt::format("no pattern {} (the view has {})", pattern, frames.size()));
  Frame f;
  f.view = view;
  f.pattern = pattern;
  f.pixels = read_recorded_frame(dir_, manifest_, view, pattern);
  f.width = manifest_.camera.width;
  f.height = manifest_.camera.height;
  f.frame_id = frames[pattern].frame_id;
  f.camera_timestamp_ns = frames[pattern].camera_timestamp_ns;
  f.host_time = frames[pattern].timestamp;
  f.attempts = frames[pattern].attempts;
  return f;
}

}  // namespace scanpipe
