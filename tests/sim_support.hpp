#pragma once
// Small rigs for the simulator, reconstruction and camera suites.
#include <cmath>

#include "sim/rig.hpp"

namespace scanpipe::test {

// A camera of w x h pixels and focal length f, a projector of pw x ph pixels and focal
// length pf `baseline` mm to its right, turned to look at a point `distance` mm ahead;
// principal points at the image centres, no distortion, patterns sized to the projector.
inline sim::Rig rig_of(int w, int h, double f, int pw, int ph, double pf, double baseline = 100, double distance = 500) {
  sim::Rig r;
  r.camera.width = w;
  r.camera.height = h;
  r.camera.fx = r.camera.fy = f;
  r.camera.cx = (w - 1) / 2.0;
  r.camera.cy = (h - 1) / 2.0;
  r.projector.width = pw;
  r.projector.height = ph;
  r.projector.fx = r.projector.fy = pf;
  r.projector.cx = (pw - 1) / 2.0;
  r.projector.cy = (ph - 1) / 2.0;
  r.projector.camera_from_projector.translation() = Eigen::Vector3d(baseline, 0, 0);
  r.projector.camera_from_projector.linear() =
      Eigen::AngleAxisd(-std::atan2(baseline, distance), Eigen::Vector3d::UnitY()).toRotationMatrix();
  r.patterns.width = pw;
  r.patterns.height = ph;
  return r;
}

// The rig's camera replaced by a w x h pinhole of focal length f, principal point at the
// centre, its distortion kept: a shipped rig made fast to render.
inline void set_camera(sim::Rig& r, int w, int h, double f) {
  r.camera.width = w;
  r.camera.height = h;
  r.camera.fx = r.camera.fy = f;
  r.camera.cx = (w - 1) / 2.0;
  r.camera.cy = (h - 1) / 2.0;
}

}  // namespace scanpipe::test
