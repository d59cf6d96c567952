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

TEST(Patterns, HeterodyneFramesAndBeats) {
  PatternSet s;  // 1280 columns
  s.gray_columns = false;
  s.phase_period = 16;
  s.heterodyne_periods = {18, 18.25};
  const auto f = pattern_frames(s);
  ASSERT_EQ(f.size(), 2u + 3 * 4);  // white, black, 4 steps at each of 3 periods
  EXPECT_EQ(f[2].period, 0);
  EXPECT_EQ(f[6].period, 1);
  EXPECT_EQ(f[13].period, 2);
  EXPECT_EQ(frame_name(f[2]), "phase-col-0");
  EXPECT_EQ(frame_name(f[7]), "phase-col-f1-1");
  EXPECT_DOUBLE_EQ(frame_period(s, f[13]), 18.25);
  // Beats 16*18/2 = 144 and 18*18.25/0.25 = 1314, coarse to fine, then the period itself.
  const auto levels = heterodyne_levels(s);
  ASSERT_EQ(levels.size(), 3u);
  EXPECT_DOUBLE_EQ(levels[0].period, 1314);
  EXPECT_EQ(levels[0].a, 1);
  EXPECT_EQ(levels[0].b, 2);
  EXPECT_DOUBLE_EQ(levels[1].period, 144);
  EXPECT_DOUBLE_EQ(levels[2].period, 16);
  EXPECT_EQ(levels[2].b, -1);
  // Each period's phase difference is the beat's phase: at u, 2 pi u (1/a - 1/b).
  const double u = 1000.3;
  auto phase = [&](int period) {
    double sn = 0, cs = 0;
    for (int k = 0; k < 4; ++k) {
      const double I = pattern_intensity(s, {FrameKind::PhaseColumn, k, period}, u, 0);
      sn += I * std::sin(2 * std::numbers::pi * k / 4);
      cs += I * std::cos(2 * std::numbers::pi * k / 4);
    }
    return std::atan2(sn, cs);
  };
  const double beat = std::remainder(phase(1) - phase(2), 2 * std::numbers::pi);
  EXPECT_NEAR(beat, std::remainder(2 * std::numbers::pi * u / 1314, 2 * std::numbers::pi), 1e-9);
}

TEST(Patterns, BadHeterodyneSetsNameTheField) {
  PatternSet s;
  s.gray_columns = false;
  expect_error([&] { pattern_frames(s); }, {"patterns.gray_columns", "heterodyne"});
  s.heterodyne_periods = {18, 17};
  expect_error([&] { pattern_frames(s); }, {"patterns.heterodyne_periods[1]", "longer than the period before it"});
  s.heterodyne_periods = {18};  // one beat of 144: too short for 1280 columns
  expect_error([&] { pattern_frames(s); }, {"patterns.heterodyne_periods", "144.0", "1280"});
  s.heterodyne_periods = {16.2};  // beat 1296 covers the width...
  EXPECT_NO_THROW(pattern_frames(s));
  s.phase_rows = true;  // ... and rows, 800
  EXPECT_NO_THROW(pattern_frames(s));
  s.phase_steps = 0;
  expect_error([&] { pattern_frames(s); }, {"patterns.heterodyne_periods", "phase_steps"});
}
