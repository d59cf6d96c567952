#include "registration/registration.hpp"

#include <ceres/ceres.h>
#include <ceres/rotation.h>

#include <algorithm>
#include <array>
#include <bit>
#include <climits>
#include <cstdint>
#include <cmath>
#include <numbers>
#include <numeric>

#include <fmt/format.h>

#include "core/error.hpp"
#include "core/kdtree.hpp"
#include "registration/pair_form.hpp"
#include "registration/so3.hpp"

namespace scanpipe {

std::vector<IcpLevel> default_levels(double d) {
  return {{0.027 * d, 0.053 * d, 30}, {0.013 * d, 0.027 * d, 20}, {0.007 * d, 0.010 * d, 15}, {0, 0.005 * d, 10}};
}

double robust_diagonal(const std::vector<Eigen::Vector3d>& p) {
  Eigen::Vector3d lo, hi;
  std::vector<double> x(p.size());
  for (int a = 0; a < 3; ++a) {
    for (std::size_t i = 0; i < p.size(); ++i) x[i] = p[i][a];
    const auto at = [&](double q) {
      const auto k = x.begin() + static_cast<std::ptrdiff_t>(q * static_cast<double>(x.size() - 1));
      std::nth_element(x.begin(), k, x.end());
      return *k;
    };
    lo[a] = at(0.01);
    hi[a] = at(0.99);
  }
  return (hi - lo).norm();
}

namespace {
// `order` (the points' indices in input order) sorted stably by `key`, its low `bits`
// significant: a least-significant-digit radix sort, 11 bits a pass, so that points of one
// voxel keep their input order, as the (voxel, index) order wants.
void radix_sort(std::vector<std::uint32_t>& key, std::vector<std::uint32_t>& order, int bits) {
  constexpr int digit = 11;
  constexpr std::size_t buckets = std::size_t{1} << digit;
  std::vector<std::uint32_t> key2(key.size()), order2(order.size());
  for (int shift = 0; shift < bits; shift += digit) {
    std::vector<std::uint32_t> start(buckets + 1, 0);
    for (const std::uint32_t k : key) ++start[((k >> shift) & (buckets - 1)) + 1];
    for (std::size_t b = 1; b <= buckets; ++b) start[b] += start[b - 1];
    for (std::size_t i = 0; i < key.size(); ++i) {
      const std::uint32_t at = start[(key[i] >> shift) & (buckets - 1)]++;
      key2[at] = key[i], order2[at] = order[i];
    }
    key.swap(key2), order.swap(order2);
  }
}

// The points' order by voxel (x, then y, then z) and by index within one. Where the
// occupied voxels' span fits 32 bits (any view at the pyramid's voxel sizes), each voxel is
// packed into one 32-bit key and radix sorted, stably, so that the points of a voxel keep
// their input order. Otherwise the (x, y, z, index) records are sorted.
std::vector<std::uint32_t> voxel_order(const std::vector<std::array<std::int64_t, 3>>& cell) {
  const std::size_t n = cell.size();
  std::array<std::int64_t, 3> lo{INT64_MAX, INT64_MAX, INT64_MAX}, hi{INT64_MIN, INT64_MIN, INT64_MIN};
  for (const auto& c : cell)
    for (std::size_t a = 0; a < 3; ++a) lo[a] = std::min(lo[a], c[a]), hi[a] = std::max(hi[a], c[a]);
  std::array<int, 3> bits{};
  int total = 0;
  for (std::size_t a = 0; a < 3 && n > 0; ++a) total += bits[a] = std::bit_width(static_cast<std::uint64_t>(hi[a] - lo[a]));
  std::vector<std::uint32_t> order(n);
  std::iota(order.begin(), order.end(), 0u);
  if (n > 0 && total <= 32) {
    std::vector<std::uint32_t> key(n);
    for (std::size_t i = 0; i < n; ++i) {
      const auto& c = cell[i];
      key[i] = static_cast<std::uint32_t>((static_cast<std::uint64_t>(c[0] - lo[0]) << (bits[1] + bits[2])) |
                                          (static_cast<std::uint64_t>(c[1] - lo[1]) << bits[2]) | static_cast<std::uint64_t>(c[2] - lo[2]));
    }
    radix_sort(key, order, total);
    return order;
  }
  std::sort(order.begin(), order.end(), [&](std::uint32_t a, std::uint32_t b) { return cell[a] < cell[b] || (cell[a] == cell[b] && a < b); });
  return order;
}
}  // namespace

PointCloud voxel_reduce(const PointCloud& c, double voxel) {
  if (voxel <= 0) return c;
  std::vector<std::array<std::int64_t, 3>> cell(c.size());
  for (std::size_t i = 0; i < c.size(); ++i)
    for (int a = 0; a < 3; ++a) cell[i][static_cast<std::size_t>(a)] = static_cast<std::int64_t>(std::floor(c.positions[i][a] / voxel));
  const std::vector<std::uint32_t> order = voxel_order(cell);
  PointCloud out;
  const bool normals = c.has_normals();
  for (std::size_t s = 0; s < order.size();) {
    std::size_t e = s;
    Eigen::Vector3d p = Eigen::Vector3d::Zero(), n = Eigen::Vector3d::Zero();
    while (e < order.size() && cell[order[e]] == cell[order[s]]) {
      p += c.positions[order[e]];
      if (normals) n += c.normals[order[e]];
      ++e;
    }
    out.positions.push_back(p / static_cast<double>(e - s));
    if (normals) out.normals.push_back(n.norm() > 0 ? Eigen::Vector3d(n.normalized()) : c.normals[order[s]]);
    s = e;
  }
  return out;
}

namespace {

// Where a residual block looks: refreshed every iteration, read by Ceres through a pointer.
struct Pair {
  Eigen::Vector3d q = Eigen::Vector3d::Zero(), n = Eigen::Vector3d::Zero();
  double weight = 0;  // 0: no pair this iteration (the block contributes nothing)
};

struct Level {
  std::vector<Eigen::Vector3d> p, n;  // source samples, centred
  std::vector<Pair> pairs;
  std::vector<TrackedNearest> nearest;  // each sample's last search (kdtree.hpp): searched again only when it may have changed
  pair_form::Matrix16 F = pair_form::Matrix16::Zero();  // the pairs' cost as a form (pair_form.hpp)
};

Level source_samples(const PointCloud& reduced, const Eigen::Vector3d& centroid, std::size_t max_points) {
  Level L;
  const std::size_t stride = std::max<std::size_t>(1, (reduced.size() + max_points - 1) / std::max<std::size_t>(1, max_points));
  for (std::size_t i = 0; i < reduced.size(); i += stride) {
    L.p.push_back(reduced.positions[i] - centroid);
    L.n.push_back(reduced.normals[i]);
  }
  L.pairs.resize(L.p.size());
  L.nearest.resize(L.p.size());
  return L;
}

// Nearest target point of every moved sample, in parallel (searched on `bins` when given,
// over the same points as `tree`); returns how many are pairs.
std::size_t refresh_pairs(Level& L, const LazyKdTree& tree, const RayBins* bins, const PointCloud& target, const double* x, const Eigen::Vector3d& centroid,
                          double max_d, double cos_agree, double tukey_c) {
  const Eigen::Matrix3d R = so3::rotation(x);
  const Eigen::Vector3d t(x[3], x[4], x[5]);
  std::size_t found = 0;
#pragma omp parallel for schedule(static) reduction(+ : found)
  for (std::size_t i = 0; i < L.p.size(); ++i) {
    Pair& pr = L.pairs[i];
    pr.weight = 0;
    const Eigen::Vector3d moved = R * L.p[i] + t + centroid;
    std::uint32_t j;
    const bool near = bins ? nearest_within(tree, *bins, moved, max_d, 1.5 * max_d, L.nearest[i], j)
                           : nearest_within(tree.tree(), moved, max_d, 1.5 * max_d, L.nearest[i], j);
    if (!near) continue;
    if ((R * L.n[i]).dot(target.normals[j]) < cos_agree) continue;
    pr.q = target.positions[j] - centroid;
    pr.n = target.normals[j];
    // Tukey's biweight (1 - (r/c)^2)^2, as its square root on the residual.
    const double r = pr.n.dot(moved - centroid - pr.q), u2 = (r / tukey_c) * (r / tukey_c);
    if (u2 >= 1) continue;
    pr.weight = 1 - u2;
    ++found;
  }
  // Point to plane against a target held still: r = w n . (R p + t - q) (pair_form.hpp).
  L.F = pair_form::square_root(pair_form::sum_of_outer_products(L.p.size(), [&](std::size_t i, pair_form::Vector16& a) {
    const Pair& pr = L.pairs[i];
    if (pr.weight == 0) return false;
    a = pair_form::coefficients(L.p[i], L.n[i], pr.q, pr.n, pr.weight, false);
    return true;
  }));
  return found;
}

void check_levels(const std::vector<IcpLevel>& levels) {
  if (levels.empty()) throw Error("", "icp levels", "at least one level is needed");
  for (const auto& l : levels)
    if (!(l.max_distance > 0) || l.iterations < 1 || l.voxel < 0) throw Error("", "icp levels", "each needs max_distance > 0, iterations >= 1, voxel >= 0");
}

}  // namespace

IcpPyramid icp_pyramid(PointCloud cloud, const std::vector<IcpLevel>& levels, const RayFrame& rays) {
  if (cloud.empty()) throw Error("", "icp", "both clouds need points");
  if (!cloud.has_normals()) throw Error("", "icp", "both clouds need normals for point-to-plane distances and normal agreement");
  check_levels(levels);
  IcpPyramid p;
  p.levels = levels;
  for (const auto& q : cloud.positions) p.centroid += q;
  p.centroid /= static_cast<double>(cloud.size());
  p.diagonal = bounding_box(cloud.positions).diagonal();
  // The levels are independent: each on a thread of its own (the full cloud's tree on one,
  // the reductions and their small trees on the other, with two). The clouds are in
  // place before any tree keeps a view of one. Where the full cloud has ray bins, its tree
  // is left to be built if they ever cannot answer (never, on the bench's sets).
  const std::size_t n = levels.size();
  p.clouds.resize(n);
  p.trees.resize(n);
  // A full-resolution last level is the cloud itself, not a copy of it.
  const bool last_full = levels.back().voxel <= 0;
  if (last_full) p.clouds.back() = std::move(cloud);
  const PointCloud& full = last_full ? p.clouds.back() : cloud;
  if (last_full) p.finest_bins = RayBins(full.positions, rays.camera_from_points, rays.pitch);
#pragma omp parallel for schedule(dynamic)
  for (std::size_t k = 0; k < n; ++k) {
    const std::size_t l = n - 1 - k;  // the finest, largest level first
    if (!(last_full && l + 1 == n)) p.clouds[l] = voxel_reduce(full, levels[l].voxel);
    p.trees[l] = LazyKdTree(p.clouds[l].positions);
    if (!(l + 1 == n && !p.finest_bins.empty())) p.trees[l].tree();
  }
  return p;
}

IcpResult icp_point_to_plane(const PointCloud& source, const PointCloud& target, const IcpOptions& o, const Eigen::Isometry3d& initial) {
  if (source.empty() || target.empty()) throw Error("", "icp", "both clouds need points");
  if (!target.has_normals() || !source.has_normals()) throw Error("", "icp", "both clouds need normals for point-to-plane distances and normal agreement");
  const std::vector<IcpLevel> levels = o.levels.empty() ? default_levels(bounding_box(target.positions).diagonal()) : o.levels;
  check_levels(levels);
  return icp_point_to_plane(icp_pyramid(source, levels), icp_pyramid(target, levels), o, initial);
}

IcpResult icp_point_to_plane(const IcpPyramid& source, const IcpPyramid& target, const IcpOptions& o, const Eigen::Isometry3d& initial) {
  if (source.levels.size() != target.levels.size()) throw Error("", "icp levels", "the two pyramids were built with different levels");
  const double diag = target.diagonal;
  const double cos_agree = std::cos(o.normal_agreement_deg * std::numbers::pi / 180);

  // x: angle-axis and translation of target_from_source about the source centroid c:
  // target_from_source(p) = R (p - c) + c + t.
  const Eigen::Vector3d c = source.centroid;
  double x[6];
  {
    const Eigen::AngleAxisd aa(initial.linear());
    const Eigen::Vector3d w = aa.angle() * aa.axis();
    const Eigen::Vector3d t = initial * c - c;
    for (int k = 0; k < 3; ++k) x[k] = w[k], x[3 + k] = t[k];
  }
  IcpResult res;
  Level L;
  if (o.first_level >= source.levels.size())
    throw Error("", "first_level", fmt::format("{} is not a level of the pyramid (it has {})", o.first_level, source.levels.size()));
  for (std::size_t level = o.first_level; level < source.levels.size(); ++level) {
    const IcpLevel& lv = source.levels[level];
    const PointCloud& tg = target.clouds[level];
    const LazyKdTree& tree = target.trees[level];
    const RayBins* bins = level + 1 == target.levels.size() && !target.finest_bins.empty() ? &target.finest_bins : nullptr;
    L = source_samples(source.clouds[level], c, o.max_points);
    // The problem is built once per level: its block reads the pairs' form, refreshed
    // below. The target's pose is a constant block at the identity.
    ceres::Problem problem;
    double held[6] = {0, 0, 0, 0, 0, 0};
    problem.AddResidualBlock(new pair_form::FormCost(L.F), nullptr, x, held);
    problem.SetParameterBlockConstant(held);
    ceres::Solver::Options so;
    so.linear_solver_type = ceres::DENSE_NORMAL_CHOLESKY;
    so.max_num_iterations = 2;  // the pairs move with the motion: refresh them rather than polish
    so.num_threads = 1;  // 16 residuals (the pairs' form)
    for (int it = 0; it < lv.iterations; ++it) {
      res.pairs = refresh_pairs(L, tree, bins, tg, x, c, lv.max_distance, cos_agree, o.tukey_factor * lv.max_distance);
      if (res.pairs < o.min_pairs)
        throw Error("", "icp", fmt::format("{} pairs within {:.4g} (at least {} needed): the clouds do not overlap from this start", res.pairs,
                                           lv.max_distance, o.min_pairs));
      double before[6];
      std::copy(x, x + 6, before);
      ceres::Solver::Summary summary;
      ceres::Solve(so, &problem, &summary);
      ++res.iterations;
      double dw = 0, dt = 0;
      for (int k = 0; k < 3; ++k) dw += (x[k] - before[k]) * (x[k] - before[k]), dt += (x[3 + k] - before[3 + k]) * (x[3 + k] - before[3 + k]);
      if (std::sqrt(dw) + std::sqrt(dt) / diag < o.convergence) break;
    }
    res.overlap = L.p.empty() ? 0 : static_cast<double>(res.pairs) / static_cast<double>(L.p.size());
  }
  // The last level's pairs at the solution: the residual and the information matrix.
  const Eigen::Matrix3d R = so3::rotation(x);
  double sum2 = 0;
  for (std::size_t i = 0; i < L.p.size(); ++i) {
    const Pair& pr = L.pairs[i];
    if (pr.weight == 0) continue;
    const Eigen::Vector3d moved = R * L.p[i] + Eigen::Vector3d(x[3], x[4], x[5]);
    const double r = pr.n.dot(moved - pr.q);
    sum2 += r * r;
    Eigen::Matrix<double, 6, 1> J;
    J << moved.cross(pr.n), pr.n;
    res.information += J * J.transpose();
  }
  res.rms = res.pairs ? std::sqrt(sum2 / static_cast<double>(res.pairs)) : 0;
  res.target_from_source.linear() = R;
  res.target_from_source.translation() = c + Eigen::Vector3d(x[3], x[4], x[5]) - R * c;
  return res;
}

}  // namespace scanpipe
