#include "simplify/denoise.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <optional>
#include <span>

#include <fmt/format.h>

#include "core/error.hpp"
#include "core/kdtree.hpp"
#include "simplify/cube_grid.hpp"

namespace scanpipe {

namespace {
void check_widths(const BilateralOptions& o) {
  if (!(o.sigma_c > 0)) throw Error("", "sigma_c", fmt::format("the spatial sigma must be a positive length, got {}", o.sigma_c));
  if (!(o.sigma_s > 0)) throw Error("", "sigma_s", fmt::format("the range sigma must be a positive length, got {}", o.sigma_s));
  if (o.iterations < 1) throw Error("", "iterations", "must be at least 1");
}

// The bilateral mean offset of one point p with normal n: each neighbour q at squared
// distance d2 and height h = <n, q - p> weighs w_c(d2) w_s(h); p moves along n by the
// weighted mean of h (none when nothing weighs).
struct BilateralMean {
  double wc, ws;
  double sum = 0, norm = 0;
  explicit BilateralMean(const BilateralOptions& o) : wc(-0.5 / (o.sigma_c * o.sigma_c)), ws(-0.5 / (o.sigma_s * o.sigma_s)) {}
  void add(double d2, double h) {
    const double w = std::exp(wc * d2 + ws * h * h);
    sum += w * h;
    norm += w;
  }
  Eigen::Vector3d moved(const Eigen::Vector3d& p, const Eigen::Vector3d& n) const { return norm > 0 ? Eigen::Vector3d(p + n * (sum / norm)) : p; }
};

// Moves each point along its normal by the bilateral mean offset of its neighbours within
// 2 sigma_c in `tree` (over the same points), read in the tree's own order, where a point's
// neighbours are adjacent.
void bilateral_step(std::span<const Eigen::Vector3d> from, std::span<const Eigen::Vector3d> normals, const KdTree& tree, const BilateralOptions& o,
                    std::vector<Eigen::Vector3d>& to) {
  const std::span<const Eigen::Vector3d> reference = tree.ordered_points();
  const long n = static_cast<long>(from.size());
#pragma omp parallel
  {
    std::vector<std::pair<std::uint32_t, double>> hits;
#pragma omp for schedule(dynamic, 1024)
    for (long ii = 0; ii < n; ++ii) {
      const std::size_t i = static_cast<std::size_t>(ii);
      const Eigen::Vector3d& p = from[i];
      const Eigen::Vector3d& nrm = normals[i];
      tree.ordered_radius(p, 2 * o.sigma_c, hits, false);
      BilateralMean mean(o);
      for (const auto& [j, d2] : hits) mean.add(d2, nrm.dot(reference[j] - p));
      to[i] = mean.moved(p, nrm);
    }
  }
}
}  // namespace

namespace {
// An organized scan's points by pixel, and the window (in pixels, each way) that holds
// every point within `radius` of a point at the smallest pixel footprint.
struct PixelIndex {
  std::vector<std::int32_t> at;  // width x height, -1 where no point
  int window = 0;
};
PixelIndex pixel_index(const PointCloud& c, double radius) {
  PixelIndex g;
  const auto w = static_cast<std::size_t>(c.width);
  g.at.assign(w * static_cast<std::size_t>(c.height), -1);
  for (std::size_t i = 0; i < c.size(); ++i)
    g.at[static_cast<std::size_t>(c.pixels[i].y()) * w + static_cast<std::size_t>(c.pixels[i].x())] = static_cast<std::int32_t>(i);
  std::vector<double> footprint;  // distances to the right-hand pixel's point, over a spread of points
  for (std::size_t i = 0; i < c.size(); i += 7) {
    const int u = c.pixels[i].x() + 1;
    if (u >= c.width) continue;
    const std::int32_t j = g.at[static_cast<std::size_t>(c.pixels[i].y()) * w + static_cast<std::size_t>(u)];
    if (j >= 0) footprint.push_back((c.positions[static_cast<std::size_t>(j)] - c.positions[i]).norm());
  }
  if (footprint.empty()) return g;
  const auto fifth = footprint.begin() + static_cast<std::ptrdiff_t>(footprint.size() / 20);
  std::nth_element(footprint.begin(), fifth, footprint.end());
  g.window = *fifth > 0 ? static_cast<int>(std::min(64.0, std::ceil(radius / *fifth))) : 0;
  return g;
}

// One bilateral step over the pixel grid: the neighbours from the window around each
// point's pixel.
void grid_bilateral_step(const PointCloud& c, const PixelIndex& g, const BilateralOptions& o, std::vector<Eigen::Vector3d>& to) {
  const double r2 = 4 * o.sigma_c * o.sigma_c;
  const std::vector<Eigen::Vector3d>& from = c.positions;
  const long n = static_cast<long>(from.size());
#pragma omp parallel for schedule(dynamic, 1024)
  for (long ii = 0; ii < n; ++ii) {
    const std::size_t i = static_cast<std::size_t>(ii);
    const Eigen::Vector3d& p = from[i];
    const Eigen::Vector3d& nrm = c.normals[i];
    BilateralMean mean(o);
    for (int v = std::max(0, c.pixels[i].y() - g.window); v <= std::min(c.height - 1, c.pixels[i].y() + g.window); ++v) {
      const std::int32_t* row = &g.at[static_cast<std::size_t>(v) * static_cast<std::size_t>(c.width)];
      for (int u = std::max(0, c.pixels[i].x() - g.window); u <= std::min(c.width - 1, c.pixels[i].x() + g.window); ++u) {
        if (row[u] < 0) continue;
        const Eigen::Vector3d q = from[static_cast<std::size_t>(row[u])] - p;
        const double d2 = q.squaredNorm();
        if (d2 < r2) mean.add(d2, nrm.dot(q));
      }
    }
    to[i] = mean.moved(p, nrm);
  }
}
}  // namespace

void bilateral_filter(PointCloud& cloud, const BilateralOptions& o, const Progress& progress) {
  check_widths(o);
  if (!cloud.has_normals()) throw Error("", "normals", "bilateral filtering moves points along their normals: estimate them first");
  const bool grid = o.use_grid && cloud.organized();
  const PixelIndex index = grid ? pixel_index(cloud, 2 * o.sigma_c) : PixelIndex{};
  for (int it = 0; it < o.iterations; ++it) {
    if (grid) {
      std::vector<Eigen::Vector3d> after(cloud.size());
      grid_bilateral_step(cloud, index, o, after);
      cloud.positions = std::move(after);
    } else {
      const std::vector<Eigen::Vector3d> before = cloud.positions;
      const KdTree tree(before);
      bilateral_step(before, cloud.normals, tree, o, cloud.positions);
    }
    report(progress, "bilateral", static_cast<double>(it + 1) / o.iterations);
  }
}

ProjectionReference::ProjectionReference(const PointCloud& reference, double radius) {
  if (!(radius > 0) || !std::isfinite(radius)) throw Error("", "radius", fmt::format("the search radius must be a positive length, got {}", radius));
  if (!reference.has_normals()) throw Error("", "normals", "bilateral projection compares the points' normals with the reference's: estimate them first");
  if (reference.empty()) throw Error("", "reference", "no points");
  grid_ = std::make_unique<const detail::RadiusGrid>(reference.positions, radius);
  normals_ = gathered(reference.normals, grid_->cells.points);
}
ProjectionReference::~ProjectionReference() = default;
ProjectionReference::ProjectionReference(ProjectionReference&&) noexcept = default;
ProjectionReference& ProjectionReference::operator=(ProjectionReference&&) noexcept = default;
double ProjectionReference::radius() const { return grid_->r; }

namespace {
// One projection step: each point's neighbours within 2 sigma_c from the 27 cubes around
// its own, read in the grid's order (a cube's points are adjacent in memory).
void grid_project_step(std::span<const Eigen::Vector3d> from, std::span<const Eigen::Vector3d> normals, const detail::RadiusGrid& g,
                       std::span<const Eigen::Vector3d> reference_normals, double min_normal_cos, const BilateralOptions& o,
                       std::vector<Eigen::Vector3d>& to) {
  const detail::GridCells& cells = g.cells;
  const double r2 = 4 * o.sigma_c * o.sigma_c;
  const long n = static_cast<long>(from.size());
#pragma omp parallel
  {
    std::vector<std::uint32_t> near;
#pragma omp for schedule(dynamic, 1024)
    for (long ii = 0; ii < n; ++ii) {
      const std::size_t i = static_cast<std::size_t>(ii);
      const Eigen::Vector3d& p = from[i];
      const Eigen::Vector3d& nrm = normals[i];
      BilateralMean mean(o);
      g.for_each_near(p, near, [&](std::uint32_t j) {
        const Eigen::Vector3d q = cells.position[j] - p;
        const double d2 = q.squaredNorm();
        if (d2 < r2 && nrm.dot(reference_normals[j]) >= min_normal_cos) mean.add(d2, nrm.dot(q));
      });
      to[i] = mean.moved(p, nrm);
    }
  }
}
}  // namespace

void bilateral_project(PointCloud& points, const ProjectionReference& reference, const BilateralOptions& o, double min_normal_cos) {
  check_widths(o);
  if (!points.has_normals()) throw Error("", "normals", "bilateral projection moves points along their normals and compares them: estimate them first");
  // (A relative slack: 2 sigma_c computed as the reference's radius was may differ in its last bit.)
  if (2 * o.sigma_c > reference.radius() * (1 + 1e-12))
    throw Error("", "sigma_c", fmt::format("the reference is indexed for neighbours within {:g}, the projection needs 2 sigma_c = {:g}", reference.radius(), 2 * o.sigma_c));
  for (int it = 0; it < o.iterations; ++it) {
    const std::vector<Eigen::Vector3d> before = points.positions;
    grid_project_step(before, points.normals, *reference.grid_, reference.normals_, min_normal_cos, o, points.positions);
  }
}

std::vector<std::uint32_t> statistical_outlier_removal(const PointCloud& cloud, const OutlierOptions& o) {
  if (o.k < 1) throw Error("", "k", "needs at least 1 neighbour");
  if (!(o.std_ratio > 0)) throw Error("", "std_ratio", "must be positive");
  if (cloud.size() <= o.k)
    throw Error("", "k", fmt::format("{} neighbours asked of a cloud of {} points", o.k, cloud.size()));
  const KdTree tree(cloud.positions);
  const Neighbours nb = knn_batch(tree, cloud.positions, o.k + 1);  // the first is the point itself
  std::vector<double> mean(cloud.size());
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    double s = 0;
    for (std::size_t j = 1; j <= o.k; ++j) s += std::sqrt(static_cast<double>(nb.squared_distances[i * nb.k + j]));
    mean[i] = s / static_cast<double>(o.k);
  }
  double m = 0, m2 = 0;
  for (double v : mean) m += v;
  m /= static_cast<double>(mean.size());
  for (double v : mean) m2 += (v - m) * (v - m);
  const double sd = std::sqrt(m2 / static_cast<double>(mean.size() > 1 ? mean.size() - 1 : 1));
  std::vector<std::uint32_t> kept;
  for (std::size_t i = 0; i < mean.size(); ++i)
    if (mean[i] <= m + o.std_ratio * sd) kept.push_back(static_cast<std::uint32_t>(i));
  return kept;
}

