// The k-d tree against brute force.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <cstdint>

#include "core/error.hpp"
#include "core/kdtree.hpp"

using namespace scanpipe;

namespace {
std::vector<Eigen::Vector3d> random_points(std::size_t n, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-1, 1);
  std::vector<Eigen::Vector3d> p(n);
  for (auto& x : p) x = {u(rng), u(rng), u(rng)};
  return p;
}
}  // namespace

TEST(KdTree, KnnMatchesBruteForce) {
  const auto pts = random_points(3000, 1);
  const auto queries = random_points(100, 2);
  const KdTree tree(pts);
  const std::size_t k = 12;
  std::vector<std::uint32_t> idx(k);
  std::vector<double> d(k);
  for (const auto& q : queries) {
    ASSERT_EQ(tree.knn(q, k, idx.data(), d.data()), k);
    std::vector<double> all;
    for (const auto& p : pts) all.push_back((p - q).squaredNorm());
    std::sort(all.begin(), all.end());
    for (std::size_t j = 0; j < k; ++j) {
      EXPECT_DOUBLE_EQ(d[j], all[j]);
      EXPECT_DOUBLE_EQ((pts[idx[j]] - q).squaredNorm(), all[j]);
    }
  }
}

// The bounded nearest: the same point as knn() when it lies within the bound (at the
// bound exactly included), and none beyond it.
TEST(KdTree, NearestWithinIsTheNearestOrNone) {
  const auto pts = random_points(3000, 7);
  const KdTree tree(pts);
  std::size_t found = 0, none = 0;
  for (const auto& q : random_points(400, 8)) {
    const Eigen::Vector3d far = 1.3 * q;  // some queries outside the cube
    for (const Eigen::Vector3d& x : {q, far}) {
      std::uint32_t nearest;
      double d2;
      ASSERT_EQ(tree.knn(x, 1, &nearest, &d2), 1u);
      for (const double bound : {0.02, 0.05, 0.1, std::sqrt(d2)}) {
        std::uint32_t i = 12345;
        double e2 = -1;
        const bool within = tree.nearest_within(x, bound, i, e2);
        EXPECT_EQ(within, d2 <= bound * bound) << "bound " << bound << ", nearest at " << std::sqrt(d2);
        if (within) {
          EXPECT_EQ(i, nearest);
          EXPECT_DOUBLE_EQ(e2, d2);
          ++found;
        } else {
          ++none;
        }
      }
    }
  }
  EXPECT_GT(found, 400u);
  EXPECT_GT(none, 400u);
  std::uint32_t i;
  double d2;
  EXPECT_FALSE(KdTree(std::vector<Eigen::Vector3d>{}).nearest_within({0, 0, 0}, 1, i, d2));
}

// k nearest within a bound: knn()'s first k, cut at the bound.
TEST(KdTree, KnnWithinIsKnnCutAtTheBound) {
  const auto pts = random_points(2000, 9);
  const KdTree tree(pts);
  for (const auto& q : random_points(200, 10)) {
    std::uint32_t all[3], within[3];
    double d_all[3], d_within[3];
    ASSERT_EQ(tree.knn(q, 3, all, d_all), 3u);
    const double bound = 0.08;
    const std::size_t n = tree.knn_within(q, 3, bound, within, d_within);
    std::size_t expected = 0;
    while (expected < 3 && d_all[expected] <= bound * bound) ++expected;
    ASSERT_EQ(n, expected);
    for (std::size_t j = 0; j < n; ++j) {
      EXPECT_EQ(within[j], all[j]);
      EXPECT_DOUBLE_EQ(d_within[j], d_all[j]);
    }
  }
}

// A tracked nearest (a query moving by small steps, searched again only when its nearest
// may have changed) gives the brute-force nearest within the distance at every step, and
// skips most searches.
TEST(KdTree, TrackedNearestIsExactAndSkipsSearches) {
  const auto pts = random_points(4000, 11);
  const KdTree tree(pts);
  std::mt19937 rng(12);
  std::normal_distribution<double> step(0, 0.002);
  std::size_t agree = 0, steps = 0, searches = 0;
  for (const auto& start : random_points(50, 13)) {
    TrackedNearest t;
    Eigen::Vector3d q = start;
    for (int s = 0; s < 60; ++s, ++steps) {
      q += Eigen::Vector3d(step(rng), step(rng), step(rng));
      const Eigen::Vector3f before = t.searched_at;
      std::uint32_t got = 0;
      const bool found = nearest_within(tree, q, 0.1, 0.15, t, got);
      searches += !(t.searched_at == before);
      std::size_t best = 0;
      for (std::size_t i = 1; i < pts.size(); ++i)
        if ((pts[i] - q).squaredNorm() < (pts[best] - q).squaredNorm()) best = i;
      const bool within = (pts[best] - q).norm() <= 0.1;
      EXPECT_EQ(found, within);
      if (found && within) {
        EXPECT_EQ(got, best);
      }
      agree += found == within && (!found || got == best);
    }
  }
  EXPECT_EQ(agree, steps);
  EXPECT_LT(searches, steps / 2) << "most steps should reuse the last search";
}

