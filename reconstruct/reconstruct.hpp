#pragma once
// Structured-light reconstruction of one view: decode the frames into projector columns
// (Gray code unwrapping N-step phase), then triangulate each camera ray with its
// column's plane, giving an organized cloud (one point per valid camera pixel).
#include <cstdint>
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
  double gamma = 1.0;            // projector response exponent to undo (a measured or configured curve)
};

// Why a pixel has no column (0 = valid).
enum class Invalid : std::uint8_t { None = 0, Shadow, LowModulation, Saturated, Disagree, Isolated };

struct DecodedView {
  int width = 0, height = 0;
  std::vector<float> column;      // projector column, OpenCV convention (centre of column 0 at 0); NaN if invalid
  std::vector<float> row;         // projector row when rows were projected (else empty); NaN if invalid
  std::vector<float> quality;     // phase modulation over noise
  std::vector<float> intensity;   // the white frame
  std::vector<Invalid> reason;
  std::size_t valid() const;
};

// Folds frames in as they arrive, in projection order: bit planes and phase sums, so the
// decode completes right after the last frame.
class Decoder {
 public:
  Decoder(const PatternSet& patterns, int width, int height, int bit_depth, const DecodeOptions& options = {});
  // The next frame of the set (throws Error if more frames arrive than the set has).
  void add(const std::uint16_t* pixels);
  std::size_t frames_added() const { return next_; }
  bool complete() const { return next_ == frames_.size(); }
  DecodedView finish() const;

 private:
  PatternSet set_;
  int w_, h_;
  double full_, to8_;
  DecodeOptions opt_;
  std::vector<PatternFrame> frames_;
  std::size_t next_ = 0;
  std::vector<std::uint16_t> white_, black_, prev_;
  std::vector<std::uint32_t> code_, code_row_;
  std::vector<float> sin_, cos_, sin_row_, cos_row_;
  std::vector<std::uint8_t> saturated_;
};

struct TriangulateOptions {
  double min_depth = 10, max_depth = 1e5;  // mm
};

// Intersects each valid pixel's undistorted camera ray with its column's plane through
// the projector (undistorted pinhole), or, when rows were decoded too, takes the least-
// squares point between the camera ray and the projector ray (the midpoint of their
// common perpendicular): positions, intensity, quality, source pixels.
PointCloud triangulate(const DecodedView& view, const Manifest& calibration, const TriangulateOptions& options = {});

// Decodes view `view` of a recording whose manifest is `m`, frame by frame; `white`, when
// given, receives the white reference frame.
DecodedView decode_recorded_view(const std::string& recording, const Manifest& m, std::size_t view,
                                 const DecodeOptions& options = {}, std::vector<std::uint16_t>* white = nullptr);

// Decodes and triangulates view `view` of a recording folder, with grid normals; with
// `calibration`, its camera/projector model replaces the recording's.
PointCloud reconstruct_view(const std::string& recording, std::size_t view, const DecodeOptions& options = {},
                            const Manifest* calibration = nullptr);

}  // namespace scanpipe
