// Normals of decoded scans on their pixel grid, against the renderer's true normal at
// each point's pixel: the paper's grid triangles (the baseline), the window fit with its
// radius chosen from the data (`--normal-window auto`), a fixed 5 x 5 window without the crease
// refits, and PCA over 16 neighbours (what Open3D and CGAL do). Views of CGAL meshes
// decoded from the simulated rig, then Gaussian point noise added as a share of the
// bounding-box diagonal (as bench_registration adds it). Time is a ratio to the triangles.
//   bench_grid_normals [--small-camera] [noise share ...] [-- meshes ...]
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <numbers>
#include <random>
#include <string>
#include <vector>

#include "bench_common.hpp"
#include "bench_rig.hpp"
#include "core/kdtree.hpp"
#include "core/memory.hpp"
#include "core/normals.hpp"
#include "core/recording.hpp"
#include "reconstruct/reconstruct.hpp"
#include "sim/record.hpp"
#include "sim/render.hpp"

using namespace scanpipe;

namespace {
struct Errors {
  double mean = 0, median = 0, p95 = 0;
};

// Unsigned angle to the truth, as PCA's normals are compared; every method here orients
// toward the camera anyway.
Errors angle_errors(const std::vector<Eigen::Vector3d>& n, const std::vector<Eigen::Vector3d>& truth) {
  std::vector<double> e(n.size());
  double sum = 0;
  for (std::size_t i = 0; i < n.size(); ++i) {
    e[i] = std::acos(std::min(1.0, std::abs(n[i].normalized().dot(truth[i])))) * 180 / std::numbers::pi;
    sum += e[i];
  }
  std::sort(e.begin(), e.end());
  return {sum / static_cast<double>(e.size()), e[e.size() / 2], e[e.size() * 95 / 100]};
}

struct Method {
  const char* name;
  NormalOptions options;
  bool pca = false;
};

std::vector<Method> methods() {
  NormalOptions triangles, chosen, one_refit, fixed;
  chosen.grid_radius = one_refit.grid_radius = -1;
  one_refit.crease_iterations = 1;
  triangles.grid_radius = 0;
  fixed.grid_radius = 2;
  fixed.crease_iterations = 0;
  for (NormalOptions* o : {&triangles, &chosen, &one_refit, &fixed}) o->viewpoint = Eigen::Vector3d::Zero();
  return {{"grid triangles", triangles}, {"window, chosen", chosen}, {"chosen, one refit", one_refit}, {"5 x 5, no refits", fixed}, {"PCA k = 16", triangles, true}};
}

std::vector<Eigen::Vector3d> normals_of(PointCloud c, const Method& m) {
  if (m.pca) {
    const KdTree tree(c.positions);
    auto n = pca_normals(tree, 16);
    orient_toward(n, c.positions, Eigen::Vector3d::Zero());
    return n;
  }
  c.normals.clear();
  estimate_normals(c, m.options);
  return c.normals;
}
}  // namespace

int main(int argc, char** argv) {
  scanpipe::keep_freed_memory();
  bool small_camera = false;
  std::vector<double> noises;
  std::vector<std::string> meshes;
  bool in_meshes = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--small-camera") small_camera = true;
    else if (a == "--") in_meshes = true;
    else if (in_meshes) meshes.push_back(a);
    else noises.push_back(std::stod(a));
  }
  if (noises.empty()) noises = {0, 0.0005, 0.002};
  if (meshes.empty()) meshes = {"meshes/fandisk.off", "meshes/bunny00.off", "meshes/couplingdown.off"};
  std::printf("grid normals of one decoded view against the renderer's true normals; %s camera\n",
              small_camera ? "the registration bench's 640 x 512" : "the default rig's");
  std::printf("%-22s %7s %-18s %6s %9s %9s %9s %8s %9s\n", "mesh", "noise %", "method", "radius", "mean deg", "median", "p95", "seconds", "time/tri");
  for (const std::string& mesh : meshes) {
    const sim::Rig rig = bench::turntable_rig(mesh, 8, small_camera);
    const std::string dir = "/tmp/scanpipe-bench-grid-normals";
    std::filesystem::remove_all(dir);
    const sim::Renderer ren(rig, sim::load_scene(rig));
    const Manifest manifest = sim::render_recording(ren, dir + "/rec");
    const PointCloud decoded = reconstruct_view(dir + "/rec", 1);
    const sim::ViewGeometry g = ren.geometry(1);
    std::vector<Eigen::Vector3d> truth;
    for (const auto& px : decoded.pixels)
      truth.push_back(g.centre[static_cast<std::size_t>(px.y()) * static_cast<std::size_t>(g.width) + static_cast<std::size_t>(px.x())]
                          .normal.cast<double>());
    const double diag = bounding_box(decoded.positions).diagonal();
    for (double noise : noises) {
      PointCloud c = decoded;
      std::mt19937 rng(17);
      std::normal_distribution<double> gauss(0, noise * diag);
      if (noise > 0)
        for (auto& p : c.positions) p += Eigen::Vector3d(gauss(rng), gauss(rng), gauss(rng));
      double t_triangles = 0;
      for (const Method& m : methods()) {
        std::vector<Eigen::Vector3d> n;
        const double t = bench::median_seconds(3, [&] { n = normals_of(c, m); });
        if (t_triangles == 0) t_triangles = t;
        const Errors e = angle_errors(n, truth);
        const int radius = m.pca ? -1 : grid_window_radius(c, m.options);
        std::printf("%-22s %7.3f %-18s %6s %9.3f %9.3f %9.3f %8.3f %8.2fx\n", mesh.c_str(), 100 * noise, m.name,
                    m.pca ? "-" : std::to_string(radius).c_str(), e.mean, e.median, e.p95, t, t / t_triangles);
      }
    }
    std::fflush(stdout);
  }
  return 0;
}