namespace {
// The squared distance as the k-d tree sums it (x, then y, then z), so that a spacing
// found by the grid equals the tree's to the bit.
double tree_distance2(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  double d = 0;
  for (int k = 0; k < 3; ++k) d += (a[k] - b[k]) * (a[k] - b[k]);
  return d;
}

// The distance from point i to its nearest other point, when the 27 cubes around its own
// can certify it (at most the cube's side: nothing nearer lies outside them); else -1.
double grid_nearest(const detail::RadiusGrid& grid, std::span<const Eigen::Vector3d> pts, std::size_t i, std::vector<std::uint32_t>& near) {
  double first = std::numeric_limits<double>::infinity(), second = first;  // the two smallest, the point itself among them
  grid.for_each_near(pts[i], near, [&](std::uint32_t j) {
    const double d2 = tree_distance2(grid.cells.position[j], pts[i]);
    if (d2 < second) second = std::max(first, d2), first = std::min(first, d2);
  });
  return second <= grid.r * grid.r ? std::sqrt(second) : -1;
}
}  // namespace

// Each sample's nearest other point from a grid of cubes rather than a k-d tree over every
// point (the tree's build was most of this function's time, for 2,000 queries). The side
// is the larger of the box's volume a point (cube root) and its largest face a point
// (square root): about a surface's spacing or more, and about one cube a point. A sample
// the grid cannot answer, or every sample of a cloud with no extent, asks a k-d tree.
double median_spacing(const PointCloud& c) {
  const std::size_t n = c.size();
  const BoundingBox box = bounding_box(c.positions);
  Eigen::Vector3d e = (box.max - box.min).cwiseMax(1e-9 * (box.max - box.min).maxCoeff());
  std::sort(e.data(), e.data() + 3);
  const double per_point = 1 / static_cast<double>(std::max<std::size_t>(n, 1));
  const double side = std::max(std::cbrt(e.prod() * per_point), std::sqrt(e[1] * e[2] * per_point));
  std::optional<detail::RadiusGrid> grid;
  if (n >= 2 && side > 0 && std::isfinite(side)) grid.emplace(c.positions, side);
  std::unique_ptr<KdTree> tree;  // only for a sample the grid cannot answer
  std::vector<double> d;
  std::vector<std::uint32_t> near;
  for (std::size_t i = 0; i < n; i += std::max<std::size_t>(1, n / 2000)) {
    if (const double g = grid ? grid_nearest(*grid, c.positions, i, near) : -1; g >= 0) {
      d.push_back(g);
      continue;
    }
    if (!tree) tree = std::make_unique<KdTree>(c.positions);
    std::uint32_t idx[2];
    double d2[2];
    if (tree->knn(c.positions[i], 2, idx, d2) == 2) d.push_back(std::sqrt(d2[1]));
  }
  if (d.empty()) throw Error("", "denoise", "too few points to estimate the point spacing");
  std::nth_element(d.begin(), d.begin() + static_cast<long>(d.size() / 2), d.end());
  return d[d.size() / 2];
}

BilateralOptions default_bilateral(const PointCloud& c) {
  const double h = median_spacing(c);
  return {2 * h, h, 1};
}

}  // namespace scanpipe
