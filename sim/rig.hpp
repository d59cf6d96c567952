#pragma once
// The virtual scanner rig: a pinhole camera with Brown-Conrady distortion, a pinhole
// projector posed relative to it, a turntable, the scene and the noise model. Everything
// is in millimetres and in the camera frame of OpenCV (x right, y down, z forward).
#include <Eigen/Geometry>
#include <string>
#include <string_view>
#include <vector>

#include "core/acquisition.hpp"
#include "core/patterns.hpp"

namespace scanpipe::sim {

struct CameraModel {
  int width = 1280, height = 1024;
  double fx = 2400, fy = 2400, cx = 639.5, cy = 511.5;
  double k1 = 0, k2 = 0, p1 = 0, p2 = 0, k3 = 0;  // OpenCV's order
  int bit_depth = 8;                                // 8, 12 or 16
  double exposure = 1.0;                            // scales the light reaching the sensor
  double gain = 1.0;                                // digital gain
  double pixel_size = 5.3;                          // micrometres (the preset sensor's)
};

struct ProjectorModel {
  int width = 1280, height = 800;
  double fx = 1800, fy = 1800, cx = 639.5, cy = 399.5;
  Eigen::Isometry3d camera_from_projector = Eigen::Isometry3d::Identity();
  double gamma = 1.0;            // projected = black + (white - black) * pattern^gamma
  double black = 0.02, white = 1.0;
  double focus_distance = 0;     // mm; 0 = no defocus
  double defocus = 0;            // blur sigma in projector pixels per mm away from focus
};

struct Turntable {
  Eigen::Vector3d axis_point{0, 0, 500};
  Eigen::Vector3d axis_direction{0, -1, 0};
  std::vector<double> angles_deg{0};
};

// Free-hand multi-view sets: explicit poses of the scene (mesh -> camera) instead of the
// turntable's angles, when given.
struct FreeViews {
  std::vector<Eigen::Isometry3d> camera_from_mesh;
};

struct NoiseModel {
  double read_sigma = 2.0;   // gray levels of an 8-bit image (scaled for other depths)
  double shot = 0.0;         // variance per gray level of signal (signal-dependent)
  double ambient = 0.05;     // light not from the projector, relative to its white
  std::uint64_t seed = 1;
};

struct SceneSpec {
  std::string mesh = "builtin:part";  // or a .off/.ply file
  double albedo = 0.8;
  double albedo_texture = 0.0;        // amplitude of a smooth albedo pattern (0 = uniform)
  double checker = 0.0;               // checkerboard squares of this size (mm, mesh frame); 0 = none
  double scale = 1.0;                 // mesh units to millimetres
  Eigen::Isometry3d turntable_from_mesh = Eigen::Isometry3d::Identity();
};

// How the rig is driven: which camera and projector, with which settings. The default
// drives the simulator (its fake GigE Vision camera and its projector); a real rig names
// its camera and projector here and keeps the rest of the file (docs/acquisition.md).
struct CaptureSpec {
  CameraSettings camera;
  ProjectorSettings projector;
};

struct Rig {
  CameraModel camera;
  ProjectorModel projector;
  Turntable turntable;
  FreeViews free_views;
  NoiseModel noise;
  SceneSpec scene;
  PatternSet patterns;
  CaptureSpec capture;
};

// Reads a rig file (YAML); an error names the file, the key and the problem. Relative
// mesh paths are resolved against the rig file's folder.
Rig load_rig(const std::string& path);

// The embedded default rig, config/sim.yaml, found from where the running executable is
// (a build tree's ../../config, or an installation's ../share/scanpipe/config), not from
// the current folder; the source tree's copy when neither exists.
std::string default_rig_path();
Rig parse_rig(std::string_view text, const std::string& path);  // the same from memory

// A full turn of `views` equally spaced stops (0, 360/views, ...) replacing the rig's
// angles: the 8- and 12-view runs multi-view registration is measured on. Throws Error
// when the rig uses free views instead of the turntable, or views < 1.
void set_turntable_run(Rig& rig, int views);

// The pose of the scene (mesh frame -> camera frame) in view `view`, and how many views.
Eigen::Isometry3d view_pose(const Rig& rig, std::size_t view);
std::size_t view_count(const Rig& rig);

}  // namespace scanpipe::sim
