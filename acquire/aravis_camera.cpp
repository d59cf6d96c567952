#include "acquire/aravis_camera.hpp"

#include <arv.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>

#include <fmt/format.h>
#include <fmt/ranges.h>

#include "acquire/gvcp.hpp"
#include "acquire/pixels.hpp"
#include "core/error.hpp"

namespace scanpipe {

struct AravisCamera::Handles {
  ArvCamera* camera = nullptr;
  ArvStream* stream = nullptr;
  std::string label = "camera";  // "camera SERIAL (ADDRESS)" once known
  std::string address;           // GigE Vision: the camera's IPv4 address
  std::atomic<bool> lost{false};  // Aravis's control-lost signal
  bool acquiring = false;
  bool gone = false;  // found gone: a stop command would only wait for Aravis's timeouts
  ~Handles() {
    if (camera && acquiring && !gone) arv_camera_stop_acquisition(camera, nullptr);
    if (stream) g_object_unref(stream);
    if (camera) g_object_unref(camera);
  }
};

namespace {

double now_s() { return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count(); }
std::int64_t real_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::system_clock::now().time_since_epoch()).count();
}

// GError to Error: names the camera and what was being done.
void check(GError*& e, const std::string& who, const std::string& what) {
  if (!e) return;
  const std::string msg = e->message;
  g_clear_error(&e);
  throw Error("", who, fmt::format("{}: {}", what, msg));
}

std::string str(const char* s) { return s ? s : ""; }

std::vector<std::string> strings(const char** list, guint n) {
  std::vector<std::string> out;
  for (guint i = 0; i < n; ++i) out.emplace_back(list[i]);
  g_free(list);
  return out;
}

bool differs(double requested, double accepted) { return std::abs(requested - accepted) > 1e-9 * std::max(1.0, std::abs(requested)); }

void on_control_lost(ArvDevice*, gpointer data) { static_cast<AravisCamera::Handles*>(data)->lost = true; }

bool is_ipv4(const std::string& s) {
  GInetAddress* a = g_inet_address_new_from_string(s.c_str());
  if (!a) return false;
  const bool v4 = g_inet_address_get_family(a) == G_SOCKET_FAMILY_IPV4;
  g_object_unref(a);
  return v4;
}

// An IP address is opened directly (discovery costs a second, and on these machines it
// also finds the fake camera's answer on the external interface: docs/aravis.md); an id or
// a serial number is looked up among the cameras discovery finds.
ArvCamera* open_camera(const std::string& device, std::string& address) {
  GError* e = nullptr;
  if (is_ipv4(device)) {
    GInetAddress* a = g_inet_address_new_from_string(device.c_str());
    ArvDevice* dev = arv_gv_device_new(a, a, &e);
    g_object_unref(a);
    check(e, "camera " + device, "cannot open the GigE Vision device");
    ArvCamera* cam = arv_camera_new_with_device(dev, &e);
    g_object_unref(dev);  // the camera holds its own reference
    check(e, "camera " + device, "not a camera");
    address = device;
    return cam;
  }
  std::vector<std::string> seen;
  for (const CameraInfo& c : list_cameras()) {
    seen.push_back(fmt::format("{} (serial {})", c.id, c.serial));
    if (c.id != device && c.serial != device) continue;
    ArvCamera* cam = arv_camera_new(c.id.c_str(), &e);
    check(e, "camera " + device, "cannot open it");
    address = c.protocol == "GigEVision" ? c.address : "";
    return cam;
  }
  throw Error("", "camera " + device,
              seen.empty() ? "no camera found (scanpipe cameras lists what Aravis sees)"
                           : fmt::format("no camera of that id or serial; found: {}", fmt::join(seen, ", ")));
}

}  // namespace

