#pragma once
// Points grouped by the cubes of a grid: the k-means method's grid start (section 3.1),
// its count of occupied cubes for a target search, and the boundary step's fixed-radius
// neighbour searches, without a tree walk. Internal to the simplify library;
// docs/simplification.md, "The grid start without a k-d tree", explains the choices.
#include <algorithm>
#include <array>
#include <bit>
#include <cstdint>
#include <span>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "core/point_cloud.hpp"

namespace scanpipe::detail {

// 3.1, the paper's order-independent alternative: cubes of side DT over the bounding box;
// in each non-empty cube the point nearest its centre. The occupied cubes are kept (their
// points and their centroid), so that the assignment can search a point's neighbouring
// cubes instead of a k-d tree.
//
// A cube is keyed densely, x-major: (ix * ny + iy) * nz + iz. No axis has a fixed bit
// budget; only the whole grid must stay under 2^62 cubes (a DT a millionth of the
// diagonal still does).
struct CubeGrid {
  Eigen::Vector3d origin = Eigen::Vector3d::Zero();
  double side = 0;
  std::uint64_t nx = 1, ny = 1, nz = 1;
  std::uint64_t key(std::uint64_t ix, std::uint64_t iy, std::uint64_t iz) const { return (ix * ny + iy) * nz + iz; }
  std::array<std::uint64_t, 3> cell(std::uint64_t k) const { return {k / (ny * nz), (k / nz) % ny, k % nz}; }
  int key_bits() const { return std::bit_width(cells() - 1); }
  std::uint64_t cells() const { return nx * ny * nz; }
};

// The cubes of side dt over `box`, centred on it (no sliver of cells holds only the points
// on its far faces). Throws Error for a grid of over 2^62 cubes.
CubeGrid cube_grid(const BoundingBox& box, double dt);
// A point's cube (ix, iy, iz), the far faces' points in the last cube. Each coordinate is
// clamped to the grid first, then truncated: the cube floor() then a clamp would give,
// without floor's library call (half the time of a cube count's keys).
inline std::array<std::uint64_t, 3> cube_cell(const Eigen::Vector3d& p, const CubeGrid& g) {
  // (Through signed integers: one instruction each way, where unsigned ones take several.)
  const auto index = [](double rel, std::uint64_t cubes) {
    const double last = static_cast<double>(static_cast<std::int64_t>(cubes - 1));
    return static_cast<std::uint64_t>(static_cast<std::int64_t>(std::clamp(rel, 0.0, last)));
  };
  return {index((p.x() - g.origin.x()) / g.side, g.nx), index((p.y() - g.origin.y()) / g.side, g.ny),
          index((p.z() - g.origin.z()) / g.side, g.nz)};
}
inline std::uint64_t cube_key(const Eigen::Vector3d& p, const CubeGrid& g) {
  const auto [ix, iy, iz] = cube_cell(p, g);
  return g.key(ix, iy, iz);
}
// Each point's cube key.
void cube_keys(std::span<const Eigen::Vector3d> pts, const CubeGrid& g, std::vector<std::uint64_t>& key);
// Stable LSD radix sort of `v` by its bits [from, to), 11 bits a pass.
void radix_sort(std::vector<std::uint64_t>& v, int from, int to);

struct GridCells {
  CubeGrid grid;
  std::vector<std::uint64_t> key;        // per occupied cube, ascending
  std::vector<std::uint32_t> centroid_slot;  // per occupied cube: its point nearest its centre, as a place in `points`
  std::vector<std::uint32_t> offsets{0}; // points of cube k: points[offsets[k] .. offsets[k+1])
  std::vector<std::uint32_t> points;
  std::vector<Eigen::Vector3d> position;  // of points[j], gathered once: the assignment then reads in order
};

// The cubes of side dt over `frame` (the points' own box, or a larger one they lie in).
GridCells grid_cells(std::span<const Eigen::Vector3d> pts, double dt, const BoundingBox& frame);
// Every cell's occupied cube (or UINT32_MAX), for a grid of at most 4 cells a point; else
// empty, and neighbour_cubes searches the sorted keys.
std::vector<std::uint32_t> dense_index(const GridCells& g, std::size_t points);
// The occupied cubes among the 3 x 3 x 3 around the cube at `cell` (itself included).
void neighbour_cubes(const GridCells& g, std::span<const std::uint32_t> dense, const std::array<std::uint64_t, 3>& cell,
                     std::vector<std::uint32_t>& near);

// Fixed-radius neighbours of a point set by a grid of cubes of side `r`: all points within r
// of a point lie in the 3 x 3 x 3 cubes around its own. For the centroids of the boundary
// step, about 20 candidates a query, without a tree walk.
struct RadiusGrid {
  GridCells cells;
  std::vector<std::uint32_t> dense;
  double r;
  RadiusGrid(std::span<const Eigen::Vector3d> pts, double r)
      : cells(grid_cells(pts, r, bounding_box(pts))), dense(dense_index(cells, pts.size())), r(r) {}
  // Calls visit(j) for every slot j (a place in cells.points and cells.position) of the 27
  // cubes around q's own: every point within r of q among them, cube by cube (the same
  // order for the same set: results do not depend on the thread count).
  template <class Visit>
  void for_each_near(const Eigen::Vector3d& q, std::vector<std::uint32_t>& near, Visit&& visit) const {
    neighbour_cubes(cells, dense, cube_cell(q, cells.grid), near);
    for (const auto c : near)
      for (std::uint32_t j = cells.offsets[c]; j < cells.offsets[c + 1]; ++j) visit(j);
  }
  // The points within r of `q`, as (index, squared distance).
  void radius(const Eigen::Vector3d& q, std::vector<std::pair<std::uint32_t, double>>& out, std::vector<std::uint32_t>& near) const {
    out.clear();
    for_each_near(q, near, [&](std::uint32_t j) {
      if (const double d2 = (cells.position[j] - q).squaredNorm(); d2 < r * r) out.emplace_back(cells.points[j], d2);
    });
  }
};

}  // namespace scanpipe::detail
