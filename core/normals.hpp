#pragma once
// Normal estimation.
//  - PCA over the k nearest neighbours (Hoppe et al. 1992): the direction of least variance.
//  - Orientation toward a viewpoint, or consistent orientation by propagation along a
//    minimum spanning tree of the neighbour graph weighted by 1 - |n_i . n_j| (Hoppe 1992).
//  - Organized scans: the area-weighted mean of the normals of the pixel-grid triangles
//    around each point (Max 1999, the paper's choice, section 2), skipping triangles that
//    span a depth jump. On a scan whose noise is large against its pixel spacing those
//    normals are noisy, so the grid fit grows to a plane over a (2r+1)^2 pixel window,
//    r chosen from the data, refitted with neighbours weighted by their distance to the
//    plane so that a window across a crease keeps to its own side (docs/pipeline.md).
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
  // Grid window: 0 keeps the triangles (the paper's choice), r >= 1 fits a plane over
  // (2r+1)^2 pixels, -1 chooses the radius from the data (the smallest whose normals'
  // expected error is within grid_normal_error_deg; the triangles when a 3 x 3 window's
  // already is). The window registers noisy views far better but changes what the
  // simplification keeps (docs/pipeline.md), so it is asked for, not the default.
  int grid_radius = 0;
  double grid_normal_error_deg = 4.0;
  int grid_max_radius = 6;                    // the largest radius the choice may take
  int crease_iterations = 2;                  // window refits weighted by distance to the plane
  double crease_scale = 5.0;                  // that weight's cutoff, in median window rms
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

// Plane fits over the (2r+1)^2 pixel window around each point (r >= 1), refitted
// `options.crease_iterations` times; oriented toward `viewpoint`. Points whose window holds
// fewer than 3 usable pixels get a zero vector, as in grid_normals.
std::vector<Eigen::Vector3d> window_normals(const PointCloud& organized, int radius, const NormalOptions& options,
                                            const Eigen::Vector3d& viewpoint = Eigen::Vector3d::Zero());

// The points of an organized cloud, each moved along its 3 x 3 window's plane normal onto that
// plane (fitted as window_normals fits it, with options.crease_iterations refits), except
// where the cloud's own normals within those 3 x 3 pixels turn by more than
// `max_turn_deg` from the point's (a crease, whose plane is neither face's). On a face
// the point's noise along the normal falls by about the window's count; a registration
// pairs such points (docs/registration.md, "Views projected onto their window planes").
std::vector<Eigen::Vector3d> positions_on_window_planes(const PointCloud& organized, double max_turn_deg, const NormalOptions& options);

// Which points of an organized cloud lie on a crease, by the test above: the cloud's
// normals within the point's 3 x 3 pixels turn by more than `max_turn_deg` from its own
// (1: on a crease). A registration leaves pairs to such points out of its last pass.
std::vector<char> crease_points(const PointCloud& organized, double max_turn_deg);

// The window radius `options` gives this organized cloud: options.grid_radius when it is
// set, otherwise the choice from the data (0: the triangles).
int grid_window_radius(const PointCloud& organized, const NormalOptions& options);

// Fills cloud.normals by the method that fits the cloud (grid for organized scans, PCA
// otherwise) and orients them as the options say. Returns the grid window's radius the
// normals took (0: the grid triangles, or no grid).
int estimate_normals(PointCloud& cloud, const NormalOptions& options, const Progress& progress = {});

}  // namespace scanpipe
