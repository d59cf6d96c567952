#include "simplify/baselines.hpp"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>

#include <fmt/format.h>

#include "core/error.hpp"
#include "core/random.hpp"

namespace scanpipe {
namespace {

void check_cell_count(const BoundingBox& box, double side, const char* what) { check_grid_cells(box, side, what); }

// The member of `idx` nearest the centroid of `idx`.
std::uint32_t nearest_to_centroid(std::span<const Eigen::Vector3d> pts, std::span<const std::uint32_t> idx) {
  Eigen::Vector3d c = Eigen::Vector3d::Zero();
  for (auto i : idx) c += pts[i];
  c /= static_cast<double>(idx.size());
  std::uint32_t best = idx[0];
  double bd = std::numeric_limits<double>::infinity();
  for (auto i : idx) {
    const double d = (pts[i] - c).squaredNorm();
    if (d < bd || (d == bd && i < best)) {
      bd = d;
      best = i;
    }
  }
  return best;
}

void require_points(const PointCloud& c) {
  if (c.empty()) throw Error("", "input", "the cloud is empty");
  check_coordinates(c.positions);
}
}  // namespace

std::vector<std::uint32_t> voxel_grid(const PointCloud& cloud, double voxel) {
  require_points(cloud);
  const BoundingBox box = bounding_box(cloud.positions);
  check_cell_count(box, voxel, "voxel");
  const auto& pts = cloud.positions;
  std::vector<std::pair<std::uint64_t, std::uint32_t>> keys(pts.size());
  const long n = static_cast<long>(pts.size());
#pragma omp parallel for schedule(static)
  for (long i = 0; i < n; ++i)
    keys[static_cast<std::size_t>(i)] = {cell_key(pts[static_cast<std::size_t>(i)], box.min, voxel), static_cast<std::uint32_t>(i)};
  std::sort(keys.begin(), keys.end());
  std::vector<std::uint32_t> out, members;
  for (std::size_t b = 0; b < keys.size();) {
    std::size_t e = b;
    members.clear();
    while (e < keys.size() && keys[e].first == keys[b].first) members.push_back(keys[e++].second);
    out.push_back(nearest_to_centroid(pts, members));
    b = e;
  }
  std::sort(out.begin(), out.end());
  return out;
}

std::vector<std::uint32_t> random_subset(const PointCloud& cloud, std::size_t count, std::uint64_t seed) {
  if (count > cloud.size()) throw Error("", "count", fmt::format("{} points asked of a cloud of {}", count, cloud.size()));
  std::vector<std::uint32_t> idx(cloud.size());
  std::iota(idx.begin(), idx.end(), 0u);
  Random rng(seed);
  for (std::size_t i = 0; i < count; ++i) {  // partial Fisher-Yates
    const std::size_t j = i + static_cast<std::size_t>(rng.uniform() * static_cast<double>(idx.size() - i));
    std::swap(idx[i], idx[std::min(j, idx.size() - 1)]);
  }
  idx.resize(count);
  std::sort(idx.begin(), idx.end());
  return idx;
}

std::vector<std::uint32_t> grid3d_lee(const PointCloud& cloud, const Grid3dOptions& o) {
  require_points(cloud);
  if (!cloud.has_normals()) throw Error("", "normals", "the 3D grid method needs normals");
  if (!(o.normal_std > 0)) throw Error("", "normal_std", "must be positive");
  const BoundingBox box = bounding_box(cloud.positions);
  check_cell_count(box, o.cell_size, "cell_size");
  const auto& pts = cloud.positions;
  const auto& nrm = cloud.normals;
  std::vector<std::pair<std::uint64_t, std::uint32_t>> keys(pts.size());
  for (std::size_t i = 0; i < pts.size(); ++i) keys[i] = {cell_key(pts[i], box.min, o.cell_size), static_cast<std::uint32_t>(i)};
  std::sort(keys.begin(), keys.end());
  std::vector<std::vector<std::uint32_t>> cells;
  std::vector<Eigen::Vector3d> corner;
  for (std::size_t b = 0; b < keys.size();) {
    std::size_t e = b;
    cells.emplace_back();
    while (e < keys.size() && keys[e].first == keys[b].first) cells.back().push_back(keys[e++].second);
    corner.push_back(box.min + o.cell_size * ((pts[keys[b].second] - box.min) / o.cell_size).array().floor().matrix());
    b = e;
  }
  std::vector<std::vector<std::uint32_t>> kept(cells.size());
  const long nc = static_cast<long>(cells.size());
#pragma omp parallel for schedule(dynamic, 16)
  for (long ci = 0; ci < nc; ++ci) {
    struct Node {
      std::vector<std::uint32_t> idx;
      Eigen::Vector3d lo;
      double side;
      int depth;
    };
    std::vector<Node> stack{{cells[static_cast<std::size_t>(ci)], corner[static_cast<std::size_t>(ci)], o.cell_size, 0}};
    while (!stack.empty()) {
      Node nd = std::move(stack.back());
      stack.pop_back();
      Eigen::Vector3d mean = Eigen::Vector3d::Zero();
      for (auto i : nd.idx) mean += nrm[i];
      mean /= static_cast<double>(nd.idx.size());
      double var = 0;
      for (auto i : nd.idx) var += (nrm[i] - mean).squaredNorm();
      const double sd = std::sqrt(var / static_cast<double>(nd.idx.size()));
      if (nd.idx.size() <= 1 || sd <= o.normal_std || nd.depth >= o.max_depth) {
        kept[static_cast<std::size_t>(ci)].push_back(nearest_to_centroid(pts, nd.idx));
        continue;
      }
      const double h = nd.side / 2;
      std::vector<std::uint32_t> oct[8];
      for (auto i : nd.idx) {
        const Eigen::Vector3d r = pts[i] - nd.lo;
        const int k = (r.x() >= h) | ((r.y() >= h) << 1) | ((r.z() >= h) << 2);
        oct[k].push_back(i);
      }
      for (int k = 0; k < 8; ++k)
        if (!oct[k].empty())
          stack.push_back({std::move(oct[k]), nd.lo + h * Eigen::Vector3d(k & 1, (k >> 1) & 1, (k >> 2) & 1), h, nd.depth + 1});
    }
  }
  std::vector<std::uint32_t> out;
  for (const auto& k : kept) out.insert(out.end(), k.begin(), k.end());
  std::sort(out.begin(), out.end());
  return out;
}

std::vector<std::uint32_t> hierarchy_pauly(const PointCloud& cloud, const HierarchyOptions& o) {
  require_points(cloud);
  if (o.max_size < 1) throw Error("", "max_size", "must be at least 1");
  if (!(o.max_variation > 0)) throw Error("", "max_variation", "must be positive");
  const auto& pts = cloud.positions;
  std::vector<std::uint32_t> all(pts.size());
  std::iota(all.begin(), all.end(), 0u);
  std::vector<std::uint32_t> out;
  struct Range {
    std::size_t b, e;
  };
  std::vector<Range> stack{{0, all.size()}};
  while (!stack.empty()) {
    const Range r = stack.back();
    stack.pop_back();
    const std::span<std::uint32_t> idx(all.data() + r.b, r.e - r.b);
    Eigen::Vector3d mean = Eigen::Vector3d::Zero();
    for (auto i : idx) mean += pts[i];
    mean /= static_cast<double>(idx.size());
    Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
    for (auto i : idx) cov.noalias() += (pts[i] - mean) * (pts[i] - mean).transpose();
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es;
    es.computeDirect(cov);
    const Eigen::Vector3d l = es.eigenvalues();
    const double variation = l.sum() > 0 ? l[0] / l.sum() : 0;
    if (idx.size() <= 1 || (idx.size() <= o.max_size && variation <= o.max_variation)) {
      out.push_back(nearest_to_centroid(pts, idx));
      continue;
    }
    const Eigen::Vector3d axis = es.eigenvectors().col(2);
    auto mid = std::partition(idx.begin(), idx.end(), [&](std::uint32_t i) { return (pts[i] - mean).dot(axis) < 0; });
    std::size_t split = static_cast<std::size_t>(mid - idx.begin());
    if (split == 0 || split == idx.size()) split = idx.size() / 2;  // coincident points
    stack.push_back({r.b, r.b + split});
    stack.push_back({r.b + split, r.e});
  }
  std::sort(out.begin(), out.end());
  return out;
}

double search_parameter_for_count(const std::function<std::size_t(double)>& count, std::size_t target,
                                  double tol, double x, double slope_guess, int* evaluations, double x_min, double x_max) {
  if (target == 0) throw Error("", "target", "must be at least 1 point");
  if (!(tol > 0 && tol < 1)) throw Error("", "tolerance", "must lie in (0, 1)");
  // A secant step in log-log space, kept inside the bracket found so far (bisection in
  // log space when the step would leave it).
  double lo = 0, hi = 0;  // x known to give too many (lo) and too few (hi) points
  double best_x = x, best_err = std::numeric_limits<double>::infinity();
  std::size_t best_count = 0;
  double prev_x = 0, prev_c = 0;
  int evals = 0;
  for (; evals < 40; ++evals) {
    const double c = static_cast<double>(count(x));
    const double err = std::abs(c - static_cast<double>(target)) / static_cast<double>(target);
    if (err < best_err) {
      best_err = err;
      best_x = x;
      best_count = static_cast<std::size_t>(c);
    }
    if (err <= tol) break;
    if (c > static_cast<double>(target)) lo = std::max(lo, x);
    else hi = hi == 0 ? x : std::min(hi, x);
    double slope = slope_guess;
    if (prev_x > 0 && prev_c > 0 && c > 0 && x != prev_x) {
      const double s = std::log(c / prev_c) / std::log(x / prev_x);
      if (s < -0.2 && s > -10) slope = s;
    }
    double next = x * std::pow(static_cast<double>(target) / std::max(c, 1.0), 1.0 / slope);
    next = std::clamp(next, x / 4, x * 4);  // damped: a wild step can cost a slow run
    if (x_min > 0) next = std::max(next, x_min);
    if (x_max > 0) next = std::min(next, x_max);
    if (next == x) break;  // pinned at a bound
    if (lo > 0 && hi > 0) {
      if (hi / lo < 1 + 1e-9) break;  // the count jumps over the target here
      if (!(next > lo && next < hi)) next = std::sqrt(lo * hi);
    } else if (hi == 0 && !(next > lo)) {
      next = lo * 2;
    } else if (lo == 0 && hi > 0 && !(next < hi)) {
      next = hi / 2;
    }
    prev_x = x;
    prev_c = c;
    x = next;
  }
  if (evaluations) *evaluations = evals + 1;
  if (best_err > tol)
    throw Error("", "target", fmt::format("no parameter gives {} points within {:.1f}% (closest: {} points)", target,
                                          100 * tol, best_count));
  return best_x;
}

namespace {
double start_length(const PointCloud& c, std::size_t target) {
  if (target > c.size()) throw Error("", "target", fmt::format("{} points asked of a cloud of {}", target, c.size()));
  // A surface of area ~ diagonal^2 / 2 sampled at `target` points.
  return bounding_box(c.positions).diagonal() / std::sqrt(2.0 * static_cast<double>(target));
}
}  // namespace

std::vector<std::uint32_t> voxel_grid_to_count(const PointCloud& c, std::size_t target, double tol) {
  require_points(c);
  std::vector<std::uint32_t> out;
  search_parameter_for_count([&](double v) { return (out = voxel_grid(c, v)).size(); }, target, tol, start_length(c, target), -2.0);
  return out;
}

std::vector<std::uint32_t> grid3d_lee_to_count(const PointCloud& c, std::size_t target, Grid3dOptions o, double tol) {
  require_points(c);
  std::vector<std::uint32_t> out;
  search_parameter_for_count([&](double v) { o.cell_size = v; return (out = grid3d_lee(c, o)).size(); }, target, tol,
                             start_length(c, target), -2.0);
  return out;
}

std::vector<std::uint32_t> hierarchy_pauly_to_count(const PointCloud& c, std::size_t target, HierarchyOptions o, double tol) {
  require_points(c);
  if (target > c.size()) throw Error("", "target", fmt::format("{} points asked of a cloud of {}", target, c.size()));
  std::vector<std::uint32_t> out;
  // The cluster size is an integer, so its counts jump: bracket with it, then fine-tune
  // with the variation threshold at the size found.
  const auto by_size = [&](double s) {
    o.max_size = std::max<std::size_t>(1, static_cast<std::size_t>(std::lround(s)));
    return (out = hierarchy_pauly(c, o)).size();
  };
  try {
    search_parameter_for_count(by_size, target, tol, static_cast<double>(c.size()) / static_cast<double>(target), -1.0);
    return out;
  } catch (const Error&) {
  }
  search_parameter_for_count([&](double v) { o.max_variation = v; return (out = hierarchy_pauly(c, o)).size(); }, target,
                             tol, o.max_variation, -0.5);
  return out;
}

}  // namespace scanpipe
