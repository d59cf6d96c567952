// Normal estimation: PCA accuracy, orientation, and pixel-grid normals.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <random>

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
  NormalOptions chosen;
  chosen.grid_radius = -1;
  EXPECT_EQ(grid_window_radius(c, chosen), 0) << "noise-free planes: the triangles are precise enough";
  estimate_normals(c, NormalOptions{});
  EXPECT_EQ(c.normals.size(), c.size());
}

namespace {
// An organized scan of a roof, z = 100 + |x| mm (a right-angled crease along x = 0), 0.2 mm
// between pixels, with Gaussian noise of 0.1 mm per axis: as large against the spacing as a noisy
// scanner's. Camera at the origin looking down +z.
struct Roof {
  PointCloud cloud;
  std::vector<Eigen::Vector3d> truth;  // toward the camera
};
Roof noisy_roof() {
  Roof r;
  r.cloud.width = 160;
  r.cloud.height = 100;
  std::mt19937 rng(5);
  std::normal_distribution<double> g(0, 0.1);
  for (int v = 0; v < r.cloud.height; ++v)
    for (int u = 0; u < r.cloud.width; ++u) {
      const double x = (u - 79.5) * 0.2, y = (v - 49.5) * 0.2;
      r.cloud.positions.emplace_back(x + g(rng), y + g(rng), 100 + std::abs(x) + g(rng));
      r.cloud.pixels.emplace_back(u, v);
      r.truth.push_back(Eigen::Vector3d(x < 0 ? -1 : 1, 0, -1).normalized());
    }
  return r;
}
double mean_error(const std::vector<Eigen::Vector3d>& n, const Roof& r, int min_column, int max_column) {
  double sum = 0;
  int count = 0;
  for (std::size_t i = 0; i < n.size(); ++i) {
    const int u = r.cloud.pixels[i].x(), v = r.cloud.pixels[i].y();
    if (u < min_column || u > max_column || v < 10 || v >= r.cloud.height - 10) continue;
    sum += angle_deg(n[i], r.truth[i]);
    ++count;
  }
  return sum / count;
}
}  // namespace

TEST(Normals, TheGridWindowGrowsWithTheNoiseAndKeepsToItsSideOfACrease) {
  const Roof roof = noisy_roof();
  NormalOptions o;
  EXPECT_EQ(grid_window_radius(roof.cloud, o), 0) << "the triangles unless asked";
  o.grid_radius = -1;
  const int radius = grid_window_radius(roof.cloud, o);
  EXPECT_GE(radius, 2) << "noise half the pixel spacing: a 3 x 3 fit is not precise enough";
  EXPECT_LE(radius, o.grid_max_radius);
  const auto triangles = grid_normals(roof.cloud, o.max_edge_factor);
  const auto window = window_normals(roof.cloud, radius, o);
  // Away from the crease and the image's border: the window far nearer the truth.
  const double t_faces = mean_error(triangles, roof, 20, 60), w_faces = mean_error(window, roof, 20, 60);
  std::printf("roof: window radius %d; faces %.2f deg (triangles %.2f)\n", radius, w_faces, t_faces);
  EXPECT_LT(w_faces, 0.4 * t_faces);
  EXPECT_LT(w_faces, 3.0);
  // Within the window's reach of the crease the refits keep each pixel's fit to its side.
  NormalOptions no_refits = o;
  no_refits.crease_iterations = 0;
  const auto plain = window_normals(roof.cloud, radius, no_refits);
  const int near_lo = 80 - radius - 1, near_hi = 79 + radius + 1;
  const double w_crease = mean_error(window, roof, near_lo, near_hi), p_crease = mean_error(plain, roof, near_lo, near_hi);
  std::printf("roof: at the crease %.2f deg with the refits, %.2f without\n", w_crease, p_crease);
  EXPECT_LT(w_crease, 0.8 * p_crease);
  // estimate_normals takes the same path, oriented toward the camera.
  PointCloud c = roof.cloud;
  estimate_normals(c, o);
  for (std::size_t i = 0; i < c.size(); ++i) ASSERT_GT(c.normals[i].dot(-c.positions[i]), 0) << i;
}

