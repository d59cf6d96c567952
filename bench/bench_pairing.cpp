// Nearest-point pairing between two views: the k-d tree (what the registration searches)
// against a lookup on the target view's own rays, the search the pixel grid of an
// organized scan allows. Each view of a turntable set (the registration bench's renders,
// 640 x 512) is decoded, given point noise of 0.05% of the diagonal, and moved by the true
// poses into its neighbour's camera frame; each of its points is paired with the nearest
// of the neighbour's within the joint refinement's reach (0.4% of the diagonal).
//
// The lookup bins the target's points by their ray (x/z, y/z) at the camera's pixel pitch
// and looks at the (2w+1)^2 bins around the query's ray, moving the window while the
// nearest found lies on its edge. Prints, per mesh, the median seconds (one thread) of
// the tree's plain nearest, of the two nearest within 1.5 reaches (a tracked search,
// kdtree.hpp) and of the lookup with w = 1 and 2, each as a ratio to the plain nearest,
// and the pairs the lookup got wrong or missed; then the registration's own search, the
// ray bins of core/ray_bins.hpp (the two nearest within 1.5 reaches, exact, the tree asked
// where the bins cannot answer), as a ratio to the tree's two nearest, with the pairs that
// differ from the tree's (none, if it is exact). docs/registration.md, "Where the
// registration's time goes" and "Searches on the views' rays".
//
//   bench_pairing [meshes ...]
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include "bench_common.hpp"
#include "bench_rig.hpp"
#include "core/error.hpp"
#include "core/kdtree.hpp"
#include "core/ray_bins.hpp"
#include "core/recording.hpp"
#include "reconstruct/reconstruct.hpp"
#include "sim/record.hpp"
#include "sim/render.hpp"

using namespace scanpipe;

namespace {

// A view's points binned by their ray in its camera frame, bins listed in one array.
struct RayLookup {
  double pitch = 0, x0 = 0, y0 = 0;
  int nx = 0, ny = 0;
  std::vector<std::uint32_t> start, points;  // bin b holds points[start[b] .. start[b + 1])
  bool bin_of(const Eigen::Vector3d& p, int& x, int& y) const {
    if (!(p.z() > 0)) return false;
    x = static_cast<int>(std::floor((p.x() / p.z() - x0) / pitch));
    y = static_cast<int>(std::floor((p.y() / p.z() - y0) / pitch));
    return true;
  }
};

RayLookup ray_lookup(const std::vector<Eigen::Vector3d>& camera_points, double pitch) {
  RayLookup g;
  g.pitch = pitch;
  double x1 = -1e300, y1 = -1e300;
  g.x0 = g.y0 = 1e300;
  for (const auto& p : camera_points) {
    if (!(p.z() > 0)) continue;  // behind the camera: no ray, in no bin
    g.x0 = std::min(g.x0, p.x() / p.z()), x1 = std::max(x1, p.x() / p.z());
    g.y0 = std::min(g.y0, p.y() / p.z()), y1 = std::max(y1, p.y() / p.z());
  }
  g.nx = static_cast<int>((x1 - g.x0) / pitch) + 1;
  g.ny = static_cast<int>((y1 - g.y0) / pitch) + 1;
  constexpr std::uint32_t none = ~std::uint32_t{0};
  std::vector<std::uint32_t> bin(camera_points.size(), none);
  g.start.assign(static_cast<std::size_t>(g.nx) * static_cast<std::size_t>(g.ny) + 1, 0);
  for (std::size_t i = 0; i < camera_points.size(); ++i) {
    int x = 0, y = 0;
    if (!g.bin_of(camera_points[i], x, y)) continue;
    bin[i] = static_cast<std::uint32_t>(y * g.nx + x);
    ++g.start[bin[i] + 1];
  }
  for (std::size_t b = 1; b < g.start.size(); ++b) g.start[b] += g.start[b - 1];
  std::vector<std::uint32_t> next(g.start.begin(), g.start.end() - 1);
  g.points.resize(g.start.back());
  for (std::size_t i = 0; i < camera_points.size(); ++i)
    if (bin[i] != none) g.points[next[bin[i]]++] = static_cast<std::uint32_t>(i);
  return g;
}

// The nearest point to q within `reach` among the bins around q's ray, the window moved
// (at most 3 times) while the nearest lies on its edge.
bool ray_nearest(const RayLookup& g, const std::vector<Eigen::Vector3d>& points, const Eigen::Vector3d& q, double reach, int w,
                 std::uint32_t& index) {
  int cx = 0, cy = 0;
  if (!g.bin_of(q, cx, cy)) return false;
  double best = reach * reach;
  bool found = false;
  for (int move = 0; move < 4; ++move) {
    int bx = cx, by = cy;
    for (int y = std::max(0, cy - w); y <= std::min(g.ny - 1, cy + w); ++y)
      for (int x = std::max(0, cx - w); x <= std::min(g.nx - 1, cx + w); ++x) {
        const std::size_t b = static_cast<std::size_t>(y) * static_cast<std::size_t>(g.nx) + static_cast<std::size_t>(x);
        for (std::uint32_t k = g.start[b]; k < g.start[b + 1]; ++k) {
          const double d2 = (points[g.points[k]] - q).squaredNorm();
          if (d2 < best) best = d2, index = g.points[k], found = true, bx = x, by = y;
        }
      }
    if (std::abs(bx - cx) < w && std::abs(by - cy) < w) break;
    cx = bx, cy = by;
  }
  return found;
}

struct Pairing {
  std::vector<std::uint32_t> index;
  std::vector<char> found;
};

template <class Search>
double timed(const std::vector<Eigen::Vector3d>& queries, Pairing& out, const Search& search) {
  out.index.assign(queries.size(), 0);
  out.found.assign(queries.size(), 0);
  return bench::median_seconds(5, [&] {
    for (std::size_t i = 0; i < queries.size(); ++i) out.found[i] = search(queries[i], out.index[i]);
  });
}

void compare(const std::string& mesh, const std::vector<Eigen::Vector3d>& queries, const std::vector<Eigen::Vector3d>& target,
             double reach, double pitch, double bins_pitch) {
  const KdTree tree(target);
  const RayLookup bins = ray_lookup(target, pitch);
  Pairing plain, tracked, lookup;
  const double t_plain = timed(queries, plain, [&](const Eigen::Vector3d& q, std::uint32_t& i) {
    double d2;
    return tree.nearest_within(q, reach, i, d2);
  });
  const double t_tracked = timed(queries, tracked, [&](const Eigen::Vector3d& q, std::uint32_t& i) {
    std::uint32_t two[2];
    double d2[2];
    const bool any = tree.knn_within(q, 2, 1.5 * reach, two, d2) > 0 && d2[0] <= reach * reach;
    i = two[0];
    return any;
  });
  std::size_t paired = 0;
  for (const char f : plain.found) paired += f != 0;
  std::printf("%-24s %8zu %8zu %9.4f %9.4f %7.2fx", mesh.c_str(), queries.size(), paired, t_plain, t_tracked, t_tracked / t_plain);
  for (const int w : {1, 2}) {
    const double t = timed(queries, lookup, [&](const Eigen::Vector3d& q, std::uint32_t& i) { return ray_nearest(bins, target, q, reach, w, i); });
    std::size_t wrong = 0, missed = 0;
    for (std::size_t i = 0; i < queries.size(); ++i)
      if (plain.found[i] && !lookup.found[i]) ++missed;
      else if (plain.found[i] != lookup.found[i] || (plain.found[i] && plain.index[i] != lookup.index[i])) ++wrong;
    std::printf(" | w=%d %8.4f %6.2fx %5zu %5zu", w, t, t / t_plain, wrong, missed);
  }
  // The registration's own search: core/ray_bins.hpp at the pitch it finds in the view,
  // exact, the tree where it cannot say.
  const scanpipe::RayBins exact(target, Eigen::Isometry3d::Identity(), bins_pitch);
  const LazyKdTree fallback(target);
  Pairing binned;
  const double t_bins = timed(queries, binned, [&](const Eigen::Vector3d& q, std::uint32_t& i) {
    std::uint32_t two[2] = {0, 0};
    double d2[2] = {0, 0};
    const std::size_t n = two_nearest_within(fallback, exact, q, 1.5 * reach, two, d2);
    i = two[0];
    return n > 0 && d2[0] <= reach * reach;
  });
  std::size_t differ = 0, asked_tree = 0;
  for (std::size_t i = 0; i < queries.size(); ++i) {
    differ += tracked.found[i] != binned.found[i] || (tracked.found[i] && tracked.index[i] != binned.index[i]);
    std::uint32_t two[2];
    double d2[2];
    asked_tree += exact.two_nearest_within(queries[i], 1.5 * reach, two, d2) < 0;
  }
  std::printf(" | ray bins %8.4f %6.2fx of 2-nn, %zu differ, %zu to the tree\n", t_bins, t_bins / t_tracked, differ, asked_tree);
  std::fflush(stdout);
}

}  // namespace

