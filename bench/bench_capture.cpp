// Sustained capture from the simulator's fake GigE Vision camera at 1280x1024, software
// triggered: a bare Aravis client loop (trigger, pop, push back) against scanpipe's
// sequencer (AravisCamera + SimProjector), and against the sequencer writing a recording
// (PNG or PGM frames), for Mono8 and Mono16. Frames per second, trigger-to-frame latency
// (median, p99), frames re-triggered or lost per thousand, the recording's write rate;
// ratios to the bare loop of the same run. Then what one frame costs to write and read
// back as PNG and as PGM.
//
//   bench_capture [frames per mode = 240]
#include <arv.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include "acquire/aravis_camera.hpp"
#include "acquire/recorder.hpp"
#include "acquire/sequencer.hpp"
#include "bench_common.hpp"
#include "core/memory.hpp"
#include "core/recording.hpp"
#include "sim/camera.hpp"
#include "sim/record.hpp"
#include "sim/render.hpp"

using namespace scanpipe;

namespace {

struct Figures {
  std::string mode;
  double fps = 0, latency_median_ms = 0, latency_p99_ms = 0, retriggered_per_1000 = 0, lost_per_1000 = 0, write_mb_s = 0;
};

double percentile(std::vector<double> v, double q) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<std::size_t>(q * static_cast<double>(v.size())))];
}

double now() { return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count(); }

// The baseline: what any Aravis client does, with no checks, no copies, no pattern logic.
Figures bare_loop(const std::string& address, const char* format, int frames) {
  GError* e = nullptr;
  GInetAddress* a = g_inet_address_new_from_string(address.c_str());
  ArvDevice* dev = arv_gv_device_new(a, a, &e);
  g_object_unref(a);
  ArvCamera* cam = arv_camera_new_with_device(dev, &e);
  g_object_unref(dev);
  arv_camera_set_pixel_format_from_string(cam, format, &e);
  arv_camera_set_trigger(cam, "Software", &e);
  ArvStream* s = arv_camera_create_stream(cam, nullptr, nullptr, &e);
  g_object_set(s, "frame-retention", static_cast<guint>(1000000), nullptr);
  const guint payload = arv_camera_get_payload(cam, &e);
  for (int i = 0; i < 4; ++i) arv_stream_push_buffer(s, arv_buffer_new(payload, nullptr));
  arv_camera_start_acquisition(cam, &e);
  std::vector<double> latency;
  int lost = 0, retriggered = 0;
  const double t0 = now();
  for (int i = 0; i < frames; ++i) {
    for (int attempt = 0;; ++attempt) {
      const double t = now();
      arv_camera_software_trigger(cam, &e);
      ArvBuffer* b = arv_stream_timeout_pop_buffer(s, 1000000);
      const bool ok = b && arv_buffer_get_status(b) == ARV_BUFFER_STATUS_SUCCESS;
      if (b) arv_stream_push_buffer(s, b);
      if (ok) {
        latency.push_back(now() - t);
        break;
      }
      if (attempt == 3) {
        ++lost;
        break;
      }
      ++retriggered;
    }
  }
  const double secs = now() - t0;
  arv_camera_stop_acquisition(cam, nullptr);
  g_object_unref(s);
  g_object_unref(cam);
  return {std::string("bare Aravis loop ") + format, frames / secs, percentile(latency, 0.5) * 1e3, percentile(latency, 0.99) * 1e3,
          1000.0 * retriggered / frames, 1000.0 * lost / frames, 0};
}

