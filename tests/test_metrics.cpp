// The paper's metrics on shapes with known answers.
#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <numbers>

#include "core/random.hpp"
#include "simplify/metrics.hpp"
#include "support.hpp"

using namespace scanpipe;
using namespace scanpipe::test;

namespace {
// A triangular lattice of spacing h on z = 0: its Delaunay triangles are equilateral.
PointCloud lattice(int n, double h) {
  PointCloud c;
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      c.positions.emplace_back(i * h + (j % 2) * h / 2, j * h * std::sqrt(3.0) / 2, 0);
      c.normals.emplace_back(0, 0, 1);
    }
  return c;
}

PointCloud sphere(std::size_t n, std::uint64_t seed) {
  PointCloud c;
  Random rng(seed);
  while (c.size() < n) {
    Eigen::Vector3d p(rng.gaussian(), rng.gaussian(), rng.gaussian());
    p.normalize();
    c.positions.push_back(p);
    c.normals.push_back(p);
  }
  return c;
}

PointCloud cube_surface(int n) {
  PointCloud c;
  for (int axis = 0; axis < 3; ++axis)
    for (int side : {-1, 1})
      for (int i = 0; i <= n; ++i)
        for (int j = 0; j <= n; ++j) {
          Eigen::Vector3d p, nrm = Eigen::Vector3d::Zero();
          p[axis] = side;
          p[(axis + 1) % 3] = -1 + 2.0 * i / n;
          p[(axis + 2) % 3] = -1 + 2.0 * j / n;
          nrm[axis] = side;
          c.positions.push_back(p);
          c.normals.push_back(nrm);
        }
  return c;
}
}  // namespace

TEST(Metrics, PlaneLatticeIsExactAndBalanced) {
  // The lattice of spacing 2h is a subset of the one of spacing h; its hull zigzags, so
  // score the originals well inside it.
  const PointCloud coarse = lattice(30, 0.02);
  PointCloud dense;
  for (const auto& p : lattice(59, 0.01).positions)
    if (p.x() > 0.05 && p.x() < 0.5 && p.y() > 0.05 && p.y() < 0.45) {
      dense.positions.push_back(p);
      dense.normals.emplace_back(0, 0, 1);
    }
  const auto tris = umbrella_triangulation(coarse);
  // A 30 x 30 lattice has 2 * 29 * 29 triangles (its hull is a parallelogram-ish strip).
  EXPECT_NEAR(static_cast<double>(tris.size()), 2.0 * 29 * 29, 60);
  const SimplificationError e = simplification_error(dense, coarse);
  EXPECT_LT(e.delta_max, 1e-12);  // every original point lies in the plane of the triangles
  EXPECT_NEAR(e.edge_mean, 0.02, 1e-3);
  EXPECT_LT(e.sigma / e.edge_mean, 0.1);  // equilateral: all edges alike but the hull's
}

TEST(Metrics, SphereErrorIsTheSagittaOfTheTriangles) {
  // Random originals, a well-spaced (Fibonacci) simplified set of 2000.
  const PointCloud dense = sphere(40000, 1);
  PointCloud coarse;
  for (int i = 0; i < 2000; ++i) {
    const double z = 1 - (2 * i + 1.0) / 2000, r = std::sqrt(1 - z * z), phi = i * 2.399963229728653;
    coarse.positions.emplace_back(r * std::cos(phi), r * std::sin(phi), z);
    coarse.normals.push_back(coarse.positions.back());
  }
  const SimplificationError e = simplification_error(dense, coarse);
  // A point of the unit sphere lies above a chordal triangle of circumradius r by at most
  // the sagitta 1 - sqrt(1 - r^2) of its circumcircle's cap.
  double r_max = 0, sagitta_sum = 0;
  const auto tris = umbrella_triangulation(coarse);
  for (const auto& t : tris) {
    const Eigen::Vector3d a = coarse.positions[t[0]], b = coarse.positions[t[1]], c = coarse.positions[t[2]];
    const double r = (b - a).norm() * (c - b).norm() * (a - c).norm() / (2 * (b - a).cross(c - a).norm());
    r_max = std::max(r_max, r);
    sagitta_sum += 1 - std::sqrt(1 - r * r);
  }
  // Closed: every edge is shared by at least two triangles.
  std::map<std::pair<std::uint32_t, std::uint32_t>, int> edge_use;
  for (const auto& t : tris) {
    ++edge_use[{t[0], t[1]}];
    ++edge_use[{t[1], t[2]}];
    ++edge_use[{t[0], t[2]}];
  }
  for (const auto& [edge, uses] : edge_use) EXPECT_GE(uses, 2);
  EXPECT_NEAR(static_cast<double>(tris.size()), 2 * 2000 - 4, 10);  // Euler: F = 2V - 4
  EXPECT_GT(e.delta_avg, 0);
  EXPECT_LE(e.delta_max, 1 - std::sqrt(1 - r_max * r_max) + 1e-9);
  EXPECT_LT(e.delta_avg, sagitta_sum / static_cast<double>(tris.size()));
  EXPECT_LT(e.signed_mean, 0);  // originals lie outside: their projection is inward, against N_q
  EXPECT_EQ(e.hole_share, 0);
}

