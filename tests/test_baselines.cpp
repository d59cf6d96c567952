// Baseline simplifiers and denoising.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <set>

#include "core/io.hpp"
#include "core/kdtree.hpp"
#include "core/random.hpp"
#include "core/sampling.hpp"
#include "simplify/baselines.hpp"
#include "simplify/denoise.hpp"
#include "support.hpp"

using namespace scanpipe;
using namespace scanpipe::test;

namespace {
const PointCloud& fandisk() {
  static const PointCloud c = sample_mesh(read_mesh(data_file("meshes/fandisk.off")), {103570, 1, 0.0});
  return c;
}
PointCloud plane(std::size_t n, double noise, std::uint64_t seed) {
  PointCloud c;
  Random rng(seed);
  for (std::size_t i = 0; i < n; ++i) {
    c.positions.emplace_back(rng.uniform(), rng.uniform(), noise * rng.gaussian());
    c.normals.emplace_back(0, 0, 1);
  }
  return c;
}
void expect_subset(const std::vector<std::uint32_t>& idx, std::size_t n) {
  ASSERT_FALSE(idx.empty());
  EXPECT_TRUE(std::is_sorted(idx.begin(), idx.end()));
  EXPECT_EQ(std::set<std::uint32_t>(idx.begin(), idx.end()).size(), idx.size());
  EXPECT_LT(idx.back(), n);
}
}  // namespace

TEST(Baselines, VoxelGridKeepsOnePointPerOccupiedVoxel) {
  const PointCloud c = plane(20000, 0, 1);
  const auto idx = voxel_grid(c, 0.1);
  expect_subset(idx, c.size());
  EXPECT_EQ(idx.size(), 100u);  // a unit square in 0.1 voxels
  std::set<std::pair<int, int>> cells;
  for (auto i : idx) cells.insert({static_cast<int>(c.positions[i].x() / 0.1), static_cast<int>(c.positions[i].y() / 0.1)});
  EXPECT_EQ(cells.size(), 100u);
  expect_error([&] { voxel_grid(c, 0); }, {"voxel", "positive"});
}

TEST(Baselines, RandomSubsetIsExactAndSeeded) {
  const PointCloud c = plane(1000, 0, 2);
  const auto a = random_subset(c, 100, 5), b = random_subset(c, 100, 5), d = random_subset(c, 100, 6);
  expect_subset(a, c.size());
  EXPECT_EQ(a.size(), 100u);
  EXPECT_EQ(a, b);
  EXPECT_NE(a, d);
  expect_error([&] { random_subset(c, 1001); }, {"1001 points asked"});
}

TEST(Baselines, Grid3dSplitsOnlyWhereNormalsVary) {
  const PointCloud flat = plane(20000, 0, 3);
  EXPECT_EQ(grid3d_lee(flat, {0.1, 0.1, 8}).size(), voxel_grid(flat, 0.1).size());
  const PointCloud& f = fandisk();
  const auto lee = grid3d_lee(f, {0.05, 0.2, 8});
  const auto uniform = voxel_grid(f, 0.05);
  expect_subset(lee, f.size());
  EXPECT_GT(lee.size(), uniform.size() * 3 / 2);  // the edges of the fandisk split cells
}

TEST(Baselines, HierarchyBoundsClusterSize) {
  const PointCloud flat = plane(10000, 0, 4);
  const auto h = hierarchy_pauly(flat, {50, 0.1});
  expect_subset(h, flat.size());
  EXPECT_GE(h.size(), 10000u / 50);
  EXPECT_LE(h.size(), 10000u / 25 + 1);  // binary splits halve: clusters hold 25-50 points
}

TEST(Baselines, TargetCountsWithinOnePercent) {
  const PointCloud& f = fandisk();
  for (std::size_t target : {10357u, 3107u}) {
    EXPECT_NEAR(static_cast<double>(voxel_grid_to_count(f, target).size()), target, 0.01 * target);
    EXPECT_NEAR(static_cast<double>(grid3d_lee_to_count(f, target, {0, 0.3, 8}).size()), target, 0.01 * target);
    EXPECT_NEAR(static_cast<double>(hierarchy_pauly_to_count(f, target, {32, 0.1}).size()), target, 0.01 * target);
  }
}

