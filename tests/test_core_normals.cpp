// Normal estimation: PCA accuracy, orientation, and pixel-grid normals.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "core/io.hpp"
#include "core/normals.hpp"
#include "core/sampling.hpp"
#include "support.hpp"

using namespace scanpipe;
using namespace scanpipe::test;

namespace {
PointCloud sphere_cloud(std::size_t n) {
  Mesh m = read_mesh(data_file("meshes/sphere.ply"));
  return sample_mesh(m, {n, 5, 0.0});
}
double angle_deg(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return std::acos(std::clamp(a.normalized().dot(b.normalized()), -1.0, 1.0)) * 180 / std::numbers::pi;
}
}  // namespace

TEST(Normals, PcaOnASphereIsRadialAndPropagationPointsOutward) {
  PointCloud c = sphere_cloud(20000);
  const BoundingBox box = bounding_box(c.positions);
  const Eigen::Vector3d centre = 0.5 * (box.min + box.max);
  c.normals.clear();
  estimate_normals(c, NormalOptions{});
  ASSERT_EQ(c.normals.size(), c.size());
  std::size_t outward = 0;
  double worst = 0;
  for (std::size_t i = 0; i < c.size(); ++i) {
    const Eigen::Vector3d radial = c.positions[i] - centre;
    worst = std::max(worst, std::min(angle_deg(c.normals[i], radial), angle_deg(-c.normals[i], radial)));
    outward += c.normals[i].dot(radial) > 0;
    EXPECT_NEAR(c.normals[i].norm(), 1.0, 1e-9);
  }
  EXPECT_LT(worst, 10.0);  // the sphere mesh is a polyhedron: facets tilt samples a little
  EXPECT_EQ(outward, c.size()) << "propagation must give one consistent outward orientation";
}

TEST(Normals, ViewpointOrientation) {
  PointCloud c = sphere_cloud(5000);
  c.normals.clear();
  NormalOptions o;
  o.viewpoint = Eigen::Vector3d(0, 0, 100);
  estimate_normals(c, o);
  for (std::size_t i = 0; i < c.size(); ++i) EXPECT_GT(c.normals[i].dot(*o.viewpoint - c.positions[i]), 0);
}

TEST(Normals, PcaMatchesTrueNormalsOnFandiskAwayFromEdges) {
  const Mesh m = read_mesh(data_file("meshes/fandisk.off"));
  PointCloud c = sample_mesh(m, {60000, 2, 0.0});
  const auto truth = c.normals;
  const KdTree tree(c.positions);
  const auto n = pca_normals(tree, 16);
  std::vector<double> err;
  for (std::size_t i = 0; i < c.size(); ++i) err.push_back(std::min(angle_deg(n[i], truth[i]), angle_deg(-n[i], truth[i])));
  std::sort(err.begin(), err.end());
  EXPECT_LT(err[err.size() / 2], 1.0);         // median: flat faces are exact
  EXPECT_LT(err[err.size() * 8 / 10], 10.0);   // only points near sharp edges are off
}

TEST(Normals, GridNormalsAreAreaWeightedAndSkipDepthJumps) {
  // An organized scan of two planes: z = 1 + 0.1 x on the left half, and z = 5 (a depth
  // jump) on the right; one pixel missing. Camera at the origin looking down +z.
  PointCloud c;
  c.width = 20;
  c.height = 10;
  for (int v = 0; v < 10; ++v)
    for (int u = 0; u < 20; ++u) {
      if (u == 5 && v == 5) continue;
      const double x = u * 0.01, y = v * 0.01;
      c.positions.emplace_back(x, y, u < 10 ? 1 + 0.1 * x : 5.0);
      c.pixels.emplace_back(u, v);
    }
  ASSERT_TRUE(c.organized());
  const auto n = grid_normals(c, 5.0);
  const Eigen::Vector3d left = Eigen::Vector3d(-0.1, 0, 1).normalized() * -1;  // toward the camera
  for (std::size_t i = 0; i < c.size(); ++i) {
    const int u = c.pixels[i].x();
    if (u < 9) {
      EXPECT_LT(angle_deg(n[i], left), 1e-6) << u;
    }
    if (u > 10) {
      EXPECT_LT(angle_deg(n[i], Eigen::Vector3d(0, 0, -1)), 1e-6) << u;
    }
    // Across the jump (u = 9 | 10) no triangle mixes the two planes.
    if (u == 9 || u == 10) {
      EXPECT_TRUE(angle_deg(n[i], left) < 1e-6 || angle_deg(n[i], {0, 0, -1}) < 1e-6);

    }
  }
  estimate_normals(c, NormalOptions{});
  EXPECT_EQ(c.normals.size(), c.size());
}

TEST(Normals, BadInput) {
  PointCloud empty;
  expect_error([&] { estimate_normals(empty, NormalOptions{}); }, {"empty"});
  PointCloud c = sphere_cloud(100);
  NormalOptions o;
  o.k = 2;
  expect_error([&] { estimate_normals(c, o); }, {"k", "at least 3"});
}
