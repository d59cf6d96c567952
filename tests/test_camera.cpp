// Acquisition against the in-process Aravis fake GigE Vision camera serving simulator
// frames over loopback: configuration with read-back, full views through the sequencer
// (frames byte-exact and in order), faults, recording and replay. Every test serves a
// fresh fake on an address of its own (two fakes on one address collide, docs/aravis.md);
// CTest runs the suite alone.
#include <gtest/gtest.h>

#include <signal.h>

#include <atomic>
#include <cstdio>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <thread>

#include "acquire/aravis_camera.hpp"
#include "acquire/replay.hpp"
#include "acquire/sequencer.hpp"
#include "pipeline/capture.hpp"
#include "reconstruct/reconstruct.hpp"
#include "sim/camera.hpp"
#include "sim/record.hpp"
#include "sim/render.hpp"
#include "sim_support.hpp"
#include "support.hpp"

using namespace scanpipe;
using namespace scanpipe::sim;
using namespace scanpipe::test;
namespace fs = std::filesystem;

namespace {
Rig small_rig() {
  Rig r = rig_of(320, 240, 700, 256, 160, 500);
  r.turntable.angles_deg = {0, 20};
  return r;
}

// A fresh address per fake (a client that died keeps a camera for seconds): loopback
// aliases 127.0.0.10 and up.
std::string next_address() {
  static int n = 10;
  return loopback_alias(n++);
}

CameraSettings settings_for(const std::string& address) {
  CameraSettings s;
  s.device = address;
  s.pixel_format = "Mono8";
  return s;
}

struct Served {
  Rig rig = small_rig();
  Renderer ren{rig, builtin_part()};
  std::string address = next_address();
  std::string serial = "SCANPIPE-T-" + address.substr(8);
  std::unique_ptr<FakeCameraServer> server = std::make_unique<FakeCameraServer>(ren, address, serial);
};
}  // namespace

TEST(Camera, ConfigurationIsReadBackAndEveryAdjustmentReported) {
  Served s;
  CameraSettings want = settings_for(s.address);
  want.exposure_us = 12345.6;  // the fake keeps whole microseconds
  want.gain = 2.5;
  want.frame_rate = 30;
  want.packet_size = 1400;
  AravisCamera cam(want, s.serial);
  const AcceptedSettings& a = cam.accepted();
  EXPECT_EQ(a.camera.serial, s.serial);
  EXPECT_EQ(a.camera.address, s.address);
  EXPECT_EQ(a.camera.protocol, "GigEVision");
  EXPECT_EQ(a.pixel_format, "Mono8");
  EXPECT_EQ(a.bit_depth, 8);
  EXPECT_EQ(a.trigger, "Software");
  EXPECT_EQ(a.region.width, 320);
  EXPECT_EQ(a.region.height, 240);
  std::map<std::string, SettingReport> by;
  for (const auto& r : a.settings) by[r.feature] = r;
  for (const char* f : {"TriggerSource", "PixelFormat", "ExposureTime", "Gain", "AcquisitionFrameRate", "GevSCPSPacketSize"})
    ASSERT_TRUE(by.count(f)) << f << " was not reported";
  // Whatever the camera did, the report says it: adjusted exactly when the values differ.
  EXPECT_DOUBLE_EQ(std::stod(by["ExposureTime"].accepted), a.exposure_us);
  EXPECT_EQ(by["ExposureTime"].adjusted, std::abs(a.exposure_us - 12345.6) > 1e-6);
  EXPECT_EQ(by["Gain"].adjusted, std::abs(a.gain - 2.5) > 1e-9);
  EXPECT_EQ(by["GevSCPSPacketSize"].accepted, std::to_string(a.packet_size));
  EXPECT_FALSE(by["PixelFormat"].adjusted);
}

TEST(Camera, ASettingTheCameraLacksIsRefusedByName) {
  Served s;
  CameraSettings packed = settings_for(s.address);
  packed.pixel_format = "Mono12Packed";
  expect_error([&] { AravisCamera cam(packed); }, {"PixelFormat", "does not offer Mono12Packed"});
  CameraSettings line = settings_for(s.address);
  line.trigger = "Line7";
  expect_error([&] { AravisCamera cam(line); }, {"TriggerSource", "Line7"});
  expect_error([&] { AravisCamera cam(settings_for(s.address), "SOMEONE-ELSE"); }, {s.serial + " answered", "SOMEONE-ELSE"});
}