TEST(Denoise, BilateralReducesNoiseAndKeepsEdges) {
  PointCloud c = plane(30000, 0.005, 7);
  auto rms = [](const PointCloud& p) {
    double s = 0;
    for (const auto& x : p.positions) s += x.z() * x.z();
    return std::sqrt(s / static_cast<double>(p.size()));
  };
  const double before = rms(c);
  bilateral_filter(c, {0.02, 0.01, 2});
  EXPECT_LT(rms(c), before / 2);
  // A sharp 90-degree edge: the two faces' points stay on their planes.
  PointCloud edge;
  Random rng(8);
  for (int i = 0; i < 20000; ++i) {
    const double u = rng.uniform(), v = rng.uniform();
    if (i % 2) {
      edge.positions.emplace_back(u, v, 0);
      edge.normals.emplace_back(0, 0, 1);
    } else {
      edge.positions.emplace_back(u, 0, -v);
      edge.normals.emplace_back(0, -1, 0);
    }
  }
  const PointCloud orig = edge;
  bilateral_filter(edge, {0.02, 0.002, 1});
  double moved = 0;
  for (std::size_t i = 0; i < edge.size(); ++i) moved = std::max(moved, (edge.positions[i] - orig.positions[i]).norm());
  EXPECT_LT(moved, 0.002);  // a clean edge is not rounded off
  PointCloud no_normals = plane(100, 0, 1);
  no_normals.normals.clear();
  expect_error([&] { bilateral_filter(no_normals, {0.1, 0.1, 1}); }, {"normals"});
  expect_error([&] { bilateral_filter(c, {0, 0.1, 1}); }, {"sigma_c"});
}

TEST(Denoise, BilateralOnThePixelGridFindsTheTreesNeighbours) {
  // An organized scan: a 200 x 160 pinhole camera (f = 500) looking at a noisy tilted
  // plane 100 units away, a block 5 units nearer over one corner (a depth jump), 5% of
  // the pixels empty. The pixel window must find what the k-d tree finds.
  PointCloud c;
  c.width = 200;
  c.height = 160;
  Random rng(4);
  const Eigen::Vector3d n = Eigen::Vector3d(0.2, 0, -1).normalized();  // toward the camera
  for (int v = 0; v < c.height; ++v)
    for (int u = 0; u < c.width; ++u) {
      if (rng.uniform() < 0.05) continue;
      const Eigen::Vector3d ray((u - 99.5) / 500, (v - 79.5) / 500, 1);
      double z = 100 / (1 - 0.2 * ray.x());  // on z = 100 + 0.2 x
      if (u > 120 && v > 90) z -= 5;
      c.positions.push_back(ray * z + 0.02 * rng.gaussian() * n);
      c.normals.push_back(n);
      c.pixels.emplace_back(u, v);
    }
  ASSERT_TRUE(c.organized());
  BilateralOptions b = default_bilateral(c);
  PointCloud by_tree = c, by_grid = c;
  b.use_grid = false;
  bilateral_filter(by_tree, b);
  b.use_grid = true;
  bilateral_filter(by_grid, b);
  double worst = 0, moved = 0;
  for (std::size_t i = 0; i < c.size(); ++i) {
    worst = std::max(worst, (by_tree.positions[i] - by_grid.positions[i]).norm());
    moved = std::max(moved, (by_tree.positions[i] - c.positions[i]).norm());
  }
  EXPECT_LT(worst, 1e-12);
  EXPECT_GT(moved, 0.01) << "the filter did move the points";
}

