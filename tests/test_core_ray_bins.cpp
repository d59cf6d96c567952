// The ray bins against the k-d tree: the same two nearest points, or no answer.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <cstdint>
#include <random>

#include "core/kdtree.hpp"
#include "core/ray_bins.hpp"

using namespace scanpipe;

namespace {

constexpr double fx = 1500;  // the camera's focal length in pixels: ray pitch 1 / fx

// An organized view of a wavy surface 380-420 mm ahead of a 320 x 256 pinhole camera (in
// its frame), with 0.05 mm of noise on every axis; some pixels left empty.
PointCloud wavy_view(unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0, 0.05);
  std::uniform_real_distribution<double> u01(0, 1);
  PointCloud c;
  c.width = 320, c.height = 256;
  for (int v = 0; v < c.height; ++v)
    for (int u = 0; u < c.width; ++u) {
      if (u01(rng) < 0.05) continue;
      const Eigen::Vector3d ray((u - 160) / fx, (v - 128) / fx, 1);
      const double depth = 400 + 20 * std::sin(30 * ray.x()) * std::cos(20 * ray.y());
      c.positions.push_back(depth * ray + Eigen::Vector3d(noise(rng), noise(rng), noise(rng)));
      c.pixels.emplace_back(u, v);
    }
  return c;
}

Eigen::Isometry3d some_motion() {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  T.translation() = Eigen::Vector3d(-120, 35, 480);
  return T;
}

// Queries about the view: its own points moved a little (a neighbouring view's), points
// hidden behind the surface by the largest bound asked (5 mm along their ray), points off
// the surface, behind the camera's plane, off to the side and far away.
std::vector<Eigen::Vector3d> queries_about(const PointCloud& view, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> near(0, 0.3);
  std::uniform_real_distribution<double> box(-400, 800);
  std::vector<Eigen::Vector3d> q;
  for (std::size_t i = 0; i < view.size(); i += 7) q.push_back(view.positions[i] + Eigen::Vector3d(near(rng), near(rng), near(rng)));
  for (std::size_t i = 3; i < view.size(); i += 29) q.push_back(view.positions[i] + 5.0 * view.positions[i].normalized());
  for (int k = 0; k < 2000; ++k) q.emplace_back(box(rng), box(rng), box(rng));
  q.emplace_back(0, 0, 0.2);
  q.emplace_back(1e9, -1e9, 1);
  q.emplace_back(1e12, 3, 400);
  return q;
}

}  // namespace

// Every answer the bins give is the tree's (the same two points at the same distances),
// in the camera's frame and in another; and they answer nearly every query on the surface.
TEST(RayBins, TheTwoNearestAreTheTreesOrNoAnswer) {
  const PointCloud camera_view = wavy_view(1);
  const double pitch = ray_pitch(camera_view);
  for (const bool moved : {false, true}) {
    const Eigen::Isometry3d world_from_camera = moved ? some_motion() : Eigen::Isometry3d::Identity();
    std::vector<Eigen::Vector3d> points;
    for (const auto& p : camera_view.positions) points.push_back(world_from_camera * p);
    PointCloud world = camera_view;
    world.positions = points;
    const KdTree tree(points);
    const RayBins bins(points, world_from_camera.inverse(), pitch);
    ASSERT_FALSE(bins.empty());
    std::size_t answered = 0, on_surface = 0;
    const std::vector<Eigen::Vector3d> queries = queries_about(world, 2);
    for (std::size_t k = 0; k < queries.size(); ++k) {
      for (const double bound : {0.05, 0.9, 5.0}) {
        std::uint32_t want[2] = {0, 0}, got[2] = {0, 0};
        double want_d2[2] = {0, 0}, got_d2[2] = {0, 0};
        const std::size_t n = tree.knn_within(queries[k], 2, bound, want, want_d2);
        const int m = bins.two_nearest_within(queries[k], bound, got, got_d2);
        const bool surface = k * 7 < camera_view.size() && bound == 0.9;
        on_surface += surface;
        if (m < 0) continue;
        answered += surface;
        ASSERT_EQ(static_cast<std::size_t>(m), n) << "query " << k << " bound " << bound << (moved ? " (moved)" : "");
        for (std::size_t j = 0; j < n; ++j) {
          EXPECT_EQ(got[j], want[j]) << "query " << k << " bound " << bound;
          EXPECT_EQ(got_d2[j], want_d2[j]);
        }
      }
    }
    EXPECT_GT(answered, on_surface * 99 / 100) << "the bins should answer the queries on the surface";
  }
}

TEST(RayBins, TheQueriesTheyCannotAnswerAreSaidSo) {
  const PointCloud view = wavy_view(3);
  const RayBins bins(view.positions, Eigen::Isometry3d::Identity(), ray_pitch(view));
  std::uint32_t i[2];
  double d2[2];
  EXPECT_EQ(bins.two_nearest_within({0, 0, 0.5}, 1.0, i, d2), -1) << "within the bound of the camera's plane";
  EXPECT_EQ(bins.two_nearest_within({0, 0, 430}, 50.0, i, d2), -1) << "the second nearest 30 mm off: a window wider than max_window bins";
  EXPECT_EQ(bins.two_nearest_within({0, 0, 1000}, 50.0, i, d2), 0) << "far behind the surface: no tile the window touches is within the bound in depth";
  EXPECT_EQ(bins.two_nearest_within({0, 0, 1000}, 1.0, i, d2), 0) << "in the bins' rays but far behind the surface";
  EXPECT_EQ(bins.two_nearest_within({1e9, 0, 400}, 1.0, i, d2), 0) << "off the grid";
  const RayBins none;
  EXPECT_TRUE(none.empty());
  EXPECT_EQ(none.two_nearest_within({0, 0, 400}, 1.0, i, d2), -1);
}

