#include "reconstruct/reconstruct.hpp"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <limits>
#include <numbers>

#include <fmt/format.h>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/camera_model.hpp"
#include "core/error.hpp"
#include "core/io_detail.hpp"
#include "core/normals.hpp"
#include "core/simd.hpp"

namespace scanpipe {

const char* reason_name(Invalid r) {
  switch (r) {
    case Invalid::None: return "valid";
    case Invalid::Shadow: return "shadow";
    case Invalid::LowModulation: return "low_modulation";
    case Invalid::Saturated: return "saturated";
    case Invalid::Disagree: return "disagree";
    case Invalid::Isolated: return "isolated";
  }
  return "?";
}

std::array<std::size_t, kReasons> DecodedView::reason_counts() const {
  std::array<std::size_t, kReasons> n{};
  for (const Invalid r : reason) ++n[static_cast<std::size_t>(r)];
  return n;
}

DecodeMapFiles DecodeMapFiles::in(const std::string& dir) {
  namespace fs = std::filesystem;
  return {(fs::path(dir) / "column.png").string(), (fs::path(dir) / "reasons.png").string(), (fs::path(dir) / "quality.png").string()};
}

void write_decode_maps(const DecodedView& v, const DecodeMapFiles& files) {
  const std::size_t n = static_cast<std::size_t>(v.width) * static_cast<std::size_t>(v.height);
  auto write = [&](const std::string& path, const cv::Mat& bgr) {
    std::vector<std::uint8_t> png;
    if (!cv::imencode(".png", bgr, png)) throw Error(path, "", "PNG encoding failed");
    detail::write_file_atomically(path, [&](std::FILE* f) { detail::write_all(f, png.data(), png.size(), path); });
  };
  // False colour of a value over [lo, hi], black where the pixel is invalid.
  auto false_colour = [&](const std::vector<float>& value, float lo, float hi) {
    cv::Mat level(v.height, v.width, CV_8U), colour;
    const float scale = 255.0f / std::max(hi - lo, 1e-6f);
    for (std::size_t i = 0; i < n; ++i)
      level.data[i] = static_cast<std::uint8_t>(std::clamp(std::isnan(value[i]) ? 0.0f : (value[i] - lo) * scale, 0.0f, 255.0f));
    cv::applyColorMap(level, colour, cv::COLORMAP_TURBO);
    for (std::size_t i = 0; i < n; ++i)
      if (v.reason[i] != Invalid::None) colour.at<cv::Vec3b>(static_cast<int>(i)) = cv::Vec3b(0, 0, 0);
    return colour;
  };
  // The columns seen, first to last, over the whole colour scale.
  float first = std::numeric_limits<float>::infinity(), last = -first;
  for (float c : v.column)
    if (!std::isnan(c)) {
      first = std::min(first, c);
      last = std::max(last, c);
    }
  if (!(first <= last)) first = last = 0;
  write(files.column, false_colour(v.column, first, last));
  write(files.quality, false_colour(v.quality, 0, 64));
  cv::Mat reasons(v.height, v.width, CV_8UC3);
  float bright = 1;
  for (float w : v.intensity) bright = std::max(bright, w);
  // BGR, by reason: (valid), shadow blue, low modulation yellow, saturated red, disagreeing magenta, isolated cyan.
  const std::array<cv::Vec3b, kReasons> palette{cv::Vec3b(0, 0, 0), cv::Vec3b(160, 40, 0), cv::Vec3b(0, 220, 255),
                                                cv::Vec3b(0, 0, 255), cv::Vec3b(255, 0, 255), cv::Vec3b(255, 255, 0)};
  for (std::size_t i = 0; i < n; ++i) {
    const auto gray = static_cast<std::uint8_t>(std::clamp(v.intensity[i] / bright * 255.0f, 0.0f, 255.0f));
    reasons.at<cv::Vec3b>(static_cast<int>(i)) =
        v.reason[i] == Invalid::None ? cv::Vec3b(gray, gray, gray) : palette[static_cast<std::size_t>(v.reason[i])];
  }
  write(files.reasons, reasons);
}

std::size_t DecodedView::valid() const {
  return static_cast<std::size_t>(std::count(reason.begin(), reason.end(), Invalid::None));
}

namespace {
constexpr float kTwoPi = 2 * std::numbers::pi_v<float>;

// atan2 in [0, 2 pi), branch-free enough to pipeline: a degree-11 odd minimax polynomial
// for atan on [0, 1], mapped to the octants (worst error measured 2.1e-6 rad, 5e-6
// projector pixels at a 16 px period).
inline float phase_of(float y, float x) {
  // Selects rather than branches, so that the decoder's pixel loop vectorizes.
  const float ax = std::abs(x), ay = std::abs(y);
  const float lo = std::min(ax, ay), hi = std::max(ax, ay);
  const float a = lo / std::max(hi, 1e-30f);
  const float s = a * a;
  float r = ((((((-0.01172120f * s + 0.05265332f) * s - 0.11643287f) * s + 0.19354346f) * s - 0.33262347f) * s + 0.99997726f) * a);
  r = ay > ax ? 0.5f * std::numbers::pi_v<float> - r : r;
  r = x < 0 ? std::numbers::pi_v<float> - r : r;
  r = y < 0 ? kTwoPi - r : r;
  return r >= kTwoPi ? r - kTwoPi : r;
}

// The first decoding pass over pixels [begin, end): references, modulation, the reason a
// pixel is invalid and, for Gray-code-only sets, the column. Plain pointers and values, so
// that the loop vectorizes (in AVX2 where the CPU has it).
struct FirstPass {
  const std::uint16_t *white, *black, *code;
  const std::uint8_t* saturated;
  const float *sn, *cs;
  float *column, *quality, *intensity;
  Invalid* reason;
  float to8, full, modulation_scale, min_contrast, min_modulation, inv_noise, period, extent;
  bool gray_only;
};

SCANPIPE_TARGET_CLONES void first_pass(const FirstPass& p, long begin, long end) {
  constexpr float nan = std::numeric_limits<float>::quiet_NaN();
  const float period = p.period, inv_period = 1.0f / period, to_pixels = period / kTwoPi;
  const float to8 = p.to8, full = p.full, modulation_scale = p.modulation_scale, min_contrast = p.min_contrast;
  const float min_modulation = p.min_modulation, inv_noise = p.inv_noise, extent = p.extent;
  const bool gray_only = p.gray_only;
  const std::uint16_t *const white = p.white, *const black = p.black, *const code = p.code;
  const std::uint8_t* const saturated = p.saturated;
  const float *const sn0 = p.sn, *const cs0 = p.cs;
  float *const column = p.column, *const quality = p.quality, *const intensity = p.intensity;
  Invalid* const reason = p.reason;
#pragma omp simd
  for (long i = begin; i < end; ++i) {
    const float w = white[i], b = black[i];
    intensity[i] = w;
    const float contrast = (w - b) * to8;
    // I_k = A + B cos(phi - 2 pi k / N): the sums are N B / 2 (sin phi, cos phi).
    const float modulation = modulation_scale * std::sqrt(sn0[i] * sn0[i] + cs0[i] * cs0[i]);
    quality[i] = modulation * inv_noise;
    std::uint32_t g = code[i];  // Gray to binary (16-bit codes)
    g ^= g >> 1;
    g ^= g >> 2;
    g ^= g >> 4;
    g ^= g >> 8;
    const float stripe = static_cast<float>(g) + 0.5f;  // stripe u covers [u, u+1)
    // The fringe order that puts the phase position nearest the stripe's centre: a Gray
    // code off by one stripe at an edge then costs nothing. (stripe - frac) / period is
    // above -1, so the shifted truncation is a rounding.
    const float frac = phase_of(sn0[i], cs0[i]) * to_pixels;
    const float order = static_cast<float>(static_cast<int>((stripe - frac) * inv_period + 8.5f) - 8);
    const float x = order * period + frac;
    const bool ok = (!gray_only) | ((std::abs(x - stripe) <= 1.0f) & (x >= 0.0f) & (x <= extent));
    // The first failed test in order: shadow, saturation, low modulation, disagreement.
    std::uint8_t why = ok ? 0 : static_cast<std::uint8_t>(Invalid::Disagree);
    why = modulation < min_modulation ? static_cast<std::uint8_t>(Invalid::LowModulation) : why;
    why = ((saturated[i] != 0) | (w >= full)) ? static_cast<std::uint8_t>(Invalid::Saturated) : why;
    why = contrast < min_contrast ? static_cast<std::uint8_t>(Invalid::Shadow) : why;
    reason[i] = static_cast<Invalid>(why);
    column[i] = ((why == 0) & gray_only) ? x - 0.5f : nan;  // OpenCV convention: column centres at integers
  }
}

// Marks the valid pixels of one row that agree with fewer than three neighbours: within
// `near` above or below, `far` beside or diagonally (NaN compares false: invalid
// neighbours never agree). `up` and `down` are the rows around (rows of NaN outside).
SCANPIPE_TARGET_CLONES void mark_isolated(const float* up, const float* mid, const float* down, Invalid* why, int width,
                                          float near, float far) {
  auto agreeing = [&](int x, int lo, int hi) {
    const float c = mid[x];
    int n = (std::abs(up[x] - c) <= near) + (std::abs(down[x] - c) <= near);
    for (int dx = lo; dx <= hi; dx += 2) {
      const int xx = x + dx;
      n += (std::abs(up[xx] - c) <= far) + (std::abs(mid[xx] - c) <= far) + (std::abs(down[xx] - c) <= far);
    }
    return n;
  };
  // Interior pixels without bounds tests, so that the loop vectorizes.
#pragma omp simd
  for (int x = 1; x < width - 1; ++x) {
    const float c = mid[x];
    const int n = (std::abs(up[x] - c) <= near) + (std::abs(down[x] - c) <= near) + (std::abs(up[x - 1] - c) <= far) +
                  (std::abs(mid[x - 1] - c) <= far) + (std::abs(down[x - 1] - c) <= far) + (std::abs(up[x + 1] - c) <= far) +
                  (std::abs(mid[x + 1] - c) <= far) + (std::abs(down[x + 1] - c) <= far);
    why[x] = why[x] == Invalid::None && n < 3 ? Invalid::Isolated : why[x];
  }
  if (why[0] == Invalid::None && agreeing(0, 1, width > 1 ? 1 : 0) < 3) why[0] = Invalid::Isolated;
  if (width > 1 && why[width - 1] == Invalid::None && agreeing(width - 1, -1, -1) < 3) why[width - 1] = Invalid::Isolated;
}

// One Gray bit appended to the codes over pixels [begin, end): 1 where the stripe frame
// is brighter than its inverse (`keep` 0 starts the codes).
template <typename Pixel>
SCANPIPE_TARGET_CLONES void add_gray_bit(std::uint16_t* code, const Pixel* stripe, const Pixel* inverse, std::uint16_t keep, long begin,
                                         long end) {
#pragma omp simd
  for (long i = begin; i < end; ++i) code[i] = static_cast<std::uint16_t>(((code[i] & keep) << 1) | (stripe[i] > inverse[i] ? 1 : 0));
}

// One phase step folded into the sums over pixels [begin, end): sum += (sin, cos) * I
// (`keep` 0 starts the sums), and the saturation flags.
template <typename Pixel>
SCANPIPE_TARGET_CLONES void add_phase_step(const Pixel* px, float* sn, float* cs, std::uint8_t* saturated, long begin, long end, float s,
                                           float c, float keep, unsigned saturation) {
#pragma omp simd
  for (long i = begin; i < end; ++i) {
    const float value = static_cast<float>(px[i]);
    sn[i] = keep * sn[i] + s * value;
    cs[i] = keep * cs[i] + c * value;
    saturated[i] |= px[i] >= saturation;
  }
}

// Each valid value replaced by the centre value of the plane fitted (least squares) to it
// and its 3 x 3 neighbours within `tolerance` of it: a ninth of the noise variance where
// all nine agree, unbiased wherever the map is linear (a plane seen by both devices is
// close to it), and no mixing across steps. Fewer than five agreeing: kept as it is.
void fit_locally(const float* in, float* out, int w, int h, float tolerance) {
#pragma omp parallel for schedule(static)
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      const std::size_t i = static_cast<std::size_t>(y) * static_cast<std::size_t>(w) + static_cast<std::size_t>(x);
      const float c = in[i];
      out[i] = c;
      if (std::isnan(c)) continue;
      // Sums over the agreeing samples of 1, dx, dy, dx^2, dy^2, dx dy, v, v dx, v dy
      // (v relative to the centre: well conditioned in float).
      double n = 0, sx = 0, sy = 0, sxx = 0, syy = 0, sxy = 0, sv = 0, svx = 0, svy = 0;
      for (int dy = -1; dy <= 1; ++dy) {
        const int yy = y + dy;
        if (yy < 0 || yy >= h) continue;
        for (int dx = -1; dx <= 1; ++dx) {
          const int xx = x + dx;
          if (xx < 0 || xx >= w) continue;
          const float v = in[static_cast<std::size_t>(yy) * static_cast<std::size_t>(w) + static_cast<std::size_t>(xx)] - c;
          if (!(std::abs(v) <= tolerance * (1 + std::abs(dx)))) continue;
          n += 1;
          sx += dx;
          sy += dy;
          sxx += dx * dx;
          syy += dy * dy;
          sxy += dx * dy;
          sv += v;
          svx += v * dx;
          svy += v * dy;
        }
      }
      if (n < 5) continue;
      // The intercept of [n sx sy; sx sxx sxy; sy sxy syy] [a b c] = [sv svx svy] (Cramer).
      const double det = n * (sxx * syy - sxy * sxy) - sx * (sx * syy - sxy * sy) + sy * (sx * sxy - sxx * sy);
      if (std::abs(det) < 1e-9) continue;
      const double a = (sv * (sxx * syy - sxy * sxy) - sx * (svx * syy - sxy * svy) + sy * (svx * sxy - sxx * svy)) / det;
      out[i] = static_cast<float>(c + a);
    }
}

std::size_t pixels_of(int w, int h) { return static_cast<std::size_t>(w) * static_cast<std::size_t>(h); }
}  // namespace