TEST(Denoise, BilateralProjectionFusesViewsAndIgnoresTheFarSide) {
  // Two noisy views of the plane z = 0 and, 4 mm-equivalents below, the far side of a thin
  // wall (normals down). Points of the first view, and an outlier, projected onto all three.
  PointCloud a = plane(30000, 0.005, 1), b = plane(30000, 0.005, 2), back = plane(30000, 0, 3);
  PointCloud reference = a;
  for (const PointCloud* c : {&b, &back})
    for (std::size_t i = 0; i < c->size(); ++i) {
      const bool far_side = c == &back;
      reference.positions.push_back(c->positions[i] - Eigen::Vector3d(0, 0, far_side ? 0.004 : 0));
      reference.normals.emplace_back(0, 0, far_side ? -1 : 1);
    }
  PointCloud points;
  for (std::size_t i = 0; i < 3000; ++i) {
    points.positions.push_back(a.positions[i]);
    points.normals.push_back(a.normals[i]);
  }
  points.positions.emplace_back(0.5, 0.5, 0.015);  // an outlier among good points, 3 sigma up
  points.normals.emplace_back(0, 0, 1);
  const auto z_stats = [&](double& mean, double& rms) {
    mean = rms = 0;
    for (std::size_t i = 0; i < 3000; ++i) mean += points.positions[i].z() / 3000, rms += points.positions[i].z() * points.positions[i].z() / 3000;
    rms = std::sqrt(rms);
  };
  double mean_before, rms_before, mean_after, rms_after;
  z_stats(mean_before, rms_before);
  const ProjectionReference indexed(reference, 0.02);
  EXPECT_EQ(indexed.size(), reference.size());
  bilateral_project(points, indexed, {0.01, 0.02, 1}, std::cos(std::numbers::pi / 4));
  z_stats(mean_after, rms_after);
  std::printf("z rms %.5f -> %.5f, mean %.5f -> %.5f, outlier at %.5f\n", rms_before, rms_after, mean_before, mean_after, points.positions[3000].z());
  EXPECT_LT(rms_after, rms_before / 2);
  EXPECT_LT(std::abs(mean_after), 0.0005) << "the far side (normals opposed) must not pull the points down";
  // Where it lands depends on its few dozen neighbours' noise (0.0048 and 0.0063 with two
  // compilers' draws of the same seed): at least half way is what must hold.
  EXPECT_LT(std::abs(points.positions[3000].z()), 0.0075) << "pulled at least half of the way onto the plane";
  expect_error([&] { bilateral_project(points, indexed, {0.011, 0.02, 1}, 0.7); }, {"sigma_c", "0.02", "0.022"});
  PointCloud bare = reference;
  bare.normals.clear();
  expect_error([&] { ProjectionReference(bare, 0.02); }, {"normals"});
  expect_error([&] { ProjectionReference(reference, 0); }, {"radius", "positive"});
  PointCloud no_normals = points;
  no_normals.normals.clear();
  expect_error([&] { bilateral_project(no_normals, indexed, {0.01, 0.02, 1}, 0.7); }, {"normals"});
}

// The projection's grid finds exactly the reference points within 2 sigma_c: each point
// moves as a brute-force sum over every reference point moves it, also for points outside
// the reference's box and a reference indexed wider than it needs.
TEST(Denoise, BilateralProjectionMatchesABruteForceSum) {
  const PointCloud& f = fandisk();
  PointCloud reference, points;
  Random rng(21);
  for (std::size_t i = 0; i < f.size(); i += 5) {
    reference.positions.push_back(f.positions[i] + 0.002 * Eigen::Vector3d(rng.gaussian(), rng.gaussian(), rng.gaussian()));
    reference.normals.push_back(f.normals[i]);
  }
  for (std::size_t i = 0; i < f.size(); i += 97) {
    points.positions.push_back(f.positions[i]);
    points.normals.push_back(f.normals[i]);
  }
  const BoundingBox box = bounding_box(reference.positions);
  points.positions.push_back(box.max + Eigen::Vector3d(0.004, 0, 0));  // outside the box, still within reach of its corner's points
  points.normals.emplace_back(1, 0, 0);
  const BilateralOptions o{0.006, 0.004, 1};
  const double cos_min = std::cos(std::numbers::pi / 4);
  for (const double radius : {0.012, 0.03}) {
    PointCloud moved = points;
    bilateral_project(moved, ProjectionReference(reference, radius), o, cos_min);
    double worst = 0, most = 0;
    for (std::size_t i = 0; i < points.size(); ++i) {
      const Eigen::Vector3d& p = points.positions[i];
      const Eigen::Vector3d& n = points.normals[i];
      double sum = 0, norm = 0;
      for (std::size_t j = 0; j < reference.size(); ++j) {
        const Eigen::Vector3d q = reference.positions[j] - p;
        if (q.squaredNorm() >= 4 * o.sigma_c * o.sigma_c || n.dot(reference.normals[j]) < cos_min) continue;
        const double h = n.dot(q), w = std::exp(-q.squaredNorm() / (2 * o.sigma_c * o.sigma_c) - h * h / (2 * o.sigma_s * o.sigma_s));
        sum += w * h, norm += w;
      }
      const Eigen::Vector3d expected = norm > 0 ? Eigen::Vector3d(p + n * (sum / norm)) : p;
      worst = std::max(worst, (moved.positions[i] - expected).norm());
      most = std::max(most, (moved.positions[i] - p).norm());
    }
    EXPECT_LT(worst, 1e-12) << "radius " << radius;
    EXPECT_GT(most, 0.001) << "the points did move";
  }
}

