// The k-means simplification: each test asserts a property the paper claims.
#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <numbers>
#include <set>

#ifdef _OPENMP
#include <omp.h>
#endif

#include "core/io.hpp"
#include "core/kdtree.hpp"
#include "core/random.hpp"
#include "core/sampling.hpp"
#include "simplify/simplify.hpp"
#include "support.hpp"

using namespace scanpipe;
using namespace scanpipe::test;

namespace {
// A unit square in z = 0 on a jittered grid (spacing h), normals +z, in shuffled order
// so that marking mode does not follow the raster.
PointCloud flat_square(int n) {
  PointCloud c;
  Random rng(11);
  const double h = 1.0 / (n - 1);
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j) {
      double x = i * h, y = j * h;
      if (i > 0 && i < n - 1) x += (rng.uniform() - 0.5) * 0.3 * h;
      if (j > 0 && j < n - 1) y += (rng.uniform() - 0.5) * 0.3 * h;
      c.positions.emplace_back(x, y, 0);
      c.normals.emplace_back(0, 0, 1);
    }
  for (std::size_t i = c.size(); i-- > 1;) {
    const std::size_t j = static_cast<std::size_t>(rng.uniform() * static_cast<double>(i + 1));
    std::swap(c.positions[i], c.positions[j]);
  }
  return c;
}

const PointCloud& fandisk() {
  static const PointCloud c = sample_mesh(read_mesh(data_file("meshes/fandisk.off")), {103570, 1, 0.0});
  return c;
}

double border_distance(const Eigen::Vector3d& p) {
  return std::min({p.x(), p.y(), 1 - p.x(), 1 - p.y()});
}
}  // namespace

TEST(Simplify, FlatSquareNoSubdivisionAndBoundaryAlongTheBorder) {
  const PointCloud c = flat_square(150);
  const double dt = 0.05;
  for (bool paper : {false, true}) {
    SCOPED_TRACE(paper ? "paper mode" : "default mode");
    const SimplifyOptions o = paper ? paper_options(dt, 0.3) : default_options(dt, 0.3);
    const SimplifyResult r = simplify_kmeans(c, o);
    // Normals agree everywhere: no initial cluster is subdivided.
    EXPECT_EQ(r.stats.leaves, r.stats.clusters);
    EXPECT_EQ(r.stats.max_depth, 0);
    if (paper) continue;  // the count rule misfires in the interior (spec, last section)
    // A cluster is truly on the border when it holds a point of the border (members join
    // their nearest centroid, section 3.1).
    const auto& d = r.diagnostics;
    std::vector<Eigen::Vector3d> centroids;
    for (auto i : d.initial_centroids) centroids.push_back(c.positions[i]);
    const KdTree ctree(centroids);
    std::vector<char> touches(centroids.size(), 0);
    for (const auto& p : c.positions) {
      if (border_distance(p) > 1e-9) continue;
      std::uint32_t k;
      double d2;
      ctree.knn(p, 1, &k, &d2);
      touches[k] = 1;
    }
    std::size_t tp = 0, fp = 0, fn = 0;
    for (std::size_t k = 0; k < d.initial_centroids.size(); ++k) {
      const bool truth = touches[k];
      tp += truth && d.boundary[k];
      fp += !truth && d.boundary[k];
      fn += truth && !d.boundary[k];
    }
    const double precision = static_cast<double>(tp) / static_cast<double>(tp + fp);
    const double recall = static_cast<double>(tp) / static_cast<double>(tp + fn);
    EXPECT_GE(precision, 0.9) << tp << " true, " << fp << " false positives, " << fn << " missed";
    EXPECT_GE(recall, 0.9);
    // The border is not shrunk: every border point has a kept point within DT.
    std::vector<Eigen::Vector3d> kept;
    for (auto i : r.kept) kept.push_back(c.positions[i]);
    const KdTree tree(kept);
    double worst = 0;
    for (const auto& p : c.positions) {
      if (border_distance(p) > 1e-9) continue;
      std::uint32_t idx;
      double d2;
      tree.knn(p, 1, &idx, &d2);
      worst = std::max(worst, std::sqrt(d2));
    }
    EXPECT_LT(worst, dt);
  }
}

