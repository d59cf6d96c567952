#pragma once
// Pictures of point clouds for people: each point drawn as a shaded square splat (a
// z-buffer keeps the nearest), lit from the camera, coloured by what the picture is
// about. Reports show the part, the simplified points and the simplification error this
// way (the paper's Fig. 18 colours the error the same way: blue small, red large).
#include <Eigen/Geometry>
#include <optional>
#include <string>

#include "core/point_cloud.hpp"

namespace scanpipe {

enum class PictureColor { shade, normal, quality, view, error };
PictureColor picture_color_from_name(const std::string& name);  // "shade", "normal", "quality", "view", "error"; throws otherwise

struct PictureOptions {
  int width = 960, height = 720;
  PictureColor color = PictureColor::shade;
  // The camera: world_from_camera (OpenCV's axes: x right, y down, z forward). Unset: one
  // looking at the cloud's centre along its thinnest principal axis, tilted 25 degrees, at
  // a distance that fits the cloud in the frame.
  std::optional<Eigen::Isometry3d> camera;
  double splat = 0;  // splat side in pixels; 0: from the cloud's median spacing as seen
  // error: each point's distance to its nearest point here, along that point's normal when
  // it has one (to the tangent plane: the surface the reference stands for)
  const PointCloud* reference = nullptr;
  double error_scale = 0;  // error: the distance drawn red; 0: the 99th percentile
};

// What was drawn, for captions.
struct PictureInfo {
  std::size_t points_drawn = 0;
  double error_scale = 0;  // error pictures: the distance shown red
};

// Draws `cloud` and writes a PNG (to a temporary, renamed into place). Throws Error naming
// the path or the option that cannot be used (normal and shading need normals; view
// needs view ids; quality needs quality; error needs a reference).
PictureInfo write_picture(const std::string& path, const PointCloud& cloud, const PictureOptions& options = {});

}  // namespace scanpipe
