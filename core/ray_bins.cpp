#include "core/ray_bins.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace scanpipe {

namespace {
// Rays spread over more bins than this many per point (plus a floor for small clouds):
// not a camera-frame view, and the bins would cost more than they save.
constexpr std::size_t max_bins_per_point = 16;
// ... or more points than this to an occupied bin on average: a camera sees one surface
// point a pixel, and a cloud seen from elsewhere stacks several on one ray.
constexpr std::size_t max_points_per_bin = 3;
// The window's half-widths grown by this share: the bound is exact in exact arithmetic,
// and the rounding of a point's or the query's ray must not move one out of it.
constexpr double window_margin = 1e-6;

// The bins a window of half-widths (du, dv) around (fx, fy) covers, clipped to the grid
// (in doubles first: a query far off the grid must not overflow an int).
struct Window {
  int x0, x1, y0, y1;
};
Window clipped(double fx, double fy, double du, double dv, int nx, int ny) {
  const auto lo = [](double f, int n) { return static_cast<int>(std::clamp(std::floor(f), 0.0, static_cast<double>(n))); };
  const auto hi = [](double f, int n) { return static_cast<int>(std::clamp(std::floor(f), -1.0, static_cast<double>(n - 1))); };
  return {lo(fx - du, nx), hi(fx + du, nx), lo(fy - dv, ny), hi(fy + dv, ny)};
}
}  // namespace

struct RayBins::Best {
  double d2[2];
  std::uint32_t slot[2] = {0, 0};
  int found = 0;
  void add(double d, std::uint32_t s) {
    if (d >= d2[1]) return;
    if (d < d2[0]) d2[1] = d2[0], slot[1] = slot[0], d2[0] = d, slot[0] = s;
    else d2[1] = d, slot[1] = s;
    ++found;
  }
};

RayBins::RayBins(std::span<const Eigen::Vector3d> points, const Eigen::Isometry3d& camera_from_points, double pitch)
    : points_(points), camera_from_points_(camera_from_points), pitch_(pitch) {
  if (!(pitch > 0) || points.empty()) return;
  std::vector<Eigen::Vector2d> ray(points.size());
  std::vector<double> depth(points.size());
  std::vector<char> seen(points.size(), 0);
  std::size_t binned = 0;
  double u1 = -std::numeric_limits<double>::infinity(), v1 = u1;
  u0_ = v0_ = std::numeric_limits<double>::infinity();
  for (std::size_t i = 0; i < points.size(); ++i) {
    const Eigen::Vector3d c = camera_from_points * points[i];
    if (!(c.z() > 0)) continue;
    ray[i] = c.head<2>() / c.z();
    depth[i] = c.z();
    seen[i] = std::isfinite(ray[i].x()) && std::isfinite(ray[i].y());
    if (!seen[i]) continue;
    ++binned;
    u0_ = std::min(u0_, ray[i].x()), u1 = std::max(u1, ray[i].x());
    v0_ = std::min(v0_, ray[i].y()), v1 = std::max(v1, ray[i].y());
  }
  if (!(u1 >= u0_)) return;  // no point ahead of the camera
  const double nx = std::floor((u1 - u0_) / pitch) + 1, ny = std::floor((v1 - v0_) / pitch) + 1;
  if (nx * ny > static_cast<double>(max_bins_per_point * points.size() + 4096)) return;
  nx_ = static_cast<int>(nx), ny_ = static_cast<int>(ny);
  const auto bin_of = [&](const Eigen::Vector2d& r) {
    const int x = std::min(nx_ - 1, static_cast<int>((r.x() - u0_) / pitch));
    const int y = std::min(ny_ - 1, static_cast<int>((r.y() - v0_) / pitch));
    return static_cast<std::size_t>(y) * static_cast<std::size_t>(nx_) + static_cast<std::size_t>(x);
  };
  start_.assign(static_cast<std::size_t>(nx_) * static_cast<std::size_t>(ny_) + 1, 0);
  for (std::size_t i = 0; i < points.size(); ++i)
    if (seen[i]) ++start_[bin_of(ray[i]) + 1];
  const auto occupied = static_cast<std::size_t>(std::count_if(start_.begin() + 1, start_.end(), [](std::uint32_t n) { return n > 0; }));
  if (binned > max_points_per_bin * occupied) {  // rays that overlap: not seen from this origin
    start_.clear();
    return;
  }
  for (std::size_t b = 1; b < start_.size(); ++b) start_[b] += start_[b - 1];
  std::vector<std::uint32_t> next(start_.begin(), start_.end() - 1);
  index_.resize(start_.back());
  // Each tile's depths as the points are placed, rounded outwards to floats so that they
  // hold the doubles.
  tiles_x_ = (nx_ + tile - 1) / tile;
  tile_depth_.assign(static_cast<std::size_t>(tiles_x_) * static_cast<std::size_t>((ny_ + tile - 1) / tile),
                     {std::numeric_limits<float>::infinity(), -std::numeric_limits<float>::infinity()});
  const auto tile_of = [&](std::size_t b) {
    const std::size_t x = b % static_cast<std::size_t>(nx_), y = b / static_cast<std::size_t>(nx_);
    return y / tile * static_cast<std::size_t>(tiles_x_) + x / tile;
  };
  for (std::size_t i = 0; i < points.size(); ++i) {
    if (!seen[i]) continue;
    const std::size_t b = bin_of(ray[i]);
    index_[next[b]++] = static_cast<std::uint32_t>(i);
    auto& range = tile_depth_[tile_of(b)];
    range[0] = std::min(range[0], std::nextafter(static_cast<float>(depth[i]), -std::numeric_limits<float>::infinity()));
    range[1] = std::max(range[1], std::nextafter(static_cast<float>(depth[i]), std::numeric_limits<float>::infinity()));
  }
}

