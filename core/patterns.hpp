#pragma once
// Pattern sets: what the projector shows, the simulator renders and the decoder expects,
// in projection order. Gray code stripes (columns, optionally rows), each bit with its
// inverse for robust thresholding or against one white/black reference pair, then
// N-step phase shifting of a sinusoid with a given period.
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
  bool phase_rows = false;     // phase shifting along rows too (with gray_rows)
};

enum class FrameKind : std::uint8_t { White, Black, GrayColumn, GrayColumnInverse, GrayRow, GrayRowInverse, PhaseColumn, PhaseRow };

struct PatternFrame {
  FrameKind kind;
  int index = 0;  // Gray bit (0 = most significant) or phase step
};

// Bits needed to code `extent` stripes: ceil(log2(extent)).
int gray_bits(int extent);
inline std::uint32_t gray_code(std::uint32_t x) { return x ^ (x >> 1); }
std::uint32_t gray_decode(std::uint32_t g);

// Throws Error naming the field when the set is not usable (e.g. phase_steps = 2).
void validate(const PatternSet& set);

// The frames in projection order: white, black, Gray columns (and inverses), Gray rows,
// phase steps along columns, then along rows.
std::vector<PatternFrame> pattern_frames(const PatternSet& set);

// Projected intensity in [0, 1] at continuous projector coordinates (u, v) (the sinusoid
// is exact at any sub-pixel position; stripes are sharp at integer columns).
double pattern_intensity(const PatternSet& set, const PatternFrame& frame, double u, double v);

// The frame as an 8-bit projector image, row-major width x height (pixel centres).
std::vector<std::uint8_t> pattern_image(const PatternSet& set, const PatternFrame& frame);

// A short name for manifests and file names: "white", "gray-col-03", "phase-col-2" ...
std::string frame_name(const PatternFrame& frame);

}  // namespace scanpipe
