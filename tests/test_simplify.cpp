// The k-means simplification: each test asserts a property the paper claims.
#include <gtest/gtest.h>
#include <fmt/format.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <map>
#include <numbers>
#include <set>
#include <string>

#ifdef _OPENMP
#include <omp.h>
#endif

#include "core/io.hpp"
#include "core/kdtree.hpp"
#include "core/random.hpp"
#include "core/sampling.hpp"
#include "simplify/cube_grid.hpp"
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
// A result's kept points by their initial cluster (diagnostics.cluster_of_kept).
std::map<std::uint32_t, std::vector<std::uint32_t>> kept_by_cluster(const SimplifyResult& r) {
  std::map<std::uint32_t, std::vector<std::uint32_t>> by;
  for (std::size_t i = 0; i < r.kept.size(); ++i) by[r.diagnostics.cluster_of_kept[i]].push_back(r.kept[i]);
  return by;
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
  std::size_t refined = 0;
  for (const auto& [k, pts] : kept_by_cluster(r)) {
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
  for (const auto& [k, pts] : kept_by_cluster(cov)) {
    if (cov.diagnostics.depth[k] <= 2) continue;
    for (std::size_t a = 0; a < pts.size(); ++a)
      for (std::size_t b = a + 1; b < pts.size(); ++b)
        EXPECT_GT((c.positions[pts[a]] - c.positions[pts[b]]).norm(), o.coverage_spacing * o.space_interval);
  }
  EXPECT_GT(cov.kept.size(), r.kept.size());
}

// The default mode refines clusters subdivided twice (refine_min_depth 2): their kept
// leaves lie coverage_spacing DT apart, where the paper's depth > 2 keeps them all; a
// cluster split once (across an edge) keeps both faces' points in either mode.
TEST(Simplify, DefaultRefinementThinsClustersSplitTwiceAndKeepsBothSidesOfOneSplit) {
  const PointCloud& c = fandisk();
  const SimplifyOptions o = default_options(0.04, 0.3);
  ASSERT_EQ(o.refine_min_depth, 2);
  ASSERT_EQ(paper_options(0.04, 0.3).refine_min_depth, 3);
  // The closest pair of kept points among the clusters of exactly depth 2, and the
  // fewest kept in a cluster of depth 1.
  auto closest_at_depth_two = [&](const SimplifyResult& r, std::size_t& fewest_at_one) {
    double closest = std::numeric_limits<double>::infinity();
    fewest_at_one = std::numeric_limits<std::size_t>::max();
    for (const auto& [k, pts] : kept_by_cluster(r)) {
      if (r.diagnostics.depth[k] == 1) fewest_at_one = std::min(fewest_at_one, pts.size());
      if (r.diagnostics.depth[k] != 2) continue;
      for (std::size_t a = 0; a < pts.size(); ++a)
        for (std::size_t b = a + 1; b < pts.size(); ++b) closest = std::min(closest, (c.positions[pts[a]] - c.positions[pts[b]]).norm());
    }
    return closest;
  };
  const SimplifyResult r = simplify_kmeans(c, o);
  std::size_t fewest = 0;
  EXPECT_GT(closest_at_depth_two(r, fewest), o.coverage_spacing * o.space_interval);
  EXPECT_GE(fewest, 2u);
  SimplifyOptions deeper = o;
  deeper.refine_min_depth = 3;
  const SimplifyResult whole = simplify_kmeans(c, deeper);
  EXPECT_LT(closest_at_depth_two(whole, fewest), o.coverage_spacing * o.space_interval);  // the thinning had work to do
  EXPECT_GE(fewest, 2u);
  EXPECT_GT(whole.kept.size(), r.kept.size());
  EXPECT_LT(r.stats.refined_clusters, r.stats.initial_centroids);
  EXPECT_GT(r.stats.refined_clusters, whole.stats.refined_clusters);
}

// The graded coverage spacing (an option): on a sphere every cluster's normals spread by
// about DT over the radius, so its leaves are spaced DT (NT / theta)^0.5, between the
// fixed spacing's floor (more points) and DT (fewer), and never nearer than the floor.
TEST(Simplify, GradedCoverageSpacesLeavesByTheirNormalsSpread) {
  PointCloud c;
  const int n = 20000;
  for (int i = 0; i < n; ++i) {  // a Fibonacci sphere of radius 1, normals outward
    const double z = 1 - (2 * i + 1.0) / n, r = std::sqrt(1 - z * z), phi = i * std::numbers::pi * (3 - std::sqrt(5.0));
    c.positions.emplace_back(r * std::cos(phi), r * std::sin(phi), z);
    c.normals.push_back(c.positions.back());
  }
  SimplifyOptions graded = default_options(0.6, 0.3);
  graded.coverage_grading = 0.5;
  graded.coverage_spacing = 0.4;
  SimplifyOptions floor = graded, one = graded;
  floor.coverage_grading = 0;  // coverage_spacing DT throughout
  one.coverage_grading = 0;
  one.coverage_spacing = 0.999;
  const SimplifyResult g = simplify_kmeans(c, graded), f = simplify_kmeans(c, floor), o = simplify_kmeans(c, one);
  ASSERT_GT(g.stats.refined_clusters, 0u);
  EXPECT_LT(g.kept.size(), f.kept.size());
  EXPECT_GT(g.kept.size(), o.kept.size());
  for (const auto& [k, pts] : kept_by_cluster(g)) {
    if (g.diagnostics.depth[k] < graded.refine_min_depth) continue;
    for (std::size_t a = 0; a < pts.size(); ++a)
      for (std::size_t b = a + 1; b < pts.size(); ++b)
        EXPECT_GT((c.positions[pts[a]] - c.positions[pts[b]]).norm(), graded.coverage_spacing * graded.space_interval);
  }
  SimplifyOptions bad = graded;
  bad.coverage_grading = -1;
  expect_error([&] { simplify_kmeans(c, bad); }, {"coverage_grading", "[0, 4]"});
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

// The count fill on a known answer: an 11 x 11 grid on the unit square in one cube (DT 2),
// so one cluster whose kept point is the centre. The members farthest from the kept set
// are the corners, in position order, then the edge midpoints.
TEST(Simplify, CountFillAddsTheMembersFarthestFromTheKeptPoints) {
  PointCloud c;
  for (int i = 0; i <= 10; ++i)
    for (int j = 0; j <= 10; ++j) {
      c.positions.emplace_back(i / 10.0, j / 10.0, 0);
      c.normals.emplace_back(0, 0, 1);
    }
  SimplifyOptions o = default_options(2.0, 0.3);
  o.boundary = BoundaryMode::None;
  const auto kept_positions = [&](std::size_t count) {
    const SimplifyResult r = simplify_kmeans_filled(c, o, count);
    EXPECT_EQ(r.stats.filled, count - 1);
    EXPECT_EQ(r.stats.kept, r.kept.size());
    std::set<std::array<double, 2>> at;
    for (auto i : r.kept) at.insert({c.positions[i].x(), c.positions[i].y()});
    return at;
  };
  const SimplifyResult run = simplify_kmeans(c, o);
  ASSERT_EQ(run.kept.size(), 1u);
  EXPECT_EQ(c.positions[run.kept[0]], Eigen::Vector3d(0.5, 0.5, 0));
  using At = std::set<std::array<double, 2>>;
  EXPECT_EQ(kept_positions(2), (At{{0.5, 0.5}, {0, 0}}));
  EXPECT_EQ(kept_positions(3), (At{{0.5, 0.5}, {0, 0}, {0, 1}}));
  EXPECT_EQ(kept_positions(5), (At{{0.5, 0.5}, {0, 0}, {0, 1}, {1, 0}, {1, 1}}));
  EXPECT_EQ(kept_positions(6), (At{{0.5, 0.5}, {0, 0}, {0, 1}, {1, 0}, {1, 1}, {0, 0.5}}));
  // Asking for no more than the run keeps adds nothing.
  EXPECT_EQ(simplify_kmeans_filled(c, o, 1).kept, run.kept);
  EXPECT_EQ(simplify_kmeans_filled(c, o, 1).stats.filled, 0u);
}

// The count fill's removal on a known answer: two right-angle corners far apart, each one
// initial cluster split once into its two faces, a kept point on each face at the
// crease. Corner A's pair lies 0.014 apart, corner B's 0.042: the first point removed is
// the later of A's pair, the second one of B's, and no cluster loses its last point.
TEST(Simplify, CountFillRemovesFromTheClosestPairAndKeepsEveryCluster) {
  PointCloud c;
  const auto corner = [&](double x0, double gap) {
    for (int i = 0; i < 20; ++i)
      for (int j = 0; j < 20; ++j) {
        c.positions.emplace_back(x0 + gap + i * 0.05, j * 0.05, 0);  // floor, normal +z
        c.normals.emplace_back(0, 0, 1);
        c.positions.emplace_back(x0, j * 0.05, gap + i * 0.05);  // wall, normal +x
        c.normals.emplace_back(1, 0, 0);
      }
  };
  corner(0, 0.01);
  corner(100, 0.03);
  SimplifyOptions o = default_options(5.0, 0.3);
  o.boundary = BoundaryMode::None;
  const SimplifyResult run = simplify_kmeans(c, o);
  ASSERT_EQ(run.stats.initial_centroids, 2u);
  ASSERT_EQ(run.kept.size(), 4u);
  ASSERT_NEAR((c.positions[run.kept[0]] - c.positions[run.kept[1]]).norm(), 0.01 * std::sqrt(2.0), 1e-12);  // A's pair
  const auto on_a = [&](const SimplifyResult& r) {
    return std::count_if(r.kept.begin(), r.kept.end(), [&](std::uint32_t i) { return c.positions[i].x() < 50; });
  };
  const SimplifyResult three = simplify_kmeans_filled(c, o, 3);
  EXPECT_EQ(three.stats.trimmed, 1u);
  EXPECT_EQ(three.stats.filled, 0u);
  EXPECT_EQ(three.kept, (std::vector<std::uint32_t>{run.kept[0], run.kept[2], run.kept[3]}));
  const SimplifyResult two = simplify_kmeans_filled(c, o, 2);
  EXPECT_EQ(two.kept.size(), 2u);
  EXPECT_EQ(on_a(two), 1);
  const SimplifyResult one = simplify_kmeans_filled(c, o, 1);  // each cluster keeps a point
  EXPECT_EQ(one.stats.trimmed, 2u);
  EXPECT_EQ(one.kept, two.kept);
  EXPECT_EQ(one.stats.kept, one.kept.size());
}

// With the count fill the search accepts its first full run when it keeps a little less
// or a little more than the target, and lands on the target exactly; paper mode (no fill)
// needs more runs.
TEST(Simplify, CountFillLandsOnTheTargetAfterOneFullRun) {
  const PointCloud& c = fandisk();
  for (const std::size_t target : {10357u, 3107u}) {
    SCOPED_TRACE(target);
    TargetSearch s;
    const SimplifyResult r = simplify_kmeans_to_count(c, default_options(0, 0.3), target, 0.01, &s);
    EXPECT_EQ(s.evaluations, 2);  // the block sample, then one full run
    EXPECT_LE(static_cast<double>(r.stats.filled), SimplifyOptions{}.count_fill * static_cast<double>(target));
    EXPECT_LE(static_cast<double>(r.stats.trimmed), SimplifyOptions{}.count_fill / 3 * static_cast<double>(target));
    EXPECT_EQ(r.kept.size(), target);
    EXPECT_TRUE(std::is_sorted(r.kept.begin(), r.kept.end()));
    EXPECT_EQ(std::adjacent_find(r.kept.begin(), r.kept.end()), r.kept.end());  // no point twice
  }
  SimplifyOptions bad = default_options(0, 0.3);
  bad.count_fill = 1;
  expect_error([&] { simplify_kmeans_to_count(c, bad, 3107); }, {"count_fill", "[0, 1)"});
}

// The sample that measures rho is a quarter of the cloud's blocks at full density. On the
// first two clouds the sample of every 4th point thinned each cluster and put rho 10-12%
// low, so the first full run kept too many and a second was needed; on the small bunny,
// blocks of 4 x 4 x 4 cubes were too few (about 40 in the sample). The sample of 2 x 2 x 2
// blocks lands the first full run in the fill's range on all four; on the small bunny at
// 5% that run keeps 6.5% too many, and the fill removes them.
TEST(Simplify, TheBlockSampleLandsTheFirstFullRunOnOrganicClouds) {
  struct Case {
    const char* mesh;
    std::size_t points;
    double share;
  };
  for (const auto& [mesh, points, share] : {Case{"meshes/bunny00.off", 150000, 0.075}, Case{"meshes/camel.off", 150000, 0.10},
                                            Case{"meshes/bunny00.off", 34834, 0.10}, Case{"meshes/bunny00.off", 34834, 0.05}}) {
    SCOPED_TRACE(mesh);
    const PointCloud c = sample_mesh(read_mesh(data_file(mesh)), {points, 1, 0.0});
    const auto target = static_cast<std::size_t>(share * static_cast<double>(c.size()));
    TargetSearch s;
    const SimplifyResult r = simplify_kmeans_to_count(c, SimplifyOptions{}, target, 0.01, &s);
    EXPECT_EQ(s.evaluations, 2);  // the sample, then one full run
    EXPECT_EQ(r.kept.size(), target);
    EXPECT_LT(static_cast<double>(r.stats.filled), SimplifyOptions{}.count_fill * static_cast<double>(target));
  }
}

TEST(Simplify, TargetSearchNamesEachRunAndItsSteps) {
  // A search on millions of points takes a minute: its progress says which run and step.
  std::vector<std::pair<std::string, double>> seen;
  TargetSearch s;
  simplify_kmeans_to_count(fandisk(), default_options(0, 0.3), 3107, 0.01, &s,
                           [&](std::string_view step, double f) { seen.emplace_back(step, f); });
  ASSERT_GE(s.evaluations, 2);  // the block sample first, then full runs
  auto has = [&](const std::string& text) {
    return std::any_of(seen.begin(), seen.end(), [&](const auto& e) { return e.first == text; });
  };
  // Run 1 is the sample: a quarter of the cloud's blocks, so about a quarter of its points.
  const auto first = std::find_if(seen.begin(), seen.end(), [](const auto& e) { return e.first.starts_with("target search, run 1 ("); });
  ASSERT_NE(first, seen.end());
  EXPECT_TRUE(first->first.ends_with("): initialization")) << first->first;
  const double sampled = std::stod(first->first.substr(std::string("target search, run 1 (").size()));
  EXPECT_GT(sampled, 0.15 * 103570);
  EXPECT_LT(sampled, 0.40 * 103570);
  EXPECT_TRUE(has("target search, run 2 (103570 points): subdivision"));
  EXPECT_EQ(seen.back(), (std::pair<std::string, double>{"target search", 1.0}));
  for (std::size_t i = 1; i < seen.size(); ++i) EXPECT_GE(seen[i].second, seen[i - 1].second) << seen[i].first;
}

// A large cloud's sample is thinner than a quarter: one block in 16 when that still holds
// 2,048 cubes. On 1.2 M points of fandisk at 10% the first guess has about 80,000 cubes,
// so the sample run is about a sixteenth of the points; the full run that follows still
// lands in the fill's range, and the search (whose cube counts run on both threads)
// gives the same points on one thread as on two.
TEST(Simplify, ALargeCloudsSampleIsASixteenthAndTheSearchDoesNotDependOnThreads) {
  const PointCloud c = sample_mesh(read_mesh(data_file("meshes/fandisk.off")), {1200000, 3, 0.0});
  const std::size_t target = c.size() / 10;
  std::vector<std::string> runs;
  const auto search = [&](int threads) {
#ifdef _OPENMP
    omp_set_num_threads(threads);
#endif
    runs.clear();
    TargetSearch s;
    SimplifyResult r = simplify_kmeans_to_count(c, SimplifyOptions{}, target, 0.01, &s, [&](std::string_view step, double) {
      if (step.starts_with("target search, run ") && step.ends_with(": initialization")) runs.emplace_back(step);
    });
    EXPECT_EQ(s.evaluations, 2);  // the sample, then one full run
    return r;
  };
  const SimplifyResult one = search(1);
  const SimplifyResult two = search(2);
  EXPECT_EQ(one.kept, two.kept);
  EXPECT_EQ(two.kept.size(), target);
  ASSERT_EQ(runs.size(), 2u);
  const double sampled = std::stod(runs[0].substr(std::string("target search, run 1 (").size()));
  EXPECT_GT(sampled, 0.03 * static_cast<double>(c.size())) << runs[0];
  EXPECT_LT(sampled, 0.10 * static_cast<double>(c.size()));
  EXPECT_EQ(runs[1], fmt::format("target search, run 2 ({} points): initialization", c.size()));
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

TEST(Simplify, DefaultOptionsAreTheDefaultModeAndPaperOptionsThePapers) {
  const SimplifyOptions d{}, m = default_options(0.03, 0.3), p = paper_options(0.03, 0.3);
  EXPECT_EQ(d.init, m.init);
  EXPECT_EQ(d.boundary, m.boundary);
  EXPECT_EQ(d.refine, m.refine);
  EXPECT_EQ(d.exact_deviation_limit, m.exact_deviation_limit);
  EXPECT_DOUBLE_EQ(d.normal_tolerance, 0.3);  // inside the paper's recommended 0.2-0.4
  EXPECT_EQ(p.init, InitMode::Marking);
  EXPECT_EQ(p.boundary, BoundaryMode::Paper);
  EXPECT_EQ(p.refine, RefineMode::Paper);
  EXPECT_EQ(p.exact_deviation_limit, 16384u);
  // Same run either way.
  SimplifyOptions braced{};
  braced.space_interval = 0.03;
  EXPECT_EQ(simplify_kmeans(fandisk(), braced).kept, simplify_kmeans(fandisk(), m).kept);
}

// Eqs. 11-13 on a hand-built cluster: centroids to the right, above and to the left of
// the centre (none below: the border), D_C = 1. The member below the centre, (0, -0.5),
// lies 1.118, 1.5 and 1.118 from them: D_M = 1.2454, the largest; the other member
// (0.2, 0.1) has D_M = 0.977. The split fires when alpha D_C < 1.2454.
TEST(Simplify, TheBoundarySplitOfEquations11To13OnAHandBuiltCluster) {
  const std::vector<Eigen::Vector3d> pts{{0, 0, 0}, {0, -0.5, 0}, {0.2, 0.1, 0}};
  const std::vector<Eigen::Vector3d> centroids{{1, 0, 0}, {0, 1, 0}, {-1, 0, 0}};
  const std::vector<std::uint32_t> part{0, 1, 2};
  EXPECT_EQ(boundary_split_member(pts, pts[0], part, centroids, 7.0 / 6.0), 1u);
  EXPECT_EQ(boundary_split_member(pts, pts[0], part, centroids, 1.24), 1u);
  EXPECT_EQ(boundary_split_member(pts, pts[0], part, centroids, 1.25), UINT32_MAX);
  EXPECT_EQ(boundary_split_member(pts, pts[0], part, {}, 7.0 / 6.0), UINT32_MAX);  // no neighbours: no D_C
}

// Alpha, the neighbour count, the angle gap and the repeated split each move the result
// the way their definition says, on the flat square (whose border is known).
TEST(Simplify, BoundaryKnobsMoveTheResultTheWayTheyShould) {
  const PointCloud c = flat_square(120);
  const auto run = [&](auto set) {
    SimplifyOptions o = paper_options(0.05, 0.3);
    set(o);
    return simplify_kmeans(c, o).stats;
  };
  // Eq. 13: a larger alpha asks more of a split.
  const auto low = run([](SimplifyOptions& o) { o.alpha = 1.0; });
  const auto high = run([](SimplifyOptions& o) { o.alpha = 1.5; });
  EXPECT_GT(low.boundary_splits, high.boundary_splits);
  EXPECT_EQ(low.boundary_clusters, high.boundary_clusters);  // detection does not use alpha
  // Paper detector: a cluster is boundary with fewer than min_neighbours centroids near.
  const auto few = run([](SimplifyOptions& o) { o.min_neighbours = 3; });
  const auto many = run([](SimplifyOptions& o) { o.min_neighbours = 9; });
  EXPECT_LT(few.boundary_clusters, many.boundary_clusters);
  // Angle detector: a wider gap required finds fewer boundary clusters.
  const auto narrow = run([](SimplifyOptions& o) { o.boundary = BoundaryMode::Angle; o.angle_gap = std::numbers::pi / 3; });
  const auto wide = run([](SimplifyOptions& o) { o.boundary = BoundaryMode::Angle; o.angle_gap = 0.9 * std::numbers::pi; });
  EXPECT_GT(narrow.boundary_clusters, wide.boundary_clusters);
  // Repeating the split while Eq. 13 holds splits more often (with alpha 0.8 the new
  // cluster by the border is often still far from its neighbours).
  const auto once = run([](SimplifyOptions& o) { o.alpha = 0.8; });
  const auto again = run([](SimplifyOptions& o) { o.alpha = 0.8; o.repeat_boundary_split = true; });
  EXPECT_GT(again.boundary_splits, once.boundary_splits);
  EXPECT_EQ(again.boundary_clusters, once.boundary_clusters);
}

// Two faces at a right angle in one cluster (DT wider than the part): the exact pairwise
// test and the farther-normal sweeps (clusters beyond exact_deviation_limit) both split it
// into exactly its two faces.
TEST(Simplify, ExactAndSweptDeviationSplitARightAngleIntoItsFaces) {
  PointCloud c;
  for (int i = 0; i < 20; ++i)
    for (int j = 0; j < 20; ++j) {
      c.positions.emplace_back(0.01 + i * 0.05, j * 0.05, 0);  // floor, normal +z
      c.normals.emplace_back(0, 0, 1);
      c.positions.emplace_back(0, j * 0.05, 0.01 + i * 0.05);  // wall, normal +x
      c.normals.emplace_back(1, 0, 0);
    }
  for (const std::size_t limit : {std::size_t{0}, std::size_t{1}}) {
    SCOPED_TRACE(limit ? "sweeps" : "exact");
    SimplifyOptions o = paper_options(5.0, 0.3);
    o.init = InitMode::Grid;
    o.refine_min_depth = 99;  // keep every leaf
    o.exact_deviation_limit = limit;
    const SimplifyResult r = simplify_kmeans(c, o);
    ASSERT_EQ(r.stats.initial_centroids, 1u);
    EXPECT_EQ(r.stats.leaves, 2u);
    ASSERT_EQ(r.kept.size(), 2u);
    EXPECT_NE(c.normals[r.kept[0]].dot(c.normals[r.kept[1]]), 1.0);  // one per face
  }
}

TEST(Simplify, NormalsThatAreNotOrientedConsistentlyAreRefused) {
  PointCloud c = fandisk();
  PointCloud flipped_all = c;
  for (auto& n : flipped_all.normals) n = -n;  // consistent the other way: fine
  EXPECT_NO_THROW(simplify_kmeans(flipped_all, default_options(0.03, 0.3)));
  Random rng(5);
  for (auto& n : c.normals)
    if (rng.uniform() < 0.5) n = -n;  // unoriented, as a plain PCA leaves them
  expect_error([&] { simplify_kmeans(c, default_options(0.03, 0.3)); }, {"normals", "not oriented consistently"});
}

// The grid start keys cells by 21 bits an axis: a space interval that needs more is
// refused by name, never folded onto other cells; within the limit, three points in
// three cells are three centroids.
TEST(Simplify, GridKeysHaveNoLimitPerAxisAndRefuseOver2To62Cubes) {
  // Dense keys: 20 million cubes along one axis are fine (21 bits an axis would not be).
  PointCloud c;
  c.positions = {{0, 0, 0}, {1, 0, 0}, {2, 0, 0}};
  c.normals.assign(3, Eigen::Vector3d(0, 0, 1));
  EXPECT_EQ(simplify_kmeans(c, default_options(0.5, 0.3)).stats.initial_centroids, 3u);
  EXPECT_EQ(simplify_kmeans(c, default_options(1e-7, 0.3)).stats.initial_centroids, 3u);
  // Spread over three axes, the same DT asks for 8e21 cubes.
  c.positions = {{0, 0, 0}, {2, 0, 0}, {0, 2, 0}, {0, 0, 2}};
  c.normals.assign(4, Eigen::Vector3d(0, 0, 1));
  EXPECT_EQ(simplify_kmeans(c, default_options(1e-5, 0.3)).stats.initial_centroids, 4u);  // 8e15 cubes
  expect_error([&] { simplify_kmeans(c, default_options(1e-7, 0.3)); }, {"interval", "2^62 cubes"});
}

// A point's cube is clamped, then truncated (no floor call): it must be the cube that
// floor and a clamp give, at the grid's faces, beyond them, and exactly on cube borders.
TEST(Simplify, CubeCellIsTheFlooredCubeClampedToTheGrid) {
  const BoundingBox box{{0, 0, 0}, {1, 2, 3}};
  const detail::CubeGrid g = detail::cube_grid(box, 0.25);
  ASSERT_EQ(g.nx, 5u);
  ASSERT_EQ(g.nz, 13u);
  const auto reference = [&](double v, int axis, std::uint64_t cubes) {
    return static_cast<std::uint64_t>(std::clamp(std::floor((v - g.origin[axis]) / g.side), 0.0, double(cubes - 1)));
  };
  Random rng(5);
  std::vector<Eigen::Vector3d> pts;
  for (int i = 0; i < 2000; ++i) pts.emplace_back(rng.uniform() * 3 - 1, rng.uniform() * 4 - 1, rng.uniform() * 5 - 1);
  for (int k = -8; k <= 24; ++k) pts.emplace_back(g.origin + Eigen::Vector3d::Constant(k * g.side));  // on the borders
  for (const auto& p : pts) {
    const auto cell = detail::cube_cell(p, g);
    ASSERT_EQ(cell[0], reference(p.x(), 0, g.nx)) << p.transpose();
    ASSERT_EQ(cell[1], reference(p.y(), 1, g.ny)) << p.transpose();
    ASSERT_EQ(cell[2], reference(p.z(), 2, g.nz)) << p.transpose();
    EXPECT_EQ(detail::cube_key(p, g), g.key(cell[0], cell[1], cell[2]));
  }
}

// Section 3.3 on a hand-built cluster: two flat faces meeting at a right angle, so every
// pair across the edge realizes the largest normal deviation. The split is seeded by the
// closest of those pairs (the two points either side of the edge), not by the first in
// member order, and each half, flat, is a leaf that a cluster split once keeps.
TEST(Simplify, TheSplitIsSeededByTheClosestPairAcrossTheEdge) {
  PointCloud c;
  for (const double x : {-3.0, -2.0, -1.0}) {  // face A, normal +z
    c.positions.emplace_back(x, 0, 0);
    c.normals.emplace_back(0, 0, 1);
  }
  for (const double x : {0.5, 1.5, 2.5}) {  // face B, normal +x
    c.positions.emplace_back(x, 0, 0);
    c.normals.emplace_back(1, 0, 0);
  }
  SimplifyOptions o = default_options(100, 0.3);  // one cube holds every point
  o.boundary = BoundaryMode::None;
  const SimplifyResult r = simplify_kmeans(c, o);
  EXPECT_EQ(r.stats.initial_centroids, 1u);
  EXPECT_EQ(r.stats.leaves, 2u);
  EXPECT_EQ(r.kept, (std::vector<std::uint32_t>{2, 3}));  // x = -1 and x = 0.5
}