bool RayBins::depth_within(int x0, int x1, int y0, int y1, double z, double r) const {
  for (int ty = y0 / tile; ty <= y1 / tile; ++ty)
    for (int tx = x0 / tile; tx <= x1 / tile; ++tx) {
      const auto& range = tile_depth_[static_cast<std::size_t>(ty) * static_cast<std::size_t>(tiles_x_) + static_cast<std::size_t>(tx)];
      if (range[0] <= z + r && range[1] >= z - r) return true;
    }
  return false;
}

void RayBins::scan_row(const Eigen::Vector3d& q, int y, int x0, int x1, Best& best) const {
  if (x0 > x1) return;
  const std::size_t row = static_cast<std::size_t>(y) * static_cast<std::size_t>(nx_);
  const std::uint32_t end = start_[row + static_cast<std::size_t>(x1) + 1];
  for (std::uint32_t s = start_[row + static_cast<std::size_t>(x0)]; s < end; ++s) best.add((points_[index_[s]] - q).squaredNorm(), s);
}

int RayBins::two_nearest_within(const Eigen::Vector3d& q, double bound, std::uint32_t* indices, double* squared_distances) const {
  if (empty() || !(bound >= 0)) return -1;
  const Eigen::Vector3d c = camera_from_points_ * q;
  if (!(c.z() > bound * (1 + window_margin))) return -1;  // it could reach points behind the camera's plane
  const double u = c.x() / c.z(), v = c.y() / c.z();
  const double fx = (u - u0_) / pitch_, fy = (v - v0_) / pitch_;
  // The window of a point within r of q, in bins (the header's bound, grown by the margin).
  const auto half_widths = [&](double r, double& du, double& dv) {
    r *= 1 + window_margin;
    const double zr = c.z() - r;
    du = r * std::sqrt(1 + u * u) / zr / pitch_, dv = r * std::sqrt(1 + v * v) / zr / pitch_;
  };
  double du = 0, dv = 0;
  half_widths(bound, du, dv);
  if (!(fx + du >= 0 && fx - du < nx_ && fy + dv >= 0 && fy - dv < ny_)) return 0;  // every bin out of reach
  Best best;
  // Within the bound, inclusive (as knn_within): just above its square.
  best.d2[0] = best.d2[1] = std::nextafter(bound * bound, std::numeric_limits<double>::infinity());
  // Round 1: the 3 x 3 bins around q's ray (none of them when it is off the grid).
  const int cx = static_cast<int>(std::clamp(std::floor(fx), -2.0, nx_ + 1.0));
  const int cy = static_cast<int>(std::clamp(std::floor(fy), -2.0, ny_ + 1.0));
  for (int y = std::max(0, cy - 1); y <= std::min(ny_ - 1, cy + 1); ++y) scan_row(q, y, std::max(0, cx - 1), std::min(nx_ - 1, cx + 1), best);
  // A point within the bound of q lies within it in depth too. When round 1 found none and
  // no tile the bound's window touches holds such a depth (q hidden behind the view's
  // surface, or before it), there is none: most samples outside a pair's overlap end here,
  // spared round 2's widest window.
  if (best.found == 0) {
    const Window reach = clipped(fx, fy, du, dv, nx_, ny_);
    if (!depth_within(reach.x0, reach.x1, reach.y0, reach.y1, c.z(), bound * (1 + window_margin))) return 0;
  }
  // Round 2: every bin a point nearer than the second found so far can lie in, but those.
  half_widths(std::min(bound, std::sqrt(best.d2[1])), du, dv);
  if (2 * du + 1 > max_window || 2 * dv + 1 > max_window) return -1;
  const Window w = clipped(fx, fy, du, dv, nx_, ny_);
  for (int y = w.y0; y <= w.y1; ++y) {
    if (y >= cy - 1 && y <= cy + 1) {
      scan_row(q, y, w.x0, std::min(w.x1, cx - 2), best);
      scan_row(q, y, std::max(w.x0, cx + 2), w.x1, best);
    } else {
      scan_row(q, y, w.x0, w.x1, best);
    }
  }
  const int found = std::min(best.found, 2);
  for (int k = 0; k < found; ++k) indices[k] = index_[best.slot[k]], squared_distances[k] = best.d2[k];
  return found;
}

