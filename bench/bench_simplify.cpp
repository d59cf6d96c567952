// The k-means simplification against its baselines and peers, at equal output size.
//
// For each cloud (sampled from CGAL demo meshes) and each share kept (10%, 3%), every
// method is run in target-count mode and scored with the paper's metrics (simplify/
// metrics.hpp): Delta_avg, Delta_max, sigma / mean edge, and the share of originals
// farther than 1% of the diagonal (holes). Then the paper's Table 2 per-step timings and
// the speed ratios against CGAL's hierarchy simplification and the voxel grid.
#include <CGAL/Simple_cartesian.h>
#include <CGAL/grid_simplify_point_set.h>
#include <CGAL/hierarchy_simplify_point_set.h>
#include <CGAL/property_map.h>

#include <cstdio>
#include <functional>
#include <map>
#include <omp.h>

#include <nlohmann/json.hpp>

#include "bench_common.hpp"
#include "core/error.hpp"
#include "core/io.hpp"
#include "core/io_detail.hpp"
#include "core/sampling.hpp"
#include "simplify/baselines.hpp"
#include "simplify/metrics.hpp"
#include "simplify/simplify.hpp"

using namespace scanpipe;
using K = CGAL::Simple_cartesian<double>;
using Indexed = std::pair<K::Point_3, std::uint32_t>;
using nlohmann::json;

namespace {

std::vector<Indexed> cgal_points(const PointCloud& c) {
  std::vector<Indexed> v(c.size());
  for (std::size_t i = 0; i < c.size(); ++i) v[i] = {K::Point_3(c.positions[i].x(), c.positions[i].y(), c.positions[i].z()), static_cast<std::uint32_t>(i)};
  return v;
}
std::vector<std::uint32_t> kept_prefix(const std::vector<Indexed>& v, std::vector<Indexed>::const_iterator end) {
  std::vector<std::uint32_t> out;
  for (auto it = v.begin(); it != end; ++it) out.push_back(it->second);
  std::sort(out.begin(), out.end());
  return out;
}
std::vector<std::uint32_t> cgal_grid(const PointCloud& c, double eps) {
  auto v = cgal_points(c);
  auto end = CGAL::grid_simplify_point_set(v, eps, CGAL::parameters::point_map(CGAL::First_of_pair_property_map<Indexed>()));
  return kept_prefix(v, end);
}
std::vector<std::uint32_t> cgal_hierarchy(const PointCloud& c, unsigned size, double var) {
  auto v = cgal_points(c);
  auto end = CGAL::hierarchy_simplify_point_set(
      v, CGAL::parameters::point_map(CGAL::First_of_pair_property_map<Indexed>()).size(size).maximum_variation(var));
  return kept_prefix(v, end);
}

struct Method {
  std::string name;
  // Returns a parameterized run; `search` finds the parameter for a target count.
  std::function<std::vector<std::uint32_t>(const PointCloud&, std::size_t target, double& parameter)> to_count;
  std::function<std::vector<std::uint32_t>(const PointCloud&, double parameter)> run;
};

double length0(const PointCloud& c, std::size_t target) {
  return bounding_box(c.positions).diagonal() / std::sqrt(2.0 * static_cast<double>(target));
}

std::vector<Method> methods(double nt) {
  std::vector<Method> m;
  auto kmeans = [nt](const std::string& name, bool paper) {
    return Method{name,
                  [nt, paper](const PointCloud& c, std::size_t target, double& p) {
                    TargetSearch s;
                    auto r = simplify_kmeans_to_count(c, paper ? paper_options(0, nt) : default_options(0, nt), target, 0.01, &s);
                    p = s.space_interval;
                    return r.kept;
                  },
                  [nt, paper](const PointCloud& c, double p) {
                    return simplify_kmeans(c, paper ? paper_options(p, nt) : default_options(p, nt)).kept;
                  }};
  };
  m.push_back(kmeans("k-means default", false));
  m.push_back(kmeans("k-means paper", true));
  m.push_back({"voxel grid",
               [](const PointCloud& c, std::size_t t, double& p) {
                 std::vector<std::uint32_t> out;
                 p = search_parameter_for_count([&](double x) { return (out = voxel_grid(c, x)).size(); }, t, 0.02, length0(c, t), -2);
                 return out;
               },
               [](const PointCloud& c, double p) { return voxel_grid(c, p); }});
  m.push_back({"3D grid (Lee 2001)",
               [](const PointCloud& c, std::size_t t, double& p) {
                 std::vector<std::uint32_t> out;
                 p = search_parameter_for_count([&](double x) { return (out = grid3d_lee(c, {x, 0.3, 8})).size(); }, t, 0.02, length0(c, t), -2);
                 return out;
               },
               [](const PointCloud& c, double p) { return grid3d_lee(c, {p, 0.3, 8}); }});
  m.push_back({"CGAL grid_simplify",
               [](const PointCloud& c, std::size_t t, double& p) {
                 std::vector<std::uint32_t> out;
                 p = search_parameter_for_count([&](double x) { return (out = cgal_grid(c, x)).size(); }, t, 0.02, length0(c, t), -2);
                 return out;
               },
               [](const PointCloud& c, double p) { return cgal_grid(c, p); }});
  m.push_back({"CGAL hierarchy_simplify",
               [](const PointCloud& c, std::size_t t, double& p) {
                 std::vector<std::uint32_t> out;
                 // Size first (integer, coarse), then the variation at that size (fine).
                 unsigned size = 1;
                 try {
                   const double s = search_parameter_for_count(
                       [&](double x) { size = std::max(1u, static_cast<unsigned>(std::lround(x))); return (out = cgal_hierarchy(c, size, 1.0 / 3)).size(); },
                       t, 0.02, static_cast<double>(c.size()) / static_cast<double>(t), -1);
                   p = std::lround(s);
                   return out;
                 } catch (const Error&) {
                 }
                 // The integer size jumps over the target: take the smallest size that gives
                 // too few points, then lower the variation until the count rises to it.
                 size = std::max(1u, static_cast<unsigned>(static_cast<double>(c.size()) / static_cast<double>(t) / 2));
                 while (cgal_hierarchy(c, size, 1.0 / 3).size() > t) ++size;
                 const double v = search_parameter_for_count([&](double x) { return (out = cgal_hierarchy(c, size, std::min(x, 1.0 / 3))).size(); },
                                                             t, 0.02, 1.0 / 3, -0.5);
                 p = size + std::min(v, 1.0 / 3) / 10;  // both, for the record
                 return out;
               },
               [](const PointCloud& c, double p) {
                 const unsigned size = static_cast<unsigned>(p);
                 const double frac = p - size;
                 return cgal_hierarchy(c, size, frac > 0 ? frac * 10 : 1.0 / 3);
               }});
  return m;
}

struct Cloud {
  std::string name, kind;
  PointCloud points;
};

}  // namespace

