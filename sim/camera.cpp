#include "sim/camera.hpp"

#include <arv.h>

#include <cstring>
#include <mutex>

#include <fmt/format.h>

#include "core/error.hpp"

namespace scanpipe::sim {

struct FakeCameraServer::State {
  const Renderer* renderer = nullptr;
  ArvGvFakeCamera* gv = nullptr;
  mutable std::mutex mutex;
  std::size_t view = 0, next = 0, served = 0;
  bool advance = true;  // no projector attached: each trigger moves to the next pattern
  std::vector<std::vector<std::uint16_t>> frames;
};

namespace {
// Runs on the fake camera's own thread: copy the next pattern frame into the buffer.
void fill(ArvBuffer* buffer, void* data, guint32 /*exposure_us*/, guint32 /*gain*/, ArvPixelFormat format) {
  auto* s = static_cast<FakeCameraServer::State*>(data);
  std::lock_guard lock(s->mutex);
  if (s->frames.empty()) return;
  auto* out = static_cast<std::uint8_t*>(const_cast<void*>(arv_buffer_get_data(buffer, nullptr)));
  const auto& img = s->frames[s->next];
  // Neither the buffer's image size nor its data size is set when the callback runs: the
  // frame is the size written into the fake's Width/Height registers, the rig's.
  const std::size_t W = static_cast<std::size_t>(s->renderer->rig().camera.width);
  const std::size_t H = static_cast<std::size_t>(s->renderer->rig().camera.height);
  const bool wide = format == ARV_PIXEL_FORMAT_MONO_16;
  const std::size_t w = W, h = H, size = W * H * (wide ? 2 : 1);
  for (std::size_t y = 0; y < h; ++y)
    for (std::size_t x = 0; x < w; ++x) {
      const std::uint16_t v = x < W && y * W + x < img.size() ? img[y * W + x] : 0;
      const std::size_t k = y * w + x;
      if (wide) {
        if (2 * k + 1 < size) {
          out[2 * k] = static_cast<std::uint8_t>(v & 0xff);  // little endian
          out[2 * k + 1] = static_cast<std::uint8_t>(v >> 8);
        }
      } else if (k < size) {
        out[k] = static_cast<std::uint8_t>(std::min<std::uint16_t>(v, 255));
      }
    }
  if (s->advance) s->next = (s->next + 1) % s->frames.size();
  ++s->served;
}
}  // namespace

FakeCameraServer::FakeCameraServer(const Renderer& renderer, const std::string& address, const std::string& serial)
    : serial_(serial), state_(std::make_unique<State>()) {
  state_->renderer = &renderer;
  select_view(0);
  state_->gv = arv_gv_fake_camera_new(address.c_str(), serial.c_str());
  if (!state_->gv || !arv_gv_fake_camera_is_running(state_->gv)) {
    if (state_->gv) g_object_unref(state_->gv);
    throw Error("", "address " + address, "the GigE Vision fake camera could not start there");
  }
  ArvFakeCamera* fake = arv_gv_fake_camera_get_fake_camera(state_->gv);
  const auto& c = renderer.rig().camera;
  arv_fake_camera_write_register(fake, ARV_FAKE_CAMERA_REGISTER_WIDTH, static_cast<guint32>(c.width));
  arv_fake_camera_write_register(fake, ARV_FAKE_CAMERA_REGISTER_HEIGHT, static_cast<guint32>(c.height));
  arv_fake_camera_set_trigger_frequency(fake, 200.0);  // trigger polling: ~15 ms latency
  arv_fake_camera_set_fill_pattern(fake, fill, state_.get());
}

FakeCameraServer::~FakeCameraServer() {
  if (state_->gv) g_object_unref(state_->gv);
}

void FakeCameraServer::select_view(std::size_t view) {
  const Renderer& r = *state_->renderer;
  if (view >= view_count(r.rig()))
    throw Error("", "view", fmt::format("{} is not a view of the rig (it has {})", view, view_count(r.rig())));
  const ViewGeometry g = r.geometry(view);
  const auto patterns = pattern_frames(r.rig().patterns);
  std::vector<std::vector<std::uint16_t>> frames;
  for (std::size_t f = 0; f < patterns.size(); ++f) frames.push_back(r.shade(g, patterns[f], view, f));
  std::lock_guard lock(state_->mutex);
  state_->frames = std::move(frames);
  state_->view = view;
  state_->next = 0;
}

void FakeCameraServer::show_pattern(std::size_t pattern) {
  std::lock_guard lock(state_->mutex);
  if (pattern >= state_->frames.size())
    throw Error("", "pattern", fmt::format("{} is not a pattern of the rig (it has {})", pattern, state_->frames.size()));
  state_->next = pattern;
  state_->advance = false;
}

void SimProjector::load(const std::vector<std::vector<std::uint8_t>>& images, int /*width*/, int /*height*/) {
  if (images.size() != server_.frames_per_view())
    throw Error("", name(), fmt::format("{} patterns to show, the rig's pattern set has {}", images.size(), server_.frames_per_view()));
}

std::size_t FakeCameraServer::view() const {
  std::lock_guard lock(state_->mutex);
  return state_->view;
}
std::size_t FakeCameraServer::frames_per_view() const {
  std::lock_guard lock(state_->mutex);
  return state_->frames.size();
}
std::size_t FakeCameraServer::frames_served() const {
  std::lock_guard lock(state_->mutex);
  return state_->served;
}
std::vector<std::uint16_t> FakeCameraServer::frame(std::size_t i) const {
  std::lock_guard lock(state_->mutex);
  return state_->frames.at(i);
}

}  // namespace scanpipe::sim
