#include "acquire/sequencer.hpp"

#include <chrono>

#include <fmt/format.h>

#include "core/error.hpp"
#include "core/stopwatch.hpp"

namespace scanpipe {

std::vector<std::vector<std::uint8_t>> projector_images(const PatternSet& patterns) {
  std::vector<std::vector<std::uint8_t>> out;
  for (const PatternFrame& f : pattern_frames(patterns)) out.push_back(pattern_image(patterns, f));
  return out;
}

namespace {
// A frame that is not the one its trigger asked for would decode into a wrong cloud
// without any other sign: refuse it by name.
void check_belongs(const FrameSource& source, const Frame& f, const Frame* previous, std::size_t view, std::size_t pattern) {
  const std::string where = fmt::format("view {} pattern {}", view, pattern);
  if (f.view != view || f.pattern != pattern)
    throw Error("", source.name(), fmt::format("{}: the frame came back as view {} pattern {}", where, f.view, f.pattern));
  if (!previous) return;
  if (f.frame_id && f.frame_id == previous->frame_id)
    throw Error("", source.name(), fmt::format("{}: frame id {} again (the previous pattern's frame)", where, f.frame_id));
  if (f.camera_timestamp_ns && f.camera_timestamp_ns <= previous->camera_timestamp_ns)
    throw Error("", source.name(), fmt::format("{}: the camera's timestamp did not advance", where));
}
}  // namespace

namespace {
// One view with the projector already loaded with `count` patterns.
ViewCapture run_view(FrameSource& source, PatternProjector& projector, std::size_t count, std::size_t view, const FrameSink& sink) {
  const auto t0 = SteadyClock::now();
  const bool software = !projector.hardware_trigger();
  Frame previous;
  for (std::size_t i = 0; i < count; ++i) {
    // A projector running its own sequence is started once and triggers the camera itself.
    if (software || i == 0) projector.show(i);
    Frame f = source.capture(view, i, software);
    check_belongs(source, f, i ? &previous : nullptr, view, i);
    previous.frame_id = f.frame_id;
    previous.camera_timestamp_ns = f.camera_timestamp_ns;
    sink(std::move(f));
  }
  projector.stop();
  ViewCapture c;
  c.view = view;
  c.frames = count;
  c.seconds = seconds_since(t0);
  c.stats = source.stats();
  return c;
}

// The projector loaded with the pattern images, when it shows them; returns their number.
// Rendering them took about 0.2 s of a replay's start, for a projector that ignored them.
std::size_t load_patterns(PatternProjector& projector, const PatternSet& patterns) {
  if (!projector.shows_images()) return pattern_frames(patterns).size();
  const auto images = projector_images(patterns);
  projector.load(images, patterns.width, patterns.height);
  return images.size();
}
}  // namespace

ViewCapture capture_view(FrameSource& source, PatternProjector& projector, const PatternSet& patterns, std::size_t view, const FrameSink& sink) {
  return run_view(source, projector, load_patterns(projector, patterns), view, sink);
}

std::vector<ViewCapture> capture_views(FrameSource& source, PatternProjector& projector, const PatternSet& patterns,
                                       const std::vector<std::size_t>& views, const Positioner& position, const FrameSink& sink,
                                       const std::function<void(const ViewCapture&)>& view_done) {
  // The pattern images and the projector's sequence are the same for every view: once.
  const std::size_t count = load_patterns(projector, patterns);
  std::vector<ViewCapture> out;
  for (std::size_t v : views) {
    if (position) position(v);
    out.push_back(run_view(source, projector, count, v, sink));
    if (view_done) view_done(out.back());
  }
  return out;
}

}  // namespace scanpipe
