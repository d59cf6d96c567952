// Pattern sets shared by projector, simulator and decoder.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "core/patterns.hpp"
#include "support.hpp"

using namespace scanpipe;
using namespace scanpipe::test;

TEST(Patterns, GrayCodeRoundTripsAndNeighboursDifferInOneBit) {
  for (std::uint32_t x = 0; x < 5000; ++x) {
    EXPECT_EQ(gray_decode(gray_code(x)), x);
    EXPECT_EQ(__builtin_popcount(gray_code(x) ^ gray_code(x + 1)), 1);
  }
  EXPECT_EQ(gray_bits(1280), 11);
  EXPECT_EQ(gray_bits(1024), 10);
  EXPECT_EQ(gray_bits(912), 10);
}

TEST(Patterns, FramesInProjectionOrder) {
  PatternSet s;  // 1280 columns, inverse, 4 phase steps
  const auto f = pattern_frames(s);
  ASSERT_EQ(f.size(), 2u + 2 * 11 + 4);
  EXPECT_EQ(f[0].kind, FrameKind::White);
  EXPECT_EQ(f[1].kind, FrameKind::Black);
  EXPECT_EQ(f[2].kind, FrameKind::GrayColumn);
  EXPECT_EQ(f[3].kind, FrameKind::GrayColumnInverse);
  EXPECT_EQ(f.back().kind, FrameKind::PhaseColumn);
  EXPECT_EQ(frame_name(f[3]), "gray-col-00-inv");
  s.inverse = false;
  s.gray_rows = true;
  s.phase_rows = true;
  s.phase_steps = 8;
  EXPECT_EQ(pattern_frames(s).size(), 2u + 11 + 10 + 8 + 8);
}

TEST(Patterns, StripesDecodeToTheColumnAndPhaseIsTheSinusoid) {
  PatternSet s;
  s.width = 912;
  s.height = 1140;
  const auto frames = pattern_frames(s);
  for (int u : {0, 1, 2, 455, 456, 911}) {
    std::uint32_t g = 0;
    for (const auto& f : frames)
      if (f.kind == FrameKind::GrayColumn) {
        const double on = pattern_intensity(s, f, u + 0.5, 3.5);
        const PatternFrame inv{FrameKind::GrayColumnInverse, f.index};
        EXPECT_DOUBLE_EQ(on + pattern_intensity(s, inv, u + 0.5, 3.5), 1.0);
        g = (g << 1) | static_cast<std::uint32_t>(on > 0.5);
      }
    EXPECT_EQ(gray_decode(g), static_cast<std::uint32_t>(u));
  }
  // The N-step phase recovers the coordinate: atan2(sum I_k sin, sum I_k cos) = 2 pi u / period.
  for (double u : {0.25, 7.5, 100.125}) {
    double sn = 0, cs = 0;
    for (int k = 0; k < s.phase_steps; ++k) {
      const double I = pattern_intensity(s, {FrameKind::PhaseColumn, k}, u, 0);
      sn += I * std::sin(2 * std::numbers::pi * k / s.phase_steps);
      cs += I * std::cos(2 * std::numbers::pi * k / s.phase_steps);
    }
    double phi = std::atan2(sn, cs);
    if (phi < 0) phi += 2 * std::numbers::pi;
    EXPECT_NEAR(phi, std::fmod(2 * std::numbers::pi * u / s.phase_period, 2 * std::numbers::pi), 1e-12);
  }
  const auto img = pattern_image(s, frames[0]);
  ASSERT_EQ(img.size(), 912u * 1140u);
  EXPECT_EQ(img[12345], 255);
}

TEST(Patterns, BadSetsNameTheField) {
  PatternSet s;
  s.phase_steps = 2;
  expect_error([&] { pattern_frames(s); }, {"patterns.phase_steps", "3..12"});
  s = PatternSet{};
  s.phase_period = 1;
  expect_error([&] { pattern_frames(s); }, {"patterns.phase_period"});
  s = PatternSet{};
  s.width = 0;
  expect_error([&] { pattern_frames(s); }, {"patterns.width"});
}