float wrapped_phase(float sum_sin, float sum_cos) { return phase_of(sum_sin, sum_cos); }

void validate(const DecodeOptions& o) {
  if (!(o.gamma > 0)) throw Error("", "gamma", "must be positive");
  if (o.response.empty()) return;
  if (o.gamma != 1.0) throw Error("", "response", "give a gamma or a measured response, not both");
  const auto& r = o.response;
  if (r.size() < 2) throw Error("", "response", fmt::format("needs at least 2 levels, got {}", r.size()));
  for (std::size_t k = 1; k < r.size(); ++k)
    if (!(r[k] > r[k - 1]))
      throw Error("", fmt::format("response[{}]", k), fmt::format("{} does not rise above the level before it ({})", r[k], r[k - 1]));
}

Decoder::Decoder(const PatternSet& patterns, int width, int height, int bit_depth, const DecodeOptions& o)
    : set_(patterns), w_(width), h_(height), periods_(1 + static_cast<int>(patterns.heterodyne_periods.size())),
      full_(std::pow(2.0, bit_depth) - 1), to8_(255.0 / full_), opt_(o), frames_(pattern_frames(patterns)), bit_depth_(bit_depth),
      levels_(heterodyne_levels(patterns)) {
  const bool heterodyne = periods_ > 1;
  if (!set_.gray_columns && !heterodyne)
    throw Error("", "patterns.gray_columns", "the decoder needs Gray code columns or heterodyne periods");
  if (set_.phase_steps == 0) throw Error("", "patterns.phase_steps", "the decoder needs phase shifting (3..12 steps)");
  validate(o);
  if (!o.response.empty()) {
    const auto& r = o.response;
    // The piecewise-linear inverse, tabulated: observed t -> projector level.
    constexpr int steps = 4096;
    inverse_response_.resize(steps + 1);
    std::size_t k = 0;
    const double last = static_cast<double>(r.size() - 1);
    for (int q = 0; q <= steps; ++q) {
      const double t = static_cast<double>(q) / steps;
      while (k + 2 < r.size() && t > r[k + 1]) ++k;
      const double level = (static_cast<double>(k) + (t - r[k]) / (r[k + 1] - r[k])) / last;
      inverse_response_[static_cast<std::size_t>(q)] = static_cast<float>(std::clamp(level, 0.0, 1.0));
    }
  }
  // Every buffer is overwritten by its first frame (white, black, Gray bit 0, phase step 0),
  // so none is cleared here or between views.
  const std::size_t n = pixels_of(w_, h_);
  white_.resize(n);
  black_.resize(n);
  saturated_.resize(n);
  const bool axis[2] = {true, set_.gray_rows || set_.phase_rows};
  for (int a = 0; a < 2; ++a) {
    if (!axis[a]) continue;
    if (a == 0 ? set_.gray_columns : set_.gray_rows) code_[a].resize(n);
    if (a == 1 && !set_.phase_rows) continue;
    sin_[a].resize(static_cast<std::size_t>(periods_));
    cos_[a].resize(static_cast<std::size_t>(periods_));
    for (int p = 0; p < periods_; ++p) {
      sin_[a][static_cast<std::size_t>(p)].resize(n);
      cos_[a][static_cast<std::size_t>(p)].resize(n);
    }
  }
}

