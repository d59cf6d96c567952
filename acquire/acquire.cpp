#include "acquire/acquire.hpp"

#include <arv.h>

#include <filesystem>

#include <fmt/format.h>

#include "core/error.hpp"

namespace scanpipe {

ReplaySource::ReplaySource(const std::string& recording, std::size_t view)
    : dir_(recording), manifest_(read_manifest(recording)), view_(view) {
  if (view_ >= manifest_.views.size())
    throw Error(recording, "view", fmt::format("{} is not a view of the recording ({} views)", view, manifest_.views.size()));
}

Frame ReplaySource::next() {
  const auto& frames = manifest_.views[view_].frames;
  if (next_ >= frames.size()) throw Error(dir_, fmt::format("view {}", view_), "no more frames");
  Frame f;
  f.index = next_;
  f.pixels = read_recorded_frame(dir_, manifest_, view_, next_);
  f.width = manifest_.camera.width;
  f.height = manifest_.camera.height;
  ++next_;
  return f;
}

struct GigeSource::Handles {
  ArvCamera* camera = nullptr;
  ArvStream* stream = nullptr;
  ~Handles() {
    if (camera && stream) arv_camera_stop_acquisition(camera, nullptr);
    if (stream) g_object_unref(stream);
    if (camera) g_object_unref(camera);
  }
};

namespace {
void check(GError*& e, const std::string& address, const char* what) {
  if (!e) return;
  const std::string msg = e->message;
  g_error_free(e);
  e = nullptr;
  throw Error("", "camera " + address, fmt::format("{}: {}", what, msg));
}
}  // namespace

GigeSource::GigeSource(const GigeOptions& o) : opt_(o), h_(std::make_unique<Handles>()) {
  GError* e = nullptr;
  GInetAddress* addr = g_inet_address_new_from_string(o.address.c_str());
  if (!addr) throw Error("", "address", fmt::format("'{}' is not an IP address", o.address));
  ArvDevice* device = arv_gv_device_new(addr, addr, &e);
  g_object_unref(addr);
  check(e, o.address, "cannot open the GigE Vision device");
  h_->camera = arv_camera_new_with_device(device, &e);
  check(e, o.address, "not a camera");
  const char* serial = arv_camera_get_device_serial_number(h_->camera, &e);
  check(e, o.address, "no serial number");
  serial_ = serial ? serial : "";
  // Two fakes on one address answer as one: the serial tells which one we reached.
  if (!o.expected_serial.empty() && serial_ != o.expected_serial)
    throw Error("", "camera " + o.address, fmt::format("serial {} answered, {} was expected", serial_, o.expected_serial));
  gint x = 0, y = 0;
  arv_camera_get_region(h_->camera, &x, &y, &width_, &height_, &e);
  check(e, o.address, "no image region");
  arv_camera_set_trigger(h_->camera, "Software", &e);
  check(e, o.address, "no software trigger");
  const guint payload = arv_camera_get_payload(h_->camera, &e);
  check(e, o.address, "no payload size");
  h_->stream = arv_camera_create_stream(h_->camera, nullptr, nullptr, &e);
  check(e, o.address, "cannot open a stream");
  // Under load a frame can take long: keep incomplete frames a second before dropping them.
  if (g_object_class_find_property(G_OBJECT_GET_CLASS(h_->stream), "frame-retention"))
    g_object_set(h_->stream, "frame-retention", static_cast<guint>(1000000), nullptr);
  for (int i = 0; i < o.buffers; ++i) arv_stream_push_buffer(h_->stream, arv_buffer_new(payload, nullptr));
  arv_camera_start_acquisition(h_->camera, &e);
  check(e, o.address, "cannot start acquisition");
}

GigeSource::~GigeSource() = default;

Frame GigeSource::next() {
  GError* e = nullptr;
  for (int attempt = 0; attempt <= opt_.retries; ++attempt) {
    if (attempt) ++retriggers_;
    // One trigger, then wait for its frame: back-to-back triggers merge into one frame.
    arv_camera_software_trigger(h_->camera, &e);
    check(e, opt_.address, "trigger failed");
    ArvBuffer* buf = arv_stream_timeout_pop_buffer(h_->stream, static_cast<guint64>(opt_.timeout_ms) * 1000);
    if (!buf) continue;
    if (arv_buffer_get_status(buf) != ARV_BUFFER_STATUS_SUCCESS) {
      arv_stream_push_buffer(h_->stream, buf);
      continue;
    }
    size_t size = 0;
    const auto* data = static_cast<const std::uint8_t*>(arv_buffer_get_data(buf, &size));
    Frame f;
    f.width = width_;
    f.height = height_;
    f.index = next_++;
    const std::size_t n = static_cast<std::size_t>(width_) * static_cast<std::size_t>(height_);
    f.pixels.resize(n);
    const bool wide = size >= 2 * n;
    for (std::size_t i = 0; i < n; ++i)
      f.pixels[i] = wide ? static_cast<std::uint16_t>(data[2 * i] | (data[2 * i + 1] << 8)) : (i < size ? data[i] : 0);
    arv_stream_push_buffer(h_->stream, buf);
    return f;
  }
  throw Error("", "camera " + opt_.address, fmt::format("no frame after {} triggers", opt_.retries + 1));
}

}  // namespace scanpipe
