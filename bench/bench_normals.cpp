// Normal estimation (k = 16) on a 1M-point cloud sampled from a real mesh, against
// CGAL's pca_estimate_normals in the same run: time and angular error against the
// mesh's true face normals (normals compared unoriented, as PCA gives them).
#include <CGAL/Simple_cartesian.h>
#include <CGAL/pca_estimate_normals.h>

#include <cmath>
#include <cstdio>
#include <numbers>
#include <omp.h>

#include "bench_common.hpp"
#include "core/io.hpp"
#include "core/kdtree.hpp"
#include "core/memory.hpp"
#include "core/normals.hpp"
#include "core/sampling.hpp"

using namespace scanpipe;
using K = CGAL::Simple_cartesian<double>;
using PointNormal = std::pair<K::Point_3, K::Vector_3>;

namespace {
struct Errors {
  double mean, p95;
};
Errors angle_errors(const std::vector<Eigen::Vector3d>& n, const std::vector<Eigen::Vector3d>& truth) {
  std::vector<double> e(n.size());
  for (std::size_t i = 0; i < n.size(); ++i)
    e[i] = std::acos(std::min(1.0, std::abs(n[i].normalized().dot(truth[i])))) * 180 / std::numbers::pi;
  double sum = 0;
  for (double x : e) sum += x;
  std::sort(e.begin(), e.end());
  return {sum / static_cast<double>(e.size()), e[e.size() * 95 / 100]};
}

template <typename Tag>
std::vector<Eigen::Vector3d> cgal_normals(const PointCloud& c, double& seconds) {
  std::vector<PointNormal> pts(c.size());
  seconds = bench::median_seconds(3, [&] {
    for (std::size_t i = 0; i < c.size(); ++i) pts[i].first = K::Point_3(c.positions[i].x(), c.positions[i].y(), c.positions[i].z());
    CGAL::pca_estimate_normals<Tag>(pts, 16,
                                    CGAL::parameters::point_map(CGAL::First_of_pair_property_map<PointNormal>())
                                        .normal_map(CGAL::Second_of_pair_property_map<PointNormal>()));
  });
  std::vector<Eigen::Vector3d> n(c.size());
  for (std::size_t i = 0; i < c.size(); ++i) n[i] = {pts[i].second.x(), pts[i].second.y(), pts[i].second.z()};
  return n;
}
}  // namespace

int main(int argc, char** argv) {
  scanpipe::keep_freed_memory();  // as the scanpipe command does
  const std::size_t n = argc > 1 ? std::stoul(argv[1]) : 1000000;
  const std::string mesh = argc > 2 ? argv[2] : bench::data_file("meshes/bunny00.off");
  const PointCloud c = sample_mesh(read_mesh(mesh), {n, 1, 0.0});
  std::printf("PCA normals, k = 16, %zu points sampled from %s\n", n, mesh.c_str());
  std::printf("%-34s %9s %9s %12s %12s\n", "method", "seconds", "vs CGAL", "mean err deg", "p95 err deg");

  double t_cgal_seq = 0;
  const auto n_cgal = cgal_normals<CGAL::Sequential_tag>(c, t_cgal_seq);
  const Errors e_cgal = angle_errors(n_cgal, c.normals);
  std::printf("%-34s %9.3f %9.2f %12.3f %12.3f\n", "CGAL pca_estimate_normals, 1 thread", t_cgal_seq, 1.0, e_cgal.mean, e_cgal.p95);
#ifdef CGAL_LINKED_WITH_TBB
  double t_cgal_par = 0;
  const auto n_par = cgal_normals<CGAL::Parallel_tag>(c, t_cgal_par);
  const Errors e_par = angle_errors(n_par, c.normals);
  std::printf("%-34s %9.3f %9.2f %12.3f %12.3f\n", "CGAL pca_estimate_normals, TBB", t_cgal_par, t_cgal_seq / t_cgal_par, e_par.mean, e_par.p95);
#endif
  for (int threads : {1, 2}) {
    omp_set_num_threads(threads);
    std::vector<Eigen::Vector3d> ours;
    // Tree build included, as CGAL's time includes its own.
    const double t = bench::median_seconds(3, [&] {
      const KdTree tree(c.positions);
      ours = pca_normals(tree, 16);
    });
    const Errors e = angle_errors(ours, c.normals);
    std::printf("%-34s %9.3f %9.2f %12.3f %12.3f\n", (std::string("scanpipe pca_normals, ") + std::to_string(threads) + " thread(s)").c_str(),
                t, t_cgal_seq / t, e.mean, e.p95);
  }
  std::printf("'vs CGAL' = CGAL single-thread time / this time (higher is faster)\n");
  return 0;
}
