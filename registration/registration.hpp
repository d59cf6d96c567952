#pragma once
// Registration: point-to-plane ICP (Chen & Medioni 1992), each iteration solved with
// Ceres as a robust non-linear least-squares problem over the rigid motion (a unit
// quaternion on its manifold and a translation).
#include <Eigen/Geometry>

#include "core/point_cloud.hpp"

namespace scanpipe {

struct IcpOptions {
  int max_iterations = 30;
  double max_correspondence = 0;    // pairs farther apart are ignored (0: 5% of the target's diagonal)
  double huber = 0;                 // robust loss scale (0: a quarter of max_correspondence)
  double convergence = 1e-6;        // stop when the motion's change falls below this (relative)
  std::size_t max_points = 20000;   // source points used (evenly subsampled)
};

struct IcpResult {
  Eigen::Isometry3d target_from_source = Eigen::Isometry3d::Identity();
  int iterations = 0;
  double rms = 0;                   // point-to-plane residual of the last iteration
  std::size_t pairs = 0;
};

// Aligns `source` to `target` (which needs normals) from `initial`.
IcpResult icp_point_to_plane(const PointCloud& source, const PointCloud& target, const IcpOptions& options = {},
                             const Eigen::Isometry3d& initial = Eigen::Isometry3d::Identity());

}  // namespace scanpipe