TEST(Camera, SequencerCapturesWholeViewsByteExactAndInOrder) {
  Served s;
  AravisCamera cam(settings_for(s.address), s.serial);
  SimProjector projector(*s.server);
  const auto patterns = pattern_frames(s.rig.patterns);
  std::vector<Frame> got;
  std::vector<std::size_t> order;
  std::vector<ViewCapture> done;
  capture_views(
      cam, projector, s.rig.patterns, {1, 0}, [&](std::size_t v) { s.server->select_view(v); },
      [&](Frame&& f) {
        order.push_back(f.view * 1000 + f.pattern);
        got.push_back(std::move(f));
      },
      [&](const ViewCapture& c) { done.push_back(c); });
  ASSERT_EQ(got.size(), 2 * patterns.size());
  ASSERT_EQ(done.size(), 2u);
  for (std::size_t i = 0; i < got.size(); ++i) {
    const std::size_t view = i < patterns.size() ? 1 : 0, p = i % patterns.size();
    ASSERT_EQ(order[i], view * 1000 + p) << "frames out of order";
    EXPECT_EQ(got[i].pixels, s.ren.shade(s.ren.geometry(view), patterns[p], view, p)) << "view " << view << " pattern " << p;
    EXPECT_GT(got[i].camera_timestamp_ns, 0u);
    EXPECT_GE(got[i].stats.completed, i + 1) << "a frame carries the stream's counters";
    if (p) {
      EXPECT_GT(got[i].camera_timestamp_ns, got[i - 1].camera_timestamp_ns);
    }
  }
  EXPECT_GE(done[1].stats.completed, 2 * patterns.size());
  // The captured view decodes like the rendered one: columns match the ground truth.
  Decoder dec(s.rig.patterns, 320, 240, 8);
  for (std::size_t p = 0; p < patterns.size(); ++p) dec.add(got[patterns.size() + p].pixels.data());
  const DecodedView d = dec.finish();
  const ViewGeometry g = s.ren.geometry(0);
  std::size_t valid = 0;
  double sum2 = 0;
  for (std::size_t i = 0; i < g.centre.size(); ++i)
    if (!std::isnan(d.column[i]) && g.centre[i].hit && std::abs(d.column[i] - g.centre[i].projector.x()) < 1) {
      sum2 += std::pow(d.column[i] - g.centre[i].projector.x(), 2);
      ++valid;
    }
  EXPECT_GT(valid, 5000u);
  EXPECT_LT(std::sqrt(sum2 / static_cast<double>(valid)), 0.1);
}

namespace {
// A projector that notes when each pattern went up: the sequencer must hand frames on as
// they arrive, not when the view is complete.
struct TimedProjector final : PatternProjector {
  PatternProjector& inner;
  std::vector<std::chrono::steady_clock::time_point> shown;
  explicit TimedProjector(PatternProjector& p) : inner(p) {}
  void load(const std::vector<std::vector<std::uint8_t>>& i, int w, int h) override { inner.load(i, w, h); }
  bool shows_images() const override { return inner.shows_images(); }
  void show(std::size_t p) override {
    shown.push_back(std::chrono::steady_clock::now());
    inner.show(p);
  }
  std::string name() const override { return inner.name(); }
};

// A source that answers with the wrong frame, as a confused camera would.
struct WrongSource final : FrameSource {
  FrameSource& inner;
  std::size_t bad_at;
  bool same_id;
  WrongSource(FrameSource& s, std::size_t at, bool id) : inner(s), bad_at(at), same_id(id) {}
  Frame last;
  Frame capture(std::size_t v, std::size_t p, bool t) override {
    Frame f = inner.capture(v, p, t);
    if (p == bad_at) {
      if (same_id) f.frame_id = last.frame_id;
      else f.pattern = p + 1;
    }
    last = f;
    return f;
  }
  std::string name() const override { return inner.name(); }
  int bit_depth() const override { return 8; }
};
}  // namespace

TEST(Camera, FramesAreHandedOnAsTheyArrive) {
  Served s;
  AravisCamera cam(settings_for(s.address), s.serial);
  SimProjector sim(*s.server);
  TimedProjector projector(sim);
  std::vector<std::chrono::steady_clock::time_point> arrived;
  capture_view(cam, projector, s.rig.patterns, 0, [&](Frame&&) { arrived.push_back(std::chrono::steady_clock::now()); });
  ASSERT_EQ(arrived.size(), projector.shown.size());
  for (std::size_t i = 0; i + 1 < arrived.size(); ++i) EXPECT_LT(arrived[i], projector.shown[i + 1]) << "frame " << i << " was held back";
}