void Decoder::add(const std::uint16_t* px) { fold(px, prev_); }

void Decoder::add(const std::uint8_t* px) {
  if (bit_depth_ > 8) throw Error("", "frame", fmt::format("an 8-bit frame for a {}-bit decoder", bit_depth_));
  fold(px, prev8_);
}

template <typename Pixel>
void Decoder::fold(const Pixel* px, std::vector<Pixel>& previous) {
  if (next_ >= frames_.size()) throw Error("", "frame", fmt::format("more than the {} frames of the pattern set", frames_.size()));
  const PatternFrame f = frames_[next_++];
  const long n = static_cast<long>(white_.size());
  const std::uint16_t sat = static_cast<std::uint16_t>(full_);
  std::uint16_t* const white = white_.data();
  std::uint16_t* const black = black_.data();
  std::uint8_t* const saturated = saturated_.data();
  switch (f.kind) {
    case FrameKind::White:
#pragma omp parallel for simd schedule(static)
      for (long i = 0; i < n; ++i) {
        white[i] = px[i];
        saturated[i] = px[i] >= sat;
      }
      break;
    case FrameKind::Black:
#pragma omp parallel for simd schedule(static)
      for (long i = 0; i < n; ++i) black[i] = px[i];
      break;
    case FrameKind::GrayColumn:
    case FrameKind::GrayRow: {
      if (set_.inverse) {  // decided when its inverse arrives
        previous.resize(static_cast<std::size_t>(n));
        Pixel* const prev = previous.data();
#pragma omp parallel for simd schedule(static)
        for (long i = 0; i < n; ++i) prev[i] = px[i];
        break;
      }
      // Against the mean of the white and black references: 2 I > W + B.
      std::uint16_t* const code = code_[f.kind == FrameKind::GrayRow].data();
      const std::uint16_t keep = f.index == 0 ? 0 : 0xFFFF;  // the first bit starts the code
#pragma omp parallel for simd schedule(static)
      for (long i = 0; i < n; ++i)
        code[i] = static_cast<std::uint16_t>(((code[i] & keep) << 1) | (2 * px[i] > white[i] + black[i] ? 1 : 0));
      break;
    }
    case FrameKind::GrayColumnInverse:
    case FrameKind::GrayRowInverse: {
      std::uint16_t* const code = code_[f.kind == FrameKind::GrayRowInverse].data();
      const Pixel* const prev = previous.data();
      const std::uint16_t keep = f.index == 0 ? 0 : 0xFFFF;
      constexpr long block = 1 << 14;
#pragma omp parallel for schedule(static)
      for (long b = 0; b < n; b += block) add_gray_bit(code, prev, px, keep, b, std::min(n, b + block));
      break;
    }
    case FrameKind::PhaseColumn:
    case FrameKind::PhaseRow: {
      const int axis = f.kind == FrameKind::PhaseRow;
      float* const sn = sin_[axis][static_cast<std::size_t>(f.period)].data();
      float* const cs = cos_[axis][static_cast<std::size_t>(f.period)].data();
      // I_k = A + B cos(phi - 2 pi k / N): sum I_k sin(2 pi k / N) = N B sin(phi) / 2, and
      // likewise for cos.
      const double angle = 2 * std::numbers::pi * f.index / set_.phase_steps;
      const float s = static_cast<float>(std::sin(angle)), c = static_cast<float>(std::cos(angle));
      const float first = f.index == 0 ? 0.0f : 1.0f;  // step 0 overwrites the sums
      if (opt_.gamma == 1.0 && inverse_response_.empty()) {
        constexpr long block = 1 << 14;
#pragma omp parallel for schedule(static)
        for (long b = 0; b < n; b += block) add_phase_step(px, sn, cs, saturated, b, std::min(n, b + block), s, c, first, sat);
      } else {
        // Undo the projector's response between the black and white references, so the
        // fringes are sinusoids again: t = (I - B) / (W - B) back to the projected level.
        const double inv_gamma = 1.0 / opt_.gamma;
        const float* const table = inverse_response_.data();
        const bool measured = !inverse_response_.empty();
        const float table_steps = static_cast<float>(inverse_response_.size()) - 1;
#pragma omp parallel for schedule(static)
        for (long i = 0; i < n; ++i) {
          float value = static_cast<float>(px[i]);
          const double range = static_cast<double>(white[i]) - black[i];
          if (range > 0) {
            const double t = std::clamp((px[i] - static_cast<double>(black[i])) / range, 0.0, 1.0);
            double level;
            if (measured) {
              const float x = static_cast<float>(t) * table_steps;
              const int q = std::min(static_cast<int>(x), static_cast<int>(table_steps) - 1);
              level = table[q] + (x - static_cast<float>(q)) * (table[q + 1] - table[q]);
            } else {
              level = std::pow(t, inv_gamma);
            }
            value = static_cast<float>(black[i] + range * level);
          }
          sn[i] = first * sn[i] + s * value;
          cs[i] = first * cs[i] + c * value;
          saturated[i] |= px[i] >= sat;
        }
      }
      break;
    }
  }
}