// scanpipe's path: the sequencer over AravisCamera and the simulator's projector,
// optionally into a recording.
Figures sequencer(const std::string& address, const std::string& serial, sim::FakeCameraServer& server, const sim::Rig& rig, const char* format,
                  int frames, const char* record_as) {
  CameraSettings cs;
  cs.device = address;
  cs.pixel_format = format;
  AravisCamera cam(cs, serial);
  sim::SimProjector projector(server);
  std::vector<double> latency;
  const std::string dir = "/tmp/scanpipe-bench-capture";
  std::filesystem::remove_all(dir);
  std::unique_ptr<Recorder> rec;
  if (record_as) rec = std::make_unique<Recorder>(dir, sim::rig_manifest(rig), frame_format_from_name(record_as), 16);
  const double t0 = now();
  int got = 0;
  // The same view over and over (a turntable run without the turn: no re-rendering).
  const std::size_t per_view = pattern_frames(rig.patterns).size();
  const std::vector<std::size_t> views((static_cast<std::size_t>(frames) + per_view - 1) / per_view, 0);
  capture_views(
      cam, projector, rig.patterns, views, {},
      [&](Frame&& f) {
        latency.push_back(f.trigger_latency);
        ++got;
        if (rec) rec->add(std::move(f));
      },
      [&](const ViewCapture&) {
        if (rec) rec->view_done(0, got, 0, Eigen::Matrix4d::Identity());
      });
  if (rec) rec->finish({});
  const double secs = now() - t0;
  const StreamStats st = cam.stats();
  Figures f{std::string("sequencer ") + format + (record_as ? std::string(" + record ") + record_as : ""), got / secs,
            percentile(latency, 0.5) * 1e3, percentile(latency, 0.99) * 1e3, 1000.0 * static_cast<double>(st.retriggers) / got, 0, 0};
  if (rec) f.write_mb_s = static_cast<double>(rec->bytes_written()) / 1e6 / secs;
  std::filesystem::remove_all(dir);
  return f;
}

void frame_format_costs(const sim::Renderer& ren) {
  const auto patterns = pattern_frames(ren.rig().patterns);
  const auto px = ren.shade(ren.geometry(0), patterns[patterns.size() / 2], 0, patterns.size() / 2);
  const int w = ren.rig().camera.width, h = ren.rig().camera.height;
  std::printf("\none %dx%d frame, 8-bit: median of 15\n%-6s %10s %10s %10s %12s\n", w, h, "format", "write ms", "read ms", "bytes", "write+read");
  double png_total = 0;
  for (const char* ext : {".png", ".pgm"}) {
    const std::string path = std::string("/tmp/scanpipe-bench-frame") + ext;
    const double wr = bench::median_seconds(15, [&] { write_frame(path, px, w, h, 8); });
    int rw = 0, rh = 0;
    const double rd = bench::median_seconds(15, [&] { (void)read_frame(path, rw, rh); });
    if (png_total == 0) png_total = wr + rd;
    std::printf("%-6s %10.2f %10.2f %10ju %11.2fx\n", ext + 1, wr * 1e3, rd * 1e3, static_cast<std::uintmax_t>(std::filesystem::file_size(path)),
                (wr + rd) / png_total);
    std::filesystem::remove(path);
  }
  std::printf("(30 frames per second leave 33.3 ms a frame on each core)\n");
}

}  // namespace

int main(int argc, char** argv) {
  scanpipe::keep_freed_memory();  // as the scanpipe command does
  const int frames = argc > 1 ? std::atoi(argv[1]) : 240;
  sim::Rig rig = sim::load_rig(sim::default_rig_path());
  rig.camera.width = 1280;
  rig.camera.height = 1024;
  const sim::Renderer ren(rig, sim::load_scene(rig));
  const std::string address = "127.0.0.1", serial = "SP-BENCH";
  sim::FakeCameraServer server(ren, address, serial);
  std::printf("%d frames per mode, 1280x1024, software trigger, fake GigE Vision camera on %s (fake polls triggers at 200 Hz)\n", frames,
              address.c_str());
  std::printf("%-32s %7s %9s %9s %10s %8s %9s %9s\n", "mode", "fps", "lat med", "lat p99", "retrig/k", "lost/k", "write MB/s", "fps/bare");
  for (const char* format : {"Mono8", "Mono16"}) {
    const Figures bare = bare_loop(address, format, frames);
    for (const Figures& f : {bare, sequencer(address, serial, server, rig, format, frames, nullptr),
                             sequencer(address, serial, server, rig, format, frames, "png"),
                             sequencer(address, serial, server, rig, format, frames, "pgm")})
      std::printf("%-32s %7.1f %8.1fms %8.1fms %10.1f %8.1f %9.1f %8.2fx\n", f.mode.c_str(), f.fps, f.latency_median_ms, f.latency_p99_ms,
                  f.retriggered_per_1000, f.lost_per_1000, f.write_mb_s, f.fps / bare.fps);
  }
  frame_format_costs(ren);
  return 0;
}
