#include "simplify/cube_grid.hpp"

#include <algorithm>
#include <bit>
#include <cmath>
#include <limits>
#include <numeric>
#include <utility>

#include <fmt/format.h>

#include "core/error.hpp"

namespace scanpipe::detail {

// The cubes are centred on the box, so no sliver of cells holds only the points on its far
// faces (which would put a row of centroids right behind the true border row).
CubeGrid cube_grid(const BoundingBox& box, double dt) {
  const Eigen::Vector3d extent = box.max - box.min;
  const Eigen::Array3d per_axis = (extent / dt).array().floor() + 1;
  if (!(per_axis.prod() < 0x1p62))
    throw Error("", "interval", fmt::format("DT = {:g} is too small for the cloud's extent {:g}: over 2^62 cubes", dt, extent.maxCoeff()));
  CubeGrid g;
  g.side = dt;
  g.origin = box.min - 0.5 * (per_axis.matrix() * dt - extent);
  g.nx = static_cast<std::uint64_t>(per_axis.x());
  g.ny = static_cast<std::uint64_t>(per_axis.y());
  g.nz = static_cast<std::uint64_t>(per_axis.z());
  return g;
}

// Each point's cube key.
void cube_keys(std::span<const Eigen::Vector3d> pts, const CubeGrid& g, std::vector<std::uint64_t>& key) {
  key.resize(pts.size());
#pragma omp parallel for schedule(static)
  for (std::size_t i = 0; i < pts.size(); ++i) key[i] = cube_key(pts[i], g);
}

namespace {
// A point's squared distance to the centre of its cube `key`, in cube sides.
double centre_distance2(const Eigen::Vector3d& p, const CubeGrid& g, std::uint64_t key) {
  const auto [ix, iy, iz] = g.cell(key);
  const Eigen::Array3d rel = ((p - g.origin) / g.side).array();
  return (rel - Eigen::Array3d(double(ix), double(iy), double(iz)) - 0.5).matrix().squaredNorm();
}
}  // namespace

// Stable LSD radix sort of `v` by its bits [from, to), 11 bits a pass: a grid's keys need
// two or three passes.
void radix_sort(std::vector<std::uint64_t>& v, int from, int to) {
  constexpr int digit = 11;
  constexpr std::size_t buckets = std::size_t{1} << digit;
  std::vector<std::uint64_t> scratch(from < to ? v.size() : 0);
  std::vector<std::size_t> start(buckets);
  for (int shift = from; shift < to; shift += digit) {
    std::fill(start.begin(), start.end(), 0);
    for (const auto k : v) ++start[(k >> shift) & (buckets - 1)];
    std::size_t sum = 0;
    for (auto& s : start) sum += std::exchange(s, sum);
    for (const auto k : v) scratch[start[(k >> shift) & (buckets - 1)]++] = k;
    v.swap(scratch);
  }
}

namespace {
// Sorts the points by cube key, keeping input order within a cube: `key` becomes the sorted
// keys and `points` the point indices in that order.
void sort_by_cube(std::vector<std::uint64_t>& key, int key_bits, std::vector<std::uint32_t>& points) {
  const std::size_t n = key.size();
  points.resize(n);
  if (key_bits <= 32) {  // the index rides in the low half: one array of 8 bytes a point to sort
#pragma omp parallel for schedule(static)
    for (std::size_t i = 0; i < n; ++i) key[i] = key[i] << 32 | i;
    radix_sort(key, 32, 32 + key_bits);
#pragma omp parallel for schedule(static)
    for (std::size_t i = 0; i < n; ++i) {
      points[i] = static_cast<std::uint32_t>(key[i]);
      key[i] >>= 32;
    }
    return;
  }
  // Over 2^32 cubes in the box (a DT far below the sampling): a comparison sort will do.
  std::iota(points.begin(), points.end(), 0u);
  std::stable_sort(points.begin(), points.end(), [&](std::uint32_t a, std::uint32_t b) { return key[a] < key[b]; });
  std::vector<std::uint64_t> sorted(n);
  for (std::size_t i = 0; i < n; ++i) sorted[i] = key[points[i]];
  key.swap(sorted);
}
}  // namespace

// The cubes of side dt over `frame` (the points' own box, or a larger one they lie in).
GridCells grid_cells(std::span<const Eigen::Vector3d> pts, double dt, const BoundingBox& frame) {
  GridCells g;
  g.grid = cube_grid(frame, dt);
  std::vector<std::uint64_t> key;
  cube_keys(pts, g.grid, key);
  sort_by_cube(key, g.grid.key_bits(), g.points);
  for (std::size_t i = 0; i < key.size(); ++i) {
    if (i > 0 && key[i] == key[i - 1]) continue;
    if (i > 0) g.offsets.push_back(static_cast<std::uint32_t>(i));
    g.key.push_back(key[i]);
  }
  g.offsets.push_back(static_cast<std::uint32_t>(key.size()));
  // (An exact tie in distance goes to the lower index; real coordinates practically never tie.)
  g.centroid_slot.resize(g.key.size());
  g.position.resize(key.size());
#pragma omp parallel for schedule(static)
  for (std::size_t k = 0; k < g.key.size(); ++k) {
    double best_d2 = std::numeric_limits<double>::infinity();
    for (std::size_t j = g.offsets[k]; j < g.offsets[k + 1]; ++j) {
      g.position[j] = pts[g.points[j]];
      const double d2 = centre_distance2(g.position[j], g.grid, g.key[k]);
      if (d2 < best_d2) {
        best_d2 = d2;
        g.centroid_slot[k] = static_cast<std::uint32_t>(j);
      }
    }
  }
  return g;
}

// The occupied cubes among the 3 x 3 x 3 around the cube at `cell` (itself included). With
// `dense` (every cell's cube, or UINT32_MAX: a grid of few cells) each is one look-up;
// else, per (x, y) row, the cubes z - 1 .. z + 1 are adjacent keys: one search a row.
void neighbour_cubes(const GridCells& g, std::span<const std::uint32_t> dense, const std::array<std::uint64_t, 3>& cell,
                     std::vector<std::uint32_t>& near) {
  const CubeGrid& grid = g.grid;
  const auto [ix, iy, iz] = cell;
  near.clear();
  const std::uint64_t z0 = iz ? iz - 1 : 0, z1 = std::min(iz + 1, grid.nz - 1);
  for (std::uint64_t x = ix ? ix - 1 : 0; x <= std::min(ix + 1, grid.nx - 1); ++x)
    for (std::uint64_t y = iy ? iy - 1 : 0; y <= std::min(iy + 1, grid.ny - 1); ++y) {
      if (!dense.empty()) {
        for (std::uint64_t z = z0; z <= z1; ++z)
          if (const std::uint32_t c = dense[grid.key(x, y, z)]; c != UINT32_MAX) near.push_back(c);
        continue;
      }
      const std::uint64_t last = grid.key(x, y, z1);
      for (auto it = std::lower_bound(g.key.begin(), g.key.end(), grid.key(x, y, z0)); it != g.key.end() && *it <= last; ++it)
        near.push_back(static_cast<std::uint32_t>(it - g.key.begin()));
    }
}

// Every cell's occupied cube (or UINT32_MAX), for a grid of at most 4 cells a point (16
// bytes a point at most); else empty, and neighbour_cubes searches the sorted keys.
std::vector<std::uint32_t> dense_index(const GridCells& g, std::size_t points) {
  std::vector<std::uint32_t> dense;
  if (g.grid.cells() > 4 * points) return dense;
  dense.assign(g.grid.cells(), UINT32_MAX);
  for (std::size_t k = 0; k < g.key.size(); ++k) dense[g.key[k]] = static_cast<std::uint32_t>(k);
  return dense;
}

}  // namespace scanpipe::detail
