#pragma once
// Pattern sets: what the projector shows, the simulator renders and the decoder expects,
// in projection order. Gray code stripes (columns, optionally rows), each bit with its
// inverse for robust thresholding or against one white/black reference pair, then
// N-step phase shifting of a sinusoid with a given period; optionally the same steps at
// further periods (multi-frequency heterodyne), whose beats unwrap the phase without (or
// besides) the Gray code.
//
// Projector pixel (u, v) covers [u, u+1) x [v, v+1); column u carries Gray code
// gray(u) = u ^ (u >> 1), most significant bit first.
#include <cstdint>
#include <span>
#include <string>
#include <vector>

namespace scanpipe {

struct PatternSet {
  int width = 1280;            // projector resolution
  int height = 800;
  bool gray_columns = true;
  bool gray_rows = false;
  bool inverse = true;         // each Gray bit followed by its inverse
  int phase_steps = 4;         // 0 (none) or 3..12
  double phase_period = 16;    // projector pixels per fringe
  bool phase_rows = false;     // phase shifting along rows too (with gray_rows or heterodyne)
  // Multi-frequency (heterodyne) phase shifting: further periods, each longer than the
  // last and than phase_period, projected with the same steps. The beat of periods a < b,
  // a b / (b - a), is the period of their phase difference; the longest beat must cover
  // the projector (width, and height with phase_rows) to unwrap without the Gray code.
  // Example for 1280 columns: phase_period 16 with [18, 18.25] (beats 144 and 1314).
  std::vector<double> heterodyne_periods;
};

enum class FrameKind : std::uint8_t { White, Black, GrayColumn, GrayColumnInverse, GrayRow, GrayRowInverse, PhaseColumn, PhaseRow };

struct PatternFrame {
  FrameKind kind;
  int index = 0;   // Gray bit (0 = most significant) or phase step
  int period = 0;  // phase frames: 0 = phase_period, i = heterodyne_periods[i - 1]
};

// The fringe period of phase frame `f` (projector pixels).
double frame_period(const PatternSet& set, const PatternFrame& f);

// Heterodyne unwrapping, coarse to fine: the beats of consecutive periods (phase_period,
// heterodyne_periods...), longest first, then phase_period itself. Each level's wrapped
// phase is the difference of its two periods' phases; the first must span the extent.
struct HeterodyneLevel {
  double period;
  int a, b;  // period indices (0 = phase_period) whose phase difference it is; b = -1: a's own phase
};
std::vector<HeterodyneLevel> heterodyne_levels(const PatternSet& set);

// Bits needed to code `extent` stripes: ceil(log2(extent)).
int gray_bits(int extent);
inline std::uint32_t gray_code(std::uint32_t x) { return x ^ (x >> 1); }
std::uint32_t gray_decode(std::uint32_t g);

// Throws Error naming the field when the set is not usable (e.g. phase_steps = 2).
void validate(const PatternSet& set);

// The frames in projection order: white, black, Gray columns (and inverses), Gray rows,
// phase steps along columns (each period in turn), then along rows.
std::vector<PatternFrame> pattern_frames(const PatternSet& set);

// Projected intensity in [0, 1] at continuous projector coordinates (u, v) (the sinusoid
// is exact at any sub-pixel position; stripes are sharp at integer columns).
double pattern_intensity(const PatternSet& set, const PatternFrame& frame, double u, double v);

// The frame as an 8-bit projector image, row-major width x height (pixel centres).
std::vector<std::uint8_t> pattern_image(const PatternSet& set, const PatternFrame& frame);

// A short name for manifests and file names: "white", "gray-col-03", "phase-col-2" ...
std::string frame_name(const PatternFrame& frame);

}  // namespace scanpipe
