#include "pipeline/capture.hpp"

#include <chrono>
#include <filesystem>

#include <fmt/format.h>

#include "acquire/dlpc350.hpp"
#include "acquire/window_projector.hpp"
#include "core/error.hpp"
#include "core/io.hpp"
#include "core/stopwatch.hpp"
#include "sim/camera.hpp"
#include "sim/record.hpp"
#include "sim/render.hpp"

namespace scanpipe {

struct OpenRig {
  // Destroyed in reverse: the camera's client before the simulator's server.
  std::unique_ptr<sim::Renderer> renderer;
  std::unique_ptr<sim::FakeCameraServer> server;
  std::unique_ptr<HidTransport> usb;
  std::unique_ptr<PatternProjector> projector;
  std::unique_ptr<AravisCamera> camera;
};

namespace {
void open_simulator(OpenRig& o, const sim::Rig& rig, const CaptureOptions& opt, CameraSettings& cam) {
  o.renderer = std::make_unique<sim::Renderer>(rig, sim::load_scene(rig));
  o.server = std::make_unique<sim::FakeCameraServer>(*o.renderer, opt.sim_address, opt.sim_serial);
  o.projector = std::make_unique<sim::SimProjector>(*o.server);
  cam.device = opt.sim_address;
  // The fake serves 8 or 16 bits a pixel; the rig's depth says which.
  if (cam.pixel_format.empty()) cam.pixel_format = rig.camera.bit_depth > 8 ? "Mono16" : "Mono8";
}

std::unique_ptr<PatternProjector> open_projector(OpenRig& o, const ProjectorSettings& p) {
  if (p.kind == "window") return std::make_unique<WindowProjector>(p);
  o.usb = std::make_unique<LibusbTransport>();
  return std::make_unique<DlpProjector>(*o.usb, p);
}
}  // namespace

CaptureRig open_rig(const sim::Rig& rig, const std::string& rig_path, const CaptureOptions& opt) {
  CaptureRig r;
  auto o = std::make_shared<OpenRig>();
  CameraSettings cam = rig.capture.camera;
  const bool simulated = cam.device == "sim";
  if (simulated) {
    open_simulator(*o, rig, opt, cam);
  } else {
    o->projector = open_projector(*o, rig.capture.projector);
  }
  o->camera = std::make_unique<AravisCamera>(cam, simulated ? opt.sim_serial : "");
  r.camera = o->camera->accepted();
  if (simulated && (r.camera.region.width != rig.camera.width || r.camera.region.height != rig.camera.height))
    throw Error(rig_path, "key camera.width", fmt::format("the simulator's camera serves {}x{}", r.camera.region.width, r.camera.region.height));
  r.source = o->camera.get();
  r.projector = o->projector.get();
  r.manifest = sim::rig_manifest(rig);
  r.manifest.source = simulated ? "simulator" : "camera";
  if (simulated) {
    sim::FakeCameraServer* server = o->server.get();
    r.position = [server](std::size_t v) { server->select_view(v); };
  } else {
    r.position = opt.manual_position;
  }
  r.devices = std::move(o);
  return r;
}

nlohmann::json capture_report(const AcceptedSettings& c, const StreamStats& st) {
  nlohmann::json settings = nlohmann::json::array();
  for (const auto& s : c.settings) settings.push_back({{"feature", s.feature}, {"requested", s.requested}, {"accepted", s.accepted}, {"adjusted", s.adjusted}});
  return {{"camera",
           {{"id", c.camera.id}, {"vendor", c.camera.vendor}, {"model", c.camera.model}, {"serial", c.camera.serial}, {"address", c.camera.address},
            {"protocol", c.camera.protocol}}},
          {"accepted",
           {{"region", {c.region.x, c.region.y, c.region.width, c.region.height}}, {"binning", c.binning}, {"pixel_format", c.pixel_format},
            {"bit_depth", c.bit_depth}, {"exposure_us", c.exposure_us}, {"gain", c.gain}, {"frame_rate", c.frame_rate}, {"trigger", c.trigger},
            {"packet_size", c.packet_size}, {"packet_delay", c.packet_delay}, {"buffers", c.buffers}, {"frame_retention_ms", c.frame_retention_ms},
            {"timeout_ms", c.timeout_ms}, {"retries", c.retries}}},
          {"settings", settings},
          {"stream",
           {{"completed", st.completed}, {"failures", st.failures}, {"timeouts", st.timeouts}, {"underruns", st.underruns},
            {"missing_packets", st.missing_packets}, {"resent_packets", st.resent_packets}, {"retriggers", st.retriggers}, {"early_frames", st.early_frames}}}};
}

std::unique_ptr<Recorder> open_recorder(const CaptureRig& r, const sim::Rig& rig, const std::string& dir, FrameFormat format) {
  const bool simulated = r.manifest.source == "simulator";
  Manifest base = r.manifest;
  if (simulated) base.scene = "scene.ply";
  auto rec = std::make_unique<Recorder>(dir, base, format, simulated ? rig.camera.bit_depth : r.camera.bit_depth);
  if (simulated) write_mesh((std::filesystem::path(dir) / "scene.ply").string(), sim::load_scene(rig));
  return rec;
}

RecordResult record(const sim::Rig& rig, const std::string& rig_path, const std::string& dir, const RecordOptions& options, const Progress& progress) {
  const auto t0 = SteadyClock::now();
  CaptureRig r = open_rig(rig, rig_path, options.capture);
  std::vector<std::size_t> views = options.views;
  if (views.empty())
    for (std::size_t v = 0; v < sim::view_count(rig); ++v) views.push_back(v);
  for (std::size_t v : views)
    if (v >= sim::view_count(rig)) throw Error(rig_path, "views", fmt::format("{} is not a view of the rig (it has {})", v, sim::view_count(rig)));
  const bool simulated = r.manifest.source == "simulator";
  const std::unique_ptr<Recorder> recorder = open_recorder(r, rig, dir, options.format);
  Recorder& rec = *recorder;
  const std::size_t per_view = pattern_frames(rig.patterns).size();
  std::size_t done = 0;
  RecordResult out;
  out.views = capture_views(
      *r.source, *r.projector, rig.patterns, views, r.position,
      [&](Frame&& f) {
        rec.add(std::move(f));
        report(progress, "record", static_cast<double>(++done) / static_cast<double>(per_view * views.size()));
      },
      [&](const ViewCapture& c) {
        // The simulator knows each view's pose; a real rig's is found by registration.
        const Eigen::Matrix4d pose = simulated ? sim::view_pose(rig, c.view).matrix() : Eigen::Matrix4d::Identity();
        const double angle = rig.free_views.camera_from_mesh.empty() ? rig.turntable.angles_deg[c.view] : 0.0;
        rec.view_done(c.view, static_cast<int>(c.view), angle, pose);
      });
  rec.finish(capture_report(r.camera, r.source->stats()));
  out.manifest = rec.manifest();
  out.frames = done;
  out.bytes = rec.bytes_written();
  out.write_seconds = rec.write_seconds();
  out.seconds = seconds_since(t0);
  return out;
}

}  // namespace scanpipe