std::vector<CameraInfo> list_cameras() {
  arv_update_device_list();
  std::vector<CameraInfo> out;
  for (unsigned i = 0; i < arv_get_n_devices(); ++i)
    out.push_back({str(arv_get_device_id(i)), str(arv_get_device_vendor(i)), str(arv_get_device_model(i)), str(arv_get_device_serial_nbr(i)),
                   str(arv_get_device_address(i)), str(arv_get_device_protocol(i))});
  return out;
}

AravisCamera::AravisCamera(const CameraSettings& s, const std::string& expected_serial) : h_(std::make_unique<Handles>()) {
  GError* e = nullptr;
  h_->camera = open_camera(s.device, h_->address);
  CameraInfo& info = accepted_.camera;
  info.serial = str(arv_camera_get_device_serial_number(h_->camera, &e));
  check(e, "camera " + s.device, "no serial number");
  info.vendor = str(arv_camera_get_vendor_name(h_->camera, nullptr));
  info.model = str(arv_camera_get_model_name(h_->camera, nullptr));
  info.id = str(arv_camera_get_device_id(h_->camera, nullptr));
  info.address = h_->address;
  info.protocol = arv_camera_is_gv_device(h_->camera) ? "GigEVision" : arv_camera_is_uv_device(h_->camera) ? "USB3Vision" : "other";
  h_->label = h_->address.empty() ? fmt::format("camera {}", info.serial) : fmt::format("camera {} ({})", info.serial, h_->address);
  // Two cameras on one address answer as one: the serial tells which one we reached.
  if (!expected_serial.empty() && info.serial != expected_serial)
    throw Error("", "camera " + s.device, fmt::format("serial {} answered, {} was expected", info.serial, expected_serial));
  g_signal_connect(arv_camera_get_device(h_->camera), "control-lost", G_CALLBACK(on_control_lost), h_.get());
  configure(s);
  open_stream(s);
  opened_ = now_s();
}

AravisCamera::~AravisCamera() {
  if (h_->camera) g_signal_handlers_disconnect_by_data(arv_camera_get_device(h_->camera), h_.get());
}

std::string AravisCamera::name() const { return h_->label; }