double ray_pitch(const PointCloud& view) {
  if (!view.organized()) return 0;
  std::vector<double> steps;
  for (std::size_t i = 0; i + 1 < view.size(); ++i) {
    if (view.pixels[i + 1] != view.pixels[i] + Eigen::Vector2i(1, 0)) continue;
    const Eigen::Vector3d& a = view.positions[i];
    const Eigen::Vector3d& b = view.positions[i + 1];
    if (!(a.z() > 0 && b.z() > 0)) continue;
    steps.push_back(std::abs(b.x() / b.z() - a.x() / a.z()));
  }
  if (steps.size() < 16) return 0;
  std::nth_element(steps.begin(), steps.begin() + static_cast<std::ptrdiff_t>(steps.size() / 2), steps.end());
  return steps[steps.size() / 2];
}

std::size_t two_nearest_within(const LazyKdTree& tree, const RayBins& bins, const Eigen::Vector3d& q, double bound, std::uint32_t* indices,
                               double* squared_distances) {
  const int n = bins.two_nearest_within(q, bound, indices, squared_distances);
  return n < 0 ? tree.tree().knn_within(q, 2, bound, indices, squared_distances) : static_cast<std::size_t>(n);
}

bool nearest_within(const LazyKdTree& tree, const RayBins& bins, const Eigen::Vector3d& q, double max_distance, double bound,
                    TrackedNearest& t, std::uint32_t& index) {
  if (!still_nearest(t, q, max_distance)) {
    std::uint32_t found[2] = {0, 0};
    double d2[2];
    record_search(t, q, bound, two_nearest_within(tree, bins, q, bound, found, d2), found, d2);
  }
  return tracked_answer(t, tree.points(), q, max_distance, index);
}

}  // namespace scanpipe