// The depth test is exact: behind a flat view at 400 mm by just the bound, a query still
// finds the point it is that far from (the bound included, as the tree's), and by a hair
// more it finds none; both answered by the bins. The patch lies 85-102 mm off the camera's
// axis, so that the query's ray passes 2 bins or more from that point's: the 3 x 3 bins about it
// hold nothing within the bound, and the depth of the tiles decides.
TEST(RayBins, AQueryHiddenBehindTheSurfaceByTheBoundStillFindsItsPoint) {
  PointCloud flat;
  flat.width = flat.height = 64;
  for (int v = 0; v < 64; ++v)
    for (int u = 0; u < 64; ++u) {
      flat.positions.emplace_back(400 * (u + 320) / fx, 400 * (v - 32) / fx, 400);
      flat.pixels.emplace_back(u, v);
    }
  const KdTree tree(flat.positions);
  const RayBins bins(flat.positions, Eigen::Isometry3d::Identity(), ray_pitch(flat));
  ASSERT_FALSE(bins.empty());
  for (std::size_t i = 0; i < flat.size(); i += 37) {
    for (const double behind : {2.5, 2.5001}) {
      const Eigen::Vector3d q = flat.positions[i] + Eigen::Vector3d(0, 0, behind);
      std::uint32_t want[2], got[2];
      double want_d2[2], got_d2[2];
      const std::size_t n = tree.knn_within(q, 2, 2.5, want, want_d2);
      const int m = bins.two_nearest_within(q, 2.5, got, got_d2);
      ASSERT_EQ(n, behind == 2.5 ? 1u : 0u) << "point " << i;
      ASSERT_EQ(m, static_cast<int>(n)) << "point " << i << ", " << behind << " mm behind";
      if (n) {
        EXPECT_EQ(got[0], want[0]);
      }
    }
  }
}

// Points not seen from the frame's origin (a cloud all round it) spread over far more bins
// than there are points: no bins, every query left to the tree.
TEST(RayBins, ACloudNotInItsCamerasFrameGetsNoBins) {
  std::mt19937 rng(4);
  std::uniform_real_distribution<double> u(-100, 100);
  std::vector<Eigen::Vector3d> around;
  for (int k = 0; k < 5000; ++k) around.emplace_back(u(rng), u(rng), u(rng));
  EXPECT_TRUE(RayBins(around, Eigen::Isometry3d::Identity(), 1 / fx).empty());
  EXPECT_TRUE(RayBins(around, Eigen::Isometry3d::Identity(), 0).empty()) << "no pitch";
  // A view seen from 2 m behind its camera: its rays from there stack several points a bin.
  const PointCloud view = wavy_view(8);
  Eigen::Isometry3d from_behind = Eigen::Isometry3d::Identity();
  from_behind.translation() = Eigen::Vector3d(0, 0, 2000);
  EXPECT_FALSE(RayBins(view.positions, Eigen::Isometry3d::Identity(), ray_pitch(view)).empty());
  EXPECT_TRUE(RayBins(view.positions, from_behind, ray_pitch(view)).empty());
}

TEST(RayBins, ThePitchIsTheCamerasOneOverFx) {
  const PointCloud view = wavy_view(5);
  EXPECT_NEAR(ray_pitch(view), 1 / fx, 1e-3 / fx);  // the noise moves each step's ray, the median a little
  PointCloud scattered = view;
  scattered.pixels.clear();
  scattered.width = scattered.height = 0;
  EXPECT_EQ(ray_pitch(scattered), 0) << "unorganized: no pixels to step between";
}

// The tracked search over the bins answers as the tracked search over the tree, step by
// step, for samples that move as an ICP's converge; and the bins answer every search, so
// that the fallback tree is never built.
TEST(RayBins, TheTrackedNearestIsTheTreesToo) {
  const PointCloud view = wavy_view(6);
  const KdTree tree(view.positions);
  const LazyKdTree fallback(view.positions);
  const RayBins bins(view.positions, Eigen::Isometry3d::Identity(), ray_pitch(view));
  std::mt19937 rng(7);
  std::normal_distribution<double> step(0, 0.02);
  std::size_t steps = 0;
  for (std::size_t i = 0; i < view.size(); i += 97) {
    TrackedNearest by_tree, by_bins;
    Eigen::Vector3d q = view.positions[i] + Eigen::Vector3d(0.4, -0.3, 0.5);
    for (int s = 0; s < 30; ++s, ++steps) {
      q += Eigen::Vector3d(step(rng), step(rng), step(rng));
      std::uint32_t a = 0, b = 0;
      const bool fa = nearest_within(tree, q, 0.6, 0.9, by_tree, a);
      const bool fb = nearest_within(fallback, bins, q, 0.6, 0.9, by_bins, b);
      ASSERT_EQ(fa, fb) << "point " << i << " step " << s;
      if (fa) {
        ASSERT_EQ(a, b) << "point " << i << " step " << s;
      }
    }
  }
  EXPECT_GT(steps, 1000u);
  EXPECT_FALSE(fallback.built()) << "a search the bins could not answer";
}