DecodedView Decoder::finish() const {
  DecodedView d;
  finish(d);
  return d;
}

void Decoder::finish(DecodedView& d) const {
  if (!complete()) throw Error("", "frames", fmt::format("{} of {} frames arrived", next_, frames_.size()));
  constexpr float nan = std::numeric_limits<float>::quiet_NaN();
  d.width = w_;
  d.height = h_;
  const std::size_t n = white_.size();
  const bool rows = set_.gray_rows || set_.phase_rows;
  d.column.resize(n);
  d.row.resize(rows ? n : 0);
  d.quality.resize(n);
  d.intensity.resize(n);
  d.reason.resize(n);
  const std::vector<HeterodyneLevel>& levels = levels_;
  const bool heterodyne = periods_ > 1;
  const float to8 = static_cast<float>(to8_), full = static_cast<float>(full_);
  const float modulation_scale = static_cast<float>(2.0 / set_.phase_steps * to8_);
  const float min_contrast = static_cast<float>(opt_.min_contrast), min_modulation = static_cast<float>(opt_.min_modulation);
  const float inv_noise = static_cast<float>(1.0 / opt_.noise_sigma);
  const long nn = static_cast<long>(n);

  // The coordinate of pixel i along one axis: the wrapped phase of phase_period, its
  // fringe order from the Gray code or the heterodyne beats (NaN where they disagree).
  auto coordinate = [&](int axis, std::size_t i, bool phase, bool gray, double extent) -> double {
    const double stripe = gray ? gray_decode(code_[axis][i]) + 0.5 : 0.0;  // stripe u covers [u, u+1)
    if (!phase) return stripe;
    const auto& sn = sin_[axis];
    const auto& cs = cos_[axis];
    // Position within a fringe of `period` whose wrapped phase is phi, ordered so that it
    // lies nearest the estimate: an estimate off by less than half a period costs nothing
    // (for the Gray code: a one-stripe error at a stripe edge).
    auto unwrap = [](double estimate, double phi, double period) {
      const double frac = phi / (2 * std::numbers::pi) * period;
      return std::round((estimate - frac) / period) * period + frac;
    };
    double x = stripe;
    if (heterodyne) {
      float phi[8];
      for (int p = 0; p < periods_; ++p) phi[p] = phase_of(sn[static_cast<std::size_t>(p)][i], cs[static_cast<std::size_t>(p)][i]);
      // The longest beat spans the projector: its phase is the coordinate.
      for (std::size_t l = 0; l < levels.size(); ++l) {
        const HeterodyneLevel& L = levels[l];
        double psi = phi[L.a];
        if (L.b >= 0) {
          psi -= phi[L.b];
          if (psi < 0) psi += 2 * std::numbers::pi;
        }
        if (l == 0) {
          x = psi / (2 * std::numbers::pi) * L.period;
          continue;
        }
        const double next = unwrap(x, psi, L.period);
        // Levels off by over a third of a period: an unwrapping error is likely.
        if (std::abs(next - x) > L.period / 3) return std::numeric_limits<double>::quiet_NaN();
        x = next;
      }
      if (gray && std::abs(x - stripe) > 1.0) return std::numeric_limits<double>::quiet_NaN();
    } else {
      x = unwrap(stripe, phase_of(sn[0][i], cs[0][i]), set_.phase_period);
      if (std::abs(x - stripe) > 1.0) return std::numeric_limits<double>::quiet_NaN();
    }
    return x < 0 || x > extent ? std::numeric_limits<double>::quiet_NaN() : x;
  };

  float* const column = d.column.data();
  Invalid* const reason = d.reason.data();
  // The common set (Gray columns, one period, no rows) decodes in this one vectorized
  // pass; heterodyne periods or rows take a second pass over the pixels it left valid.
  const bool gray_only = set_.gray_columns && !heterodyne;
  FirstPass p;
  p.white = white_.data();
  p.black = black_.data();
  p.code = gray_only ? code_[0].data() : white_.data();
  p.saturated = saturated_.data();
  p.sn = sin_[0][0].data();
  p.cs = cos_[0][0].data();
  p.column = column;
  p.quality = d.quality.data();
  p.intensity = d.intensity.data();
  p.reason = reason;
  p.to8 = to8;
  p.full = full;
  p.modulation_scale = modulation_scale;
  p.min_contrast = min_contrast;
  p.min_modulation = min_modulation;
  p.inv_noise = inv_noise;
  p.period = static_cast<float>(set_.phase_period);
  p.extent = static_cast<float>(set_.width);
  p.gray_only = gray_only;
  constexpr long block = 1 << 14;
#pragma omp parallel for schedule(static)
  for (long b = 0; b < nn; b += block) first_pass(p, b, std::min(nn, b + block));
  if (!gray_only || rows) {
#pragma omp parallel for schedule(static)
    for (long ii = 0; ii < nn; ++ii) {
      const std::size_t i = static_cast<std::size_t>(ii);
      if (rows) d.row[i] = nan;
      if (reason[i] != Invalid::None) continue;
      const double x = gray_only ? column[i] + 0.5 : coordinate(0, i, true, set_.gray_columns, set_.width);
      const double y = rows ? coordinate(1, i, set_.phase_rows, set_.gray_rows, set_.height) : 0.0;
      if (std::isnan(x) || std::isnan(y)) {
        reason[i] = Invalid::Disagree;
        column[i] = nan;
        continue;
      }
      column[i] = static_cast<float>(x - 0.5);
      if (rows) d.row[i] = static_cast<float>(y - 0.5);
    }
  }
  if (opt_.consistency_check) {
    // Mixed pixels at silhouettes decode to columns unrelated to their neighbours': mark
    // them against the unmodified columns first, then clear them.
    const float near = static_cast<float>(opt_.max_neighbour_jump);
    const float* const col = d.column.data();
    const std::vector<float> outside(static_cast<std::size_t>(w_), nan);
#pragma omp parallel for schedule(static)
    for (int y = 0; y < h_; ++y) {
      const std::size_t W = static_cast<std::size_t>(w_);
      const float* const mid = col + static_cast<std::size_t>(y) * W;
      mark_isolated(y > 0 ? mid - W : outside.data(), mid, y + 1 < h_ ? mid + W : outside.data(), reason + static_cast<std::size_t>(y) * W,
                    w_, near, 2 * near);
    }
#pragma omp parallel for simd schedule(static)
    for (long i = 0; i < nn; ++i)
      if (reason[i] == Invalid::Isolated) {
        d.column[static_cast<std::size_t>(i)] = nan;
        if (rows) d.row[static_cast<std::size_t>(i)] = nan;
      }
  }
  if (opt_.local_fit) {
    // The fit's output goes into a buffer of its own, then becomes the view's: finish() is
    // const and writes nothing of the decoder's, so two threads may finish one decoder.
    std::vector<float> smooth(n);
    fit_locally(d.column.data(), smooth.data(), w_, h_, static_cast<float>(opt_.max_neighbour_jump));
    d.column.swap(smooth);
    if (rows) {
      fit_locally(d.row.data(), smooth.data(), w_, h_, static_cast<float>(opt_.max_neighbour_jump));
      d.row.swap(smooth);
    }
  }
}

