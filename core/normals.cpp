#include "core/normals.hpp"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <queue>
#include <tuple>

#include "core/error.hpp"

#include <fmt/format.h>
#ifdef _OPENMP
#include <omp.h>
#endif

namespace scanpipe {

namespace {
Eigen::Vector3d plane_normal(std::span<const Eigen::Vector3d> pts, const std::uint32_t* idx, std::size_t n) {
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (std::size_t j = 0; j < n; ++j) mean += pts[idx[j]];
  mean /= static_cast<double>(n);
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  for (std::size_t j = 0; j < n; ++j) {
    const Eigen::Vector3d d = pts[idx[j]] - mean;
    cov.noalias() += d * d.transpose();
  }
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es;
  es.computeDirect(cov);
  return es.eigenvectors().col(0).normalized();  // eigenvalues ascend: least variance first
}
}  // namespace

std::vector<Eigen::Vector3d> pca_normals(const KdTree& tree, std::size_t k, const Progress& progress) {
  const auto pts = tree.points();
  const auto order = tree.spatial_order();  // coherent queries: neighbours stay in cache
  const long n = static_cast<long>(pts.size());
  std::vector<Eigen::Vector3d> normals(pts.size(), Eigen::Vector3d::UnitZ());
  if (k < 3) throw Error("", "k", "needs at least 3 neighbours to fit a plane");
  const long block = 1 << 14;
#pragma omp parallel
  {
    std::vector<std::uint32_t> idx(k);
    std::vector<double> d(k);
#pragma omp for schedule(dynamic, 1)
    for (long b = 0; b < n; b += block) {
      for (long j = b; j < std::min(n, b + block); ++j) {
        const std::size_t i = order[static_cast<std::size_t>(j)];
        const std::size_t found = tree.knn(pts[i], k, idx.data(), d.data());
        if (found >= 3) normals[i] = plane_normal(pts, idx.data(), found);
      }
#ifdef _OPENMP
      if (omp_get_thread_num() == 0)
#endif
        report(progress, "normals", static_cast<double>(b) / static_cast<double>(n));
    }
  }
  report(progress, "normals", 1.0);
  return normals;
}

void orient_toward(std::span<Eigen::Vector3d> normals, std::span<const Eigen::Vector3d> points,
                   const Eigen::Vector3d& vp) {
  for (std::size_t i = 0; i < normals.size(); ++i)
    if (normals[i].dot(vp - points[i]) < 0) normals[i] = -normals[i];
}

void orient_by_propagation(std::span<Eigen::Vector3d> normals, std::span<const Eigen::Vector3d> points,
                           const Neighbours& graph) {
  const std::size_t n = normals.size();
  // Symmetric adjacency (CSR): a kNN relation is not symmetric, the MST needs it to be.
  std::vector<std::uint32_t> degree(n + 1, 0);
  for (std::size_t i = 0; i < n; ++i)
    for (auto j : graph.of(i))
      if (j != i) {
        ++degree[i + 1];
        ++degree[j + 1];
      }
  for (std::size_t i = 0; i < n; ++i) degree[i + 1] += degree[i];
  std::vector<std::uint32_t> adj(degree[n]);
  std::vector<std::uint32_t> fill(degree.begin(), degree.end() - 1);
  for (std::size_t i = 0; i < n; ++i)
    for (auto j : graph.of(i))
      if (j != i) {
        adj[fill[i]++] = j;
        adj[fill[j]++] = static_cast<std::uint32_t>(i);
      }

  // Seeds in order of decreasing z, so each connected part starts at its top point.
  std::vector<std::uint32_t> order(n);
  for (std::size_t i = 0; i < n; ++i) order[i] = static_cast<std::uint32_t>(i);
  std::sort(order.begin(), order.end(), [&](auto a, auto b) {
    return points[a].z() > points[b].z() || (points[a].z() == points[b].z() && a < b);
  });
  std::vector<char> done(n, 0);
  using Item = std::tuple<double, std::uint32_t, std::uint32_t>;  // weight, node, parent
  std::priority_queue<Item, std::vector<Item>, std::greater<Item>> heap;
  for (auto seed : order) {
    if (done[seed]) continue;
    if (normals[seed].z() < 0) normals[seed] = -normals[seed];
    heap.emplace(0.0, seed, seed);
    while (!heap.empty()) {
      auto [w, u, parent] = heap.top();
      heap.pop();
      if (done[u]) continue;
      done[u] = 1;
      if (u != parent && normals[u].dot(normals[parent]) < 0) normals[u] = -normals[u];
      for (std::uint32_t e = degree[u]; e < degree[u + 1]; ++e) {
        const std::uint32_t v = adj[e];
        if (!done[v]) heap.emplace(1.0 - std::abs(normals[u].dot(normals[v])), v, u);
      }
    }
  }
}

namespace {
double median(std::vector<double> v) {
  if (v.empty()) return 0;
  std::nth_element(v.begin(), v.begin() + static_cast<long>(v.size() / 2), v.end());
  return v[v.size() / 2];
}

// Point index by pixel (-1: no point) and the median horizontal grid edge, which sets the
// scale of a depth jump.
struct PixelGrid {
  int width = 0, height = 0;
  std::vector<std::int32_t> at;
  double median_edge = std::numeric_limits<double>::infinity();
  std::int32_t id(int u, int v) const {
    if (u < 0 || v < 0 || u >= width || v >= height) return -1;
    return at[static_cast<std::size_t>(v) * static_cast<std::size_t>(width) + static_cast<std::size_t>(u)];
  }
};

PixelGrid pixel_grid(const PointCloud& c) {
  if (!c.organized()) throw Error("", "grid normals", "the cloud is not organized (no pixel grid)");
  PixelGrid g{c.width, c.height, std::vector<std::int32_t>(static_cast<std::size_t>(c.width) * static_cast<std::size_t>(c.height), -1)};
  for (std::size_t i = 0; i < c.size(); ++i) {
    const auto& px = c.pixels[i];
    if (px.x() < 0 || px.y() < 0 || px.x() >= g.width || px.y() >= g.height)
      throw Error("", "pixels", "a source pixel lies outside the image");
    g.at[static_cast<std::size_t>(px.y()) * static_cast<std::size_t>(g.width) + static_cast<std::size_t>(px.x())] =
        static_cast<std::int32_t>(i);
  }
  std::vector<double> edges;
  for (int v = 0; v < g.height; v += std::max(1, g.height / 64))
    for (int u = 0; u + 1 < g.width; ++u)
      if (g.id(u, v) >= 0 && g.id(u + 1, v) >= 0) edges.push_back((c.positions[g.id(u, v)] - c.positions[g.id(u + 1, v)]).norm());
  if (!edges.empty()) g.median_edge = median(std::move(edges));
  return g;
}

struct WindowFit {
  Eigen::Vector3d normal = Eigen::Vector3d::Zero();  // zero: under 3 usable pixels
  Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
  double rms = 0;       // distance to the plane (root of the least eigenvalue)
  double angle_sd = 0;  // the normal's expected error (radians): slope variance of a plane fit
};

// The (2r+1)^2 window's pixel offsets, each with its Gaussian weight in pixels and the
// squared distance beyond which its pixel lies across a depth jump (`max_edge` per step).
struct Window {
  struct Offset {
    int du, dv;
    double weight, max_squared;
  };
  std::vector<Offset> offsets;
};

Window window(int r, double max_edge) {
  Window w;
  const double spatial = 2 * std::pow(std::max(1.0, r / 1.5), 2);
  for (int dv = -r; dv <= r; ++dv)
    for (int du = -r; du <= r; ++du) {
      const double reach = max_edge * std::max(std::abs(du), std::abs(dv));
      w.offsets.push_back({du, dv, std::exp(-(du * du + dv * dv) / spatial), reach * reach});
    }
  return w;
}

// One weighted plane fit over the window of point i. Given a previous fit, each pixel's
// weight is also Tukey's biweight of its distance to that plane, zero from `cutoff` on, so
// that pixels across a crease drop out.
WindowFit fit_window(const PointCloud& c, const PixelGrid& g, std::size_t i, const Window& w, const WindowFit* previous, double cutoff) {
  const int u0 = c.pixels[i].x(), v0 = c.pixels[i].y();
  const Eigen::Vector3d& p = c.positions[i];
  const double inv = previous ? 1 / (cutoff * cutoff) : 0;
  double sw = 0, sww = 0;
  int count = 0;
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  Eigen::Matrix3d scatter = Eigen::Matrix3d::Zero();
  for (const auto& o : w.offsets) {
    const std::int32_t j = g.id(u0 + o.du, v0 + o.dv);
    if (j < 0) continue;
    const Eigen::Vector3d d = c.positions[j] - p;
    if (d.squaredNorm() > o.max_squared) continue;
    double weight = o.weight;
    if (previous) {
      const double e = previous->normal.dot(c.positions[j] - previous->centroid);
      const double x = 1 - inv * e * e;  // Tukey's biweight: zero from the cutoff on
      if (x <= 0) continue;
      weight *= x * x;
    }
    sw += weight;
    sww += weight * weight;
    ++count;
    mean += weight * d;
    scatter.noalias() += weight * d * d.transpose();
  }
  WindowFit fit;
  if (count < 3 || !(sw > 0)) return fit;
  mean /= sw;
  const Eigen::Matrix3d cov = scatter / sw - mean * mean.transpose();
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es;
  es.computeDirect(cov);
  const auto& l = es.eigenvalues();
  fit.normal = es.eigenvectors().col(0).normalized();
  fit.centroid = p + mean;
  fit.rms = std::sqrt(std::max(0.0, l(0)));
  fit.angle_sd = l(1) > 0 ? std::sqrt(std::max(0.0, l(0)) / ((sw * sw / sww) * l(1))) : 0;
  return fit;
}

// A few thousand points spread over the cloud stand for it in the window's choice.
std::vector<std::size_t> spread_sample(std::size_t n) {
  const std::size_t step = std::max<std::size_t>(1, n / 20000);
  std::vector<std::size_t> s;
  for (std::size_t i = 0; i < n; i += step) s.push_back(i);
  return s;
}

double median_angle_sd(const PointCloud& c, const PixelGrid& g, int r, double max_edge) {
  std::vector<double> sd;
  const Window w = window(r, max_edge);
  for (std::size_t i : spread_sample(c.size())) {
    const WindowFit f = fit_window(c, g, i, w, nullptr, 0);
    if (f.normal.squaredNorm() > 0) sd.push_back(f.angle_sd);
  }
  return median(std::move(sd));
}

void check_grid_options(const NormalOptions& o) {
  if (o.grid_radius < -1) throw Error("", "grid_radius", fmt::format("{} is not -1 (chosen from the data), 0 or a radius", o.grid_radius));
  if (o.grid_max_radius < 1) throw Error("", "grid_max_radius", fmt::format("{} must be at least 1", o.grid_max_radius));
  if (!(o.grid_normal_error_deg > 0)) throw Error("", "grid_normal_error_deg", "must be positive");
  if (o.crease_iterations < 0) throw Error("", "crease_iterations", "must not be negative");
  if (!(o.crease_scale > 0)) throw Error("", "crease_scale", "must be positive");
}

std::vector<Eigen::Vector3d> triangle_normals(const PointCloud& c, const PixelGrid& g, double max_edge_factor, const Eigen::Vector3d& vp) {
  const double max_edge = max_edge_factor * g.median_edge;
  std::vector<Eigen::Vector3d> n(c.size(), Eigen::Vector3d::Zero());
  auto add_triangle = [&](std::int32_t a, std::int32_t b, std::int32_t d) {
    if (a < 0 || b < 0 || d < 0) return;
    const auto &pa = c.positions[a], &pb = c.positions[b], &pd = c.positions[d];
    if ((pa - pb).norm() > max_edge || (pb - pd).norm() > max_edge || (pd - pa).norm() > max_edge) return;
    const Eigen::Vector3d w = (pb - pa).cross(pd - pa);  // |w| = twice the area: area weighting
    n[a] += w;
    n[b] += w;
    n[d] += w;
  };
  for (int v = 0; v + 1 < g.height; ++v)
    for (int u = 0; u + 1 < g.width; ++u) {
      add_triangle(g.id(u, v), g.id(u, v + 1), g.id(u + 1, v));
      add_triangle(g.id(u + 1, v), g.id(u, v + 1), g.id(u + 1, v + 1));
    }
  for (std::size_t i = 0; i < n.size(); ++i) {
    const double len = n[i].norm();
    if (len > 0) {
      n[i] /= len;
      if (n[i].dot(vp - c.positions[i]) < 0) n[i] = -n[i];
    }
  }
  return n;
}

int chosen_radius(const PointCloud& c, const PixelGrid& g, const NormalOptions& o) {
  if (o.grid_radius >= 0) return o.grid_radius;
  const double target = o.grid_normal_error_deg * std::numbers::pi / 180;
  const double max_edge = o.max_edge_factor * g.median_edge;
  // A 3 x 3 window is about as precise as the triangles: if it is within the target the
  // triangles (the paper's choice) are kept.
  for (int r = 1; r <= o.grid_max_radius; ++r)
    if (median_angle_sd(c, g, r, max_edge) <= target) return r == 1 ? 0 : r;
  return o.grid_max_radius;
}

std::vector<WindowFit> window_fits(const PointCloud& c, const PixelGrid& g, int r, const NormalOptions& o) {
  const Window w = window(r, o.max_edge_factor * g.median_edge);
  const long n = static_cast<long>(c.size());
  std::vector<WindowFit> fits(c.size());
#pragma omp parallel for schedule(dynamic, 4096)
  for (long i = 0; i < n; ++i) fits[i] = fit_window(c, g, static_cast<std::size_t>(i), w, nullptr, 0);
  std::vector<double> rms;
  for (std::size_t i : spread_sample(c.size()))
    if (fits[i].normal.squaredNorm() > 0) rms.push_back(fits[i].rms);
  // Most windows lie on one smooth face: their median rms is the noise along the normal.
  const double cutoff = o.crease_scale * median(std::move(rms));
  for (int it = 0; it < o.crease_iterations && cutoff > 0; ++it) {
    std::vector<WindowFit> next(c.size());
#pragma omp parallel for schedule(dynamic, 4096)
    for (long i = 0; i < n; ++i)
      next[i] = fits[i].normal.squaredNorm() > 0 ? fit_window(c, g, static_cast<std::size_t>(i), w, &fits[i], cutoff) : fits[i];
    fits = std::move(next);
  }
  return fits;
}

std::vector<Eigen::Vector3d> oriented_normals(const PointCloud& c, const std::vector<WindowFit>& fits, const Eigen::Vector3d& vp) {
  std::vector<Eigen::Vector3d> normals(c.size());
  for (std::size_t i = 0; i < c.size(); ++i) {
    normals[i] = fits[i].normal;
    if (normals[i].dot(vp - c.positions[i]) < 0) normals[i] = -normals[i];
  }
  return normals;
}

// Whether the cloud's normals within the 3 x 3 pixels around point i all lie within the
// cosine `min_cos` of its own: no crease there.
bool smooth_around(const PointCloud& c, const PixelGrid& g, std::size_t i, double min_cos) {
  const int u0 = c.pixels[i].x(), v0 = c.pixels[i].y();
  for (int dv = -1; dv <= 1; ++dv)
    for (int du = -1; du <= 1; ++du) {
      const std::int32_t j = g.id(u0 + du, v0 + dv);
      if (j >= 0 && c.normals[i].dot(c.normals[static_cast<std::size_t>(j)]) < min_cos) return false;
    }
  return true;
}
}  // namespace

std::vector<Eigen::Vector3d> grid_normals(const PointCloud& c, double max_edge_factor, const Eigen::Vector3d& vp) {
  return triangle_normals(c, pixel_grid(c), max_edge_factor, vp);
}

int grid_window_radius(const PointCloud& c, const NormalOptions& o) {
  check_grid_options(o);
  return chosen_radius(c, pixel_grid(c), o);
}

std::vector<Eigen::Vector3d> window_normals(const PointCloud& c, int r, const NormalOptions& o, const Eigen::Vector3d& vp) {
  check_grid_options(o);
  if (r < 1) throw Error("", "grid_radius", fmt::format("a window needs a radius of at least 1, not {}", r));
  const PixelGrid g = pixel_grid(c);
  return oriented_normals(c, window_fits(c, g, r, o), vp);
}

namespace {
// The crease tests' input checked (normals to compare, an angle they can exceed), and the
// cosine two normals on one side of a crease keep at least.
double crease_min_cos(const PointCloud& c, double max_turn_deg) {
  if (!c.has_normals()) throw Error("", "normals", "a crease is told by the cloud's normals: it has none");
  if (!(max_turn_deg > 0 && max_turn_deg < 90))
    throw Error("", "max_turn_deg", fmt::format("{} is not an angle between 0 and 90 degrees", max_turn_deg));
  return std::cos(max_turn_deg * std::numbers::pi / 180);
}
}  // namespace

std::vector<char> crease_points(const PointCloud& c, double max_turn_deg) {
  const double min_cos = crease_min_cos(c, max_turn_deg);
  const PixelGrid g = pixel_grid(c);
  std::vector<char> crease(c.size());
  const long n = static_cast<long>(c.size());
#pragma omp parallel for schedule(dynamic, 4096)
  for (long i = 0; i < n; ++i) crease[i] = !smooth_around(c, g, static_cast<std::size_t>(i), min_cos);
  return crease;
}

std::vector<Eigen::Vector3d> positions_on_window_planes(const PointCloud& c, double max_turn_deg, const NormalOptions& o) {
  check_grid_options(o);
  const double min_cos = crease_min_cos(c, max_turn_deg);
  const PixelGrid g = pixel_grid(c);
  // Refitted planes need every window's first fit (the refits' cutoff is their median
  // rms); plain ones only the fits of the points that move, which spares the crease's.
  std::vector<WindowFit> fits;
  if (o.crease_iterations > 0) fits = window_fits(c, g, 1, o);
  const Window w = window(1, o.max_edge_factor * g.median_edge);
  std::vector<Eigen::Vector3d> moved = c.positions;
  const long n = static_cast<long>(c.size());
#pragma omp parallel for schedule(dynamic, 4096)
  for (long i = 0; i < n; ++i) {
    const auto k = static_cast<std::size_t>(i);
    if (!smooth_around(c, g, k, min_cos)) continue;
    const WindowFit f = fits.empty() ? fit_window(c, g, k, w, nullptr, 0) : fits[k];
    if (f.normal.squaredNorm() > 0) moved[k] += f.normal * f.normal.dot(f.centroid - c.positions[k]);
  }
  return moved;
}

int estimate_normals(PointCloud& cloud, const NormalOptions& opt, const Progress& progress) {
  if (cloud.empty()) throw Error("", "cloud", "is empty: no normals to estimate");
  if (cloud.size() < 3)
    throw Error("", "", fmt::format("the cloud has {} points; a normal needs a plane through 3 at least", cloud.size()));
  check_coordinates(cloud.positions);
  if (opt.k < 3) throw Error("", "k", fmt::format("{} is too few neighbours to fit a plane (need at least 3)", opt.k));
  if (!(opt.max_edge_factor > 0)) throw Error("", "max_edge_factor", "must be positive");
  if (opt.use_grid && cloud.organized()) {
    const Eigen::Vector3d vp = opt.viewpoint.value_or(Eigen::Vector3d::Zero());
    check_grid_options(opt);
    const PixelGrid g = pixel_grid(cloud);
    const int radius = chosen_radius(cloud, g, opt);
    auto n = radius == 0 ? triangle_normals(cloud, g, opt.max_edge_factor, vp) : oriented_normals(cloud, window_fits(cloud, g, radius, opt), vp);
    // Isolated pixels have no grid triangle (or window plane): PCA for those only.
    std::vector<std::uint32_t> missing;
    for (std::size_t i = 0; i < n.size(); ++i)
      if (n[i].squaredNorm() == 0) missing.push_back(static_cast<std::uint32_t>(i));
    if (!missing.empty()) {
      KdTree tree(cloud.positions);
      std::vector<std::uint32_t> idx(opt.k);
      std::vector<double> d(opt.k);
      for (auto i : missing) {
        const std::size_t found = tree.knn(cloud.positions[i], opt.k, idx.data(), d.data());
        n[i] = found >= 3 ? plane_normal(cloud.positions, idx.data(), found) : Eigen::Vector3d::UnitZ();
        if (n[i].dot(vp - cloud.positions[i]) < 0) n[i] = -n[i];
      }
    }
    cloud.normals = std::move(n);
    report(progress, "normals", 1.0);
    return radius;
  }
  KdTree tree(cloud.positions);
  cloud.normals = pca_normals(tree, std::min(opt.k, cloud.size()), progress);
  if (opt.viewpoint) {
    orient_toward(cloud.normals, cloud.positions, *opt.viewpoint);
  } else if (opt.orient) {
    const auto graph = knn_batch(tree, cloud.positions, std::min(opt.orientation_k + 1, cloud.size()));
    orient_by_propagation(cloud.normals, cloud.positions, graph);
  }
  return 0;
}

}  // namespace scanpipe
