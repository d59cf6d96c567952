// Acquisition's subcommands: cameras, record, sim camera. Parsing and printing only; the
// work is in acquire/ and pipeline/.
#include <chrono>
#include <cstdio>
#include <iostream>
#include <thread>

#include <fmt/format.h>

#include "acquire/aravis_camera.hpp"
#include "app/commands.hpp"
#include "app/options.hpp"
#include "core/error.hpp"
#include "pipeline/capture.hpp"
#include "sim/camera.hpp"
#include "sim/render.hpp"

namespace scanpipe::app {
using nlohmann::json;

void add_cameras(CLI::App& app, Context& ctx) {
  auto* sub = app.add_subcommand("cameras", "List the GigE Vision and USB3 Vision cameras Aravis finds (discovery takes about a second)");
  sub->callback([&ctx] {
    ctx.action = [] {
      const auto cams = list_cameras();
      json list = json::array();
      std::string text = cams.empty() ? "no camera found" : fmt::format("{} camera{}:", cams.size(), cams.size() == 1 ? "" : "s");
      for (const auto& c : cams) {
        list.push_back({{"id", c.id}, {"vendor", c.vendor}, {"model", c.model}, {"serial", c.serial}, {"address", c.address}, {"protocol", c.protocol}});
        text += fmt::format("\n  {}  vendor {}, model {}, serial {}, address {}, {}", c.id, c.vendor, c.model, c.serial, c.address, c.protocol);
      }
      return json{{"cameras", list}, {"summary", text}};
    };
  });
}

void add_record(CLI::App& app, Context& ctx) {
  struct Args {
    std::string rig = sim::default_rig_path(), out, format = "pgm", address = "127.0.0.1";
    std::vector<std::size_t> views;
  };
  auto a = std::make_shared<Args>();
  auto* sub = app.add_subcommand("record",
      "Capture every view of the rig into a recording folder (frames and manifest) that reconstruct and merge read. "
      "The rig file's capture: section names the camera and projector (the simulator by default). A view is on disk "
      "before the next begins; an interrupted recording keeps its complete views");
  sub->add_option("--rig", a->rig, "Rig file (YAML)")->capture_default_str()->check(input_file());
  sub->add_option("-o,--output", a->out, "Recording folder (new or empty)")->required();
  sub->add_option("--frame-format", a->format, "Frame files: pgm (uncompressed; a 1280x1024 frame took 2 ms to write, 0.7 ms to read here) or png "
      "(40% of the size; 31 ms to write, 9 ms to read: recording kept 26 frames per second; bench_capture measures both)")
      ->capture_default_str()->check(CLI::IsMember({"png", "pgm"}));
  sub->add_option("--views", a->views, "Only these views of the rig (0-based), in this order");
  sub->add_option("--sim-address", a->address, "Where the simulator's camera is served (127.0.0.x)")->capture_default_str();
  sub->callback([&ctx, a] {
    ctx.action = [&ctx, a] {
      const sim::Rig rig = sim::load_rig(a->rig);
      RecordOptions o;
      o.format = frame_format_from_name(a->format);
      o.views = a->views;
      o.capture.sim_address = a->address;
      o.capture.manual_position = [](std::size_t v) {
        std::fprintf(stderr, "place the part for view %zu, then press Enter\n", v);
        std::string line;
        std::getline(std::cin, line);
      };
      const RecordResult r = record(rig, a->rig, a->out, o, ctx.progress);
      json j{{"rig", a->rig},
             {"output", a->out},
             {"views", r.views.size()},
             {"frames", r.frames},
             {"seconds", r.seconds},
             {"bytes_written", r.bytes},
             {"write_seconds", r.write_seconds},
             {"capture", r.manifest.capture}};
      const auto& st = r.manifest.capture["stream"];
      j["summary"] = fmt::format("recorded {} views, {} frames into {} in {:.2f} s ({} re-triggered, {} timed out)", r.views.size(), r.frames, a->out,
                                 r.seconds, st.value("retriggers", 0), st.value("timeouts", 0));
      return j;
    };
  });
}

void add_sim_camera(CLI::App* sim, Context& ctx) {
  struct Args {
    std::string rig = sim::default_rig_path(), scene, address = "127.0.0.1", serial = "SCANPIPE-SIM";
    double seconds = 0;
  };
  auto a = std::make_shared<Args>();
  auto* cam = sim->add_subcommand("camera",
      "Serve the rig as a GigE Vision camera (Aravis fake camera) for a script: each software trigger yields the next "
      "pattern frame of the current view. Lines on stdin drive it: 'view N' switches views, 'pattern I' holds pattern I "
      "up (as the simulator's projector does); EOF or Ctrl-C stops it");
  cam->add_option("--rig", a->rig, "Rig file (YAML)")->capture_default_str()->check(input_file());
  cam->add_option("--scene", a->scene, "Scene mesh instead of the rig's")->check(input_file());
  cam->add_option("--address", a->address, "Interface address to serve on")->capture_default_str();
  cam->add_option("--serial", a->serial, "Serial number the camera reports")->capture_default_str();
  cam->add_option("--seconds", a->seconds, "Stop after this long (0: at EOF on stdin)")->check(non_negative_number());
  cam->callback([&ctx, a] {
    ctx.action = [a] {
      sim::Rig rig = sim::load_rig(a->rig);
      if (!a->scene.empty()) rig.scene.mesh = a->scene;
      const sim::Renderer ren(rig, sim::load_scene(rig));
      sim::FakeCameraServer server(ren, a->address, a->serial);
      std::fprintf(stderr, "serving %s on %s: %zu views, %zu frames each; 'view N', 'pattern I'\n", a->serial.c_str(), a->address.c_str(),
                   sim::view_count(rig), server.frames_per_view());
      if (a->seconds > 0) {
        std::this_thread::sleep_for(std::chrono::duration<double>(a->seconds));
      } else {
        std::string line;
        while (std::getline(std::cin, line)) {
          std::size_t n = 0;
          try {
            if (std::sscanf(line.c_str(), "view %zu", &n) == 1) {
              server.select_view(n);
              std::fprintf(stderr, "view %zu selected\n", n);
            } else if (std::sscanf(line.c_str(), "pattern %zu", &n) == 1) {
              server.show_pattern(n);
              std::fprintf(stderr, "pattern %zu up\n", n);
            }
          } catch (const Error& e) {
            std::fprintf(stderr, "%s\n", e.what());
          }
        }
      }
      return json{{"served_frames", server.frames_served()}, {"address", a->address}, {"serial", a->serial},
                  {"summary", fmt::format("served {} frames as {} on {}", server.frames_served(), a->serial, a->address)}};
    };
  });
}

}  // namespace scanpipe::app
