#pragma once
// Camera-projector calibration from views of a checkerboard under structured light
// (Moreno & Taubin 2012): the board's corners are found in the white frame; each corner is
// carried into the projector by a homography fitted to the decoded (camera pixel ->
// projector column, row) pairs around it; then OpenCV calibrates both devices and their
// pose (calibrateCamera twice, stereoCalibrate with the intrinsics fixed).
#include <string>
#include <vector>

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

// calib.yaml in OpenCV's FileStorage layout (camera_matrix, distortion, R, T ..., and the
// turntable's axis when known).
void write_calibration(const std::string& path, const CalibrationResult& result);
// read_calibration (core/recording.hpp) reads the calibration back; this also its figures.
CalibrationResult read_calibration_result(const std::string& path);

// The turntable's axis from a recording of a board standing on the table, one view per
// angle (the manifest's turntable_deg). The board's pose in each view (solvePnP with the
// calibrated camera) gives the table's motion between every two views: a turn about one
// axis. Its direction is the mean of the motions' rotation axes (weighted by the sine of
// each turn), its point the least-squares solution of (I - R) c = t over all motions,
// taken in the plane through the first board's centre; each view's measured turn from the
// first is compared with the recorded one.
struct TurntableCalibration {
  TurntableAxis axis;
  std::vector<double> recorded_deg, measured_deg;  // per view with a board, relative to the first
  double angle_rms_deg = 0;     // measured against recorded angles
  double axis_residual = 0;     // rms of the motions' translations off the fitted axis (mm)
  double direction_spread_deg = 0;  // rms angle of the motions' axes from the fitted direction
  int views = 0;
};
TurntableCalibration calibrate_turntable(const std::string& recording, const Manifest& calibration, const CalibrationOptions& board = {});

}  // namespace scanpipe