TEST(Camera, AFrameOfAnotherPatternIsRefused) {
  Served s;
  AravisCamera cam(settings_for(s.address), s.serial);
  SimProjector projector(*s.server);
  for (bool same_id : {false, true}) {
    WrongSource wrong(cam, 5, same_id);
    std::size_t handed = 0;
    expect_error([&] { capture_view(wrong, projector, s.rig.patterns, 0, [&](Frame&&) { ++handed; }); },
                 {"view 0 pattern 5", same_id ? "frame id" : "came back as view 0 pattern 6"});
    EXPECT_EQ(handed, 5u) << "the frames before the fault are kept";
  }
}

namespace {
// The simulator's projector for as long as its server lives (a test pulls the cable).
struct ProjectorWhileServed final : PatternProjector {
  std::unique_ptr<FakeCameraServer>& server;
  explicit ProjectorWhileServed(std::unique_ptr<FakeCameraServer>& s) : server(s) {}
  void load(const std::vector<std::vector<std::uint8_t>>&, int, int) override {}
  void show(std::size_t p) override {
    if (server) server->show_pattern(p);
  }
  std::string name() const override { return "projector"; }
};
}  // namespace

TEST(Camera, ACameraThatVanishesMidViewIsReportedWithinTwoSeconds) {
  Served s;
  AravisCamera cam(settings_for(s.address), s.serial);
  ProjectorWhileServed projector(s.server);
  std::size_t handed = 0;
  std::chrono::steady_clock::time_point pulled;
  std::string message;
  try {
    capture_view(cam, projector, s.rig.patterns, 0, [&](Frame&&) {
      if (++handed == 4) {  // the cable is pulled after the fourth frame
        s.server.reset();
        pulled = std::chrono::steady_clock::now();
      }
    });
  } catch (const Error& e) {
    message = e.what();
  }
  const double took = std::chrono::duration<double>(std::chrono::steady_clock::now() - pulled).count();
  ASSERT_FALSE(message.empty()) << "the view completed without its camera";
  EXPECT_NE(message.find(s.serial), std::string::npos) << message;
  EXPECT_NE(message.find("view 0 pattern 4"), std::string::npos) << message;
  EXPECT_LT(took, 2.0) << message;
  std::printf("camera vanished: reported after %.3f s\n", took);
  EXPECT_EQ(handed, 4u);
}

TEST(Camera, RecordThenReplayGivesIdenticalFrames) {
  for (const std::string format : {"png", "pgm"}) {
    SCOPED_TRACE(format);
    Served s;
    Scratch dir;
    Manifest base = rig_manifest(s.rig);
    std::vector<Frame> captured;
    {
      AravisCamera cam(settings_for(s.address), s.serial);
      SimProjector projector(*s.server);
      Recorder rec(dir.path("rec"), base, frame_format_from_name(format), 8);
      capture_views(
          cam, projector, s.rig.patterns, {0, 1}, [&](std::size_t v) { s.server->select_view(v); },
          [&](Frame&& f) {
            captured.push_back(f);
            rec.add(std::move(f));
          },
          [&](const ViewCapture& c) { rec.view_done(c.view, static_cast<int>(c.view), 0, view_pose(s.rig, c.view).matrix()); });
      rec.finish(nlohmann::json{{"note", "test"}});
    }
    const Manifest m = read_manifest(dir.path("rec"));
    EXPECT_TRUE(m.complete);
    EXPECT_EQ(m.capture["note"], "test");
    ASSERT_EQ(m.views.size(), 2u);
    EXPECT_NE(m.views[0].frames[0].file.find("." + format), std::string::npos);
    ReplaySource replay(dir.path("rec"));
    NoProjector none;
    std::size_t i = 0;
    capture_views(replay, none, m.patterns, {0, 1}, {}, [&](Frame&& f) {
      ASSERT_LT(i, captured.size());
      EXPECT_EQ(f.pixels, captured[i].pixels) << "frame " << i;
      EXPECT_EQ(f.frame_id, captured[i].frame_id);
      EXPECT_EQ(f.camera_timestamp_ns, captured[i].camera_timestamp_ns);
      ++i;
    });
    EXPECT_EQ(i, captured.size());
  }
}