// GenICam features depend on each other: the trigger and pixel format first, binning
// before the region (binning changes the region's bounds), the region before the packet
// size (the payload follows it).
void AravisCamera::configure(const CameraSettings& s) {
  GError* e = nullptr;
  ArvCamera* cam = h_->camera;
  const std::string& who = h_->label;
  auto& a = accepted_;
  auto report = [&](const char* feature, const std::string& req, const std::string& acc, bool adjusted) {
    a.settings.push_back({feature, req, acc, adjusted});
  };
  auto lacks = [&](const char* feature, const std::string& why) { throw Error("", who, fmt::format("{}: {}", feature, why)); };

  guint n = 0;
  const auto sources = strings(arv_camera_dup_available_trigger_sources(cam, &n, &e), n);
  check(e, who, "cannot list trigger sources");
  // Some cameras (Aravis's in-process fake among them) list no sources: then setting one
  // and reading it back is the test.
  if (!sources.empty() && std::find(sources.begin(), sources.end(), s.trigger) == sources.end())
    lacks("TriggerSource", fmt::format("the camera has no '{}'; it offers {}", s.trigger, fmt::join(sources, ", ")));
  if (s.trigger == "Software" && !arv_camera_is_software_trigger_supported(cam, nullptr)) lacks("TriggerSoftware", "not supported");
  arv_camera_set_trigger(cam, s.trigger.c_str(), &e);
  check(e, who, "TriggerSource");
  a.trigger = str(arv_camera_get_trigger_source(cam, nullptr));
  if (a.trigger != s.trigger) lacks("TriggerSource", fmt::format("set to '{}', the camera reads back '{}'", s.trigger, a.trigger));
  report("TriggerSource", s.trigger, a.trigger, false);

  if (!s.pixel_format.empty()) {
    // The camera's list can be short of what it takes (Aravis's fake lists two of its
    // seven): the write and its read-back decide; the list goes into the error.
    const auto formats = strings(arv_camera_dup_available_pixel_formats_as_strings(cam, &n, &e), n);
    g_clear_error(&e);
    arv_camera_set_pixel_format_from_string(cam, s.pixel_format.c_str(), &e);
    const bool refused = e != nullptr;
    g_clear_error(&e);
    a.pixel_format = str(arv_camera_get_pixel_format_as_string(cam, &e));
    check(e, who, "PixelFormat");
    if (refused || a.pixel_format != s.pixel_format)
      lacks("PixelFormat", fmt::format("the camera does not offer {}; it offers {}", s.pixel_format, fmt::join(formats, ", ")));
    report("PixelFormat", s.pixel_format, a.pixel_format, false);
  } else {
    a.pixel_format = str(arv_camera_get_pixel_format_as_string(cam, &e));
    check(e, who, "PixelFormat");
  }
  if (!is_supported_pixel_format(a.pixel_format)) lacks("PixelFormat", fmt::format("{} is not a monochrome format scanpipe reads", a.pixel_format));
  a.bit_depth = pixel_layout(a.pixel_format).bit_depth;

  if (s.binning) {
    if (!arv_camera_is_binning_available(cam, nullptr)) lacks("BinningHorizontal", "the camera has no binning");
    arv_camera_set_binning(cam, *s.binning, *s.binning, &e);
    check(e, who, "Binning");
  }
  if (arv_camera_is_binning_available(cam, nullptr)) {
    gint bx = 1, by = 1;
    arv_camera_get_binning(cam, &bx, &by, nullptr);
    a.binning = bx;
    if (s.binning) report("BinningHorizontal", std::to_string(*s.binning), fmt::format("{}x{}", bx, by), bx != *s.binning || by != *s.binning);
  }
  if (s.region) {
    const Region& r = *s.region;
    arv_camera_set_region(cam, r.x, r.y, r.width, r.height, &e);
    check(e, who, "Region");
  }
  arv_camera_get_region(cam, &a.region.x, &a.region.y, &a.region.width, &a.region.height, &e);
  check(e, who, "Region");
  if (s.region) {
    const Region& r = *s.region;
    const Region& g = a.region;
    report("Region", fmt::format("{}x{}+{}+{}", r.width, r.height, r.x, r.y), fmt::format("{}x{}+{}+{}", g.width, g.height, g.x, g.y),
           r.x != g.x || r.y != g.y || r.width != g.width || r.height != g.height);
  }

  auto real = [&](const char* feature, const std::optional<double>& want, gboolean available, auto set, auto get, double& out) {
    if (want) {
      if (!available) lacks(feature, "the camera lacks it");
      set(cam, *want, &e);
      check(e, who, feature);
    }
    if (available) out = get(cam, nullptr);
    if (want) report(feature, fmt::format("{:g}", *want), fmt::format("{:g}", out), differs(*want, out));
  };
  real("ExposureTime", s.exposure_us, arv_camera_is_exposure_time_available(cam, nullptr), arv_camera_set_exposure_time, arv_camera_get_exposure_time,
       a.exposure_us);
  real("Gain", s.gain, arv_camera_is_gain_available(cam, nullptr), arv_camera_set_gain, arv_camera_get_gain, a.gain);
  real("AcquisitionFrameRate", s.frame_rate, arv_camera_is_frame_rate_available(cam, nullptr), arv_camera_set_frame_rate,
       arv_camera_get_frame_rate, a.frame_rate);

  const bool gige = arv_camera_is_gv_device(cam);
  if ((s.packet_size || s.packet_delay) && !gige) lacks("GevSCPSPacketSize", "packet size and delay apply to GigE Vision cameras only");
  if (gige) {
    if (s.packet_size) {
      arv_camera_gv_set_packet_size(cam, *s.packet_size, &e);
      check(e, who, "GevSCPSPacketSize");
    }
    if (s.packet_delay) {
      arv_camera_gv_set_packet_delay(cam, *s.packet_delay, &e);
      check(e, who, "GevSCPD");
    }
    a.packet_size = arv_camera_gv_get_packet_size(cam, nullptr);
    a.packet_delay = static_cast<int>(arv_camera_gv_get_packet_delay(cam, nullptr));
    if (s.packet_size) report("GevSCPSPacketSize", std::to_string(*s.packet_size), std::to_string(a.packet_size), a.packet_size != *s.packet_size);
    if (s.packet_delay) report("GevSCPD", std::to_string(*s.packet_delay), std::to_string(a.packet_delay), a.packet_delay != *s.packet_delay);
  }
}

