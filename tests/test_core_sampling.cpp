// Area-weighted mesh sampling.
#include <gtest/gtest.h>

#include "core/io.hpp"
#include "core/sampling.hpp"
#include "support.hpp"

using namespace scanpipe;
using namespace scanpipe::test;

TEST(Sampling, AreaWeightedOnTheSurfaceWithFaceNormals) {
  Mesh m;
  // Two triangles, areas 1/2 and 3/2: the second should get 3/4 of the samples.
  m.vertices.positions = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}, {3, 0, 1}, {0, 1, 1}};
  m.triangles = {{0, 1, 2}, {3, 4, 5}};
  const PointCloud c = sample_mesh(m, {40000, 9, 0.0});
  ASSERT_EQ(c.size(), 40000u);
  std::size_t upper = 0;
  for (std::size_t i = 0; i < c.size(); ++i) {
    const auto& p = c.positions[i];
    const bool top = c.extras[0].values[i] == 1;
    upper += top;
    EXPECT_NEAR(p.z(), top ? 1.0 : 0.0, 1e-12);
    EXPECT_GE(p.x(), -1e-12);
    EXPECT_GE(p.y(), -1e-12);
    EXPECT_LE(p.x() / (top ? 3.0 : 1.0) + p.y(), 1 + 1e-12);  // inside its triangle
    EXPECT_EQ(c.normals[i], Eigen::Vector3d(0, 0, 1));
  }
  EXPECT_NEAR(static_cast<double>(upper) / 40000.0, 0.75, 0.01);
}

TEST(Sampling, SameSeedSameCloudAndNoiseAlongTheNormal) {
  const Mesh m = read_mesh(data_file("meshes/fandisk.off"));
  const PointCloud a = sample_mesh(m, {5000, 3, 0.0});
  const PointCloud b = sample_mesh(m, {5000, 3, 0.0});
  const PointCloud c = sample_mesh(m, {5000, 4, 0.0});
  EXPECT_EQ(a.positions, b.positions);
  EXPECT_NE(a.positions, c.positions);
  const PointCloud noisy = sample_mesh(m, {20000, 3, 0.01});
  const PointCloud clean = sample_mesh(m, {20000, 3, 0.0});
  // Same draws but for the noise: the displacement is along the face normal, sigma 0.01.
  double sum2 = 0;
  std::size_t n = 0;
  for (std::size_t i = 0; i < noisy.size(); ++i) {
    if (noisy.extras[0].values[i] != clean.extras[0].values[i]) continue;
    sum2 += std::pow((noisy.positions[i] - clean.positions[i]).dot(clean.normals[i]), 2);
    ++n;
  }
  ASSERT_GT(n, 0u);
  EXPECT_NEAR(std::sqrt(sum2 / static_cast<double>(n)), 0.01, 0.001);
}

TEST(Sampling, BadInput) {
  Mesh empty;
  expect_error([&] { sample_mesh(empty, {10, 1, 0}); }, {"no triangles"});
  Mesh flat;
  flat.vertices.positions = {{0, 0, 0}, {1, 0, 0}, {2, 0, 0}};
  flat.triangles = {{0, 1, 2}};
  expect_error([&] { sample_mesh(flat, {10, 1, 0}); }, {"zero surface area"});
  expect_error([&] { sample_mesh(flat, {0, 1, 0}); }, {"count", "positive"});
}