TEST(KdTree, RadiusMatchesBruteForce) {
  const auto pts = random_points(3000, 3);
  const KdTree tree(pts);
  std::vector<std::pair<std::uint32_t, double>> hits;
  for (const auto& q : random_points(50, 4)) {
    tree.radius(q, 0.3, hits);
    std::vector<std::uint32_t> got, want;
    for (const auto& h : hits) got.push_back(h.first);
    for (std::size_t i = 0; i < pts.size(); ++i)
      if ((pts[i] - q).norm() < 0.3) want.push_back(static_cast<std::uint32_t>(i));
    std::sort(got.begin(), got.end());
    EXPECT_EQ(got, want);
    EXPECT_TRUE(std::is_sorted(hits.begin(), hits.end(), [](auto& a, auto& b) { return a.second < b.second; }));
  }
}

TEST(KdTree, OrderedQueriesAreTheSameNeighboursInTheTreesOrder) {
  const auto pts = random_points(3000, 5);
  const KdTree tree(pts);
  const auto ordered = tree.ordered_points();
  const auto order = tree.spatial_order();
  ASSERT_EQ(ordered.size(), pts.size());
  for (std::size_t k = 0; k < pts.size(); ++k) ASSERT_EQ(ordered[k], pts[order[k]]) << k;
  std::vector<std::pair<std::uint32_t, double>> a, b;
  for (const auto& q : random_points(50, 6)) {
    tree.radius(q, 0.3, a, false);
    tree.ordered_radius(q, 0.3, b, false);
    ASSERT_EQ(a.size(), b.size());
    ASSERT_FALSE(a.empty());
    for (std::size_t j = 0; j < a.size(); ++j) {
      EXPECT_EQ(order[b[j].first], a[j].first) << "the same hit, in the same place";
      EXPECT_EQ(a[j].second, b[j].second);
    }
  }
}

TEST(KdTree, BatchQueriesEqualSingleQueries) {
  const auto pts = random_points(5000, 5);
  const KdTree tree(pts);
  const Neighbours nb = knn_batch(tree, pts, 8);
  ASSERT_EQ(nb.count(), pts.size());
  std::vector<std::uint32_t> idx(8);
  std::vector<double> d(8);
  for (std::size_t i = 0; i < pts.size(); i += 97) {
    tree.knn(pts[i], 8, idx.data(), d.data());
    EXPECT_EQ(std::vector<std::uint32_t>(nb.of(i).begin(), nb.of(i).end()), idx);
    EXPECT_EQ(nb.of(i)[0], i);  // a point is its own nearest neighbour
  }
  const auto rows = radius_batch(tree, pts, 0.1);
  std::vector<std::pair<std::uint32_t, double>> hits;
  for (std::size_t i = 0; i < pts.size(); i += 211) {
    tree.radius(pts[i], 0.1, hits);
    EXPECT_EQ(rows[i].size(), hits.size());
  }
}

TEST(KdTree, FewerPointsThanK) {
  const std::vector<Eigen::Vector3d> pts{{0, 0, 0}, {1, 0, 0}};
  const KdTree tree(pts);
  std::uint32_t idx[5];
  double d[5];
  EXPECT_EQ(tree.knn({0.9, 0, 0}, 5, idx, d), 2u);
  EXPECT_EQ(idx[0], 1u);
  const Neighbours nb = knn_batch(tree, pts, 4);
  EXPECT_EQ(nb.of(0)[3], nb.of(0)[1]);  // padded with the last found
}

// A lazy tree is built on its first use only, once however many threads ask at the same
// time, and it is the tree over the same points (moving it keeps it).
TEST(KdTree, ALazyTreeIsBuiltOnceOnFirstUse) {
  const auto pts = random_points(5000, 11);
  LazyKdTree lazy(pts);
  EXPECT_FALSE(lazy.built());
  EXPECT_EQ(lazy.points().data(), pts.data());
  std::vector<const KdTree*> seen(64, nullptr);
#pragma omp parallel for schedule(static, 1)
  for (std::size_t k = 0; k < seen.size(); ++k) seen[k] = &lazy.tree();
  EXPECT_TRUE(lazy.built());
  for (const KdTree* t : seen) EXPECT_EQ(t, seen[0]);
  const LazyKdTree moved = std::move(lazy);
  EXPECT_EQ(&moved.tree(), seen[0]);
  const KdTree tree(pts);
  for (const auto& q : random_points(50, 12)) {
    std::uint32_t a = 0, b = 1;
    double da = 0, db = 1;
    ASSERT_TRUE(tree.nearest_within(q, 1.0, a, da));
    ASSERT_TRUE(moved.tree().nearest_within(q, 1.0, b, db));
    EXPECT_EQ(a, b);
    EXPECT_EQ(da, db);
  }
  EXPECT_THROW(LazyKdTree().tree(), Error) << "no points given";
}
