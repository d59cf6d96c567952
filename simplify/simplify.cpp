// The paper's four steps (Fig. 3): cluster initialization (3.1), boundary clusters (3.2),
// recursive subdivision (3.3) and refinement (3.4). Each step is a plain function over
// plain arrays; the loops over clusters run in parallel and write only their own slot,
// so the result does not depend on the thread count.
#include "simplify/simplify.hpp"
#include "simplify/cube_grid.hpp"

#include <algorithm>
#include <atomic>
#include <array>
#include <bit>
#include <chrono>
#include <cmath>
#include <numeric>
#include <optional>
#include <queue>
#include <utility>

#include <fmt/format.h>

#include "core/error.hpp"
#include "core/kdtree.hpp"
#include "core/random.hpp"
#include "core/stopwatch.hpp"
#include "simplify/baselines.hpp"

namespace scanpipe {

SimplifyOptions paper_options(double dt, double nt) {
  SimplifyOptions o;
  o.space_interval = dt;
  o.normal_tolerance = nt;
  o.init = InitMode::Marking;
  o.boundary = BoundaryMode::Paper;
  o.refine = RefineMode::Paper;
  o.refine_min_depth = 3;
  o.exact_deviation_limit = 16384;
  o.count_fill = 0;
  return o;
}

SimplifyOptions default_options(double dt, double nt) {
  // The defaults were chosen from bench/bench_simplify (see the README): the grid start is
  // order-independent and spaces centroids evenly, the angle-gap detector does not misfire
  // in the interior, and the coverage refinement does not collapse deep clusters on
  // organic shapes. It thins every cluster subdivided twice or more to leaves 0.5 DT
  // apart: chosen on the tuning models over 4 samplings each, against depth 1 and 3 and
  // spacings 0.3-0.8, and held on the validation models (docs/simplification.md).
  SimplifyOptions o;
  o.space_interval = dt;
  o.normal_tolerance = nt;
  return o;
}

void validate(const SimplifyOptions& o) {
  if (!(o.space_interval > 0) || !std::isfinite(o.space_interval))
    throw Error("", "interval", fmt::format("the space interval DT must be a positive length, got {}", o.space_interval));
  if (!(o.normal_tolerance > 0 && o.normal_tolerance < std::numbers::pi))
    throw Error("", "normal-tol", fmt::format("the normal tolerance NT must lie in (0, pi) radians, got {}", o.normal_tolerance));
  if (o.min_neighbours < 1) throw Error("", "min_neighbours", "must be at least 1");
  if (!(o.alpha > 0)) throw Error("", "alpha", "must be positive");
  if (!(o.delta > 0 && o.delta < 1)) throw Error("", "delta", "must lie in (0, 1)");
  if (!(o.coverage_spacing > 0 && o.coverage_spacing < 2)) throw Error("", "coverage_spacing", "must lie in (0, 2)");
  if (!(o.coverage_grading >= 0 && o.coverage_grading <= 4)) throw Error("", "coverage_grading", "must lie in [0, 4]");
  if (!(o.angle_gap > 0 && o.angle_gap < 2 * std::numbers::pi)) throw Error("", "angle_gap", "must lie in (0, 2 pi)");
  if (!(o.angle_radius_factor > 0)) throw Error("", "angle_radius_factor", "must be positive");
  if (o.refine_min_depth < 1) throw Error("", "refine_min_depth", "must be at least 1");
  if (!(o.seed_tie_tolerance >= 0 && o.seed_tie_tolerance < 2)) throw Error("", "seed_tie_tolerance", "must lie in [0, 2)");
  if (o.max_boundary_splits < 1) throw Error("", "max_boundary_splits", "must be at least 1");
  if (!(o.count_fill >= 0 && o.count_fill < 1)) throw Error("", "count_fill", "must lie in [0, 1)");
}

std::uint32_t boundary_split_member(std::span<const Eigen::Vector3d> pts, const Eigen::Vector3d& centre,
                                    std::span<const std::uint32_t> part, std::span<const Eigen::Vector3d> neighbours, double alpha) {
  if (neighbours.empty() || part.size() < 2) return UINT32_MAX;
  double dc = 0;
  for (const auto& q : neighbours) dc += (centre - q).norm();
  dc /= static_cast<double>(neighbours.size());  // Eq. 11, D_C
  double best = -1;
  std::uint32_t arg = UINT32_MAX;
  for (auto m : part) {
    double dm = 0;
    for (const auto& q : neighbours) dm += (pts[m] - q).norm();
    dm /= static_cast<double>(neighbours.size());  // D_M of member m
    if (dm > best) {
      best = dm;
      arg = m;
    }
  }
  return best > alpha * dc ? arg : UINT32_MAX;  // Eq. 13 with MaxD_M (Eq. 12)
}

namespace {
using detail::CubeGrid, detail::GridCells, detail::RadiusGrid, detail::cube_grid, detail::cube_cell, detail::cube_key, detail::cube_keys,
    detail::radix_sort, detail::grid_cells, detail::dense_index, detail::neighbour_cubes;
using Clock = SteadyClock;

// Clusters as compressed rows: members of cluster k are members[offsets[k] .. offsets[k+1]).
struct Clusters {
  std::vector<std::uint32_t> seed;  // the input point that is the cluster's centroid
  std::vector<std::uint32_t> offsets{0};
  std::vector<std::uint32_t> members;
  std::size_t size() const { return seed.size(); }
  std::span<const std::uint32_t> of(std::size_t k) const {
    return {members.data() + offsets[k], offsets[k + 1] - offsets[k]};
  }
};

// 3.1, paper mode: visit points in input order; an unmarked point becomes a centroid and
// marks everything within DT (itself included).
std::vector<std::uint32_t> init_marking(const KdTree& tree, double dt) {
  const auto pts = tree.points();
  std::vector<char> marked(pts.size(), 0);
  std::vector<std::uint32_t> centroids;
  std::vector<std::pair<std::uint32_t, double>> hits;
  for (std::size_t i = 0; i < pts.size(); ++i) {
    if (marked[i]) continue;
    centroids.push_back(static_cast<std::uint32_t>(i));
    marked[i] = 1;
    tree.radius(pts[i], dt, hits, false);
    for (const auto& h : hits) marked[h.first] = 1;
  }
  return centroids;
}

bool position_less(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return a.x() != b.x() ? a.x() < b.x() : a.y() != b.y() ? a.y() < b.y() : a.z() < b.z();
}

// Clusters from labels: point e joins cluster label[e] (its centroid's slot in
// `centroids`). Members come out in position order (x, then y, then z, then index): every
// later tie (equal normal deviations, equal weights) is then broken by where points are,
// not by their order in the file.
Clusters clusters_of(std::span<const Eigen::Vector3d> pts, std::vector<std::uint32_t> centroids, std::span<const std::uint32_t> label) {
  Clusters c;
  c.seed = std::move(centroids);
  c.offsets.assign(c.seed.size() + 1, 0);
  for (auto l : label) ++c.offsets[l + 1];
  for (std::size_t k = 0; k < c.seed.size(); ++k) c.offsets[k + 1] += c.offsets[k];
  c.members.resize(label.size());
  std::vector<std::uint32_t> fill(c.offsets.begin(), c.offsets.end() - 1);
  for (std::size_t e = 0; e < label.size(); ++e) c.members[fill[label[e]]++] = static_cast<std::uint32_t>(e);
  const long nk = static_cast<long>(c.seed.size());
#pragma omp parallel for schedule(dynamic, 64)
  for (long k = 0; k < nk; ++k)
    std::sort(c.members.begin() + c.offsets[static_cast<std::size_t>(k)], c.members.begin() + c.offsets[static_cast<std::size_t>(k) + 1],
              [&](std::uint32_t a, std::uint32_t b) { return position_less(pts[a], pts[b]) || (pts[a] == pts[b] && a < b); });
  return c;
}

// One k-means assignment step: every point joins its nearest centroid. Centroids do not
// move: they must stay input points (spec, 3.1).
// `order` visits the points in a spatially coherent order (queries stay in cache).
Clusters assign(std::span<const Eigen::Vector3d> pts, std::vector<std::uint32_t> centroids,
                std::span<const std::uint32_t> order) {
  const auto cpos = gathered(pts, centroids);
  const KdTree ctree(cpos);
  std::vector<std::uint32_t> label(pts.size());
  const long n = static_cast<long>(pts.size());
#pragma omp parallel for schedule(static)
  for (long j = 0; j < n; ++j) {
    const std::size_t i = order[static_cast<std::size_t>(j)];
    std::uint32_t idx;
    double d2;
    ctree.knn(pts[i], 1, &idx, &d2);
    label[i] = idx;
  }
  // A centroid always belongs to its own cluster, even when another centroid coincides.
  for (std::size_t k = 0; k < centroids.size(); ++k) label[centroids[k]] = static_cast<std::uint32_t>(k);
  return clusters_of(pts, std::move(centroids), label);
}

// The same step for the grid start, without a k-d tree: each cube's centroid lies inside
// it, so a point's own cube's centroid is within sqrt(3) DT, and every centroid nearer than
// the point's distance to the outside of the 3 x 3 x 3 cubes around it is among those
// cubes' centroids. Points whose best lies farther than that (a corner of their cube, its
// centroid at the far corner) ask the k-d tree, so the answer is the exact nearest.
// Cluster k is cube k's, and the clusters come out over the grid's slots (point j is input
// point g.points[j], at g.position[j]): in cube order, the clusters visited one after the
// other lie side by side, and so do their members.
Clusters assign_grid(const GridCells& g) {
  const std::size_t cubes = g.key.size();
  std::vector<std::uint32_t> centroids(g.centroid_slot.begin(), g.centroid_slot.end());
  const std::span<const Eigen::Vector3d> pts = g.position;
  const std::vector<std::uint32_t> dense = dense_index(g, pts.size());
  std::vector<std::uint32_t> label(pts.size());  // per slot
  std::vector<std::uint32_t> far;  // slots of the points whose nearest centroid may lie beyond their 27 cubes
  const long nc = static_cast<long>(cubes);
#pragma omp parallel
  {
    std::vector<std::uint32_t> near, my_far;
    std::vector<double> near_xyz;  // x, y, z of the candidates, then their distances
#pragma omp for schedule(dynamic, 64)
    for (long kc = 0; kc < nc; ++kc) {
      const std::size_t k = static_cast<std::size_t>(kc);
      const auto cell = g.grid.cell(g.key[k]);
      neighbour_cubes(g, dense, cell, near);
      const auto [ix, iy, iz] = cell;
      const Eigen::Array3d lo = g.grid.origin.array() + g.grid.side * (Eigen::Array3d(double(ix), double(iy), double(iz)) - 1);
      const Eigen::Array3d hi = lo + 3 * g.grid.side;
      // Gathered once per cube, not once per point, in ascending cube order (neighbour_cubes'
      // order: an exact tie then goes to the first cube), coordinate by coordinate so the
      // distances vectorize.
      const std::size_t m = near.size();
      near_xyz.resize(4 * m);
      double* __restrict const cx = near_xyz.data();
      double* __restrict const cy = cx + m;
      double* __restrict const cz = cy + m;
      double* __restrict const d = cz + m;
      for (std::size_t c = 0; c < m; ++c) {
        const Eigen::Vector3d& q = g.position[g.centroid_slot[near[c]]];
        cx[c] = q.x(), cy[c] = q.y(), cz[c] = q.z();
      }
      for (std::size_t j = g.offsets[k]; j < g.offsets[k + 1]; ++j) {
        const Eigen::Vector3d& p = g.position[j];
        const double px = p.x(), py = p.y(), pz = p.z();
        for (std::size_t c = 0; c < m; ++c) d[c] = (px - cx[c]) * (px - cx[c]) + (py - cy[c]) * (py - cy[c]) + (pz - cz[c]) * (pz - cz[c]);
        double best = d[0];
        std::uint32_t arg = near[0];
        for (std::size_t c = 1; c < m; ++c)
          if (d[c] < best) best = d[c], arg = near[c];
        const double margin = std::min((p.array() - lo).minCoeff(), (hi - p.array()).minCoeff());
        label[j] = arg;
        if (best > margin * margin) my_far.push_back(static_cast<std::uint32_t>(j));
      }
    }
#pragma omp critical
    far.insert(far.end(), my_far.begin(), my_far.end());
  }
  if (!far.empty()) {
    const auto cpos = gathered(pts, centroids);
    const KdTree ctree(cpos);
#pragma omp parallel for schedule(static)
    for (std::size_t j = 0; j < far.size(); ++j) {
      std::uint32_t idx;
      double d2;
      ctree.knn(g.position[far[j]], 1, &idx, &d2);
      label[far[j]] = idx;
    }
  }
  // A centroid always belongs to its own cluster, even when another centroid coincides.
  for (std::size_t k = 0; k < cubes; ++k) label[g.centroid_slot[k]] = static_cast<std::uint32_t>(k);
  return clusters_of(pts, std::move(centroids), label);
}

// Tangent-plane angle-gap test: a centroid is on the boundary when its neighbours leave
// an angular gap wider than `gap` around it.
bool angle_gap_boundary(const Eigen::Vector3d& c, const Eigen::Vector3d& n, std::span<const Eigen::Vector3d> cpos,
                        std::span<const std::uint32_t> nbrs, double gap, std::vector<double>& angles) {
  const Eigen::Vector3d u = n.unitOrthogonal();
  const Eigen::Vector3d v = n.cross(u);
  if (gap >= std::numbers::pi / 2) {
    // A neighbour in each of the 8 octants of the tangent plane leaves no gap of 90 degrees
    // or more, without an angle computed: most interior centroids stop here.
    unsigned octants = 0;
    for (auto j : nbrs) {
      const Eigen::Vector3d d = cpos[j] - c;
      const double x = d.dot(u), y = d.dot(v);
      if (x * x + y * y > 0) octants |= 1u << ((x < 0) << 2 | (y < 0) << 1 | (std::abs(x) < std::abs(y)));
    }
    if (octants == 0xff) return false;
  }
  angles.clear();
  for (auto j : nbrs) {
    const Eigen::Vector3d d = cpos[j] - c;
    const double x = d.dot(u), y = d.dot(v);
    if (x * x + y * y > 0) angles.push_back(std::atan2(y, x));
  }
  if (angles.size() < 2) return true;
  std::sort(angles.begin(), angles.end());
  double widest = angles.front() + 2 * std::numbers::pi - angles.back();
  for (std::size_t i = 1; i < angles.size(); ++i) widest = std::max(widest, angles[i] - angles[i - 1]);
  return widest > gap;
}

struct BoundaryOutcome {
  Clusters clusters;
  std::vector<std::uint8_t> is_boundary;  // per initial cluster
  std::vector<std::uint32_t> origin;  // initial cluster each new cluster came from
  std::size_t detected = 0, splits = 0;
};

// 3.2: detect boundary clusters, split those whose centroid lies far from the border.
BoundaryOutcome boundary_step(std::span<const Eigen::Vector3d> pts, std::span<const Eigen::Vector3d> normals, const Clusters& init,
                              const SimplifyOptions& o) {
  const double dt = o.space_interval;
  const auto cpos = gathered(pts, init.seed);
  const std::size_t k = init.size();
  const double search = std::sqrt(3.0) * dt;
  std::vector<std::vector<std::uint32_t>> split_seeds(k);  // extra seeds per cluster, in order
  std::vector<char> is_boundary(k, 0);
  if (o.boundary != BoundaryMode::None) {
    const double detect = o.boundary == BoundaryMode::Angle ? o.angle_radius_factor * dt : search;
    const RadiusGrid ctree(cpos, std::max(detect, search));
    const long nk = static_cast<long>(k);
#pragma omp parallel
    {
      std::vector<std::pair<std::uint32_t, double>> hits;
      std::vector<std::uint32_t> nbrs, near;
      std::vector<Eigen::Vector3d> npos;
      std::vector<double> angles;
#pragma omp for schedule(dynamic, 64)
      for (long ci = 0; ci < nk; ++ci) {
        const std::size_t c = static_cast<std::size_t>(ci);
        ctree.radius(cpos[c], hits, near);
        nbrs.clear();
        npos.clear();
        for (const auto& h : hits)
          if (h.first != c && h.second < detect * detect) nbrs.push_back(h.first);
        bool boundary = o.boundary == BoundaryMode::Paper
                            ? nbrs.size() < static_cast<std::size_t>(o.min_neighbours)
                            : angle_gap_boundary(cpos[c], normals[init.seed[c]], cpos, nbrs, o.angle_gap, angles);
        if (!boundary) continue;
        is_boundary[c] = 1;
        // The split criterion uses the centroids within sqrt(3) DT (c_j of Eq. 11).
        for (const auto& h : hits)
          if (h.first != c && h.second < search * search) npos.push_back(cpos[h.first]);
        std::vector<std::uint32_t> part(init.of(c).begin(), init.of(c).end());
        std::uint32_t centre = init.seed[c];
        for (int s = 0; s < o.max_boundary_splits; ++s) {
          const std::uint32_t m = boundary_split_member(pts, pts[centre], part, npos, o.alpha);
          if (m == UINT32_MAX) break;
          split_seeds[c].push_back(m);
          if (!o.repeat_boundary_split) break;
          // The new sub-cluster: members nearer m than `centre`; test it again.
          std::vector<std::uint32_t> sub;
          for (auto p : part)
            if ((pts[p] - pts[m]).squaredNorm() < (pts[p] - pts[centre]).squaredNorm() || p == m) sub.push_back(p);
          part = std::move(sub);
          centre = m;
        }
      }
    }
  }
  BoundaryOutcome out;
  out.is_boundary.assign(is_boundary.begin(), is_boundary.end());
  for (std::size_t c = 0; c < k; ++c) {
    out.detected += is_boundary[c];
    out.splits += split_seeds[c].size();
  }
  // Rebuild the rows: split clusters become one cluster per seed, members to the nearest.
  Clusters& nc = out.clusters;
  nc.members.reserve(pts.size());
  std::vector<std::vector<std::uint32_t>> parts;
  for (std::size_t c = 0; c < k; ++c) {
    const auto members = init.of(c);
    if (split_seeds[c].empty()) {
      nc.seed.push_back(init.seed[c]);
      nc.members.insert(nc.members.end(), members.begin(), members.end());
      nc.offsets.push_back(static_cast<std::uint32_t>(nc.members.size()));
      out.origin.push_back(static_cast<std::uint32_t>(c));
      continue;
    }
    std::vector<std::uint32_t> seeds{init.seed[c]};
    seeds.insert(seeds.end(), split_seeds[c].begin(), split_seeds[c].end());
    parts.assign(seeds.size(), {});
    for (auto m : members) {
      std::size_t best = 0;
      double bd = (pts[m] - pts[seeds[0]]).squaredNorm();
      for (std::size_t s = 1; s < seeds.size(); ++s) {
        const double d = (pts[m] - pts[seeds[s]]).squaredNorm();
        if (d < bd || m == seeds[s]) {
          bd = d;
          best = s;
        }
      }
      if (m == seeds[0]) best = 0;
      parts[best].push_back(m);
    }
    for (std::size_t s = 0; s < seeds.size(); ++s) {
      if (parts[s].empty()) continue;
      nc.seed.push_back(seeds[s]);
      nc.members.insert(nc.members.end(), parts[s].begin(), parts[s].end());
      nc.offsets.push_back(static_cast<std::uint32_t>(nc.members.size()));
      out.origin.push_back(static_cast<std::uint32_t>(c));
    }
  }
  return out;
}

struct Leaf {
  std::uint32_t seed;
  std::uint32_t size;
  int depth;
};

// A node's normals gathered coordinate by coordinate, so that the pairwise dot products of
// one member with the others vectorize (the exact maximum deviation is most of a run's
// subdivision time on a scan's noisy normals).
struct NodeNormals {
  std::vector<double> xyz, row;  // x, y, z of m members; one member's dots with the others
  struct Pair {
    double dot;
    std::uint32_t i, j;
  };
  std::vector<Pair> near_min;  // the pairs within the tie of the smallest dot so far
  std::size_t m = 0;
  void gather(std::span<const Eigen::Vector3d> normals, std::span<const std::uint32_t> members) {
    m = members.size();
    xyz.resize(3 * m);
    row.resize(m);
    for (std::size_t i = 0; i < m; ++i) {
      const Eigen::Vector3d& n = normals[members[i]];
      xyz[i] = n.x(), xyz[m + i] = n.y(), xyz[2 * m + i] = n.z();
    }
  }
  // row[j] = n_i . n_j for j in (i, m), summed in Eigen's order (x, then y, then z): the
  // same numbers as Vector3d::dot.
  void dots_after(std::size_t i) {
    const double* __restrict const x = xyz.data();
    const double* __restrict const y = x + m;
    const double* __restrict const z = y + m;
    double* __restrict const d = row.data();
    const double xi = x[i], yi = y[i], zi = z[i];
    for (std::size_t j = i + 1; j < m; ++j) d[j] = xi * x[j] + yi * y[j] + zi * z[j];
  }
};

struct SubdivideNode {
  std::size_t begin, end;
  std::uint32_t seed;  // an input point
  int depth;
};
struct SubdivideScratch {
  std::vector<Eigen::Vector3d> pos, nrm;  // the cluster's members, gathered
  std::vector<std::uint32_t> work, side_b;
  std::vector<SubdivideNode> stack;
  NodeNormals node;
};

// The exact pairwise maximum deviation of the members (as the smallest dot product), and
// when it exceeds NT the pair that seeds the split: of the pairs within `tie` of it, the
// closest (section 3.3: many pairs can realize it where two flat faces meet at an edge),
// the first in member order on equal distances. One pass: the pairs within `tie` of the
// smallest dot so far are kept as they come, a superset of those of the final one.
double exact_split_pair(std::span<const Eigen::Vector3d> pts, std::span<const Eigen::Vector3d> normals,
                        std::span<const std::uint32_t> members, double cos_nt, double tie, NodeNormals& node, std::uint32_t& a,
                        std::uint32_t& b) {
  node.gather(normals, members);
  const std::size_t m = members.size();
  auto& near_min = node.near_min;
  near_min.clear();
  double min_dot = 2;
  for (std::size_t i = 0; i + 1 < m; ++i) {
    node.dots_after(i);
    const double row_min = *std::min_element(node.row.begin() + static_cast<long>(i) + 1, node.row.begin() + static_cast<long>(m));
    if (row_min > min_dot + tie) continue;
    min_dot = std::min(min_dot, row_min);
    for (std::size_t j = i + 1; j < m; ++j)
      if (node.row[j] <= min_dot + tie) near_min.push_back({node.row[j], static_cast<std::uint32_t>(i), static_cast<std::uint32_t>(j)});
  }
  if (!(min_dot < cos_nt)) return min_dot;
  double best = std::numeric_limits<double>::infinity();
  for (const auto& [dot, i, j] : near_min) {
    if (dot > min_dot + tie) continue;
    const double d2 = (pts[members[i]] - pts[members[j]]).squaredNorm();
    if (d2 < best) {
      best = d2;
      a = members[i];
      b = members[j];
    }
  }
  return min_dot;
}

// 3.3: split while the largest angle between two members' normals exceeds NT; the two
// members realizing it seed the halves, the others go to the nearer seed (spatially).
// The cluster's positions and normals are gathered once, and the nodes work on places in
// that copy (`work`): on a scan's noisy normals a cluster splits down to a few points, and
// each member is read by about five nodes (6.8 M node members for the 1.37 M points of the
// default scan's merge), which read from the whole cloud were scattered over it.
void subdivide(std::span<const Eigen::Vector3d> cloud_pts, std::span<const Eigen::Vector3d> cloud_normals,
               std::span<const std::uint32_t> members, std::uint32_t seed, double cos_nt, double tie,
               std::size_t exact_limit, std::vector<Leaf>& leaves, SubdivideScratch& scratch) {
  scratch.pos.resize(members.size());
  scratch.nrm.resize(members.size());
  for (std::size_t i = 0; i < members.size(); ++i) {
    scratch.pos[i] = cloud_pts[members[i]];
    scratch.nrm[i] = cloud_normals[members[i]];
  }
  const std::span<const Eigen::Vector3d> pts = scratch.pos, normals = scratch.nrm;
  auto& work = scratch.work;
  auto& side_b = scratch.side_b;
  work.resize(members.size());
  std::iota(work.begin(), work.end(), 0u);
  auto& stack = scratch.stack;
  stack.assign(1, {0, work.size(), seed, 0});
  while (!stack.empty()) {
    const SubdivideNode nd = stack.back();
    stack.pop_back();
    const std::size_t m = nd.end - nd.begin;
    double min_dot = 2;
    std::uint32_t a = 0, b = 0;  // places in the copy; set whenever the node splits
    if (m > 1 && exact_limit > 0 && m > exact_limit) {
      // Farthest-normal sweeps: from the member farthest from the mean normal, the member
      // farthest from it, and back; a lower bound of the true maximum, exact in practice
      // for the two-sided spreads of sharp edges.
      Eigen::Vector3d mean = Eigen::Vector3d::Zero();
      for (std::size_t i = nd.begin; i < nd.end; ++i) mean += normals[work[i]];
      auto farthest = [&](const Eigen::Vector3d& from) {
        std::uint32_t arg = work[nd.begin];
        double lo = 2;
        for (std::size_t i = nd.begin; i < nd.end; ++i) {
          const double d = from.dot(normals[work[i]]);
          if (d < lo) {
            lo = d;
            arg = work[i];
          }
        }
        return std::pair{arg, lo};
      };
      a = farthest(mean).first;
      for (int sweep = 0; sweep < 3; ++sweep) {
        const auto [nb, d] = farthest(normals[a]);
        if (d < min_dot) {
          min_dot = d;
          b = nb;
        } else {
          break;
        }
        std::swap(a, b);
      }
    } else if (m > 1) {
      min_dot = exact_split_pair(pts, normals, std::span(work).subspan(nd.begin, m), cos_nt, tie, scratch.node, a, b);
    }
    if (m <= 1 || min_dot >= cos_nt) {
      leaves.push_back(Leaf{nd.seed, static_cast<std::uint32_t>(m), nd.depth});
      continue;
    }
    // Stable two-way partition; ties go to a, and b always seeds its own half.
    std::size_t w = nd.begin;
    side_b.clear();
    for (std::size_t i = nd.begin; i < nd.end; ++i) {
      const std::uint32_t p = work[i];
      const bool to_b = p == b || (p != a && (pts[p] - pts[b]).squaredNorm() < (pts[p] - pts[a]).squaredNorm());
      if (to_b)
        side_b.push_back(p);
      else
        work[w++] = p;
    }
    std::copy(side_b.begin(), side_b.end(), work.begin() + static_cast<long>(w));
    stack.push_back({w, nd.end, members[b], nd.depth + 1});
    stack.push_back({nd.begin, w, members[a], nd.depth + 1});
  }
}

// The coverage refinement's spacing for one initial cluster, in DT: graded by the widest
// angle theta between its leaves' normals, (NT / theta)^coverage_grading within
// [coverage_spacing, 1]. A piecewise-linear surface strays from the true one by about its
// curvature times the spacing squared, so the mean error at a given count is least when
// the spacing shrinks as the square root of the curvature (theta over DT); grading 0
// spaces every refined cluster's leaves coverage_spacing DT apart.
double coverage_factor(std::span<const Eigen::Vector3d> nrm, const std::vector<Leaf>& leaves, const SimplifyOptions& o) {
  if (o.coverage_grading == 0) return o.coverage_spacing;
  double min_dot = 1;
  for (std::size_t i = 0; i < leaves.size(); ++i)
    for (std::size_t j = i + 1; j < leaves.size(); ++j) min_dot = std::min(min_dot, nrm[leaves[i].seed].dot(nrm[leaves[j].seed]));
  const double theta = std::acos(std::clamp(min_dot, -1.0, 1.0));
  return std::clamp(std::pow(o.normal_tolerance / std::max(theta, 1e-12), o.coverage_grading), o.coverage_spacing, 1.0);
}

// 3.4, Eqs. 14-16, for one initial cluster of depth >= refine_min_depth (paper: > 2). `near_other_centroid(seed)` says
// whether a leaf's seed lies within delta DT of a neighbouring centroid (Eq. 15).
template <typename NearOther>
void refine(std::span<const Eigen::Vector3d> pts, std::span<const Eigen::Vector3d> nrm, std::vector<Leaf>& leaves, const SimplifyOptions& o,
            NearOther near_other_centroid, std::vector<std::uint32_t>& kept) {
  const double lim = (o.refine == RefineMode::Coverage ? coverage_factor(nrm, leaves, o) : o.delta) * o.space_interval;
  const double lim2 = lim * lim;
  auto weight = [](const Leaf& l) { return static_cast<double>(l.depth) / static_cast<double>(l.size); };  // Eq. 14
  std::stable_sort(leaves.begin(), leaves.end(), [&](const Leaf& x, const Leaf& y) {
    const double wx = weight(x), wy = weight(y);
    return wx != wy ? wx > wy : position_less(pts[x.seed], pts[y.seed]);
  });
  auto far = [&](std::uint32_t p, std::uint32_t q) { return (pts[p] - pts[q]).squaredNorm() > lim2; };

  if (o.refine == RefineMode::Coverage) {
    // Greedy by weight: keep a leaf unless a kept one lies within coverage_spacing DT
    // (Eq. 16 holds for that spacing, and every dropped leaf has a kept one that near,
    // so no area is left bare).
    const std::size_t first = kept.size();
    for (const auto& l : leaves) {
      bool ok = true;
      for (std::size_t i = first; i < kept.size() && ok; ++i) ok = far(l.seed, kept[i]);
      if (ok) kept.push_back(l.seed);
    }
    return;
  }
  std::vector<Leaf> list;
  for (const auto& l : leaves)
    if (!near_other_centroid(l.seed)) list.push_back(l);  // Eq. 15
  if (list.empty()) {  // every leaf lies by a neighbour: keep the most important one
    kept.push_back(leaves.front().seed);
    return;
  }
  const double top = weight(list.front());
  std::size_t q = 1;
  while (q < list.size() && weight(list[q]) == top) ++q;  // queue Q
  double best = -1;
  std::size_t bj = 0, bk = 0;
  for (std::size_t j = 0; j < q; ++j)
    for (std::size_t k = j + 1; k < q; ++k) {
      const double d = (pts[list[j].seed] - pts[list[k].seed]).squaredNorm();
      if (d > best) {
        best = d;
        bj = j;
        bk = k;
      }
    }
  if (!(best > lim2)) {
    kept.push_back(list.front().seed);
    return;
  }
  const std::uint32_t sj = list[bj].seed, sk = list[bk].seed;
  kept.push_back(sj);
  kept.push_back(sk);
  std::uint32_t sl = UINT32_MAX;
  for (std::size_t l = 0; l < q; ++l)  // one more important leaf
    if (far(list[l].seed, sj) && far(list[l].seed, sk)) {
      sl = list[l].seed;
      kept.push_back(sl);
      break;
    }
  for (std::size_t m = list.size(); m-- > q;) {  // one flat-area leaf, from the low-weight end
    const std::uint32_t sm = list[m].seed;
    if (far(sm, sj) && far(sm, sk) && (sl == UINT32_MAX || far(sm, sl))) {
      kept.push_back(sm);
      break;
    }
  }
}

void check_normals(const PointCloud& cloud) {
  if (!cloud.has_normals()) throw Error("", "normals", "the cloud has no normals; estimate them first");
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    const double l2 = cloud.normals[i].squaredNorm();
    if (!(std::abs(l2 - 1.0) < 1e-3))
      throw Error("", "normals", fmt::format("normal of point {} is not unit length (|n| = {:.4g})", i, std::sqrt(l2)));
  }
}

// Consistent orientation, checked on a sample: a point disagrees when its normal faces
// away (negative dot product) from most of its nearest neighbours'. Consistent normals
// disagree only right at edges sharper than a right angle; unoriented ones (a plain PCA's,
// each flipped at random) at about half the points. The neighbours come from a strided
// subset of at most 20,000 points (2,000 of them checked), which keeps the check to a few
// milliseconds.
void check_orientation(const PointCloud& cloud) {
  const std::size_t n = cloud.size();
  if (n < 64) return;
  const std::size_t stride = (n + 19'999) / 20'000;
  std::vector<Eigen::Vector3d> sub_pos;
  std::vector<std::uint32_t> sub_index;
  for (std::size_t i = 0; i < n; i += stride) {
    sub_pos.push_back(cloud.positions[i]);
    sub_index.push_back(static_cast<std::uint32_t>(i));
  }
  const KdTree tree(sub_pos);
  constexpr std::size_t k = 9;  // the query point itself and 8 neighbours
  const std::size_t samples = std::min<std::size_t>(2000, sub_pos.size()), step = sub_pos.size() / samples;
  std::size_t disagree = 0;
#pragma omp parallel for reduction(+ : disagree) schedule(static)
  for (std::size_t s = 0; s < samples; ++s) {
    std::uint32_t idx[k];
    double d2[k];
    const std::size_t q = s * step;
    const std::size_t found = tree.knn(sub_pos[q], k, idx, d2);
    const Eigen::Vector3d& nq = cloud.normals[sub_index[q]];
    std::size_t away = 0, others = 0;
    for (std::size_t j = 0; j < found; ++j) {
      if (idx[j] == q) continue;
      ++others;
      away += nq.dot(cloud.normals[sub_index[idx[j]]]) < 0;
    }
    disagree += 2 * away > others;
  }
  const double share = static_cast<double>(disagree) / static_cast<double>(samples);
  if (share > 0.05)
    throw Error("", "normals", fmt::format("not oriented consistently: {:.0f}% of {} points checked face away from most of their neighbours "
                                           "(at most 5%); orient them (towards the scanner, or outwards) first",
                                           100 * share, samples));
}
}  // namespace

namespace {

// A result's kept points, from (point, initial cluster) pairs: ascending by point, each
// with its cluster.
void store_kept(std::vector<std::pair<std::uint32_t, std::uint32_t>> kept_cluster, SimplifyResult& res) {
  std::sort(kept_cluster.begin(), kept_cluster.end());
  res.kept.clear();
  res.diagnostics.cluster_of_kept.clear();
  for (const auto& [p, c] : kept_cluster) {
    res.kept.push_back(p);
    res.diagnostics.cluster_of_kept.push_back(c);
  }
}

// What every run needs of its input; the target search checks once for all its runs.
void check_input(const PointCloud& cloud) {
  if (cloud.empty()) throw Error("", "input", "the cloud is empty");
  check_coordinates(cloud.positions);
  check_normals(cloud);
  check_orientation(cloud);
}

// The points every step after the initial clusters reads, and where each is in the input.
// The grid start lays them out in its cube order (a cluster's members then lie together
// instead of scattered over the cloud); the paper's start keeps the input's order. The
// steps choose by positions, normals, member order and cluster number, never by a point's
// index (duplicates stay in input order within their cube), so the layout changes what is
// read, not what is kept (docs/simplification.md, "The grid start without a k-d tree").
struct Layout {
  std::span<const Eigen::Vector3d> pts, nrm;
  std::vector<Eigen::Vector3d> own_pts, own_nrm;
  std::vector<std::uint32_t> input;  // slot -> input point (empty: the input's own order)
  std::uint32_t to_input(std::uint32_t slot) const { return input.empty() ? slot : input[slot]; }
};

// The initial clusters (3.1), over the layout's slots.
Clusters initial_clusters(const PointCloud& cloud, const SimplifyOptions& o, const BoundingBox* frame, Layout& lay) {
  lay.pts = cloud.positions;
  lay.nrm = cloud.normals;
  if (o.init == InitMode::Marking) {
    const KdTree tree(cloud.positions);
    std::vector<std::uint32_t> centroids = init_marking(tree, o.space_interval);
    const std::vector<std::uint32_t> order(tree.spatial_order().begin(), tree.spatial_order().end());
    return assign(cloud.positions, std::move(centroids), order);
  }
  GridCells g = grid_cells(cloud.positions, o.space_interval, frame ? *frame : bounding_box(cloud.positions));
  Clusters init = assign_grid(g);
  lay.own_pts = std::move(g.position);
  lay.input = std::move(g.points);
  lay.own_nrm = gathered(cloud.normals, lay.input);
  lay.pts = lay.own_pts;
  lay.nrm = lay.own_nrm;
  return init;
}

// Clusters over the layout's slots as clusters of input points (the same member order).
Clusters in_input_order(Clusters c, const Layout& lay) {
  if (lay.input.empty()) return c;
  for (auto& m : c.members) m = lay.input[m];
  for (auto& s : c.seed) s = lay.input[s];
  return c;
}

// One run of the method on a checked cloud; `init` receives the initial clusters (the
// target search's count fill reads their members). The grid start lays its cubes over
// `frame` when given (a sample of a cloud on the whole cloud's cubes), else over the
// cloud's own box.
SimplifyResult run_kmeans(const PointCloud& cloud, const SimplifyOptions& o, const Progress& progress, Clusters& init_out,
                          const BoundingBox* frame = nullptr) {
  validate(o);
  SimplifyResult res;
  SimplifyStats& st = res.stats;
  st.input_points = cloud.size();

  auto t0 = Clock::now();
  report(progress, "initialization", 0.0);
  Layout lay;
  Clusters init = initial_clusters(cloud, o, frame, lay);
  const std::span<const Eigen::Vector3d> pts = lay.pts, nrm = lay.nrm;
  st.initial_centroids = init.size();
  st.seconds_initialization = seconds_since(t0);

  t0 = Clock::now();
  report(progress, "boundary", 0.25);
  BoundaryOutcome b = boundary_step(pts, nrm, init, o);
  st.boundary_clusters = b.detected;
  st.boundary_splits = b.splits;
  const Clusters& cl = b.clusters;
  st.clusters = cl.size();
  st.seconds_boundary = seconds_since(t0);

  t0 = Clock::now();
  report(progress, "subdivision", 0.5);
  const double cos_nt = std::cos(o.normal_tolerance);
  std::vector<std::vector<Leaf>> leaves(cl.size());
  const long nc = static_cast<long>(cl.size());
#pragma omp parallel
  {
    SubdivideScratch scratch;
#pragma omp for schedule(dynamic, 16)
    for (long k = 0; k < nc; ++k)
      subdivide(pts, nrm, cl.of(static_cast<std::size_t>(k)), cl.seed[static_cast<std::size_t>(k)], cos_nt,
                o.seed_tie_tolerance, o.exact_deviation_limit, leaves[static_cast<std::size_t>(k)], scratch);
  }
  // The paper refines per *initial* cluster: gather the leaves of split halves together.
  std::vector<std::vector<Leaf>> by_initial(init.size());
  for (std::size_t k = 0; k < cl.size(); ++k) {
    st.leaves += leaves[k].size();
    auto& dst = by_initial[b.origin[k]];
    dst.insert(dst.end(), leaves[k].begin(), leaves[k].end());
  }
  leaves.clear();
  st.seconds_subdivision = seconds_since(t0);

  t0 = Clock::now();
  report(progress, "refinement", 0.75);
  const auto seed_pos = gathered(pts, cl.seed);
  const KdTree seed_tree(seed_pos);
  std::vector<std::vector<std::uint32_t>> kept(init.size());
  std::vector<int> depth(init.size(), 0);
  const long ni = static_cast<long>(init.size());
  // b.origin: the initial cluster each seed belongs to, to tell "a neighbouring centroid"
  // from one's own.
#pragma omp parallel
  {
    std::vector<std::pair<std::uint32_t, double>> hits;
#pragma omp for schedule(dynamic, 16)
    for (long ci = 0; ci < ni; ++ci) {
      const std::size_t c = static_cast<std::size_t>(ci);
      auto& lv = by_initial[c];
      int d = 0;
      for (const auto& l : lv) d = std::max(d, l.depth);
      depth[c] = d;
      if (d < o.refine_min_depth) {
        for (const auto& l : lv) kept[c].push_back(l.seed);
        continue;
      }
      auto near_other = [&](std::uint32_t s) {
        seed_tree.radius(pts[s], o.delta * o.space_interval, hits, false);
        for (const auto& h : hits)
          if (b.origin[h.first] != c) return true;
        return false;
      };
      refine(pts, nrm, lv, o, near_other, kept[c]);
    }
  }
  std::vector<std::pair<std::uint32_t, std::uint32_t>> kept_cluster;  // (point, initial cluster)
  for (std::size_t c = 0; c < init.size(); ++c) {
    st.refined_clusters += depth[c] >= o.refine_min_depth;
    st.max_depth = std::max(st.max_depth, depth[c]);
    for (auto p : kept[c]) kept_cluster.emplace_back(lay.to_input(p), static_cast<std::uint32_t>(c));
  }
  store_kept(std::move(kept_cluster), res);
  init = in_input_order(std::move(init), lay);
  auto& dg = res.diagnostics;
  dg.initial_centroids = init.seed;
  dg.boundary = std::move(b.is_boundary);
  dg.depth = std::move(depth);
  st.kept = res.kept.size();
  st.seconds_refinement = seconds_since(t0);
  report(progress, "refinement", 1.0);
  init_out = std::move(init);
  return res;
}

}  // namespace

SimplifyResult simplify_kmeans(const PointCloud& cloud, const SimplifyOptions& o, const Progress& progress) {
  validate(o);
  check_input(cloud);
  Clusters init;
  return run_kmeans(cloud, o, progress, init);
}

namespace {

// Occupied cubes of side x over a cloud: the grid start's initial clusters, without
// running anything else. A grid of up to 2^27 cubes is counted on a bitmap (16 MB at
// most) that the counter keeps zeroed between counts, both threads setting its bits (a
// bit is new to exactly one of them, so the count does not depend on the order); a larger
// grid by sorting the keys.
struct CubeCounter {
  std::vector<std::uint64_t> key, bits;
  std::size_t count(std::span<const Eigen::Vector3d> pts, const BoundingBox& box, double x) {
    const CubeGrid grid = cube_grid(box, x);
    if (grid.key_bits() > 27) {
      cube_keys(pts, grid, key);
      radix_sort(key, 0, grid.key_bits());
      return static_cast<std::size_t>(std::unique(key.begin(), key.end()) - key.begin());
    }
    const std::size_t words = grid.cells() / 64 + 1;
    bits.resize(std::max(bits.size(), words), 0);
    // A bitmap of fewer words than points is cleared whole; a larger one by the keys set.
    const bool keep_keys = words > pts.size();
    key.resize(keep_keys ? pts.size() : 0);
    std::size_t n = 0;
#pragma omp parallel for reduction(+ : n) schedule(static)
    for (std::size_t i = 0; i < pts.size(); ++i) {
      const std::uint64_t k = cube_key(pts[i], grid), bit = std::uint64_t{1} << (k & 63);
      if (keep_keys) key[i] = k;
      std::atomic_ref<std::uint64_t> word(bits[k >> 6]);
      if ((word.load(std::memory_order_relaxed) & bit) == 0) n += (word.fetch_or(bit, std::memory_order_relaxed) & bit) == 0;
    }
    if (!keep_keys) {
      std::fill_n(bits.begin(), words, 0);
      return n;
    }
#pragma omp parallel for schedule(static)
    for (std::size_t i = 0; i < key.size(); ++i) std::atomic_ref<std::uint64_t>(bits[key[i] >> 6]).store(0, std::memory_order_relaxed);
    return n;
  }
};

// The DT whose cube count times `rho` is the target: secant steps in log-log space over
// the cheap count (about DT^-2 on a surface), stopping within `precision` (relative) or
// after 3 counts. On CAD parts the count jumps with DT (cube layers snap onto faces
// aligned with the axes), so further steps only chase that jitter, and on a 150,000-point
// cloud 12 counts cost as much as two thirds of a run (docs/simplification.md).
template <typename CubeCount>
double predicted_interval(const CubeCount& cubes, double rho, std::size_t target, double x, double x_min, double x_max,
                          double precision) {
  const double goal = std::max(1.0, static_cast<double>(target) / rho);
  double prev_x = 0, prev_c = 0, best_x = x, best_err = std::numeric_limits<double>::infinity();
  for (int k = 0; k < 3; ++k) {
    const double c = static_cast<double>(std::max<std::size_t>(1, cubes(x)));
    const double err = std::abs(c - goal) / goal;
    if (err < best_err) best_err = err, best_x = x;
    if (err <= precision) break;
    double slope = -2;
    if (prev_x > 0 && x != prev_x && c != prev_c) slope = std::clamp(std::log(c / prev_c) / std::log(x / prev_x), -3.0, -1.0);
    prev_x = x;
    prev_c = c;
    x = std::clamp(x * std::pow(goal / c, 1 / slope), std::max(x_min, x / 4), std::min(x_max, x * 4));
  }
  return best_x;
}

// A result's kept points grouped by their initial cluster (of `clusters`).
std::vector<std::vector<std::uint32_t>> kept_by_cluster(const SimplifyResult& res, std::size_t clusters) {
  std::vector<std::vector<std::uint32_t>> kept(clusters);
  for (std::size_t i = 0; i < res.kept.size(); ++i) kept[res.diagnostics.cluster_of_kept[i]].push_back(res.kept[i]);
  return kept;
}

// The count fill of the target search: adds `extra` points to a run's result, one at a
// time, each the member farthest from the kept points of its own initial cluster, taken
// from the cluster that covers its members worst (farthest-point insertion per cluster).
// The run's adaptive density stays; the points close the gap where coverage is thinnest.
void fill_to_count(std::span<const Eigen::Vector3d> pts, const Clusters& init, SimplifyResult& res, std::size_t extra) {
  const std::size_t nc = init.size();
  const std::vector<std::vector<std::uint32_t>> kept = kept_by_cluster(res, nc);
  struct Farthest {
    double d2;
    std::uint32_t cluster, slot;  // slot: the member's place in init.members
    bool operator<(const Farthest& o) const { return d2 != o.d2 ? d2 < o.d2 : cluster > o.cluster; }
  };
  std::vector<double> d2(init.members.size(), std::numeric_limits<double>::infinity());
  const auto farthest = [&](std::uint32_t c) {
    Farthest f{-1, c, init.offsets[c]};
    for (std::uint32_t j = init.offsets[c]; j < init.offsets[c + 1]; ++j)
      if (d2[j] > f.d2) f = {d2[j], c, j};
    return f;
  };
  std::vector<Farthest> start(nc);
  const long n = static_cast<long>(nc);
#pragma omp parallel for schedule(dynamic, 64)
  for (long ci = 0; ci < n; ++ci) {
    const auto c = static_cast<std::uint32_t>(ci);
    for (std::uint32_t j = init.offsets[c]; j < init.offsets[c + 1]; ++j)
      for (const auto k : kept[c]) d2[j] = std::min(d2[j], (pts[init.members[j]] - pts[k]).squaredNorm());
    start[c] = farthest(c);
  }
  std::priority_queue<Farthest> queue(std::less<Farthest>{}, std::move(start));
  std::vector<std::pair<std::uint32_t, std::uint32_t>> added;  // (point, initial cluster)
  while (added.size() < extra && !queue.empty() && queue.top().d2 > 0) {
    const Farthest f = queue.top();
    queue.pop();
    const std::uint32_t p = init.members[f.slot];
    added.emplace_back(p, f.cluster);
    for (std::uint32_t j = init.offsets[f.cluster]; j < init.offsets[f.cluster + 1]; ++j)
      d2[j] = std::min(d2[j], (pts[init.members[j]] - pts[p]).squaredNorm());
    queue.push(farthest(f.cluster));
  }
  std::vector<std::pair<std::uint32_t, std::uint32_t>> all(added);
  for (std::size_t i = 0; i < res.kept.size(); ++i) all.emplace_back(res.kept[i], res.diagnostics.cluster_of_kept[i]);
  store_kept(std::move(all), res);
  res.stats.filled = added.size();
  res.stats.kept = res.kept.size();
}

// The count fill's counterpart above the target: removes `surplus` kept points, each one
// of the closest pair of kept points within an initial cluster (where the run put its
// points densest; of the two, the later in the input), never a cluster's last point.
void trim_to_count(std::span<const Eigen::Vector3d> pts, std::size_t clusters, SimplifyResult& res, std::size_t surplus) {
  std::vector<std::vector<std::uint32_t>> kept = kept_by_cluster(res, clusters);
  struct Closest {
    double d2;
    std::uint32_t cluster, point;  // point: the one of the pair to remove
    bool operator<(const Closest& o) const { return d2 != o.d2 ? d2 > o.d2 : cluster > o.cluster; }  // the closest on top
  };
  const auto closest = [&](std::uint32_t c) {
    Closest best{std::numeric_limits<double>::infinity(), c, UINT32_MAX};
    const auto& k = kept[c];
    for (std::size_t a = 0; a < k.size(); ++a)
      for (std::size_t b = a + 1; b < k.size(); ++b) {
        const double d2 = (pts[k[a]] - pts[k[b]]).squaredNorm();
        if (d2 < best.d2) best = {d2, c, std::max(k[a], k[b])};
      }
    return best;
  };
  std::vector<Closest> start;
  for (std::uint32_t c = 0; c < clusters; ++c)
    if (kept[c].size() > 1) start.push_back(closest(c));
  std::priority_queue<Closest> queue(std::less<Closest>{}, std::move(start));
  std::size_t removed = 0;
  while (removed < surplus && !queue.empty()) {
    const Closest f = queue.top();
    queue.pop();
    auto& k = kept[f.cluster];
    k.erase(std::find(k.begin(), k.end(), f.point));
    ++removed;
    if (k.size() > 1) queue.push(closest(f.cluster));
  }
  std::vector<std::pair<std::uint32_t, std::uint32_t>> all;  // (point, initial cluster)
  for (std::uint32_t c = 0; c < clusters; ++c)
    for (const auto p : kept[c]) all.emplace_back(p, c);
  store_kept(std::move(all), res);
  res.stats.trimmed = removed;
  res.stats.kept = res.kept.size();
}

// The count fill either way: a run below `count` filled up to it, one above trimmed down.
void fill_or_trim(std::span<const Eigen::Vector3d> pts, const Clusters& init, SimplifyResult& res, std::size_t count) {
  if (res.kept.size() < count) fill_to_count(pts, init, res, count - res.kept.size());
  if (res.kept.size() > count) trim_to_count(pts, init.size(), res, res.kept.size() - count);
}

}  // namespace

SimplifyResult simplify_kmeans_filled(const PointCloud& cloud, const SimplifyOptions& o, std::size_t count, const Progress& progress) {
  validate(o);
  check_input(cloud);
  Clusters init;
  SimplifyResult r = run_kmeans(cloud, o, progress, init);
  fill_or_trim(cloud.positions, init, r, count);
  return r;
}

namespace {

// The points of one block of 2 x 2 x 2 cubes of `grid` in `one_in` (a power of two), the
// blocks chosen by a hash of their index (not a regular pattern, which could miss or take
// every face aligned with an axis). Blocks of whole cubes: no cube is cut at a block's edge.
PointCloud block_sample(std::span<const Eigen::Vector3d> pts, std::span<const Eigen::Vector3d> normals, const CubeGrid& grid,
                        std::uint64_t one_in) {
  const std::uint64_t by = (grid.ny + 1) / 2, bz = (grid.nz + 1) / 2;
  std::vector<std::uint8_t> taken(pts.size());
#pragma omp parallel for schedule(static)
  for (std::size_t i = 0; i < pts.size(); ++i) {
    const auto [ix, iy, iz] = cube_cell(pts[i], grid);
    taken[i] = (Random((ix / 2 * by + iy / 2) * bz + iz / 2).next() & (one_in - 1)) == 0;  // splitmix64 of the block's index
  }
  const auto n = static_cast<std::size_t>(std::count(taken.begin(), taken.end(), 1));
  PointCloud sample;
  sample.positions.reserve(n);
  sample.normals.reserve(n);
  for (std::size_t i = 0; i < pts.size(); ++i)
    if (taken[i]) {
      sample.positions.push_back(pts[i]);
      sample.normals.push_back(normals[i]);
    }
  return sample;
}

// One target search: its runs, the last run and that run's initial clusters (the count
// fill reads them).
struct CountSearch {
  const PointCloud& cloud;
  SimplifyOptions o;
  std::size_t target;
  double tol;
  const Progress& progress;
  BoundingBox box = bounding_box(cloud.positions);
  double x_min = box.diagonal() * 1e-6, x_max = box.diagonal() / 8;
  int evals = 0;
  SimplifyResult last{};
  Clusters init{};
  CubeCounter counter{};
  std::pair<double, std::size_t> last_cubes{0, 0};