int main(int argc, char** argv) try {
  std::vector<std::string> meshes(argv + 1, argv + argc);
  if (meshes.empty()) meshes = {"meshes/fandisk.off", "meshes/bunny00.off", "meshes/couplingdown.off"};
  std::printf("nearest-point pairing, view 0's points (0.05%% noise) in view 1 at the true poses, one thread; ratios to the tree's nearest\n");
  std::printf("%-24s %8s %8s %9s %9s %8s | lookup: seconds, ratio, wrong, missed | ray bins: seconds, ratio, differ, to the tree\n", "mesh", "queries", "paired", "tree s", "2-nn s", "ratio");
  for (const std::string& mesh : meshes) {
    const sim::Rig rig = bench::turntable_rig(mesh, 8, true);
    const std::string dir = "/tmp/scanpipe-bench-pairing";
    std::filesystem::remove_all(dir);
    const sim::Renderer ren(rig, sim::load_scene(rig));
    const Manifest m = sim::render_recording(ren, dir + "/rec");
    const PointCloud a = reconstruct_view(dir + "/rec", 0), b = reconstruct_view(dir + "/rec", 1);
    const double diag = bounding_box(b.positions).diagonal();
    const Eigen::Isometry3d b_from_a = Eigen::Isometry3d(m.views[1].pose) * Eigen::Isometry3d(m.views[0].pose).inverse();
    std::mt19937 rng(17);
    std::normal_distribution<double> gauss(0, 0.0005 * diag);
    std::vector<Eigen::Vector3d> queries;
    for (const auto& p : a.positions) queries.push_back(b_from_a * p + Eigen::Vector3d(gauss(rng), gauss(rng), gauss(rng)));
    compare(mesh, queries, b.positions, 0.004 * diag, 1 / rig.camera.fx, ray_pitch(b));
    std::filesystem::remove_all(dir);
  }
  return 0;
} catch (const Error& e) {
  std::fprintf(stderr, "bench_pairing: %s\n", e.what());
  return 1;
}
