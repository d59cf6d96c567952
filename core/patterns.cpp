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
  const bool heterodyne = !s.heterodyne_periods.empty();
  if (heterodyne) {
    if (s.phase_steps == 0) throw Error("", "patterns.heterodyne_periods", "heterodyne phase shifting needs phase_steps 3..12");
    if (s.heterodyne_periods.size() > 7)
      throw Error("", "patterns.heterodyne_periods", fmt::format("at most 7 further periods, got {}", s.heterodyne_periods.size()));
    double last = s.phase_period;
    for (std::size_t i = 0; i < s.heterodyne_periods.size(); ++i) {
      const double p = s.heterodyne_periods[i];
      if (!(p > last))
        throw Error("", fmt::format("patterns.heterodyne_periods[{}]", i),
                    fmt::format("{} must be longer than the period before it ({})", p, last));
      last = p;
    }
    const double span = heterodyne_levels(s).front().period;
    const int extent = s.phase_rows ? std::max(s.width, s.height) : s.width;
    if (span < extent)
      throw Error("", "patterns.heterodyne_periods",
                  fmt::format("the longest beat is {:.1f} projector pixels, shorter than the {} it must unwrap", span, extent));
  }
  if (!s.gray_columns && !s.gray_rows && !heterodyne)
    throw Error("", "patterns.gray_columns", "a set needs Gray code columns or rows, or heterodyne periods");
  if (s.phase_rows && !s.gray_rows && !heterodyne)
    throw Error("", "patterns.phase_rows", "row phase shifting needs Gray code rows or heterodyne periods to unwrap it");
}

double frame_period(const PatternSet& s, const PatternFrame& f) {
  return f.period == 0 ? s.phase_period : s.heterodyne_periods[static_cast<std::size_t>(f.period - 1)];
}

std::vector<HeterodyneLevel> heterodyne_levels(const PatternSet& s) {
  std::vector<HeterodyneLevel> levels;
  double a = s.phase_period;
  for (std::size_t i = 0; i < s.heterodyne_periods.size(); ++i) {
    const double b = s.heterodyne_periods[i];
    levels.push_back({a * b / (b - a), static_cast<int>(i), static_cast<int>(i) + 1});
    a = b;
  }
  std::stable_sort(levels.begin(), levels.end(), [](const auto& x, const auto& y) { return x.period > y.period; });
  levels.push_back({s.phase_period, 0, -1});
  return levels;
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
  const int periods = 1 + static_cast<int>(s.heterodyne_periods.size());
  auto phase = [&](FrameKind k) {
    for (int p = 0; p < periods; ++p)
      for (int i = 0; i < s.phase_steps; ++i) f.push_back({k, i, p});
  };
  phase(FrameKind::PhaseColumn);
  if (s.phase_rows) phase(FrameKind::PhaseRow);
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
    return 0.5 + 0.5 * std::cos(2 * std::numbers::pi * (x / frame_period(s, fr) - static_cast<double>(k) / s.phase_steps));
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
    case FrameKind::PhaseColumn: return f.period ? fmt::format("phase-col-f{}-{}", f.period, f.index) : fmt::format("phase-col-{}", f.index);
    case FrameKind::PhaseRow: return f.period ? fmt::format("phase-row-f{}-{}", f.period, f.index) : fmt::format("phase-row-{}", f.index);
  }
  return "?";
}

}  // namespace scanpipe