void AravisCamera::open_stream(const CameraSettings& s) {
  GError* e = nullptr;
  auto& a = accepted_;
  const guint payload = arv_camera_get_payload(h_->camera, &e);
  check(e, h_->label, "no payload size");
  h_->stream = arv_camera_create_stream(h_->camera, nullptr, nullptr, &e);
  check(e, h_->label, "cannot open a stream");
  // Under load a frame can take long: keep incomplete frames a while before dropping them.
  if (g_object_class_find_property(G_OBJECT_GET_CLASS(h_->stream), "frame-retention"))
    g_object_set(h_->stream, "frame-retention", static_cast<guint>(s.frame_retention_ms * 1000), nullptr);
  for (int i = 0; i < s.buffers; ++i) arv_stream_push_buffer(h_->stream, arv_buffer_new(payload, nullptr));
  arv_camera_start_acquisition(h_->camera, &e);
  check(e, h_->label, "cannot start acquisition");
  h_->acquiring = true;
  a.buffers = s.buffers;
  a.frame_retention_ms = s.frame_retention_ms;
  a.timeout_ms = s.timeout_ms;
  a.retries = s.retries;
}

StreamStats AravisCamera::stats() const {
  StreamStats st = ours_;
  guint64 completed = 0, failures = 0, underruns = 0;
  arv_stream_get_statistics(h_->stream, &completed, &failures, &underruns);
  st.completed = completed;
  st.failures = failures;
  st.underruns = underruns;
  if (ARV_IS_GV_STREAM(h_->stream)) {
    guint64 resent = 0, missing = 0;
    arv_gv_stream_get_statistics(ARV_GV_STREAM(h_->stream), &resent, &missing);
    st.resent_packets = resent;
    st.missing_packets = missing;
  }
  return st;
}

// Called while waiting: a camera that no longer answers ends the view at once.
void AravisCamera::check_alive(std::size_t view, std::size_t pattern) {
  const std::string where = fmt::format("view {} pattern {}", view, pattern);
  if (h_->lost) {
    h_->gone = true;
    throw Error("", h_->label, fmt::format("{}: the camera was lost (control-lost)", where));
  }
  if (h_->address.empty()) return;
  int silent = 0;
  for (;;) {
    switch (probe_gvcp(h_->address, 250)) {
      case Liveness::answering: return;
      case Liveness::refused:
        h_->gone = true;
        throw Error("", h_->label, fmt::format("{}: the camera is gone (nothing listens on its address)", where));
      case Liveness::silent:
        if (++silent < 2) break;
        h_->gone = true;
        throw Error("", h_->label, fmt::format("{}: the camera stopped answering (no reply for 0.5 s)", where));
    }
  }
}