// The median spacing from its grid equals the nearest-neighbour median a k-d tree gives,
// on a sampled mesh, on close pairs, on a plane (no depth: the side from its face) and on a
// cloud whose samples are mostly farther from their neighbours than the grid's side.
TEST(Denoise, MedianSpacingIsTheTreesNearestNeighbourMedian) {
  const auto by_tree = [](const PointCloud& c) {
    const KdTree tree(c.positions);
    std::vector<double> d;
    std::uint32_t idx[2];
    double d2[2];
    for (std::size_t i = 0; i < c.size(); i += std::max<std::size_t>(1, c.size() / 2000))
      if (tree.knn(c.positions[i], 2, idx, d2) == 2) d.push_back(std::sqrt(d2[1]));
    std::nth_element(d.begin(), d.begin() + static_cast<long>(d.size() / 2), d.end());
    return d[d.size() / 2];
  };
  PointCloud clumps;  // pairs of points 1e-3 apart, the pairs spread over a unit cube
  Random rng(5);
  for (int i = 0; i < 3000; ++i) {
    const Eigen::Vector3d p(rng.uniform(), rng.uniform(), rng.uniform());
    clumps.positions.push_back(p);
    clumps.positions.push_back(p + Eigen::Vector3d(0, 0, 1e-3));
  }
  // A lattice of spacing 1 (most of the samples) and a dense clump: the grid's side (0.83)
  // is under the lattice's spacing, so its samples take the tree's path.
  PointCloud sparse;
  for (int x = 0; x < 14; ++x)
    for (int y = 0; y < 14; ++y)
      for (int z = 0; z < 14; ++z) sparse.positions.emplace_back(x, y, z);
  for (int i = 0; i < 2000; ++i) sparse.positions.emplace_back(0.01 * rng.uniform(), 0.01 * rng.uniform(), 0.01 * rng.uniform());
  const PointCloud flat = plane(20000, 0, 4);
  PointCloud same;  // no extent at all: every sample asks the tree, which finds a twin at 0
  same.positions.assign(50, Eigen::Vector3d(1, 2, 3));
  for (const PointCloud* c : std::initializer_list<const PointCloud*>{&fandisk(), &clumps, &sparse, &flat, &same})
    EXPECT_EQ(median_spacing(*c), by_tree(*c));
  PointCloud one;
  one.positions.emplace_back(0, 0, 0);
  expect_error([&] { median_spacing(one); }, {"too few points"});
}

TEST(Denoise, OutlierRemovalDropsFarPoints) {
  PointCloud c = plane(20000, 0.001, 9);
  Random rng(10);
  for (int i = 0; i < 100; ++i) c.positions.emplace_back(rng.uniform(), rng.uniform(), 0.2 + rng.uniform());
  c.normals.resize(c.size(), Eigen::Vector3d::UnitZ());
  const auto kept = statistical_outlier_removal(c, {16, 2.0});
  std::size_t outliers_kept = 0;
  for (auto i : kept) outliers_kept += i >= 20000;
  EXPECT_EQ(outliers_kept, 0u);
  EXPECT_GT(kept.size(), 20000u * 97 / 100);
}