RayTable ray_table(const Manifest& m) {
  RayTable t;
  t.width = m.camera.width;
  t.height = m.camera.height;
  t.R = m.R;
  t.T = m.T;
  t.fx = m.projector.K(0, 0);
  t.fy = m.projector.K(1, 1);
  t.cx = m.projector.K(0, 2);
  t.cy = m.projector.K(1, 2);
  const std::size_t n = pixels_of(t.width, t.height);
  t.x.resize(n);
  t.y.resize(n);
  t.a.resize(n);
  t.b.resize(n);
#pragma omp parallel for schedule(static)
  for (int v = 0; v < t.height; ++v)
    for (int u = 0; u < t.width; ++u) {
      const std::size_t i = static_cast<std::size_t>(v) * static_cast<std::size_t>(t.width) + static_cast<std::size_t>(u);
      const Eigen::Vector3d r = undistort_ray(m.camera, u, v);
      t.x[i] = static_cast<float>(r.x());
      t.y[i] = static_cast<float>(r.y());
      t.a[i] = static_cast<float>(m.R.row(0).dot(r));
      t.b[i] = static_cast<float>(m.R.row(2).dot(r));
    }
  return t;
}

PointCloud triangulate(const DecodedView& v, const Manifest& m, const TriangulateOptions& o) { return triangulate(v, ray_table(m), o); }

