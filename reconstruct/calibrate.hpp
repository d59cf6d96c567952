#pragma once
// Camera-projector calibration from views of a checkerboard under structured light
// (Moreno & Taubin 2012): the board's corners are found in the white frame; each corner is
// carried into the projector by a homography fitted to the decoded (camera pixel ->
// projector column, row) pairs around it; then OpenCV calibrates both devices and their
// pose (calibrateCamera twice, stereoCalibrate with the intrinsics fixed).
#include <string>

#include "core/recording.hpp"

namespace scanpipe {

struct CalibrationOptions {
  int corners_x = 9, corners_y = 7;  // inner corners of the board
  double square = 15;                // mm
  int window = 20;                   // half size (camera pixels) of each corner's homography patch
  bool projector_distortion = false; // estimate k1, k2 for the projector too
};

struct CalibrationResult {
  Manifest calibration;       // camera, projector and projector_from_camera filled in
  double camera_rms = 0;      // reprojection errors, pixels
  double projector_rms = 0;
  double stereo_rms = 0;
  int views = 0;              // views whose board was found
};

// Calibrates from every view of a recording (the pattern set must decode rows too).
CalibrationResult calibrate_recording(const std::string& recording, const CalibrationOptions& options = {});

// calib.yaml in OpenCV's FileStorage layout (camera_matrix, distortion, R, T ...).
void write_calibration(const std::string& path, const CalibrationResult& result);
// read_calibration (core/recording.hpp) reads one back.

}  // namespace scanpipe
