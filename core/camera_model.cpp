#include "core/camera_model.hpp"

#include <cmath>

namespace scanpipe {

Eigen::Vector3d undistort_ray(const DeviceCalibration& c, double u, double v) {
  const double fx = c.K(0, 0), fy = c.K(1, 1), cx = c.K(0, 2), cy = c.K(1, 2);
  const auto& [k1, k2, p1, p2, k3] = c.distortion;
  const double xd = (u - cx) / fx, yd = (v - cy) / fy;
  double x = xd, y = yd;
  if (k1 == 0 && k2 == 0 && k3 == 0 && p1 == 0 && p2 == 0) return {x, y, 1};
  for (int it = 0; it < 20; ++it) {  // until the step is below 1e-13 (a few iterations for lenses)
    const double r2 = x * x + y * y;
    const double radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3));
    const double dx = 2 * p1 * x * y + p2 * (r2 + 2 * x * x);
    const double dy = p1 * (r2 + 2 * y * y) + 2 * p2 * x * y;
    const double nx = (xd - dx) / radial, ny = (yd - dy) / radial;
    const bool done = std::abs(nx - x) + std::abs(ny - y) < 1e-13;
    x = nx;
    y = ny;
    if (done) break;
  }
  return {x, y, 1};
}

Eigen::Vector2d project_distorted(const DeviceCalibration& c, const Eigen::Vector3d& p) {
  const auto& [k1, k2, p1, p2, k3] = c.distortion;
  const double x = p.x() / p.z(), y = p.y() / p.z();
  const double r2 = x * x + y * y;
  const double radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3));
  const double xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x);
  const double yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y;
  return {c.K(0, 0) * xd + c.K(0, 2), c.K(1, 1) * yd + c.K(1, 2)};
}

}  // namespace scanpipe
