#pragma once
// Pairwise registration: point-to-plane ICP (Chen & Medioni 1992) over a pyramid of
// voxel-reduced clouds, coarse to fine, with a robust (Tukey) loss and correspondences
// bounded by distance and by normal agreement. Each level's least-squares problem is
// built once in Ceres (one residual block per source sample, over a rigid motion about
// the source's centroid); iterations only refresh the correspondences the blocks point
// at, searched in parallel. See docs/registration.md.
#include <Eigen/Geometry>
#include <memory>
#include <vector>

#include "core/kdtree.hpp"
#include "core/ray_bins.hpp"
#include "core/point_cloud.hpp"

namespace scanpipe {

struct IcpLevel {
  double voxel = 0;         // the clouds reduced to one point per voxel of this side (0: as given)
  double max_distance = 0;  // pairs farther apart are not pairs
  int iterations = 30;
};

struct IcpOptions {
  std::vector<IcpLevel> levels;      // coarse to fine; empty: default_levels(diagonal of the target)
  double tukey_factor = 0.5;         // Tukey's c = this times the level's max_distance
  double normal_agreement_deg = 45;  // pairs whose normals differ more are not pairs
  std::size_t max_points = 5000;     // source samples per level (evenly chosen)
  double convergence = 1e-7;         // a level ends when the motion changes less (radians + diagonals)
  std::size_t min_pairs = 12;        // fewer at any level: the clouds do not overlap from this start
  // The pyramid's levels before this one are skipped: for a start already within the finer
  // levels' reach (a pair checked where the other pairs have placed its views).
  std::size_t first_level = 0;
};

// Levels that worked on scans of 150 mm parts (docs/registration.md), as fractions of the
// diagonal: voxels of 2.7%, 1.3% and 0.7%, pairs within 5.3%, 2.7% and 1%, and a last
// pass at full resolution within 0.5%.
std::vector<IcpLevel> default_levels(double diagonal);

struct IcpResult {
  Eigen::Isometry3d target_from_source = Eigen::Isometry3d::Identity();
  int iterations = 0;
  double rms = 0;          // point-to-plane residual over the pairs of the last iteration
  std::size_t pairs = 0;   // of the finest level
  double overlap = 0;      // pairs / source samples at the finest level
  Eigen::Matrix<double, 6, 6> information = Eigen::Matrix<double, 6, 6>::Zero();  // J^T J (rotation, translation)
};

// Aligns `source` to `target` (both need normals) from `initial`. Throws Error when a
// level finds fewer than min_pairs pairs (the clouds do not overlap from this start).
IcpResult icp_point_to_plane(const PointCloud& source, const PointCloud& target, const IcpOptions& options = {},
                             const Eigen::Isometry3d& initial = Eigen::Isometry3d::Identity());

// A cloud reduced for each of a set of ICP levels, with a k-d tree per level: a view that
// takes part in several pairs is reduced and indexed once, not once per pair.
struct IcpPyramid {
  std::vector<IcpLevel> levels;
  std::vector<PointCloud> clouds;   // per level
  std::vector<LazyKdTree> trees;    // per level, over clouds[k]: built with the pyramid, but for finest_bins' fallback
  Eigen::Vector3d centroid = Eigen::Vector3d::Zero();  // of the whole cloud
  double diagonal = 0;              // of the whole cloud's bounding box
  // The last level's points by their camera rays (ray_bins.hpp), when it is the whole cloud
  // and `rays` was given; the searches into that level are then made on them (the same
  // answers as its tree's), and its tree is built only if they cannot answer one. Empty:
  // the tree alone.
  RayBins finest_bins;
};
// Throws Error when the cloud is empty or has no normals, or a level is out of its domain.
// `rays`: where the cloud was seen from, for finest_bins (a pitch of 0: no bins).
IcpPyramid icp_pyramid(PointCloud cloud, const std::vector<IcpLevel>& levels, const RayFrame& rays = {});

// The same alignment over pyramids built with the same levels (options.levels is ignored).
IcpResult icp_point_to_plane(const IcpPyramid& source, const IcpPyramid& target, const IcpOptions& options = {},
                             const Eigen::Isometry3d& initial = Eigen::Isometry3d::Identity());

// One point per occupied voxel: the mean position and the mean (renormalized) normal of
// the points in it.
PointCloud voxel_reduce(const PointCloud& cloud, double voxel);

// The extent of a view from the 1st to the 99th percentile on each axis: the scale of
// voxels and reaches, which a few stray (flying) points must not set.
double robust_diagonal(const std::vector<Eigen::Vector3d>& points);

}  // namespace scanpipe
