#pragma once
// The comparison set: the everyday uniform methods and the paper's two feature-sensitive
// references. Each returns ascending input indices (a true subset, like the k-means
// method) and has a target-count form, so comparisons run at equal output size.
#include <cstdint>
#include <functional>
#include <vector>

#include "core/point_cloud.hpp"

namespace scanpipe {

// Uniform voxel grid of side `voxel`: per occupied voxel, the input point nearest the
// centroid of its points (PCL's VoxelGrid, but a subset).
std::vector<std::uint32_t> voxel_grid(const PointCloud& cloud, double voxel);

// `count` distinct points drawn uniformly, deterministic by seed.
std::vector<std::uint32_t> random_subset(const PointCloud& cloud, std::size_t count, std::uint64_t seed = 1);

// Lee, Woo & Suk 2001 (the paper's ref. [18]): cubes of side `cell_size` over the box,
// each split into octants while the standard deviation of its normals exceeds
// `normal_std` (and depth < max_depth); one point per leaf, nearest the leaf's centroid.
struct Grid3dOptions {
  double cell_size = 0;
  double normal_std = 0.4;  // sqrt(mean |n - mean n|^2)
  int max_depth = 8;
};
std::vector<std::uint32_t> grid3d_lee(const PointCloud& cloud, const Grid3dOptions& options);

// Pauly, Gross & Kobbelt 2002 (ref. [13]), hierarchical clustering: split a cluster by
// the plane through its centroid normal to its principal direction while it has more
// than `max_size` points or its surface variation l0 / (l0 + l1 + l2) exceeds
// `max_variation`; one point per cluster, nearest its centroid.
struct HierarchyOptions {
  std::size_t max_size = 32;
  double max_variation = 0.1;
};
std::vector<std::uint32_t> hierarchy_pauly(const PointCloud& cloud, const HierarchyOptions& options);

// The search behind every target-count mode: finds a parameter x whose count(x) is within
// `tolerance` of `target`, assuming count falls roughly as x^slope (slope < 0). Returns the
// best x found and sets `evaluations`; throws Error when the tolerance is not reached.
// The search stays within [x_min, x_max] when they are given (> 0).
double search_parameter_for_count(const std::function<std::size_t(double)>& count, std::size_t target,
                                  double tolerance, double x0, double slope, int* evaluations = nullptr,
                                  double x_min = 0, double x_max = 0);

// Target-count forms (within `tolerance`, relative).
std::vector<std::uint32_t> voxel_grid_to_count(const PointCloud& cloud, std::size_t target, double tolerance = 0.01);
std::vector<std::uint32_t> grid3d_lee_to_count(const PointCloud& cloud, std::size_t target, Grid3dOptions options,
                                               double tolerance = 0.01);
std::vector<std::uint32_t> hierarchy_pauly_to_count(const PointCloud& cloud, std::size_t target,
                                                    HierarchyOptions options, double tolerance = 0.01);

}  // namespace scanpipe
