#pragma once
// The simulated rig the registration and normal benches render: the default rig's
// turntable with a CGAL mesh as its part, optionally through the smaller camera the
// registration bench has always used (640 x 512, the same field of view).
#include <string>

#include "bench_common.hpp"
#include "sim/rig.hpp"

namespace scanpipe::bench {

// CGAL's meshes are about 1.5 units across: at this scale (mesh units to mm) about 150 mm.
constexpr double cgal_mesh_scale = 100;

// `scale`: another for a mesh in other units (the armadillo, 151 units tall, takes 1).
inline sim::Rig turntable_rig(const std::string& mesh, int views, bool small_camera, double scale = cgal_mesh_scale) {
  sim::Rig rig = sim::load_rig(sim::default_rig_path());
  if (small_camera) {
    rig.camera.width = 640;
    rig.camera.height = 512;
    rig.camera.fx = rig.camera.fy = 1500;
    rig.camera.cx = 319.5;
    rig.camera.cy = 255.5;
  }
  rig.scene.mesh = data_file(mesh);
  rig.scene.scale = scale;
  sim::set_turntable_run(rig, views);
  return rig;
}

}  // namespace scanpipe::bench
