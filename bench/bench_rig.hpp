#pragma once
// The simulated rig the registration and normal benches render: the default rig's
// turntable with a CGAL mesh as its part, optionally through the smaller camera the
// registration bench has always used (640 x 512, the same field of view).
#include <string>

#include "bench_common.hpp"
#include "sim/rig.hpp"

namespace scanpipe::bench {

inline sim::Rig turntable_rig(const std::string& mesh, int views, bool small_camera) {
  sim::Rig rig = sim::load_rig(sim::default_rig_path());
  if (small_camera) {
    rig.camera.width = 640;
    rig.camera.height = 512;
    rig.camera.fx = rig.camera.fy = 1500;
    rig.camera.cx = 319.5;
    rig.camera.cy = 255.5;
  }
  rig.scene.mesh = data_file(mesh);
  rig.scene.scale = 100;  // CGAL's meshes are about 1.5 units across: about 150 mm
  sim::set_turntable_run(rig, views);
  return rig;
}

}  // namespace scanpipe::bench