TEST(Metrics, CubeAgainstItselfIsZero) {
  const PointCloud c = cube_surface(20);
  const SimplificationError e = simplification_error(c, c);
  EXPECT_EQ(e.delta_max, 0);  // every point is a vertex of the triangulation
  EXPECT_EQ(e.hole_share, 0);
  EXPECT_NEAR(e.diagonal, 2 * std::sqrt(3.0), 1e-12);
  EXPECT_NEAR(e.relative(e.diagonal), 1.0, 1e-12);
}

TEST(Metrics, HolesAreCounted) {
  // Drop a square patch of the coarse set: originals over it are far from any triangle.
  const PointCloud dense = lattice(100, 0.01);
  PointCloud coarse;
  for (std::size_t i = 0; i < dense.size(); i += 3) {
    const auto& p = dense.positions[i];
    if (p.x() > 0.3 && p.x() < 0.6 && p.y() > 0.3 && p.y() < 0.6) continue;
    coarse.positions.push_back(p);
    coarse.normals.push_back(dense.normals[i]);
  }
  const SimplificationError e = simplification_error(dense, coarse);
  EXPECT_GT(e.hole_share, 0.02);
  EXPECT_GT(e.delta_max, 0.05);
}

// A mesh of very uneven triangles: a 100 x 100 square of two triangles at z = 0, and beside
// it a finely cut 5 x 5 patch at z = 1. Over the patch's corner, every one of the nearest
// triangle centroids belongs to the patch, yet the square is the nearest surface: the
// distance must still be exact (against all triangles, one by one).
TEST(Metrics, DistanceToAMeshOfUnevenTrianglesIsExact) {
  Mesh m;
  auto& v = m.vertices.positions;
  v = {{-50, -50, 0}, {50, -50, 0}, {50, 50, 0}, {-50, 50, 0}};
  m.triangles = {{0, 1, 2}, {0, 2, 3}};
  const int cells = 50;
  for (int j = 0; j <= cells; ++j)
    for (int i = 0; i <= cells; ++i) v.emplace_back(0.1 * i, 0.1 * j, 1.0);
  const auto at = [&](int i, int j) { return static_cast<std::uint32_t>(4 + j * (cells + 1) + i); };
  for (int j = 0; j < cells; ++j)
    for (int i = 0; i < cells; ++i) {
      m.triangles.push_back({at(i, j), at(i + 1, j), at(i + 1, j + 1)});
      m.triangles.push_back({at(i, j), at(i + 1, j + 1), at(i, j + 1)});
    }
  PointCloud one;
  one.positions = {{5.5, 5.5, 0.3}};  // 0.3 above the square; the patch is 0.7 up and 0.5 across
  EXPECT_NEAR(distance_to_mesh(one, m).mean, 0.3, 1e-12);

  Random rng(5);
  PointCloud probes;
  for (int k = 0; k < 2000; ++k) probes.positions.emplace_back(-2 + 10 * rng.uniform(), -2 + 10 * rng.uniform(), -1 + 4 * rng.uniform());
  double sum = 0, worst = 0;
  for (const auto& p : probes.positions) {
    double best = std::numeric_limits<double>::infinity();
    for (const auto& t : m.triangles) {
      // The squared distance to a triangle, by its plane and its three edges (brute force).
      const Eigen::Vector3d a = v[t[0]], b = v[t[1]], c = v[t[2]], n = (b - a).cross(c - a).normalized();
      const Eigen::Vector3d q = p - n.dot(p - a) * n;
      const bool inside = (b - a).cross(q - a).dot(n) >= 0 && (c - b).cross(q - b).dot(n) >= 0 && (a - c).cross(q - c).dot(n) >= 0;
      double d2 = inside ? (p - q).squaredNorm() : std::numeric_limits<double>::infinity();
      for (const auto& [e0, e1] : {std::pair{a, b}, std::pair{b, c}, std::pair{c, a}}) {
        const double s = std::clamp((p - e0).dot(e1 - e0) / (e1 - e0).squaredNorm(), 0.0, 1.0);
        d2 = std::min(d2, (p - (e0 + s * (e1 - e0))).squaredNorm());
      }
      best = std::min(best, d2);
    }
    const double d = std::sqrt(best);
    sum += d;
    worst = std::max(worst, d);
  }
  const MeshDistance d = distance_to_mesh(probes, m);
  EXPECT_NEAR(d.mean, sum / 2000, 1e-12);
  EXPECT_NEAR(d.max, worst, 1e-12);
  EXPECT_EQ(d.points, 2000u);
  // The mesh's tree built once serves several clouds alike.
  const MeshIndex index(m);
  for (const PointCloud* c : {&one, &probes, &one}) {
    const MeshDistance a = distance_to_mesh(*c, m), b = distance_to_mesh(*c, index);
    EXPECT_EQ(a.mean, b.mean);
    EXPECT_EQ(a.max, b.max);
    EXPECT_EQ(a.diagonal, b.diagonal);
  }
  expect_error([] { MeshIndex empty{Mesh{}}; }, {"mesh", "no triangles"});
}
