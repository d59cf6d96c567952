#pragma once
// Normal estimation.
//  - PCA over the k nearest neighbours (Hoppe et al. 1992): the direction of least variance.
//  - Orientation toward a viewpoint, or consistent orientation by propagation along a
//    minimum spanning tree of the neighbour graph weighted by 1 - |n_i . n_j| (Hoppe 1992).
//  - Organized scans: the area-weighted mean of the normals of the pixel-grid triangles
//    around each point (Max 1999, the paper's choice, section 2), skipping triangles that
//    span a depth jump.
#include <Eigen/Core>
#include <optional>
#include <span>
#include <vector>

#include "core/kdtree.hpp"
#include "core/point_cloud.hpp"
#include "core/progress.hpp"

namespace scanpipe {

struct NormalOptions {
  std::size_t k = 16;                         // neighbours for PCA (including the point)
  std::optional<Eigen::Vector3d> viewpoint;   // orient toward it when known
  bool orient = true;                         // propagate a consistent orientation otherwise
  std::size_t orientation_k = 8;              // neighbour graph for propagation
  bool use_grid = true;                       // organized clouds: pixel-grid normals
  double max_edge_factor = 5.0;               // grid: skip triangles with an edge longer than
                                              // this times the median grid edge (depth jumps)
};

// Unoriented unit PCA normals of every point (parallel).
std::vector<Eigen::Vector3d> pca_normals(const KdTree& tree, std::size_t k, const Progress& progress = {});

// Flips each normal to face `viewpoint`.
void orient_toward(std::span<Eigen::Vector3d> normals, std::span<const Eigen::Vector3d> points,
                   const Eigen::Vector3d& viewpoint);

// Consistent orientation by MST propagation. In each connected part of the graph the
// point with the largest z is turned to +z first (Hoppe's rule for a closed surface).
void orient_by_propagation(std::span<Eigen::Vector3d> normals, std::span<const Eigen::Vector3d> points,
                           const Neighbours& graph);

// Area-weighted pixel-grid normals of an organized cloud; points with no valid triangle
// around them get a zero vector (callers fill them another way). Oriented toward
// `viewpoint` (the camera centre, the origin of a scan's frame, by default).
std::vector<Eigen::Vector3d> grid_normals(const PointCloud& organized, double max_edge_factor,
                                          const Eigen::Vector3d& viewpoint = Eigen::Vector3d::Zero());

// Fills cloud.normals by the method that fits the cloud (grid for organized scans, PCA
// otherwise) and orients them as the options say.
void estimate_normals(PointCloud& cloud, const NormalOptions& options, const Progress& progress = {});

}  // namespace scanpipe
