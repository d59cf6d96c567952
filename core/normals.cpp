#include "core/normals.hpp"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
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

std::vector<Eigen::Vector3d> grid_normals(const PointCloud& c, double max_edge_factor, const Eigen::Vector3d& vp) {
  if (!c.organized()) throw Error("", "grid normals", "the cloud is not organized (no pixel grid)");
  const int W = c.width, H = c.height;
  std::vector<std::int32_t> at(static_cast<std::size_t>(W) * static_cast<std::size_t>(H), -1);
  for (std::size_t i = 0; i < c.size(); ++i) {
    const auto& px = c.pixels[i];
    if (px.x() < 0 || px.y() < 0 || px.x() >= W || px.y() >= H)
      throw Error("", "pixels", "a source pixel lies outside the image");
    at[static_cast<std::size_t>(px.y()) * static_cast<std::size_t>(W) + static_cast<std::size_t>(px.x())] =
        static_cast<std::int32_t>(i);
  }
  auto id = [&](int u, int v) { return at[static_cast<std::size_t>(v) * static_cast<std::size_t>(W) + static_cast<std::size_t>(u)]; };
  // The median horizontal grid edge sets the scale of a depth jump.
  std::vector<double> edges;
  for (int v = 0; v < H; v += std::max(1, H / 64))
    for (int u = 0; u + 1 < W; ++u)
      if (id(u, v) >= 0 && id(u + 1, v) >= 0) edges.push_back((c.positions[id(u, v)] - c.positions[id(u + 1, v)]).norm());
  double max_edge = std::numeric_limits<double>::infinity();
  if (!edges.empty()) {
    std::nth_element(edges.begin(), edges.begin() + static_cast<long>(edges.size() / 2), edges.end());
    max_edge = max_edge_factor * edges[edges.size() / 2];
  }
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
  for (int v = 0; v + 1 < H; ++v)
    for (int u = 0; u + 1 < W; ++u) {
      add_triangle(id(u, v), id(u, v + 1), id(u + 1, v));
      add_triangle(id(u + 1, v), id(u, v + 1), id(u + 1, v + 1));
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

void estimate_normals(PointCloud& cloud, const NormalOptions& opt, const Progress& progress) {
  if (cloud.empty()) throw Error("", "cloud", "is empty: no normals to estimate");
  if (cloud.size() < 3)
    throw Error("", "", fmt::format("the cloud has {} points; a normal needs a plane through 3 at least", cloud.size()));
  check_coordinates(cloud.positions);
  if (opt.k < 3) throw Error("", "k", fmt::format("{} is too few neighbours to fit a plane (need at least 3)", opt.k));
  if (!(opt.max_edge_factor > 0)) throw Error("", "max_edge_factor", "must be positive");
  if (opt.use_grid && cloud.organized()) {
    const Eigen::Vector3d vp = opt.viewpoint.value_or(Eigen::Vector3d::Zero());
    auto n = grid_normals(cloud, opt.max_edge_factor, vp);
    // Isolated pixels have no grid triangle: fall back to PCA for those only.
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
    return;
  }
  KdTree tree(cloud.positions);
  cloud.normals = pca_normals(tree, std::min(opt.k, cloud.size()), progress);
  if (opt.viewpoint) {
    orient_toward(cloud.normals, cloud.positions, *opt.viewpoint);
  } else if (opt.orient) {
    const auto graph = knn_batch(tree, cloud.positions, std::min(opt.orientation_k + 1, cloud.size()));
    orient_by_propagation(cloud.normals, cloud.positions, graph);
  }
}

}  // namespace scanpipe