// Waits up to the timeout for the frame of this trigger. False: none came (or it came
// damaged); the caller re-triggers.
bool AravisCamera::wait_frame(Frame& f, std::int64_t trigger_ns, std::size_t view, std::size_t pattern) {
  const double start = now_s();
  const double timeout = accepted_.timeout_ms / 1000;
  double probed = start;
  while (now_s() - start < timeout) {
    const double slice = std::min(0.1, std::max(0.001, timeout - (now_s() - start)));
    ArvBuffer* buf = arv_stream_timeout_pop_buffer(h_->stream, static_cast<guint64>(slice * 1e6));
    if (!buf) {
      if (now_s() - probed >= 0.3) {  // a quiet stream: is the camera still there?
        check_alive(view, pattern);
        probed = now_s();
      }
      continue;
    }
    struct Requeue {  // every buffer goes back to the stream, whatever happens below
      ArvStream* s;
      ArvBuffer* b;
      ~Requeue() { arv_stream_push_buffer(s, b); }
    } requeue{h_->stream, buf};
    if (arv_buffer_get_status(buf) != ARV_BUFFER_STATUS_SUCCESS) return false;
    // A frame exposed before this trigger answers an earlier one (a late re-trigger).
    const auto sys = static_cast<std::int64_t>(arv_buffer_get_system_timestamp(buf));
    if (trigger_ns && sys && sys < trigger_ns) {
      ++ours_.early_frames;
      continue;
    }
    size_t size = 0;
    const auto* data = static_cast<const std::uint8_t*>(arv_buffer_get_data(buf, &size));
    const int w = arv_buffer_get_image_width(buf), h = arv_buffer_get_image_height(buf);
    f.width = w > 0 ? w : accepted_.region.width;
    f.height = h > 0 ? h : accepted_.region.height;
    f.pixels = unpack_pixels(accepted_.pixel_format, data, size, f.width, f.height, h_->label);
    f.frame_id = arv_buffer_get_frame_id(buf);
    f.camera_timestamp_ns = arv_buffer_get_timestamp(buf);
    f.host_time = now_s() - opened_;
    f.trigger_latency = now_s() - start;
    return true;
  }
  ++ours_.timeouts;
  return false;
}

Frame AravisCamera::capture(std::size_t view, std::size_t pattern, bool trigger) {
  GError* e = nullptr;
  Frame f;
  f.view = view;
  f.pattern = pattern;
  const int attempts = trigger ? accepted_.retries + 1 : 1;  // a hardware trigger cannot be repeated from here
  for (int attempt = 0; attempt < attempts; ++attempt) {
    if (attempt) ++ours_.retriggers;
    f.attempts = attempt + 1;
    // Drop what an earlier trigger left in the stream, so this trigger's frame is next.
    while (ArvBuffer* stale = arv_stream_try_pop_buffer(h_->stream)) arv_stream_push_buffer(h_->stream, stale);
    std::int64_t trigger_ns = 0;
    if (trigger) {
      // Aravis's own trigger write waits 2.5 s on a vanished camera: ask first (a live
      // camera answers in well under a millisecond on loopback and a GigE link).
      check_alive(view, pattern);
      trigger_ns = real_ns();
      // One trigger, then wait for its frame: back-to-back triggers merge into one frame.
      arv_camera_software_trigger(h_->camera, &e);
      if (e) {
        g_clear_error(&e);
        check_alive(view, pattern);
        continue;
      }
    }
    if (wait_frame(f, trigger_ns, view, pattern)) {
      f.stats = stats();
      return f;
    }
  }
  const StreamStats st = stats();
  throw Error("", h_->label,
              fmt::format("view {} pattern {}: no complete frame after {} trigger{} ({} timed out, {} damaged so far, {} dropped as older "
                          "than their trigger; the stream's counters: {})",
                          view, pattern, attempts, attempts == 1 ? "" : "s", st.timeouts, st.failures, st.early_frames, stream_counters()));
}

// Aravis's own counters that are not zero (packets received, ignored, ...): when no frame
// comes, they tell a camera that sent nothing from a stream that dropped what it got.
std::string AravisCamera::stream_counters() const {
  std::vector<std::string> out;
  for (guint i = 0; i < arv_stream_get_n_infos(h_->stream); ++i) {
    if (arv_stream_get_info_type(h_->stream, i) != G_TYPE_UINT64) continue;
    const guint64 v = arv_stream_get_info_uint64(h_->stream, i);
    if (v) out.push_back(fmt::format("{} {}", str(arv_stream_get_info_name(h_->stream, i)), v));
  }
  return out.empty() ? "all zero" : fmt::format("{}", fmt::join(out, ", "));
}

}  // namespace scanpipe