TEST(Camera, RecordCommandWritesARecordingThatReconstructReads) {
  Scratch s;
  const std::string rig = s.path("rig.yaml");
  write_text(rig, "camera: {width: 320, height: 240, fx: 700, fy: 700}\nprojector: {width: 256, height: 160, fx: 500, fy: 500,"
                  " pose: {translation: [100, 0, 0], rotation_deg: [0, -11.3, 0]}}\nturntable: {angles_deg: [0, 25]}\n"
                  "capture: {camera: {device: sim, exposure_us: 5000, retries: 2}}\n");
  const RunResult r = run_scanpipe("record --rig " + rig + " -o " + s.path("rec") + " --sim-address " + next_address() + " --json");
  ASSERT_EQ(r.exit_code, 0) << r.err << r.out;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["views"], 2);
  EXPECT_EQ(j["capture"]["camera"]["vendor"], "Aravis");
  const Manifest m = read_manifest(s.path("rec"));
  EXPECT_TRUE(m.complete);
  EXPECT_EQ(m.source, "simulator");
  ASSERT_EQ(m.views.size(), 2u);
  EXPECT_DOUBLE_EQ(m.views[1].turntable_deg, 25);
  EXPECT_GT(m.views[1].frames[3].frame_id, 0u);
  const RunResult rec = run_scanpipe("reconstruct " + s.path("rec") + " --view 1 -o " + s.path("v1.ply"));
  ASSERT_EQ(rec.exit_code, 0) << rec.err;
  // A folder that holds something is never written into.
  const RunResult again = run_scanpipe("record --rig " + rig + " -o " + s.path("rec") + " --sim-address " + next_address());
  EXPECT_EQ(again.exit_code, 1);
  EXPECT_NE(again.err.find("not an empty folder"), std::string::npos) << again.err;
}

TEST(Camera, AnInterruptedRecordingReplaysItsCompleteViews) {
  Scratch s;
  const std::string rig = s.path("rig.yaml");
  write_text(rig, "camera: {width: 320, height: 240, fx: 700, fy: 700}\nprojector: {width: 256, height: 160, fx: 500, fy: 500,"
                  " pose: {translation: [100, 0, 0], rotation_deg: [0, -11.3, 0]}}\n"
                  "turntable: {angles_deg: [0, 10, 20, 30, 40, 50, 60, 70, 80, 90]}\n");
  const fs::path rec = s.dir() / "rec";
  const pid_t pid = spawn({"record", "--rig", rig, "-o", rec.string(), "--sim-address", next_address()}, s.path("err"));
  // Mid-view: once a view is listed and frames of the next one are on disk.
  ASSERT_TRUE(wait_for([&] {
    try {
      return read_manifest(rec.string()).views.size() == 1 && fs::exists(rec / "view_001" / "frame_003.pgm");
    } catch (const Error&) {
      return false;
    }
  }, 60)) << read_text(s.path("err"));
  ::kill(pid, SIGINT);
  EXPECT_EQ(wait_exit(pid), 130) << read_text(s.path("err"));
  const Manifest m = read_manifest(rec.string());
  EXPECT_FALSE(m.complete) << "an interrupted recording must say so";
  ASSERT_GE(m.views.size(), 1u);
  ASSERT_LT(m.views.size(), 10u);
  const Rig r = load_rig(rig);
  const Renderer ren(r, builtin_part());
  const auto patterns = pattern_frames(r.patterns);
  ReplaySource replay(rec.string());
  for (std::size_t v = 0; v < m.views.size(); ++v)
    for (std::size_t p = 0; p < patterns.size(); ++p)
      ASSERT_EQ(replay.capture(v, p, false).pixels, ren.shade(ren.geometry(v), patterns[p], v, p)) << "view " << v << " pattern " << p;
}

TEST(SimCamera, AFrameOutlivesTheViewItCameFrom) {
  Served s;
  // Bound to a reference on purpose: with a reference into the server's frames (the old
  // API) this dangles once select_view replaces them, which the ASan build reports.
  const auto& kept = s.server->frame(3);
  s.server->select_view(1);
  const auto patterns = pattern_frames(s.rig.patterns);
  EXPECT_EQ(kept, s.ren.shade(s.ren.geometry(0), patterns[3], 0, 3));
  EXPECT_NE(kept, s.server->frame(3));
}
