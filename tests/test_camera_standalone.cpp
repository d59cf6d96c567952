// Acquisition against a camera program no one here wrote: Aravis's standalone fake GigE
// Vision camera (arv-fake-gv-camera-0.8, Debian's aravis-tools), started on a loopback
// address: discovery through `scanpipe cameras`, configuration with read-back, its ramp
// image checked pixel by pixel, packet loss (-r) recovered by re-triggering or failing
// the view cleanly, and the camera killed mid-view.
#include <gtest/gtest.h>

#include <signal.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <thread>

#include "acquire/aravis_camera.hpp"
#include "acquire/gvcp.hpp"
#include "acquire/replay.hpp"
#include "acquire/sequencer.hpp"
#include "support.hpp"

using namespace scanpipe;
using namespace scanpipe::test;

namespace {

// The standalone camera, running until destroyed (it stops on SIGINT only).
class StandaloneCamera {
 public:
  StandaloneCamera(const std::string& address, const std::string& serial, int loss_per_mille = 0) : address_(address), serial_(serial) {
    std::vector<std::string> args{"-i", address, "-s", serial};
    if (loss_per_mille) args.insert(args.end(), {"-r", std::to_string(loss_per_mille)});
    pid_ = spawn(args, scratch_.path("camera.log"), "arv-fake-gv-camera-0.8");
    // Up once it answers GVCP.
    if (!wait_for([&] { return probe_gvcp(address, 100) == Liveness::answering; }, 10))
      ADD_FAILURE() << "the standalone camera did not come up: " << read_text(scratch_.path("camera.log"));
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
  }
  ~StandaloneCamera() { stop(SIGINT); }
  void stop(int sig) {
    if (pid_ <= 0) return;
    ::kill(pid_, sig);
    wait_exit(pid_);
    pid_ = -1;
  }
  // For a lossy camera: re-triggers allowed, short waits (a damaged frame is dropped after
  // frame_retention_ms, a missing one after timeout_ms).
  CameraSettings lossy_settings(int retries, double timeout_ms) const {
    CameraSettings s = settings();
    s.retries = retries;
    s.timeout_ms = timeout_ms;
    s.frame_retention_ms = 100;
    return s;
  }
  CameraSettings settings() const {
    CameraSettings s;
    s.device = address_;
    s.pixel_format = "Mono8";
    s.exposure_us = 10000;  // with gain 0 the ramp is unscaled: (x + y + frame id) % 255
    s.gain = 0;
    return s;
  }
  const std::string& serial() const { return serial_; }

 private:
  Scratch scratch_;
  std::string address_, serial_;
  pid_t pid_ = -1;
};

// A pattern set of a few frames: the standalone camera knows nothing of patterns, so the
// sequencer runs with no projector.
PatternSet few_patterns() {
  PatternSet p;
  p.width = 16;
  p.height = 16;
  p.phase_steps = 3;
  return p;
}

void expect_ramp(const Frame& f) {
  for (int y = 0; y < f.height; ++y)
    for (int x = 0; x < f.width; ++x) {
      const auto want = static_cast<std::uint16_t>((static_cast<std::uint64_t>(x + y) + f.frame_id) % 255);
      const auto got = f.pixels[static_cast<std::size_t>(y) * static_cast<std::size_t>(f.width) + static_cast<std::size_t>(x)];
      ASSERT_EQ(got, want) << "pixel " << x << "," << y << " of frame " << f.frame_id;
    }
}

}  // namespace

