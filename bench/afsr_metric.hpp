#pragma once
// A second, independent instrument for the simplification metrics: CGAL's advancing-front
// surface reconstruction of the simplified set, and exact distances from every original
// point to that surface through CGAL's AABB tree. Our own metric (simplify/metrics.hpp)
// triangulates with local Delaunay umbrellas; a method tuned against one instrument could
// exploit its quirks, so the bench reports both. Benchmark-only (needs CGAL).
#include <CGAL/AABB_traits.h>
#include <CGAL/AABB_tree.h>
#include <CGAL/AABB_triangle_primitive.h>
#include <CGAL/Advancing_front_surface_reconstruction.h>
#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <vector>

#include "core/point_cloud.hpp"

namespace scanpipe::bench {

struct AfsrError {
  double delta_avg = 0, delta_max = 0;  // relative to the original's bounding-box diagonal
  double sigma_over_mean = 0;           // of the reconstruction's unique edge lengths
  std::size_t triangles = 0;
};

inline AfsrError afsr_error(const PointCloud& original, const PointCloud& simplified) {
  using Kernel = CGAL::Exact_predicates_inexact_constructions_kernel;
  using Point = Kernel::Point_3;
  using Triangle = Kernel::Triangle_3;
  using Primitive = CGAL::AABB_triangle_primitive<Kernel, std::vector<Triangle>::const_iterator>;
  using Tree = CGAL::AABB_tree<CGAL::AABB_traits<Kernel, Primitive>>;
  auto point = [](const Eigen::Vector3d& p) { return Point(p.x(), p.y(), p.z()); };

  std::vector<Point> points;
  points.reserve(simplified.size());
  for (const auto& p : simplified.positions) points.push_back(point(p));
  std::vector<std::array<std::size_t, 3>> facets;
  CGAL::advancing_front_surface_reconstruction(points.begin(), points.end(), std::back_inserter(facets));
  AfsrError e;
  e.triangles = facets.size();
  if (facets.empty()) return e;

  std::vector<Triangle> triangles;
  triangles.reserve(facets.size());
  std::vector<std::pair<std::size_t, std::size_t>> edges;
  for (const auto& f : facets) {
    triangles.emplace_back(points[f[0]], points[f[1]], points[f[2]]);
    for (int k = 0; k < 3; ++k) edges.emplace_back(std::minmax(f[k], f[(k + 1) % 3]));
  }
  std::sort(edges.begin(), edges.end());
  edges.erase(std::unique(edges.begin(), edges.end()), edges.end());
  double sum = 0, sum2 = 0;
  for (const auto& [a, b] : edges) {
    const double l = (simplified.positions[a] - simplified.positions[b]).norm();
    sum += l;
    sum2 += l * l;
  }
  const double n = static_cast<double>(edges.size());
  const double mean = sum / n;
  e.sigma_over_mean = n > 1 ? std::sqrt(std::max(0.0, (sum2 - n * mean * mean) / (n - 1))) / mean : 0;

  Tree tree(triangles.cbegin(), triangles.cend());
  tree.build();
  tree.accelerate_distance_queries();  // built here, so the parallel queries below only read
  const auto m = static_cast<std::ptrdiff_t>(original.size());
  double total = 0, worst = 0;
#pragma omp parallel for reduction(+ : total) reduction(max : worst) schedule(static)
  for (std::ptrdiff_t i = 0; i < m; ++i) {
    const double d = std::sqrt(CGAL::to_double(tree.squared_distance(point(original.positions[static_cast<std::size_t>(i)]))));
    total += d;
    worst = std::max(worst, d);
  }
  const double diagonal = bounding_box(original.positions).diagonal();
  e.delta_avg = total / static_cast<double>(m) / diagonal;
  e.delta_max = worst / diagonal;
  return e;
}

}  // namespace scanpipe::bench