TEST(Simplify, DenserAtSharpEdgesThanOnFlatFaces) {
  const PointCloud& c = fandisk();
  const double dt = 0.03;
  // "At an edge": a point with a normal 30+ degrees away lies within DT/4. "Flat": no
  // normal within DT differs by more than 2 degrees.
  const KdTree tree(c.positions);
  std::vector<char> edge(c.size(), 0), flat(c.size(), 1);
  std::vector<std::pair<std::uint32_t, double>> hits;
  for (std::size_t i = 0; i < c.size(); ++i) {
    tree.radius(c.positions[i], dt, hits, false);
    for (const auto& h : hits) {
      const double dot = c.normals[i].dot(c.normals[h.first]);
      if (dot < std::cos(2 * std::numbers::pi / 180)) flat[i] = 0;
      if (dot < std::cos(30 * std::numbers::pi / 180) && h.second < dt * dt / 16) edge[i] = 1;
    }
  }
  for (bool paper : {false, true}) {
    SCOPED_TRACE(paper ? "paper mode" : "default mode");
    const SimplifyResult r = simplify_kmeans(c, paper ? paper_options(dt, 0.3) : default_options(dt, 0.3));
    double in_edge = 0, in_flat = 0, kept_edge = 0, kept_flat = 0;
    for (std::size_t i = 0; i < c.size(); ++i) {
      in_edge += edge[i];
      in_flat += flat[i];
    }
    for (auto i : r.kept) {
      kept_edge += edge[i];
      kept_flat += flat[i];
    }
    // Samples are uniform by area, so the kept share is a density per area.
    const double ratio = (kept_edge / in_edge) / (kept_flat / in_flat);
    // Paper mode's refinement keeps at most 4 leaves of a deep cluster, which caps its
    // density at edges; the default mode meets the 3x the issue asks for.
    EXPECT_GE(ratio, paper ? 2.0 : 3.0) << "edge " << kept_edge << "/" << in_edge << ", flat " << kept_flat << "/" << in_flat;
  }
}

TEST(Simplify, PaperRefinementKeepsAtMostFourLeavesDeltaDtApart) {
  const PointCloud& c = fandisk();
  SimplifyOptions o = paper_options(0.04, 0.2);
  const SimplifyResult r = simplify_kmeans(c, o);
  ASSERT_GT(r.stats.refined_clusters, 0u);
  std::map<std::uint32_t, std::vector<std::uint32_t>> by_cluster;
  for (std::size_t i = 0; i < r.kept.size(); ++i) by_cluster[r.diagnostics.cluster_of_kept[i]].push_back(r.kept[i]);
  std::size_t refined = 0;
  for (const auto& [k, pts] : by_cluster) {
    if (r.diagnostics.depth[k] <= 2) continue;
    ++refined;
    EXPECT_LE(pts.size(), 4u);
    for (std::size_t a = 0; a < pts.size(); ++a)
      for (std::size_t b = a + 1; b < pts.size(); ++b)
        EXPECT_GT((c.positions[pts[a]] - c.positions[pts[b]]).norm(), o.delta * o.space_interval);
  }
  EXPECT_EQ(refined, r.stats.refined_clusters);
  // The coverage refinement keeps Eq. 16 too (at its own spacing), without the cap of four.
  o.refine = RefineMode::Coverage;
  const SimplifyResult cov = simplify_kmeans(c, o);
  by_cluster.clear();
  for (std::size_t i = 0; i < cov.kept.size(); ++i) by_cluster[cov.diagnostics.cluster_of_kept[i]].push_back(cov.kept[i]);
  for (const auto& [k, pts] : by_cluster) {
    if (cov.diagnostics.depth[k] <= 2) continue;
    for (std::size_t a = 0; a < pts.size(); ++a)
      for (std::size_t b = a + 1; b < pts.size(); ++b)
        EXPECT_GT((c.positions[pts[a]] - c.positions[pts[b]]).norm(), o.coverage_spacing * o.space_interval);
  }
  EXPECT_GT(cov.kept.size(), r.kept.size());
}

