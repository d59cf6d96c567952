#pragma once
// A view's points binned by their ray from the camera that saw them: a nearest-point search
// that answers exactly what the k-d tree would, at about half its cost, for the queries an
// ICP makes against an organized scan (docs/registration.md, "Searches on the views' rays").
//
// A camera sees one surface point per pixel, so the points binned at the pixel pitch by
// their ray coordinates (x/z, y/z in the camera frame) lie one or two to a bin, and the
// points near a query lie in the bins around its ray. How many bins around is bounded:
// every point within r of q (depth z > r, ray coordinates u, v) lies on a ray within
// r sqrt(1 + u^2) / (z - r) of q's along x and r sqrt(1 + v^2) / (z - r) along y. The
// search scans the 3 x 3 bins around q's ray, then the bins within that window of the
// second nearest found so far, which for a query on the surface is a few pixels. A query
// whose ray meets the view's surface far from it in depth (hidden behind it: a quarter of
// a registration's searches, samples outside their pair's overlap) finds nothing in its
// 3 x 3 bins, and is then answered from the depth range of the 8 x 8-bin tiles its window
// touches instead of a scan of that window.
#include <Eigen/Geometry>
#include <array>
#include <cstdint>
#include <span>
#include <vector>

#include "core/kdtree.hpp"
#include "core/point_cloud.hpp"

namespace scanpipe {

// Where a cloud's points were seen from: the motion into its camera's frame and the bins'
// pitch in ray coordinates (ray_pitch()); a pitch of 0: not one camera's view (no bins).
struct RayFrame {
  Eigen::Isometry3d camera_from_points = Eigen::Isometry3d::Identity();
  double pitch = 0;
};

class RayBins {
 public:
  RayBins() = default;
  // `points` in the frame queries and answers are in (any), `camera_from_points` the motion
  // into the camera's frame (its centre the origin, +z ahead), `pitch` the bins' side in
  // ray coordinates (ray_pitch()). The points must outlive the bins and not move (as a
  // KdTree's). Points at or behind the camera's plane are in no bin, and the queries that
  // could reach them get no answer; so do all when the rays spread over far more bins than
  // there are points, or stack several points to a bin on average (a cloud not in its
  // camera's frame: the k-d tree serves it better).
  RayBins(std::span<const Eigen::Vector3d> points, const Eigen::Isometry3d& camera_from_points, double pitch);

  bool empty() const { return start_.empty(); }

  // The nearest and second nearest points to q within `bound` (inclusive), nearest first,
  // as KdTree::knn_within(q, 2, bound) finds them; returns how many (0-2), or -1 where the
  // bins cannot answer cheaply (q within the bound of the camera's plane, a window over
  // max_window bins a side, empty bins): ask the tree then.
  int two_nearest_within(const Eigen::Vector3d& q, double bound, std::uint32_t* indices, double* squared_distances) const;

  static constexpr int max_window = 24;

 private:
  struct Best;
  void scan_row(const Eigen::Vector3d& q, int y, int x0, int x1, Best& best) const;
  // Whether a tile over bins x0..x1, y0..y1 holds a point of camera depth within r of z.
  bool depth_within(int x0, int x1, int y0, int y1, double z, double r) const;
  static constexpr int tile = 8;  // bins a side
  std::span<const Eigen::Vector3d> points_;
  Eigen::Isometry3d camera_from_points_ = Eigen::Isometry3d::Identity();
  double pitch_ = 0, u0_ = 0, v0_ = 0;
  int nx_ = 0, ny_ = 0;
  std::vector<std::uint32_t> start_;  // bin b (row-major) holds slots start_[b] .. start_[b + 1]
  std::vector<std::uint32_t> index_;  // slot -> point (in pixel order, as a scan's points are, nearly in slot order)
  int tiles_x_ = 0;
  std::vector<std::array<float, 2>> tile_depth_;  // per tile of tile x tile bins: its points' least and greatest camera depth
};

// The ray pitch of an organized view in its camera's frame: the median step of x/z between
// points on horizontally neighbouring pixels (the camera's 1/fx near its centre). 0 when
// the view is not organized or has too few such neighbours.
double ray_pitch(const PointCloud& view);

// The two nearest within `bound` as KdTree::knn_within(q, 2, bound) finds them, asked of
// `bins` (over the same points as `tree`) and of the tree where the bins cannot answer
// (built then, if it was not).
std::size_t two_nearest_within(const LazyKdTree& tree, const RayBins& bins, const Eigen::Vector3d& q, double bound, std::uint32_t* indices,
                               double* squared_distances);

// kdtree.hpp's tracked nearest_within over the same points as `tree`, its searches made by
// two_nearest_within above.
bool nearest_within(const LazyKdTree& tree, const RayBins& bins, const Eigen::Vector3d& q, double max_distance, double bound,
                    TrackedNearest& tracked, std::uint32_t& index);

}  // namespace scanpipe
