// The simulated rig on the wire: a GigE Vision client (acquire/'s GigeSource, on Aravis)
// captures views from the fake camera over loopback; replay reads recordings back.
#include <gtest/gtest.h>

#include <cmath>

#include "acquire/acquire.hpp"
#include "reconstruct/reconstruct.hpp"
#include "sim/camera.hpp"
#include "sim/record.hpp"
#include "sim/render.hpp"
#include "sim_support.hpp"
#include "support.hpp"

using namespace scanpipe;
using namespace scanpipe::sim;
using namespace scanpipe::test;

namespace {
Rig small_rig() {
  Rig r = rig_of(320, 240, 700, 256, 160, 500);
  r.turntable.angles_deg = {0, 20};
  return r;
}
}  // namespace

TEST(SimCamera, ClientReceivesTheRenderedFramesInOrder) {
  const Rig rig = small_rig();
  const Renderer ren(rig, builtin_part());
  // Two fakes on one address collide (docs/aravis.md): this suite alone serves one and
  // CTest runs it alone (RUN_SERIAL); the serial check proves which camera answered.
  FakeCameraServer server(ren, "127.0.0.1", "SCANPIPE-TEST-1");
  GigeOptions o;
  o.expected_serial = "SCANPIPE-TEST-1";
  GigeSource camera(o);
  for (std::size_t view : {std::size_t{0}, std::size_t{1}}) {
    server.select_view(view);
    const std::size_t n = server.frames_per_view();
    ASSERT_GT(n, 20u);
    Decoder dec(rig.patterns, rig.camera.width, rig.camera.height, rig.camera.bit_depth);
    for (std::size_t f = 0; f < n; ++f) {
      const Frame got = camera.next();
      ASSERT_EQ(got.width, 320);
      ASSERT_EQ(got.height, 240);
      EXPECT_EQ(got.pixels, server.frame(f)) << "view " << view << " frame " << f << " differs from the rendered frame";
      dec.add(got.pixels.data());
    }
    // The captured view decodes like the rendered one: columns match the ground truth.
    const DecodedView d = dec.finish();
    const ViewGeometry g = ren.geometry(view);
    double sum2 = 0;
    std::size_t valid = 0;
    for (std::size_t i = 0; i < g.centre.size(); ++i)
      if (!std::isnan(d.column[i]) && g.centre[i].hit && std::abs(d.column[i] - g.centre[i].projector.x()) < 1) {
        sum2 += std::pow(d.column[i] - g.centre[i].projector.x(), 2);
        ++valid;
      }
    EXPECT_GT(valid, 5000u);
    EXPECT_LT(std::sqrt(sum2 / static_cast<double>(valid)), 0.1);
  }
  EXPECT_EQ(server.frames_served(), 2 * server.frames_per_view() + camera.retriggers());
  GigeOptions wrong;
  wrong.expected_serial = "SOMEONE-ELSE";
  expect_error([&] { GigeSource other(wrong); }, {"SCANPIPE-TEST-1 answered", "SOMEONE-ELSE"});
}

TEST(Replay, ReadsARecordingBackFrameByFrame) {
  Scratch s;
  Rig rig = small_rig();
  rig.turntable.angles_deg = {10};
  const Renderer ren(rig, builtin_part());
  render_recording(ren, s.path("rec"));
  ReplaySource replay(s.path("rec"), 0);
  const ViewGeometry g = ren.geometry(0);
  const auto frames = pattern_frames(rig.patterns);
  for (std::size_t f = 0; f < frames.size(); ++f) {
    const Frame got = replay.next();
    EXPECT_EQ(got.index, f);
    EXPECT_EQ(got.pixels, ren.shade(g, frames[f], 0, f)) << f;  // PNG is lossless
  }
  expect_error([&] { replay.next(); }, {"no more frames"});
  expect_error([&] { ReplaySource(s.path("rec"), 3); }, {"3 is not a view"});
}

TEST(SimCamera, AFrameOutlivesTheViewItCameFrom) {
  const Rig rig = small_rig();
  const Renderer ren(rig, builtin_part());
  FakeCameraServer server(ren, "127.0.0.1", "SCANPIPE-TEST-2");
  // Bound to a reference on purpose: with a reference into the server's frames (the old
  // API) this dangles once select_view replaces them, which the ASan build reports.
  const auto& kept = server.frame(3);
  server.select_view(1);
  const auto patterns = pattern_frames(rig.patterns);
  EXPECT_EQ(kept, ren.shade(ren.geometry(0), patterns[3], 0, 3));
  EXPECT_NE(kept, server.frame(3));
}