TEST(Simplify, CountFallsAsIntervalOrToleranceGrows) {
  const PointCloud& c = fandisk();
  for (bool paper : {false, true}) {
    SCOPED_TRACE(paper ? "paper mode" : "default mode");
    auto count = [&](double dt, double nt) {
      return simplify_kmeans(c, paper ? paper_options(dt, nt) : default_options(dt, nt)).kept.size();
    };
    EXPECT_GT(count(0.02, 0.3), count(0.03, 0.3));
    EXPECT_GT(count(0.03, 0.3), count(0.05, 0.3));
    // Table 1's tolerances: the final count falls as NT grows.
    EXPECT_GE(count(0.03, 0.2), count(0.03, 0.4));
    EXPECT_GE(count(0.03, 0.4), count(0.03, 0.6));
    EXPECT_GE(count(0.03, 0.6), count(0.03, 0.8));
    EXPECT_GT(count(0.03, 0.2), count(0.03, 0.8));
  }
}

TEST(Simplify, TrueSubsetAndDeterministicWhateverTheThreadCount) {
  const PointCloud& c = fandisk();
  for (auto o : {paper_options(0.03, 0.25), default_options(0.03, 0.25)}) {
#ifdef _OPENMP
    omp_set_num_threads(1);
#endif
    const SimplifyResult one = simplify_kmeans(c, o);
#ifdef _OPENMP
    omp_set_num_threads(2);
#endif
    const SimplifyResult two = simplify_kmeans(c, o);
    const SimplifyResult again = simplify_kmeans(c, o);
    EXPECT_EQ(one.kept, two.kept);
    EXPECT_EQ(two.kept, again.kept);
    const std::set<std::uint32_t> unique(one.kept.begin(), one.kept.end());
    EXPECT_EQ(unique.size(), one.kept.size());
    ASSERT_FALSE(one.kept.empty());
    EXPECT_LT(one.kept.back(), c.size());
    EXPECT_LT(one.kept.size(), c.size() / 5);
  }
}

TEST(Simplify, MarkingModeFollowsInputOrderGridModeDoesNot) {
  PointCloud c = fandisk();
  PointCloud reversed = c;
  std::reverse(reversed.positions.begin(), reversed.positions.end());
  std::reverse(reversed.normals.begin(), reversed.normals.end());
  auto kept_points = [](const PointCloud& cloud, const SimplifyOptions& o) {
    std::set<std::array<double, 3>> s;
    for (auto i : simplify_kmeans(cloud, o).kept) s.insert({cloud.positions[i].x(), cloud.positions[i].y(), cloud.positions[i].z()});
    return s;
  };
  SimplifyOptions grid = default_options(0.03, 0.3);
  EXPECT_EQ(kept_points(c, grid), kept_points(reversed, grid));
  SimplifyOptions marking = paper_options(0.03, 0.3);
  EXPECT_NE(kept_points(c, marking), kept_points(reversed, marking));
}

TEST(Simplify, TargetCountWithinOnePercent) {
  const PointCloud& c = fandisk();
  for (auto o : {default_options(0, 0.3), paper_options(0, 0.3)}) {
    TargetSearch s;
    const SimplifyResult r = simplify_kmeans_to_count(c, o, 10357, 0.01, &s);
    EXPECT_NEAR(static_cast<double>(r.kept.size()), 10357.0, 103.57);
    EXPECT_GT(s.space_interval, 0);
  }
  expect_error([&] { simplify_kmeans_to_count(c, default_options(0, 0.3), c.size() + 1); }, {"target"});
}

TEST(Simplify, BadParametersAndInputs) {
  const PointCloud& c = fandisk();
  expect_error([&] { simplify_kmeans(c, default_options(0, 0.3)); }, {"interval", "positive"});
  expect_error([&] { simplify_kmeans(c, default_options(-1, 0.3)); }, {"interval"});
  expect_error([&] { simplify_kmeans(c, default_options(0.03, 0)); }, {"normal-tol", "(0, pi)"});
  expect_error([&] { simplify_kmeans(c, default_options(0.03, 3.2)); }, {"normal-tol"});
  expect_error([&] { simplify_kmeans(PointCloud{}, default_options(0.03, 0.3)); }, {"empty"});
  PointCloud no_normals = c;
  no_normals.normals.clear();
  expect_error([&] { simplify_kmeans(no_normals, default_options(0.03, 0.3)); }, {"no normals"});
  PointCloud long_normals = c;
  long_normals.normals[5] *= 2;
  expect_error([&] { simplify_kmeans(long_normals, default_options(0.03, 0.3)); }, {"point 5", "unit length"});
}
