#pragma once
// Recordings: one folder per capture, written by the simulator and the rig's recorder and
// read by the offline replay, so a replay decodes exactly what was projected.
//
//   DIR/manifest.json            what is below (format documented in the README)
//   DIR/view_000/frame_000.png   lossless frames in projection order (8 or 16 bit)
//   DIR/view_000/truth.ply       simulator only: per-pixel points, normals, projector coordinates
//   DIR/view_000/mask.png        simulator only: 255 lit, 128 in shadow, 0 no surface
//   DIR/scene.ply                simulator only: the scene mesh in its own frame (poses map it
//                                into each view's camera frame)
//
// Calibration follows OpenCV: camera matrix K, distortion (k1, k2, p1, p2, k3), and the
// projector's pose as stereoCalibrate gives it: x_projector = R x_camera + T (mm).
#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/patterns.hpp"

namespace scanpipe {

struct DeviceCalibration {
  int width = 0, height = 0;
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();
  std::array<double, 5> distortion{0, 0, 0, 0, 0};
};

// A turntable's axis in the camera frame: a point on it and its direction (a positive
// angle turns the table right-handed about it). Unknown while direction is zero.
struct TurntableAxis {
  Eigen::Vector3d point = Eigen::Vector3d::Zero(), direction = Eigen::Vector3d::Zero();
  bool known() const { return direction.squaredNorm() > 0; }
};

// A view's world_from_view on a turntable: the world is the table's frame at angle 0 with
// its origin at the axis point, so the scene's camera_from_world is a turn by `angle_deg`
// about the axis.
Eigen::Isometry3d turntable_world_from_view(const TurntableAxis& axis, double angle_deg);

struct RecordedFrame {
  std::string file;       // relative to the recording folder
  std::string pattern;    // frame_name() of the pattern shown
  double exposure = 1.0;
  double timestamp = 0;   // seconds since the recording started
  std::uint64_t frame_id = 0;             // a camera's: its frame id and clock (0: none)
  std::uint64_t camera_timestamp_ns = 0;
  int attempts = 1;                       // triggers the frame took
};

struct RecordedView {
  int id = 0;
  double turntable_deg = 0;
  Eigen::Matrix4d pose = Eigen::Matrix4d::Identity();  // scene frame -> camera frame
  std::vector<RecordedFrame> frames;
  std::string truth, mask;  // simulator ground truth (empty otherwise)
};

struct Manifest {
  std::string software = "scanpipe 0.1.0";
  std::string source = "simulator";  // or "camera"
  int bit_depth = 8;
  DeviceCalibration camera, projector;
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();  // projector from camera
  Eigen::Vector3d T = Eigen::Vector3d::Zero();
  PatternSet patterns;
  std::vector<RecordedView> views;
  std::string scene;  // simulator: the scene mesh file
  std::uint64_t seed = 0;
  // False while a recorder is still adding views: the views listed are complete on disk,
  // later ones may be missing (an interrupted recording stays readable up to there).
  bool complete = true;
  nlohmann::json capture = nlohmann::json::object();  // camera settings as accepted, stream statistics
  TurntableAxis turntable;  // calibration files only (turntable_axis_point, _direction); unknown otherwise
};

void write_manifest(const std::string& dir, const Manifest& m);
// Throws Error naming manifest.json, the key and the problem. Besides the shape of every
// key it checks what would decode into a silently wrong cloud: a duplicate key, a camera
// matrix that is no pinhole, a rotation that is none, a zero baseline, pattern sets that
// differ from the projector, frame labels other than the pattern set's, a frame file
// named twice or outside the recording, duplicate view ids.
Manifest read_manifest(const std::string& dir);
Manifest parse_manifest(std::string_view text, const std::string& name);  // the same from memory

// The calibration part of those checks (pinhole matrices, a rotation, a baseline), for
// calibration files read on their own. Errors name `path` and the key.
void check_calibration(const Manifest& m, const std::string& path);

// A calibration file (scanpipe calibrate's calib.yaml, OpenCV FileStorage: camera_matrix,
// camera_distortion, projector_matrix, ..., R, T) into a manifest's calibration fields,
// with check_calibration's checks said in that file's key names.
void read_calibration(const std::string& path, Manifest& into);

// Frame `index` of view `view`, checked against the manifest before it is decoded: it
// exists, is a single-channel PNG of the camera's size and of the recording's depth
// (8-bit for bit_depth 8, else 16-bit) and holds no value above 2^bit_depth - 1. Errors
// name the file, the view and the frame.
std::vector<std::uint16_t> read_recorded_frame(const std::string& dir, const Manifest& m, std::size_t view, std::size_t index);

// A recording's frame files: PGM keeps up with 30 fps where PNG does not, PNG is 40% the
// size (docs/acquisition.md).
enum class FrameFormat { png, pgm };
FrameFormat frame_format_from_name(const std::string& name);  // "png" or "pgm"; throws otherwise
const char* extension(FrameFormat f);                           // ".png" or ".pgm"

// Frames as 16-bit values of `bit_depth` bits (8-bit image for 8, 16-bit otherwise), in
// the format the file name says: .png (lossless, compressed) or .pgm (binary Netpbm,
// uncompressed: several times faster to write and read, docs/acquisition.md).
void write_frame(const std::string& path, const std::vector<std::uint16_t>& pixels, int width, int height, int bit_depth);
std::vector<std::uint16_t> read_frame(const std::string& path, int& width, int& height);

}  // namespace scanpipe