PointCloud triangulate(const DecodedView& v, const RayTable& t, const TriangulateOptions& o) {
  PointCloud c;
  triangulate(v, t, c, o);
  return c;
}

void triangulate(const DecodedView& v, const RayTable& t, PointCloud& c, const TriangulateOptions& o) {
  if (t.width != v.width || t.height != v.height)
    throw Error("", "camera", fmt::format("calibration is {} x {}, the view {} x {}", t.width, t.height, v.width, v.height));
  const Eigen::Matrix3d Rt = t.R.transpose();
  const Eigen::Vector3d C = -Rt * t.T;  // projector centre in the camera frame
  const bool rows = !v.row.empty();
  // The point of pixel i on ray (x, y, 1), or none (false).
  auto point = [&](std::size_t i, Eigen::Vector3d& p) {
    const float u = v.column[i];
    if (std::isnan(u)) return false;
    const Eigen::Vector3d r(t.x[i], t.y[i], 1.0);
    if (rows) {
      // Least squares between the two rays: camera s r, projector C + q d (camera frame):
      // the midpoint of their common perpendicular.
      const Eigen::Vector3d d = Rt * Eigen::Vector3d((u - t.cx) / t.fx, (v.row[i] - t.cy) / t.fy, 1);
      const double a = r.dot(r), b = r.dot(d), cc = d.dot(d), e = r.dot(C), f = d.dot(C);
      const double det = a * cc - b * b;
      if (std::abs(det) < 1e-12) return false;
      const double s = (e * cc - b * f) / det, q = (b * e - a * f) / det;
      p = 0.5 * (s * r + (C + q * d));
    } else {
      // Column u's plane in the projector frame: fx X - (u - cx) Z = 0, with normal
      // n = (fx, 0, -(u - cx)); in the camera frame (x_p = R x_c + T) the ray x_c = s r
      // meets it at s = -n.T / (n . R r), and n . R r = fx a - (u - cx) b.
      const double du = u - t.cx;
      const double den = t.fx * t.a[i] - du * t.b[i];
      if (std::abs(den) < 1e-12) return false;
      p = (-(t.fx * t.T.x() - du * t.T.z()) / den) * r;
    }
    return p.z() > o.min_depth && p.z() < o.max_depth;
  };
  // Rows in parallel, each written at its offset in the cloud (deterministic, no per-row
  // buffers to join): the offsets count the decoded pixels; the few that fail (depth
  // range, a ray parallel to the plane) are squeezed out afterwards.
  const int H = v.height, W = v.width;
  const std::size_t w = static_cast<std::size_t>(W);
  std::vector<std::size_t> start(static_cast<std::size_t>(H) + 1, 0), written(static_cast<std::size_t>(H), 0);
#pragma omp parallel for schedule(static)
  for (int y = 0; y < H; ++y) {
    const float* const col = v.column.data() + static_cast<std::size_t>(y) * w;
    std::size_t count = 0;
#pragma omp simd reduction(+ : count)
    for (std::size_t x = 0; x < w; ++x) count += !std::isnan(col[x]);
    start[static_cast<std::size_t>(y) + 1] = count;
  }
  for (std::size_t y = 0; y < static_cast<std::size_t>(H); ++y) start[y + 1] += start[y];
  c.width = W;
  c.height = H;
  c.positions.resize(start.back());
  c.pixels.resize(start.back());
  c.intensity.resize(start.back());
  c.quality.resize(start.back());
  c.normals.clear();
  c.colors.clear();
  c.view_ids.clear();
  c.extras.clear();
#pragma omp parallel for schedule(static)
  for (int y = 0; y < H; ++y) {
    std::size_t k = start[static_cast<std::size_t>(y)];
    Eigen::Vector3d p;
    for (int x = 0; x < W; ++x) {
      const std::size_t i = static_cast<std::size_t>(y) * w + static_cast<std::size_t>(x);
      if (!point(i, p)) continue;
      c.positions[k] = p;
      c.pixels[k] = {x, y};
      c.intensity[k] = v.intensity[i];
      c.quality[k] = v.quality[i];
      ++k;
    }
    written[static_cast<std::size_t>(y)] = k - start[static_cast<std::size_t>(y)];
  }
  // Each row's points moved down over the gaps the failed ones left.
  auto squeeze = [&](auto& values) {
    std::size_t end = 0;
    for (std::size_t y = 0; y < static_cast<std::size_t>(H); ++y) {
      const auto from = values.begin() + static_cast<long>(start[y]);
      if (start[y] != end) std::move(from, from + static_cast<long>(written[y]), values.begin() + static_cast<long>(end));
      end += written[y];
    }
    values.resize(end);
  };
  squeeze(c.positions);
  squeeze(c.pixels);
  squeeze(c.intensity);
  squeeze(c.quality);
}

DecodedView decode_recorded_view(const std::string& recording, const Manifest& m, std::size_t view, const DecodeOptions& o,
                                 std::vector<std::uint16_t>* white) {
  if (view >= m.views.size()) throw Error(recording, "view", fmt::format("{} is not a view of the recording ({} views)", view, m.views.size()));
  Decoder dec(m.patterns, m.camera.width, m.camera.height, m.bit_depth, o);
  const auto& frames = m.views[view].frames;
  for (std::size_t f = 0; f < frames.size(); ++f) {
    auto px = read_recorded_frame(recording, m, view, f);
    dec.add(px.data());
    if (f == 0 && white) *white = std::move(px);  // the set starts with the white reference
  }
  return dec.finish();
}

PointCloud reconstruct_view(const std::string& recording, std::size_t view, const DecodeOptions& o, const Manifest* calibration,
                            DecodedView* decoded) {
  const Manifest m = read_manifest(recording);
  DecodedView d = decode_recorded_view(recording, m, view, o);
  PointCloud c = triangulate(d, calibration ? *calibration : m);
  if (decoded) *decoded = std::move(d);
  if (c.size() >= 3) estimate_normals(c, NormalOptions{});
  return c;
}

}  // namespace scanpipe
