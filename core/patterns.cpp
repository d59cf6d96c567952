#include "core/patterns.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>

#include <fmt/format.h>

#include "core/error.hpp"

namespace scanpipe {

int gray_bits(int extent) {
  int b = 0;
  while ((1 << b) < extent) ++b;
  return b;
}

std::uint32_t gray_decode(std::uint32_t g) {
  for (std::uint32_t shift = 1; shift < 32; shift <<= 1) g ^= g >> shift;
  return g;
}

void validate(const PatternSet& s) {
  if (s.width < 2 || s.width > 65536) throw Error("", "patterns.width", fmt::format("{} is not a projector width", s.width));
  if (s.height < 2 || s.height > 65536) throw Error("", "patterns.height", fmt::format("{} is not a projector height", s.height));
  if (s.phase_steps != 0 && (s.phase_steps < 3 || s.phase_steps > 12))
    throw Error("", "patterns.phase_steps", fmt::format("must be 0 or 3..12, got {}", s.phase_steps));
  if (s.phase_steps > 0 && !(s.phase_period >= 2))
    throw Error("", "patterns.phase_period", fmt::format("must be at least 2 projector pixels, got {}", s.phase_period));
  if (!s.gray_columns && !s.gray_rows) throw Error("", "patterns.gray_columns", "a set needs Gray code columns or rows");
  if (s.phase_rows && !s.gray_rows) throw Error("", "patterns.phase_rows", "row phase shifting needs Gray code rows to unwrap it");
}

std::vector<PatternFrame> pattern_frames(const PatternSet& s) {
  validate(s);
  std::vector<PatternFrame> f{{FrameKind::White, 0}, {FrameKind::Black, 0}};
  auto gray = [&](FrameKind k, FrameKind inv, int extent) {
    for (int b = 0; b < gray_bits(extent); ++b) {
      f.push_back({k, b});
      if (s.inverse) f.push_back({inv, b});
    }
  };
  if (s.gray_columns) gray(FrameKind::GrayColumn, FrameKind::GrayColumnInverse, s.width);
  if (s.gray_rows) gray(FrameKind::GrayRow, FrameKind::GrayRowInverse, s.height);
  for (int k = 0; k < s.phase_steps; ++k) f.push_back({FrameKind::PhaseColumn, k});
  if (s.phase_rows)
    for (int k = 0; k < s.phase_steps; ++k) f.push_back({FrameKind::PhaseRow, k});
  return f;
}

double pattern_intensity(const PatternSet& s, const PatternFrame& fr, double u, double v) {
  auto bit = [](double x, int extent, int b) {
    const int bits = gray_bits(extent);
    const auto c = static_cast<std::uint32_t>(std::clamp(std::floor(x), 0.0, static_cast<double>(extent - 1)));
    return static_cast<double>((gray_code(c) >> (bits - 1 - b)) & 1u);
  };
  // The sinusoid's phase at coordinate x: 2 pi x / period, shifted by 2 pi k / N per step.
  auto phase = [&](double x, int k) {
    return 0.5 + 0.5 * std::cos(2 * std::numbers::pi * (x / s.phase_period - static_cast<double>(k) / s.phase_steps));
  };
  switch (fr.kind) {
    case FrameKind::White: return 1.0;
    case FrameKind::Black: return 0.0;
    case FrameKind::GrayColumn: return bit(u, s.width, fr.index);
    case FrameKind::GrayColumnInverse: return 1.0 - bit(u, s.width, fr.index);
    case FrameKind::GrayRow: return bit(v, s.height, fr.index);
    case FrameKind::GrayRowInverse: return 1.0 - bit(v, s.height, fr.index);
    case FrameKind::PhaseColumn: return phase(u, fr.index);
    case FrameKind::PhaseRow: return phase(v, fr.index);
  }
  return 0.0;
}

std::vector<std::uint8_t> pattern_image(const PatternSet& s, const PatternFrame& fr) {
  validate(s);
  std::vector<std::uint8_t> img(static_cast<std::size_t>(s.width) * static_cast<std::size_t>(s.height));
  for (int y = 0; y < s.height; ++y)
    for (int x = 0; x < s.width; ++x)
      img[static_cast<std::size_t>(y) * static_cast<std::size_t>(s.width) + static_cast<std::size_t>(x)] =
          static_cast<std::uint8_t>(std::lround(255.0 * pattern_intensity(s, fr, x + 0.5, y + 0.5)));
  return img;
}

std::string frame_name(const PatternFrame& f) {
  switch (f.kind) {
    case FrameKind::White: return "white";
    case FrameKind::Black: return "black";
    case FrameKind::GrayColumn: return fmt::format("gray-col-{:02}", f.index);
    case FrameKind::GrayColumnInverse: return fmt::format("gray-col-{:02}-inv", f.index);
    case FrameKind::GrayRow: return fmt::format("gray-row-{:02}", f.index);
    case FrameKind::GrayRowInverse: return fmt::format("gray-row-{:02}-inv", f.index);
    case FrameKind::PhaseColumn: return fmt::format("phase-col-{}", f.index);
    case FrameKind::PhaseRow: return fmt::format("phase-row-{}", f.index);
  }
  return "?";
}

}  // namespace scanpipe
