#pragma once
// Structured-light reconstruction of one view: decode the frames into projector columns
// (N-step phase unwrapped by the Gray code or by multi-frequency heterodyne beats), then
// triangulate each camera ray with its column's plane, giving an organized cloud (one
// point per valid camera pixel).
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "core/patterns.hpp"
#include "core/point_cloud.hpp"
#include "core/recording.hpp"

namespace scanpipe {

struct DecodeOptions {
  double min_contrast = 15;      // white - black below this (gray levels, 8-bit scale): shadow
  double min_modulation = 4;     // phase amplitude below this: low modulation
  double noise_sigma = 2;        // quality = modulation / noise_sigma
  bool consistency_check = true; // drop pixels that disagree with their 3 x 3 neighbourhood
  double max_neighbour_jump = 1.5; // projector pixels
  double gamma = 1.0;            // projector response exponent to undo (a configured curve)
  // A measured projector response instead: the camera's normalized intensity (0 at the
  // black reference, 1 at the white) at projector levels spaced evenly over [0, 1], rising
  // (e.g. 17 uniform gray frames on a flat target). Undone by inverse interpolation.
  std::vector<double> response;
  // Replace each column (and row) by the centre of a plane fitted to its 3 x 3 neighbours
  // that agree within max_neighbour_jump: about a third of the noise on smooth surfaces,
  // at the cost of detail finer than 3 pixels; off by default (raw per-pixel decoding).
  bool local_fit = false;
};

// Throws Error naming the option when `options` cannot be used (the Decoder checks too).
void validate(const DecodeOptions& options);

// Why a pixel has no column (0 = valid).
enum class Invalid : std::uint8_t { None = 0, Shadow, LowModulation, Saturated, Disagree, Isolated };

// A short name for reports: "valid", "shadow", "low_modulation", "saturated", "disagree", "isolated".
const char* reason_name(Invalid reason);
constexpr std::size_t kReasons = 6;

struct DecodedView {
  int width = 0, height = 0;
  std::vector<float> column;      // projector column, OpenCV convention (centre of column 0 at 0); NaN if invalid
  std::vector<float> row;         // projector row when rows were projected (else empty); NaN if invalid
  std::vector<float> quality;     // phase modulation over noise
  std::vector<float> intensity;   // the white frame
  std::vector<Invalid> reason;
  std::size_t valid() const;
  // How many pixels have each reason, indexed by Invalid.
  std::array<std::size_t, kReasons> reason_counts() const;
};

// Pictures of a decoded view for people, into folder `dir` (created if missing):
// column.png (the projector column in false colour, first to last seen; black where
// invalid), reasons.png (valid pixels in their white-frame gray; shadow blue, low
// modulation yellow, saturated red, disagreeing magenta, isolated cyan) and quality.png
// (modulation over noise, false colour, 0 to 64). Each is written to a temporary and renamed.
struct DecodeMapFiles {
  std::string column, reasons, quality;
  static DecodeMapFiles in(const std::string& dir);  // DIR/column.png, DIR/reasons.png, DIR/quality.png
};
void write_decode_maps(const DecodedView& view, const DecodeMapFiles& files);

// atan2(sum_sin, sum_cos) in [0, 2 pi) as the decoder computes it (a polynomial, not libm).
float wrapped_phase(float sum_sin, float sum_cos);

// Folds frames in as they arrive, in projection order: bit planes and phase sums, so the
// decode completes right after the last frame. One decoder serves view after view
// (restart()), keeping its buffers: no allocation per view.
class Decoder {
 public:
  Decoder(const PatternSet& patterns, int width, int height, int bit_depth, const DecodeOptions& options = {});
  // The next frame of the set (throws Error if more frames arrive than the set has).
  void add(const std::uint16_t* pixels);
  // The same for 8-bit cameras (Mono8), half the memory traffic (bit_depth 8 only).
  void add(const std::uint8_t* pixels);
  std::size_t frames_added() const { return next_; }
  bool complete() const { return next_ == frames_.size(); }
  // Ready for the next view's first frame.
  void restart() { next_ = 0; }
  DecodedView finish() const;
  // The same into `view`, reusing its memory.
  void finish(DecodedView& view) const;

 private:
  PatternSet set_;
  int w_, h_;
  int periods_;  // phase_period and the heterodyne periods
  double full_, to8_;
  DecodeOptions opt_;
  template <typename Pixel>
  void fold(const Pixel* pixels, std::vector<Pixel>& previous);

  std::vector<PatternFrame> frames_;
  std::size_t next_ = 0;
  int bit_depth_;
  std::vector<HeterodyneLevel> levels_;  // the unwrapping order, coarse to fine
  std::vector<std::uint16_t> white_, black_;
  std::vector<std::uint16_t> prev_;  // the last Gray frame awaiting its inverse (16-bit input) ...
  std::vector<std::uint8_t> prev8_;  // ... and 8-bit input
  std::vector<std::uint16_t> code_[2];              // Gray code so far, columns and rows
  std::vector<std::vector<float>> sin_[2], cos_[2]; // phase sums per axis and period
  std::vector<std::uint8_t> saturated_;
  std::vector<float> inverse_response_; // options.response inverted: 4097 levels over [0, 1]
};

// What triangulation needs of a calibration, computed once and used for every view:
// each camera pixel's undistorted ray and the two terms of its intersection with any
// projector column plane (the per-pixel distortion inversion is the costly part).
struct RayTable {
  int width = 0, height = 0;
  std::vector<float> x, y;  // the ray (x, y, 1) of each pixel
  std::vector<float> a, b;  // R.row(0) . ray and R.row(2) . ray (R: projector from camera)
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d T = Eigen::Vector3d::Zero();
  double fx = 1, fy = 1, cx = 0, cy = 0;  // projector pinhole
};
RayTable ray_table(const Manifest& calibration);

struct TriangulateOptions {
  double min_depth = 10, max_depth = 1e5;  // mm
};

// Intersects each valid pixel's undistorted camera ray with its column's plane through
// the projector (undistorted pinhole), or, when rows were decoded too, takes the least-
// squares point between the camera ray and the projector ray (the midpoint of their
// common perpendicular): positions, intensity, quality, source pixels.
PointCloud triangulate(const DecodedView& view, const Manifest& calibration, const TriangulateOptions& options = {});
PointCloud triangulate(const DecodedView& view, const RayTable& rays, const TriangulateOptions& options = {});
// The same into `cloud`, reusing its memory.
void triangulate(const DecodedView& view, const RayTable& rays, PointCloud& cloud, const TriangulateOptions& options = {});

// Decodes view `view` of a recording whose manifest is `m`, frame by frame; `white`, when
// given, receives the white reference frame.
DecodedView decode_recorded_view(const std::string& recording, const Manifest& m, std::size_t view,
                                 const DecodeOptions& options = {}, std::vector<std::uint16_t>* white = nullptr);

// Decodes and triangulates view `view` of a recording folder, with grid normals; with
// `calibration`, its camera/projector model replaces the recording's; `decoded`, when
// given, receives the decoded view (for its reasons and maps).
PointCloud reconstruct_view(const std::string& recording, std::size_t view, const DecodeOptions& options = {},
                            const Manifest* calibration = nullptr, DecodedView* decoded = nullptr);

}  // namespace scanpipe