// The window planes' projection (what a registration pairs): on the roof's faces each
// point's noise along the normal falls by about the 3 x 3 window's count, with no shift of
// the face; next to the crease, where the normals turn, the points stay as they are.
TEST(Normals, PointsMoveOntoTheirWindowPlanesOffTheCrease) {
  Roof roof = noisy_roof();
  NormalOptions o;
  o.grid_radius = -1;
  estimate_normals(roof.cloud, o);
  PointCloud c = roof.cloud;
  c.positions = positions_on_window_planes(roof.cloud, 10, NormalOptions{});
  std::size_t moved = 0;
  for (std::size_t i = 0; i < c.size(); ++i) moved += c.positions[i] != roof.cloud.positions[i];
  // Signed distance to the roof z = 100 + |x| along its normal, on the faces (away from the
  // crease and the border).
  const auto spread = [&](const PointCloud& cloud, double& mean) {
    double sum = 0, sum2 = 0;
    int n = 0;
    for (std::size_t i = 0; i < cloud.size(); ++i) {
      const int u = cloud.pixels[i].x(), v = cloud.pixels[i].y();
      if (v < 10 || v >= cloud.height - 10 || u < 20 || u >= cloud.width - 20 || (u > 70 && u < 90)) continue;
      const Eigen::Vector3d& p = cloud.positions[i];
      const double d = (p.z() - 100 - std::abs(p.x())) / std::sqrt(2.0);
      sum += d;
      sum2 += d * d;
      ++n;
    }
    mean = sum / n;
    return std::sqrt(sum2 / n);
  };
  double mean_before = 0, mean_after = 0;
  const double before = spread(roof.cloud, mean_before), after = spread(c, mean_after);
  std::size_t at_crease = 0, kept_at_crease = 0;
  for (std::size_t i = 0; i < c.size(); ++i) {
    const int u = c.pixels[i].x(), v = c.pixels[i].y();
    if (v < 10 || v >= c.height - 10 || (u != 79 && u != 80)) continue;
    ++at_crease;
    kept_at_crease += c.positions[i] == roof.cloud.positions[i];
  }
  std::printf("roof: %zu of %zu points moved; faces' rms %.4f -> %.4f mm (mean %.4f -> %.4f); %zu of %zu next to the crease kept\n", moved,
              c.size(), before, after, mean_before, mean_after, kept_at_crease, at_crease);
  EXPECT_GT(moved, c.size() / 2);
  EXPECT_LT(moved, c.size());
  EXPECT_LT(after, 0.7 * before);  // measured 0.57
  EXPECT_LT(std::abs(mean_after - mean_before), 0.005);
  EXPECT_GT(kept_at_crease, at_crease * 9 / 10);
  // crease_points tells the same points by the same test: every one it marks stays put,
  // nearly all of those next to the crease are marked, and few on the faces.
  const std::vector<char> crease = crease_points(roof.cloud, 10);
  std::size_t marked = 0, marked_at_crease = 0;
  for (std::size_t i = 0; i < c.size(); ++i) {
    if (!crease[i]) continue;
    ++marked;
    EXPECT_EQ(c.positions[i], roof.cloud.positions[i]) << i;
    const int u = c.pixels[i].x(), v = c.pixels[i].y();
    marked_at_crease += v >= 10 && v < c.height - 10 && (u == 79 || u == 80);
  }
  std::printf("roof: %zu points on the crease by the normals' turn, %zu of them next to it\n", marked, marked_at_crease);
  EXPECT_GT(marked_at_crease, at_crease * 9 / 10);
  EXPECT_LT(marked, c.size() - moved + c.size() / 100);
  // Without the planes' crease refits (the registration's choice, which fits only the
  // points that move): the same points move, as far onto their faces.
  NormalOptions plain;
  plain.crease_iterations = 0;
  PointCloud p = roof.cloud;
  p.positions = positions_on_window_planes(roof.cloud, 10, plain);
  std::size_t moved_plain = 0, same_set = 0;
  for (std::size_t i = 0; i < c.size(); ++i) {
    const bool a = c.positions[i] != roof.cloud.positions[i], b = p.positions[i] != roof.cloud.positions[i];
    moved_plain += b, same_set += a == b;
  }
  double mean_plain = 0;
  const double after_plain = spread(p, mean_plain);
  std::printf("roof, no refits: %zu points moved; faces' rms %.4f mm (mean %.4f)\n", moved_plain, after_plain, mean_plain);
  EXPECT_EQ(same_set, c.size());
  EXPECT_LT(after_plain, 0.7 * before);
  EXPECT_LT(std::abs(mean_plain - mean_before), 0.005);
  expect_error([&] { crease_points(roof.cloud, 0); }, {"max_turn_deg"});
  expect_error([&] { positions_on_window_planes(c, 0, NormalOptions{}); }, {"max_turn_deg"});
  expect_error([&] { positions_on_window_planes(c, 90, NormalOptions{}); }, {"max_turn_deg"});
  PointCloud bare = roof.cloud;
  bare.normals.clear();
  expect_error([&] { positions_on_window_planes(bare, 10, NormalOptions{}); }, {"normals"});
  PointCloud loose = roof.cloud;
  loose.pixels.clear();
  expect_error([&] { positions_on_window_planes(loose, 10, NormalOptions{}); }, {"organized"});
}

TEST(Normals, BadGridWindowOptionsAreRefusedByName) {
  const Roof roof = noisy_roof();
  const auto refused = [&](auto set, std::initializer_list<std::string> words) {
    NormalOptions o;
    set(o);
    PointCloud c = roof.cloud;
    expect_error([&] { estimate_normals(c, o); }, words);
  };
  refused([](NormalOptions& o) { o.grid_radius = -2; }, {"grid_radius", "-2"});
  refused([](NormalOptions& o) { o.grid_max_radius = 0; }, {"grid_max_radius"});
  refused([](NormalOptions& o) { o.grid_normal_error_deg = 0; }, {"grid_normal_error_deg", "positive"});
  refused([](NormalOptions& o) { o.crease_iterations = -1; }, {"crease_iterations"});
  refused([](NormalOptions& o) { o.crease_scale = 0; }, {"crease_scale", "positive"});
  expect_error([&] { window_normals(roof.cloud, 0, NormalOptions{}); }, {"grid_radius", "at least 1"});
}

TEST(Normals, BadInput) {
  PointCloud empty;
  expect_error([&] { estimate_normals(empty, NormalOptions{}); }, {"empty"});
  PointCloud c = sphere_cloud(100);
  NormalOptions o;
  o.k = 2;
  expect_error([&] { estimate_normals(c, o); }, {"k", "at least 3"});
}