int main(int argc, char** argv) {
  const std::string arg = argc > 1 ? argv[1] : "";
  const bool quick = arg == "--quick", speed_only = arg == "--speed";
  omp_set_num_threads(2);
  auto sampled = [](const char* mesh, std::size_t n) { return sample_mesh(read_mesh(bench::data_file(mesh)), {n, 1, 0.0}); };
  std::vector<Cloud> clouds{{"fandisk", "CAD", sampled("meshes/fandisk.off", 103570)},
                            {"couplingdown", "CAD", sampled("meshes/couplingdown.off", 200000)},
                            {"bunny", "organic", sampled("meshes/bunny00.off", 34834)},
                            {"dragon", "organic", sampled("meshes/ChineseDragon-10kv.off", quick ? 100000 : 435545)}};
  const double nt = 0.3;
  json out = json::array();
  std::printf("Equal-count comparison (k-means searched to the target within 1%%, the others within 2%%), NT = %.2f, 2 threads\n", nt);
  for (const auto& cl : clouds) {
    if (speed_only) break;
    for (double share : {0.10, 0.03}) {
      const std::size_t target = static_cast<std::size_t>(std::lround(share * static_cast<double>(cl.points.size())));
      std::printf("\n%s (%s), %zu points -> %zu (%.0f%%)\n", cl.name.c_str(), cl.kind.c_str(), cl.points.size(), target, share * 100);
      std::printf("  %-24s %7s %9s %11s %11s %9s %8s\n", "method", "kept", "seconds", "Delta_avg/d", "Delta_max/d", "sigma/mean", "holes%");
      std::map<std::string, SimplificationError> errs;
      for (const auto& m : methods(nt)) {
        double param = 0;
        std::vector<std::uint32_t> kept;
        try {
          kept = m.to_count(cl.points, target, param);
        } catch (const Error& e) {
          std::printf("  %-24s missed the target: %s\n", m.name.c_str(), e.what());
          continue;
        }
        const double secs = bench::median_seconds(3, [&] { m.run(cl.points, param); });
        const auto e = simplification_error(cl.points, select(cl.points, kept));
        errs[m.name] = e;
        std::printf("  %-24s %7zu %9.4f %11.3e %11.3e %9.3f %8.3f\n", m.name.c_str(), kept.size(), secs, e.relative(e.delta_avg),
                    e.relative(e.delta_max), e.sigma / e.edge_mean, 100 * e.hole_share);
        out.push_back({{"cloud", cl.name}, {"kind", cl.kind}, {"points", cl.points.size()}, {"share", share}, {"method", m.name},
                       {"kept", kept.size()}, {"seconds", secs}, {"delta_avg_rel", e.relative(e.delta_avg)},
                       {"delta_max_rel", e.relative(e.delta_max)}, {"sigma_over_mean", e.sigma / e.edge_mean}, {"holes", e.hole_share}});
      }
      auto get = [&](const char* n) { return errs.count(n) ? &errs[n] : nullptr; };
      const auto *def = get("k-means default"), *pap = get("k-means paper"), *vox = get("voxel grid"), *cg = get("CGAL grid_simplify"),
                 *ch = get("CGAL hierarchy_simplify");
      if (def && vox && cg && ch) {
        const double best_uniform = std::min(vox->delta_avg, cg->delta_avg);
        std::printf("  ratios (default mode): Delta_avg / best uniform %.2f (paper mode %.2f), Delta_max / voxel %.2f (paper %.2f), "
                    "sigma/mean vs CGAL hierarchy %.2f (paper %.2f)\n",
                    def->delta_avg / best_uniform, pap ? pap->delta_avg / best_uniform : 0.0, def->delta_max / vox->delta_max,
                    pap ? pap->delta_max / vox->delta_max : 0.0, (def->sigma / def->edge_mean) / (ch->sigma / ch->edge_mean),
                    pap ? (pap->sigma / pap->edge_mean) / (ch->sigma / ch->edge_mean) : 0.0);
      }
    }
  }

  // Table 2 columns and speed, at about 10% kept, on the dragon-like cloud and a 2M cloud.
  std::vector<Cloud> speed{{"dragon", "organic", clouds[3].points},
                           {"fandisk 2M", "CAD", sampled("meshes/fandisk.off", quick ? 400000 : 2000000)}};
  std::printf("\nTable 2 columns (seconds, 2 threads; normals excluded), about 10%% kept\n");
  std::printf("  %-12s %-8s %9s %9s %9s %9s %9s %10s %8s %10s %10s %9s\n", "cloud", "mode", "points", "init", "boundary", "subdiv",
              "refine", "kept", "Mpts/s", "vs CGAL-h", "vs voxel", "search x");
  for (const auto& cl : speed) {
    const std::size_t target = cl.points.size() / 10;
    double vparam = 0, hparam = 0;
    auto ms = methods(nt);
    ms[2].to_count(cl.points, target, vparam);
    try {
      ms[5].to_count(cl.points, target, hparam);
    } catch (const Error& e) {  // CGAL's integer cluster size may not reach the count: time it near
      hparam = std::max(1.0, std::round(static_cast<double>(cl.points.size()) / static_cast<double>(target)));
      std::printf("  (CGAL hierarchy on %s timed at size %.0f: %s)\n", cl.name.c_str(), hparam, e.what());
    }
    const double t_voxel = bench::median_seconds(3, [&] { voxel_grid(cl.points, vparam); });
    const double t_cgal_h = bench::median_seconds(3, [&] { ms[5].run(cl.points, hparam); });
    for (bool paper : {false, true}) {
      TargetSearch s;
      const auto opt = paper ? paper_options(0, nt) : default_options(0, nt);
      const double t_search = bench::median_seconds(1, [&] { simplify_kmeans_to_count(cl.points, opt, target, 0.01, &s); });
      SimplifyResult r;
      const auto o = paper ? paper_options(s.space_interval, nt) : default_options(s.space_interval, nt);
      const double t = bench::median_seconds(3, [&] { r = simplify_kmeans(cl.points, o); });
      const auto& st = r.stats;
      std::printf("  %-12s %-8s %9zu %9.4f %9.4f %9.4f %9.4f %10zu %8.2f %10.2f %10.2f %9.2f\n", cl.name.c_str(), paper ? "paper" : "default",
                  cl.points.size(), st.seconds_initialization, st.seconds_boundary, st.seconds_subdivision, st.seconds_refinement, st.kept,
                  static_cast<double>(cl.points.size()) / t / 1e6, t_cgal_h / t, t_voxel / t, t_search / t);
      out.push_back({{"cloud", cl.name}, {"mode", paper ? "paper" : "default"}, {"points", cl.points.size()}, {"seconds", t},
                     {"init", st.seconds_initialization}, {"boundary", st.seconds_boundary}, {"subdivision", st.seconds_subdivision},
                     {"refinement", st.seconds_refinement}, {"kept", st.kept}, {"cgal_hierarchy_seconds", t_cgal_h},
                     {"voxel_seconds", t_voxel}, {"search_seconds", t_search}, {"search_evaluations", s.evaluations}});
    }
  }
  std::printf("  vs CGAL-h / vs voxel: their time / ours (>1: we are faster); search x: target-count time / one run\n");
  const std::string text = out.dump(2) + "\n";
  detail::write_file_atomically("bench_simplify.json", [&](std::FILE* f) { detail::write_all(f, text.data(), text.size(), "bench_simplify.json"); });
  std::printf("\nwrote bench_simplify.json\n");
  return 0;
}
