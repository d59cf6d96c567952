#pragma once
// Rendering the rig: per view, one geometry pass (rasterize the mesh from the camera,
// find each pixel's exact surface point by a ray-triangle intersection through the
// distortion model, rasterize from the projector for shadows), then one cheap shading
// pass per pattern frame:
//   albedo * (ambient + projector(pattern(u_p, v_p)) * lambert)
// with camera response, saturation, read and shot noise and quantization. Pixels on
// silhouettes are supersampled 2 x 2, so they mix surface and background like real ones.
#include <cstdint>
#include <memory>
#include <mutex>
#include <vector>

#include "core/patterns.hpp"
#include "core/point_cloud.hpp"
#include "core/recording.hpp"
#include "sim/rig.hpp"

namespace scanpipe::sim {

// The built-in scene: a machined plate (flat faces, sharp steps, a fillet, a blind bore
// and a through-hole with an open border), about 100 x 70 mm, facing the camera (-z).
Mesh builtin_part();

// A flat calibration board, `columns` x `rows` squares of `square` mm, centred, facing -z
// (render it with scene.checker = square for the black and white squares).
Mesh builtin_board(int columns = 10, int rows = 8, double square = 15);

// The scene the rig names: the built-in part or board, or a mesh file scaled to millimetres.
Mesh load_scene(const Rig& rig);

// One camera sample of the surface.
struct Sample {
  Eigen::Vector3f point;      // camera frame, mm
  Eigen::Vector3f normal;     // unit, toward the camera
  Eigen::Vector2f projector;  // projector pixel coordinates
  float albedo = 0;
  float lambert = 0;          // cosine toward the projector
  float blur = 0;             // projector defocus sigma at this point (projector pixels)
  bool hit = false;
  bool lit = false;           // the projector sees the point (not in shadow)
};

// What the shading pass needs of the samples, precomputed once per view so that each frame
// costs a few multiply-adds per pixel: light = base + gain * projector(pattern). One array
// per quantity, so that a frame reads only those its pattern uses.
struct ShadeTerms {
  std::vector<float> base, gain;  // albedo * ambient; albedo * lambert when lit (else 0)
  std::vector<float> u, v;        // pattern coordinates (pixel centres at +0.5)
  std::vector<float> blur;        // defocus sigma in projector pixels (0 when negligible)
  std::vector<float> cu, su;      // cos/sin of the fringe phase along u (phase shifting)
  std::vector<float> cv, sv;      // ... along v (row phase shifting)
  std::vector<float> attenuation; // the blur's attenuation of the fringes, exp(-2 pi^2 s^2 / p^2)
  std::size_t size() const { return base.size(); }
};

struct ViewGeometry {
  int width = 0, height = 0;
  std::vector<Sample> centre;            // one per pixel: the ground truth
  std::vector<std::uint32_t> edge_pixel; // pixels supersampled 2 x 2 ...
  std::vector<Sample> edge_samples;      // ... four samples each, in that order
  std::vector<std::int32_t> term_of;     // per pixel: its centre sample's term, -1 if no surface
  ShadeTerms terms;                      // centre samples that hit (compact), then all edge samples
  Eigen::Isometry3d pose;                // mesh -> camera
};

class Renderer {
 public:
  Renderer(const Rig& rig, Mesh scene_mm);
  ~Renderer();
  const Rig& rig() const { return rig_; }
  const Mesh& scene() const { return scene_; }

  ViewGeometry geometry(std::size_t view) const;
  // The same into `g`, reusing its memory (rendering many views, no fresh page faults).
  void geometry(std::size_t view, ViewGeometry& g) const;
  // One frame as camera values (0 .. 2^bit_depth - 1), deterministic for (seed, view, frame).
  std::vector<std::uint16_t> shade(const ViewGeometry& g, const PatternFrame& frame, std::size_t view,
                                   std::size_t frame_index) const;
  // The same into `image`, reusing its memory.
  void shade(const ViewGeometry& g, const PatternFrame& frame, std::size_t view, std::size_t frame_index,
             std::vector<std::uint16_t>& image) const;
  // A frame of any projector image (8-bit, width x height, row-major): patterns of other
  // tools, such as OpenCV's structured_light module, through the same rig.
  void shade_image(const ViewGeometry& g, const std::vector<std::uint8_t>& projector_image, int width, int height,
                   std::size_t view, std::size_t frame_index, std::vector<std::uint16_t>& image) const;

 private:
  // Light, camera response, noise and quantization for a pattern (term index -> [0, 1]).
  template <typename Pattern>
  void expose(const ViewGeometry& g, std::size_t view, std::size_t frame_index, std::vector<std::uint16_t>& image,
              const Pattern& pattern) const;
  Rig rig_;
  Mesh scene_;
  DeviceCalibration camera_;           // the camera model in the form the ray functions take
  std::vector<Eigen::Vector3d> rays_;  // per pixel centre: the undistorted ray direction (z = 1)
  Eigen::Vector2d ideal_min_, ideal_max_;  // the ideal image coordinates the rays span
  std::vector<std::uint32_t> ring_start_, ring_;  // triangles around each vertex (compressed rows)
  struct Scratch;                      // z-buffers kept between views (one geometry pass at a time)
  std::unique_ptr<Scratch> scratch_;
};

// The undistorted ray (x, y, 1) of a distorted pixel (u, v) (Brown-Conrady, inverted by
// fixed-point iteration as OpenCV's undistortPoints does), and the distorted pixel of a
// camera-frame point.
Eigen::Vector3d pixel_ray(const CameraModel& c, double u, double v);
DeviceCalibration calibration(const CameraModel& c);
Eigen::Vector2d project_point(const CameraModel& c, const Eigen::Vector3d& p);

}  // namespace scanpipe::sim