TEST(StandaloneCamera, IsDiscoveredAndOpenedBySerial) {
  const std::string address = loopback_alias(40);
  StandaloneCamera cam(address, "SP-ALONE-1");
  const RunResult r = run_scanpipe("cameras --json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  bool found = false;
  const auto listed = nlohmann::json::parse(r.out);
  for (const auto& c : listed["cameras"])
    if (c["serial"] == "SP-ALONE-1") {
      found = true;
      EXPECT_EQ(c["address"], address);
      EXPECT_EQ(c["protocol"], "GigEVision");
      EXPECT_EQ(c["vendor"], "Aravis");
    }
  EXPECT_TRUE(found) << r.out;
  const RunResult text = run_scanpipe("cameras");
  EXPECT_NE(text.out.find("SP-ALONE-1"), std::string::npos) << text.out;
  CameraSettings by_serial = cam.settings();
  by_serial.device = "SP-ALONE-1";
  AravisCamera opened(by_serial);
  EXPECT_EQ(opened.accepted().camera.serial, "SP-ALONE-1");
  CameraSettings nobody = cam.settings();
  nobody.device = "NO-SUCH-SERIAL";
  expect_error([&] { AravisCamera none(nobody); }, {"NO-SUCH-SERIAL", "SP-ALONE-1"});
}

TEST(StandaloneCamera, ConfigurationIsReadBackWithWhatItRounded) {
  StandaloneCamera cam(loopback_alias(41), "SP-ALONE-2");
  CameraSettings s = cam.settings();
  s.binning = 2;
  s.region = Region{16, 8, 200, 100};
  s.gain = 2.5;  // the camera's gain is whole steps
  s.packet_size = 1400;
  s.frame_rate = 20;
  AravisCamera opened(s, "SP-ALONE-2");
  const AcceptedSettings& a = opened.accepted();
  EXPECT_EQ(a.binning, 2);
  EXPECT_EQ(a.region.x, 16);
  EXPECT_EQ(a.region.width, 200);
  EXPECT_EQ(a.region.height, 100);
  EXPECT_DOUBLE_EQ(a.gain, 2);
  EXPECT_DOUBLE_EQ(a.exposure_us, 10000);
  bool gain_reported = false;
  for (const auto& r : a.settings) {
    if (r.feature == "Gain") {
      gain_reported = true;
      EXPECT_TRUE(r.adjusted);
      EXPECT_EQ(r.requested, "2.5");
      EXPECT_EQ(r.accepted, "2");
    }
    if (r.feature == "ExposureTime" || r.feature == "Region" || r.feature == "BinningHorizontal") {
      EXPECT_FALSE(r.adjusted) << r.feature;
    }
  }
  EXPECT_TRUE(gain_reported);
}

TEST(StandaloneCamera, ItsRampArrivesPixelByPixel) {
  StandaloneCamera cam(loopback_alias(42), "SP-ALONE-3");
  CameraSettings s = cam.settings();
  s.region = Region{0, 0, 320, 200};
  AravisCamera opened(s, "SP-ALONE-3");
  NoProjector none;
  std::vector<Frame> frames;
  capture_view(opened, none, few_patterns(), 0, [&](Frame&& f) { frames.push_back(std::move(f)); });
  ASSERT_EQ(frames.size(), pattern_frames(few_patterns()).size());
  for (const Frame& f : frames) {
    ASSERT_EQ(f.width, 320);
    ASSERT_EQ(f.height, 200);
    expect_ramp(f);
  }
}

TEST(StandaloneCamera, PacketLossIsRecoveredByReTriggering) {
  StandaloneCamera cam(loopback_alias(43), "SP-ALONE-4", 5);  // 0.5% of packets dropped
  AravisCamera opened(cam.lossy_settings(30, 400), "SP-ALONE-4");
  NoProjector none;
  std::size_t n = 0;
  for (std::size_t view = 0; view < 3; ++view)
    capture_view(opened, none, few_patterns(), view, [&](Frame&& f) {
      expect_ramp(f);
      ++n;
    });
  EXPECT_EQ(n, 3 * pattern_frames(few_patterns()).size());
  const StreamStats st = opened.stats();
  EXPECT_GT(st.retriggers, 0u) << "0.5% loss on 512x512 frames spoils most of them: some must have been re-triggered";
  std::printf("0.5%% packet loss: %zu frames, %llu re-triggers, %llu damaged, %llu timed out\n", n,
              static_cast<unsigned long long>(st.retriggers), static_cast<unsigned long long>(st.failures),
              static_cast<unsigned long long>(st.timeouts));
}

TEST(StandaloneCamera, PacketLossWithoutRetriesFailsTheViewByName) {
  StandaloneCamera cam(loopback_alias(44), "SP-ALONE-5", 100);  // 10%: no frame arrives whole
  AravisCamera opened(cam.lossy_settings(1, 300), "SP-ALONE-5");
  NoProjector none;
  std::size_t handed = 0;
  expect_error([&] { capture_view(opened, none, few_patterns(), 2, [&](Frame&&) { ++handed; }); },
               {"SP-ALONE-5", "view 2 pattern 0", "no complete frame after 2 triggers", "n_received_packets"});
  EXPECT_EQ(handed, 0u);
}

TEST(StandaloneCamera, KilledMidViewIsReportedWithinTwoSeconds) {
  StandaloneCamera cam(loopback_alias(45), "SP-ALONE-6");
  AravisCamera opened(cam.settings(), "SP-ALONE-6");
  NoProjector none;
  std::size_t handed = 0;
  std::chrono::steady_clock::time_point killed;
  std::string message;
  try {
    capture_view(opened, none, few_patterns(), 0, [&](Frame&&) {
      if (++handed == 2) {
        cam.stop(SIGKILL);
        killed = std::chrono::steady_clock::now();
      }
    });
  } catch (const Error& e) {
    message = e.what();
  }
  const double took = std::chrono::duration<double>(std::chrono::steady_clock::now() - killed).count();
  ASSERT_FALSE(message.empty());
  EXPECT_NE(message.find("SP-ALONE-6"), std::string::npos) << message;
  EXPECT_NE(message.find("view 0 pattern 2"), std::string::npos) << message;
  EXPECT_LT(took, 2.0) << message;
  std::printf("camera killed: reported after %.3f s\n", took);
}
