#pragma once
// A k-d tree over a cloud's positions (nanoflann), with k-nearest and radius queries and
// batch queries that run in parallel. Queries are const and thread-safe.
#include <Eigen/Core>
#include <cstdint>
#include <limits>
#include <memory>
#include <span>
#include <utility>
#include <vector>

namespace scanpipe {

class KdTree {
 public:
  // Keeps a view of `points` (they must outlive the tree and not move) and a copy in
  // Morton (z-order) order: neighbours are then close in memory, which makes queries on
  // clouds stored in random order several times faster.
  explicit KdTree(std::span<const Eigen::Vector3d> points, std::size_t leaf_size = 10);
  ~KdTree();
  KdTree(KdTree&&) noexcept;
  KdTree& operator=(KdTree&&) noexcept;

  std::size_t size() const { return points_.size(); }
  std::span<const Eigen::Vector3d> points() const { return points_; }
  // Indices of the points in Morton order: batch loops that follow it query coherently.
  std::span<const std::uint32_t> spatial_order() const { return order_; }

  // The k nearest points to q, nearest first; returns how many were found (<= k).
  std::size_t knn(const Eigen::Vector3d& q, std::size_t k, std::uint32_t* indices, double* squared_distances) const;

  // The k nearest points to q within `max_distance` (at it included), nearest first;
  // returns how many there are (<= k). The bound prunes the search from the start, so a
  // query far from the cloud (a sample outside another view's overlap) costs little,
  // where knn() would go on to find its far nearest.
  std::size_t knn_within(const Eigen::Vector3d& q, std::size_t k, double max_distance, std::uint32_t* indices,
                         double* squared_distances) const;
  // knn_within for one point: whether there is one, and which.
  bool nearest_within(const Eigen::Vector3d& q, double max_distance, std::uint32_t& index, double& squared_distance) const {
    return knn_within(q, 1, max_distance, &index, &squared_distance) == 1;
  }

  // Every point strictly within `radius` of q as (index, squared distance), nearest first
  // when `sorted`.
  void radius(const Eigen::Vector3d& q, double radius, std::vector<std::pair<std::uint32_t, double>>& out,
              bool sorted = true) const;

  // The points as the tree stores them, in spatial_order(): a query's neighbours lie close
  // together here, where an array in the input's order is read at random. A loop that
  // reads many neighbours of each query (a fusion) runs faster on these.
  std::span<const Eigen::Vector3d> ordered_points() const;
  // radius() with indices into ordered_points() (slot k is input point spatial_order()[k]).
  void ordered_radius(const Eigen::Vector3d& q, double radius, std::vector<std::pair<std::uint32_t, double>>& out,
                      bool sorted = true) const;

 private:
  struct Index;
  std::span<const Eigen::Vector3d> points_;
  std::vector<std::uint32_t> order_;  // local slot -> input index
  std::unique_ptr<Index> index_;
};

// A KdTree over `points` built the first time it is asked for: once, by whichever thread
// asks first while the others wait. For a tree that is only a fallback (a scan's views are
// searched on their ray bins, ray_bins.hpp, and the bins answered every query of the
// registration bench's sets): building it is a fifth of a view's setup.
class LazyKdTree {
 public:
  LazyKdTree();
  explicit LazyKdTree(std::span<const Eigen::Vector3d> points);
  ~LazyKdTree();
  LazyKdTree(LazyKdTree&&) noexcept;
  LazyKdTree& operator=(LazyKdTree&&) noexcept;

  std::span<const Eigen::Vector3d> points() const { return points_; }
  const KdTree& tree() const;
  bool built() const;

 private:
  struct Once;
  std::span<const Eigen::Vector3d> points_;
  std::unique_ptr<Once> once_;
};

// The nearest point to a query that moves a little between calls (an ICP sample as the
// motion converges), searched again only when it may have changed: the last search's
// position, the nearest it found within its bound and the distance to the second nearest.
// While the query stays within half the gap between those two of where it was searched,
// no other point can have come nearer (the triangle inequality), so the answer is exact.
// Kept in single precision, the test's rounding counted against it (a distance rounded
// up, the second down, the position's error added to the move): a registration's final
// pass holds one per sample, hundreds of thousands written once each, and half the bytes
// is half the fresh pages.
struct TrackedNearest {
  Eigen::Vector3f searched_at = Eigen::Vector3f::Constant(std::numeric_limits<float>::quiet_NaN());  // never
  std::uint32_t index = 0;
  float distance = std::numeric_limits<float>::infinity();  // to the nearest (infinity: none within the bound)
  float second = 0;  // to the second nearest, or the bound when there is none
};

// The nearest point to q within `max_distance` (false if none), through `tracked`; a search,
// when one is needed, looks within `bound` (>= max_distance: the larger, the longer its
// answer lasts, the more it costs).
bool nearest_within(const KdTree& tree, const Eigen::Vector3d& q, double max_distance, double bound, TrackedNearest& tracked,
                    std::uint32_t& index);

// nearest_within's parts, for a search of another kind over the same points (ray_bins.hpp):
// whether the last search's answer still holds at q; a new search's answer recorded (the
// two nearest within `bound`, `found` of them); and the answer read back.
bool still_nearest(const TrackedNearest& tracked, const Eigen::Vector3d& q, double max_distance);
void record_search(TrackedNearest& tracked, const Eigen::Vector3d& q, double bound, std::size_t found, const std::uint32_t* indices,
                   const double* squared_distances);
bool tracked_answer(const TrackedNearest& tracked, std::span<const Eigen::Vector3d> points, const Eigen::Vector3d& q, double max_distance,
                    std::uint32_t& index);

// The k nearest neighbours of many queries, one row of k per query (rows of clouds with
// fewer than k points are padded with the last neighbour found).
struct Neighbours {
  std::size_t k = 0;
  std::vector<std::uint32_t> indices;  // size() = queries * k
  std::vector<float> squared_distances;
  std::span<const std::uint32_t> of(std::size_t i) const { return {indices.data() + i * k, k}; }
  std::size_t count() const { return k ? indices.size() / k : 0; }
};

Neighbours knn_batch(const KdTree& tree, std::span<const Eigen::Vector3d> queries, std::size_t k);

// Every point within `radius` of each query (unsorted), in parallel.
std::vector<std::vector<std::uint32_t>> radius_batch(const KdTree& tree, std::span<const Eigen::Vector3d> queries,
                                                     double radius);

}  // namespace scanpipe