  // One run at DT x; each run names its steps, so a long one (millions of points) shows
  // where it is.
  SimplifyResult run(const PointCloud& c, double x, std::optional<BoundaryMode> boundary = {}, const BoundingBox* frame = nullptr) {
    SimplifyOptions ro = o;
    ro.space_interval = x;
    if (boundary) ro.boundary = *boundary;
    const std::string label = fmt::format("target search, run {} ({} points)", evals + 1, c.size());
    SimplifyResult r = run_kmeans(c, ro, [&](std::string_view step, double f) {
      report(progress, fmt::format("{}: {}", label, step), std::min(1.0, (evals + f) / 4.0));
    }, init, frame);
    report(progress, "target search", std::min(1.0, ++evals / 4.0));
    return r;
  }
  // With the count fill, runs aim a third of the fill below the target, and any run that
  // keeps between (1 - count_fill) and (1 + count_fill / 3) times the target is accepted:
  // the fill brings it up to the target, the trim down. Without it, a run must land
  // within tol.
  std::size_t aim() const {
    return std::max<std::size_t>(1, static_cast<std::size_t>(std::lround(static_cast<double>(target) * (1 - o.count_fill / 3))));
  }
  bool accepted(std::size_t kept) const {
    const double k = static_cast<double>(kept), t = static_cast<double>(target);
    return std::abs(k - t) <= tol * t || (o.count_fill > 0 && k >= (1 - o.count_fill) * t && k <= (1 + o.count_fill / 3) * t);
  }
  // The cube counts' DT for the aim, given rho; the fill absorbs a count a few percent off,
  // so the prediction need not be finer than that.
  double predicted(double rho, double x, double precision) {
    return predicted_interval([&](double xx) { return cubes(xx); }, rho, aim(), x, x_min, x_max, precision);
  }
  // The whole cloud's cube count at x; the search often asks again for the one it just made.
  std::size_t cubes(double x) {
    if (x != last_cubes.first) last_cubes = {x, counter.count(cloud.positions, box, x)};
    return last_cubes.second;
  }
  double precision() const { return o.count_fill > 0 ? o.count_fill / 8 : 0.002; }
  // rho from a run on a sample of the cloud's space at full density, at a DT near the
  // aim (any will do: rho is what it measures); `x` becomes the full run's first guess. The
  // sample is one block of 2 x 2 x 2 cubes in four, laid on the same cubes as a full run
  // (no cluster is cut at a block's edge), and its run skips the boundary step (a block's
  // edges would read as the part's border; boundary splits move rho by under 0.5%). A
  // large cloud is sampled thinner, one block in 8 or 16, as long as the sample holds
  // 2,048 cubes: a sixteenth measured rho within 1.5% of a quarter on a noisy 1.5 M-point
  // cloud. docs/simplification.md, "Target counts", says what the other samples did.
  // Returns 0 when the cloud is too small for a sample to say anything (under 256 cubes).
  double sample_rho(double& x) {
    x = predicted(1.5, x, 0.05);
    if (cubes(x) < 256) return 0;
    const PointCloud sample = block_sample(cloud.positions, cloud.normals, cube_grid(box, x), sample_share(x));
    const SimplifyResult r = run(sample, x, BoundaryMode::None, &box);
    const double sampled = o.init == InitMode::Grid ? static_cast<double>(r.stats.initial_centroids)
                                                    : static_cast<double>(counter.count(sample.positions, box, x));
    return sampled > 0 && !r.kept.empty() ? static_cast<double>(r.kept.size()) / sampled : 0;
  }
  // One block in 4, 8 or 16: the thinnest that holds 2,048 cubes at x.
  std::uint64_t sample_share(double x) {
    std::uint64_t one_in = 4;
    while (one_in < 16 && cubes(x) >= 2 * one_in * 2048) one_in *= 2;
    return one_in;
  }
  // A secant search over full runs, from the run at x (`last`), for a count the search
  // accepts; `last` becomes the run at the DT returned.
  double full_search(double x) {
    const double f = o.count_fill;
    const double aim_tol = f > 0 ? (f / 3) / (1 - f / 3) : tol;  // within it, the fill accepts the run
    try {
      const double dt = search_parameter_for_count(
          [&](double xx) {
            if (xx != x) last = run(cloud, xx);  // the search starts where the model stopped: that run is done
            x = xx;
            return last.kept.size();
          },
          f > 0 ? aim() : target, aim_tol, x, -2.0, nullptr, x_min, x_max);
      if (dt != x) last = run(cloud, dt);
      return dt;
    } catch (const Error& e) {
      if (f == 0) throw;
      throw Error("", "target", fmt::format("no space interval keeps between {:.0f} and {} points for the count fill ({:g}) to "
                                            "complete: {}",
                                            std::ceil((1 - f) * static_cast<double>(target)), target, f, e.problem()));
    }
  }
  SimplifyResult finish(double x, TargetSearch* search) {
    if (o.count_fill > 0) fill_or_trim(cloud.positions, init, last, target);
    if (search) *search = {x, evals};
    report(progress, "target search", 1.0);
    return std::move(last);
  }
};

}  // namespace

// Kept points per occupied cube (rho) changes slowly with DT, and the cube count is cheap:
// rho from a run on a quarter of the cloud or less (a fraction of the work, the same clusters
// where it runs), then full runs at the DT the cube counts predict, rho corrected by each,
// until a run is accepted; a count that jumps with DT falls back to a search over full
// runs (docs/simplification.md, "Target counts").
SimplifyResult simplify_kmeans_to_count(const PointCloud& cloud, SimplifyOptions o, std::size_t target, double tol,
                                        TargetSearch* search, const Progress& progress) {
  if (target == 0) throw Error("", "target", "must be at least 1 point");
  check_input(cloud);
  if (target > cloud.size())
    throw Error("", "target", fmt::format("{} points asked of a cloud of {}", target, cloud.size()));
  CountSearch s{cloud, o, target, tol, progress};
  double x = o.space_interval > 0 ? o.space_interval : s.box.diagonal() / std::sqrt(static_cast<double>(target));
  double rho = s.sample_rho(x);
  if (rho == 0) rho = 1.5;  // a small cloud: its full runs are cheap
  for (int attempt = 0; attempt < 3; ++attempt) {
    x = s.predicted(rho, x, s.precision());
    s.last = s.run(cloud, x);
    if (s.accepted(s.last.kept.size())) return s.finish(x, search);
    // With the grid start the run's initial clusters are these cubes: no need to count them.
    const std::size_t cubes = o.init == InitMode::Grid ? s.last.stats.initial_centroids : s.cubes(x);
    rho = static_cast<double>(s.last.kept.size()) / static_cast<double>(cubes);
  }
  const double dt = s.full_search(x);
  return s.finish(dt, search);
}

}  // namespace scanpipe
